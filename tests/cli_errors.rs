//! The binary's edges: what a command does when its output, its input or
//! its target is not what it expects. Each case was a bug: a panic on a
//! closed stdout, a replay that "succeeded" without a single frame, a
//! `train-codebook` that trained for minutes before refusing the folder.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::process::{Command, Output, Stdio};

mod common;

fn roomsense(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    // More output than a pipe holds (64 KiB), so the command is still
    // writing whenever the reader goes: the test does not race it.
    let mut tiny = common::tiny_site(dir.path());
    let len = tiny.model.encoder.len();
    for i in 0..2000 {
        let source = format!("{i:0>100}");
        tiny.add("a", None, source, vec![0.25; len]).unwrap();
    }
    tiny.save_landmarks().unwrap();
    let site = dir.path().to_str().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["landmarks", "list", "--all", "--site", site])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away (whether or not the command has written yet).
    drop(child.stdout.take());
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(status.code(), Some(141), "{stderr}");
}

#[test]
fn a_replay_where_no_frame_decodes_fails() {
    let dir = tempfile::tempdir().unwrap();
    let site = dir.path().join("site");
    common::tiny_site(&site);
    let walk = dir.path().join("walk");
    std::fs::create_dir(&walk).unwrap();
    for i in 0..3 {
        std::fs::write(
            walk.join(format!("{i}.jpg")),
            [0xFF, 0xD8, 0xFF, 0x00, 1, 2],
        )
        .unwrap();
    }
    let out = roomsense(&[
        "replay",
        "--site",
        site.to_str().unwrap(),
        "--frames",
        walk.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("no frame"), "{stderr}");
}

#[test]
fn pooled_scores_without_score_files_are_refused_before_reading_anything() {
    let out = roomsense(&["eval", "--data", "/nonexistent/labels.csv", "--pool-scores"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("--pool-scores pools the dumps"), "{stderr}");
}

#[test]
fn train_codebook_refuses_an_existing_site_before_reading_anything() {
    let dir = tempfile::tempdir().unwrap();
    common::tiny_site(dir.path());
    // The labels do not even exist: the refusal comes first.
    let out = roomsense(&[
        "train-codebook",
        "--labels",
        "/nonexistent/labels.csv",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("already holds a site"), "{stderr}");
}

#[test]
fn enroll_refuses_nonsense_durations_and_silent_names_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    common::tiny_site(dir.path());
    let site = dir.path().to_str().unwrap();
    for args in [
        vec!["--place", "c", "--camera", "/dev/null", "--seconds=NaN"],
        vec!["--place", "c", "--camera", "/dev/null", "--seconds=1e300"],
        vec!["--place", "c", "--camera", "/dev/null", "--seconds=-1"],
        vec!["--place", "____", "--images", site],
        vec!["--place", "c", "--name", "", "--images", site],
    ] {
        let mut all = vec!["enroll", "--site", site];
        all.extend_from_slice(&args);
        let out = roomsense(&all);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// Runs `roomsense ARGS` with stderr on a file that `$JOURNAL_STREAM`
/// names, as systemd sets it up, until `until` appears in that file (or
/// the command ends); returns the file's lines.
fn under_journald(dir: &std::path::Path, args: &[&str], until: &str) -> Vec<String> {
    use std::os::unix::fs::MetadataExt;
    let path = dir.join("stderr");
    let stderr = std::fs::File::create(&path).unwrap();
    let meta = stderr.metadata().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(args)
        .env_remove("RUST_LOG")
        .env("JOURNAL_STREAM", format!("{}:{}", meta.dev(), meta.ino()))
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(&path).unwrap();
        let ended = child.try_wait().unwrap().is_some();
        if text.contains(until) || ended || std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return std::fs::read_to_string(&path)
                .unwrap()
                .lines()
                .map(str::to_owned)
                .collect();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn under_journald_every_line_carries_its_priority() {
    // Found in the systemd VM: without prefixes journald filed every line,
    // warnings included, at info, and `journalctl -p warning` showed nothing.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("roomsense.toml");
    std::fs::write(
        &config,
        format!(
            "[site]\npath = \"{}\"\n[speech]\nbackend = \"log\"\n[daemon]\ncontrol_socket = \"\"\n[pressure]\nenabled = \"off\"\n",
            dir.path().join("no-site").display()
        ),
    )
    .unwrap();
    let config = config.to_str().unwrap();
    let lines = under_journald(
        dir.path(),
        &["run", "--config", config],
        "No places are enrolled",
    );
    let waiting = lines.iter().find(|l| l.contains("no places are enrolled"));
    assert!(waiting.is_some_and(|l| l.starts_with("<4>")), "{lines:#?}");
    let said = lines.iter().find(|l| l.contains("No places are enrolled"));
    assert!(said.is_some_and(|l| l.starts_with("<6>")), "{lines:#?}");
    let prefixed = |l: &&String| l.len() > 3 && l.starts_with('<') && &l[2..3] == ">";
    assert!(lines.iter().all(|l| prefixed(&l)), "{lines:#?}");

    // The fatal error main prints is an error to journald too.
    let lines = under_journald(dir.path(), &["check-config", "/nonexistent.toml"], "\u{0}");
    assert!(
        lines.iter().any(|l| l.starts_with("<3>roomsense: error:")),
        "{lines:#?}"
    );
}

#[test]
fn a_stale_journal_stream_is_not_followed() {
    // A child that inherited $JOURNAL_STREAM but writes elsewhere prints
    // plain lines (systemd.exec(5)).
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["check-config", "/nonexistent.toml"])
        .env("JOURNAL_STREAM", "1:1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.starts_with("roomsense: error:"), "{stderr}");
}

#[test]
fn a_typo_in_the_place_is_refused_with_the_nearest_name_and_no_work_done() {
    let dir = tempfile::tempdir().unwrap();
    let mut tiny = common::tiny_site(dir.path());
    let len = tiny.model.encoder.len();
    tiny.add("floor10__hallway", None, "h1".into(), vec![0.25; len])
        .unwrap();
    tiny.save_landmarks().unwrap();
    let site = dir.path().to_str().unwrap();
    let enroll = |extra: &[&str]| {
        let mut args = vec!["enroll", "--site", site, "--place", "floor10__hallwya"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--images", "/nonexistent"]);
        roomsense(&args)
    };
    // The frames do not exist: the refusal comes before anything is read.
    let out = enroll(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("no place \"floor10__hallwya\"")
            && stderr.contains("did you mean floor10__hallway?")
            && stderr.contains("--new-place"),
        "{stderr}"
    );
    // With --new-place the same name is taken (and fails only on the frames).
    let out = enroll(&["--new-place"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(!stderr.contains("did you mean"), "{stderr}");
    assert!(stderr.contains("/nonexistent"), "{stderr}");
}

#[test]
fn remove_matches_a_source_whole_not_a_part_of_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut tiny = common::tiny_site(dir.path());
    let len = tiny.model.encoder.len();
    for line in [1, 10, 11, 16] {
        tiny.add("c", None, format!("fullgal.csv:{line}"), vec![0.25; len])
            .unwrap();
    }
    tiny.save_landmarks().unwrap();
    let site = dir.path().to_str().unwrap();
    let remove = |source: &str| {
        roomsense(&[
            "landmarks",
            "remove",
            "--site",
            site,
            "--place",
            "c",
            "--source",
            source,
        ])
    };
    let out = remove("fullgal.csv:1");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("removed 1 landmarks"));
    let out = remove("fullgal");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("matched whole") && stderr.contains("fullgal.csv"),
        "{stderr}"
    );
    let out = remove("fullgal.csv");
    assert!(String::from_utf8_lossy(&out.stdout).contains("removed 3 landmarks"));
}

#[test]
fn a_place_is_renamed_in_one_language_and_a_wrong_language_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let site = dir.path().join("site");
    common::tiny_site(&site);
    let rename = |language: &str| {
        Command::new(env!("CARGO_BIN_EXE_roomsense"))
            .args(["landmarks", "rename", "--site"])
            .arg(&site)
            .args([
                "--place",
                "a",
                "--name",
                "la sala A",
                "--language",
                language,
            ])
            .output()
            .unwrap()
    };
    let out = rename("es");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let loaded = roomsense::recognizer::landmarks::Site::load(&site).unwrap();
    assert_eq!(loaded.names.get("es", "a"), Some("la sala A"));
    // The place's own name is untouched: other languages keep it.
    assert_eq!(loaded.places[0].spoken, "a");
    let out = rename("klingon");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not a shipped language (en, es, de, fr)"),
        "{err}"
    );
}

#[test]
fn a_dry_run_changes_nothing_and_undo_restores_each_edit_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let site = dir.path().join("site");
    common::tiny_site(&site);
    let roomsense = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
            .args(args)
            .arg("--site")
            .arg(&site)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        (out.status.success(), text)
    };
    let state = || {
        let s = roomsense::recognizer::landmarks::Site::load(&site).unwrap();
        (
            s.places
                .iter()
                .map(|p| p.spoken.clone())
                .collect::<Vec<_>>(),
            s.landmarks.len(),
            s.names,
        )
    };
    let start = state();
    let bytes = std::fs::read(site.join("landmarks.bin")).unwrap();
    for dry in [
        &["landmarks", "remove", "--place", "a", "--dry-run"][..],
        &[
            "landmarks",
            "rename",
            "--place",
            "a",
            "--name",
            "A",
            "--dry-run",
        ],
        &[
            "landmarks",
            "rename",
            "--place",
            "a",
            "--name",
            "A",
            "--language",
            "de",
            "--dry-run",
        ],
    ] {
        let (ok, text) = roomsense(dry);
        assert!(ok && text.starts_with("dry run: "), "{text}");
    }
    assert_eq!(std::fs::read(site.join("landmarks.bin")).unwrap(), bytes);
    assert!(!site.join("names.toml").exists() && !site.join("history").exists());

    assert!(roomsense(&["landmarks", "rename", "--place", "a", "--name", "A"]).0);
    // Appended to the journal: landmarks.bin is not written again.
    assert_eq!(std::fs::read(site.join("landmarks.bin")).unwrap(), bytes);
    assert!(site.join("landmarks.journal").is_file());
    let renamed = state();
    assert!(roomsense(&["landmarks", "remove", "--place", "b"]).0);
    assert_eq!(state().1, 2);
    let (ok, text) = roomsense(&["landmarks", "history"]);
    assert!(
        ok && text.contains("1.") && text.contains("landmarks remove"),
        "{text}"
    );
    let (ok, text) = roomsense(&["landmarks", "undo"]);
    assert!(ok && text.starts_with("undid `landmarks remove"), "{text}");
    assert_eq!(state(), renamed);
    assert!(roomsense(&["landmarks", "undo"]).0);
    assert_eq!(state(), start);
    assert_eq!(std::fs::read(site.join("landmarks.bin")).unwrap(), bytes);
    assert!(!site.join("landmarks.journal").exists());
    let (ok, text) = roomsense(&["landmarks", "undo"]);
    assert!(!ok && text.contains("nothing to undo"), "{text}");
}

#[test]
fn landmarks_check_ends_in_a_summary_draws_its_plot_and_names_an_unwritable_one() {
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    let mut tiny = common::tiny_site(&site_dir);
    let len = tiny.model.encoder.len();
    // Two hallways alike but for their last value, each walked twice.
    for (place, walk, last) in [
        ("floor2__hallway", "h1", 0.5),
        ("floor2__hallway", "h2", 0.8),
        ("floor1__hallway", "k1", 0.55),
        ("floor1__hallway", "k2", 0.85),
    ] {
        let mut d: Vec<f32> = (0..len).map(|i| (i % 3) as f32).collect();
        d[len - 1] = last;
        tiny.add(place, None, walk.into(), d).unwrap();
    }
    tiny.save_landmarks().unwrap();
    let site = site_dir.to_str().unwrap();
    let png = dir.path().join("check.png");
    let out = roomsense(&[
        "landmarks",
        "check",
        "--site",
        site,
        "--plot",
        png.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let last: Vec<&str> = stdout.lines().rev().take(2).collect();
    assert!(
        last[1].starts_with("summary: weakest ") && last[1].contains("most alike floors"),
        "{stdout}"
    );
    assert_eq!(last[0], format!("wrote {}", png.display()));
    let plot = image::open(&png).unwrap();
    assert!(plot.width() > 100 && plot.height() > 100);

    let nowhere = dir.path().join("missing/check.png");
    let out = roomsense(&[
        "landmarks",
        "check",
        "--site",
        site,
        "--plot",
        nowhere.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("cannot write plot") && stderr.contains(&*nowhere.to_string_lossy()),
        "{stderr}"
    );
}
