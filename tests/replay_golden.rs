//! Walks through real places of the benchmark tower, encoded as an H.264 MP4
//! with ffmpeg (as a phone would record it), replayed through the daemon's
//! whole pipeline with the shipped decision defaults:
//!
//! - a second visit: three places walked again, the site enrolled from
//!   *other* clips of the same floors;
//! - an unenrolled floor: floor 12's lift lobby, hallway and stairs, against
//!   a site of seven other floors including its alike neighbours 11 and 13.
//!   No place and no floor may be named there.
//!
//! The announcements must match the golden files `tests/data/replay/*.golden.jsonl`;
//! `REGENERATE=1` rewrites them.
//!
//! Needs `../shared/data/ie-tower` (or `$ROOMSENSE_DATA/ie-tower`) and
//! `ffmpeg` with libx264; fails, saying which, when either is missing.

// Test code: a failed unwrap is the report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use roomsense::capture::{SourceKind, Speed};
use roomsense::daemon::{FrameInput, RunSpec, run_blocking};
use roomsense::dataset::{Dataset, LabelledFrame};
use roomsense::enroll::{TrainSpec, enroll_labels, train_model};
use roomsense::features::codebook::KmeansOptions;
use roomsense::features::daemon_default;
use roomsense::features::dsift::DsiftOptions;
use roomsense::recognizer::landmarks::Site;
use roomsense::recognizer::quality::QualitySpec;

/// One golden walk: the floors the site covers (enough frames for the
/// default descriptor's 512-dimensional whitening; the walk's own clips are
/// never enrolled) and the clips walked, in order.
struct Case {
    golden: &'static str,
    floors: &'static [&'static str],
    walk: &'static [&'static str],
}

/// Held while a daemon runs (the tests of this file run in parallel).
static SPEECH: std::sync::Mutex<()> = std::sync::Mutex::new(());

const SECOND_VISIT: Case = Case {
    golden: "walk.golden.jsonl",
    floors: &[
        "floor4", "floor9", "floor10", "floor12", "floor14", "floor16", "floor18", "floor22",
    ],
    walk: &["f14_hallway_left", "f22_central_main", "f18_hallway_alt"],
};

const UNENROLLED_FLOOR: Case = Case {
    golden: "unenrolled.golden.jsonl",
    floors: &[
        "floor4", "floor9", "floor10", "floor11", "floor13", "floor14", "floor16", "floor18",
    ],
    walk: &["f12_elevator_main", "f12_hallway_left", "f12_stairs_back"],
};

mod common;
use common::data_dir;

fn write_csv(path: &Path, rows: &[&LabelledFrame]) {
    let mut w = csv::Writer::from_path(path).unwrap();
    w.write_record(["path", "place", "clip", "frame"]).unwrap();
    for r in rows {
        w.write_record([
            r.path.to_str().unwrap(),
            r.get("place").unwrap(),
            r.get("clip").unwrap(),
            r.get("frame").unwrap(),
        ])
        .unwrap();
    }
    w.flush().unwrap();
}

#[test]
fn a_second_visit_says_the_golden_announcements() {
    let said = replay_case(&SECOND_VISIT);
    assert!(!said.is_empty());
}

#[test]
fn a_walk_through_an_unenrolled_floor_names_no_place_and_no_floor() {
    let said = replay_case(&UNENROLLED_FLOOR);
    for s in &said {
        let place = s["place"].as_str();
        assert!(
            place.is_none_or(|p| p.starts_with("area:")),
            "named a place or a floor on a floor nobody enrolled: {s}"
        );
    }
}

