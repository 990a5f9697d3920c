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

use std::path::Path;
use std::process::Command;

use roomsense::features::daemon_default;

mod synthetic;

const SITES: [(&str, usize, usize); 2] = [("building", 2043, 102), ("campus", 100_000, 5000)];

/// (ms per frame, p95, MB peak, ms from start to the first frame) from
/// `replay`'s summary line.
fn replay(site: &Path, frames: &Path) -> (f64, f64, f64, f64) {
    let out = synthetic::replay_args(
        &mut Command::new(env!("CARGO_BIN_EXE_roomsense")),
        site,
        frames,
    )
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
    let (frames, what) = synthetic::replay_frames(tmp.path(), usize::MAX);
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
