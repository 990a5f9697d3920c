//! The only part of the demo that touches files: [`write()`] stores a
//! building as JPEG frames, the labels CSVs that
//! [`crate::dataset::Dataset::load`] reads, and the panoramas.

use std::fs;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, GrayImage, ImageEncoder};
use rayon::prelude::*;

use super::Building;
use super::spec::DemoError;
use crate::recognizer::landmarks::Level;

/// JPEG quality of the written frames (a webcam's MJPEG is around 80-90).
const JPEG_QUALITY: u8 = 90;

/// The files [`write()`] made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoFiles {
    pub dir: PathBuf,
    /// `dir/enroll.csv`: `path,place,floor,area,clip,frame,covered`, one row
    /// per enrolment view (`clip` is the place, `covered` is 0).
    pub enroll_csv: PathBuf,
    /// `dir/walk.csv`: the same columns, one row per walk frame in time
    /// order (`clip` is `walk`; frame `i` is at `i * frame_interval`).
    pub walk_csv: PathBuf,
    /// `dir/rooms`: each room's panorama as `<label>.jpg`.
    pub panoramas: PathBuf,
    /// Frames written (enrolment and walk; panoramas not counted).
    pub images: usize,
}

/// Write the building under `dir`: `enroll/<label>/NNN.jpg`, `enroll.csv`,
/// `walk/NNNN.jpg`, `walk.csv`, and each room's panorama as
/// `rooms/<label>.jpg` for people to look at. Files of the same names are replaced; other
/// files in `dir` are left alone (the CSVs list exactly this building).
pub fn write(building: &Building, dir: &Path) -> Result<DemoFiles, DemoError> {
    let enroll_dir = dir.join("enroll");
    let walk_dir = dir.join("walk");
    for room in &building.rooms {
        create_dir(&enroll_dir.join(&room.label))?;
    }
    create_dir(&walk_dir)?;

    let mut per_room = std::collections::BTreeMap::<&str, usize>::new();
    let enrol_rows: Vec<Row<'_>> = building
        .enrolment
        .iter()
        .map(|v| {
            let n = per_room.entry(v.label.as_str()).or_default();
            let row = Row {
                rel: format!("enroll/{}/{:03}.jpg", v.label, *n),
                place: &v.label,
                clip: &v.label,
                frame: *n,
                covered: false,
                image: &v.image,
            };
            *n += 1;
            row
        })
        .collect();
    let walk_rows: Vec<Row<'_>> = building
        .walk
        .iter()
        .enumerate()
        .map(|(i, f)| Row {
            rel: format!("walk/{i:04}.jpg"),
            place: &f.place,
            clip: "walk",
            frame: i,
            covered: f.covered,
            image: &f.image,
        })
        .collect();

    let rooms_dir = dir.join("rooms");
    create_dir(&rooms_dir)?;
    building.rooms.par_iter().try_for_each(|room| {
        write_jpeg(
            &rooms_dir.join(format!("{}.jpg", room.label)),
            &room.panorama,
        )
    })?;
    enrol_rows
        .par_iter()
        .chain(walk_rows.par_iter())
        .try_for_each(|row| write_jpeg(&dir.join(&row.rel), row.image))?;

    let enroll_csv = dir.join("enroll.csv");
    let walk_csv = dir.join("walk.csv");
    write_csv(&enroll_csv, &enrol_rows)?;
    write_csv(&walk_csv, &walk_rows)?;
    Ok(DemoFiles {
        dir: dir.to_owned(),
        enroll_csv,
        walk_csv,
        panoramas: rooms_dir,
        images: enrol_rows.len() + walk_rows.len(),
    })
}

/// One image and its CSV row.
struct Row<'a> {
    rel: String,
    place: &'a str,
    clip: &'a str,
    frame: usize,
    covered: bool,
    image: &'a GrayImage,
}

fn create_dir(path: &Path) -> Result<(), DemoError> {
    fs::create_dir_all(path).map_err(|source| DemoError::Io {
        path: path.to_owned(),
        source,
    })
}

fn write_jpeg(path: &Path, image: &GrayImage) -> Result<(), DemoError> {
    let io_err = |source| DemoError::Io {
        path: path.to_owned(),
        source,
    };
    let file = fs::File::create(path).map_err(io_err)?;
    let mut out = BufWriter::new(file);
    JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            ExtendedColorType::L8,
        )
        .map_err(|source| DemoError::Encode {
            path: path.to_owned(),
            source,
        })?;
    out.flush().map_err(io_err)
}

fn write_csv(path: &Path, rows: &[Row<'_>]) -> Result<(), DemoError> {
    let csv_err = |source| DemoError::Csv {
        path: path.to_owned(),
        source,
    };
    let mut w = csv::Writer::from_path(path).map_err(csv_err)?;
    w.write_record(["path", "place", "floor", "area", "clip", "frame", "covered"])
        .map_err(csv_err)?;
    for r in rows {
        let frame = r.frame.to_string();
        let covered = if r.covered { "1" } else { "0" };
        w.write_record([
            r.rel.as_str(),
            r.place,
            Level::Floor.of(r.place),
            Level::Area.of(r.place),
            r.clip,
            &frame,
            covered,
        ])
        .map_err(csv_err)?;
    }
    w.flush().map_err(|source| DemoError::Io {
        path: path.to_owned(),
        source,
    })
}
