//! Edits as appended records, so an edit writes what it changes and not the
//! site: enrolling one place into a 100 000-landmark site appends that
//! place's landmarks instead of rewriting 200 MB.
//!
//! ```text
//! <site>/landmarks.bin       the base: places and landmarks as of its writing
//! <site>/landmarks.journal   the edits since, one record each (RSJOURNL)
//! ```
//!
//! A record is a [`Delta`] in [`super::binfile`]'s checked container: which
//! landmarks the edit removed, which places it renamed, removed or added,
//! and the landmarks it added. Every record names the base it follows (its
//! [`Stamp`]: length and checksum), so a journal left beside a base written
//! since (a crash between the two steps below) is recognised as stale and
//! ignored instead of being applied to the wrong landmarks.
//!
//! Writing, under the site's writer lock ([`super::landmarks::Site::edit`]):
//! - **append** (the usual edit): the record is written at the journal's end
//!   and fsynced. A record cut short by a crash or a full disk fails its
//!   length or checksum and, being the last, is ignored (the edit did not
//!   happen); the next writer cuts it off before appending.
//! - **compact**, when the model changed, when places were split or merged
//!   (then no delta is computed), or when the landmarks removed since the
//!   base was written (a landmark changed in place counts as removed and
//!   added) outnumber the live
//!   ones: the whole site is written as a new base (atomically: the commit
//!   point), then the journal is deleted. Adding never compacts, however
//!   large the journal grows (it is the site's data, read as fast as the
//!   base); a compaction is paid for by removals at least as large as what
//!   it writes, and keeps the files below twice the live landmarks.
//!
//! An edit's delta is found by comparing the site before it with the site
//! after, not by tracking each change: any edit is recorded right, and one
//! that cannot be expressed as a delta compacts. Landmarks are compared by
//! a 64-bit hash of their source and descriptor (the site before the edit
//! is kept as hashes, not a second copy of every descriptor).

use std::io::{Seek, SeekFrom, Write};
use std::path::Path;

use super::binfile::{self, Decode, FileError, Header, Reader, Stamp, Writer};
use super::landmarks::{
    Landmark, LandmarkError, LandmarkSink, Place, Site, check_label, check_spoken,
};

pub const JOURNAL_FILE: &str = "landmarks.journal";
const JOURNAL_MAGIC: &[u8; 8] = b"RSJOURNL";
const JOURNAL_VERSION: u32 = 1;
/// In a place map: the place was removed.
pub(super) const GONE: u32 = u32::MAX;

/// What the site looked like before an edit, enough to find what it changed.
#[derive(Debug, Clone)]
pub struct Snapshot {
    fingerprint: u64,
    places: Vec<Place>,
    /// (place, hash of source and descriptor) per landmark.
    landmarks: Vec<(u32, u64)>,
}

impl Snapshot {
    pub fn of(site: &Site) -> Snapshot {
        Snapshot {
            fingerprint: site.model.fingerprint(),
            places: site.places.clone(),
            landmarks: site
                .landmarks
                .iter()
                .map(|l| (l.place, landmark_hash(l)))
                .collect(),
        }
    }
}

/// A landmark's identity for the comparison: FNV-1a over its source's
/// bytes, then its descriptor's bits a word at a time (4x fewer steps than
/// bytewise; the inputs are our own, not an adversary's).
fn landmark_hash(l: &Landmark) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in l.source.as_bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(PRIME);
    }
    h = (h ^ 0x1_0000_0000).wrapping_mul(PRIME);
    for v in &l.descriptor {
        h = (h ^ u64::from(v.to_bits())).wrapping_mul(PRIME);
    }
    h
}

/// One edit: applied to the places and landmarks it was computed from, it
/// gives the site after the edit.
#[derive(Debug, Clone, PartialEq)]
pub struct Delta {
    before_places: u32,
    before_landmarks: u32,
    /// Per place before: its index after, or [`GONE`]. `None`: every place
    /// keeps its index.
    place_map: Option<Vec<u32>>,
    after_places: u32,
    /// Places after that are new or differ from the place mapped to them.
    set_places: Vec<(u32, Place)>,
    /// Indices (before) of the landmarks removed, increasing.
    removed: Vec<u32>,
    /// Landmarks added at the end (places as after).
    added: Vec<Landmark>,
}

