//! The barometer through the daemon's whole pipeline, on the demo building
//! (two floors, a hallway on each): a recorded pressure track replayed
//! beside the frames (`replay --pressure`), a live sensor that dies
//! mid-walk, and `enroll --pressure` / `replay --pressure` on the command line.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use roomsense::capture::{BackoffSpec, CaptureError, FrameSource, Speed};
use roomsense::daemon::{self, FrameInput, PressureFeed, RunSpec};
use roomsense::dataset::Dataset;
use roomsense::demo::Building;
use roomsense::enroll::record_floor_heights;
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::frame::{Frame, resize_to_width};
use roomsense::pressure::sim::{Ride, SensorModel, Walk, simulate};
use roomsense::pressure::thread::PressureFactory;
use roomsense::pressure::{
    PressureError, PressureSource, PressureThreadSpec, height_between, read_track, write_track,
};
use roomsense::recognizer::landmarks::Site;

mod common;

struct Fixture {
    _dir: tempfile::TempDir,
    site_dir: PathBuf,
    building: Building,
    frames: Vec<Frame>,
}

/// The demo site, enrolled once for every test here, with floor heights
/// recorded as an enrolment with pressure would: floor 2 is 3.6 m above
/// floor 1.
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (building, mut site) = common::demo_site(dir.path());
        let site_dir = site.dir.clone();
        // Another session's zero: only the difference is kept.
        let session = BTreeMap::from([("floor1".to_owned(), 41.0), ("floor2".to_owned(), 44.6)]);
        record_floor_heights(&mut site, &session).unwrap();
        let frames = building
            .walk
            .iter()
            .enumerate()
            .map(|(i, w)| Frame {
                seq: i as u64,
                captured_at: w.t,
                gray: resize_to_width(&w.image, DEFAULT_PROCESSING_WIDTH),
            })
            .collect();
        Fixture {
            site_dir,
            building,
            frames,
            _dir: dir,
        }
    })
}

fn site() -> Site {
    Site::load(&fixture().site_dir).unwrap()
}

/// The scripted camera: the walk's frames, counting how many it gave.
struct Camera {
    frames: VecDeque<Frame>,
    given: Arc<AtomicUsize>,
}

impl FrameSource for Camera {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        let f = self.frames.pop_front();
        if f.is_some() {
            self.given.fetch_add(1, Ordering::SeqCst);
        }
        Ok(f)
    }

    fn describe(&self) -> String {
        "scripted camera".into()
    }
}

fn run(pressure: PressureFeed, given: Arc<AtomicUsize>) -> Vec<serde_json::Value> {
    let fx = fixture();
    let dir = tempfile::tempdir().unwrap();
    let events = dir.path().join("events.jsonl");
    let mut once = Some(fx.frames.clone());
    let factory = Box::new(move || {
        let frames = once.take().ok_or(CaptureError::NotReopenable {
            what: "scripted camera".into(),
        })?;
        Ok(Box::new(Camera {
            frames: frames.into(),
            given: Arc::clone(&given),
        }) as Box<dyn FrameSource>)
    });
    let mut config = common::replay_config();
    config.capture.backoff = BackoffSpec {
        min: Duration::from_millis(1),
        max: Duration::from_millis(4),
    };
    let summary = daemon::run_blocking(RunSpec {
        config,
        site: roomsense::daemon::SiteInput::Loaded(Box::new(site())),
        source: FrameInput::Factory(factory),
        speed: Speed::Max,
        events: Some(events.clone()),
        wav_dir: None,
        echo: false,
        speech_fallback: true,
        pressure,
        notifier: roomsense::daemon::notify::Notifier::disabled(),
        start_cue: false,
        terminal_keys: false,
    })
    .unwrap();
    assert_eq!(summary.frames, fx.frames.len() as u64);
    std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn of_type<'a>(events: &'a [serde_json::Value], t: &str) -> Vec<&'a serde_json::Value> {
    events.iter().filter(|e| e["type"] == t).collect()
}

/// The walk's frames on floor 2 start here (s).
fn floor2_starts(building: &Building) -> f64 {
    building
        .walk
        .iter()
        .find(|w| w.place.starts_with("floor2"))
        .unwrap()
        .t
        .as_secs_f64()
}

#[test]
fn enrolled_floor_heights_load_relative_to_each_other() {
    let h = site().floor_heights;
    assert_eq!(h.len(), 2, "{h:?}");
    assert!((h["floor2"] - h["floor1"] - 3.6).abs() < 1e-9, "{h:?}");
}

