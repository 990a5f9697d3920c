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
//! Then the same campus as 50 buildings (`buildings.toml`), the frames'
//! own building holding views of them: the daemon matches a frame against
//! the building it is in, and the whole campus every tenth frame.
//!
//! `cargo bench --bench campus` (about a minute). The landmarks are random
//! (`synthetic`): exhaustive matching costs the same whatever their values;
//! an approximate index would need the real ones.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use roomsense::features::daemon_default;
use roomsense::recognizer::landmarks::Site;

mod synthetic;

const SITES: [(&str, usize, usize); 2] = [("building", 2043, 102), ("campus", 100_000, 5000)];

/// What `replay`'s summary line says.
struct Replayed {
    ms: f64,
    p95: f64,
    mb: f64,
    first: f64,
    frames: f64,
    /// Frames matched against one building alone.
    one_building: f64,
}

fn replay(site: &Path, frames: &Path) -> Replayed {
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
    let number_before = |what: &str| -> Option<f64> {
        let head = &line[..line.find(what)?];
        head.trim_end()
            .rsplit([' ', '('])
            .next()
            .and_then(|n| n.parse().ok())
    };
    let needed = |what: &str| {
        number_before(what).unwrap_or_else(|| panic!("a number before {what:?} in {line}"))
    };
    Replayed {
        ms: needed(" ms per frame"),
        p95: needed(" ms)"),
        mb: needed(" MB"),
        first: needed(" ms after start"),
        frames: needed(" frames ("),
        one_building: number_before(" against one building").unwrap_or(0.0),
    }
}

fn main() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, what) = synthetic::replay_frames(tmp.path(), usize::MAX);
    println!("replaying {what}, one recognizer thread, default descriptor");
    for (name, landmarks, places) in SITES {
        let dir = tmp.path().join(name);
        let site = synthetic::site_for(daemon_default(), &dir, landmarks, places);
        site.save_landmarks().unwrap();
        report(name, site, &frames);
    }
    // The same campus as 50 buildings of 100 places: each frame is matched
    // against the building the walk is in (the whole campus every tenth).
    let (name, landmarks, places) = SITES[1];
    let dir = tmp.path().join("buildings");
    let site = synthetic::campus_of_buildings(
        daemon_default(),
        &dir,
        landmarks,
        places,
        BUILDINGS,
        &frames,
    );
    report(&format!("{name} of {BUILDINGS} buildings"), site, &frames);
}

/// Buildings of the partitioned campus.
const BUILDINGS: usize = 50;

/// Replays `frames` against the saved `site` (dropped first: the replay
/// measures its own memory) and prints its line.
fn report(name: &str, site: Site, frames: &Path) {
    let (dir, landmarks, places) = (site.dir.clone(), site.landmarks.len(), site.places.len());
    drop(site);
    let bytes = std::fs::metadata(dir.join("landmarks.bin")).unwrap().len();
    let r = replay(&dir, frames);
    let one = if r.one_building > 0.0 {
        format!(
            "; {} of {} frames against one building",
            r.one_building, r.frames
        )
    } else {
        String::new()
    };
    println!(
        "{name}: {landmarks} landmarks, {places} places, {:.1} ms per frame, {:.0} MB peak (p95 {:.1} ms; first frame {:.0} ms after start; landmarks.bin {:.0} MB{one})",
        r.ms,
        r.mb,
        r.p95,
        r.first,
        bytes as f64 / 1e6
    );
}
