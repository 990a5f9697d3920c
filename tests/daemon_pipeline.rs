//! The whole daemon pipeline (capture thread, recognizer thread, decision,
//! speech stage, events file) on the demo building, fed by a camera that
//! goes away mid-walk and comes back, with dark and covered frames in the
//! stream. Checks what a user would hear: the rooms, "Camera lost" and
//! "Camera back" once each, and never a room named from a frame that shows
//! nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use image::GrayImage;
use roomsense::capture::{BackoffSpec, CaptureError, FrameSource, Speed};
use roomsense::daemon::{self, FrameInput, RunSpec};
use roomsense::demo::WalkFrame;
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::frame::{Frame, resize_to_width};

/// Frames of the walk the camera delivers before it is unplugged.
mod common;

const BEFORE_UNPLUG: usize = 25;

/// One opening of the fake camera: frames until the script says unplug.
struct Camera {
    frames: VecDeque<Frame>,
    unplug_at_end: bool,
}

impl FrameSource for Camera {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        match self.frames.pop_front() {
            Some(f) => Ok(Some(f)),
            None if self.unplug_at_end => Err(CaptureError::Stream {
                device: "/dev/video0".into(),
                source: std::io::Error::from_raw_os_error(19), // ENODEV
            }),
            None => Ok(None),
        }
    }

    fn describe(&self) -> String {
        "scripted camera".into()
    }
}

/// Run the daemon on the scripted camera at full speed, with no control
/// socket. With `wearer` (a wearer's settings file) the start cue is said,
/// as the service says it; without, no machine's own settings are read.
fn run_walk(
    site: roomsense::recognizer::landmarks::Site,
    factory: roomsense::capture::SourceFactory,
    events: &std::path::Path,
    wearer: Option<std::path::PathBuf>,
) -> daemon::RunSummary {
    let mut config = common::replay_config();
    let start_cue = wearer.is_some();
    config.daemon.wearer_settings = wearer;
    config.capture.backoff = BackoffSpec {
        min: Duration::from_millis(1),
        max: Duration::from_millis(4),
    };
    daemon::run_blocking(RunSpec {
        config,
        site: roomsense::daemon::SiteInput::Loaded(Box::new(site)),
        source: FrameInput::Factory(factory),
        speed: Speed::Max,
        events: Some(events.to_owned()),
        wav_dir: None,
        echo: false,
        speech_fallback: true,
        pressure: daemon::PressureFeed::None,
        notifier: roomsense::daemon::notify::Notifier::disabled(),
        start_cue,
        terminal_keys: false,
    })
    .unwrap()
}

fn frame(seq: usize, w: &WalkFrame, gray: GrayImage) -> Frame {
    Frame {
        seq: seq as u64,
        captured_at: w.t,
        gray,
    }
}

