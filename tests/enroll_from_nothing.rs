//! A helper builds a site from nothing, as on the board: six places of the
//! benchmark tower, each walked once and recorded as an H.264 MP4, enrolled
//! one after the other with `roomsense enroll --video` into a folder that
//! holds no site (no labels CSV, no train-codebook). The first walk trains
//! the model; enrolment trains it again as the site doubles; `landmarks
//! retrain` trains it on every walk at the end. Then a second recording of
//! the same places (the clips' held-out query frames, in another order of
//! time) is replayed with `roomsense replay`: every announcement must be
//! right, and most places must be announced.
//!
//! Needs `../shared/data/ie-tower` (or `$ROOMSENSE_DATA/ie-tower`) and
//! `ffmpeg` with libx264.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use roomsense::dataset::{Dataset, LabelledFrame};

mod common;

/// The building: one clip per place, on six floors, unlike each other.
const CLIPS: [&str; 6] = [
    "b4_auditorium_main_c024",
    "b3_food_corner_c023",
    "f22_cafeteria_main",
    "f17_studyroom_main",
    "b2_open_workspace_c028",
    "f10_central_main",
];

fn roomsense(args: &[&str], dir: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(args)
        .current_dir(dir)
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "roomsense {args:?} failed:\n{text}");
    text
}

fn frames_of<'a>(data: &'a Dataset, clip: &str, split: &str) -> Vec<&'a LabelledFrame> {
    let mut frames: Vec<&LabelledFrame> = data
        .frames
        .iter()
        .filter(|f| f.get("clip") == Some(clip) && f.get("split") == Some(split))
        .collect();
    frames.sort_by_key(|f| f.frame_index());
    frames
}

#[test]
fn a_site_built_from_walks_alone_names_its_places_on_another_walk() {
    let data = Dataset::load(&common::data_dir().join("ie-tower/labels.csv")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let site = dir.join("site");
    let site_arg = site.to_str().unwrap();

    // A site folder that does not exist is not made by a typo.
    let first = frames_of(&data, CLIPS[0], "gallery");
    let paths: Vec<&Path> = first.iter().map(|f| f.path.as_path()).collect();
    let video = common::encode_mp4(&paths, &dir.join("typo.mp4"));
    let place = first[0].get("place").unwrap();
    let refused = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["enroll", "--site", site_arg, "--place", place, "--video"])
        .arg(&video)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--new-place"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(!site.exists());

    // Each place walked once, enrolled as it is walked.
    let mut truth: Vec<(String, usize)> = Vec::new(); // place, walk frames
    let mut walk: Vec<PathBuf> = Vec::new();
    for (i, clip) in CLIPS.iter().enumerate() {
        let gallery = frames_of(&data, clip, "gallery");
        let paths: Vec<&Path> = gallery.iter().map(|f| f.path.as_path()).collect();
        let video = common::encode_mp4(&paths, &dir.join(format!("walk{i}.mp4")));
        let place = gallery[0].get("place").unwrap().to_owned();
        let said = roomsense(
            &[
                "enroll",
                "--site",
                site_arg,
                "--place",
                &place,
                "--new-place",
                "--video",
                video.to_str().unwrap(),
            ],
            dir,
        );
        if i == 0 {
            assert!(said.contains("is a new site"), "{said}");
        }
        if i == 1 {
            // 2 x the first walk's landmarks: trained again on both.
            assert!(said.contains("on 34 frames of 2 recording(s)"), "{said}");
        }
        let query = frames_of(&data, clip, "query");
        truth.push((place, query.len()));
        walk.extend(query.iter().map(|f| f.path.clone()));
    }
    let record = std::fs::read_to_string(site.join("training.toml")).unwrap();
    assert!(record.contains("from_enrolment = true"), "{record}");
    let said = roomsense(&["landmarks", "retrain", "--site", site_arg], dir);
    assert!(said.contains("of 6 recording(s)"), "{said}");
    let undo = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["landmarks", "undo", "--site", site_arg, "--dry-run"])
        .output()
        .unwrap();
    assert!(undo.status.success());

    // Another walk through the same places.
    let paths: Vec<&Path> = walk.iter().map(PathBuf::as_path).collect();
    let replay = common::encode_mp4(&paths, &dir.join("second.mp4"));
    let events = dir.join("events.jsonl");
    roomsense(
        &[
            "replay",
            "--site",
            site_arg,
            "--video",
            replay.to_str().unwrap(),
            "--events",
            events.to_str().unwrap(),
        ],
        dir,
    );
    let place_at = |frame: usize| {
        let mut end = 0;
        truth
            .iter()
            .find(|(_, n)| {
                end += n;
                frame < end
            })
            .map(|(p, _)| p.as_str())
            .unwrap()
    };
    let mut right = Vec::new();
    for line in std::fs::read_to_string(&events).unwrap().lines() {
        let event: serde_json::Value = serde_json::from_str(line).unwrap();
        let kind = event["kind"].as_str().unwrap_or("");
        if event["type"] != "utterance" || !["place", "floor", "area"].contains(&kind) {
            continue;
        }
        let frame = event["frame"].as_u64().unwrap() as usize;
        let said = event["place"].as_str().unwrap_or("");
        let truth = place_at(frame);
        let ok = match said.split_once(':') {
            Some(("area", area)) => truth.rsplit("__").next() == Some(area),
            Some(("floor", floor)) => truth.split("__").next() == Some(floor),
            _ => said == truth,
        };
        assert!(ok, "frame {frame}: said {said:?} in {truth}");
        right.push(truth.to_owned());
    }
    right.dedup();
    assert!(
        right.len() >= 4,
        "only {} of 6 places announced: {right:?}",
        right.len()
    );
}
