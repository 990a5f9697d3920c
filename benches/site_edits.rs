//! What an edit costs on a campus-sized site: 100 000 landmarks of 5 000
//! places, 512 values each (the default descriptor's length), so
//! `landmarks.bin` is about 205 MB. Each edit a helper makes (enrol a place
//! of 20 frames, rename a place, rename a floor, remove a place) runs twice
//! on the same site, side by side: as `Site::edit` commits it (appended to
//! the journal) and written whole (the site saved again, as every edit did
//! before the journal). Printed per edit: wall time and bytes written
//! (`wchar` of /proc/self/io: every byte this process handed to write(2)),
//! and the ratio. A rename reads the places alone (`Site::edit_places`),
//! an enrolment the model and the places (`Site::load_to_enrol`), and a
//! removal the places and `landmarks.index` (`Site::edit_removing`), as
//! the commands do; the written-whole copy loads the site. Bytes read
//! (`rchar`) are printed too.
//!
//! `cargo bench --bench site_edits` (about a minute; needs ~1 GB of disk
//! in the temporary folder, `TMPDIR`). Descriptors are random: an edit's
//! cost depends on sizes, not values.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roomsense::features::codebook::Codebook;
use roomsense::features::descriptor::{DescriptorKind, Encoder};
use roomsense::features::dsift::{DESCRIPTOR_LEN, DsiftOptions};
use roomsense::recognizer::landmarks::{Level, Site, SiteModel};
use roomsense::recognizer::place_edits::PlaceBook;

const PLACES: usize = 5000;
const PER_PLACE: usize = 20;
const WORDS: usize = 512;

/// Bytes this process has handed to write(2) and read(2) so far
/// (`wchar`, `rchar` of /proc/self/io; reads served from the page cache
/// count too).
fn io() -> (u64, u64) {
    let io = std::fs::read_to_string("/proc/self/io").unwrap_or_default();
    let field = |name: &str| {
        io.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0)
    };
    (field("wchar: "), field("rchar: "))
}

fn model() -> SiteModel {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let centroids = (0..WORDS * DESCRIPTOR_LEN)
        .map(|_| rng.random::<f32>())
        .collect();
    // MDT: one value per visual word.
    SiteModel {
        processing_width: 320,
        dsift: DsiftOptions::default().validate().unwrap(),
        encoder: Encoder::untrained(
            DescriptorKind::Mdt,
            Codebook::from_centroids(DESCRIPTOR_LEN, centroids).unwrap(),
        ),
    }
}

fn label(p: usize) -> String {
    format!("floor{}__room{p}", p % 25)
}

type Change = fn(&mut Site, &mut ChaCha8Rng);

/// How the commands make an edit: an edit of the places alone
/// (`Site::edit_places`), an enrolment into a site loaded without its
/// landmarks (`Site::load_to_enrol`), appended as `enroll` does, or a
/// removal. The written-whole copy always loads the site.
enum Appended {
    Places(fn(&mut PlaceBook)),
    Enrolled(Change),
    /// `Site::edit_removing`: the landmarks' places and sources from
    /// `landmarks.index`, not the landmarks.
    Removal(fn(&mut PlaceBook)),
}

fn enrol_a_place(site: &mut Site, rng: &mut ChaCha8Rng) {
    let len = site.model.encoder.len();
    for k in 0..PER_PLACE {
        let d = (0..len).map(|_| rng.random::<f32>()).collect();
        site.add("floor3__new_lab", None, format!("lab.mp4#{k}"), d)
            .unwrap();
    }
}

fn rename_a_place(site: &mut Site, _: &mut ChaCha8Rng) {
    site.place_index(&label(1234), Some("the seminar room"));
}

fn rename_a_floor(site: &mut Site, _: &mut ChaCha8Rng) {
    site.relabel(Level::Floor, "floor7", "floor77").unwrap();
}

fn rename_a_places_name(book: &mut PlaceBook) {
    assert!(book.rename(&label(1234), "the seminar room").unwrap());
}

fn relabel_a_floors_places(book: &mut PlaceBook) {
    book.relabel(Level::Floor, "floor7", "floor77").unwrap();
}

fn remove_a_places_landmarks(book: &mut PlaceBook) {
    assert_eq!(book.remove(&label(4321), None).unwrap(), PER_PLACE);
}

fn remove_a_place(site: &mut Site, _: &mut ChaCha8Rng) {
    site.remove(&label(4321), None);
}

/// What one edit cost.
struct Cost {
    ms: f64,
    written: u64,
    read: u64,
}

fn measure(f: impl FnOnce()) -> Cost {
    let (t, (w, r)) = (Instant::now(), io());
    f();
    let (w2, r2) = io();
    Cost {
        ms: t.elapsed().as_secs_f64() * 1e3,
        written: w2 - w,
        read: r2 - r,
    }
}

fn mb(bytes: u64) -> String {
    match bytes {
        0..1_000 => format!("{bytes} B"),
        1_000..1_000_000 => format!("{:.1} KB", bytes as f64 / 1e3),
        _ => format!("{:.1} MB", bytes as f64 / 1e6),
    }
}

