//! The daemon pipeline over many frames while a client keeps asking
//! "where" on the control socket and the site is reloaded with bursts of
//! SIGHUP: resident memory must be flat once warm (every `where`, every
//! frame time and every queued reload used to be kept forever).
//!
//! The CI run is short (1000 frames, about ten seconds). The ignored long
//! run (`cargo test --release --test daemon_soak -- --ignored`) is a day
//! of frames at 15 fps, 1 296 000 (`ROOMSENSE_SOAK_FRAMES` sets another
//! count), replayed at full speed against a site of 96-pixel-wide frames:
//! what is soaked is the pipeline around recognition (capture, mailboxes,
//! the filter, control, reloads, speech), and small frames make a day of
//! them take minutes, not hours. It holds resident memory flat within 1 MB
//! after warm-up; the figures measured are in the note of the issue.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use roomsense::capture::{CaptureError, FrameSource, Speed};
use roomsense::config::Config;
use roomsense::daemon::{self, FrameInput, RunSpec};
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::frame::{Frame, resize_to_width};

mod common;

/// Growth of resident memory tolerated between the end of the warm-up
/// (a third of the run) and the end: the short run is still warming its
/// allocator (8 MB), the long run must be flat (1 MB).
const SHORT_MAX_GROWTH_KB: u64 = 8 * 1024;
const LONG_MAX_GROWTH_KB: u64 = 1024;

/// A day of frames at 15 fps.
const DAY_AT_15_FPS: u64 = 24 * 3600 * 15;
/// Frame width of the long run's site.
const LONG_WIDTH: u32 = 96;

/// The demo walk, looped `frames` times over, as a camera that never stops.
struct Looping {
    walk: Vec<Frame>,
    next: u64,
    frames: u64,
    seen: Arc<AtomicU64>,
}

impl FrameSource for Looping {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        if self.next == self.frames {
            return Ok(None);
        }
        let mut f = self.walk[(self.next % self.walk.len() as u64) as usize].clone();
        f.seq = self.next;
        // 15 fps, as a camera.
        f.captured_at = Duration::from_micros(self.next * 66_667);
        self.next += 1;
        self.seen.store(self.next, Ordering::Relaxed);
        Ok(Some(f))
    }

    fn describe(&self) -> String {
        "looping walk".into()
    }
}

fn resident_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

fn ask_where(socket: &Path) -> Option<String> {
    let mut s = UnixStream::connect(socket).ok()?;
    s.write_all(b"where\n").ok()?;
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).ok()?;
    Some(line)
}

/// The daemon runs with this many malloc arenas (`Environment=` in the
/// unit); with glibc's default (8 per core) a reload storm fragments the
/// per-thread arenas and resident memory creeps (126 -> 136 MB over 20 000
/// frames and 790 SIGHUPs, measured) although nothing leaks (70 MB flat
/// with one arena).
const MALLOC_ARENAS: &str = "2";

/// Run `test` again in a child process with the unit's malloc settings,
/// unless this is that child.
fn in_unit_environment(test: &str) -> bool {
    if std::env::var("MALLOC_ARENA_MAX").as_deref() == Ok(MALLOC_ARENAS) {
        return true;
    }
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--include-ignored", "--nocapture"])
        .env("MALLOC_ARENA_MAX", MALLOC_ARENAS)
        .status()
        .unwrap();
    assert!(status.success(), "{test} failed in the unit's environment");
    false
}

