//! `roomsense eval --site S --queries CSV`: a recorded walk scored against
//! an enrolled site as it is, without training (the demo's building: its
//! site, its walk, and its own enrolment frames as a walk of enrolled
//! routes).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

mod common;

fn eval(site: &std::path::Path, queries: &std::path::Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["eval", "--quiet", "--site"])
        .arg(site)
        .arg("--queries")
        .arg(queries)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The k-NN accuracy of the table's one row, in %.
fn frame_accuracy(report: &str) -> f64 {
    let line = report
        .lines()
        .find(|l| l.starts_with("site "))
        .unwrap_or_else(|| panic!("no site row in:\n{report}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn a_recorded_walk_is_scored_against_the_site_without_training() {
    let dir = tempfile::tempdir().unwrap();
    let (_, site) = common::demo_site_at(dir.path(), 160);
    let building = dir.path().join("building");

    let walk = eval(&site.dir, &building.join("walk.csv"));
    assert!(walk.contains("Table 1: place accuracy"), "{walk}");
    assert!(walk.contains("second visit"), "{walk}");
    assert!(!walk.contains("enrolled route"), "{walk}");
    let walked = frame_accuracy(&walk);
    eprintln!("the demo walk against its site: {walked} % of frames right");
    assert!(walked > 80.0, "the demo walk: {walked} % of frames\n{walk}");

    // The plots: the confusion, and no retrieval sheet (its neighbours would
    // be landmarks, which have no frames in the evaluation to show).
    let plots = dir.path().join("plots");
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["eval", "--quiet", "--site"])
        .arg(&site.dir)
        .arg("--queries")
        .arg(building.join("walk.csv"))
        .arg("--plots")
        .arg(&plots)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(plots.join("confusion_site_knn.png").is_file());
    assert!(!plots.join("retrieval_site.png").exists());

    // The site's own frames: every one is a landmark, so each walk is an
    // enrolled route and every usable frame finds itself.
    let enrolled = eval(&site.dir, &building.join("enroll.csv"));
    assert!(enrolled.contains("enrolled route"), "{enrolled}");
    assert!(!enrolled.contains("second visit"), "{enrolled}");
    assert!(frame_accuracy(&enrolled) > 95.0, "{enrolled}");
}

#[test]
fn a_site_of_buildings_is_evaluated_as_the_daemon_matches_it() {
    let dir = tempfile::tempdir().unwrap();
    let (_, site) = common::demo_site_at(dir.path(), 160);
    let enrol = dir.path().join("building").join("enroll.csv");
    let run = || {
        let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
            .args(["eval", "--quiet", "--site"])
            .arg(&site.dir)
            .arg("--queries")
            .arg(&enrol)
            .output()
            .unwrap();
        assert!(out.status.success());
        let rows: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter(|l| l.starts_with("site ") && l.contains("enrolled route"))
            .map(str::to_owned)
            .collect();
        (rows, String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (whole, log) = run();
    assert!(!whole.is_empty());
    assert!(!log.contains("--buildings:"), "{log}");
    // Each floor its own building: the site's own frames lead by far, are
    // matched one building at a time, and say what the whole site says.
    std::fs::write(
        site.dir.join("buildings.toml"),
        "a = [\"floor1\"]\nb = [\"floor2\"]\n",
    )
    .unwrap();
    let (parted, log) = run();
    let line = log
        .lines()
        .find(|l| l.contains("--buildings:"))
        .unwrap_or_else(|| panic!("{log}"));
    let matched: usize = line
        .split("--buildings: ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(matched > 0, "{line}");
    assert_eq!(parted, whole);
}

#[test]
fn queries_need_a_gallery_or_a_site() {
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["eval", "--queries", "walk.csv"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--gallery") && err.contains("--site"), "{err}");
}
