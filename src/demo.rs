//! The demo building: a small generated building for `roomsense demo`, so
//! the main command runs on a fresh clone with no camera, no sound card and
//! no data from outside the repository.
//!
//! [`generate()`] draws every room of a [`BuildingSpec`] as a wide grey
//! panorama of one wall ([`PANORAMA_WIDTH`] x [`PANORAMA_HEIGHT`]: ceiling,
//! wall with furniture, doors, windows, posters, shelves, glyph-like text,
//! skirting, floor, and the light pools of the ceiling lamps), then films it
//! the way a chest camera would: [`VIEW_WIDTH`] x [`VIEW_HEIGHT`] crops at an
//! offset along the wall, with a little vertical jitter, roll, zoom,
//! brightness and contrast change, sensor noise and sometimes a slight blur.
//! It films each room twice: the **enrolment** views a sighted helper would
//! take, at evenly spaced offsets, and the **walk** of the wearer, panning
//! through the rooms in the spec's route, one frame per `frame_interval`,
//! with a few frames in the middle where a hand covers the lens.
//! [`write()`] stores both as JPEG files and labels CSVs that
//! [`crate::dataset::Dataset::load`] reads, and the panoramas for people
//! to look at.
//!
//! Rooms of one [`RoomKind`] share the building's fittings for that kind
//! (palette, floor, lamps and, for hallways, the doors), drawn from the seed
//! and the kind; the rest is drawn from the seed and the label. The default
//! building's two hallways therefore look alike but not the same: the one
//! mildly confusable pair, where the decision logic falls back to the area
//! ("a hallway").
//!
//! Invariants:
//! - Pure and deterministic: the same spec gives identical images on every
//!   run, whatever the number of threads (every room, view and frame draws
//!   from its own ChaCha8 stream keyed by seed and purpose). Across
//!   platforms the math library's `exp` and `sin_cos` may differ in the last
//!   bit, which can move a pixel by one level. Only [`write()`] touches files.
//! - Every view is `VIEW_WIDTH` x `VIEW_HEIGHT` and samples only inside its
//!   room's panorama (offsets stay [`VIEW_MARGIN`] from the ends).
//! - A walk view is never an enrolment view: its offset keeps at least
//!   [`MIN_WALK_GAP`] pixels (or just under half the enrolment spacing, if
//!   that is less) from every enrolment offset of its room, and its
//!   perturbations come from another random stream.
//! - Covered frames are near-black (mean luma well under
//!   [`crate::recognizer::quality::DEFAULT_DARK_MEAN`]); the walker stands still
//!   while they last, so their ground-truth place is the room they are in.

use std::collections::BTreeSet;
use std::fs;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::time::Duration;

use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, GrayImage, ImageEncoder};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::speech::wording::spoken_name;

/// The daemon's default descriptor without its PCA whitening: whitening to
/// 512 dimensions needs more than 512 enrolment frames, and the demo
/// building has 48. Everything else (multi-scale RootSIFT, VLAD) is the
/// daemon's; 64 words suit a codebook trained on 48 frames.
pub const DESCRIPTOR: &str = "vlad+ms+root+contrast+k64";

/// Width of a room's panorama: about 3.75 views, so a room is seen from
/// several clearly different positions.
pub const PANORAMA_WIDTH: u32 = 2400;
/// Height of a room's panorama: a view's height plus room for jitter, zoom
/// and roll (see [`VIEW_MARGIN`]).
pub const PANORAMA_HEIGHT: u32 = 420;
/// A frame as the chest camera delivers it (the data sets' 640x360).
pub const VIEW_WIDTH: u32 = 640;
pub const VIEW_HEIGHT: u32 = 360;
/// Views keep this far from the panorama's left and right ends: at zoom 0.95
/// and 1 degree of roll a view reaches 21 pixels beyond its crop.
pub const VIEW_MARGIN: f32 = 24.0;
/// A walk view's offset keeps at least this far (pixels) from every
/// enrolment offset of its room: the walk is not the enrolment images.
pub const MIN_WALK_GAP: f32 = 40.0;

/// Perturbations of a chest camera, per view, drawn uniformly.
/// Vertical jitter (pixels either way): the wearer's gait.
const JITTER_Y: f32 = 10.0;
/// Zoom range: the wearer a little nearer or farther from the wall.
const ZOOM: (f32, f32) = (0.95, 1.05);
/// Roll (degrees either way): the body sways.
const ROLL_DEG: f32 = 1.0;
/// Exposure gain and contrast around mid-grey: auto exposure hunting.
const GAIN: (f32, f32) = (0.85, 1.15);
const CONTRAST: (f32, f32) = (0.85, 1.15);
/// Sensor noise, Gaussian sigma in luma levels.
const NOISE_SIGMA: (f32, f32) = (1.5, 3.5);
/// Share of views with a slight (binomial 3x3, sigma about 0.7) blur. Mild
/// enough that `recognizer::quality` does not call them blurred.
const BLUR_PROBABILITY: f32 = 0.25;
/// A covered frame: a hand over the lens, lit through the fingers at this
/// luma, with a vignette and sensor noise.
const COVERED_LEVEL: (f32, f32) = (6.0, 14.0);
const COVERED_NOISE_SIGMA: f32 = 2.0;
/// JPEG quality of the written frames (a webcam's MJPEG is around 80-90).
const JPEG_QUALITY: u8 = 90;

/// Vertical layout of every panorama (pixels from the top).
const CEILING_Y: i32 = 62;
const SKIRTING_Y: i32 = 342;
const FLOOR_Y: i32 = 352;

/// The kinds of room the generator can draw; each has its own furniture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RoomKind {
    Lobby,
    Kitchen,
    Hallway,
    Office,
    PrinterRoom,
    MeetingRoom,
}

impl RoomKind {
    /// Stable name, used to key the kind's random stream.
    pub fn name(self) -> &'static str {
        match self {
            RoomKind::Lobby => "lobby",
            RoomKind::Kitchen => "kitchen",
            RoomKind::Hallway => "hallway",
            RoomKind::Office => "office",
            RoomKind::PrinterRoom => "printer_room",
            RoomKind::MeetingRoom => "meeting_room",
        }
    }
}

/// One room to generate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoomSpec {
    /// `floor__area` label, e.g. `floor2__printer_room`: lower-case ASCII
    /// letters, digits and `_`, levels separated by `__`.
    pub label: String,
    pub kind: RoomKind,
}

impl RoomSpec {
    pub fn new(label: &str, kind: RoomKind) -> Self {
        RoomSpec {
            label: label.to_owned(),
            kind,
        }
    }
}

/// What to generate. [`generate()`] checks it ([`BuildingSpec::validate`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BuildingSpec {
    /// Every image is a function of this seed (and the rest of the spec).
    pub seed: u64,
    pub rooms: Vec<RoomSpec>,
    /// Labels of the rooms in the order the walker visits them (a room may
    /// come back).
    pub route: Vec<String>,
    /// Enrolment views per room, evenly spaced along the wall.
    pub enroll_views_per_room: usize,
    /// Walk frames per visit of a room on the route.
    pub walk_frames_per_room: usize,
    /// Frames with the camera covered, in the middle of the middle visit.
    pub covered_frames: usize,
    /// Time between walk frames.
    pub frame_interval: Duration,
}

impl Default for BuildingSpec {
    /// Six rooms on two floors, two of them hallways; 8 enrolment views per
    /// room (48), a walk of 10 frames per room plus 3 covered (63 frames, a
    /// minute at one frame per second).
    fn default() -> Self {
        let rooms = vec![
            RoomSpec::new("floor1__lobby", RoomKind::Lobby),
            RoomSpec::new("floor1__kitchen", RoomKind::Kitchen),
            RoomSpec::new("floor1__hallway", RoomKind::Hallway),
            RoomSpec::new("floor2__hallway", RoomKind::Hallway),
            RoomSpec::new("floor2__office", RoomKind::Office),
            RoomSpec::new("floor2__printer_room", RoomKind::PrinterRoom),
        ];
        let route = rooms.iter().map(|r| r.label.clone()).collect();
        BuildingSpec {
            seed: 7,
            rooms,
            route,
            enroll_views_per_room: 8,
            walk_frames_per_room: 10,
            covered_frames: 3,
            frame_interval: Duration::from_secs(1),
        }
    }
}

/// A generated room.
#[derive(Debug, Clone)]
pub struct Room {
    pub label: String,
    /// What the speech says for it ("floor 2, printer room").
    pub spoken: String,
    pub kind: RoomKind,
    /// The wall, `PANORAMA_WIDTH` x `PANORAMA_HEIGHT`.
    pub panorama: GrayImage,
}

/// One enrolment view.
#[derive(Debug, Clone)]
pub struct View {
    pub label: String,
    /// Left edge of the crop in the panorama (before zoom and roll).
    pub offset: f32,
    pub image: GrayImage,
}

/// One frame of the walk.
#[derive(Debug, Clone)]
pub struct WalkFrame {
    /// The room the walker is in (ground truth, also while covered).
    pub place: String,
    /// The lens is covered: the frame shows nothing of the room.
    pub covered: bool,
    /// Time since the walk started.
    pub t: Duration,
    /// Left edge of the crop; `None` for covered frames.
    pub offset: Option<f32>,
    pub image: GrayImage,
}

impl WalkFrame {
    /// The place the frame shows, `None` when covered.
    pub fn visible_place(&self) -> Option<&str> {
        (!self.covered).then_some(self.place.as_str())
    }
}

/// Everything [`generate()`] makes.
#[derive(Debug, Clone)]
pub struct Building {
    pub rooms: Vec<Room>,
    /// Room by room, in the spec's room order.
    pub enrolment: Vec<View>,
    /// In time order.
    pub walk: Vec<WalkFrame>,
}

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

/// Why a building could not be generated or written. Spec errors need a
/// different spec; file errors may go away on retry (disk full, permissions).
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("demo building: no rooms")]
    NoRooms,
    #[error("demo building: room label {label:?} {problem}")]
    BadLabel {
        label: String,
        problem: &'static str,
    },
    #[error("demo building: room label {label:?} appears twice")]
    DuplicateLabel { label: String },
    #[error("demo building: the route is empty")]
    EmptyRoute,
    #[error("demo building: the route visits {label:?}, which is not a room")]
    UnknownRoom { label: String },
    #[error("demo building: `{field}` must be at least 1")]
    Zero { field: &'static str },
    #[error("demo building: `frame_interval` must be positive")]
    ZeroInterval,
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode {path}: {source}")]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("cannot write {path}: {source}")]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
}

impl BuildingSpec {
    /// Check labels, route and counts.
    pub fn validate(&self) -> Result<(), DemoError> {
        if self.rooms.is_empty() {
            return Err(DemoError::NoRooms);
        }
        let mut seen = BTreeSet::new();
        for room in &self.rooms {
            check_label(&room.label)?;
            if !seen.insert(room.label.as_str()) {
                return Err(DemoError::DuplicateLabel {
                    label: room.label.clone(),
                });
            }
        }
        if self.route.is_empty() {
            return Err(DemoError::EmptyRoute);
        }
        if let Some(label) = self.route.iter().find(|l| !seen.contains(l.as_str())) {
            return Err(DemoError::UnknownRoom {
                label: label.clone(),
            });
        }
        if self.enroll_views_per_room == 0 {
            return Err(DemoError::Zero {
                field: "enroll_views_per_room",
            });
        }
        if self.walk_frames_per_room == 0 {
            return Err(DemoError::Zero {
                field: "walk_frames_per_room",
            });
        }
        if self.frame_interval.is_zero() {
            return Err(DemoError::ZeroInterval);
        }
        Ok(())
    }
}