impl Delta {
    /// The edit that turned `before` into `after`, or `None` when the model
    /// changed or places were split or merged: then the site is written
    /// whole. A landmark changed or moved in place is a removal and an
    /// append (which [`super::landmarks::Site`]'s commit then weighs).
    pub fn between(before: &Snapshot, after: &Site) -> Option<Delta> {
        if after.model.fingerprint() != before.fingerprint {
            return None;
        }
        // The landmarks kept are a subsequence of those before, in order;
        // the new ones follow them.
        let mut removed = Vec::new();
        let mut map: Vec<Option<u32>> = vec![None; before.places.len()];
        let mut targeted = vec![false; after.places.len()];
        let mut j = 0;
        for (i, &(place, hash)) in before.landmarks.iter().enumerate() {
            let kept = after
                .landmarks
                .get(j)
                .is_some_and(|l| landmark_hash(l) == hash);
            if !kept {
                removed.push(u32::try_from(i).ok()?);
                continue;
            }
            let to = after.landmarks[j].place;
            match map.get(place as usize)? {
                Some(m) if *m != to => return None, // one place split in two
                Some(_) => {}
                None => {
                    if std::mem::replace(targeted.get_mut(to as usize)?, true) {
                        return None; // two places merged
                    }
                    map[place as usize] = Some(to);
                }
            }
            j += 1;
        }
        let added = after.landmarks[j..].to_vec();
        // A place no kept landmark maps (all its landmarks went, or it had
        // none) stays if its label is still there.
        for (p, m) in map.iter_mut().enumerate() {
            if m.is_none() {
                let label = &before.places[p].label;
                if let Some(q) = after
                    .places
                    .iter()
                    .enumerate()
                    .position(|(q, x)| !targeted[q] && &x.label == label)
                {
                    targeted[q] = true;
                    *m = Some(q as u32);
                }
            }
        }
        let mut source_of: Vec<Option<usize>> = vec![None; after.places.len()];
        for (p, m) in map.iter().enumerate() {
            if let Some(q) = m {
                source_of[*q as usize] = Some(p);
            }
        }
        let mut set_places = Vec::new();
        for (q, place) in after.places.iter().enumerate() {
            if source_of[q].map(|p| &before.places[p]) != Some(place) {
                set_places.push((q as u32, place.clone()));
            }
        }
        let identity = before.places.len() <= after.places.len()
            && map.iter().enumerate().all(|(p, m)| *m == Some(p as u32));
        let place_map =
            (!identity).then(|| map.iter().map(|m| m.unwrap_or(GONE)).collect::<Vec<_>>());
        Some(Delta {
            before_places: u32::try_from(before.places.len()).ok()?,
            before_landmarks: u32::try_from(before.landmarks.len()).ok()?,
            place_map,
            after_places: u32::try_from(after.places.len()).ok()?,
            set_places,
            removed,
            added,
        })
    }

    /// The edit that removed the landmarks `removed` (increasing indices)
    /// of a site of `landmarks`, moved each place of `before` through
    /// `place_map` (`None`: each kept where it was) to `after`, which may
    /// rename them and add new ones after them, and added `added`. `None`
    /// when the map sends two places to one or outside `after`.
    pub fn of_places(
        before: &[Place],
        after: &[Place],
        place_map: Option<Vec<u32>>,
        landmarks: usize,
        removed: Vec<u32>,
        added: Vec<Landmark>,
    ) -> Option<Delta> {
        let mut source_of: Vec<Option<usize>> = vec![None; after.len()];
        for p in 0..before.len() {
            let q = place_map
                .as_ref()
                .map_or(Some(p as u32), |m| m.get(p).copied())?;
            if q == GONE {
                continue;
            }
            if source_of.get_mut(q as usize)?.replace(p).is_some() {
                return None;
            }
        }
        let set_places = after
            .iter()
            .enumerate()
            .filter(|&(q, a)| source_of[q].map(|p| &before[p]) != Some(a))
            .map(|(q, a)| Some((u32::try_from(q).ok()?, a.clone())))
            .collect::<Option<Vec<_>>>()?;
        Some(Delta {
            before_places: u32::try_from(before.len()).ok()?,
            before_landmarks: u32::try_from(landmarks).ok()?,
            place_map,
            after_places: u32::try_from(after.len()).ok()?,
            set_places,
            removed,
            added,
        })
    }

    /// Landmarks the edit adds.
    pub fn added(&self) -> usize {
        self.added.len()
    }

