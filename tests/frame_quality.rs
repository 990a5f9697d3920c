//! Calibration check of the frame quality thresholds on real frames: the
//! ie-tower indoor frames must (almost) all pass, and synthetic bad versions
//! of them must be flagged: darkened x0.1 -> Dark, Gaussian blur sigma 4 (at
//! 640 wide) -> flagged (Blurred, or Covered when the scene itself is a
//! blank wall), a hand over the lens (near-uniform dim image with
//! vignetting, a light leak and sensor noise) -> Covered (or Dark when it is
//! darker than `dark_mean`, where the two cannot be told apart).
//!
//! By default every 25th frame is used (99 frames, a few seconds); set
//! `ROOMSENSE_QUALITY_FULL=1` to run all 2473 frames, as the calibration
//! quoted in `src/recognizer/quality.rs` did. Run with `--nocapture` to see
//! the distributions. Needs the shared data (`$ROOMSENSE_DATA`, default
//! `<CARGO_MANIFEST_DIR>/../shared/data`) and fails saying where it looked.

// Test helpers may panic: a panic is a test failure with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use image::{GrayImage, Luma};
use roomsense::capture::still::decode_gray_file;
use roomsense::dataset::Dataset;
use roomsense::frame::resize_to_width;
use roomsense::recognizer::quality::{
    FrameQuality, QualityMeasures, QualitySpec, classify, measure,
};

/// Every how many frames the default (quick) run measures: 99 frames.
const SAMPLE_STEP: usize = 25;
/// Real frames flagged that the test tolerates (fraction).
const MAX_REAL_FLAGGED: f64 = 0.01;

mod common;
use common::data_dir;

fn gaussian_blur(img: &GrayImage, sigma: f32) -> GrayImage {
    let radius = (3.0 * sigma).ceil() as i32;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = kernel.iter().sum();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let src: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v)).collect();
    let mut tmp = vec![0f32; src.len()];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let xx = (x + k as i32 - radius).clamp(0, w - 1);
                s += kv * src[(y * w + xx) as usize];
            }
            tmp[(y * w + x) as usize] = s / norm;
        }
    }
    let mut out = vec![0u8; src.len()];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let yy = (y + k as i32 - radius).clamp(0, h - 1);
                s += kv * tmp[(yy * w + x) as usize];
            }
            out[(y * w + x) as usize] = (s / norm).round().clamp(0.0, 255.0) as u8;
        }
    }
    GrayImage::from_raw(w as u32, h as u32, out).unwrap()
}

fn darken(img: &GrayImage, factor: f32) -> GrayImage {
    let mut out = img.clone();
    out.pixels_mut()
        .for_each(|p| p.0[0] = (f32::from(p.0[0]) * factor).round() as u8);
    out
}

/// A hand over the lens: a dim, near-uniform image (level 8-70 varying per
/// frame), a radial vignette and a light leak from one side of +-10 % each,
/// and Gaussian-ish sensor noise of sigma ~2 levels.
fn hand_over_lens(w: u32, h: u32, index: usize) -> GrayImage {
    let level = 8.0 + (index * 7 % 63) as f32;
    let mut state = 0x2545_F491_4F6C_DD1Du64 ^ index as u64;
    let mut noise = move || {
        // Sum of 4 uniforms: close to a Gaussian, sigma ~2.
        let mut s = 0.0f32;
        for _ in 0..4 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            s += (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        }
        s * 3.5
    };
    GrayImage::from_fn(w, h, |x, y| {
        let dx = x as f32 / w as f32 - 0.5;
        let dy = y as f32 / h as f32 - 0.5;
        let vignette = 1.0 - 0.4 * (dx * dx + dy * dy);
        let leak = 1.0 + 0.2 * dx;
        Luma([(level * vignette * leak + noise())
            .round()
            .clamp(0.0, 255.0) as u8])
    })
}

fn percentile(sorted: &[f32], p: f64) -> f32 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