fn check_label(label: &str) -> Result<(), DemoError> {
    let bad = |problem| {
        Err(DemoError::BadLabel {
            label: label.to_owned(),
            problem,
        })
    };
    if label.is_empty() {
        return bad("is empty");
    }
    if !label
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
    {
        return bad("may hold only a-z, 0-9 and _ (it names a folder and is spoken)");
    }
    if label
        .split("__")
        .any(|part| part.is_empty() || part.starts_with('_') || part.ends_with('_'))
    {
        return bad("has an empty level (levels are separated by exactly two underscores)");
    }
    Ok(())
}

/// The floor of a `floor__area` label (its first level), as the decision
/// logic reads it.
pub fn floor_of(label: &str) -> &str {
    label.split("__").next().unwrap_or(label)
}

/// The area of a `floor__area` label (its last level).
pub fn area_of(label: &str) -> &str {
    label.rsplit("__").next().unwrap_or(label)
}

/// Generate the building: panoramas, enrolment views and the walk.
pub fn generate(spec: &BuildingSpec) -> Result<Building, DemoError> {
    spec.validate()?;
    let rooms: Vec<Room> = spec
        .rooms
        .par_iter()
        .enumerate()
        .map(|(i, r)| {
            // The how-manyth room of its kind this is: rooms of one kind
            // vary their one distinguishing fitting in turn.
            let sibling = spec.rooms[..i].iter().filter(|o| o.kind == r.kind).count();
            Room {
                label: r.label.clone(),
                spoken: spoken_name(&r.label),
                kind: r.kind,
                panorama: draw_room(spec.seed, r, sibling),
            }
        })
        .collect();
    let enrol_offsets = enrolment_offsets(spec.enroll_views_per_room);

    let enrol_jobs: Vec<(&Room, usize, f32)> = rooms
        .iter()
        .flat_map(|room| {
            enrol_offsets
                .iter()
                .enumerate()
                .map(move |(i, &o)| (room, i, o))
        })
        .collect();
    let enrolment = enrol_jobs
        .par_iter()
        .map(|&(room, i, offset)| {
            let mut rng = stream(spec.seed, &["enroll", &room.label, &i.to_string()]);
            View {
                label: room.label.clone(),
                offset,
                image: film(&room.panorama, offset, &mut rng),
            }
        })
        .collect();

    let plan = walk_plan(spec, &enrol_offsets);
    let walk = plan
        .par_iter()
        .enumerate()
        .map(|(i, step)| {
            let mut rng = stream(spec.seed, &["walk", &i.to_string()]);
            let t = spec.frame_interval.saturating_mul(i as u32);
            match step.offset {
                Some(offset) => WalkFrame {
                    place: step.place.clone(),
                    covered: false,
                    t,
                    offset: Some(offset),
                    image: film(&rooms[step.room].panorama, offset, &mut rng),
                },
                None => WalkFrame {
                    place: step.place.clone(),
                    covered: true,
                    t,
                    offset: None,
                    image: covered_frame(&mut rng),
                },
            }
        })
        .collect();
    Ok(Building {
        rooms,
        enrolment,
        walk,
    })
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
            floor_of(r.place),
            area_of(r.place),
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

// ---------------------------------------------------------------------------
// Random streams

/// A ChaCha8 stream for one purpose: FNV-1a over the seed and the tags, so
/// every room, view and frame has its own stream and adding a room changes
/// no other room.
fn stream(seed: u64, tags: &[&str]) -> ChaCha8Rng {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h = FNV_OFFSET;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(FNV_PRIME);
    };
    seed.to_le_bytes().into_iter().for_each(&mut eat);
    for t in tags {
        t.bytes().for_each(&mut eat);
        eat(0xff);
    }
    ChaCha8Rng::seed_from_u64(h)
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

fn chance(rng: &mut ChaCha8Rng, p: f32) -> bool {
    rng.random::<f32>() < p
}

/// Unit-variance, zero-mean noise, nearly Gaussian: the Irwin-Hall sum of
/// four 16-bit uniforms from one draw. Sensor noise for 230 000 pixels a
/// view; a third of the cost of an exact normal sample.
fn gaussish(rng: &mut ChaCha8Rng) -> f32 {
    // Four uniforms on [0, 1) sum to mean 2, variance 4/12.
    const SCALE: f32 = 1.732_050_8 / 65_536.0; // sqrt(3) / 2^16
    let r: u64 = rng.random();
    let sum = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
    (sum as f32 - 2.0 * 65_536.0) * SCALE
}

// ---------------------------------------------------------------------------
// Filming: offsets, camera perturbations, covered frames

/// Lowest and highest left edge of a view.
fn offset_range() -> (f32, f32) {
    (
        VIEW_MARGIN,
        (PANORAMA_WIDTH - VIEW_WIDTH) as f32 - VIEW_MARGIN,
    )
}

/// `n` offsets evenly spaced from one end of the wall to the other (one in
/// the middle if `n` is 1).
fn enrolment_offsets(n: usize) -> Vec<f32> {
    let (lo, hi) = offset_range();
    if n <= 1 {
        return vec![(lo + hi) / 2.0];
    }
    (0..n)
        .map(|i| lo + (hi - lo) * i as f32 / (n - 1) as f32)
        .collect()
}

/// One planned walk frame: where, and at which offset (`None`: covered).
struct WalkStep {
    place: String,
    /// Index of the place in the spec's rooms.
    room: usize,
    offset: Option<f32>,
}

/// The walk: each visit pans along the room's wall (alternating direction,
/// as the walker turns), offsets pushed away from the enrolment offsets; the
/// covered frames come in the middle of the middle visit.
fn walk_plan(spec: &BuildingSpec, enrol: &[f32]) -> Vec<WalkStep> {
    let (lo, hi) = offset_range();
    let n = spec.walk_frames_per_room;
    let gap = walk_gap(enrol);
    let mut rng = stream(spec.seed, &["walk-plan"]);
    let covered_visit = spec.route.len() / 2;
    let mut plan = Vec::new();
    for (visit, place) in spec.route.iter().enumerate() {
        // The spec is validated: every route label is a room.
        let room = spec
            .rooms
            .iter()
            .position(|r| &r.label == place)
            .unwrap_or(0);
        for j in 0..n {
            if visit == covered_visit && j == n / 2 {
                plan.extend((0..spec.covered_frames).map(|_| WalkStep {
                    place: place.clone(),
                    room,
                    offset: None,
                }));
            }
            let along = if visit % 2 == 0 { j } else { n - 1 - j };
            let step = (hi - lo) / n as f32;
            let base = lo + (along as f32 + 0.5) * step + uniform(&mut rng, (-0.2, 0.2)) * step;
            plan.push(WalkStep {
                place: place.clone(),
                room,
                offset: Some(away_from(base.clamp(lo, hi), enrol, gap, (lo, hi))),
            });
        }
    }
    plan
}

/// The gap walk offsets keep from enrolment offsets: [`MIN_WALK_GAP`], or
/// just under half the enrolment spacing when views are denser than that.
fn walk_gap(enrol: &[f32]) -> f32 {
    let spacing = enrol
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f32::INFINITY, f32::min);
    MIN_WALK_GAP.min(spacing / 2.0 - 1.0).max(0.0)
}

/// Move `x` to at least `gap` from every offset in `enrol` (sorted, spaced
/// more than `2 gap` apart), staying within `range`.
fn away_from(x: f32, enrol: &[f32], gap: f32, (lo, hi): (f32, f32)) -> f32 {
    let Some(&e) = enrol
        .iter()
        .min_by(|a, b| (*a - x).abs().total_cmp(&(*b - x).abs()))
    else {
        return x;
    };
    if (x - e).abs() >= gap {
        return x;
    }
    let side = if x >= e { 1.0 } else { -1.0 };
    let moved = e + side * gap;
    if (lo..=hi).contains(&moved) {
        moved
    } else {
        e - side * gap
    }
}

/// Film one view of `pano` with its left edge at `offset`: random jitter,
/// zoom and roll (bilinear), exposure, noise, sometimes a slight blur.
fn film(pano: &GrayImage, offset: f32, rng: &mut ChaCha8Rng) -> GrayImage {
    let dy = uniform(rng, (-JITTER_Y, JITTER_Y));
    let scale = 1.0 / uniform(rng, ZOOM);
    let roll = uniform(rng, (-ROLL_DEG, ROLL_DEG)).to_radians();
    let gain = uniform(rng, GAIN);
    let contrast = uniform(rng, CONTRAST);
    let sigma = uniform(rng, NOISE_SIGMA);
    let blur = chance(rng, BLUR_PROBABILITY);

    let (vw, vh) = (VIEW_WIDTH as usize, VIEW_HEIGHT as usize);
    let cx = offset + VIEW_WIDTH as f32 / 2.0;
    let cy = PANORAMA_HEIGHT as f32 / 2.0 + dy;
    let (sin, cos) = roll.sin_cos();
    let mut px = vec![0f32; vw * vh];
    for v in 0..vh {
        let dv = v as f32 + 0.5 - vh as f32 / 2.0;
        for u in 0..vw {
            let du = u as f32 + 0.5 - vw as f32 / 2.0;
            let sx = cx + scale * (cos * du - sin * dv) - 0.5;
            let sy = cy + scale * (sin * du + cos * dv) - 0.5;
            px[v * vw + u] = bilinear(pano, sx, sy);
        }
    }
    if blur {
        px = binomial_blur(&px, vw, vh);
    }
    let out = px
        .iter()
        .map(|&p| {
            let noise = gaussish(rng);
            to_luma(((p - 128.0) * contrast + 128.0) * gain + sigma * noise)
        })
        .collect();
    GrayImage::from_raw(VIEW_WIDTH, VIEW_HEIGHT, out)
        .unwrap_or_else(|| GrayImage::new(VIEW_WIDTH, VIEW_HEIGHT))
}

/// Round and clamp to a luma byte (adding 0.5 and truncating is rounding
/// once the value is clamped non-negative, without a libm call).
fn to_luma(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as u8
}

/// Bilinear sample, coordinates clamped to the image.
fn bilinear(img: &GrayImage, x: f32, y: f32) -> f32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let px = img.as_raw();
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    // Non-negative after the clamp: truncation is floor (and needs no libm
    // call on x86-64 without SSE4.1).
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |xx: usize, yy: usize| f32::from(px[yy * w + xx]);
    let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
    let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
    top + fy * (bottom - top)
}

/// Separable [1 2 1] / 4 blur (edges clamped).
fn binomial_blur(px: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut tmp = vec![0f32; px.len()];
    for y in 0..h {
        let row = &px[y * w..(y + 1) * w];
        for x in 0..w {
            let l = row[x.saturating_sub(1)];
            let r = row[(x + 1).min(w - 1)];
            tmp[y * w + x] = 0.25 * l + 0.5 * row[x] + 0.25 * r;
        }
    }
    let mut out = vec![0f32; px.len()];
    for y in 0..h {
        let up = y.saturating_sub(1) * w;
        let down = (y + 1).min(h - 1) * w;
        for x in 0..w {
            out[y * w + x] = 0.25 * tmp[up + x] + 0.5 * tmp[y * w + x] + 0.25 * tmp[down + x];
        }
    }
    out
}