#[test]
fn a_replayed_track_reaches_the_filter_on_the_frames_clock_deterministically() {
    let fx = fixture();
    // Floor 1, then the lift up one storey, arriving as the floor 2 frames start.
    let arrive = floor2_starts(&fx.building);
    let ride = Ride::lift();
    let leave = arrive - ride.duration(3.6);
    let end = fx.building.walk.last().unwrap().t.as_secs_f64() + 1.0;
    let walk = Walk::new(0.0)
        .stay(leave)
        .ride(3.6, ride)
        .stay(end - arrive);
    let sim = simulate(&walk, &SensorModel::default(), 11);
    // Through the sidecar file, as `replay --pressure` reads it.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("walk.pressure.csv");
    write_track(&csv, &sim.samples).unwrap();
    let track = read_track(&csv).unwrap();

    let events = run(PressureFeed::Track(track.clone()), Arc::default());
    let recognitions = of_type(&events, "recognition");
    assert_eq!(recognitions.len(), fx.frames.len());
    assert!(of_type(&events, "pressure").is_empty());
    let zero = track[0].hpa;
    for r in &recognitions {
        let t = r["t"].as_f64().unwrap();
        // The last sample at or before the frame, exactly.
        let due = track.iter().rev().find(|s| s.t <= t).unwrap();
        let want = height_between(zero, due.hpa);
        let got = r["height_m"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-9, "t {t}: {got} vs {want}");
        if t < leave {
            assert!(got.abs() < 0.5, "t {t}: {got}");
        } else if t > arrive {
            assert!((got - 3.6).abs() < 1.2, "t {t}: {got}");
        }
    }

    // The rooms said (place, floor or kind of area: the demo's rooms are
    // each the only one of their kind) are the rooms walked through.
    let truth: Vec<&str> = fx.building.walk.iter().map(|w| w.place.as_str()).collect();
    let right = |named: &str, truth: &str| match named.split_once(':') {
        Some(("floor", f)) => truth.split("__").next() == Some(f),
        Some(("area", a)) => truth.rsplit("__").next() == Some(a),
        _ => named == truth,
    };
    let rooms: Vec<(usize, String)> = of_type(&events, "utterance")
        .iter()
        .filter(|e| e["place"].is_string())
        .map(|e| {
            (
                e["frame"].as_u64().unwrap() as usize,
                e["place"].as_str().unwrap().to_owned(),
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

    // Deterministic: the same again, line for line (but the timings).
    let again = run(PressureFeed::Track(track), Arc::default());
    let strip = |events: &[serde_json::Value]| -> Vec<serde_json::Value> {
        events
            .iter()
            .filter(|e| e["type"] != "speech")
            .map(|e| {
                let mut e = e.clone();
                if let Some(o) = e.as_object_mut() {
                    o.remove("ms");
                }
                e
            })
            .collect()
    };
    assert_eq!(strip(&events), strip(&again));
}

/// Reads 1000 hPa while the camera has given fewer than `until` frames, then
/// fails as an unplugged I2C sensor does.
struct Dying {
    given: Arc<AtomicUsize>,
    until: usize,
}

impl PressureSource for Dying {
    fn read_hpa(&mut self) -> Result<f64, PressureError> {
        if self.given.load(Ordering::SeqCst) < self.until {
            Ok(1000.0)
        } else {
            Err(PressureError::Read {
                path: "/sys/bus/iio/devices/iio:device0/in_pressure_input".into(),
                source: std::io::Error::from_raw_os_error(121), // EREMOTEIO
            })
        }
    }

    fn describe(&self) -> String {
        "dying bmp280".into()
    }
}

#[test]
fn a_sensor_dying_mid_walk_is_reported_once_and_recognition_goes_on_vision_only() {
    let fx = fixture();
    let given = Arc::new(AtomicUsize::new(0));
    let opened = Arc::new(AtomicUsize::new(0));
    let (g, o) = (Arc::clone(&given), Arc::clone(&opened));
    let factory: PressureFactory = Box::new(move || {
        // Opened once; then the device is gone.
        if o.fetch_add(1, Ordering::SeqCst) == 0 {
            Ok(Box::new(Dying {
                given: Arc::clone(&g),
                until: 20,
            }) as Box<dyn PressureSource>)
        } else {
            Err(PressureError::NotFound {
                root: "/sys/bus/iio/devices".into(),
                wanted: "named \"bmp280\"".into(),
                seen: "none".into(),
            })
        }
    });
    let spec = PressureThreadSpec {
        period: Duration::from_millis(1),
        backoff: BackoffSpec {
            min: Duration::from_millis(1),
            max: Duration::from_millis(2),
        },
    };
    let events = run(PressureFeed::Factory(factory, spec), given);
    assert!(opened.load(Ordering::SeqCst) >= 2, "the sensor was retried");
    let pressure = of_type(&events, "pressure");
    assert_eq!(pressure.len(), 1, "{pressure:?}");
    assert_eq!(pressure[0]["status"], "lost");
    assert!(
        pressure[0]["cause"]
            .as_str()
            .unwrap()
            .contains("in_pressure_input"),
        "{}",
        pressure[0]
    );
    // Heights before the loss, none after it; every frame still recognised.
    let lost_at = events.iter().position(|e| e["type"] == "pressure").unwrap();
    let with_height = |range: &[serde_json::Value]| {
        range
            .iter()
            .filter(|e| e["type"] == "recognition" && e.get("height_m").is_some())
            .count()
    };
    assert!(with_height(&events[..lost_at]) > 0);
    assert_eq!(with_height(&events[lost_at..]), 0);
    assert_eq!(of_type(&events, "recognition").len(), fx.frames.len());
    let rooms = of_type(&events, "utterance")
        .iter()
        .filter(|e| e["place"].is_string())
        .count();
    assert!(rooms >= 4, "{rooms}");
}

fn roomsense(args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(args)
        .output()
        .unwrap()
}

/// A copy of the site without its floor heights.
fn bare_site_copy(into: &std::path::Path) -> PathBuf {
    let copy = into.join("site");
    std::fs::create_dir(&copy).unwrap();
    for e in std::fs::read_dir(&fixture().site_dir).unwrap().flatten() {
        let name = e.file_name();
        if name.to_string_lossy().ends_with(".bin") {
            std::fs::copy(e.path(), copy.join(&name)).unwrap();
        }
    }
    copy
}

#[test]
fn enroll_and_replay_with_pressure_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let site_dir = bare_site_copy(dir.path());
    let building = fixture().site_dir.parent().unwrap().join("building");
    let enroll_csv = building.join("enroll.csv");
    // The enrolment clips replayed as a walk (one row a second, walk
    // order); the helper's barometer reads 4 Hz, floor 2 is 3.6 m up.
    let rows = Dataset::load(&enroll_csv).unwrap();
    let order = rows.in_walk_order();
    let mut samples = Vec::new();
    for (i, row) in order.iter().enumerate() {
        let up = if row.get("place").unwrap().starts_with("floor2") {
            3.6
        } else {
            0.0
        };
        for q in 0..4 {
            samples.push(roomsense::pressure::PressureSample {
                t: i as f64 + f64::from(q) * 0.25,
                hpa: roomsense::pressure::pressure_at_hpa(120.0 + up),
            });
        }
    }
    let track = dir.path().join("enroll.pressure.csv");
    write_track(&track, &samples).unwrap();
    let out = roomsense(&[
        "enroll".as_ref(),
        "--site".as_ref(),
        site_dir.as_os_str(),
        "--labels".as_ref(),
        enroll_csv.as_os_str(),
        "--pressure".as_ref(),
        track.as_os_str(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("first floor heights: floor1, floor2"),
        "{stdout}"
    );
    let h = Site::load(&site_dir).unwrap().floor_heights;
    assert!((h["floor2"] - h["floor1"] - 3.6).abs() < 0.01, "{h:?}");

    // Replay the walk with a track: every recognition carries a height.
    let walk_csv = building.join("walk.csv");
    let walk_track = dir.path().join("walk.pressure.csv");
    let flat: Vec<_> = (0..300)
        .map(|i| roomsense::pressure::PressureSample {
            t: f64::from(i) * 0.25,
            hpa: 1000.0,
        })
        .collect();
    write_track(&walk_track, &flat).unwrap();
    let events = dir.path().join("events.jsonl");
    let out = roomsense(&[
        "replay".as_ref(),
        "--site".as_ref(),
        site_dir.as_os_str(),
        "--frames".as_ref(),
        walk_csv.as_os_str(),
        "--pressure".as_ref(),
        walk_track.as_os_str(),
        "--events".as_ref(),
        events.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let recognitions = of_type(&lines, "recognition");
    assert_eq!(recognitions.len(), fixture().frames.len());
    assert!(
        recognitions.iter().all(|r| r["height_m"] == 0.0),
        "{:?}",
        recognitions[0]
    );

    // A bad track is refused before anything runs, naming file and line.
    std::fs::write(&walk_track, "t,hpa\n0,1000\n1,oops\n").unwrap();
    let out = roomsense(&[
        "replay".as_ref(),
        "--site".as_ref(),
        site_dir.as_os_str(),
        "--frames".as_ref(),
        walk_csv.as_os_str(),
        "--pressure".as_ref(),
        walk_track.as_os_str(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("walk.pressure.csv")
            && stderr.contains("line 3")
            && stderr.contains("oops"),
        "{stderr}"
    );
}
