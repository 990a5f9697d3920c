//! The demo building as `roomsense demo` uses it: generated in memory,
//! written as JPEG files and labels CSVs that the data set loader reads.
//!
//! Set `ROOMSENSE_DEMO_OUT=DIR` to keep the default building in DIR (for
//! looking at it, or running `roomsense eval` on it), and
//! `ROOMSENSE_DEMO_SEED=N` to keep the building of another seed instead.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::OnceLock;

use roomsense::dataset::Dataset;
use roomsense::demo::{
    Building, BuildingSpec, PANORAMA_HEIGHT, PANORAMA_WIDTH, VIEW_HEIGHT, VIEW_WIDTH, generate,
    write,
};
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::frame::resize_to_width;
use roomsense::recognizer::landmarks::Level;
use roomsense::recognizer::quality::{DEFAULT_DARK_MEAN, FrameQuality, QualitySpec, assess};

/// The default building, generated once for all tests of this file.
fn default_building() -> &'static Building {
    static B: OnceLock<Building> = OnceLock::new();
    B.get_or_init(|| generate(&BuildingSpec::default()).unwrap())
}

fn mean_luma(img: &image::GrayImage) -> f64 {
    img.as_raw().iter().map(|&p| f64::from(p)).sum::<f64>() / img.as_raw().len() as f64
}

#[test]
fn the_same_seed_gives_the_same_building() {
    let a = default_building();
    let b = generate(&BuildingSpec::default()).unwrap();
    for (x, y) in a.rooms.iter().zip(&b.rooms) {
        assert_eq!(x.panorama, y.panorama, "{}", x.label);
    }
    for (x, y) in a.enrolment.iter().zip(&b.enrolment) {
        assert_eq!(x.image, y.image);
    }
    for (x, y) in a.walk.iter().zip(&b.walk) {
        assert_eq!((x.t, &x.place, &x.image), (y.t, &y.place, &y.image));
    }
}

#[test]
fn another_seed_gives_another_building() {
    let spec = BuildingSpec {
        seed: BuildingSpec::default().seed + 1,
        enroll_views_per_room: 1,
        walk_frames_per_room: 1,
        ..BuildingSpec::default()
    };
    let other = generate(&spec).unwrap();
    for (x, y) in default_building().rooms.iter().zip(&other.rooms) {
        assert_eq!(x.label, y.label);
        assert_ne!(x.panorama, y.panorama, "{}", x.label);
    }
}

#[test]
fn sizes_and_counts_follow_the_spec() {
    let spec = BuildingSpec::default();
    let b = default_building();
    assert_eq!(b.rooms.len(), spec.rooms.len());
    assert_eq!(
        b.enrolment.len(),
        spec.rooms.len() * spec.enroll_views_per_room
    );
    assert_eq!(
        b.walk.len(),
        spec.route.len() * spec.walk_frames_per_room + spec.covered_frames
    );
    for r in &b.rooms {
        assert_eq!(r.panorama.dimensions(), (PANORAMA_WIDTH, PANORAMA_HEIGHT));
    }
    let views = b.enrolment.iter().map(|v| &v.image);
    for img in views.chain(b.walk.iter().map(|f| &f.image)) {
        assert_eq!(img.dimensions(), (VIEW_WIDTH, VIEW_HEIGHT));
    }
}

#[test]
fn the_default_building_has_two_hallways_on_two_floors() {
    let labels: Vec<&str> = default_building()
        .rooms
        .iter()
        .map(|r| r.label.as_str())
        .collect();
    assert!(labels.len() >= 5, "{labels:?}");
    assert!(labels.contains(&"floor1__hallway") && labels.contains(&"floor2__hallway"));
    let floors: BTreeSet<&str> = labels.iter().map(|l| Level::Floor.of(l)).collect();
    assert_eq!(floors.len(), 2, "{floors:?}");
}

#[test]
fn the_walk_is_in_time_order_and_visits_the_route() {
    let spec = BuildingSpec::default();
    let walk = &default_building().walk;
    for (i, f) in walk.iter().enumerate() {
        assert_eq!(f.t, spec.frame_interval * i as u32);
    }
    let mut visits: Vec<&str> = Vec::new();
    for f in walk {
        if visits.last() != Some(&f.place.as_str()) {
            visits.push(&f.place);
        }
    }
    assert_eq!(visits, spec.route);
}