/// A hand over the lens: a dim, near-uniform field with a vignette, a faint
/// light leak from one side and sensor noise.
fn covered_frame(rng: &mut ChaCha8Rng) -> GrayImage {
    let level = uniform(rng, COVERED_LEVEL);
    let leak_left = chance(rng, 0.5);
    let (w, h) = (VIEW_WIDTH as f32, VIEW_HEIGHT as f32);
    let r2 = (w / 2.0).powi(2) + (h / 2.0).powi(2);
    let mut out = Vec::with_capacity((VIEW_WIDTH * VIEW_HEIGHT) as usize);
    for y in 0..VIEW_HEIGHT {
        for x in 0..VIEW_WIDTH {
            let dx = x as f32 - w / 2.0;
            let dy = y as f32 - h / 2.0;
            let vignette = 1.0 - 0.4 * (dx * dx + dy * dy) / r2;
            let across = x as f32 / w;
            let leak = 0.2 * if leak_left { 1.0 - across } else { across };
            let noise = gaussish(rng);
            let v = level * (vignette + leak) + COVERED_NOISE_SIGMA * noise;
            out.push(to_luma(v));
        }
    }
    GrayImage::from_raw(VIEW_WIDTH, VIEW_HEIGHT, out)
        .unwrap_or_else(|| GrayImage::new(VIEW_WIDTH, VIEW_HEIGHT))
}

// ---------------------------------------------------------------------------
// Drawing: a float canvas and the primitives rooms are made of

/// Luma canvas in float, 0-255 (clamped when converted).
struct Canvas {
    w: i32,
    h: i32,
    px: Vec<f32>,
}

/// Half-open pixel rectangle.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
}

impl Rect {
    fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> Self {
        Rect { x0, y0, x1, y1 }
    }
    fn w(self) -> i32 {
        self.x1 - self.x0
    }
    fn h(self) -> i32 {
        self.y1 - self.y0
    }
    fn inset(self, d: i32) -> Rect {
        Rect::new(self.x0 + d, self.y0 + d, self.x1 - d, self.y1 - d)
    }
}

impl Canvas {
    fn new(w: u32, h: u32, v: f32) -> Self {
        Canvas {
            w: w as i32,
            h: h as i32,
            px: vec![v; (w * h) as usize],
        }
    }

    /// Set every pixel of `r` (clipped) to `f(x, y, old)`.
    fn paint(&mut self, r: Rect, mut f: impl FnMut(i32, i32, f32) -> f32) {
        let (x0, x1) = (r.x0.max(0), r.x1.min(self.w));
        let (y0, y1) = (r.y0.max(0), r.y1.min(self.h));
        for y in y0..y1 {
            let row = (y * self.w) as usize;
            for x in x0..x1 {
                let p = &mut self.px[row + x as usize];
                *p = f(x, y, *p);
            }
        }
    }

    fn fill(&mut self, r: Rect, v: f32) {
        self.paint(r, |_, _, _| v);
    }

    /// Vertical gradient from `top` to `bottom`.
    fn gradient(&mut self, r: Rect, top: f32, bottom: f32) {
        let h = r.h().max(1) as f32;
        self.paint(r, |_, y, _| top + (bottom - top) * (y - r.y0) as f32 / h);
    }

    fn outline(&mut self, r: Rect, t: i32, v: f32) {
        self.fill(Rect::new(r.x0, r.y0, r.x1, r.y0 + t), v);
        self.fill(Rect::new(r.x0, r.y1 - t, r.x1, r.y1), v);
        self.fill(Rect::new(r.x0, r.y0, r.x0 + t, r.y1), v);
        self.fill(Rect::new(r.x1 - t, r.y0, r.x1, r.y1), v);
    }

    /// A framed panel: border of tone `edge`, face `face`.
    fn panel(&mut self, r: Rect, t: i32, face: f32, edge: f32) {
        self.fill(r, face);
        self.outline(r, t, edge);
    }

    fn disc(&mut self, cx: f32, cy: f32, radius: f32, v: f32) {
        let r = Rect::new(
            (cx - radius).floor() as i32,
            (cy - radius).floor() as i32,
            (cx + radius).ceil() as i32 + 1,
            (cy + radius).ceil() as i32 + 1,
        );
        let r2 = radius * radius;
        self.paint(r, |x, y, old| {
            let (dx, dy) = (x as f32 - cx, y as f32 - cy);
            if dx * dx + dy * dy <= r2 { v } else { old }
        });
    }

    fn ring(&mut self, cx: f32, cy: f32, radius: f32, t: f32, v: f32) {
        let r = Rect::new(
            (cx - radius).floor() as i32,
            (cy - radius).floor() as i32,
            (cx + radius).ceil() as i32 + 1,
            (cy + radius).ceil() as i32 + 1,
        );
        self.paint(r, |x, y, old| {
            let d = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
            if d <= radius && d >= radius - t {
                v
            } else {
                old
            }
        });
    }

    /// A line `t` pixels thick, stamped square by square.
    fn line(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), t: i32, v: f32) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i32;
        for s in 0..=steps {
            let k = s as f32 / steps as f32;
            let x = (x0 + k * (x1 - x0)).round() as i32 - t / 2;
            let y = (y0 + k * (y1 - y0)).round() as i32 - t / 2;
            self.fill(Rect::new(x, y, x + t, y + t), v);
        }
    }

    fn into_gray(self) -> GrayImage {
        let (w, h) = (self.w as u32, self.h as u32);
        let px = self.px.into_iter().map(to_luma).collect();
        GrayImage::from_raw(w, h, px).unwrap_or_else(|| GrayImage::new(w, h))
    }
}

/// Textures for posters, rugs, tiles: ink coverage (0 or 1) at a point.
#[derive(Debug, Clone, Copy)]
enum Pattern {
    Stripes { period: f32, angle: f32 },
    Checker { cell: f32, angle: f32 },
    Dots { spacing: f32, radius: f32 },
    Rings { period: f32 },
    Zigzag { period: f32, amp: f32 },
}

impl Pattern {
    fn random(rng: &mut ChaCha8Rng) -> Pattern {
        match rng.random_range(0..5u32) {
            0 => Pattern::Stripes {
                period: uniform(rng, (8.0, 22.0)),
                angle: uniform(rng, (0.0, std::f32::consts::PI)),
            },
            1 => Pattern::Checker {
                cell: uniform(rng, (7.0, 18.0)),
                angle: if chance(rng, 0.5) {
                    0.0
                } else {
                    std::f32::consts::FRAC_PI_4
                },
            },
            2 => Pattern::Dots {
                spacing: uniform(rng, (10.0, 22.0)),
                radius: uniform(rng, (2.5, 5.0)),
            },
            3 => Pattern::Rings {
                period: uniform(rng, (8.0, 16.0)),
            },
            _ => Pattern::Zigzag {
                period: uniform(rng, (12.0, 24.0)),
                amp: uniform(rng, (4.0, 10.0)),
            },
        }
    }

    fn ink(self, x: f32, y: f32, (cx, cy): (f32, f32)) -> bool {
        match self {
            Pattern::Stripes { period, angle } => {
                let d = x * angle.cos() + y * angle.sin();
                (d / period).rem_euclid(1.0) < 0.5
            }
            Pattern::Checker { cell, angle } => {
                let (s, c) = angle.sin_cos();
                let (u, v) = (x * c + y * s, -x * s + y * c);
                ((u / cell).floor() as i64 + (v / cell).floor() as i64).rem_euclid(2) == 0
            }
            Pattern::Dots { spacing, radius } => {
                let u = x.rem_euclid(spacing) - spacing / 2.0;
                let v = y.rem_euclid(spacing) - spacing / 2.0;
                u * u + v * v <= radius * radius
            }
            Pattern::Rings { period } => {
                let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
                (d / period).rem_euclid(1.0) < 0.5
            }
            Pattern::Zigzag { period, amp } => {
                let phase = (x / period).rem_euclid(1.0);
                let tri = (2.0 * phase - 1.0).abs() * amp;
                ((y + tri) / (2.0 * amp)).rem_euclid(1.0) < 0.5
            }
        }
    }
}

impl Canvas {
    /// Fill `r` with `pattern`: `ink` where it inks, `paper` elsewhere.
    fn pattern(&mut self, r: Rect, pattern: Pattern, paper: f32, ink: f32) {
        let centre = ((r.x0 + r.x1) as f32 / 2.0, (r.y0 + r.y1) as f32 / 2.0);
        self.paint(r, |x, y, _| {
            if pattern.ink(x as f32, y as f32, centre) {
                ink
            } else {
                paper
            }
        });
    }

    /// Rows of glyph-like marks in `r`: words of 2-7 glyphs, each glyph one
    /// to three strokes between points of a 3x4 lattice (no font needed).
    fn glyph_rows(&mut self, r: Rect, rng: &mut ChaCha8Rng, size: i32, ink: f32) {
        let gw = size * 2 / 3;
        let line_h = size + size / 2;
        let stroke = if size >= 14 { 2 } else { 1 };
        let mut y = r.y0;
        while y + size <= r.y1 {
            let mut x = r.x0;
            let row_end = r.x1 - rng.random_range(0..=(r.w() / 3).max(1));
            while x + gw <= row_end {
                let word = rng.random_range(2..=7);
                for _ in 0..word {
                    if x + gw > row_end {
                        break;
                    }
                    self.glyph(Rect::new(x, y, x + gw, y + size), stroke, rng, ink);
                    x += gw + (gw / 3).max(1);
                }
                x += gw;
            }
            y += line_h;
        }
    }

    /// One glyph in `cell`: one to three strokes `stroke` thick.
    fn glyph(&mut self, cell: Rect, stroke: i32, rng: &mut ChaCha8Rng, ink: f32) {
        let point = |rng: &mut ChaCha8Rng| {
            let i = rng.random_range(0..3) as f32;
            let j = rng.random_range(0..4) as f32;
            (
                cell.x0 as f32 + i * (cell.w() - 1) as f32 / 2.0,
                cell.y0 as f32 + j * (cell.h() - 1) as f32 / 3.0,
            )
        };
        for _ in 0..rng.random_range(1..=3) {
            let a = point(rng);
            let b = point(rng);
            self.line(a, b, stroke + 1, ink);
        }
    }
}

// ---------------------------------------------------------------------------
// Rooms

/// What rooms of one kind share in a building: tones, wall finish, ceiling,
/// floor, lamps and, for hallways, the doors.
#[derive(Debug, Clone)]
struct Fittings {
    wall: f32,
    finish: WallFinish,
    ceiling: Ceiling,
    skirting: f32,
    floor: Floor,
    /// Lamp positions along the wall (x) and their strength.
    lamps: Vec<f32>,
    lamp_gain: f32,
    /// Left-to-right light fall-off across the panorama (windows at one end).
    tilt: f32,
    /// Hallways: doors (left edge, width) and their tones.
    doors: Vec<(i32, i32)>,
    door_face: f32,
    door_frame: f32,
}

/// How the bare wall looks behind the furniture. Each kind has its own, so
/// that the wall, which fills most of a view, already says which kind of
/// room it is.
#[derive(Debug, Clone, Copy)]
enum WallFinish {
    /// Wood panelling below `top`: boards `period` wide with dark seams.
    Panelling { top: i32, period: i32 },
    /// Faint wallpaper pattern, `depth` luma levels of ink.
    Wallpaper { pattern: Pattern, depth: f32 },
    /// Painted concrete blocks with mortar joints.
    Blocks { w: i32, h: i32 },
    /// A darker wainscot below a dado rail at `rail`.
    Wainscot { rail: i32, shade: f32 },
    /// Speckled fabric acoustic panels, `w` wide, from `top` to `bottom`.
    Acoustic { top: i32, bottom: i32, w: i32 },
}

