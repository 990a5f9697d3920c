//! The site's floor heights (`<site>/floors.json`): per floor, its height in
//! metres relative to the other floors, measured by a barometer during
//! enrolment. The decision filter uses them to carry its floor belief along
//! a lift or stair ride (`Hierarchy::with_floor_heights`).
//!
//! A barometer's zero drifts with the weather (up to about 8 m an hour), so
//! only heights measured in one *session* (one enrolment's pressure track)
//! are comparable, and across sessions only differences count: a new
//! session is aligned to the stored heights through the floors both share
//! (the mean offset over the shared floors), then averaged in. A session
//! sharing no floor with the stored ones is kept apart, in its own group,
//! until a later session links the groups; the site uses the group with the
//! most floors. A single-floor camera enrolment is linked to the previous
//! one if it came within [`LINK_SECONDS`] (the weather moves the zero by
//! well under a metre in that time).
//!
//! ```json
//! {"version": 1,
//!  "groups": [{"floor10": {"height_m": 0.0, "sessions": 2},
//!              "floor14": {"height_m": 14.37, "sessions": 1}}],
//!  "last_reading": {"floor": "floor14", "altitude_m": 101.2, "unix_seconds": 1765000000}}
//! ```
//!
//! Written atomically like every site file (temporary file, fsync, rename,
//! fsync of the folder). A missing file means no floor heights: vision only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::binfile::{self, FileError};

pub const FLOORS_FILE: &str = "floors.json";
const FLOORS_VERSION: u32 = 1;
/// Two single-floor readings this close in time (s) are one session.
pub const LINK_SECONDS: f64 = 300.0;
/// A shared floor further than this (m) from where the stored heights put
/// it after alignment is worth a warning: a wrong floor label, or a sensor
/// problem during the session.
pub const DISAGREEMENT_M: f64 = 1.5;

#[derive(Debug, thiserror::Error)]
pub enum FloorsError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a floors file: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("{path} has format version {found}, this roomsense reads version {FLOORS_VERSION}")]
    Version { path: PathBuf, found: u32 },
}

/// One floor's stored height.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorHeight {
    pub height_m: f64,
    /// Sessions averaged into it.
    pub sessions: u32,
}

/// The last single-floor reading (camera enrolment), to link the next one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reading {
    pub floor: String,
    /// Barometric altitude (m, ISA) of the mean pressure on that floor.
    pub altitude_m: f64,
    pub unix_seconds: f64,
}

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorHeights {
    pub version: u32,
    /// Floors whose heights are comparable, one map per group.
    pub groups: Vec<BTreeMap<String, FloorHeight>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_reading: Option<Reading>,
}

/// What adding a session did.
#[derive(Debug, Clone, PartialEq)]
pub enum Merged {
    /// Aligned through these floors; `worst_m` is the largest disagreement
    /// of a shared floor after alignment (0 with one shared floor).
    Aligned { shared: Vec<String>, worst_m: f64 },
    /// The site's first floor heights.
    First,
    /// No floor in common with the stored ones: kept as a group of its own.
    KeptApart,
    /// Nothing to add (no floor in the session, or one known floor alone).
    Empty,
}

