//! A site of several buildings: `<site>/buildings.toml` says which floors
//! each building holds, and the recognizer then matches a frame against
//! the building the wearer is in, not against the whole site.
//!
//! ```toml
//! # building = its floors (a floor is the first level of a place label)
//! north = ["floor1", "floor2", "floor3"]
//! south = ["s1", "s2"]
//! ```
//!
//! Which building the wearer is in comes from vision ([`BuildingSearch`]):
//! the whole site is searched until, in [`LOCK_FRAMES`] usable frames in a
//! row, one building's best place leads every other building's by the
//! *lead*; from then on each frame is matched against that building (and
//! the floors no building lists) alone, and every [`CHECK_EVERY`]th usable
//! frame against everything again, which lets go of the building as soon as
//! it no longer leads so. A lost camera lets go too: the wearer may have
//! walked anywhere.
//!
//! Why the lead: a frame matched against one building gives its places the
//! scores a whole-site search gives them, and the other buildings' places
//! the -1 of a place without landmarks. Were that all, the filter would
//! decide as on a site of that building alone, whose frames lead their
//! runner-up by more than on the whole site: measured on ie-tower cut into
//! "buildings" of alike floors (`eval --buildings`), keeping to a building
//! on its best place alone named 1-4 places on unenrolled floors, all
//! wrong, where the whole site names none. The lead is the decision's
//! largest full margin (0.4 by default): the other buildings' places trail
//! by at least that, so every margin gate of the filter gives the frame its
//! full weight with them or without them, and their likelihoods are
//! `e^-32` or less either way. Buildings that look alike never lead so,
//! and are searched whole, as before.
//!
//! Invariants: an absent file, or one of fewer than two buildings, is no
//! partition (every frame searches everything, as before); a file that does
//! not parse, or that puts a floor in two buildings, is an error naming it.
//! A listed floor no place is on is allowed (enrolled later).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::landmarks::Level;

pub const BUILDINGS_FILE: &str = "buildings.toml";

/// Usable frames in a row in which one building leads by the lead before
/// the search keeps to it. One frame is not enough (a second visit's best
/// place is on the wrong floor in most frames, so a building can be wrong
/// too); three cost three whole-site searches after each start or loss.
pub const LOCK_FRAMES: u32 = 3;

/// While kept to a building, every this-many-th usable frame is matched
/// against the whole site: a tenth of the whole-site cost, and a wearer who
/// walked into another building is found within ten frames.
pub const CHECK_EVERY: u32 = 10;

#[derive(Debug, thiserror::Error)]
pub enum BuildingsError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a buildings file: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// Building name -> the floors it holds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Buildings(pub BTreeMap<String, Vec<String>>);

impl Buildings {
    /// Read `<site>/buildings.toml`; an absent file is no buildings.
    pub fn load(dir: &Path) -> Result<Buildings, BuildingsError> {
        let path = dir.join(BUILDINGS_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => Buildings::parse(&text, &path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(BuildingsError::Read { path, source }),
        }
    }

    /// Read a buildings file at `path` (`eval --buildings`); it must exist.
    pub fn read(path: &Path) -> Result<Buildings, BuildingsError> {
        let text = std::fs::read_to_string(path).map_err(|source| BuildingsError::Read {
            path: path.to_owned(),
            source,
        })?;
        Buildings::parse(&text, path)
    }

    fn parse(text: &str, path: &Path) -> Result<Buildings, BuildingsError> {
        let invalid = |reason: String| BuildingsError::Invalid {
            path: path.to_owned(),
            reason,
        };
        let map: BTreeMap<String, Vec<String>> =
            toml::from_str(text).map_err(|e| invalid(e.message().to_owned()))?;
        let mut building_of: BTreeMap<&str, &str> = BTreeMap::new();
        for (building, floors) in &map {
            for floor in floors {
                if let Some(other) = building_of.insert(floor, building) {
                    return Err(invalid(format!(
                        "floor {floor:?} is in both {other:?} and {building:?}"
                    )));
                }
            }
        }
        Ok(Buildings(map))
    }

    /// Each place's building index (in name order), None for a place on a
    /// floor no building lists; None for every place without a partition
    /// (fewer than two buildings).
    pub fn of_places<S: AsRef<str>>(&self, labels: &[S]) -> Vec<Option<u32>> {
        let building_of: BTreeMap<&str, u32> = self
            .0
            .values()
            .enumerate()
            .flat_map(|(b, floors)| floors.iter().map(move |f| (f.as_str(), b as u32)))
            .collect();
        labels
            .iter()
            .map(|l| {
                (self.0.len() >= 2)
                    .then(|| building_of.get(Level::Floor.of(l.as_ref())).copied())
                    .flatten()
            })
            .collect()
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.keys().map(String::as_str)
    }
}

/// Which landmarks a frame is matched against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// The whole site.
    All,
    /// One building's places and the places no building holds.
    Building(u32),
}