fn main() {
    // Two copies of one site: the edits are appended to the first and
    // written whole into the second, side by side.
    let root = tempfile::tempdir().unwrap();
    let (journalled, whole) = (root.path().join("appended"), root.path().join("whole"));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut site = Site::create(&journalled, model(), false).unwrap();
    let len = site.model.encoder.len();
    for p in 0..PLACES {
        for k in 0..PER_PLACE {
            let d = (0..len).map(|_| rng.random::<f32>()).collect();
            site.add(&label(p), None, format!("walk{p}.mp4#{k}"), d)
                .unwrap();
        }
    }
    let Cost {
        ms, written: bytes, ..
    } = measure(|| site.save_landmarks().unwrap());
    let mut copy = Site::create(&whole, model(), false).unwrap();
    (copy.places, copy.landmarks) = (site.places.clone(), site.landmarks.clone());
    copy.save_landmarks().unwrap();
    drop((site, copy));
    let size = |name: &str| mb(std::fs::metadata(journalled.join(name)).map_or(0, |m| m.len()));
    println!(
        "site_edits: {} landmarks of {PLACES} places, {len} values each; landmarks.bin {}, landmarks.index {} ({} written in {ms:.0} ms)",
        PLACES * PER_PLACE,
        size(roomsense::recognizer::landmarks::LANDMARKS_FILE),
        size(roomsense::recognizer::landmark_index::INDEX_FILE),
        mb(bytes)
    );
    let edits: [(&str, Appended, Change); 4] = [
        (
            "enrol a place of 20 frames",
            Appended::Enrolled(enrol_a_place),
            enrol_a_place,
        ),
        (
            "rename a place",
            Appended::Places(rename_a_places_name),
            rename_a_place,
        ),
        (
            "rename a floor (200 places)",
            Appended::Places(relabel_a_floors_places),
            rename_a_floor,
        ),
        (
            "remove a place",
            Appended::Removal(remove_a_places_landmarks),
            remove_a_place,
        ),
    ];
    println!(
        "  {:<28} {:>32} {:>32} {:>7} {:>7}",
        "edit", "appended: time, read, written", "whole: time, read, written", "time", "written"
    );
    for (name, appended, change) in edits {
        let mut edit_rng = ChaCha8Rng::seed_from_u64(11);
        let a = measure(|| match appended {
            Appended::Enrolled(change) => {
                let mut scratch = Site::load_to_enrol(&journalled).unwrap();
                change(&mut scratch, &mut edit_rng);
                Site::edit_places(&journalled, name, false, |book| {
                    book.append_from(&scratch, 0)
                })
                .unwrap();
            }
            Appended::Places(change) => {
                Site::edit_places(&journalled, name, false, |book| {
                    change(book);
                    anyhow::Ok(())
                })
                .unwrap();
            }
            Appended::Removal(change) => {
                Site::edit_removing(&journalled, name, false, |book| {
                    change(book);
                    anyhow::Ok(())
                })
                .unwrap();
            }
        });
        let mut edit_rng = ChaCha8Rng::seed_from_u64(11);
        let w = measure(|| {
            let mut s = Site::load(&whole).unwrap();
            change(&mut s, &mut edit_rng);
            s.save_landmarks().unwrap();
        });
        println!(
            "  {:<28} {:>8.0} ms {:>9} {:>9} {:>8.0} ms {:>9} {:>9} {:>6.1}x {:>6.0}x",
            name,
            a.ms,
            mb(a.read),
            mb(a.written),
            w.ms,
            mb(w.read),
            mb(w.written),
            w.ms / a.ms.max(1e-3),
            w.written as f64 / a.written.max(1) as f64
        );
    }
    let (a, w) = (
        Site::load(&journalled).unwrap(),
        Site::load(&whole).unwrap(),
    );
    assert_eq!(a.places, w.places, "the two ways made different sites");
    assert_eq!(
        a.landmarks, w.landmarks,
        "the two ways made different sites"
    );
    drop((a, w));
    let journal = journalled.join(roomsense::recognizer::journal::JOURNAL_FILE);
    let (load_ms, with_journal) = (fastest_load(&whole), fastest_load(&journalled));
    println!(
        "  load (fastest of 3): {load_ms:.0} ms from landmarks.bin alone, {with_journal:.0} ms with the four edits' journal ({})",
        mb(std::fs::metadata(&journal).map_or(0, |m| m.len()))
    );
    let undo = measure(|| drop(Site::undo(&journalled).unwrap()));
    println!(
        "  undo (of the removal): {:.0} ms, {} read, {} written",
        undo.ms,
        mb(undo.read),
        mb(undo.written)
    );
}

/// The fastest of three loads, in ms (the first may read from the disk).
fn fastest_load(dir: &std::path::Path) -> f64 {
    (0..3)
        .map(|_| measure(|| drop(Site::load(dir).unwrap())).ms)
        .fold(f64::INFINITY, f64::min)
}