    /// Whether the edit changed nothing.
    pub fn is_empty(&self) -> bool {
        self.place_map.is_none()
            && self.after_places == self.before_places
            && self.set_places.is_empty()
            && self.removed.is_empty()
            && self.added.is_empty()
    }

    /// The record for the journal: this delta, following `base`, whose
    /// header (`shape`) names the model and the descriptors' kind and length.
    pub fn record(&self, base: Stamp, shape: &Header) -> Vec<u8> {
        let mut w = Writer::default();
        w.u64(base.len);
        w.u32(base.crc);
        w.u32(self.before_places);
        w.u32(self.before_landmarks);
        match &self.place_map {
            None => w.u8(0),
            Some(map) => {
                w.u8(1);
                for &m in map {
                    w.u32(m);
                }
            }
        }
        w.u32(self.after_places);
        w.u32(self.set_places.len() as u32);
        for (q, p) in &self.set_places {
            w.u32(*q);
            w.str(&p.label);
            w.str(&p.spoken);
        }
        w.u32(self.removed.len() as u32);
        for &i in &self.removed {
            w.u32(i);
        }
        for l in &self.added {
            l.write(&mut w);
        }
        let header = Header {
            magic: *JOURNAL_MAGIC,
            version: JOURNAL_VERSION,
            count: self.added.len() as u32,
            ..*shape
        };
        binfile::encode(&header, &w.buf)
    }

    /// Parse a record's payload (after its base stamp); `count` and `dim`
    /// from its header. Every count is bounded by the bytes that remain.
    fn parse(r: &mut Reader, count: u32, dim: u32) -> Result<Delta, String> {
        let before_places = r.u32()?;
        let before_landmarks = r.u32()?;
        let place_map = match r.u8()? {
            0 => None,
            1 => Some(
                (0..before_places)
                    .map(|_| r.u32())
                    .collect::<Result<Vec<_>, _>>()?,
            ),
            other => return Err(format!("place map flag {other}")),
        };
        let after_places = r.u32()?;
        let n_set = r.u32()?;
        let mut set_places = Vec::new();
        for _ in 0..n_set {
            let q = r.u32()?;
            let label = r.str()?;
            let spoken = r.str()?;
            check_label(&label).map_err(|e| format!("place {e}"))?;
            check_spoken(&spoken).map_err(|e| format!("place {label:?}: name {e}"))?;
            set_places.push((q, Place { label, spoken }));
        }
        let n_removed = r.u32()?;
        let removed = (0..n_removed)
            .map(|_| r.u32())
            .collect::<Result<Vec<_>, _>>()?;
        let mut added = Vec::new();
        for i in 0..count {
            added.push(Landmark::read(r, dim).map_err(|e| format!("added landmark {i}: {e}"))?);
        }
        r.finish()?;
        Ok(Delta {
            before_places,
            before_landmarks,
            place_map,
            after_places,
            set_places,
            removed,
            added,
        })
    }

    /// Apply to the state it was computed from; an inconsistent delta is
    /// refused (and the site then fails to load, saying where).
    pub(super) fn apply(
        self,
        places: &mut Vec<Place>,
        landmarks: &mut impl LandmarkSink,
    ) -> Result<(), String> {
        if places.len() != self.before_places as usize
            || landmarks.count() != self.before_landmarks as usize
        {
            return Err(format!(
                "follows {} places and {} landmarks, the site has {} and {}",
                self.before_places,
                self.before_landmarks,
                places.len(),
                landmarks.count()
            ));
        }
        let after = self.after_places as usize;
        let map = |p: usize| -> u32 {
            match &self.place_map {
                None => p as u32,
                Some(m) => m.get(p).copied().unwrap_or(GONE),
            }
        };
        if self.place_map.is_none() && after < places.len() {
            return Err("keeps every place but has fewer".into());
        }
        // Every place after comes from one before or is set: bounds the
        // allocation by what the record holds.
        if after > places.len() + self.set_places.len() {
            return Err(format!(
                "{after} places, at most {} defined",
                places.len() + self.set_places.len()
            ));
        }
        let mut slots: Vec<Option<Place>> = Vec::new();
        slots.resize_with(after, || None);
        for (p, place) in std::mem::take(places).into_iter().enumerate() {
            let q = map(p);
            if q == GONE {
                continue;
            }
            let slot = slots
                .get_mut(q as usize)
                .ok_or_else(|| format!("place {p} moves to {q} of {after}"))?;
            if slot.replace(place).is_some() {
                return Err(format!("two places move to place {q}"));
            }
        }
        for (q, place) in self.set_places {
            *slots
                .get_mut(q as usize)
                .ok_or_else(|| format!("sets place {q} of {after}"))? = Some(place);
        }
        *places = slots
            .into_iter()
            .enumerate()
            .map(|(q, p)| p.ok_or_else(|| format!("place {q} is not defined")))
            .collect::<Result<_, _>>()?;
        if self.removed.windows(2).any(|w| w[0] >= w[1])
            || self
                .removed
                .last()
                .is_some_and(|&i| i >= self.before_landmarks)
        {
            return Err("removed landmarks out of order or range".into());
        }
        landmarks.keep(&self.removed, &|p| map(p as usize), GONE)?;
        for l in self.added {
            if l.place as usize >= after {
                return Err(format!(
                    "an added landmark names place {} of {after}",
                    l.place
                ));
            }
            landmarks.push(l);
        }
        Ok(())
    }
}