#[derive(Debug, Clone, Copy)]
enum Ceiling {
    /// Suspended tiles with strip lamps.
    Grid { tone: f32, cell: i32 },
    /// Plain plaster with round downlights.
    Plain { tone: f32 },
    /// Wooden slats with downlights.
    Slats { tone: f32, period: i32 },
}

#[derive(Debug, Clone, Copy)]
enum Floor {
    /// Square tiles with grout, rows deepening towards the camera.
    Tiles { tone: f32, grout: f32, cell: f32 },
    /// Small two-tone tiles laid on the diagonal.
    Diagonal { light: f32, dark: f32, cell: f32 },
    /// Planks of random length.
    Planks { tone: f32 },
    /// Speckled carpet with a faint pattern.
    Carpet { tone: f32, pattern: Pattern },
}

fn fittings(seed: u64, kind: RoomKind) -> Fittings {
    let mut rng = stream(seed, &["fittings", kind.name()]);
    let rng = &mut rng;
    let (wall, finish) = match kind {
        RoomKind::Kitchen => (
            uniform(rng, (185.0, 205.0)),
            WallFinish::Wallpaper {
                pattern: Pattern::Checker {
                    cell: uniform(rng, (12.0, 16.0)),
                    angle: std::f32::consts::FRAC_PI_4,
                },
                depth: uniform(rng, (14.0, 20.0)),
            },
        ),
        RoomKind::Hallway => (
            uniform(rng, (165.0, 185.0)),
            WallFinish::Wainscot {
                rail: rng.random_range(225..245),
                shade: uniform(rng, (30.0, 45.0)),
            },
        ),
        RoomKind::Office => (
            uniform(rng, (150.0, 175.0)),
            WallFinish::Acoustic {
                top: rng.random_range(80..100),
                bottom: rng.random_range(280..300),
                w: rng.random_range(60..90),
            },
        ),
        RoomKind::PrinterRoom => (
            uniform(rng, (135.0, 155.0)),
            WallFinish::Blocks {
                w: rng.random_range(70..90),
                h: rng.random_range(34..42),
            },
        ),
        RoomKind::Lobby => (
            uniform(rng, (175.0, 195.0)),
            WallFinish::Panelling {
                top: rng.random_range(200..230),
                period: rng.random_range(36..56),
            },
        ),
        RoomKind::MeetingRoom => (
            uniform(rng, (140.0, 165.0)),
            WallFinish::Wallpaper {
                pattern: Pattern::Stripes {
                    period: uniform(rng, (10.0, 16.0)),
                    angle: std::f32::consts::FRAC_PI_2,
                },
                depth: uniform(rng, (12.0, 18.0)),
            },
        ),
    };
    let ceiling = match kind {
        RoomKind::Kitchen => Ceiling::Plain {
            tone: uniform(rng, (215.0, 230.0)),
        },
        RoomKind::Lobby => Ceiling::Slats {
            tone: uniform(rng, (120.0, 150.0)),
            period: rng.random_range(14..20),
        },
        RoomKind::Hallway => Ceiling::Grid {
            tone: uniform(rng, (200.0, 225.0)),
            cell: 120,
        },
        RoomKind::Office => Ceiling::Grid {
            tone: uniform(rng, (195.0, 220.0)),
            cell: 60,
        },
        RoomKind::PrinterRoom | RoomKind::MeetingRoom => Ceiling::Grid {
            tone: uniform(rng, (185.0, 210.0)),
            cell: 80,
        },
    };
    let floor = match kind {
        RoomKind::Kitchen => Floor::Diagonal {
            light: uniform(rng, (170.0, 200.0)),
            dark: uniform(rng, (50.0, 80.0)),
            cell: uniform(rng, (14.0, 20.0)),
        },
        RoomKind::Lobby => Floor::Tiles {
            tone: uniform(rng, (140.0, 175.0)),
            grout: uniform(rng, (70.0, 90.0)),
            cell: uniform(rng, (90.0, 120.0)),
        },
        RoomKind::Hallway => Floor::Tiles {
            tone: uniform(rng, (90.0, 130.0)),
            grout: uniform(rng, (40.0, 60.0)),
            cell: uniform(rng, (50.0, 70.0)),
        },
        RoomKind::Office | RoomKind::MeetingRoom => Floor::Carpet {
            tone: uniform(rng, (70.0, 100.0)),
            pattern: Pattern::random(rng),
        },
        RoomKind::PrinterRoom => Floor::Planks {
            tone: uniform(rng, (90.0, 120.0)),
        },
    };
    let spacing = uniform(rng, (330.0, 450.0));
    let start = uniform(rng, (60.0, 200.0));
    let lamps = (0..)
        .map(|i| start + i as f32 * spacing)
        .take_while(|&x| x < PANORAMA_WIDTH as f32)
        .collect();
    let doors = if kind == RoomKind::Hallway {
        let width = rng.random_range(110..=130);
        let spacing = rng.random_range(420..=500);
        let first = rng.random_range(40..=140);
        (0..)
            .map(|i| first + i * spacing)
            .take_while(|&x| x + width < PANORAMA_WIDTH as i32 - 20)
            .map(|x| (x, width))
            .collect()
    } else {
        Vec::new()
    };
    Fittings {
        wall,
        finish,
        ceiling,
        skirting: uniform(rng, (40.0, 80.0)),
        floor,
        lamps,
        lamp_gain: uniform(rng, (0.12, 0.25)),
        tilt: uniform(rng, (-0.15, 0.15)),
        doors,
        door_face: uniform(rng, (90.0, 140.0)),
        door_frame: uniform(rng, (40.0, 70.0)),
    }
}

/// Draw one room's panorama.
/// `sibling` counts the earlier rooms of the same kind.
fn draw_room(seed: u64, room: &RoomSpec, sibling: usize) -> GrayImage {
    let fit = fittings(seed, room.kind);
    let mut rng = stream(seed, &["room", &room.label]);
    let rng = &mut rng;
    // Each floor paints its walls a shade apart.
    let wall = fit.wall + uniform(rng, (-6.0, 6.0));
    let mut c = Canvas::new(PANORAMA_WIDTH, PANORAMA_HEIGHT, wall);
    draw_shell(&mut c, &fit, wall, rng);
    match room.kind {
        RoomKind::Hallway => draw_hallway(&mut c, &fit, sibling, rng),
        kind => {
            let palette = furniture_of(kind);
            fill_bays(&mut c, palette, rng);
        }
    }
    light(&mut c, &fit);
    c.into_gray()
}

/// Ceiling, lamps, wall and its finish, skirting, floor.
fn draw_shell(c: &mut Canvas, fit: &Fittings, wall: f32, rng: &mut ChaCha8Rng) {
    let w = c.w;
    // Plaster: faint per-pixel grain and slow column variation, so bare wall
    // still has some texture.
    let cols: Vec<f32> = {
        let mut v = 0.0f32;
        (0..w)
            .map(|_| {
                v = 0.97 * v + uniform(rng, (-1.0, 1.0));
                v
            })
            .collect()
    };
    let wall_area = Rect::new(0, CEILING_Y, w, SKIRTING_Y);
    c.paint(wall_area, |x, _, _| {
        wall + cols[x as usize] + uniform(rng, (-3.0, 3.0))
    });
    draw_finish(c, fit.finish, wall, rng);
    draw_ceiling(c, fit);
    c.fill(Rect::new(0, SKIRTING_Y, w, FLOOR_Y), fit.skirting);
    c.fill(
        Rect::new(0, SKIRTING_Y, w, SKIRTING_Y + 2),
        fit.skirting + 40.0,
    );
    draw_floor(c, fit.floor, rng);
}

fn draw_finish(c: &mut Canvas, finish: WallFinish, wall: f32, rng: &mut ChaCha8Rng) {
    let w = c.w;
    match finish {
        WallFinish::Panelling { top, period } => {
            let r = Rect::new(0, top, w, SKIRTING_Y);
            let boards: Vec<f32> = (0..w / period + 1)
                .map(|_| uniform(rng, (-12.0, 12.0)))
                .collect();
            let wood = wall - 60.0;
            c.paint(r, |x, _, v| {
                let i = (x / period) as usize;
                if x % period < 3 {
                    wood - 45.0
                } else {
                    wood + boards[i.min(boards.len() - 1)] + 0.3 * (v - wall)
                }
            });
            c.fill(Rect::new(0, top - 8, w, top), wood + 30.0);
            c.fill(Rect::new(0, top - 2, w, top), wood - 30.0);
        }
        WallFinish::Wallpaper { pattern, depth } => {
            c.paint(Rect::new(0, CEILING_Y, w, SKIRTING_Y), |x, y, v| {
                if pattern.ink(x as f32, y as f32, (0.0, 0.0)) {
                    v - depth
                } else {
                    v
                }
            });
        }
        WallFinish::Blocks { w: bw, h: bh } => {
            let rows = (SKIRTING_Y - CEILING_Y) / bh + 1;
            let cols = w / bw + 2;
            let shade: Vec<f32> = (0..rows * cols)
                .map(|_| uniform(rng, (-9.0, 9.0)))
                .collect();
            c.paint(Rect::new(0, CEILING_Y, w, SKIRTING_Y), |x, y, v| {
                let row = (SKIRTING_Y - 1 - y) / bh;
                let shift = if row % 2 == 0 { 0 } else { bw / 2 };
                let col = (x + shift) / bw;
                let (u, t) = ((x + shift) % bw, (SKIRTING_Y - 1 - y) % bh);
                if u < 3 || t < 3 {
                    v - 35.0
                } else {
                    v + shade[((row * cols + col) as usize).min(shade.len() - 1)]
                }
            });
        }
        WallFinish::Acoustic { top, bottom, w: pw } => {
            let shade: Vec<f32> = (0..w / pw + 1)
                .map(|_| uniform(rng, (-30.0, 0.0)))
                .collect();
            c.paint(Rect::new(0, top, w, bottom), |x, _, v| {
                if x % pw < 4 {
                    v - 45.0
                } else {
                    v + shade[((x / pw) as usize).min(shade.len() - 1)]
                        + uniform(rng, (-10.0, 10.0))
                }
            });
            c.fill(Rect::new(0, top - 4, w, top), wall - 50.0);
            c.fill(Rect::new(0, bottom, w, bottom + 4), wall - 50.0);
        }
        WallFinish::Wainscot { rail, shade } => {
            c.paint(Rect::new(0, rail, w, SKIRTING_Y), |_, _, v| v - shade);
            c.fill(Rect::new(0, rail - 6, w, rail), wall + 25.0);
            c.fill(Rect::new(0, rail, w, rail + 2), wall - shade - 30.0);
        }
    }
}

fn draw_ceiling(c: &mut Canvas, fit: &Fittings) {
    let w = c.w;
    let band = Rect::new(0, 0, w, CEILING_Y);
    match fit.ceiling {
        Ceiling::Grid { tone, cell } => {
            c.gradient(band, tone - 25.0, tone);
            for x in (0..w).step_by(cell as usize) {
                c.fill(Rect::new(x, 0, x + 3, CEILING_Y), tone - 40.0);
            }
            c.fill(Rect::new(0, 30, w, 32), tone - 40.0);
            for &lx in &fit.lamps {
                let r = Rect::new(lx as i32 - 55, 36, lx as i32 + 55, 52);
                c.panel(r, 2, 250.0, 150.0);
            }
        }
        Ceiling::Plain { tone } => {
            c.gradient(band, tone - 30.0, tone);
            for &lx in &fit.lamps {
                c.disc(lx, 42.0, 14.0, 170.0);
                c.disc(lx, 42.0, 10.0, 252.0);
            }
        }
        Ceiling::Slats { tone, period } => {
            c.paint(band, |x, y, _| {
                let depth = y as f32 / CEILING_Y as f32;
                if x % period < 4 {
                    tone - 50.0
                } else {
                    tone - 20.0 + 30.0 * depth
                }
            });
            for &lx in &fit.lamps {
                for dx in [-60.0, 60.0] {
                    c.disc(lx + dx, 40.0, 9.0, 250.0);
                }
            }
        }
    }
    c.fill(Rect::new(0, CEILING_Y - 4, w, CEILING_Y), 120.0);
}

