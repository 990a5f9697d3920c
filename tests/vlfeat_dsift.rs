//! Dense SIFT against VLFeat itself: Debian's `libvl` (package
//! `libvlfeat-dev`) is loaded at run time and fed the same pixels as
//! `roomsense::features::dsift`; keypoints must be identical and descriptor
//! values within 1e-3 (in practice they are bit for bit equal).
//!
//! A missing library or data folder fails the test with what to do about it:
//! a comparison that did not run must not look like one that passed.
//!
//! The binding is `tests/common/vlfeat.rs`, shared with `benches/dsift.rs`.

// Test code: a failed unwrap is the test's report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::OnceLock;

use common::vlfeat::Vlfeat;
use roomsense::features::dsift::{
    self, DESCRIPTOR_LEN, DenseDescriptors, DsiftOptions, DsiftWorkspace,
};

mod common;

/// The (step, bin) pairs compared: the paper's default, a denser grid, a
/// bin that does not divide the step, and a step smaller than the bin.
const CASES: [(u32, u32); 4] = [(8, 4), (4, 4), (8, 6), (3, 8)];
/// The accepted max-abs descriptor difference.
const TOLERANCE: f32 = 1e-3;

fn library() -> &'static Vlfeat {
    static LIB: OnceLock<Result<Vlfeat, String>> = OnceLock::new();
    match LIB.get_or_init(Vlfeat::load) {
        Ok(lib) => lib,
        Err(e) => panic!("{e}"),
    }
}

/// What one comparison found.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    max_abs: f32,
    identical_values: bool,
    keypoints: usize,
}

/// Run both implementations on one image and assert they agree.
fn check(name: &str, image: &[f32], w: u32, h: u32, step: u32, bin: u32) -> Outcome {
    let spec = DsiftOptions {
        step,
        bin_size: bin,
    }
    .validate()
    .unwrap();
    let mut ws = DsiftWorkspace::new();
    let mut ours = DenseDescriptors::new();
    dsift::compute(&spec, image, w, h, &mut ws, &mut ours);

    let mut theirs = library().dsift(w, h, step, bin);
    theirs.process(image);
    let kps = theirs.keypoints();
    let values = theirs.descriptors();

    let case = format!("{name} {w}x{h} step {step} bin {bin}");
    assert_eq!(ours.len(), kps.len(), "{case}: keypoint count");
    assert_eq!(
        ours.len(),
        spec.keypoint_count(w, h),
        "{case}: grid formula"
    );
    assert_eq!(ours.values.len(), values.len(), "{case}: descriptor buffer");
    for (i, (a, b)) in ours.keypoints.iter().zip(kps).enumerate() {
        assert_eq!(
            [f64::from(a[0]), f64::from(a[1])],
            [b.x, b.y],
            "{case}: keypoint {i}"
        );
        let (na, nb) = (f64::from(ours.norms[i]), b.norm);
        assert!(
            (na - nb).abs() <= 1e-5 * nb.abs().max(1e-3),
            "{case}: keypoint {i} norm {na} vs VLFeat {nb}"
        );
    }
    let mut max_abs = 0.0f32;
    let mut worst = 0;
    for (i, (a, b)) in ours.values.iter().zip(values).enumerate() {
        let d = (a - b).abs();
        if d > max_abs || d.is_nan() {
            max_abs = d;
            worst = i;
        }
    }
    let identical_values = ours.values == values;
    println!(
        "{case}: {} keypoints, max |diff| {max_abs:.3e}, bit-identical {identical_values}",
        kps.len()
    );
    assert!(
        max_abs <= TOLERANCE,
        "{case}: descriptor {} value {} differs by {max_abs} (ours {}, VLFeat {})",
        worst / DESCRIPTOR_LEN,
        worst % DESCRIPTOR_LEN,
        ours.values[worst],
        values[worst]
    );
    Outcome {
        max_abs,
        identical_values,
        keypoints: kps.len(),
    }
}

/// Check an image under every case; print the worst difference.
fn check_all(name: &str, image: &[f32], w: u32, h: u32) -> Vec<Outcome> {
    let outcomes: Vec<_> = CASES
        .iter()
        .map(|&(step, bin)| check(name, image, w, h, step, bin))
        .collect();
    let worst = outcomes.iter().map(|o| o.max_abs).fold(0.0, f32::max);
    println!("{name} {w}x{h}: worst max |diff| over all cases {worst:.3e}");
    outcomes
}

/// Seeded uniform noise in [0, 1] (splitmix64, no dependency on rand's API).
fn noise(w: u32, h: u32, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..u64::from(w) * u64::from(h))
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}

fn unit(g: &image::GrayImage) -> Vec<f32> {
    g.as_raw().iter().map(|&p| f32::from(p) / 255.0).collect()
}