#[test]
fn walk_views_are_not_enrolment_views() {
    let b = default_building();
    for f in b.walk.iter().filter(|f| !f.covered) {
        let offset = f.offset.unwrap();
        for v in b.enrolment.iter().filter(|v| v.label == f.place) {
            assert!(
                (offset - v.offset).abs() >= roomsense::demo::MIN_WALK_GAP,
                "{}: walk at {offset}, enrolment at {}",
                f.place,
                v.offset
            );
            assert_ne!(f.image, v.image);
        }
    }
}

#[test]
fn covered_frames_are_dark_and_the_rest_are_fit_to_recognise() {
    let b = default_building();
    let spec = QualitySpec::default();
    let covered: Vec<_> = b.walk.iter().filter(|f| f.covered).collect();
    assert_eq!(covered.len(), BuildingSpec::default().covered_frames);
    for f in &covered {
        assert!(f.visible_place().is_none());
        assert!(mean_luma(&f.image) < DEFAULT_DARK_MEAN);
        let small = resize_to_width(&f.image, DEFAULT_PROCESSING_WIDTH);
        assert!(matches!(assess(&small, &spec), FrameQuality::Dark { .. }));
    }
    // Every other frame is what the recogniser sees as a good frame.
    let views = b.enrolment.iter().map(|v| &v.image);
    for img in views.chain(b.walk.iter().filter(|f| !f.covered).map(|f| &f.image)) {
        let small = resize_to_width(img, DEFAULT_PROCESSING_WIDTH);
        let q = assess(&small, &spec);
        assert!(q.is_ok(), "{q:?}");
    }
}

#[test]
fn written_files_load_as_labelled_data_sets() {
    let kept = std::env::var_os("ROOMSENSE_DEMO_OUT").map(PathBuf::from);
    let tmp = tempfile::tempdir().unwrap();
    let dir = kept.clone().unwrap_or_else(|| tmp.path().to_owned());
    let seeded = std::env::var("ROOMSENSE_DEMO_SEED").ok().map(|s| {
        let spec = BuildingSpec {
            seed: s.parse().unwrap(),
            ..BuildingSpec::default()
        };
        generate(&spec).unwrap()
    });
    let b = seeded.as_ref().unwrap_or_else(|| default_building());
    let files = write(b, &dir).unwrap();
    assert_eq!(files.images, b.enrolment.len() + b.walk.len());
    for room in &b.rooms {
        let pano = files.panoramas.join(format!("{}.jpg", room.label));
        let back = roomsense::capture::still::decode_gray_file(&pano).unwrap();
        assert_eq!(back.dimensions(), room.panorama.dimensions());
    }

    let enroll = Dataset::load(&files.enroll_csv).unwrap();
    for column in ["place", "floor", "area", "clip", "frame", "covered"] {
        enroll.require_column(column).unwrap();
    }
    assert_eq!(enroll.frames.len(), b.enrolment.len());
    for (row, view) in enroll.frames.iter().zip(&b.enrolment) {
        assert_eq!(row.get("place"), Some(view.label.as_str()));
        assert_eq!(row.get("covered"), Some("0"));
        assert!(row.path.starts_with(dir.join("enroll").join(&view.label)));
        let back = roomsense::capture::still::decode_gray_file(&row.path).unwrap();
        assert_eq!(back.dimensions(), (VIEW_WIDTH, VIEW_HEIGHT));
    }
    let first = &enroll.frames[0];
    let (floor, area) = first.get("place").unwrap().split_once("__").unwrap();
    assert_eq!(
        (first.get("floor"), first.get("area")),
        (Some(floor), Some(area))
    );

    let walk = Dataset::load(&files.walk_csv).unwrap();
    assert_eq!(walk.frames.len(), b.walk.len());
    let in_order = walk.in_walk_order();
    for ((row, frame), i) in in_order.iter().zip(&b.walk).zip(0u64..) {
        assert_eq!(row.frame_index(), i);
        assert_eq!(row.get("place"), Some(frame.place.as_str()));
        let covered = if frame.covered { "1" } else { "0" };
        assert_eq!(row.get("covered"), Some(covered));
        assert!(row.path.exists(), "{}", row.path.display());
    }
    if let Some(dir) = kept {
        eprintln!("kept the demo building in {}", dir.display());
    }
}

// How long generating takes is not asserted here (a loaded machine fails
// any bound): `roomsense demo` prints it.