fn draw_floor(c: &mut Canvas, floor: Floor, rng: &mut ChaCha8Rng) {
    let (w, h) = (c.w, c.h);
    let area = Rect::new(0, FLOOR_Y, w, h);
    match floor {
        Floor::Tiles { tone, grout, cell } => {
            // Rows get deeper towards the bottom: a cheap perspective.
            let mut y = FLOOR_Y as f32;
            let mut depth = 10.0f32;
            let mut row = 0;
            while (y as i32) < h {
                let y1 = (y + depth) as i32;
                let shift = if row % 2 == 0 { 0.0 } else { cell / 2.0 };
                let shade: Vec<f32> = (0..(w as f32 / cell) as usize + 2)
                    .map(|_| uniform(rng, (-12.0, 12.0)))
                    .collect();
                c.paint(Rect::new(0, y as i32, w, y1), |x, _, _| {
                    let u = (x as f32 + shift) / cell;
                    let i = u.floor() as usize;
                    if u.fract() < 0.06 {
                        grout
                    } else {
                        tone + shade[i.min(shade.len() - 1)]
                    }
                });
                c.fill(Rect::new(0, y as i32, w, y as i32 + 2), grout);
                y += depth;
                depth *= 1.35;
                row += 1;
            }
        }
        Floor::Diagonal { light, dark, cell } => {
            let pattern = Pattern::Checker {
                cell,
                angle: std::f32::consts::FRAC_PI_4,
            };
            c.pattern(area, pattern, light, dark);
        }
        Floor::Planks { tone } => {
            let mut y = FLOOR_Y;
            let mut depth = 8;
            while y < h {
                let mut x = -rng.random_range(0..200);
                while x < w {
                    let len = rng.random_range(120..320);
                    let t = tone + uniform(rng, (-18.0, 18.0));
                    c.fill(Rect::new(x, y, x + len, y + depth), t);
                    c.fill(Rect::new(x, y, x + 2, y + depth), tone - 40.0);
                    x += len;
                }
                c.fill(Rect::new(0, y, w, y + 1), tone - 45.0);
                y += depth;
                depth = depth * 5 / 4 + 1;
            }
        }
        Floor::Carpet { tone, pattern } => {
            c.pattern(area, pattern, tone, tone + 14.0);
            c.paint(area, |_, _, v| v + uniform(rng, (-10.0, 10.0)));
        }
    }
}

/// Lamp pools and the tilt across the room: a multiplicative light field.
fn light(c: &mut Canvas, fit: &Fittings) {
    let w = c.w as f32;
    let cols: Vec<f32> = (0..c.w)
        .map(|x| {
            let x = x as f32;
            let pools: f32 = fit
                .lamps
                .iter()
                .map(|&lx| (-((x - lx) / 180.0).powi(2)).exp())
                .sum();
            (1.0 + fit.tilt * (x / w - 0.5)) * (1.0 + fit.lamp_gain * (pools - 0.5))
        })
        .collect();
    let rows: Vec<f32> = (0..c.h)
        .map(|y| {
            // Pools are strongest just under the ceiling and fade downwards.
            let d = (y - CEILING_Y).max(0) as f32 / (FLOOR_Y - CEILING_Y) as f32;
            1.0 - 0.5 * d
        })
        .collect();
    let ww = c.w as usize;
    for (i, p) in c.px.iter_mut().enumerate() {
        let (x, y) = (i % ww, i / ww);
        let k = 1.0 + (cols[x] - 1.0) * rows[y];
        *p *= k;
    }
}

/// A piece of furniture and the widths it comes in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Piece {
    Window,
    BlindWindow,
    Poster,
    NoticeBoard,
    Shelf,
    Counter,
    Fridge,
    Stove,
    Clock,
    Desk,
    Whiteboard,
    Plant,
    FilingCabinet,
    Copier,
    PaperShelf,
    Bins,
    Reception,
    Sofa,
    Directory,
    Radiator,
    Extinguisher,
    Table,
}

impl Piece {
    fn widths(self) -> (i32, i32) {
        match self {
            Piece::Window => (170, 280),
            Piece::BlindWindow => (160, 250),
            Piece::Poster => (100, 170),
            Piece::NoticeBoard => (150, 230),
            Piece::Shelf => (150, 250),
            Piece::Counter => (260, 420),
            Piece::Fridge => (110, 140),
            Piece::Stove => (150, 190),
            Piece::Clock => (70, 90),
            Piece::Desk => (220, 300),
            Piece::Whiteboard => (200, 320),
            Piece::Plant => (70, 110),
            Piece::FilingCabinet => (90, 130),
            Piece::Copier => (170, 230),
            Piece::PaperShelf => (140, 220),
            Piece::Bins => (110, 160),
            Piece::Reception => (320, 460),
            Piece::Sofa => (220, 300),
            Piece::Directory => (150, 220),
            Piece::Radiator => (120, 180),
            Piece::Extinguisher => (50, 70),
            Piece::Table => (220, 320),
        }
    }
}

/// The furniture of a kind with relative weights.
fn furniture_of(kind: RoomKind) -> &'static [(Piece, u32)] {
    match kind {
        RoomKind::Lobby => &[
            (Piece::Window, 4),
            (Piece::Reception, 2),
            (Piece::Sofa, 3),
            (Piece::Plant, 3),
            (Piece::Directory, 2),
            (Piece::Poster, 2),
            (Piece::Clock, 1),
        ],
        RoomKind::Kitchen => &[
            (Piece::Counter, 5),
            (Piece::Fridge, 2),
            (Piece::Stove, 2),
            (Piece::Window, 2),
            (Piece::Shelf, 2),
            (Piece::Clock, 1),
            (Piece::Table, 1),
        ],
        RoomKind::Office => &[
            (Piece::Desk, 4),
            (Piece::Shelf, 3),
            (Piece::BlindWindow, 3),
            (Piece::Whiteboard, 2),
            (Piece::Poster, 1),
            (Piece::Plant, 1),
            (Piece::FilingCabinet, 2),
        ],
        RoomKind::PrinterRoom => &[
            (Piece::Copier, 4),
            (Piece::PaperShelf, 3),
            (Piece::FilingCabinet, 3),
            (Piece::Bins, 2),
            (Piece::NoticeBoard, 2),
            (Piece::Poster, 1),
        ],
        RoomKind::MeetingRoom => &[
            (Piece::Whiteboard, 3),
            (Piece::Table, 3),
            (Piece::BlindWindow, 3),
            (Piece::Poster, 2),
            (Piece::Plant, 1),
            (Piece::Clock, 1),
        ],
        // Hallways have their own layout (doors) and furniture
        // (`HALLWAY_FURNITURE`).
        RoomKind::Hallway => HALLWAY_FURNITURE[0],
    }
}

/// What hangs between a hallway's doors, one mix per hallway of the building
/// in turn: the first has notice boards, the second posters, the third
/// both; radiators, extinguishers and plants everywhere. Two hallways share
/// doors, floor and ceiling but not their furniture.
const HALLWAY_FURNITURE: [&[(Piece, u32)]; 3] = [
    &[
        (Piece::NoticeBoard, 5),
        (Piece::Extinguisher, 1),
        (Piece::Radiator, 1),
    ],
    &[(Piece::Poster, 5), (Piece::Radiator, 1), (Piece::Plant, 1)],
    &[
        (Piece::Poster, 3),
        (Piece::NoticeBoard, 2),
        (Piece::Plant, 1),
        (Piece::Extinguisher, 1),
    ],
];

fn pick(palette: &[(Piece, u32)], rng: &mut ChaCha8Rng) -> Piece {
    let total: u32 = palette.iter().map(|p| p.1).sum();
    let mut r = rng.random_range(0..total.max(1));
    for &(piece, w) in palette {
        if r < w {
            return piece;
        }
        r -= w;
    }
    palette.first().map_or(Piece::Poster, |p| p.0)
}

/// Furnish the wall from left to right with pieces from `palette`, never
/// the same piece twice in a row.
fn fill_bays(c: &mut Canvas, palette: &[(Piece, u32)], rng: &mut ChaCha8Rng) {
    let mut x = rng.random_range(10..40);
    let mut last: Option<Piece> = None;
    while x < c.w - 60 {
        let mut piece = pick(palette, rng);
        for _ in 0..4 {
            if Some(piece) != last {
                break;
            }
            piece = pick(palette, rng);
        }
        last = Some(piece);
        let (lo, hi) = piece.widths();
        let w = rng.random_range(lo..=hi).min(c.w - 10 - x);
        if w < lo / 2 {
            break;
        }
        draw_piece(c, piece, x, w, rng);
        x += w + rng.random_range(20..70);
    }
}

/// Hallway: the building's doors, with this floor's furniture between them
/// and its own room-number signs.
fn draw_hallway(c: &mut Canvas, fit: &Fittings, sibling: usize, rng: &mut ChaCha8Rng) {
    let palette = HALLWAY_FURNITURE[sibling % HALLWAY_FURNITURE.len()];
    floor_stripe(c, sibling, rng);
    let mut prev_end = 10;
    for &(dx, dw) in &fit.doors {
        hallway_between(c, palette, prev_end, dx - 10, rng);
        // Each floor has its own doors, with the odd one of the other kind.
        let glazed = (sibling % 2 == 0) != chance(rng, ODD_DOOR_SHARE);
        draw_door(c, Rect::new(dx, 118, dx + dw, SKIRTING_Y), fit, glazed);
        // Room-number sign beside the door.
        let sx = dx + dw + 14;
        let sign = Rect::new(sx, 170, sx + 46, 194);
        c.panel(sign, 2, 225.0, 40.0);
        c.glyph_rows(sign.inset(5), rng, 12, 30.0);
        prev_end = sx + 60;
    }
    hallway_between(c, palette, prev_end, c.w - 10, rng);
}