fn soak(frames: u64, width: u32, max_growth_kb: u64) {
    let dir = tempfile::tempdir().unwrap();
    let (building, site) = common::demo_site_at(dir.path(), width);
    let walk: Vec<Frame> = building
        .walk
        .iter()
        .enumerate()
        .map(|(i, w)| Frame {
            seq: i as u64,
            captured_at: w.t,
            gray: resize_to_width(&w.image, width),
        })
        .collect();

    let seen = Arc::new(AtomicU64::new(0));
    let mut source = Some(Looping {
        walk,
        next: 0,
        frames,
        seen: seen.clone(),
    });
    let factory = Box::new(move || match source.take() {
        Some(s) => Ok(Box::new(s) as Box<dyn FrameSource>),
        None => Err(CaptureError::NotReopenable {
            what: "the looping walk".into(),
        }),
    });

    // A client asking "where" as fast as it is answered, and SIGHUP bursts;
    // memory sampled as the frames go by.
    let socket = dir.path().join("control.sock");
    let done = Arc::new(AtomicBool::new(false));
    let pressure = {
        let (socket, done, seen) = (socket.clone(), done.clone(), seen.clone());
        std::thread::spawn(move || {
            let (mut asked, mut hups) = (0u64, 0u64);
            let mut samples = Vec::new();
            while ask_where(&socket).is_none() {
                if done.load(Ordering::Relaxed) {
                    return (asked, hups, samples);
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            while !done.load(Ordering::Relaxed) {
                for _ in 0..20 {
                    asked += u64::from(ask_where(&socket).is_some());
                    // About a thousand a second: pressure, not a benchmark.
                    std::thread::sleep(Duration::from_millis(1));
                }
                // A burst at the start, then every 2000 requests: a faster
                // daemon's run of 1000 frames is over in 2-3 s, about 2000
                // requests, and reached none past the first.
                if hups == 0 || asked % 2000 < 20 {
                    for _ in 0..10 {
                        let pid = std::process::id().to_string();
                        let _ = std::process::Command::new("kill")
                            .args(["-HUP", &pid])
                            .status();
                        hups += 1;
                    }
                }
                samples.push((seen.load(Ordering::Relaxed), resident_kb()));
            }
            (asked, hups, samples)
        })
    };
    let mut config = Config::defaults().unwrap();
    config.daemon.status_interval = Duration::from_secs(1);
    config.daemon.control_socket = Some(socket);
    config.daemon.wearer_settings = None;
    let started = std::time::Instant::now();
    let summary = daemon::run_blocking(RunSpec {
        config,
        site: roomsense::daemon::SiteInput::Loaded(Box::new(site)),
        source: FrameInput::Factory(factory),
        speed: Speed::Max,
        events: None,
        wav_dir: None,
        echo: false,
        speech_fallback: true,
        pressure: daemon::PressureFeed::None,
        notifier: roomsense::daemon::notify::Notifier::disabled(),
        start_cue: false,
        terminal_keys: false,
    })
    .unwrap();
    let wall = started.elapsed().as_secs_f64();
    done.store(true, Ordering::Relaxed);
    let (asked, hups, samples) = pressure.join().unwrap();
    assert_eq!(summary.frames, frames);
    assert!(asked > 100, "only {asked} where requests answered");
    assert!(hups > 0, "no reload was asked for");
    let warm = frames / 3;
    let after_warmup = samples
        .iter()
        .filter(|(f, _)| *f >= warm && *f < warm * 2)
        .map(|(_, kb)| *kb)
        .max()
        .unwrap();
    let at_end = samples
        .iter()
        .filter(|(f, _)| *f >= warm * 2)
        .map(|(_, kb)| *kb)
        .max()
        .unwrap();
    // The peak of each sixth of the run, to see the curve.
    let curve: Vec<u64> = (0..6)
        .map(|i| {
            samples
                .iter()
                .filter(|(f, _)| *f * 6 / frames.max(1) == i)
                .map(|(_, kb)| *kb)
                .max()
                .unwrap_or(0)
        })
        .collect();
    eprintln!(
        "{frames} frames ({width} px wide) in {wall:.0} s, {} dropped before recognition, {asked} where requests, {hups} SIGHUPs: resident {after_warmup} kB after warm-up, {at_end} kB at the end (peak per sixth of the run, kB: {curve:?}; {} samples)",
        summary.dropped_frames,
        samples.len()
    );
    assert!(
        at_end <= after_warmup + max_growth_kb,
        "resident memory grew from {after_warmup} kB to {at_end} kB"
    );
}

#[test]
fn memory_is_flat_under_where_requests_and_reload_bursts() {
    if in_unit_environment("memory_is_flat_under_where_requests_and_reload_bursts") {
        soak(1000, DEFAULT_PROCESSING_WIDTH, SHORT_MAX_GROWTH_KB);
    }
}

#[test]
#[ignore = "long: a day of frames; run by hand"]
fn memory_is_flat_over_a_long_walk() {
    if !in_unit_environment("memory_is_flat_over_a_long_walk") {
        return;
    }
    let frames = std::env::var("ROOMSENSE_SOAK_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DAY_AT_15_FPS);
    soak(frames, LONG_WIDTH, LONG_MAX_GROWTH_KB);
}