/// Replay `case` and compare its announcements with the golden file;
/// returns them.
fn replay_case(case: &Case) -> Vec<serde_json::Value> {
    let data = Dataset::load(&data_dir().join("ie-tower/labels.csv")).unwrap();
    let on_floors = |f: &&LabelledFrame| case.floors.contains(&f.get("floor").unwrap_or(""));
    let enrolled: Vec<&LabelledFrame> = data
        .frames
        .iter()
        .filter(on_floors)
        .filter(|f| !case.walk.contains(&f.get("clip").unwrap_or("")))
        .collect();
    let walk: Vec<&LabelledFrame> = case
        .walk
        .iter()
        .flat_map(|clip| {
            let mut frames: Vec<&LabelledFrame> = data
                .frames
                .iter()
                .filter(|f| f.get("clip") == Some(*clip))
                .collect();
            frames.sort_by_key(|f| f.frame_index());
            frames
        })
        .collect();

    let tmp = tempfile::tempdir().unwrap();
    let site_csv = tmp.path().join("site.csv");
    write_csv(&site_csv, &enrolled);
    let site_data = Dataset::load(&site_csv).unwrap();
    let spec = TrainSpec {
        descriptor: daemon_default(),
        processing_width: roomsense::features::DEFAULT_PROCESSING_WIDTH,
        dsift: DsiftOptions::default().validate().unwrap(),
        kmeans: KmeansOptions::default(),
        sample: 60_000,
    };
    let model = train_model(&site_data, &spec, &roomsense::eval::Quiet).unwrap();
    let mut site = Site::create(&tmp.path().join("site"), model, false).unwrap();
    enroll_labels(
        &mut site,
        &site_data,
        "place",
        &QualitySpec::default(),
        &roomsense::eval::Quiet,
    )
    .unwrap();
    site.save_landmarks().unwrap();
    let site = Site::load(&tmp.path().join("site")).unwrap();

    let paths: Vec<&Path> = walk.iter().map(|f| f.path.as_path()).collect();
    let video = common::encode_mp4(&paths, &tmp.path().join("walk.mp4"));
    let (summary, lines) = replay(
        site,
        SourceKind::Video(video),
        common::replay_config(),
        &tmp.path().join("mp4"),
    );
    assert_eq!(
        summary.frames as usize,
        walk.len(),
        "every frame of the walk is recognised"
    );
    let said = utterances(&lines);
    let recognitions = lines.iter().filter(|l| l["type"] == "recognition").count();
    assert_eq!(recognitions, walk.len());
    same_when_every_picture_comes_twice(&tmp.path().join("site"), &paths, tmp.path());

    // What the walk's truth makes of them (printed for the notes).
    let truth: Vec<&str> = walk.iter().map(|f| f.get("place").unwrap()).collect();
    report(&lines, &truth);

    let golden = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/replay")
        .join(case.golden);
    let got: String = said.iter().map(|s| s.to_string() + "\n").collect();
    if std::env::var_os("REGENERATE").is_some() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, &got).unwrap();
    }
    let want = std::fs::read_to_string(&golden)
        .unwrap_or_else(|_| panic!("no golden file {}; run with REGENERATE=1", golden.display()));
    assert_eq!(
        got,
        want,
        "announcements differ from {} (REGENERATE=1 rewrites it)",
        golden.display()
    );
    said
}

/// Replays `source` against `site` through the daemon (real espeak-ng
/// synthesis into WAV files under `out`; no sound card needed); returns the
/// summary and the events, one JSON object a line.
fn replay(
    site: Site,
    source: SourceKind,
    mut config: roomsense::config::Config,
    out: &Path,
) -> (roomsense::daemon::RunSummary, Vec<serde_json::Value>) {
    config.speech.audio_device = "null".into();
    std::fs::create_dir_all(out).unwrap();
    let events = out.join("events.jsonl");
    let wav_dir = out.join("wav");
    // espeak-ng's state is per process: one daemon speaks at a time.
    let speech = SPEECH.lock().unwrap_or_else(|e| e.into_inner());
    let summary = run_blocking(RunSpec {
        config,
        site: roomsense::daemon::SiteInput::Loaded(Box::new(site)),
        source: FrameInput::Kind(source),
        speed: Speed::Max,
        events: Some(events.clone()),
        wav_dir: Some(wav_dir.clone()),
        echo: false,
        speech_fallback: false,
        pressure: roomsense::daemon::PressureFeed::None,
        notifier: roomsense::daemon::notify::Notifier::disabled(),
        start_cue: false,
        terminal_keys: false,
    })
    .unwrap();
    drop(speech);
    let text = std::fs::read_to_string(&events).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let spoken = lines
        .iter()
        .filter(|l| l["type"] == "speech" && l["outcome"] == "spoken")
        .count();
    let wavs = std::fs::read_dir(&wav_dir).map(|d| d.count()).unwrap_or(0);
    assert_eq!(wavs, spoken, "one WAV per spoken announcement");
    (summary, lines)
}