/// Which building the wearer is in, from the frames' best places (see the
/// module's header).
#[derive(Debug, Clone)]
pub struct BuildingSearch {
    of_place: Vec<Option<u32>>,
    /// How far a building's best place must lead every other building's.
    lead: f32,
    kept: Option<u32>,
    /// The building of the last frames' best places and how many in a row.
    streak: Option<(u32, u32)>,
    /// Usable frames since the last whole-site search while kept.
    since_check: u32,
}

impl BuildingSearch {
    /// None when the places hold fewer than two buildings: nothing to keep
    /// to. `lead`: see the module's header.
    pub fn new(of_place: Vec<Option<u32>>, lead: f32) -> Option<BuildingSearch> {
        let mut seen: Vec<u32> = of_place.iter().flatten().copied().collect();
        seen.sort_unstable();
        seen.dedup();
        (seen.len() >= 2).then_some(BuildingSearch {
            of_place,
            lead,
            kept: None,
            streak: None,
            since_check: 0,
        })
    }

    /// The building the search keeps to, if any.
    pub fn kept(&self) -> Option<u32> {
        self.kept
    }

    pub fn of_place(&self) -> &[Option<u32>] {
        &self.of_place
    }

    /// What the next usable frame is to be matched against.
    pub fn next_search(&mut self) -> Search {
        match self.kept {
            Some(_) if self.since_check + 1 >= CHECK_EVERY => {
                self.since_check = 0;
                Search::All
            }
            Some(b) => {
                self.since_check += 1;
                Search::Building(b)
            }
            None => Search::All,
        }
    }

    /// The per-place scores of a frame matched as `searched` said.
    pub fn observe(&mut self, searched: Search, per_place: &[f32]) {
        if searched != Search::All {
            return;
        }
        // Kept to a building that still leads: stay (whatever place of no
        // building is best: the lobby is searched with every building).
        if let Some(b) = self.kept {
            if self.lead_of(b, per_place) >= self.lead {
                return;
            }
            self.let_go();
        }
        // The building of the best place some building holds.
        let building = per_place
            .iter()
            .zip(&self.of_place)
            .filter_map(|(&s, &of)| of.map(|b| (b, s)))
            .fold((None, f32::NEG_INFINITY), |best, (b, s)| {
                if s > best.1 { (Some(b), s) } else { best }
            })
            .0;
        let Some(building) = building.filter(|&b| self.lead_of(b, per_place) >= self.lead) else {
            self.let_go();
            return;
        };
        let run = match self.streak {
            Some((b, n)) if b == building => n + 1,
            _ => 1,
        };
        self.streak = Some((building, run));
        if run >= LOCK_FRAMES {
            self.kept = Some(building);
            self.since_check = 0;
        }
    }

    /// How far the best of what searching `building` alone matches leads
    /// the best of what it does not.
    fn lead_of(&self, building: u32, per_place: &[f32]) -> f32 {
        let (mut searched, mut not) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for (&s, &of) in per_place.iter().zip(&self.of_place) {
            let slot = if of.is_some_and(|o| o != building) {
                &mut not
            } else {
                &mut searched
            };
            *slot = slot.max(s);
        }
        searched - not
    }

    /// No building leads: search the whole site, and count afresh.
    fn let_go(&mut self) {
        self.kept = None;
        self.streak = None;
    }

    /// The camera was lost: the wearer may be anywhere.
    pub fn reset(&mut self) {
        self.kept = None;
        self.streak = None;
        self.since_check = 0;
    }

