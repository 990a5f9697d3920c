//! Edits that read no landmark's descriptor: a place's spoken name (in
//! the site's own language or another), a floor's or a kind of area's
//! label, an enrolment (landmarks and places added) and a removal. They
//! read the places at the head of `landmarks.bin` (its header checked, its
//! stored checksum read from its end) and the journal's records since (a
//! removal also each landmark's place and source, from
//! [`super::landmark_index`]), and append one record: the places changed,
//! the landmarks removed and added. Renaming a place of a 200 MB campus
//! reads a few hundred KB instead of loading the site (see the README's
//! cost section).
//!
//! The landmarks' checksum is not checked here (it covers bytes not read);
//! the daemon's load checks it, as it always did. The model file must be
//! there, as a whole load asks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::binfile::{self, FileError, Header, Stamp};
use super::journal::{self, Delta, GONE};
use super::landmark_index::{self, Directory, Indexed};
use super::landmarks::{
    Edited, LANDMARKS_FILE, LANDMARKS_MAGIC, LANDMARKS_VERSION, Landmark, LandmarkError,
    LandmarkSink, Level, Place, Site, SiteLock, Stored, check_spoken, check_text, edit_as,
    keep_landmarks, model_file, parse_landmarks, parse_places, recording, source_matches,
};
use super::names::SpokenNames;
use crate::speech::wording::spoken_name;

/// A site's places and their names per language, loaded without its
/// landmarks or model, for [`Site::edit_places`].
#[derive(Debug, Clone)]
pub struct PlaceBook {
    pub dir: PathBuf,
    places: Vec<Place>,
    /// The places' names per language (`names.toml`).
    pub names: SpokenNames,
    /// Landmarks on disk (counted through the journal, not read).
    landmarks: usize,
    /// The model the landmarks were computed with.
    fingerprint: u64,
    /// Landmarks this edit adds.
    added: Vec<Landmark>,
    /// Each landmark's place and source, for a removal
    /// ([`Site::edit_removing`]); `None` for the other edits.
    keys: Option<Keys>,
    /// What this edit removes: landmarks (increasing indices) and, when a
    /// place went with its last landmark, where each place moves.
    removed: Vec<u32>,
    place_map: Option<Vec<u32>>,
}

impl PlaceBook {
    /// The places of the site in `dir` as they are (under the reader's
    /// lock), without reading its landmarks.
    pub fn read(dir: &Path) -> Result<PlaceBook, LandmarkError> {
        Site::require_site(dir)?;
        <PlaceBook as Edited>::load_shared(dir)
    }

    pub fn places(&self) -> &[Place] {
        &self.places
    }

    /// Landmarks the site holds (counted through the journal, not read),
    /// those this edit adds included.
    pub fn landmark_count(&self) -> usize {
        self.landmarks + self.added.len() - self.removed.len()
    }

    /// Remove the landmarks of the place `label` (those from `source`
    /// alone, matched as [`super::landmarks::source_matches`] matches) and
    /// the place with its last one, as [`Site::remove`] does; how many.
    /// Only in [`Site::edit_removing`], once per edit.
    pub fn remove(&mut self, label: &str, source: Option<&str>) -> Result<usize, LandmarkError> {
        let invalid = |reason: &str| LandmarkError::Invalid {
            path: self.dir.clone(),
            reason: reason.into(),
        };
        if self.keys.is_none() {
            return Err(invalid(
                "a removal needs the site loaded by Site::edit_removing",
            ));
        }
        if !self.removed.is_empty() || self.place_map.is_some() || !self.added.is_empty() {
            return Err(invalid("one removal per edit, and nothing added with it"));
        }
        let Some(p) = self.places.iter().position(|x| x.label == label) else {
            return Ok(0);
        };
        let of_place = self
            .keys
            .as_mut()
            .map_or(Ok(Vec::new()), |k| k.of_place(p))?;
        let removed: Vec<u32> = of_place
            .iter()
            .filter(|(_, s)| source.is_none_or(|wanted| source_matches(s, wanted)))
            .map(|&(i, _)| i)
            .collect();
        if of_place.len() == removed.len() {
            let gone = p as u32;
            let map = (0..self.places.len() as u32)
                .map(|q| match q.cmp(&gone) {
                    std::cmp::Ordering::Less => q,
                    std::cmp::Ordering::Equal => GONE,
                    std::cmp::Ordering::Greater => q - 1,
                })
                .collect();
            self.places.remove(p);
            self.place_map = Some(map);
        }
        let n = removed.len();
        self.removed = removed;
        Ok(n)
    }

    /// The distinct recordings of the place `label` (for an error that
    /// says what there is); empty without the keys.
    pub fn recordings_of(&mut self, label: &str) -> Result<Vec<String>, LandmarkError> {
        let (Some(p), Some(keys)) = (
            self.places.iter().position(|x| x.label == label),
            self.keys.as_mut(),
        ) else {
            return Ok(Vec::new());
        };
        let mut out: Vec<String> = keys
            .of_place(p)?
            .iter()
            .map(|(_, source)| recording(source).to_owned())
            .collect();
        out.sort_unstable();
        out.dedup();
        Ok(out)
    }