type Field = (&'static str, fn(&QualityMeasures) -> f32);

fn report(name: &str, ms: &[QualityMeasures]) {
    let fields: [Field; 3] = [
        ("mean", |m| m.mean),
        ("contrast", |m| m.contrast),
        ("sharpness", |m| m.sharpness),
    ];
    for (field, get) in fields {
        let mut v: Vec<f32> = ms.iter().map(get).collect();
        v.sort_by(f32::total_cmp);
        eprintln!(
            "{name:>8} {field:>9}: min {:.3} p0.5 {:.3} p1 {:.3} p5 {:.3} median {:.3} p95 {:.3} \
             p99 {:.3} max {:.3}",
            v[0],
            percentile(&v, 0.005),
            percentile(&v, 0.01),
            percentile(&v, 0.05),
            percentile(&v, 0.5),
            percentile(&v, 0.95),
            percentile(&v, 0.99),
            v[v.len() - 1]
        );
    }
}

#[test]
fn thresholds_pass_real_frames_and_flag_synthetic_bad_ones() {
    let ds = Dataset::load(&data_dir().join("ie-tower/labels.csv")).unwrap();
    let step = if std::env::var_os("ROOMSENSE_QUALITY_FULL").is_some() {
        1
    } else {
        SAMPLE_STEP
    };
    let spec = QualitySpec::default();
    let (mut real, mut dark, mut blurred, mut hand) = (vec![], vec![], vec![], vec![]);
    let mut flagged_real = Vec::new();
    for (i, row) in ds.frames.iter().enumerate().step_by(step) {
        let full = decode_gray_file(&row.path).unwrap();
        let at_processing = |img: &GrayImage| measure(&resize_to_width(img, 320));
        let m = at_processing(&full);
        let q = classify(&m, &spec);
        if !q.is_ok() {
            flagged_real.push((row.path.clone(), q));
        }
        real.push(m);
        dark.push(at_processing(&darken(&full, 0.1)));
        blurred.push(at_processing(&gaussian_blur(&full, 4.0)));
        hand.push(at_processing(&hand_over_lens(
            full.width(),
            full.height(),
            i,
        )));
    }
    for (name, ms) in [
        ("real", &real),
        ("dark", &dark),
        ("blurred", &blurred),
        ("hand", &hand),
    ] {
        report(name, ms);
    }
    eprintln!(
        "real frames flagged: {} of {}",
        flagged_real.len(),
        real.len()
    );
    for (path, q) in &flagged_real {
        eprintln!("  {q:?} {}", path.display());
    }
    let count = |ms: &[QualityMeasures], pred: &dyn Fn(&QualityMeasures, &FrameQuality) -> bool| {
        ms.iter().filter(|m| pred(m, &classify(m, &spec))).count()
    };
    let n = real.len();
    let dark_as_dark = count(&dark, &|_, q| matches!(q, FrameQuality::Dark { .. }));
    let blurred_flagged = count(&blurred, &|_, q| !q.is_ok());
    let blurred_as_blurred = count(&blurred, &|_, q| matches!(q, FrameQuality::Blurred { .. }));
    let hands_flagged = count(&hand, &|m, q| match q {
        FrameQuality::Covered { .. } => true,
        // Below `dark_mean` a covered lens and a dark room look the same.
        FrameQuality::Dark { .. } => m.mean < spec.dark_mean,
        _ => false,
    });
    let hands_covered = count(&hand, &|_, q| matches!(q, FrameQuality::Covered { .. }));
    let bright_hand_contrast = hand
        .iter()
        .filter(|m| m.mean >= spec.dark_mean)
        .map(|m| m.contrast)
        .fold(0.0f32, f32::max);
    eprintln!("hands brighter than dark_mean: max contrast {bright_hand_contrast:.3}");
    eprintln!(
        "of {n}: darkened -> Dark {dark_as_dark}; blurred flagged {blurred_flagged} (as Blurred \
         {blurred_as_blurred}); hands flagged {hands_flagged} (as Covered {hands_covered})"
    );
    assert_eq!(dark_as_dark, n, "every darkened frame is Dark");
    assert_eq!(blurred_flagged, n, "every blurred frame is flagged");
    assert!(
        blurred_as_blurred as f64 >= 0.99 * n as f64,
        "blurred frames mostly Blurred"
    );
    assert_eq!(
        hands_flagged, n,
        "every hand is Covered (or Dark when that dim)"
    );
    assert!(
        flagged_real.len() as f64 <= MAX_REAL_FLAGGED * n as f64,
        "{} of {n} real frames flagged",
        flagged_real.len()
    );
}