/// Frames from five places, gallery and query, basement and upper floors.
const REAL_FRAMES: [&str; 5] = [
    "gallery/basement4__cateferia_belowview/b4_cateferia_belowview_c020_frame_000001.jpg",
    "gallery/floor13__back/f13_back_stairs_frame_000001.jpg",
    "gallery/floor18__stairs/f18_stairs_main_frame_000001.jpg",
    "gallery/floor3__elevator/f03_elevator_main_frame_000001.jpg",
    "query/basement0__basement_lift/b0_basement_lift_c030_frame_000006.jpg",
];

#[test]
fn library_loads_and_reports_its_layout() {
    let lib = library();
    let f = lib.dsift(32, 24, 8, 4);
    assert!(f.keypoints().is_empty(), "nothing before process");
    println!("VLFeat loaded from {}", lib.name);
}

#[test]
fn real_frames_at_processing_width() {
    let root = common::data_dir().join("ie-tower");
    assert!(
        root.is_dir(),
        "real-frame data not found at {} (set ROOMSENSE_DATA to the folder holding ie-tower/; \
         CI has it at ../shared/data)",
        root.display()
    );
    for rel in REAL_FRAMES {
        let path = root.join(rel);
        let g =
            roomsense::capture::still::decode_gray_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let g = roomsense::frame::resize_to_width(&g, 320);
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        check_all(&name, &unit(&g), g.width(), g.height());
    }
}

#[test]
fn real_frame_at_full_size() {
    let root = common::data_dir().join("ie-tower");
    assert!(
        root.is_dir(),
        "real-frame data not found at {} (set ROOMSENSE_DATA to the folder holding ie-tower/)",
        root.display()
    );
    let path = root.join(REAL_FRAMES[1]);
    let g = roomsense::capture::still::decode_gray_file(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(g.dimensions(), (640, 360));
    check_all("full-size frame", &unit(&g), 640, 360);
}

#[test]
fn noise_at_processing_and_full_size() {
    check_all("noise", &noise(320, 180, 7), 320, 180);
    check_all("noise", &noise(640, 360, 8), 640, 360);
}

#[test]
fn odd_sizes() {
    check_all("odd", &noise(97, 61, 9), 97, 61);
    check_all("odd", &noise(31, 26, 10), 31, 26);
    // Exactly one frame for step 8 / bin 4 (13 pixels) and one column only.
    check("one frame", &noise(13, 13, 11), 13, 13, 8, 4);
    check("one column", &noise(13, 40, 12), 13, 40, 8, 4);
}

#[test]
fn flat_image_is_all_zero_in_both() {
    let img = vec![0.5f32; 64 * 48];
    for o in check_all("flat", &img, 64, 48) {
        assert!(o.identical_values && o.keypoints > 0);
    }
    let ours = {
        let spec = DsiftOptions::default().validate().unwrap();
        let mut out = DenseDescriptors::new();
        dsift::compute(&spec, &img, 64, 48, &mut DsiftWorkspace::new(), &mut out);
        out
    };
    assert!(ours.values.iter().all(|&v| v == 0.0));
}

#[test]
fn low_contrast_patches() {
    // A shallow ramp with faint noise: gradients near VLFeat's 1e-8 cut on
    // the squared magnitude, descriptors dominated by running-sum rounding.
    for (amp, seed) in [(1e-3f32, 13u64), (1e-4, 14), (3e-5, 15)] {
        let n = noise(160, 90, seed);
        let img: Vec<f32> = n
            .iter()
            .enumerate()
            .map(|(i, v)| 0.4 + 1e-4 * (i % 160) as f32 + amp * v)
            .collect();
        check_all(&format!("low contrast {amp:e}"), &img, 160, 90);
    }
    // A flat image with one bright block: most patches are exactly flat,
    // some see an edge far away in the same columns.
    let mut img = vec![0.25f32; 120 * 80];
    for y in 50..60 {
        for x in 30..45 {
            img[y * 120 + x] = 0.75;
        }
    }
    check_all("block", &img, 120, 80);
    // One gradient just above the 1e-8 floor, on the rim of a frame's
    // support: VLFeat's first normalisation divides by FLT_EPSILON alone.
    let mut img = vec![0.5f32; 40 * 40];
    img[5 * 40 + 4] += 2.2e-4;
    check_all("one faint gradient", &img, 40, 40);
}

#[test]
fn images_smaller_than_a_frame_give_no_keypoints_in_both() {
    for (w, h) in [(12, 12), (12, 40), (40, 12)] {
        let o = check("small", &noise(w, h, 16), w, h, 8, 4);
        assert_eq!(o.keypoints, 0);
    }
    // A 24-pixel image is below the 25-pixel frame of bin 8.
    assert_eq!(
        check("small", &noise(24, 24, 17), 24, 24, 3, 8).keypoints,
        0
    );
}