    pub(super) fn into_places(self) -> (Vec<Place>, SpokenNames) {
        (self.places, self.names)
    }

    /// Add the landmarks `scratch` holds from index `from` on, and their
    /// places that are new (with their names): what an enrolment computed
    /// on a site loaded earlier ([`Site::load_to_enrol`], or any site).
    /// Refused if the model changed since.
    pub fn append_from(&mut self, scratch: &Site, from: usize) -> Result<usize, LandmarkError> {
        if !self.removed.is_empty() || self.place_map.is_some() {
            return Err(LandmarkError::Invalid {
                path: self.dir.clone(),
                reason: "nothing is added in an edit that removes".into(),
            });
        }
        if scratch.model.fingerprint() != self.fingerprint {
            return Err(LandmarkError::ModelChanged {
                path: self.dir.clone(),
            });
        }
        let new = scratch.landmarks.get(from..).unwrap_or(&[]);
        for l in new {
            let place = &scratch.places[l.place as usize];
            let index = match self.places.iter().position(|p| p.label == place.label) {
                Some(i) => i,
                None => {
                    self.places.push(place.clone());
                    self.places.len() - 1
                }
            };
            self.added.push(Landmark {
                place: index as u32,
                source: l.source.clone(),
                descriptor: l.descriptor.clone(),
            });
        }
        Ok(new.len())
    }

    /// Give the place `label` the spoken name `spoken`; false (changing
    /// nothing) when the site has no such place. A name that says nothing
    /// is refused, as a site's file refuses it.
    pub fn rename(&mut self, label: &str, spoken: &str) -> Result<bool, LandmarkError> {
        check_spoken(spoken).map_err(|reason| LandmarkError::Invalid {
            path: self.dir.clone(),
            reason: format!("name {spoken:?} {reason}"),
        })?;
        Ok(match self.places.iter_mut().find(|p| p.label == label) {
            Some(place) => {
                place.spoken = spoken.to_owned();
                true
            }
            None => false,
        })
    }

    /// [`Site::relabel`] on the places alone.
    pub fn relabel(
        &mut self,
        level: Level,
        from: &str,
        to: &str,
    ) -> Result<Vec<usize>, LandmarkError> {
        relabel(
            &self.dir,
            &mut self.places,
            &mut self.names,
            level,
            from,
            to,
        )
        .map(|r| r.places)
    }

    /// The places at the head of the base, the journal's edits applied to
    /// them and to a count of the landmarks; with `keys`, to what a removal
    /// reads of each landmark's place and source too ([`Keys`]), the index
    /// written when `index` (under the writer's lock) if it has none of
    /// this base.
    pub(super) fn load(dir: &Path) -> Result<(PlaceBook, Stored), LandmarkError> {
        PlaceBook::load_keyed(dir, false, false)
    }

    fn load_keyed(
        dir: &Path,
        keys: bool,
        index: bool,
    ) -> Result<(PlaceBook, Stored), LandmarkError> {
        let path = dir.join(LANDMARKS_FILE);
        let (shape, mut places, base) =
            binfile::read_head(&path, LANDMARKS_MAGIC, LANDMARKS_VERSION, |_, r| {
                parse_places(r).map_err(|reason| LandmarkError::Invalid {
                    path: path.clone(),
                    reason,
                })
            })?;
        let model = model_file(dir, shape.fingerprint);
        std::fs::metadata(&model).map_err(|source| FileError::Read {
            path: model,
            source,
        })?;
        let keys = keys.then(|| Keys::of_base(dir, base, shape, places.len(), index));
        let mut sink = Landmarks {
            count: shape.count as usize,
            keys,
        };
        let journal = journal::replay(dir, base, &shape, &mut places, &mut sink)?;
        let book = PlaceBook {
            dir: dir.to_owned(),
            places,
            names: SpokenNames::load(dir)?,
            landmarks: sink.count,
            fingerprint: shape.fingerprint,
            added: Vec::new(),
            keys: sink.keys,
            removed: Vec::new(),
            place_map: None,
        };
        let stored = Stored {
            base,
            shape,
            journal,
        };
        Ok((book, stored))
    }
}

/// A landmark's place and source.
#[derive(Debug, Clone)]
struct Key {
    place: u32,
    source: String,
}

/// What a removal reads of the landmarks' places and sources: of the
/// base's, those of one place at a time from `landmarks.index`, the
/// journal's edits applied to the place each is of and to where it is (a
/// removal then costs the place it removes, not the site); the landmarks
/// the journal added, whole (they are in the journal read anyway).
#[derive(Debug, Clone)]
struct Keys {
    dir: PathBuf,
    base: Stamp,
    shape: Header,
    /// The base's landmarks by place: from the index, or read from the
    /// base (no index of it, or a block that did not read).
    of_base: BaseKeys,
    /// Where each of the base's places is now (`GONE` once removed).
    now: Vec<u32>,
    /// The base's landmarks the journal removed (increasing).
    removed: Vec<u32>,
    /// The landmarks the journal added and kept, in order: after the
    /// base's that are kept.
    added: Vec<Key>,
    /// Write the index when the base is read (under the writer's lock).
    index: bool,
}