impl FloorHeights {
    /// Read `<site>/floors.json`; an absent file is an empty set.
    pub fn load(dir: &Path) -> Result<FloorHeights, FloorsError> {
        let path = dir.join(FLOORS_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(FloorHeights::default());
            }
            Err(source) => return Err(FloorsError::Read { path, source }),
        };
        let floors: FloorHeights =
            serde_json::from_str(&text).map_err(|e| FloorsError::Invalid {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        if floors.version != FLOORS_VERSION {
            return Err(FloorsError::Version {
                path,
                found: floors.version,
            });
        }
        for (name, f) in floors.groups.iter().flatten() {
            if !f.height_m.is_finite() || f.height_m.abs() > 10_000.0 {
                return Err(FloorsError::Invalid {
                    path,
                    reason: format!("floor {name:?} has height {}", f.height_m),
                });
            }
        }
        Ok(floors)
    }

    /// Call floor `from` `to` (the helper renamed it); false if unknown.
    pub fn rename_floor(&mut self, from: &str, to: &str) -> bool {
        let mut renamed = false;
        for group in &mut self.groups {
            if let Some(h) = group.remove(from) {
                group.insert(to.to_owned(), h);
                renamed = true;
            }
        }
        if let Some(r) = &mut self.last_reading
            && r.floor == from
        {
            r.floor = to.to_owned();
            renamed = true;
        }
        renamed
    }

    /// Write `<site>/floors.json` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), FloorsError> {
        let path = dir.join(FLOORS_FILE);
        let mut out = self.clone();
        out.version = FLOORS_VERSION;
        let text = serde_json::to_string_pretty(&out).map_err(|e| FloorsError::Invalid {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        binfile::write_atomic(&path, format!("{text}\n").as_bytes())?;
        Ok(())
    }

    /// The heights the site uses: the group with the most floors (the
    /// earliest of equal ones), shifted so its lowest floor is at 0.
    pub fn heights(&self) -> BTreeMap<String, f64> {
        let Some(best) = self
            .groups
            .iter()
            .enumerate()
            .max_by_key(|(i, g)| (g.len(), std::cmp::Reverse(*i)))
            .map(|(_, g)| g)
        else {
            return BTreeMap::new();
        };
        let low = best
            .values()
            .map(|f| f.height_m)
            .fold(f64::INFINITY, f64::min);
        best.iter()
            .map(|(k, f)| (k.clone(), f.height_m - low))
            .collect()
    }

    /// Add one session's floor heights (any common zero).
    pub fn merge_session(&mut self, session: &BTreeMap<String, f64>) -> Merged {
        let session: BTreeMap<String, f64> = session
            .iter()
            .filter(|(_, h)| h.is_finite())
            .map(|(k, h)| (k.clone(), *h))
            .collect();
        if session.is_empty() {
            return Merged::Empty;
        }
        let sharing: Vec<usize> = (0..self.groups.len())
            .filter(|&g| session.keys().any(|k| self.groups[g].contains_key(k)))
            .collect();
        let Some(&target) = sharing.first() else {
            let first = self.groups.is_empty();
            self.groups.push(
                session
                    .into_iter()
                    .map(|(k, h)| {
                        (
                            k,
                            FloorHeight {
                                height_m: h,
                                sessions: 1,
                            },
                        )
                    })
                    .collect(),
            );
            return if first {
                Merged::First
            } else {
                Merged::KeptApart
            };
        };
        // The session on the target group's zero.
        let offset = mean_offset(&self.groups[target], &session);
        let aligned: BTreeMap<String, f64> = session
            .iter()
            .map(|(k, h)| (k.clone(), h + offset))
            .collect();
        let shared: Vec<String> = aligned
            .keys()
            .filter(|k| self.groups[target].contains_key(*k))
            .cloned()
            .collect();
        let worst_m = shared
            .iter()
            .map(|k| (aligned[k] - self.groups[target][k].height_m).abs())
            .fold(0.0, f64::max);
        // Other groups the session links are moved onto the target's zero
        // and joined to it (the highest index first, so indices stay valid).
        for &g in sharing.iter().skip(1).rev() {
            let group = self.groups.remove(g);
            let as_session: BTreeMap<String, f64> =
                group.iter().map(|(k, f)| (k.clone(), f.height_m)).collect();
            let shift = mean_offset_maps(&aligned, &as_session);
            // `g` > `target`: the target's index is unchanged.
            let target_group = &mut self.groups[target];
            for (k, f) in group {
                average_into(target_group, &k, f.height_m + shift, f.sessions);
            }
        }
        let target_group = &mut self.groups[target];
        for (k, h) in aligned {
            average_into(target_group, &k, h, 1);
        }
        Merged::Aligned { shared, worst_m }
    }

    /// A single-floor reading (camera enrolment): linked with the previous
    /// one into a two-floor session if it came within [`LINK_SECONDS`],
    /// else only remembered. Returns what merging did.
    pub fn add_reading(&mut self, reading: Reading) -> Merged {
        let linked = self.last_reading.take().filter(|prev| {
            let dt = reading.unix_seconds - prev.unix_seconds;
            (0.0..=LINK_SECONDS).contains(&dt)
        });
        let mut session = BTreeMap::new();
        if let Some(prev) = &linked {
            session.insert(prev.floor.clone(), prev.altitude_m);
        }
        // The latest reading of a floor wins over an earlier one of the same floor.
        session.insert(reading.floor.clone(), reading.altitude_m);
        self.last_reading = Some(reading);
        if session.len() < 2
            && self
                .groups
                .iter()
                .any(|g| g.contains_key(&self_floor(&session)))
        {
            // One known floor alone says nothing new.
            return Merged::Empty;
        }
        // Two linked floors, or a new floor kept for a later link.
        self.merge_session(&session)
    }
}

fn self_floor(session: &BTreeMap<String, f64>) -> String {
    session.keys().next().cloned().unwrap_or_default()
}

/// Mean of (stored - session) over shared floors (0 if none).
fn mean_offset(group: &BTreeMap<String, FloorHeight>, session: &BTreeMap<String, f64>) -> f64 {
    let stored: BTreeMap<String, f64> =
        group.iter().map(|(k, f)| (k.clone(), f.height_m)).collect();
    mean_offset_maps(&stored, session)
}

fn mean_offset_maps(reference: &BTreeMap<String, f64>, other: &BTreeMap<String, f64>) -> f64 {
    let diffs: Vec<f64> = other
        .iter()
        .filter_map(|(k, h)| reference.get(k).map(|r| r - h))
        .collect();
    if diffs.is_empty() {
        0.0
    } else {
        diffs.iter().sum::<f64>() / diffs.len() as f64
    }
}

fn average_into(group: &mut BTreeMap<String, FloorHeight>, floor: &str, h: f64, n: u32) {
    match group.get_mut(floor) {
        Some(f) => {
            let total = f.sessions + n;
            f.height_m = (f.height_m * f64::from(f.sessions) + h * f64::from(n)) / f64::from(total);
            f.sessions = total;
        }
        None => {
            group.insert(
                floor.to_owned(),
                FloorHeight {
                    height_m: h,
                    sessions: n,
                },
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(pairs: &[(&str, f64)]) -> BTreeMap<String, f64> {
        pairs.iter().map(|(k, h)| ((*k).to_owned(), *h)).collect()
    }

    #[test]
    fn sessions_align_through_shared_floors_and_only_differences_count() {
        let mut f = FloorHeights::default();
        assert_eq!(
            f.merge_session(&session(&[("floor10", 100.0), ("floor14", 114.4)])),
            Merged::First
        );
        // Another day, another zero: floor 14 and floor 18, 14.4 m apart.
        let m = f.merge_session(&session(&[("floor14", -3.0), ("floor18", 11.4)]));
        let Merged::Aligned { shared, worst_m } = m else {
            panic!("{m:?}")
        };
        assert_eq!(shared, ["floor14"]);
        assert_eq!(worst_m, 0.0);
        let h = f.heights();
        assert!((h["floor10"] - 0.0).abs() < 1e-9);
        assert!((h["floor14"] - 14.4).abs() < 1e-9);
        assert!((h["floor18"] - 28.8).abs() < 1e-9);
    }

    #[test]
    fn a_session_sharing_nothing_is_kept_apart_until_one_links_it() {
        let mut f = FloorHeights::default();
        f.merge_session(&session(&[
            ("floor10", 0.0),
            ("floor11", 3.6),
            ("floor12", 7.2),
        ]));
        assert_eq!(
            f.merge_session(&session(&[("floor20", 50.0), ("floor21", 53.6)])),
            Merged::KeptApart
        );
        assert_eq!(f.groups.len(), 2);
        // The site uses the larger group only.
        assert_eq!(f.heights().len(), 3);
        // A walk from floor 12 to floor 20 links both.
        let m = f.merge_session(&session(&[("floor12", 1.0), ("floor20", 29.8)]));
        assert!(matches!(m, Merged::Aligned { .. }), "{m:?}");
        assert_eq!(f.groups.len(), 1);
        let h = f.heights();
        assert_eq!(h.len(), 5);
        assert!((h["floor20"] - 36.0).abs() < 1e-9, "{h:?}");
        assert!((h["floor21"] - 39.6).abs() < 1e-9, "{h:?}");
    }

    #[test]
    fn disagreements_are_averaged_and_reported() {
        let mut f = FloorHeights::default();
        f.merge_session(&session(&[("floor1", 0.0), ("floor2", 4.0)]));
        let m = f.merge_session(&session(&[("floor1", 10.0), ("floor2", 13.0)]));
        // Offsets 0 - 10 and 4 - 13, mean -9.5: aligned 0.5 and 3.5 against 0 and 4.
        let Merged::Aligned { worst_m, .. } = m else {
            panic!("{m:?}")
        };
        assert!((worst_m - 0.5).abs() < 1e-9, "{worst_m}");
        let h = f.heights();
        assert!((h["floor2"] - h["floor1"] - 3.5).abs() < 1e-9, "{h:?}");
        assert_eq!(f.groups[0]["floor1"].sessions, 2);
    }

    #[test]
    fn camera_readings_close_in_time_link_two_floors() {
        let mut f = FloorHeights::default();
        let r = |floor: &str, alt: f64, at: f64| Reading {
            floor: floor.into(),
            altitude_m: alt,
            unix_seconds: at,
        };
        assert_eq!(f.add_reading(r("floor3", 60.0, 1000.0)), Merged::First);
        // Two minutes later, 7.2 m up: linked.
        let m = f.add_reading(r("floor5", 67.2, 1120.0));
        assert!(matches!(m, Merged::Aligned { .. }), "{m:?}");
        assert!((f.heights()["floor5"] - 7.2).abs() < 1e-9);
        // An hour later the zero has moved: not linked, nothing learnt.
        let m = f.add_reading(r("floor9", 500.0, 4720.0));
        assert_eq!(m, Merged::KeptApart);
        assert_eq!(f.heights().len(), 2);
        // A known floor alone adds nothing.
        assert_eq!(f.add_reading(r("floor3", 80.0, 9000.0)), Merged::Empty);
        assert!((f.heights()["floor5"] - 7.2).abs() < 1e-9);
    }

    #[test]
    fn the_file_round_trips_atomically_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        assert!(FloorHeights::load(dir.path()).unwrap().groups.is_empty());
        let mut f = FloorHeights::default();
        f.merge_session(&session(&[("floor1", 0.0), ("floor2", 3.6)]));
        f.save(dir.path()).unwrap();
        let back = FloorHeights::load(dir.path()).unwrap();
        assert_eq!(back.heights(), f.heights());
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
        std::fs::write(
            dir.path().join(FLOORS_FILE),
            "{\"version\": 1, \"groups\": [{\"f\": {\"height_m\": 1}}]}",
        )
        .unwrap();
        let err = FloorHeights::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("floors.json") && err.contains("sessions"),
            "{err}"
        );
        std::fs::write(
            dir.path().join(FLOORS_FILE),
            "{\"version\": 9, \"groups\": []}",
        )
        .unwrap();
        let err = FloorHeights::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("version 9"), "{err}");
    }
}