    /// Whole-site scores as a search of `searched` would have given them:
    /// the other buildings' places get a place without landmarks' -1 (what
    /// the evaluation replays from whole-site scores).
    pub fn restrict(&self, searched: Search, per_place: &mut [f32]) {
        if let Search::Building(b) = searched {
            for (s, of) in per_place.iter_mut().zip(&self.of_place) {
                if of.is_some_and(|o| o != b) {
                    *s = -1.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) {
        std::fs::write(dir.join(BUILDINGS_FILE), text).unwrap();
    }

    #[test]
    fn places_get_their_floors_building_and_unlisted_floors_none() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(Buildings::load(dir.path()).unwrap(), Buildings::default());
        write(
            dir.path(),
            "north = [\"n1\", \"n2\"]\nsouth = [\"s1\", \"unused\"]\n",
        );
        let b = Buildings::load(dir.path()).unwrap();
        assert_eq!(b.names().collect::<Vec<_>>(), ["north", "south"]);
        let labels = ["n1__hall", "s1__hall", "lobby", "n2__kitchen"];
        assert_eq!(b.of_places(&labels), [Some(0), Some(1), None, Some(0)]);
        // One building is no partition.
        write(dir.path(), "north = [\"n1\", \"n2\"]\n");
        let one = Buildings::load(dir.path()).unwrap();
        assert_eq!(one.of_places(&labels), [None; 4]);
        assert!(BuildingSearch::new(one.of_places(&labels), 0.4).is_none());
    }

    #[test]
    fn a_bad_file_is_an_error_naming_it_and_what() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "north = [\"n1\"]\nsouth = [\"n1\"]\n");
        let err = Buildings::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("buildings.toml is not a buildings file"),
            "{err}"
        );
        assert!(
            err.contains("\"n1\" is in both \"north\" and \"south\""),
            "{err}"
        );
        write(dir.path(), "north = 3\n");
        let err = Buildings::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("buildings.toml is not a buildings file"),
            "{err}"
        );
    }

    /// Places 0-1 in building 0, 2-3 in building 1, 4 in none.
    fn search() -> BuildingSearch {
        BuildingSearch::new(vec![Some(0), Some(0), Some(1), Some(1), None], 0.4).unwrap()
    }

    fn best_at(place: usize) -> Vec<f32> {
        let mut s = vec![0.1; 5];
        s[place] = 0.6;
        s
    }

    /// Frames whose best place is `places[i]`, through `search`; what each searched.
    fn walk(search: &mut BuildingSearch, places: &[usize]) -> Vec<Search> {
        places
            .iter()
            .map(|&p| {
                let s = search.next_search();
                let mut scores = best_at(p);
                search.restrict(s, &mut scores);
                search.observe(s, &scores);
                s
            })
            .collect()
    }

    #[test]
    fn three_frames_in_one_building_keep_the_search_there_and_checks_come_every_tenth() {
        let mut s = search();
        // A broken streak keeps the whole search; a place of no building
        // is searched with every building, and its lead counts for the
        // building of the best place some building holds.
        let searched = walk(&mut s, &[0, 2, 1, 4, 2, 0, 4, 1]);
        assert_eq!(searched, [Search::All; 8]);
        assert_eq!(s.kept(), Some(0));
        let searched = walk(&mut s, &[0; 20]);
        let whole: Vec<usize> = (0..20).filter(|&i| searched[i] == Search::All).collect();
        assert_eq!(whole, [9, 19]);
        assert!(
            searched
                .iter()
                .all(|&x| x == Search::All || x == Search::Building(0))
        );
    }

    #[test]
    fn a_building_that_does_not_lead_by_the_margin_is_never_kept_to() {
        let mut s = search();
        let close = [0.6, 0.1, 0.25, 0.1, 0.1];
        for _ in 0..10 {
            assert_eq!(s.next_search(), Search::All);
            s.observe(Search::All, &close);
        }
        assert_eq!(s.kept(), None);
        // Kept, a check where it leads too little lets go.
        walk(&mut s, &[0, 0, 0]);
        assert_eq!(s.kept(), Some(0));
        while s.next_search() != Search::All {}
        s.observe(Search::All, &close);
        assert_eq!(s.kept(), None);
    }

    #[test]
    fn a_check_that_finds_another_building_lets_go_and_a_loss_does_too() {
        let mut s = search();
        walk(&mut s, &[0, 0, 0]);
        assert_eq!(s.kept(), Some(0));
        // Kept: the other building's best is not even seen between checks.
        walk(&mut s, &[2; 9]);
        assert_eq!(s.kept(), Some(0));
        // The check sees it: the whole site again, and three frames there keep to it.
        assert_eq!(walk(&mut s, &[2]), [Search::All]);
        assert_eq!(s.kept(), None);
        walk(&mut s, &[3, 2]);
        assert_eq!(s.kept(), Some(1));
        s.reset();
        assert_eq!(s.kept(), None);
        assert_eq!(walk(&mut s, &[2]), [Search::All]);
    }

    #[test]
    fn restricted_scores_are_those_of_a_site_of_that_building_alone() {
        let s = search();
        let mut scores = vec![0.5, 0.4, 0.9, 0.3, 0.2];
        s.restrict(Search::All, &mut scores);
        assert_eq!(scores, [0.5, 0.4, 0.9, 0.3, 0.2]);
        s.restrict(Search::Building(0), &mut scores);
        assert_eq!(scores, [0.5, 0.4, -1.0, -1.0, 0.2]);
    }
}
