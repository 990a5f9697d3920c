//! A campus-sized site through the daemon's own path: 100 000 landmarks of
//! 5 000 places with the default descriptor's shapes (512 values), saved as a
//! site, and `roomsense replay` run on a folder of real frames against it,
//! beside the same replay against a site the size of the benchmark building
//! (2043 landmarks, 102 places), in one run. Prints, per site, what the
//! replay's summary line says (its recognition time per frame and its peak
//! resident memory, VmHWM, speech and decoding included):
//!
//! ```text
//! campus: <L> landmarks, <P> places, <X> ms per frame, <Y> MB peak
//! ```
//!
//! `cargo bench --bench campus` (about a minute). The landmarks are random
//! (`synthetic`): exhaustive matching costs the same whatever their values;
//! an approximate index would need the real ones.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use roomsense::features::{DEFAULT_PROCESSING_WIDTH, daemon_default};
use roomsense::frame::resize_to_width;

mod synthetic;

const SITES: [(&str, usize, usize); 2] = [("building", 2043, 102), ("campus", 100_000, 5000)];

/// The frames to replay, written at the processing width (as the pipeline
/// bench feeds them: the cost measured is recognition, not shrinking a
/// phone's frame): a benchmark place's frames, or generated ones.
fn frames(tmp: &Path) -> (PathBuf, String) {
    let dir = tmp.join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    let place = synthetic::common::find_data_dir()
        .map(|d| d.join("ie-tower/gallery/floor10__hallway"))
        .and_then(|d| std::fs::read_dir(d).ok());
    let Some(entries) = place else {
        let (image, _) = synthetic::frame_image(DEFAULT_PROCESSING_WIDTH);
        for i in 0..30 {
            image.save(dir.join(format!("{i:03}.png"))).unwrap();
        }
        return (dir, "30 generated frames (no benchmark data found)".into());
    };
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    for (i, p) in paths.iter().enumerate() {
        let gray = roomsense::capture::still::decode_gray_file(p).unwrap();
        resize_to_width(&gray, DEFAULT_PROCESSING_WIDTH)
            .save(dir.join(format!("{i:03}.png")))
            .unwrap();
    }
    let what = format!(
        "{} frames of floor10__hallway at {DEFAULT_PROCESSING_WIDTH} px wide",
        paths.len()
    );
    (dir, what)
}

/// (ms per frame, p95, MB peak, ms from start to the first frame) from
/// `replay`'s summary line.
fn replay(site: &Path, frames: &Path) -> (f64, f64, f64, f64) {
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["replay", "--speed", "max", "--site"])
        .arg(site)
        .arg("--frames")
        .arg(frames)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "replay failed: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = text
        .lines()
        .find(|l| l.contains("ms per frame"))
        .unwrap_or_else(|| panic!("no summary line in: {text}"));
    let number_before = |what: &str| -> f64 {
        let head = &line[..line
            .find(what)
            .unwrap_or_else(|| panic!("{what:?} in {line}"))];
        head.trim_end()
            .rsplit([' ', '('])
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("a number before {what:?} in {line}"))
    };
    (
        number_before(" ms per frame"),
        number_before(" ms)"),
        number_before(" MB"),
        number_before(" ms after start"),
    )
}

fn main() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, what) = frames(tmp.path());
    println!("replaying {what}, one recognizer thread, default descriptor");
    for (name, landmarks, places) in SITES {
        let dir = tmp.path().join(name);
        let site = synthetic::site_for(daemon_default(), &dir, landmarks, places);
        site.save_landmarks().unwrap();
        let bytes = std::fs::metadata(dir.join("landmarks.bin")).unwrap().len();
        drop(site);
        let (ms, p95, mb, first) = replay(&dir, &frames);
        println!(
            "{name}: {landmarks} landmarks, {places} places, {ms:.1} ms per frame, {mb:.0} MB peak (p95 {p95:.1} ms; first frame {first:.0} ms after start; landmarks.bin {:.0} MB)",
            bytes as f64 / 1e6
        );
    }
}
