//! Instructions, counted by valgrind's callgrind, which do not move with
//! the machine's noise as wall times do: `roomsense replay` of one frame,
//! and of several frames, of a real place against a site the size of the
//! benchmark building (2043 random landmarks of 102 places, the default
//! descriptor's shapes), each run whole under callgrind. Prints
//!
//! ```text
//! instructions: <A> M from start to the first frame recognised, <B> M per further frame
//! ```
//!
//! `cargo bench --bench instructions` (a few minutes: the daemon runs some
//! 50 times slower under valgrind). Needs valgrind (`apt-get install
//! valgrind`); without it, says so and measures nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use roomsense::features::daemon_default;

mod synthetic;

/// Frames of the longer replay.
const FRAMES: usize = 6;

/// Instructions of one `replay` of `frames` under callgrind.
fn instructions(site: &Path, frames: &Path, out: &Path) -> u64 {
    let mut valgrind = Command::new("valgrind");
    valgrind
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(env!("CARGO_BIN_EXE_roomsense"));
    let run = synthetic::replay_args(&mut valgrind, site, frames)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "replay under callgrind failed: {log}");
    log.lines()
        .find_map(|l| {
            l.split_once("Collected :")
                .map(|(_, n)| n.trim().to_owned())
        })
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no instruction count in: {log}"))
}

fn main() {
    if Command::new("valgrind").arg("--version").output().is_err() {
        println!("instructions: not measured, valgrind not found (apt-get install valgrind)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (one, _) = synthetic::replay_frames(tmp.path(), 1);
    let (several, what) = synthetic::replay_frames(tmp.path(), FRAMES);
    let dir = tmp.path().join("site");
    let site = synthetic::site_for(daemon_default(), &dir, 2043, 102);
    site.save_landmarks().unwrap();
    drop(site);
    println!("replaying 1 and {what} under callgrind, default descriptor");
    let out = tmp.path().join("callgrind.out");
    let first = instructions(&dir, &one, &out);
    let all = instructions(&dir, &several, &out);
    let further = all.saturating_sub(first) as f64 / (FRAMES - 1) as f64;
    println!(
        "instructions: {:.1} M from start to the first frame recognised, {:.1} M per further frame",
        first as f64 / 1e6,
        further / 1e6
    );
}