/// The announcements, as decided (deterministic).
fn utterances(lines: &[serde_json::Value]) -> Vec<serde_json::Value> {
    lines
        .iter()
        .filter(|l| l["type"] == "utterance")
        .map(|l| serde_json::json!({"frame": l["frame"], "place": l["place"], "text": l["text"]}))
        .collect()
}

/// A camera faster than recognition, a stalled sensor or an emulated board
/// hands the recognizer the same picture again. Each walk picture twice,
/// a second apart, must say what each once, two seconds apart, says: the
/// repeat is no observation. (Counted as two, it named floor 10 during
/// floor 22 on arm64 under emulation.)
fn same_when_every_picture_comes_twice(site_dir: &Path, pictures: &[&Path], tmp: &Path) {
    let folder = |name: &str, copies: usize| {
        let dir = tmp.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for (i, p) in pictures.iter().enumerate() {
            for c in 0..copies {
                std::os::unix::fs::symlink(p, dir.join(format!("{:05}.jpg", i * copies + c)))
                    .unwrap();
            }
        }
        SourceKind::Folder(dir)
    };
    // Two seconds a picture: the emulated board took 1-4.5 s a frame.
    let mut config = common::replay_config();
    config.capture.image_interval = std::time::Duration::from_secs(2);
    let (once, once_lines) = replay(
        Site::load(site_dir).unwrap(),
        folder("once", 1),
        config.clone(),
        &tmp.join("once-out"),
    );
    config.capture.image_interval = std::time::Duration::from_secs(1);
    let (twice, twice_lines) = replay(
        Site::load(site_dir).unwrap(),
        folder("twice", 2),
        config,
        &tmp.join("twice-out"),
    );
    assert_eq!(once.repeated_frames, 0);
    assert_eq!(twice.repeated_frames as usize, pictures.len());
    let said = |lines: &[serde_json::Value], copies: u64| -> Vec<serde_json::Value> {
        utterances(lines)
            .into_iter()
            .map(|mut u| {
                if let Some(f) = u["frame"].as_u64() {
                    u["frame"] = (f / copies).into();
                }
                u
            })
            .collect()
    };
    let (once_said, twice_said) = (said(&once_lines, 1), said(&twice_lines, 2));
    assert!(!once_said.is_empty());
    assert_eq!(
        twice_said, once_said,
        "each picture twice said otherwise than once"
    );
}

/// Print how right the announcements were: counted per announcement and per
/// frame (the last announcement naming the truth), at the exact-place level
/// and at any level (floor or kind of area).
fn report(lines: &[serde_json::Value], truth: &[&str]) {
    let right = |named: &str, t: &str| -> bool {
        match named.split_once(':') {
            Some(("floor", f)) => t.split("__").next() == Some(f),
            Some(("area", a)) => t.rsplit("__").next() == Some(a),
            _ => named == t,
        }
    };
    let (mut named, mut right_named, mut exact, mut right_exact) = (0, 0, 0, 0);
    let mut last: Option<String> = None;
    let (mut cov_exact, mut cov_any) = (0, 0);
    let mut ms = Vec::new();
    for l in lines {
        match l["type"].as_str() {
            Some("utterance") => {
                let frame = l["frame"].as_u64().unwrap_or(0) as usize;
                if let Some(p) = l["place"].as_str() {
                    named += 1;
                    right_named += usize::from(right(p, truth[frame]));
                    if !p.contains(':') {
                        exact += 1;
                        right_exact += usize::from(p == truth[frame]);
                    }
                    last = Some(p.to_owned());
                } else if l["kind"] == "unsure" {
                    last = None;
                }
            }
            Some("recognition") => {
                let frame = l["frame"].as_u64().unwrap_or(0) as usize;
                ms.push(l["ms"].as_f64().unwrap_or(0.0));
                if let Some(p) = &last {
                    cov_exact += usize::from(p == truth[frame]);
                    cov_any += usize::from(right(p, truth[frame]));
                }
            }
            _ => {}
        }
    }
    ms.sort_by(f64::total_cmp);
    println!(
        "walk of {} frames: {right_named}/{named} announcements right ({right_exact}/{exact} exact places); \
         right place announced for {cov_exact} frames, right at some level for {cov_any}; \
         recognition {:.1} ms per frame (median)",
        truth.len(),
        ms.get(ms.len() / 2).copied().unwrap_or(0.0)
    );
}
