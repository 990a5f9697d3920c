//! What to generate: the rooms with their labels and kinds, the walker's
//! route and the counts ([`BuildingSpec`]), checked before anything is
//! drawn; and why a building could not be made ([`DemoError`]).

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Duration;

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

/// What to generate. [`generate()`](super::generate) checks it ([`BuildingSpec::validate`]).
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