/// The journal as found when the site was loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Replayed {
    /// Records applied.
    pub records: usize,
    /// Bytes of those records: where the next one goes.
    pub valid_len: u64,
    /// Bytes in the file (more than `valid_len`: an interrupted append).
    pub file_len: u64,
    /// The journal follows another base (left by an interrupted compaction).
    pub stale: bool,
    /// Landmarks the records added (live or removed since).
    pub added: u64,
}

impl Replayed {
    /// What the next writer must clean before writing.
    pub fn needs_repair(&self) -> bool {
        self.stale || self.file_len != self.valid_len
    }
}

/// Apply the journal in `dir` (if any) to the base's places and landmarks;
/// `shape` is the base's header: each record must name its model and
/// descriptors (the caller checks the base's against the model).
pub(super) fn replay(
    dir: &Path,
    base: Stamp,
    shape: &Header,
    places: &mut Vec<Place>,
    landmarks: &mut impl LandmarkSink,
) -> Result<Replayed, LandmarkError> {
    let path = dir.join(JOURNAL_FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Replayed::default()),
        Err(source) => return Err(FileError::Read { path, source }.into()),
    };
    let invalid = |at: usize, reason: String| LandmarkError::Invalid {
        path: path.clone(),
        reason: format!("record at byte {at}: {reason}"),
    };
    let mut out = Replayed {
        file_len: bytes.len() as u64,
        ..Replayed::default()
    };
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        // What an append cut short leaves: the start of a record (even of
        // its magic), or zeros (a power cut that saved the file's length
        // before its data).
        if !rest.starts_with(JOURNAL_MAGIC) {
            if JOURNAL_MAGIC.starts_with(rest) || rest.iter().all(|&b| b == 0) {
                break;
            }
            return Err(invalid(at, "not a journal record".into()));
        }
        let Some(len) = binfile::record_len(rest).filter(|&len| len <= rest.len()) else {
            break;
        };
        let (header, payload) =
            match binfile::decode(&path, &rest[..len], JOURNAL_MAGIC, JOURNAL_VERSION) {
                Ok(found) => found,
                // The last record, half written.
                Err(FileError::Checksum { .. }) if at + len == bytes.len() => break,
                Err(e) => return Err(e.into()),
            };
        let mut r = Reader::new(payload);
        let follows = Stamp {
            len: r.u64().map_err(|e| invalid(at, e))?,
            crc: r.u32().map_err(|e| invalid(at, e))?,
        };
        if follows != base {
            if at == 0 {
                out.stale = true;
                tracing::info!(path = %path.display(), "ignoring a journal left from before the site was last written whole");
                return Ok(out);
            }
            return Err(invalid(
                at,
                "follows another landmarks file than the records before it".into(),
            ));
        }
        if (header.fingerprint, header.dim, header.kind)
            != (shape.fingerprint, shape.dim, shape.kind)
        {
            return Err(invalid(at, "was written for another model".into()));
        }
        let delta = Delta::parse(&mut r, header.count, header.dim).map_err(|e| invalid(at, e))?;
        out.added += delta.added.len() as u64;
        delta.apply(places, landmarks).map_err(|e| invalid(at, e))?;
        at += len;
        out.records += 1;
        out.valid_len = at as u64;
    }
    if out.valid_len != out.file_len {
        tracing::warn!(
            path = %path.display(),
            bytes = out.file_len - out.valid_len,
            "ignoring the end of the journal: an edit interrupted before it was saved"
        );
    }
    Ok(out)
}