/// The floor's colour-coded stripe along the hallway wall: the fitting that
/// tells one hallway from another. Its style goes round [`STRIPES`] with
/// `sibling`, so up to four hallways of a building all differ in it.
fn floor_stripe(c: &mut Canvas, sibling: usize, rng: &mut ChaCha8Rng) {
    let y0 = rng.random_range(140..160);
    let h = rng.random_range(24..32);
    let tone = uniform(rng, (50.0, 90.0));
    let r = Rect::new(0, y0, c.w, y0 + h);
    match STRIPES[sibling % STRIPES.len()] {
        Stripe::Solid => c.fill(r, tone),
        Stripe::Double => {
            c.fill(Rect::new(0, y0, c.w, y0 + 7), tone);
            c.fill(Rect::new(0, y0 + h - 7, c.w, y0 + h), tone);
        }
        Stripe::Dashes => {
            let period = rng.random_range(40..60);
            c.paint(r, |x, _, v| if x % period < period / 2 { tone } else { v });
        }
        Stripe::Zigzag => {
            let paper = c.px[(y0 * c.w) as usize];
            let zigzag = Pattern::Zigzag {
                period: uniform(rng, (18.0, 28.0)),
                amp: h as f32 / 4.0,
            };
            c.pattern(r, zigzag, paper, tone);
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Stripe {
    Solid,
    Double,
    Dashes,
    Zigzag,
}

const STRIPES: [Stripe; 4] = [
    Stripe::Double,
    Stripe::Dashes,
    Stripe::Solid,
    Stripe::Zigzag,
];

/// Hallway pieces from `palette`, left to right, on the wall between `x0`
/// and `x1` (the gap between two doors).
fn hallway_between(
    c: &mut Canvas,
    palette: &[(Piece, u32)],
    x0: i32,
    x1: i32,
    rng: &mut ChaCha8Rng,
) {
    let mut x = x0 + rng.random_range(10..40);
    while x < x1 - 60 {
        let piece = pick(palette, rng);
        let (lo, hi) = piece.widths();
        let w = rng.random_range(lo..=hi).min(x1 - x);
        if w < lo {
            break;
        }
        draw_piece(c, piece, x, w, rng);
        x += w + rng.random_range(20..60);
    }
}

/// Share of a hallway's doors that are not of the floor's kind.
const ODD_DOOR_SHARE: f32 = 0.25;

/// A door in its frame: glazed (a window above one panel) or two panels.
fn draw_door(c: &mut Canvas, r: Rect, fit: &Fittings, glazed: bool) {
    c.panel(
        Rect::new(r.x0 - 8, r.y0 - 8, r.x1 + 8, r.y1),
        8,
        fit.door_face,
        fit.door_frame,
    );
    let inner = Rect::new(r.x0 + 14, r.y0 + 14, r.x1 - 14, r.y1 - 14);
    if glazed {
        let glass = Rect::new(inner.x0 + 10, inner.y0, inner.x1 - 10, inner.y0 + 80);
        c.gradient(glass, 215.0, 170.0);
        c.outline(glass, 3, fit.door_frame);
        c.outline(
            Rect::new(inner.x0, inner.y0 + 100, inner.x1, inner.y1),
            3,
            fit.door_face - 25.0,
        );
    } else {
        let mid = (inner.y0 + inner.y1) / 2;
        c.outline(
            Rect::new(inner.x0, inner.y0, inner.x1, mid - 6),
            4,
            fit.door_face - 30.0,
        );
        c.outline(
            Rect::new(inner.x0, mid + 6, inner.x1, inner.y1),
            4,
            fit.door_face - 30.0,
        );
    }
    let hy = (r.y0 + r.y1) / 2 + 10;
    c.fill(Rect::new(r.x1 - 30, hy, r.x1 - 10, hy + 6), 230.0);
    c.disc((r.x1 - 28) as f32, (hy + 3) as f32, 5.0, 200.0);
}

/// Draw a piece with its left edge at `x`, `w` wide.
fn draw_piece(c: &mut Canvas, piece: Piece, x: i32, w: i32, rng: &mut ChaCha8Rng) {
    let x1 = x + w;
    match piece {
        Piece::Window => draw_window(c, x, x1, rng),
        Piece::BlindWindow => draw_blind_window(c, x, x1, rng),
        Piece::Poster => draw_poster(c, x, x1, rng),
        Piece::NoticeBoard => draw_notice_board(c, x, x1, rng),
        Piece::Shelf => draw_shelf(c, x, x1, rng),
        Piece::Counter => draw_counter(c, x, x1, rng),
        Piece::Fridge => draw_fridge(c, x, x1, rng),
        Piece::Stove => draw_stove(c, x, x1, rng),
        Piece::Clock => draw_clock(c, x, x1, rng),
        Piece::Desk => draw_desk(c, x, x1, rng),
        Piece::Whiteboard => draw_whiteboard(c, x, x1, rng),
        Piece::Plant => draw_plant(c, x, x1, rng),
        Piece::FilingCabinet => draw_filing_cabinet(c, x, x1, rng),
        Piece::Copier => draw_copier(c, x, x1, rng),
        Piece::PaperShelf => draw_paper_shelf(c, x, x1, rng),
        Piece::Bins => draw_bins(c, x, x1, rng),
        Piece::Reception => draw_reception(c, x, x1, rng),
        Piece::Sofa => draw_sofa(c, x, x1, rng),
        Piece::Directory => draw_directory(c, x, x1, rng),
        Piece::Radiator => draw_radiator(c, x, x1, rng),
        Piece::Extinguisher => draw_extinguisher(c, x, x1, rng),
        Piece::Table => draw_table(c, x, x1, rng),
    }
}

/// A window with mullions and a row of distant buildings outside.
fn draw_window(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, uniform(rng, (95.0, 115.0)) as i32, x1, 270);
    c.panel(r, 8, 0.0, 235.0);
    let glass = r.inset(8);
    let top = uniform(rng, (220.0, 250.0));
    c.gradient(glass, top, top - 60.0);
    // Something outside: a row of distant buildings.
    let mut bx = glass.x0;
    while bx < glass.x1 {
        let bw = rng.random_range(20..50);
        let bh = rng.random_range(20..70);
        let tone = uniform(rng, (120.0, 170.0));
        c.fill(
            Rect::new(bx, glass.y1 - bh, (bx + bw).min(glass.x1), glass.y1),
            tone,
        );
        bx += bw + rng.random_range(0..10);
    }
    let panes = rng.random_range(2..=4);
    for i in 1..panes {
        let mx = glass.x0 + glass.w() * i / panes;
        c.fill(Rect::new(mx - 3, glass.y0, mx + 3, glass.y1), 235.0);
    }
    let my = glass.y0 + glass.h() / 3;
    c.fill(Rect::new(glass.x0, my - 3, glass.x1, my + 3), 235.0);
    c.fill(Rect::new(x - 6, 270, x1 + 6, 280), 210.0);
}

/// A window with its blind half down.
fn draw_blind_window(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 100, x1, 265);
    c.panel(r, 7, 0.0, 220.0);
    let glass = r.inset(7);
    c.gradient(glass, 245.0, 185.0);
    let slat = rng.random_range(7..11);
    let tone = uniform(rng, (150.0, 190.0));
    let open = rng.random_range(glass.h() / 3..glass.h() * 2 / 3);
    c.paint(
        Rect::new(glass.x0, glass.y0, glass.x1, glass.y0 + open),
        |_, y, v| {
            if (y - glass.y0) % slat < 2 {
                tone - 60.0
            } else {
                v * 0.5 + tone * 0.5
            }
        },
    );
    c.line(
        ((glass.x1 - 12) as f32, glass.y0 as f32),
        ((glass.x1 - 12) as f32, (glass.y0 + open + 40) as f32),
        2,
        60.0,
    );
}

/// A framed poster: a pattern and a caption.
fn draw_poster(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let y0 = rng.random_range(110..150);
    let h = rng.random_range(120..170);
    let r = Rect::new(x, y0, x1, y0 + h);
    let paper = uniform(rng, (200.0, 245.0));
    let ink = uniform(rng, (20.0, 90.0));
    c.panel(r, 5, paper, 30.0);
    let art = Rect::new(r.x0 + 12, r.y0 + 12, r.x1 - 12, r.y1 - 34);
    c.pattern(art, Pattern::random(rng), paper, ink);
    c.glyph_rows(
        Rect::new(r.x0 + 12, r.y1 - 28, r.x1 - 12, r.y1 - 6),
        rng,
        14,
        ink,
    );
}

/// A cork board with pinned sheets of text.
fn draw_notice_board(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 120, x1, 260);
    let cork = uniform(rng, (110.0, 140.0));
    c.panel(r, 6, cork, 60.0);
    let inner = r.inset(6);
    c.paint(inner, |_, _, v| v + uniform(rng, (-14.0, 14.0)));
    for _ in 0..rng.random_range(3..7) {
        let pw = rng.random_range(36..64).min(inner.w() - 4);
        let ph = rng.random_range(40..70).min(inner.h() - 4);
        let px = rng.random_range(inner.x0..=(inner.x1 - pw).max(inner.x0));
        let py = rng.random_range(inner.y0..=(inner.y1 - ph).max(inner.y0));
        let sheet = Rect::new(px, py, px + pw, py + ph);
        c.panel(sheet, 1, uniform(rng, (210.0, 245.0)), 150.0);
        c.glyph_rows(sheet.inset(5), rng, 8, 40.0);
        c.disc((px + pw / 2) as f32, (py + 3) as f32, 3.0, 20.0);
    }
}

/// A bookcase full of books.
fn draw_shelf(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let top = rng.random_range(90..130);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let wood = uniform(rng, (70.0, 110.0));
    c.panel(r, 6, wood - 25.0, wood);
    let board_h = rng.random_range(52..64);
    let mut y = r.y0 + 6;
    while y + board_h < r.y1 {
        // Books: vertical spines of random width, height and tone.
        let mut bx = r.x0 + 6;
        while bx < r.x1 - 14 {
            let bw = rng.random_range(6..16).min(r.x1 - 6 - bx);
            let bh = rng.random_range(board_h * 5 / 10..board_h - 6);
            if chance(rng, 0.85) {
                let tone = uniform(rng, (40.0, 230.0));
                let book = Rect::new(bx, y + board_h - bh, bx + bw, y + board_h);
                c.fill(book, tone);
                c.fill(
                    Rect::new(bx, y + board_h - bh + 6, bx + bw, y + board_h - bh + 8),
                    255.0 - tone,
                );
            }
            bx += bw + rng.random_range(0..3);
        }
        c.fill(Rect::new(r.x0, y + board_h, r.x1, y + board_h + 6), wood);
        y += board_h + 6;
    }
}

/// A kitchen run: wall cabinets, tiled splash-back, worktop, base cabinets.
fn draw_counter(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    // Upper cabinets, tiled splash-back, worktop, lower cabinets.
    let face = uniform(rng, (170.0, 230.0));
    let edge = face - 70.0;
    let doors = (w / rng.random_range(55..80)).max(2);
    for (y0, y1) in [(96, 190), (258, SKIRTING_Y)] {
        for i in 0..doors {
            let dx0 = x + w * i / doors;
            let dx1 = x + w * (i + 1) / doors;
            let d = Rect::new(dx0, y0, dx1, y1);
            c.panel(d, 3, face, edge);
            let hx = if i % 2 == 0 { dx1 - 14 } else { dx0 + 10 };
            let hy = if y0 < 200 { y1 - 30 } else { y0 + 12 };
            c.fill(Rect::new(hx, hy, hx + 4, hy + 22), 40.0);
        }
    }
    let splash = Rect::new(x, 190, x1, 246);
    let cell = uniform(rng, (9.0, 15.0));
    let tile = uniform(rng, (180.0, 240.0));
    c.paint(splash, |px, py, _| {
        let u = ((px - x) as f32 / cell).fract();
        let v = ((py - 190) as f32 / cell).fract();
        if u < 0.15 || v < 0.15 {
            tile - 80.0
        } else {
            tile
        }
    });
    c.fill(
        Rect::new(x - 4, 246, x1 + 4, 258),
        uniform(rng, (30.0, 80.0)),
    );
    // A few things on the worktop.
    for _ in 0..rng.random_range(1..4) {
        let jx = rng.random_range(x + 10..(x1 - 40).max(x + 11));
        let jh = rng.random_range(20..45);
        let jw = rng.random_range(14..30);
        c.panel(
            Rect::new(jx, 246 - jh, jx + jw, 246),
            2,
            uniform(rng, (30.0, 220.0)),
            20.0,
        );
    }
}

