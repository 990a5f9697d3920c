//! `roomsense landmarks retrain` on a site of `train-codebook` (the demo's,
//! enrolled from a labels CSV): its descriptor is kept, and trained again on
//! the same frames it gives the same model and the same landmarks, so
//! re-reading every landmark's frame from its source is exact.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

use roomsense::recognizer::landmarks::Site;

mod common;

#[test]
fn retraining_on_the_same_frames_gives_the_same_site() {
    let dir = tempfile::tempdir().unwrap();
    let (_, made) = common::demo_site_at(dir.path(), 160);
    // As the store gives it back (what the command reads).
    let before = Site::load(&made.dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_roomsense"))
        .args(["landmarks", "retrain", "--site"])
        .arg(&before.dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("of 1 recording(s)"), "{text}");
    let after = Site::load(&before.dir).unwrap();
    assert_eq!(after.model.encoder.spec(), before.model.encoder.spec());
    assert_eq!(after.model.fingerprint(), before.model.fingerprint());
    assert_eq!(after.landmarks.len(), before.landmarks.len());
    for (a, b) in after.landmarks.iter().zip(&before.landmarks) {
        assert_eq!(a.source, b.source);
        assert_eq!(a.descriptor, b.descriptor, "{}", a.source);
    }
    let record = std::fs::read_to_string(before.dir.join("training.toml")).unwrap();
    assert!(record.contains("from_enrolment = false"), "{record}");
}