/// Cut off what an interrupted writer left (a torn record; a stale
/// journal). Only under the site's writer lock.
pub fn repair(dir: &Path, replayed: &mut Replayed) -> Result<(), FileError> {
    if !replayed.needs_repair() {
        return Ok(());
    }
    if replayed.stale {
        remove(dir)?;
        *replayed = Replayed::default();
        return Ok(());
    }
    let path = dir.join(JOURNAL_FILE);
    let err = |source| FileError::Write {
        path: path.clone(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .map_err(err)?;
    file.set_len(replayed.valid_len).map_err(err)?;
    file.sync_all().map_err(err)?;
    replayed.file_len = replayed.valid_len;
    Ok(())
}

/// Append `record` at the end of the journal's valid records and fsync it:
/// the edit's commit point. A failed write is cut off again (and, were
/// that to fail too, ignored on loading as a torn record).
pub fn append(dir: &Path, replayed: &Replayed, record: &[u8]) -> Result<(), FileError> {
    let path = dir.join(JOURNAL_FILE);
    let err = |source| FileError::Write {
        path: path.clone(),
        source,
    };
    let existed = path.exists();
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(err)?;
    let written = (|| {
        file.set_len(replayed.valid_len)?;
        file.seek(SeekFrom::Start(replayed.valid_len))?;
        file.write_all(record)?;
        file.sync_data()?;
        if !existed {
            std::fs::File::open(dir)?.sync_all()?;
        }
        Ok(())
    })();
    if written.is_err() {
        let _ = file.set_len(replayed.valid_len);
    }
    written.map_err(err)
}

/// Delete the journal (after the site was written whole) and fsync the
/// folder, so the deletion outlives a crash.
pub fn remove(dir: &Path) -> Result<(), FileError> {
    binfile::remove_durably(&dir.join(JOURNAL_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognizer::landmarks::tests::{assert_loads_alike, tiny_model};
    use crate::recognizer::landmarks::{LANDMARKS_FILE, Level};
    use proptest::prelude::*;
    use std::os::unix::fs::MetadataExt;

    /// The test model's descriptor length.
    const DIM: u32 = 4;

    fn descriptor(seed: u32) -> Vec<f32> {
        (0..DIM)
            .map(|i| ((seed * 31 + i) % 97) as f32 / 97.0)
            .collect()
    }

    /// A saved site of `places` places with `per` landmarks each.
    fn site(dir: &Path, places: u32, per: u32) -> Site {
        let mut site = Site::create(dir, tiny_model(), false).unwrap();
        for p in 0..places {
            for k in 0..per {
                let label = format!("floor{}__room{p}", p % 3);
                site.add(
                    &label,
                    None,
                    format!("walk.mp4#{}", p * per + k),
                    descriptor(p * per + k),
                )
                .unwrap();
            }
        }
        site.save_landmarks().unwrap();
        site
    }

    fn same(a: &Site, b: &Site) {
        assert_eq!(a.places, b.places);
        assert_eq!(a.landmarks, b.landmarks);
    }

    fn inode(path: &Path) -> (u64, u64) {
        let m = std::fs::metadata(path).unwrap();
        (m.ino(), m.len())
    }

    #[test]
    fn enrolling_a_place_appends_it_and_leaves_the_base() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 20, 5);
        let base = dir.path().join(LANDMARKS_FILE);
        let before = (inode(&base), std::fs::read(&base).unwrap());
        let (edited, ()) = Site::edit(dir.path(), "enroll", false, |s| {
            for k in 0..3 {
                s.add(
                    "floor9__lift",
                    None,
                    format!("lift.mp4#{k}"),
                    descriptor(1000 + k),
                )?;
            }
            Ok::<_, LandmarkError>(())
        })
        .unwrap();
        assert_eq!((inode(&base), std::fs::read(&base).unwrap()), before);
        let journal = std::fs::metadata(dir.path().join(JOURNAL_FILE))
            .unwrap()
            .len();
        // Three landmarks and a place, not the 100 landmarks of the base.
        assert!(
            journal * 10 < before.0.1,
            "journal of {journal} bytes, base {}",
            before.0.1
        );
        same(&Site::load(dir.path()).unwrap(), &edited);
    }

    #[test]
    fn renaming_and_removing_append_small_records() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 30, 4);
        let base = inode(&dir.path().join(LANDMARKS_FILE));
        let (renamed, _) = Site::edit(dir.path(), "rename", false, |s| {
            s.relabel(Level::Floor, "floor1", "floor11")
        })
        .unwrap();
        let (removed, n) = Site::edit(dir.path(), "remove", false, |s| {
            Ok::<_, LandmarkError>(s.remove("floor2__room5", None))
        })
        .unwrap();
        assert_eq!(n, 4);
        assert_eq!(inode(&dir.path().join(LANDMARKS_FILE)), base);
        assert!(
            std::fs::metadata(dir.path().join(JOURNAL_FILE))
                .unwrap()
                .len()
                < 1500
        );
        assert!(renamed.places.iter().any(|p| p.label == "floor11__room1"));
        same(&Site::load(dir.path()).unwrap(), &removed);
        // And undone in turn: the journal cut back, the base untouched.
        Site::undo(dir.path()).unwrap();
        same(&Site::load(dir.path()).unwrap(), &renamed);
        Site::undo(dir.path()).unwrap();
        assert!(
            Site::load(dir.path())
                .unwrap()
                .places
                .iter()
                .all(|p| !p.label.starts_with("floor11"))
        );
        assert_eq!(inode(&dir.path().join(LANDMARKS_FILE)), base);
    }

    #[test]
    fn adding_never_rewrites_the_base_and_removing_most_of_it_does() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 2, 2);
        let base = dir.path().join(LANDMARKS_FILE);
        let first = inode(&base);
        for k in 0..12 {
            Site::edit(dir.path(), "enroll", false, |s| {
                s.add(
                    &format!("floor5__hall{}", k % 3),
                    None,
                    format!("hall.mp4#{k}"),
                    descriptor(50 + k),
                )
            })
            .unwrap();
        }
        // A journal three times the base, and the base never copied.
        assert_eq!(inode(&base), first);
        let journal = std::fs::metadata(dir.path().join(JOURNAL_FILE))
            .unwrap()
            .len();
        assert!(journal > 2 * first.1, "journal {journal}, base {}", first.1);
        // 16 stored; removing 4 leaves 12 live: still appended.
        let (_, n) = Site::edit(dir.path(), "remove", false, |s| {
            Ok::<_, LandmarkError>(s.remove("floor5__hall0", None))
        })
        .unwrap();
        assert_eq!(n, 4);
        assert_eq!(inode(&base), first);
        // Removing 6 more: 10 of 16 stored are dead, so the site is written
        // whole and the journal goes.
        let (after, _) = Site::edit(dir.path(), "remove", false, |s| {
            let n = s.remove("floor5__hall1", None) + s.remove("floor0__room0", None);
            Ok::<_, LandmarkError>(n)
        })
        .unwrap();
        assert_ne!(inode(&base), first);
        assert!(!dir.path().join(JOURNAL_FILE).exists());
        same(&Site::load(dir.path()).unwrap(), &after);
        // And undone: the old base and its journal, as they were.
        Site::undo(dir.path()).unwrap();
        assert_eq!(inode(&base), first);
        assert_eq!(Site::load(dir.path()).unwrap().landmarks.len(), 12);
    }

    #[test]
    fn a_descriptor_changed_in_place_or_a_new_model_writes_the_site_whole() {
        let dir = tempfile::tempdir().unwrap();
        let before = site(dir.path(), 3, 2);
        let base = dir.path().join(LANDMARKS_FILE);
        let first = inode(&base);
        let (changed, ()) = Site::edit(dir.path(), "re-describe", false, |s| {
            s.landmarks[0].descriptor[0] += 0.5;
            Ok::<_, LandmarkError>(())
        })
        .unwrap();
        assert_ne!(inode(&base), first);
        assert!(!dir.path().join(JOURNAL_FILE).exists());
        same(&Site::load(dir.path()).unwrap(), &changed);
        let snapshot = Snapshot::of(&before);
        let mut other = before.clone();
        other.model.processing_width += 16;
        assert!(Delta::between(&snapshot, &other).is_none());
        // Reordered landmarks are still a delta (a removal and an append).
        let mut reordered = before.clone();
        reordered.landmarks.swap(0, 5);
        let d = Delta::between(&snapshot, &reordered).unwrap();
        let (mut p, mut l) = (before.places.clone(), before.landmarks.clone());
        d.apply(&mut p, &mut l).unwrap();
        assert_eq!(l, reordered.landmarks);
    }

    #[test]
    fn a_torn_record_is_ignored_and_cut_off_by_the_next_writer() {
        for tail in ["cut", "zeros", "magic"] {
            let dir = tempfile::tempdir().unwrap();
            let original = site(dir.path(), 10, 3);
            let journal = dir.path().join(JOURNAL_FILE);
            let (appended, ()) = Site::edit(dir.path(), "enroll", false, |s| {
                s.add("floor0__room0", None, "x.mp4#1".into(), descriptor(7))
            })
            .unwrap();
            let whole = std::fs::read(&journal).unwrap();
            let (torn, kept) = match tail {
                "cut" => (whole[..whole.len() - 9].to_vec(), &original),
                "zeros" => (vec![0; whole.len()], &original),
                // A record, then the first bytes of the next one's magic.
                _ => ([&whole[..], &whole[..5]].concat(), &appended),
            };
            std::fs::write(&journal, &torn).unwrap();
            same(&Site::load(dir.path()).unwrap(), kept);
            let (next, ()) = Site::edit(dir.path(), "enroll", false, |s| {
                s.add("floor0__room0", None, "y.mp4#1".into(), descriptor(8))
            })
            .unwrap();
            assert_eq!(next.landmarks.len(), kept.landmarks.len() + 1);
            same(&Site::load(dir.path()).unwrap(), &next);
        }
    }

    #[test]
    fn a_corrupt_record_before_the_end_is_an_error_naming_the_journal() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 10, 3);
        for k in 0..2 {
            Site::edit(dir.path(), "enroll", false, |s| {
                s.add("floor0__room0", None, format!("x.mp4#{k}"), descriptor(k))
            })
            .unwrap();
        }
        let journal = dir.path().join(JOURNAL_FILE);
        let mut bytes = std::fs::read(&journal).unwrap();
        bytes[60] ^= 0x40;
        std::fs::write(&journal, &bytes).unwrap();
        let err = Site::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains(JOURNAL_FILE) && err.contains("corrupt"),
            "{err}"
        );
    }

    #[test]
    fn a_journal_following_another_base_is_ignored() {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 10, 3);
        Site::edit(dir.path(), "enroll", false, |s| {
            s.add("floor0__room0", None, "x.mp4#1".into(), descriptor(7))
        })
        .unwrap();
        let journal = dir.path().join(JOURNAL_FILE);
        let old = std::fs::read(&journal).unwrap();
        // The crash between writing a new base and deleting the journal.
        let whole = Site::load(dir.path()).unwrap();
        whole.save_landmarks().unwrap();
        std::fs::write(&journal, &old).unwrap();
        same(&Site::load(dir.path()).unwrap(), &whole);
        Site::edit(dir.path(), "noop", false, |_| Ok::<_, LandmarkError>(())).unwrap();
        assert!(
            !journal.exists(),
            "the next writer removes the stale journal"
        );
    }

    #[derive(Debug, Clone)]
    enum Op {
        Add(u8, u8),
        RemovePlace(u8),
        RemoveSource(u8),
        RelabelFloor(u8, u8),
        Respeak(u8),
        Undo,
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            4 => (0u8..8, 1u8..4).prop_map(|(p, n)| Op::Add(p, n)),
            1 => (0u8..8).prop_map(Op::RemovePlace),
            1 => any::<u8>().prop_map(Op::RemoveSource),
            1 => (0u8..3, 0u8..4).prop_map(|(a, b)| Op::RelabelFloor(a, b)),
            1 => (0u8..8).prop_map(Op::Respeak),
            1 => Just(Op::Undo),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..crate::fuzz::config() })]
        /// Any sequence of edits and undos, loaded back from the base and
        /// its journal, is the site the edits made in memory.
        #[test]
        fn edits_loaded_back_are_the_edits_made(ops in proptest::collection::vec(op(), 1..14)) {
            let dir = tempfile::tempdir().unwrap();
            let first = site(dir.path(), 4, 2);
            let mut states = vec![first];
            let mut serial = 0u32;
            for op in ops {
                if let Op::Undo = op {
                    if states.len() > 1 && Site::undo(dir.path()).is_ok() {
                        states.pop();
                    }
                } else {
                    let result = Site::edit(dir.path(), "op", false, |s| {
                        match &op {
                            Op::Add(p, n) => {
                                for _ in 0..*n {
                                    serial += 1;
                                    s.add(&format!("floor{}__room{p}", p % 3), None,
                                          format!("w{serial}.mp4#{serial}"), descriptor(500 + serial))?;
                                }
                            }
                            Op::RemovePlace(p) => {
                                if let Some(label) = s.places.get(*p as usize).map(|x| x.label.clone()) {
                                    s.remove(&label, None);
                                }
                            }
                            Op::RemoveSource(k) => {
                                if let Some(l) = s.landmarks.get(*k as usize % s.landmarks.len().max(1)) {
                                    let (label, source) = (s.places[l.place as usize].label.clone(), l.source.clone());
                                    s.remove(&label, Some(&source));
                                }
                            }
                            Op::RelabelFloor(a, b) => {
                                let _ = s.relabel(Level::Floor, &format!("floor{a}"), &format!("floor{b}"));
                            }
                            Op::Respeak(p) => {
                                if let Some(label) = s.places.get(*p as usize).map(|x| x.label.clone()) {
                                    s.place_index(&label, Some(&format!("room number {p}")));
                                }
                            }
                            Op::Undo => {}
                        }
                        Ok::<_, LandmarkError>(())
                    });
                    let (edited, ()) = result.unwrap();
                    states.push(edited);
                }
                if states.len() > super::super::history::KEPT {
                    states.remove(0);
                }
                let loaded = Site::load(dir.path()).unwrap();
                let want = states.last().unwrap();
                prop_assert_eq!(&loaded.places, &want.places);
                prop_assert_eq!(&loaded.landmarks, &want.landmarks);
                assert_loads_alike(dir.path());
            }
        }
    }

    proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_journal_never_panics(bytes in crate::fuzz::outside_bytes(vec![journal_bytes()])) {
            let dir = tempfile::tempdir().unwrap();
            let s = site(dir.path(), 2, 2);
            std::fs::write(dir.path().join(JOURNAL_FILE), &bytes).unwrap();
            if let Ok(loaded) = Site::load(dir.path()) {
                prop_assert!(loaded.landmarks.iter().all(|l| (l.place as usize) < loaded.places.len()));
            }
            assert_loads_alike(dir.path());
            drop(s);
        }
    }

    proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_delta_records_never_panic(
            bytes in crate::fuzz::outside_bytes(vec![delta_payload()]),
            count in 0u32..3,
        ) {
            let dir = tempfile::tempdir().unwrap();
            let s = site(dir.path(), 2, 2);
            let mut r = Reader::new(&bytes);
            if let Ok(delta) = Delta::parse(&mut r, count, DIM) {
                let (mut places, mut landmarks) = (s.places.clone(), s.landmarks.clone());
                if delta.apply(&mut places, &mut landmarks).is_ok() {
                    prop_assert!(landmarks.iter().all(|l| (l.place as usize) < places.len()));
                }
            }
        }
    }

    /// A delta's payload (after the base stamp): a place removed, one
    /// renamed, one landmark added.
    fn delta_payload() -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let before = site(dir.path(), 3, 1);
        let mut after = before.clone();
        after.remove("floor0__room0", None);
        after.places[0].spoken = "a room".into();
        after
            .add("floor9__new", None, "n#1".into(), descriptor(9))
            .unwrap();
        let record = Delta::between(&Snapshot::of(&before), &after)
            .unwrap()
            .record(
                Stamp { len: 0, crc: 0 },
                &before.model.rows_header(JOURNAL_MAGIC, JOURNAL_VERSION, 0),
            );
        record[binfile::HEADER_LEN + 12..record.len() - 4].to_vec()
    }

    /// A journal of two records (an append, a removal) after a 2x2 site.
    fn journal_bytes() -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        site(dir.path(), 2, 2);
        Site::edit(dir.path(), "a", false, |s| {
            s.add("floor7__x", None, "a#1".into(), descriptor(3))
        })
        .unwrap();
        Site::edit(dir.path(), "b", false, |s| {
            Ok::<_, LandmarkError>(s.remove("floor0__room0", None))
        })
        .unwrap();
        std::fs::read(dir.path().join(JOURNAL_FILE)).unwrap_or_default()
    }
}
