//! Crash consistency of the site store, through the real binary: `enroll`,
//! `landmarks rename` and `landmarks remove` are killed with SIGKILL at
//! random moments of their run, and after each kill the site must load and
//! hold either the state before the command or the state after it, never a
//! mix and never nothing; the next writer must not find the site locked
//! (flock dies with its process) and must clean what the killed one left.
//!
//! `ROOMSENSE_CRASH_RUNS` sets the number of kills (default 300, about ten seconds
//! on the 2-core CI machine). Needs the shared data beside the
//! checkout (`ROOMSENSE_DATA`, or `<CARGO_MANIFEST_DIR>/../shared/data`)
//! for two real frames to enroll.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use roomsense::recognizer::landmarks::{LANDMARKS_FILE, Site};

mod common;

const DEFAULT_RUNS: usize = 300;

/// The site every run starts from: places a (2 landmarks) and b (2).
fn make_site(dir: &Path) {
    common::tiny_site(dir);
}

/// What a loaded site holds: (label, spoken, landmarks) per place.
fn state(dir: &Path) -> Vec<(String, String, usize)> {
    let site = Site::load(dir).unwrap_or_else(|e| panic!("the site no longer loads: {e}"));
    let counts = site.counts();
    site.places
        .iter()
        .zip(counts)
        .map(|(p, n)| (p.label.clone(), p.spoken.clone(), n))
        .collect()
}

fn owned(v: &[(&str, &str, usize)]) -> Vec<(String, String, usize)> {
    v.iter()
        .map(|(l, s, n)| ((*l).to_owned(), (*s).to_owned(), *n))
        .collect()
}

#[derive(Debug, Clone, Copy)]
enum Op {
    Enroll,
    Rename,
    Remove,
}

impl Op {
    fn args(self, site: &Path, walk: &Path) -> Vec<String> {
        let site = site.display().to_string();
        let v: Vec<&str> = match self {
            Op::Enroll => vec![
                "enroll",
                "--site",
                &site,
                "--place",
                "c",
                "--new-place",
                "--name",
                "the c room",
                "--images",
                walk.to_str().unwrap(),
            ],
            Op::Rename => vec![
                "landmarks",
                "rename",
                "--site",
                &site,
                "--place",
                "a",
                "--name",
                "room a",
            ],
            Op::Remove => vec!["landmarks", "remove", "--site", &site, "--place", "b"],
        };
        v.into_iter().map(str::to_owned).collect()
    }

    /// The state after the command completes.
    fn after(self) -> Vec<(String, String, usize)> {
        match self {
            Op::Enroll => owned(&[("a", "a", 2), ("b", "b", 2), ("c", "the c room", 2)]),
            Op::Rename => owned(&[("a", "room a", 2), ("b", "b", 2)]),
            Op::Remove => owned(&[("a", "a", 2)]),
        }
    }
}

fn before() -> Vec<(String, String, usize)> {
    owned(&[("a", "a", 2), ("b", "b", 2)])
}

fn roomsense(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roomsense"));
    c.args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

/// xorshift64*: deterministic kill points without a dependency.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) % n.max(1)
    }
}

fn temporaries(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_string_lossy();
            name.starts_with('.') && name.contains(".tmp-")
        })
        .count()
}

#[test]
fn a_site_survives_kill_9_at_any_point_of_a_write() {
    let runs = std::env::var("ROOMSENSE_CRASH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_RUNS);
    let tmp = tempfile::tempdir().unwrap();
    let walk = tmp.path().join("walk");
    std::fs::create_dir(&walk).unwrap();
    let frames = common::data_dir().join("ie-tower/gallery/basement0__basement_lift");
    for (i, n) in [1, 2].iter().enumerate() {
        let name = format!("b0_basement_lift_c030_frame_{n:06}.jpg");
        std::fs::copy(frames.join(&name), walk.join(format!("{i}.jpg"))).unwrap();
    }
    let template = tmp.path().join("template");
    make_site(&template);
    let site = tmp.path().join("site");
    let reset = || {
        let _ = std::fs::remove_dir_all(&site);
        std::fs::create_dir(&site).unwrap();
        for e in std::fs::read_dir(&template).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), site.join(e.file_name())).unwrap();
        }
    };

    // How long each command takes when left alone (and that it works).
    let ops = [Op::Enroll, Op::Rename, Op::Remove];
    let mut took = Vec::new();
    for op in ops {
        reset();
        let started = Instant::now();
        let status = roomsense(&op.args(&site, &walk)).status().unwrap();
        took.push(started.elapsed());
        assert!(status.success(), "{op:?} failed");
        assert_eq!(state(&site), op.after(), "{op:?}");
    }

    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let (mut old, mut new) = (0, 0);
    for run in 0..runs {
        let i = run % ops.len();
        let op = ops[i];
        reset();
        // Anywhere from before exec to just after the command would end.
        let window = took[i].as_micros() as u64 * 11 / 10;
        let delay = Duration::from_micros(rng.below(window));
        let mut child = roomsense(&op.args(&site, &walk)).spawn().unwrap();
        std::thread::sleep(delay);
        let _ = child.kill();
        let _ = child.wait();
        let now = state(&site);
        if now == before() {
            old += 1;
        } else if now == op.after() {
            new += 1;
        } else {
            panic!("run {run}: {op:?} killed after {delay:?} left {now:?}");
        }
        assert!(site.join(LANDMARKS_FILE).is_file());
        // The lock died with the process; the next writer cleans up.
        let status = roomsense(&Op::Rename.args(&site, &walk)).status().unwrap();
        assert!(status.success(), "run {run}: the site stayed locked");
        assert_eq!(
            temporaries(&site),
            0,
            "run {run}: a temporary file was left"
        );
    }
    eprintln!("{runs} kills: {old} left the old state, {new} the new one");
    assert_eq!(old + new, runs);
}