/// A tall fridge with a note and magnets.
fn draw_fridge(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 90, x1, SKIRTING_Y);
    let face = uniform(rng, (200.0, 240.0));
    c.panel(r, 4, face, face - 80.0);
    let split = 90 + rng.random_range(80..110);
    c.fill(Rect::new(x, split, x1, split + 4), face - 80.0);
    c.fill(Rect::new(x1 - 18, split - 60, x1 - 12, split - 10), 60.0);
    c.fill(Rect::new(x1 - 18, split + 14, x1 - 12, split + 90), 60.0);
    // Magnets and a note.
    let note = Rect::new(x + 20, split + 30, x + 70, split + 90);
    c.panel(note, 1, 245.0, 160.0);
    c.glyph_rows(note.inset(5), rng, 8, 50.0);
    for _ in 0..4 {
        let mx = uniform(rng, ((x + 10) as f32, (x1 - 25) as f32));
        let my = uniform(rng, (100.0, (split - 10) as f32));
        c.disc(mx, my, 5.0, uniform(rng, (20.0, 120.0)));
    }
}

/// A cooker with an oven door and hobs under an extractor hood.
fn draw_stove(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let r = Rect::new(x, 246, x1, SKIRTING_Y);
    c.panel(r, 4, 60.0, 30.0);
    let oven = Rect::new(x + 14, 280, x1 - 14, SKIRTING_Y - 10);
    c.panel(oven, 4, 25.0, 150.0);
    c.fill(Rect::new(oven.x0 + 10, 288, oven.x1 - 10, 292), 200.0);
    let knobs = rng.random_range(3..=5);
    for i in 0..knobs {
        let kx = x + 20 + i * (w - 40) / (knobs - 1);
        c.disc(kx as f32, 262.0, 6.0, 200.0);
        c.disc(kx as f32, 262.0, 2.0, 30.0);
    }
    // Extractor hood with a grille.
    let hood = Rect::new(x + 10, 110, x1 - 10, 170);
    c.panel(hood, 3, 180.0, 90.0);
    c.pattern(
        hood.inset(12),
        Pattern::Stripes {
            period: 8.0,
            angle: 0.0,
        },
        180.0,
        90.0,
    );
    c.fill(Rect::new(x, 240, x1, 248), 40.0);
    for i in 0..2 {
        for j in 0..2 {
            let bx = x + w / 4 + i * w / 2;
            c.ring(bx as f32, 232.0 - j as f32 * 6.0, 16.0, 3.0, 50.0);
        }
    }
}

/// A wall clock with ticks and hands.
fn draw_clock(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let cy = uniform(rng, (120.0, 150.0));
    let r = (w / 2 - 4) as f32;
    c.disc(cx, cy, r, 240.0);
    c.ring(cx, cy, r, 4.0, 30.0);
    for i in 0..12 {
        let a = i as f32 * std::f32::consts::TAU / 12.0;
        c.line(
            (cx + 0.75 * r * a.cos(), cy + 0.75 * r * a.sin()),
            (cx + 0.9 * r * a.cos(), cy + 0.9 * r * a.sin()),
            2,
            40.0,
        );
    }
    for (len, a) in [
        (0.5, uniform(rng, (0.0, std::f32::consts::TAU))),
        (0.8, uniform(rng, (0.0, std::f32::consts::TAU))),
    ] {
        c.line(
            (cx, cy),
            (cx + len * r * a.cos(), cy + len * r * a.sin()),
            3,
            20.0,
        );
    }
}

/// A desk with drawers, a monitor showing text, a keyboard and a chair, under a shelf of binders.
fn draw_desk(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(245..262);
    let wood = uniform(rng, (80.0, 150.0));
    // A wall shelf of binders above the desk.
    let sy = rng.random_range(92..104);
    c.fill(Rect::new(x + 10, sy + 40, x1 - 10, sy + 46), wood - 20.0);
    let mut bx = x + 14;
    while bx < x1 - 30 {
        let bw = rng.random_range(12..22);
        let tone = uniform(rng, (40.0, 220.0));
        let binder = Rect::new(bx, sy + rng.random_range(0..6), bx + bw, sy + 40);
        c.panel(binder, 1, tone, tone - 40.0);
        c.ring(
            (bx + bw / 2) as f32,
            (sy + 28) as f32,
            4.0,
            2.0,
            255.0 - tone,
        );
        bx += bw + rng.random_range(0..3);
    }
    c.fill(Rect::new(x, top, x1, top + 10), wood);
    c.fill(
        Rect::new(x + 6, top + 10, x + 16, SKIRTING_Y + 4),
        wood - 30.0,
    );
    c.fill(
        Rect::new(x1 - 16, top + 10, x1 - 6, SKIRTING_Y + 4),
        wood - 30.0,
    );
    // Drawer unit.
    let dr = Rect::new(x1 - 90, top + 10, x1 - 20, SKIRTING_Y);
    c.panel(dr, 3, wood - 10.0, wood - 50.0);
    for k in 1..3 {
        let y = dr.y0 + dr.h() * k / 3;
        c.fill(Rect::new(dr.x0, y - 1, dr.x1, y + 2), wood - 50.0);
    }
    // Monitor with text on it, keyboard.
    let mw = rng.random_range(100..140).min(w - 40);
    let mx = x + rng.random_range(10..(w - mw - 10).max(11));
    let screen = Rect::new(mx, top - 100, mx + mw, top - 22);
    c.panel(screen, 5, 30.0, 15.0);
    let text = uniform(rng, (170.0, 230.0));
    c.glyph_rows(screen.inset(9), rng, 8, text);
    c.fill(
        Rect::new(mx + mw / 2 - 5, top - 22, mx + mw / 2 + 5, top),
        40.0,
    );
    c.fill(
        Rect::new(mx + mw / 2 - 25, top - 4, mx + mw / 2 + 25, top),
        40.0,
    );
    let kb = Rect::new(mx + 5, top - 8, mx + mw - 5, top);
    c.pattern(
        kb,
        Pattern::Checker {
            cell: 4.0,
            angle: 0.0,
        },
        60.0,
        170.0,
    );
    // A chair back.
    let chx = mx + mw / 2 - 35;
    c.panel(Rect::new(chx, top - 40, chx + 70, top + 40), 4, 45.0, 25.0);
}

/// A whiteboard with writing and a box-and-arrow diagram.
fn draw_whiteboard(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 105, x1, 245);
    c.panel(r, 6, 238.0, 130.0);
    let inner = r.inset(16);
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0, inner.x1, inner.y0 + 60),
        rng,
        14,
        50.0,
    );
    // A diagram: boxes and arrows.
    let by = inner.y0 + 70;
    let n = rng.random_range(2..4);
    let bw = inner.w() / (2 * n);
    for i in 0..n {
        let bx = inner.x0 + i * 2 * bw;
        let b = Rect::new(bx, by, bx + bw, (by + 36).min(inner.y1));
        c.outline(b, 2, 60.0);
        if i + 1 < n {
            let ay = (by + 18) as f32;
            c.line(((bx + bw) as f32, ay), ((bx + 2 * bw) as f32, ay), 2, 60.0);
        }
    }
    c.fill(Rect::new(x + 10, 245, x1 - 10, 252), 110.0);
}

/// A potted plant: strokes fanning out of a pot.
fn draw_plant(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let pot = Rect::new(x + w / 4, 280, x1 - w / 4, SKIRTING_Y + 4);
    c.panel(pot, 3, uniform(rng, (60.0, 120.0)), 40.0);
    for _ in 0..rng.random_range(14..24) {
        let a = uniform(rng, (-2.7, -0.45));
        let len = uniform(rng, (50.0, 130.0));
        let tip = (cx + len * a.cos(), 280.0 + len * a.sin());
        c.line((cx, 280.0), tip, 3, uniform(rng, (20.0, 80.0)));
        c.disc(
            tip.0,
            tip.1,
            uniform(rng, (5.0, 9.0)),
            uniform(rng, (30.0, 90.0)),
        );
    }
}

/// A filing cabinet with labelled drawers.
fn draw_filing_cabinet(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(200..240);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (100.0, 180.0));
    c.panel(r, 3, face, face - 60.0);
    let drawers = rng.random_range(2..=4);
    for k in 0..drawers {
        let y0 = top + (SKIRTING_Y - top) * k / drawers;
        let y1 = top + (SKIRTING_Y - top) * (k + 1) / drawers;
        c.outline(Rect::new(x + 4, y0 + 3, x1 - 4, y1 - 3), 2, face - 60.0);
        c.fill(
            Rect::new(x + w / 2 - 14, y0 + 12, x + w / 2 + 14, y0 + 17),
            40.0,
        );
        let label = Rect::new(x + w / 2 - 16, y0 + 22, x + w / 2 + 16, y0 + 34);
        if label.y1 < y1 - 3 {
            c.panel(label, 1, 235.0, 60.0);
            c.glyph_rows(label.inset(2), rng, 7, 30.0);
        }
    }
}

/// A copier with its control panel and paper drawers.
fn draw_copier(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(190..215);
    let body = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (180.0, 225.0));
    c.panel(body, 4, face, face - 90.0);
    // Lid, output tray, control panel with a screen and buttons.
    c.fill(Rect::new(x - 6, top - 14, x1 - 40, top), face - 30.0);
    c.fill(Rect::new(x1 - 50, top - 24, x1 + 8, top - 14), face - 50.0);
    let screen = Rect::new(x1 - 80, top + 12, x1 - 20, top + 40);
    c.panel(screen, 2, 60.0, 20.0);
    c.glyph_rows(screen.inset(4), rng, 7, 200.0);
    for i in 0..3 {
        for j in 0..2 {
            c.disc(
                (x1 - 75 + i * 20) as f32,
                (top + 52 + j * 14) as f32,
                4.0,
                50.0,
            );
        }
    }
    // Paper drawers.
    let drawers = rng.random_range(2..=3);
    for k in 0..drawers {
        let y = top + 70 + k * (SKIRTING_Y - top - 70) / drawers;
        c.fill(Rect::new(x + 6, y, x1 - 6, y + 3), face - 90.0);
        c.fill(
            Rect::new(x + w / 2 - 20, y + 10, x + w / 2 + 20, y + 15),
            50.0,
        );
    }
    c.pattern(
        Rect::new(x + 10, top + 14, x + 60, top + 50),
        Pattern::Stripes {
            period: 6.0,
            angle: 0.0,
        },
        face,
        face - 60.0,
    );
}

/// Metal shelving stacked with reams and labelled boxes.
fn draw_paper_shelf(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 110, x1, SKIRTING_Y);
    let metal = uniform(rng, (90.0, 130.0));
    c.outline(r, 6, metal);
    let levels = 4;
    for k in 0..levels {
        let y1 = r.y0 + 6 + (r.h() - 12) * (k + 1) / levels;
        c.fill(Rect::new(r.x0, y1 - 5, r.x1, y1), metal);
        // Stacked reams: thin stripes, boxes with labels.
        let mut bx = r.x0 + 8;
        while bx < r.x1 - 30 {
            let bw = rng.random_range(30..60).min(r.x1 - 8 - bx);
            let bh = rng.random_range(25..48);
            let b = Rect::new(bx, y1 - 5 - bh, bx + bw, y1 - 5);
            if chance(rng, 0.5) {
                c.paint(b, |_, y, _| if (y - b.y0) % 5 < 1 { 170.0 } else { 240.0 });
            } else {
                let tone = uniform(rng, (90.0, 170.0));
                c.panel(b, 2, tone, tone - 50.0);
                let l = Rect::new(b.x0 + 5, b.y0 + 6, b.x1 - 5, b.y0 + 16);
                c.panel(l, 1, 230.0, 80.0);
                c.glyph_rows(l.inset(2), rng, 6, 30.0);
            }
            bx += bw + rng.random_range(2..8);
        }
    }
}

