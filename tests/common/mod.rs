//! Helpers shared by the integration tests.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use roomsense::dataset::Dataset;
use roomsense::demo::{Building, BuildingSpec, DESCRIPTOR, generate, write};
use roomsense::enroll::{TrainSpec, enroll_labels, train_model};
use roomsense::features::codebook::Codebook;
use roomsense::features::codebook::{DEFAULT_SAMPLE, KmeansOptions};
use roomsense::features::descriptor::{DescriptorKind, Encoder};
use roomsense::features::dsift::DsiftOptions;
use roomsense::features::{DEFAULT_PROCESSING_WIDTH, DescriptorSpec};
use roomsense::recognizer::landmarks::{Site, SiteModel};
use roomsense::recognizer::quality::QualitySpec;

pub mod vlfeat;

/// The shipped defaults without what belongs to an installed service: no
/// control socket (the service's path) and no wearer's settings (a machine
/// with the package installed has its own in /var/lib/roomsense).
pub fn replay_config() -> roomsense::config::Config {
    let mut config = roomsense::config::Config::defaults().unwrap();
    config.daemon.control_socket = None;
    config.daemon.wearer_settings = None;
    config
}

/// A small untrained MDT model: for tests of the store and the commands,
/// not of recognition.
pub fn tiny_model() -> SiteModel {
    let centroids = (0..128 * 4).map(|i| (i % 7) as f32 / 7.0).collect();
    let codebook = Codebook::from_centroids(128, centroids).unwrap();
    SiteModel {
        processing_width: 160,
        dsift: DsiftOptions::default().validate().unwrap(),
        encoder: Encoder::untrained(DescriptorKind::Mdt, codebook),
    }
}

/// A site at `dir` with places a (landmarks a1, a2) and b (b1, b2).
pub fn tiny_site(dir: &Path) -> Site {
    let mut site = Site::create(dir, tiny_model(), true).unwrap();
    let len = site.model.encoder.len();
    for (place, source) in [("a", "a1"), ("a", "a2"), ("b", "b1"), ("b", "b2")] {
        site.add(place, None, source.into(), vec![0.25; len])
            .unwrap();
    }
    site.save_landmarks().unwrap();
    site
}

/// Where the shared benchmark data is looked for: `ROOMSENSE_DATA`, or
/// `<CARGO_MANIFEST_DIR>/../shared/data`.
fn data_candidate() -> PathBuf {
    std::env::var_os("ROOMSENSE_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"))
}

/// The shared benchmark data, if it is there (benches fall back to
/// generated frames without it).
pub fn find_data_dir() -> Option<PathBuf> {
    let dir = data_candidate();
    dir.join("ie-tower/labels.csv").is_file().then_some(dir)
}

/// The shared benchmark data; fails saying where it looked.
pub fn data_dir() -> PathBuf {
    find_data_dir().unwrap_or_else(|| {
        panic!(
            "the shared data is missing: looked for {} (set ROOMSENSE_DATA to the folder holding ie-tower/)",
            data_candidate().join("ie-tower/labels.csv").display()
        )
    })
}

/// The demo building in `dir/building` and its site in `dir/site`, trained
/// and enrolled as `roomsense demo` does.
pub fn demo_site(dir: &Path) -> (Building, Site) {
    demo_site_at(dir, DEFAULT_PROCESSING_WIDTH)
}

/// [`demo_site`] with frames of `processing_width` pixels (a small width
/// makes recognition cheap where only the pipeline around it is tested).
pub fn demo_site_at(dir: &Path, processing_width: u32) -> (Building, Site) {
    let building = generate(&BuildingSpec::default()).unwrap();
    let files = write(&building, &dir.join("building")).unwrap();
    let enrolment = Dataset::load(&files.enroll_csv).unwrap();
    let spec = TrainSpec {
        descriptor: DESCRIPTOR.parse::<DescriptorSpec>().unwrap(),
        processing_width,
        dsift: DsiftOptions::default().validate().unwrap(),
        kmeans: KmeansOptions::default(),
        sample: DEFAULT_SAMPLE,
    };
    let model = train_model(&enrolment, &spec, &roomsense::eval::Quiet).unwrap();
    let mut site = Site::create(&dir.join("site"), model, true).unwrap();
    enroll_labels(
        &mut site,
        &enrolment,
        "place",
        &QualitySpec::default(),
        &roomsense::eval::Quiet,
    )
    .unwrap();
    site.save_landmarks().unwrap();
    (building, site)
}

/// Encode `frames` (image files, in order) to `out`, an H.264 High profile
/// MP4 at 1 fps (as the benchmark's frames were cut), as a phone records.
pub fn encode_mp4(frames: &[&Path], out: &Path) -> PathBuf {
    let list = out.with_extension("frames");
    std::fs::create_dir_all(&list).unwrap();
    for (i, f) in frames.iter().enumerate() {
        std::os::unix::fs::symlink(f, list.join(format!("{i:05}.jpg"))).unwrap();
    }
    let status = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "1", "-i"])
        .arg(list.join("%05d.jpg"))
        .args([
            "-c:v",
            "libx264",
            "-profile:v",
            "high",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            "18",
        ])
        .arg(out)
        .status()
        .expect("ffmpeg not found: apt-get install ffmpeg");
    assert!(
        status.success(),
        "ffmpeg failed to encode {}",
        out.display()
    );
    out.to_owned()
}