#[derive(Debug, Clone)]
enum BaseKeys {
    Indexed(Directory),
    /// To be read from the base when first asked for.
    Unread,
    Read(Vec<Vec<Indexed>>),
}

impl Keys {
    /// The keys of the base `base` (`shape` its header, `places` its
    /// places), from its index when it has one; else read when first asked
    /// for ([`Keys::of_place`]).
    fn of_base(dir: &Path, base: Stamp, shape: Header, places: usize, index: bool) -> Keys {
        let of_base = match landmark_index::open(dir, base, shape.count, places) {
            Some(directory) => BaseKeys::Indexed(directory),
            None => BaseKeys::Unread,
        };
        Keys {
            dir: dir.to_owned(),
            base,
            shape,
            of_base,
            now: (0..places as u32).collect(),
            removed: Vec::new(),
            added: Vec::new(),
            index,
        }
    }

    /// The base's landmarks of its place `place`.
    fn base_block(&mut self, place: usize) -> Result<Vec<Indexed>, LandmarkError> {
        if let BaseKeys::Indexed(directory) = &self.of_base {
            match directory.block(place) {
                Some(block) => return Ok(block),
                None => self.of_base = BaseKeys::Unread,
            }
        }
        if let BaseKeys::Unread = self.of_base {
            self.of_base = BaseKeys::Read(self.read_base()?);
        }
        match &self.of_base {
            BaseKeys::Read(read) => Ok(read.get(place).cloned().unwrap_or_default()),
            BaseKeys::Indexed(_) | BaseKeys::Unread => unreachable!("read above"),
        }
    }

    /// The base's keys read whole (checked as a whole load checks it; the
    /// descriptors are read past), grouped by place, and indexed when
    /// `index`.
    fn read_base(&self) -> Result<Vec<Vec<Indexed>>, LandmarkError> {
        let path = self.dir.join(LANDMARKS_FILE);
        let (_, (places, keys), _) =
            binfile::read_streamed(&path, LANDMARKS_MAGIC, LANDMARKS_VERSION, |header, r| {
                parse_landmarks(&path, header, r, |_, count| {
                    KeyList(Vec::with_capacity(count))
                })
            })?;
        let pairs = keys.0.iter().map(|k| (k.place, k.source.as_str()));
        let of_place = landmark_index::grouped(places.len(), pairs);
        if self.index {
            if let Err(e) = landmark_index::write(&self.dir, self.base, &self.shape, &of_place) {
                tracing::warn!(error = %e, "could not write the landmarks' index");
            }
        }
        Ok(of_place)
    }

    /// The landmarks of the place `place` as they are now: where each is
    /// (increasing) and its source.
    fn of_place(&mut self, place: usize) -> Result<Vec<(u32, String)>, LandmarkError> {
        let mut out = Vec::new();
        // At most one of the base's places is this one: the journal's maps
        // move no two places to one.
        if let Some(b) = self.now.iter().position(|&q| q as usize == place) {
            for l in self.base_block(b)? {
                if self.removed.binary_search(&l.index).is_err() {
                    out.push((l.index - self.removed_before(l.index), l.source));
                }
            }
        }
        let kept_of_base = self.shape.count - self.removed.len() as u32;
        for (i, k) in (kept_of_base..).zip(&self.added) {
            if k.place as usize == place {
                out.push((i, k.source.clone()));
            }
        }
        Ok(out)
    }

    /// How many of the base's landmarks before its `index`th the journal
    /// removed.
    fn removed_before(&self, index: u32) -> u32 {
        self.removed.partition_point(|&r| r < index) as u32
    }