/// Recycling bins with their marks.
fn draw_bins(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let n = rng.random_range(2..=3);
    let bw = w / n;
    for i in 0..n {
        let bx = x + i * bw;
        let top = rng.random_range(250..275);
        let tone = uniform(rng, (40.0, 200.0));
        let b = Rect::new(bx + 4, top, bx + bw - 4, SKIRTING_Y + 4);
        c.panel(b, 3, tone, tone - 40.0);
        c.fill(Rect::new(b.x0 - 3, top, b.x1 + 3, top + 8), tone - 40.0);
        // Recycling mark: a ring and a glyph row.
        c.ring(
            ((b.x0 + b.x1) / 2) as f32,
            (top + 35) as f32,
            12.0,
            3.0,
            255.0 - tone,
        );
        c.glyph_rows(
            Rect::new(b.x0 + 6, top + 54, b.x1 - 6, top + 66),
            rng,
            8,
            255.0 - tone,
        );
    }
}

/// A reception desk with a slatted front under a logo sign.
fn draw_reception(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(235..255);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (90.0, 160.0));
    c.fill(Rect::new(x - 10, top - 12, x1 + 10, top), face + 60.0);
    // Slatted front.
    let period = rng.random_range(10..18);
    c.paint(r, |px, _, _| {
        if (px - x) % period < 3 {
            face - 50.0
        } else {
            face
        }
    });
    // A logo sign on the wall above.
    let logo = Rect::new(x + w / 4, 110, x1 - w / 4, 175);
    c.panel(logo, 3, 50.0, 20.0);
    c.glyph_rows(
        Rect::new(logo.x0 + 12, logo.y0 + 14, logo.x1 - 12, logo.y1 - 10),
        rng,
        20,
        230.0,
    );
    c.ring((logo.x0 - 30) as f32, 142.0, 24.0, 6.0, 50.0);
}

/// A sofa under a framed picture.
fn draw_sofa(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let tone = uniform(rng, (50.0, 120.0));
    let back = Rect::new(x + 10, 240, x1 - 10, 295);
    c.panel(back, 4, tone, tone - 30.0);
    let seat = Rect::new(x, 290, x1, 325);
    c.panel(seat, 4, tone + 15.0, tone - 30.0);
    let n = rng.random_range(2..=3);
    for i in 1..n {
        let cx = x + w * i / n;
        c.fill(Rect::new(cx - 2, 245, cx + 2, 325), tone - 35.0);
    }
    c.fill(Rect::new(x + 10, 325, x + 20, SKIRTING_Y + 6), 30.0);
    c.fill(Rect::new(x1 - 20, 325, x1 - 10, SKIRTING_Y + 6), 30.0);
    // A framed picture above.
    let pic = Rect::new(x + w / 4, 115, x1 - w / 4, 200);
    c.panel(pic, 6, 200.0, 50.0);
    c.pattern(pic.inset(10), Pattern::random(rng), 210.0, 80.0);
}

/// A dark directory board with light lettering.
fn draw_directory(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 110, x1, 270);
    c.panel(r, 5, 45.0, 20.0);
    let inner = r.inset(12);
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0, inner.x1, inner.y0 + 22),
        rng,
        18,
        235.0,
    );
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0 + 34, inner.x1, inner.y1),
        rng,
        10,
        200.0,
    );
}

/// A finned radiator.
fn draw_radiator(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 265, x1, 330);
    let tone = uniform(rng, (200.0, 235.0));
    c.paint(
        r,
        |px, _, _| if (px - x) % 12 < 4 { tone - 70.0 } else { tone },
    );
    c.outline(r, 3, tone - 80.0);
    c.fill(Rect::new(x + 6, 330, x + 12, SKIRTING_Y), 80.0);
}

/// A fire extinguisher under its sign.
fn draw_extinguisher(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let body = Rect::new(x + w / 2 - 14, 250, x + w / 2 + 14, 320);
    c.fill(body, 70.0);
    c.disc(cx, 250.0, 14.0, 70.0);
    c.fill(Rect::new(x + w / 2 - 5, 226, x + w / 2 + 5, 240), 30.0);
    c.line((cx + 5.0, 230.0), (cx + 22.0, 270.0), 3, 25.0);
    c.fill(Rect::new(body.x0 + 4, 275, body.x1 - 4, 295), 225.0);
    // The sign above it.
    let sign = Rect::new(x + 2, 160, x1 - 2, 205);
    c.panel(sign, 3, 70.0, 230.0);
    c.glyph_rows(sign.inset(8), rng, 10, 235.0);
}

/// A table with chairs and a mug.
fn draw_table(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(255..270);
    let tone = uniform(rng, (70.0, 140.0));
    c.fill(Rect::new(x, top, x1, top + 10), tone);
    c.fill(
        Rect::new(x + 12, top + 10, x + 22, SKIRTING_Y + 8),
        tone - 30.0,
    );
    c.fill(
        Rect::new(x1 - 22, top + 10, x1 - 12, SKIRTING_Y + 8),
        tone - 30.0,
    );
    // Chairs: backs above the table top.
    let chairs = rng.random_range(2..=3);
    for i in 0..chairs {
        let chx = x + 20 + i * (w - 60) / chairs;
        c.panel(Rect::new(chx, top - 50, chx + 44, top), 4, 40.0, 20.0);
    }
    // A mug or two.
    let mx = x + rng.random_range(20..(w - 30).max(21));
    c.panel(Rect::new(mx, top - 16, mx + 12, top), 1, 230.0, 80.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_spec() -> BuildingSpec {
        BuildingSpec {
            enroll_views_per_room: 2,
            walk_frames_per_room: 2,
            covered_frames: 1,
            ..BuildingSpec::default()
        }
    }

    #[test]
    fn default_spec_is_valid() {
        BuildingSpec::default().validate().unwrap();
    }

    fn check_invalid(edit: impl FnOnce(&mut BuildingSpec), expected: &str) {
        let mut spec = BuildingSpec::default();
        edit(&mut spec);
        let err = spec.validate().unwrap_err().to_string();
        assert!(err.contains(expected), "{err}");
    }

    #[test]
    fn invalid_specs_say_what_is_wrong() {
        check_invalid(|s| s.rooms.clear(), "no rooms");
        check_invalid(|s| s.rooms[0].label = "Floor1__x".into(), "a-z");
        check_invalid(|s| s.rooms[0].label = "floor1___x".into(), "empty level");
        check_invalid(|s| s.rooms[0].label = "floor1__".into(), "empty level");
        check_invalid(|s| s.rooms[0].label = "_floor1".into(), "empty level");
        check_invalid(|s| s.rooms[0].label = "".into(), "is empty");
        check_invalid(
            |s| s.rooms[1].label = s.rooms[0].label.clone(),
            "appears twice",
        );
        check_invalid(|s| s.route.clear(), "route is empty");
        check_invalid(|s| s.route.push("floor9__attic".into()), "floor9__attic");
        check_invalid(|s| s.enroll_views_per_room = 0, "enroll_views_per_room");
        check_invalid(|s| s.walk_frames_per_room = 0, "walk_frames_per_room");
        check_invalid(|s| s.frame_interval = Duration::ZERO, "frame_interval");
    }

    #[test]
    fn floor_and_area_split_like_the_decision_logic() {
        assert_eq!(floor_of("floor2__printer_room"), "floor2");
        assert_eq!(area_of("floor2__printer_room"), "printer_room");
        assert_eq!(floor_of("kitchen"), "kitchen");
        assert_eq!(area_of("kitchen"), "kitchen");
    }

    #[test]
    fn enrolment_offsets_span_the_wall() {
        let (lo, hi) = offset_range();
        assert_eq!(enrolment_offsets(1), vec![(lo + hi) / 2.0]);
        let o = enrolment_offsets(8);
        assert_eq!(o.len(), 8);
        assert_eq!(o[0], lo);
        assert!((o[7] - hi).abs() < 1e-3);
    }

    #[test]
    fn walk_offsets_keep_away_from_enrolment_offsets() {
        for (views, frames) in [(1, 5), (3, 7), (8, 10), (8, 31), (40, 12)] {
            let spec = BuildingSpec {
                enroll_views_per_room: views,
                walk_frames_per_room: frames,
                ..BuildingSpec::default()
            };
            let enrol = enrolment_offsets(views);
            let gap = walk_gap(&enrol);
            assert!(gap > 0.0);
            let (lo, hi) = offset_range();
            for step in walk_plan(&spec, &enrol) {
                let Some(o) = step.offset else { continue };
                assert!((lo..=hi).contains(&o), "{o}");
                let nearest = enrol.iter().map(|e| (e - o).abs()).fold(f32::MAX, f32::min);
                assert!(
                    nearest >= gap - 1e-3,
                    "{views} {frames}: {o} {nearest} < {gap}"
                );
            }
        }
    }

    #[test]
    fn covered_frames_sit_in_the_middle_visit() {
        let spec = BuildingSpec::default();
        let plan = walk_plan(&spec, &enrolment_offsets(spec.enroll_views_per_room));
        let covered: Vec<usize> = (0..plan.len())
            .filter(|&i| plan[i].offset.is_none())
            .collect();
        assert_eq!(covered.len(), spec.covered_frames);
        let middle = &spec.route[spec.route.len() / 2];
        assert!(covered.iter().all(|&i| &plan[i].place == middle));
        // Visible frames of the same visit come before and after them.
        assert_eq!(&plan[covered[0] - 1].place, middle);
        assert_eq!(&plan[covered[covered.len() - 1] + 1].place, middle);
    }

    #[test]
    fn streams_differ_by_tag_and_seed() {
        let draw = |seed, tag: &str| stream(seed, &[tag]).random::<u64>();
        assert_eq!(draw(1, "a"), draw(1, "a"));
        assert_ne!(draw(1, "a"), draw(1, "b"));
        assert_ne!(draw(1, "a"), draw(2, "a"));
        // Tags are separated: ["ab", "c"] is not ["a", "bc"].
        assert_ne!(
            stream(1, &["ab", "c"]).random::<u64>(),
            stream(1, &["a", "bc"]).random::<u64>()
        );
    }

    #[test]
    fn views_have_the_camera_size() {
        let b = generate(&small_spec()).unwrap();
        for v in &b.enrolment {
            assert_eq!(v.image.dimensions(), (VIEW_WIDTH, VIEW_HEIGHT));
        }
        for r in &b.rooms {
            assert_eq!(r.panorama.dimensions(), (PANORAMA_WIDTH, PANORAMA_HEIGHT));
        }
    }

    #[test]
    fn spoken_names_come_from_labels() {
        let b = generate(&small_spec()).unwrap();
        let printer = b
            .rooms
            .iter()
            .find(|r| r.label == "floor2__printer_room")
            .unwrap();
        assert_eq!(printer.spoken, "floor 2, printer room");
    }

    #[test]
    fn blur_keeps_a_constant_image() {
        let px = vec![77.0; 12];
        assert!(
            binomial_blur(&px, 4, 3)
                .iter()
                .all(|&v| (v - 77.0).abs() < 1e-4)
        );
    }

    #[test]
    fn bilinear_interpolates_between_pixels() {
        let img = GrayImage::from_raw(2, 1, vec![0, 100]).unwrap();
        assert!((bilinear(&img, 0.25, 0.0) - 25.0).abs() < 1e-4);
        assert_eq!(bilinear(&img, -5.0, 3.0), 0.0);
        assert_eq!(bilinear(&img, 9.0, 0.0), 100.0);
    }
}
