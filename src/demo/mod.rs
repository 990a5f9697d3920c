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
//! # Layout
//! - `spec`: what to generate ([`BuildingSpec`]) and its checks.
//! - `walk`: the walk script: enrolment offsets and the wearer's route.
//! - `camera`: filming a panorama as a chest camera, and covered frames.
//! - `room`: the fittings of a kind of room, the shell, hallways, light.
//! - `furniture`: the pieces a room is furnished with and their drawing.
//! - `canvas`: the float canvas, drawing primitives and textures.
//! - `random`: one ChaCha8 stream per room, view and frame.
//! - `files`: the JPEG frames, labels CSVs and panoramas on disk.
//!
//! Invariants:
//! - Pure and deterministic: the same spec gives identical images on every
//!   run, whatever the number of threads (every room, view and frame draws
//!   from its own ChaCha8 stream keyed by seed and purpose). Across
//!   platforms the math library's `exp` and `sin_cos` may differ in the last
//!   bit, which can move a pixel by one level. Only [`write()`] (`files`)
//!   touches files.
//! - Every view is `VIEW_WIDTH` x `VIEW_HEIGHT` and samples only inside its
//!   room's panorama (offsets stay [`VIEW_MARGIN`] from the ends).
//! - A walk view is never an enrolment view: its offset keeps at least
//!   [`MIN_WALK_GAP`] pixels (or just under half the enrolment spacing, if
//!   that is less) from every enrolment offset of its room, and its
//!   perturbations come from another random stream.
//! - Covered frames are near-black (mean luma well under
//!   [`crate::recognizer::quality::DEFAULT_DARK_MEAN`]); the walker stands still
//!   while they last, so their ground-truth place is the room they are in.

mod camera;
mod canvas;
mod files;
mod furniture;
mod random;
mod room;
mod spec;
mod walk;

pub use files::{DemoFiles, write};
pub use spec::{BuildingSpec, DemoError, RoomKind, RoomSpec};

use std::time::Duration;

use image::GrayImage;
use rayon::prelude::*;

use crate::speech::wording::spoken_name;
use camera::{covered_frame, film};
use random::stream;
use room::draw_room;
use walk::{enrolment_offsets, walk_plan};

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
}