    /// [`LandmarkSink::keep`]: the landmarks at `removed` (where they are
    /// now, increasing) dropped, the places moved through `map`; a
    /// landmark kept in a place mapped to `gone` is an error naming it.
    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String> {
        let kept_of_base = self.shape.count - self.removed.len() as u32;
        let (of_base, of_added) = removed.split_at(removed.partition_point(|&r| r < kept_of_base));
        // Where each removed one is in the base: the nth kept landmark is
        // the nth index the journal has not removed.
        let mut earlier = self.removed.iter().copied().peekable();
        let mut skipped = 0;
        let mut newly = Vec::with_capacity(of_base.len());
        for &r in of_base {
            while earlier.next_if(|&x| x <= r + skipped).is_some() {
                skipped += 1;
            }
            newly.push(r + skipped);
        }
        self.removed.extend(newly);
        self.removed.sort_unstable();
        let of_added: Vec<u32> = of_added.iter().map(|r| r - kept_of_base).collect();
        let mut added = KeyList(std::mem::take(&mut self.added));
        let kept = added.keep(&of_added, map, gone);
        self.added = added.0;
        kept.map_err(|reason| format!("{reason} (of those the journal added)"))?;
        for b in 0..self.now.len() {
            if self.now[b] == gone {
                continue;
            }
            self.now[b] = map(self.now[b]);
            if self.now[b] == gone {
                // A place removed: its landmarks must have gone with it.
                let block = self.base_block(b).map_err(|e| e.to_string())?;
                if let Some(l) = block
                    .iter()
                    .find(|l| self.removed.binary_search(&l.index).is_err())
                {
                    return Err(format!(
                        "landmark {} of the base stays in a removed place",
                        l.index
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Landmarks' keys in order, as a [`LandmarkSink`] (a base read whole, the
/// landmarks a journal added).
#[derive(Debug, Default)]
struct KeyList(Vec<Key>);

impl LandmarkSink for KeyList {
    fn count(&self) -> usize {
        self.0.len()
    }

    fn push(&mut self, landmark: Landmark) {
        self.0.push(Key {
            place: landmark.place,
            source: landmark.source,
        });
    }

    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String> {
        keep_landmarks(removed, map, gone, |keep| {
            let mut index = 0;
            self.0.retain_mut(|k| {
                let kept = keep(index, &mut k.place);
                index += 1;
                kept
            });
        })
    }
}

/// The landmarks as a count and, for a removal, their keys: what the
/// journal's edits do to them.
struct Landmarks {
    count: usize,
    keys: Option<Keys>,
}

impl LandmarkSink for Landmarks {
    fn count(&self) -> usize {
        self.count
    }

    fn push(&mut self, landmark: Landmark) {
        self.count += 1;
        if let Some(keys) = &mut self.keys {
            keys.added.push(Key {
                place: landmark.place,
                source: landmark.source,
            });
        }
    }

    /// The removals were checked against the count by the caller
    /// ([`Delta::apply`]: increasing, below it).
    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String> {
        self.count -= removed.len();
        match &mut self.keys {
            Some(keys) => keys.keep(removed, map, gone),
            None => Ok(()),
        }
    }
}

impl Site {
    /// [`Site::edit`] for an edit of the places alone: `change` gets the
    /// places and their names, not the landmarks, and what it changed is
    /// appended to the journal (the names per language saved as `edit`
    /// saves them). The same lock, history step (`landmarks undo`) and dry
    /// run; the time and I/O are those of the places, not of the site.
    pub fn edit_places<T, E>(
        dir: &Path,
        what: &str,
        dry_run: bool,
        change: impl FnOnce(&mut PlaceBook) -> Result<T, E>,
    ) -> Result<(PlaceBook, T), E>
    where
        E: From<LandmarkError>,
    {
        edit_as(dir, what, dry_run, change)
    }
}

impl Site {
    /// [`Site::edit_places`] for a removal ([`PlaceBook::remove`]): the
    /// book holds each landmark's place and source too, from
    /// `landmarks.index` (a few MB for a campus) or, when it has none of
    /// this base, from the base, which is then indexed.
    pub fn edit_removing<T, E>(
        dir: &Path,
        what: &str,
        dry_run: bool,
        change: impl FnOnce(&mut PlaceBook) -> Result<T, E>,
    ) -> Result<(PlaceBook, T), E>
    where
        E: From<LandmarkError>,
    {
        edit_as(dir, what, dry_run, |keyed: &mut Keyed| change(&mut keyed.0))
            .map(|(keyed, out)| (keyed.0, out))
    }
}

/// A [`PlaceBook`] loaded with its landmarks' keys.
#[derive(Debug)]
struct Keyed(PlaceBook);

impl Edited for Keyed {
    type Before = Vec<Place>;

    fn load_shared(dir: &Path) -> Result<Keyed, LandmarkError> {
        let _lock = SiteLock::shared(dir)?;
        PlaceBook::load_keyed(dir, true, false).map(|(book, _)| Keyed(book))
    }

    fn load_stored(dir: &Path) -> Result<(Keyed, Stored), LandmarkError> {
        PlaceBook::load_keyed(dir, true, true).map(|(book, stored)| (Keyed(book), stored))
    }

    fn before(&self) -> Vec<Place> {
        self.0.before()
    }

    fn names(&self) -> &SpokenNames {
        &self.0.names
    }

    fn commit(&self, before: &Vec<Place>, stored: &Stored) -> Result<(), LandmarkError> {
        self.0.commit(before, stored)
    }
}

impl Edited for PlaceBook {
    type Before = Vec<Place>;

    fn load_shared(dir: &Path) -> Result<PlaceBook, LandmarkError> {
        let _lock = SiteLock::shared(dir)?;
        PlaceBook::load(dir).map(|(book, _)| book)
    }

    fn load_stored(dir: &Path) -> Result<(PlaceBook, Stored), LandmarkError> {
        PlaceBook::load(dir)
    }

    fn before(&self) -> Vec<Place> {
        self.places.clone()
    }

    fn names(&self) -> &SpokenNames {
        &self.names
    }

    /// Append what changed since `before` (the places as loaded, with
    /// `stored` on disk) to the journal; or, when the files would then hold
    /// as many removed landmarks as live ones, write the site whole, as
    /// [`Site::edit`] does (adding never does: it grows the live landmarks
    /// as much as the files; see [`super::journal`]).
    fn commit(&self, before: &Vec<Place>, stored: &Stored) -> Result<(), LandmarkError> {
        if self.places == *before && self.added.is_empty() && self.removed.is_empty() {
            return Ok(());
        }
        let delta = Delta::of_places(
            before,
            &self.places,
            self.place_map.clone(),
            self.landmarks,
            self.removed.clone(),
            self.added.clone(),
        )
        .ok_or_else(|| LandmarkError::Invalid {
            path: self.dir.clone(),
            reason: "an edit of the places moved two places to one".into(),
        })?;
        if stored.compacts(self.added.len(), self.landmark_count()) {
            // Under the writer's lock: the site is as `before` was.
            let mut site = Site::load_unlocked(&self.dir)?;
            delta
                .apply(&mut site.places, &mut site.landmarks)
                .map_err(|reason| LandmarkError::Invalid {
                    path: self.dir.clone(),
                    reason,
                })?;
            return site.save_landmarks();
        }
        stored.append(&self.dir, &delta)
    }
}

/// What [`relabel`] changed.
pub(super) struct Relabelled {
    /// Indices of the places relabelled.
    pub(super) places: Vec<usize>,
    /// The floors' heights, when a floor with a stored height was renamed
    /// (`floors.json` written).
    pub(super) floor_heights: Option<BTreeMap<String, f64>>,
}

/// Relabel `level` `from` as `to` in every place of `dir` that has it (see
/// [`Site::relabel`]).
pub(super) fn relabel(
    dir: &Path,
    places: &mut [Place],
    names: &mut SpokenNames,
    level: Level,
    from: &str,
    to: &str,
) -> Result<Relabelled, LandmarkError> {
    let relabelled = |label: &str| -> Option<String> {
        let mut parts: Vec<&str> = label.split("__").collect();
        if parts.len() < 2 {
            return None;
        }
        let i = match level {
            Level::Floor => 0,
            Level::Area => parts.len() - 1,
        };
        (parts[i] == from).then(|| {
            parts[i] = to;
            parts.join("__")
        })
    };
    let changes: Vec<(usize, String)> = places
        .iter()
        .enumerate()
        .filter_map(|(i, p)| relabelled(&p.label).map(|l| (i, l)))
        .collect();
    for (_, new) in &changes {
        check_text(new, &spoken_name(new)).map_err(|reason| LandmarkError::Invalid {
            path: dir.to_owned(),
            reason: format!("label {new:?} {reason}"),
        })?;
        if places.iter().any(|p| &p.label == new) {
            return Err(LandmarkError::Invalid {
                path: dir.to_owned(),
                reason: format!(
                    "{new:?} is a place already: renaming {from:?} to {to:?} would make two of it"
                ),
            });
        }
    }
    for (i, new) in &changes {
        let place = &mut places[*i];
        let old = std::mem::replace(&mut place.label, new.clone());
        if place.spoken == spoken_name(&old) {
            place.spoken = spoken_name(new);
        }
        for names in names.0.values_mut() {
            if let Some(name) = names.remove(&old) {
                names.insert(new.clone(), name);
            }
        }
    }
    let mut floor_heights = None;
    if level == Level::Floor && !changes.is_empty() {
        let mut floors = super::floors::FloorHeights::load(dir)?;
        if floors.rename_floor(from, to) {
            floors.save(dir)?;
            floor_heights = Some(floors.heights());
        }
    }
    Ok(Relabelled {
        places: changes.into_iter().map(|(i, _)| i).collect(),
        floor_heights,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::recognizer::journal::JOURNAL_FILE;
    use crate::recognizer::landmarks::tests::tiny_model;
    use proptest::prelude::*;
    use std::os::unix::fs::MetadataExt;

    /// A saved site of `places` places of 3 landmarks each on 3 floors.
    fn site(dir: &Path, places: u32) -> Site {
        let mut site = Site::create(dir, tiny_model(), false).unwrap();
        for p in 0..places {
            for k in 0..3 {
                let d = (0..4).map(|i| ((p * 7 + k * 3 + i) % 11) as f32).collect();
                site.add(
                    &format!("floor{}__room{p}", p % 3),
                    None,
                    format!("walk.mp4#{}", p * 3 + k),
                    d,
                )
                .unwrap();
            }
        }
        site.save_landmarks().unwrap();
        site
    }

    /// What a site is, for comparing two: places, landmarks, names in Spanish.
    fn state(dir: &Path) -> (Vec<Place>, Vec<Landmark>, Option<String>) {
        let s = Site::load(dir).unwrap();
        let es = s.names.get("es", "floor1__room1").map(str::to_owned);
        (s.places, s.landmarks, es)
    }

    /// One edit, made as a whole edit or as an edit of the places.
    #[derive(Debug, Clone)]
    enum Op {
        Rename(u32, String),
        NameInSpanish(u32),
        RelabelFloor(u32, u32),
        Enrol(u32),
        Remove(u32),
        /// One frame of a place: `walk.mp4#k`.
        RemoveFrame(u32, u32),
        Undo,
    }

    fn label_of(places: &[Place], i: u32) -> String {
        places[i as usize % places.len()].label.clone()
    }

    /// `op` on `dir`: renames, relabels and enrolments through
    /// `edit_places` when `light` (an enrolment into a site loaded by
    /// `load_to_enrol`, as `enroll` does) and removals through
    /// `edit_removing`, else through `Site::edit`. Whether it was refused.
    fn apply(dir: &Path, op: &Op, light: bool) -> bool {
        let places = Site::load(dir).unwrap().places;
        let result: Result<(), LandmarkError> = match op {
            Op::Enrol(k) => {
                // On one of the floors relabelled: a relabel can collide.
                let label = format!("floor{}__lift", k % 4);
                let (source, d) = (format!("lift#{k}"), vec![*k as f32; 4]);
                if light {
                    let mut scratch = Site::load_to_enrol(dir).unwrap();
                    scratch.add(&label, None, source, d).unwrap();
                    Site::edit_places(dir, "enroll", false, |b| b.append_from(&scratch, 0))
                        .map(drop)
                } else {
                    Site::edit(dir, "enroll", false, |s| s.add(&label, None, source, d)).map(drop)
                }
            }
            Op::Undo => Site::undo(dir).map(drop),
            Op::RemoveFrame(i, k) if light => Site::edit_removing(dir, "remove", false, |b| {
                b.remove(&label_of(&places, *i), Some(&format!("walk.mp4#{k}")))
                    .map(drop)
            })
            .map(drop),
            Op::RemoveFrame(i, k) => Site::edit(dir, "remove", false, |s| {
                s.remove(&label_of(&places, *i), Some(&format!("walk.mp4#{k}")));
                Ok(())
            })
            .map(drop),
            Op::Remove(i) if light => Site::edit_removing(dir, "remove", false, |b| {
                b.remove(&label_of(&places, *i), None).map(drop)
            })
            .map(drop),
            Op::Remove(i) => Site::edit(dir, "remove", false, |s| {
                s.remove(&label_of(&places, *i), None);
                Ok(())
            })
            .map(drop),
            Op::Rename(i, name) if light => Site::edit_places(dir, "rename", false, |b| {
                b.rename(&label_of(&places, *i), name).map(drop)
            })
            .map(drop),
            Op::Rename(i, name) => Site::edit(dir, "rename", false, |s| {
                s.place_index(&label_of(&places, *i), Some(name));
                Ok(())
            })
            .map(drop),
            Op::NameInSpanish(i) if light => Site::edit_places(dir, "es", false, |b| {
                b.names.set("es", "floor1__room1", &format!("sala {i}"));
                Ok(())
            })
            .map(drop),
            Op::NameInSpanish(i) => Site::edit(dir, "es", false, |s| {
                s.names.set("es", "floor1__room1", &format!("sala {i}"));
                Ok(())
            })
            .map(drop),
            Op::RelabelFloor(a, b) => {
                let (from, to) = (format!("floor{a}"), format!("floor{b}"));
                if light {
                    Site::edit_places(dir, "relabel", false, |p| {
                        p.relabel(Level::Floor, &from, &to)
                    })
                    .map(drop)
                } else {
                    Site::edit(dir, "relabel", false, |s| {
                        s.relabel(Level::Floor, &from, &to)
                    })
                    .map(drop)
                }
            }
        };
        result.is_err()
    }

    fn inode(path: &Path) -> (u64, u64) {
        let m = std::fs::metadata(path).unwrap();
        (m.ino(), m.len())
    }

    #[test]
    fn a_rename_reads_and_writes_the_places_alone_and_makes_the_site_a_whole_edit_makes() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        site(a.path(), 30);
        site(b.path(), 30);
        // A journal to replay first: a place enrolled, one removed.
        for dir in [a.path(), b.path()] {
            apply(dir, &Op::Enrol(1), false);
            apply(dir, &Op::Remove(4), false);
        }
        let base = inode(&a.path().join(LANDMARKS_FILE));
        let journal = std::fs::metadata(a.path().join(JOURNAL_FILE))
            .unwrap()
            .len();
        let op = Op::Rename(7, "the seminar room".into());
        assert!(!apply(a.path(), &op, true));
        assert!(!apply(b.path(), &op, false));
        assert_eq!(state(a.path()), state(b.path()));
        assert_eq!(inode(&a.path().join(LANDMARKS_FILE)), base);
        let grown = std::fs::metadata(a.path().join(JOURNAL_FILE))
            .unwrap()
            .len()
            - journal;
        assert!(grown < 120, "a rename appended {grown} bytes");
        // The book saw the site as the whole load does.
        let (book, ()) =
            Site::edit_places(a.path(), "look", true, |_| Ok::<_, LandmarkError>(())).unwrap();
        let whole = Site::load(a.path()).unwrap();
        assert_eq!(book.places(), whole.places.as_slice());
        assert_eq!(book.landmark_count(), whole.landmarks.len());
        // And undone as any edit is.
        Site::undo(a.path()).unwrap();
        let undone = Site::load(a.path()).unwrap();
        assert!(undone.places.iter().all(|p| p.spoken != "the seminar room"));
        assert_eq!(
            std::fs::metadata(a.path().join(JOURNAL_FILE))
                .unwrap()
                .len(),
            journal
        );
    }

    #[test]
    fn an_enrolment_reads_the_model_and_the_places_and_appends_what_it_adds() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        site(a.path(), 30);
        site(b.path(), 30);
        let base = inode(&a.path().join(LANDMARKS_FILE));
        let mut scratch = Site::load_to_enrol(a.path()).unwrap();
        assert_eq!((scratch.landmarks.len(), scratch.landmark_count()), (0, 90));
        assert_eq!(scratch.places, Site::load(a.path()).unwrap().places);
        let err = scratch.save_landmarks().unwrap_err().to_string();
        assert!(err.contains("only the new landmarks"), "{err}");
        for k in 0..3 {
            scratch
                .add("floor1__room1", None, format!("again#{k}"), vec![1.0; 4])
                .unwrap();
        }
        scratch
            .add(
                "floor5__new",
                Some("the new lab"),
                "new#0".into(),
                vec![2.0; 4],
            )
            .unwrap();
        let (book, n) = Site::edit_places(a.path(), "enroll", false, |book| {
            book.append_from(&scratch, 0)
        })
        .unwrap();
        assert_eq!((n, book.landmark_count(), book.places().len()), (4, 94, 31));
        assert_eq!(inode(&a.path().join(LANDMARKS_FILE)), base);
        // The same as enrolling into the whole site.
        Site::edit(b.path(), "enroll", false, |s| {
            for k in 0..3 {
                s.add("floor1__room1", None, format!("again#{k}"), vec![1.0; 4])?;
            }
            s.add(
                "floor5__new",
                Some("the new lab"),
                "new#0".into(),
                vec![2.0; 4],
            )
        })
        .unwrap();
        assert_eq!(state(a.path()), state(b.path()));
    }

    #[test]
    fn a_removal_reads_the_index_and_without_one_reads_the_base_and_indexes_it() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        site(a.path(), 30);
        site(b.path(), 30);
        let index = a.path().join(landmark_index::INDEX_FILE);
        assert!(index.exists(), "a whole write indexes the base");
        let remove = |dir: &Path, place: &str, light: bool| {
            if light {
                Site::edit_removing(dir, "remove", false, |b| b.remove(place, None))
                    .unwrap()
                    .1
            } else {
                Site::edit(dir, "remove", false, |s| {
                    Ok::<_, LandmarkError>(s.remove(place, None))
                })
                .unwrap()
                .1
            }
        };
        let base = inode(&a.path().join(LANDMARKS_FILE));
        assert_eq!(remove(a.path(), "floor1__room4", true), 3);
        assert_eq!(remove(b.path(), "floor1__room4", false), 3);
        assert_eq!(inode(&a.path().join(LANDMARKS_FILE)), base);
        assert_eq!(state(a.path()), state(b.path()));
        // A damaged index is read past, and written again.
        std::fs::write(&index, b"RSLMINDX and then nothing of use").unwrap();
        assert_eq!(remove(a.path(), "floor2__room8", true), 3);
        assert_eq!(remove(b.path(), "floor2__room8", false), 3);
        assert_eq!(state(a.path()), state(b.path()));
        let base = Stamp::of(&std::fs::read(a.path().join(LANDMARKS_FILE)).unwrap());
        let indexed = |base, count| {
            landmark_index::open(a.path(), base, count, 30)
                .map(|d| (0..30).map(|p| d.count(p)).sum::<u32>())
        };
        assert_eq!(indexed(base, 90), Some(90));
        // An undo puts back the index with the base it indexes.
        Site::undo(a.path()).unwrap();
        Site::undo(b.path()).unwrap();
        let base = std::fs::read(a.path().join(LANDMARKS_FILE)).unwrap();
        let count = u32::from_le_bytes(base[20..24].try_into().unwrap());
        assert_eq!(indexed(Stamp::of(&base), count), Some(count));
        assert_eq!(remove(a.path(), "floor0__room0", true), 3);
        assert_eq!(remove(b.path(), "floor0__room0", false), 3);
        assert_eq!(state(a.path()), state(b.path()));
        // A place's own frame, and a frame it does not have.
        let err = Site::edit_removing(a.path(), "remove", false, |b| {
            let n = b.remove("floor1__room1", Some("walk.mp4#99"))?;
            if n == 0 {
                return Err(anyhow::anyhow!(
                    "has {}",
                    b.recordings_of("floor1__room1")?.join("; ")
                ));
            }
            Ok(n)
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "has walk.mp4");
    }

    #[test]
    fn a_removal_reads_the_block_of_the_place_it_removes_and_no_other() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        site(a.path(), 30);
        site(b.path(), 30);
        // Damage a landmark of floor2__room8 (walk.mp4#24-26) in the index.
        let index = a.path().join(landmark_index::INDEX_FILE);
        let mut bytes = std::fs::read(&index).unwrap();
        let at = bytes.windows(11).position(|w| w == b"walk.mp4#25").unwrap();
        bytes[at + 10] = b'7';
        std::fs::write(&index, &bytes).unwrap();
        let remove = |dir: &Path, place: &str| {
            Site::edit_removing(dir, "remove", false, |b| b.remove(place, None))
                .unwrap()
                .1
        };
        // Another place's removal reads its own block: the damage is not
        // seen, so the base is not read and the index not written again.
        assert_eq!(remove(a.path(), "floor1__room4"), 3);
        assert_eq!(std::fs::read(&index).unwrap(), bytes);
        // The damaged place's own block fails its checksum: the removal
        // reads the base instead and writes the index again.
        assert_eq!(remove(a.path(), "floor2__room8"), 3);
        assert_ne!(std::fs::read(&index).unwrap(), bytes);
        for place in ["floor1__room4", "floor2__room8"] {
            Site::edit(b.path(), "remove", false, |s| {
                Ok::<_, LandmarkError>(s.remove(place, None))
            })
            .unwrap();
        }
        assert_eq!(state(a.path()), state(b.path()));
    }

    #[test]
    fn a_dry_run_or_a_refused_change_writes_nothing_and_keeps_no_history() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 6);
        let files = || {
            let mut names: Vec<_> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name())
                // The history's folder may be made; no entry is kept in it.
                .filter(|name| name != "history")
                .collect();
            names.sort();
            names
        };
        let before = (files(), super::super::history::entries(dir.path()).len());
        let (book, ()) = Site::edit_places(dir.path(), "dry", true, |b| {
            b.rename("floor0__room0", "somewhere").map(drop)
        })
        .unwrap();
        assert_eq!(book.places()[0].spoken, "somewhere");
        let err = Site::edit_places(dir.path(), "refused", false, |b| -> anyhow::Result<()> {
            b.rename("floor0__room0", "somewhere")?;
            Err(anyhow::anyhow!("the helper changed their mind"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("changed their mind"), "{err}");
        assert_eq!(
            (files(), super::super::history::entries(dir.path()).len()),
            before
        );
        assert_eq!(
            Site::load(dir.path()).unwrap().places[0].spoken,
            "floor 0, room 0"
        );
    }

    #[test]
    fn a_torn_journal_end_is_cut_off_before_a_rename_is_appended() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 6);
        apply(dir.path(), &Op::Enrol(3), false);
        let journal = dir.path().join(JOURNAL_FILE);
        let mut bytes = std::fs::read(&journal).unwrap();
        let whole = bytes.len();
        bytes.extend_from_slice(&bytes.clone()[..40]);
        std::fs::write(&journal, &bytes).unwrap();
        assert!(!apply(dir.path(), &Op::Rename(2, "the lab".into()), true));
        let loaded = Site::load(dir.path()).unwrap();
        assert!(loaded.places.iter().any(|p| p.spoken == "the lab"));
        assert!(loaded.places.iter().any(|p| p.label == "floor3__lift"));
        assert!(std::fs::metadata(&journal).unwrap().len() > whole as u64);
    }

    #[test]
    fn a_site_whose_model_is_missing_is_refused_naming_the_model() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 2);
        let model = model_file(dir.path(), tiny_model().fingerprint());
        std::fs::remove_file(&model).unwrap();
        let err = Site::edit_places(dir.path(), "rename", false, |b| {
            b.rename("floor0__room0", "x").map(drop)
        })
        .unwrap_err();
        assert!(
            err.to_string().contains(&model.display().to_string()),
            "{err}"
        );
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            (0..40u32, "[a-z]{1,8}( [a-z]{1,8})?").prop_map(|(i, n)| Op::Rename(i, n)),
            (0..9u32).prop_map(Op::NameInSpanish),
            (0..4u32, 0..5u32).prop_map(|(a, b)| Op::RelabelFloor(a, b)),
            (0..9u32).prop_map(Op::Enrol),
            (0..40u32).prop_map(Op::Remove),
            (0..40u32, 0..24u32).prop_map(|(i, k)| Op::RemoveFrame(i, k)),
            Just(Op::Undo),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// An index cut short or with a byte changed is read past: the
        /// removal is still that of the whole site.
        #[test]
        fn a_damaged_index_never_misleads_a_removal(
            at in 0usize..4096,
            xor in 1u8..,
            cut in proptest::bool::ANY,
        ) {
            let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
            site(a.path(), 8);
            site(b.path(), 8);
            let index = a.path().join(landmark_index::INDEX_FILE);
            let mut bytes = std::fs::read(&index).unwrap();
            let at = at % bytes.len();
            if cut {
                bytes.truncate(at);
            } else {
                bytes[at] ^= xor;
            }
            std::fs::write(&index, &bytes).unwrap();
            prop_assert!(!apply(a.path(), &Op::Remove(3), true));
            prop_assert!(!apply(b.path(), &Op::Remove(3), false));
            prop_assert_eq!(state(a.path()), state(b.path()));
        }

        /// Any mix of edits makes the same site whether its renames and
        /// relabels are edits of the places or whole edits.
        #[test]
        fn edits_of_the_places_make_the_sites_whole_edits_make(ops in proptest::collection::vec(op(), 1..8)) {
            let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
            site(a.path(), 8);
            site(b.path(), 8);
            for op in &ops {
                prop_assert_eq!(apply(a.path(), op, true), apply(b.path(), op, false), "{:?}", op);
                prop_assert_eq!(state(a.path()), state(b.path()), "after {:?}", op);
            }
        }
    }
}