#[test]
fn a_camera_lost_mid_walk_is_said_once_each_way_and_dark_frames_name_no_room() {
    let dir = tempfile::tempdir().unwrap();
    // The demo's site: its descriptor and enrolment, as `roomsense demo` makes it.
    let (building, site) = common::demo_site(dir.path());

    // The walk at the processing width; the frames after the unplug are
    // dimmed to near black for a few seconds (a lamp goes out).
    let mut frames: Vec<Frame> = building
        .walk
        .iter()
        .enumerate()
        .map(|(i, w)| frame(i, w, resize_to_width(&w.image, DEFAULT_PROCESSING_WIDTH)))
        .collect();
    let dark = BEFORE_UNPLUG..BEFORE_UNPLUG + 3;
    for f in &mut frames[dark.clone()] {
        f.gray.pixels_mut().for_each(|p| p.0[0] /= 12);
    }
    let covered: Vec<usize> = building
        .walk
        .iter()
        .enumerate()
        .filter(|(_, w)| w.covered)
        .map(|(i, _)| i)
        .collect();
    assert!(!covered.is_empty(), "the demo walk covers the lens");

    // Opening 1: the first part, then ENODEV. Opening 2: the device is not
    // there yet. Opening 3: the rest of the walk.
    let openings = Arc::new(Mutex::new(0usize));
    let mut parts = VecDeque::from([
        frames[..BEFORE_UNPLUG].to_vec(),
        frames[BEFORE_UNPLUG..].to_vec(),
    ]);
    let count = Arc::clone(&openings);
    let factory = Box::new(move || {
        let mut n = count.lock().unwrap();
        *n += 1;
        if *n == 2 {
            return Err(CaptureError::DeviceMissing {
                device: "/dev/video0".into(),
                source: std::io::ErrorKind::NotFound.into(),
            });
        }
        let frames = parts.pop_front().unwrap_or_default();
        let unplug_at_end = !parts.is_empty();
        Ok(Box::new(Camera {
            frames: frames.into(),
            unplug_at_end,
        }) as Box<dyn FrameSource>)
    });

    let events_path = dir.path().join("events.jsonl");
    let summary = run_walk(site, factory, &events_path, None);
    assert_eq!(*openings.lock().unwrap(), 3);
    assert_eq!(summary.frames, frames.len() as u64);

    let events: Vec<serde_json::Value> = std::fs::read_to_string(&events_path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let of_type = |t: &'static str| events.iter().filter(move |e| e["type"] == t);

    // Camera lost, then back, each once, and said in that order.
    let capture: Vec<&str> = of_type("capture")
        .map(|e| e["status"].as_str().unwrap())
        .collect();
    assert_eq!(capture, ["lost", "back"], "{capture:?}");
    let kinds: Vec<&str> = of_type("utterance")
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    let lost = kinds
        .iter()
        .position(|k| *k == "camera-lost")
        .expect("camera lost said");
    let back = kinds
        .iter()
        .position(|k| *k == "camera-back")
        .expect("camera back said");
    assert!(lost < back, "{kinds:?}");
    assert_eq!(kinds.iter().filter(|k| **k == "camera-lost").count(), 1);
    assert_eq!(kinds.iter().filter(|k| **k == "camera-back").count(), 1);
    assert!(
        lost > 0,
        "a room was said before the camera went: {kinds:?}"
    );

    // Frames that show nothing are never matched to a room.
    let recognitions: Vec<&serde_json::Value> = of_type("recognition").collect();
    assert_eq!(recognitions.len(), frames.len());
    for r in &recognitions {
        let i = r["frame"].as_u64().unwrap() as usize;
        if dark.contains(&i) || covered.contains(&i) {
            assert_ne!(r["quality"], "ok", "frame {i}: {r}");
            assert!(r["place"].is_null(), "frame {i}: {r}");
        }
    }

    // And the rooms said (the place, its floor or its kind of area: the
    // demo's rooms are each the only one of their kind, which tells the
    // kind of area but not the floor) are the rooms walked through.
    let truth: Vec<&str> = building.walk.iter().map(|w| w.place.as_str()).collect();
    let right = |named: &str, truth: &str| match named.split_once(':') {
        Some(("floor", f)) => truth.split("__").next() == Some(f),
        Some(("area", a)) => truth.rsplit("__").next() == Some(a),
        _ => named == truth,
    };
    let rooms: Vec<(usize, &str)> = of_type("utterance")
        .filter(|e| e["place"].is_string())
        .map(|e| {
            (
                e["frame"].as_u64().unwrap() as usize,
                e["place"].as_str().unwrap(),
            )
        })
        .collect();
    assert!(rooms.len() >= 4, "{rooms:?}");
    for (i, place) in &rooms {
        assert!(
            right(place, truth[*i]),
            "frame {i}: said {place}, truth {}",
            truth[*i]
        );
    }
}

#[test]
fn paused_announcements_name_no_room_but_the_camera_is_still_said() {
    let dir = tempfile::tempdir().unwrap();
    let (building, site) = common::demo_site(dir.path());
    let frames: Vec<Frame> = building
        .walk
        .iter()
        .enumerate()
        .map(|(i, w)| frame(i, w, resize_to_width(&w.image, DEFAULT_PROCESSING_WIDTH)))
        .collect();
    // The wearer paused announcements before this start (a meeting).
    let wearer = dir.path().join("wearer.toml");
    std::fs::write(&wearer, "rate = 160\nvolume = 100\npaused = true\n").unwrap();
    let mut parts = VecDeque::from([
        frames[..BEFORE_UNPLUG].to_vec(),
        frames[BEFORE_UNPLUG..].to_vec(),
    ]);
    let factory = Box::new(move || {
        let frames = parts.pop_front().unwrap_or_default();
        let unplug_at_end = !parts.is_empty();
        Ok(Box::new(Camera {
            frames: frames.into(),
            unplug_at_end,
        }) as Box<dyn FrameSource>)
    });
    let events_path = dir.path().join("events.jsonl");
    let summary = run_walk(site, factory, &events_path, Some(wearer));
    assert_eq!(summary.frames, frames.len() as u64);
    let kinds: Vec<String> = std::fs::read_to_string(&events_path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["type"] == "utterance")
        .map(|e| e["kind"].as_str().unwrap().to_owned())
        .collect();
    // The same walk unpaused names at least four rooms (the test above).
    assert_eq!(kinds, ["paused", "camera-lost", "camera-back"], "{kinds:?}");
}
