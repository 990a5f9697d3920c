//! The shipped config file and `check-config`.

// Test code: a failed unwrap is the report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use roomsense::config::{RawConfig, load};

fn shipped() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/roomsense.toml")
}

#[test]
fn shipped_config_is_exactly_the_defaults() {
    let config = load(&shipped()).unwrap();
    assert_eq!(config.raw, RawConfig::default());
}

#[test]
fn shipped_config_names_every_key() {
    // Every default key appears in the file (serialised defaults vs the text).
    let text = std::fs::read_to_string(shipped()).unwrap();
    let defaults = toml::to_string(&RawConfig::default()).unwrap();
    for line in defaults.lines() {
        if let Some((key, _)) = line.split_once(" = ") {
            assert!(
                text.lines()
                    .any(|l| l.trim_start().starts_with(&format!("{key} = "))),
                "config/roomsense.toml lacks `{key}`"
            );
        }
    }
}

fn check_config(text: &str) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["check-config", p.to_str().unwrap()])
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

#[test]
fn check_config_accepts_the_shipped_file() {
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["check-config", shipped().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn check_config_names_an_unknown_key_and_its_line() {
    let (ok, out) = check_config("[speech]\nrate = 200\nvolum = 3\n");
    assert!(!ok);
    assert!(out.contains("line 3") && out.contains("volum"), "{out}");
}

#[test]
fn check_config_names_an_out_of_range_value_and_its_line() {
    let (ok, out) = check_config("[decision]\n\nstable_seconds = -2\n");
    assert!(!ok);
    assert!(
        out.contains("decision.stable_seconds") && out.contains("line 3"),
        "{out}"
    );
}
