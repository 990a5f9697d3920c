//! The landmark store: a *site* is a folder holding the recognition model
//! (how to turn a frame into a descriptor: processing width, dense SIFT grid,
//! codebook, descriptor and its learned parts) and the enrolled landmarks
//! (place label, the name to speak, where each came from, its descriptor).
//!
//! ```text
//! <site>/model-<fingerprint>.bin   magic RSMODEL1: one SiteModel, named by
//!                                  the fingerprint of its contents
//! <site>/landmarks.bin             magic RSLANDMK: places and landmarks; its
//!                                  header names the model they belong to
//! <site>/landmarks.journal         magic RSJOURNL: the edits since
//!                                  landmarks.bin was written ([`super::journal`])
//! ```
//!
//! An edit appends what it changed to the journal; a model change, or
//! removals that leave as many dead landmarks on disk as live ones, writes
//! `landmarks.bin` whole instead, which is the site's commit point for
//! everything but appends. Both files use
//! [`super::binfile`]'s checked container and are written atomically; a new
//! model is written under its own name *before* `landmarks.bin` is switched
//! to it, and old models are deleted only after. So a crash or a full disk at
//! any moment leaves the previous site loadable, never a mix of the two.
//!
//! One writer at a time: every writer holds an exclusive `flock` on
//! `<site>/.lock` while it changes the site ([`Site::create`],
//! [`Site::edit`]), and [`Site::load`] holds a shared one while it reads
//! both files, so a reader never sees landmarks whose model a concurrent
//! `train-codebook --force` just deleted, and two enrolments cannot both
//! read the old landmarks and each write their own (one place lost). A
//! writer waits for the lock; a reader waits at most [`READ_WAIT`] (the
//! daemon's reload must not stall its loop past the watchdog), then says the
//! site is busy. The lock is advisory and dies with its process, so a
//! `kill -9` never leaves a site locked; the temporary file such a kill
//! leaves is removed by the next writer.
//!
//! On-disk records are converted explicitly to the in-memory types here;
//! nothing else parses these files.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rustix::fs::{FlockOperation, flock};

use super::binfile::{self, Decode, FileError, Header, Stamp, Writer};
use super::journal::{self, Delta, Snapshot};
use super::landmark_index;
use super::matcher::Gallery;
use crate::features::cmd::{CmdBlock, CmdGain, CmdModel, CmdReading, CmdSpec};
use crate::features::codebook::Codebook;
use crate::features::descriptor::{DescriptorKind, DescriptorSpec, Encoder, LocalSpec};
use crate::features::dsift::{DsiftOptions, DsiftSpec};
use crate::features::quantised::QuantisedRows;
use crate::features::whiten::{Projection, Whitening};
use crate::speech::wording::spoken_name;

pub const LANDMARKS_FILE: &str = "landmarks.bin";
/// The advisory lock every writer holds (its contents are unused).
pub const LOCK_FILE: &str = ".lock";
/// How long a reader waits for a writer to finish: a commit is one atomic
/// write of a few MB; the daemon's reload waits inside its loop, which must
/// pet a 10 s watchdog every 5 s.
pub const READ_WAIT: Duration = Duration::from_secs(2);
const LOCK_POLL: Duration = Duration::from_millis(20);
const MODEL_MAGIC: &[u8; 8] = b"RSMODEL1";
pub(super) const LANDMARKS_MAGIC: &[u8; 8] = b"RSLANDMK";
/// Bump when the payload layout changes; old files are then refused by name.
const MODEL_VERSION: u32 = 2;
pub(super) const LANDMARKS_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum LandmarkError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(
        "{path} is not a site: it has no {LANDMARKS_FILE} (create one with `roomsense train-codebook`)"
    )]
    NotASite { path: PathBuf },
    #[error(
        "{path} already holds a site; pass --force to replace its model (its landmarks are dropped)"
    )]
    Exists { path: PathBuf },
    #[error("cannot create site folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{path} was enrolled with another model (fingerprint {found:#018x}, the site's model is {expected:#018x}); enroll again"
    )]
    ModelMismatch {
        path: PathBuf,
        found: u64,
        expected: u64,
    },
    #[error("{path}: descriptor kind code {code} is unknown to this roomsense")]
    UnknownKind { path: PathBuf, code: u16 },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Floors(#[from] super::floors::FloorsError),
    #[error(transparent)]
    Names(#[from] super::names::NamesError),
    #[error(transparent)]
    Buildings(#[from] super::buildings::BuildingsError),
    #[error(transparent)]
    History(#[from] super::history::HistoryError),
    #[error("cannot lock site {path}: {source}")]
    Lock {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "site {path} is being changed by another roomsense (waited {waited:?}); try again when it is done"
    )]
    Busy { path: PathBuf, waited: Duration },
    #[error(
        "the model of site {path} changed while enrolling (another `train-codebook --force`); nothing was saved, enroll again"
    )]
    ModelChanged { path: PathBuf },
    #[error("landmark descriptor has {got} values, the model makes {want}")]
    WrongLength { got: usize, want: usize },
}

/// How a frame becomes a descriptor at this site.
#[derive(Debug, Clone)]
pub struct SiteModel {
    pub processing_width: u32,
    pub dsift: DsiftSpec,
    pub encoder: Encoder,
}

impl SiteModel {
    /// The dense SIFT passes this model's descriptor needs, in order.
    pub fn scales(&self) -> Vec<DsiftSpec> {
        let step = self.dsift.step();
        self.encoder
            .spec()
            .bins(self.dsift.bin_size())
            .into_iter()
            .filter_map(|bin_size| DsiftOptions { step, bin_size }.validate().ok())
            .collect()
    }

    /// The header of a file of `count` descriptor rows of this model.
    pub(super) fn rows_header(&self, magic: &[u8; 8], version: u32, count: usize) -> Header {
        Header {
            magic: *magic,
            version,
            kind: self.encoder.kind().code(),
            dim: self.encoder.len() as u32,
            count: count as u32,
            fingerprint: self.fingerprint(),
        }
    }

    /// Identifies the model: landmarks are only valid for the model they
    /// were computed with.
    pub fn fingerprint(&self) -> u64 {
        let mut w = Writer::hashing();
        self.write_payload(&mut w);
        w.hash()
    }

    fn payload(&self) -> Vec<u8> {
        let mut w = Writer::default();
        self.write_payload(&mut w);
        w.buf
    }

    fn write_payload(&self, w: &mut Writer) {
        w.u32(self.processing_width);
        w.u32(self.dsift.step());
        w.u32(self.dsift.bin_size());
        let spec = self.encoder.spec();
        w.u8(u8::from(spec.local.root_sift));
        w.f32(spec.local.min_mass);
        w.u32(spec.pyramid);
        w.u8(u8::from(spec.multiscale));
        let cb = self.encoder.codebook();
        w.u32(cb.dim() as u32);
        w.f32s(cb.centroids());
        let cmd = self.encoder.cmd();
        let cspec = cmd.spec();
        w.u8(match cspec.reading {
            CmdReading::PerFrame => 0,
            CmdReading::Learned => 1,
        });
        w.u32(cspec.part_len as u32);
        w.f32(cspec.epsilon);
        w.u8(match cspec.gain {
            CmdGain::Paper => 0,
            CmdGain::None => 1,
        });
        w.u32(cmd.blocks().len() as u32);
        for b in cmd.blocks() {
            w.f32s(&b.mean);
            w.f32s(&b.whitening);
        }
        // Whitening flag: 0 none, 1 f32 projection (models written before
        // int8, kept as they are), 2 int8 projection with row scales, and
        // its offsets `P mean` (so loading need not compute them).
        match self.encoder.whitening() {
            None => w.u8(0),
            Some(wh) => match wh.projection() {
                Projection::F32(p) => {
                    w.u8(1);
                    w.f32s(wh.mean());
                    w.f32s(p);
                    w.f32s(wh.variances());
                }
                Projection::Int8(q) => {
                    w.u8(2);
                    w.f32s(wh.mean());
                    w.i8s(q.values());
                    w.f32s(q.scales());
                    w.f32s(wh.variances());
                    w.f32s(wh.offset());
                }
            },
        }
    }

    fn header(&self) -> Header {
        Header {
            magic: *MODEL_MAGIC,
            version: MODEL_VERSION,
            kind: self.encoder.kind().code(),
            dim: self.encoder.len() as u32,
            count: self.encoder.codebook().k() as u32,
            fingerprint: self.encoder.codebook().fingerprint(),
        }
    }

    fn from_file(
        path: &Path,
        header: &Header,
        r: &mut impl Decode,
    ) -> Result<SiteModel, LandmarkError> {
        let invalid = |reason: String| LandmarkError::Invalid {
            path: path.to_owned(),
            reason,
        };
        let kind = DescriptorKind::from_code(header.kind).ok_or(LandmarkError::UnknownKind {
            path: path.to_owned(),
            code: header.kind,
        })?;
        let processing_width = r.u32().map_err(invalid)?;
        let step = r.u32().map_err(invalid)?;
        let bin_size = r.u32().map_err(invalid)?;
        let dsift = DsiftOptions { step, bin_size }
            .validate()
            .map_err(|e| invalid(format!("dense SIFT {e}")))?;
        let root_sift = r.u8().map_err(invalid)? != 0;
        let min_mass = r.f32().map_err(invalid)?;
        let pyramid = r.u32().map_err(invalid)?;
        let multiscale = r.u8().map_err(invalid)? != 0;
        if !(1..=crate::features::descriptor::MAX_PYRAMID).contains(&pyramid) {
            return Err(invalid(format!("pyramid of {pyramid} levels")));
        }
        let dim = r.u32().map_err(invalid)? as usize;
        let centroids = r.f32s().map_err(invalid)?;
        let codebook =
            Codebook::from_centroids(dim, centroids).map_err(|e| invalid(e.to_string()))?;
        if codebook.fingerprint() != header.fingerprint {
            return Err(invalid(
                "codebook does not match the fingerprint in the header".into(),
            ));
        }
        let reading = match r.u8().map_err(invalid)? {
            0 => CmdReading::PerFrame,
            1 => CmdReading::Learned,
            other => return Err(invalid(format!("unknown CMD reading {other}"))),
        };
        let part_len = r.u32().map_err(invalid)? as usize;
        let epsilon = r.f32().map_err(invalid)?;
        let gain = match r.u8().map_err(invalid)? {
            0 => CmdGain::Paper,
            1 => CmdGain::None,
            other => return Err(invalid(format!("unknown CMD gain {other}"))),
        };
        let cmd_spec = CmdSpec {
            reading,
            part_len,
            epsilon,
            gain,
        };
        if kind == DescriptorKind::Cmd {
            cmd_spec
                .validate(codebook.k())
                .map_err(|e| invalid(format!("CMD {e}")))?;
        }
        let n_blocks = r.u32().map_err(invalid)?;
        let mut blocks = Vec::new();
        for _ in 0..n_blocks {
            let mean = r.f32s().map_err(invalid)?;
            let whitening = r.f32s().map_err(invalid)?;
            blocks.push(CmdBlock { mean, whitening });
        }
        let cmd = CmdModel::from_parts(cmd_spec, codebook.k(), blocks)
            .map_err(|e| invalid(e.to_string()))?;
        let whitening = match r.u8().map_err(invalid)? {
            0 => None,
            flag @ (1 | 2) => {
                let mean = r.f32s().map_err(invalid)?;
                let projection = if flag == 1 {
                    Projection::F32(r.f32s().map_err(invalid)?)
                } else {
                    let values = r.i8s().map_err(invalid)?;
                    let scales = r.f32s().map_err(invalid)?;
                    Projection::Int8(
                        QuantisedRows::<i8>::from_parts(mean.len(), values, scales)
                            .map_err(|e| invalid(format!("whitening: {e}")))?,
                    )
                };
                let variances = r.f32s().map_err(invalid)?;
                let whitening = if flag == 1 {
                    Whitening::from_parts(mean, projection, variances)
                } else {
                    let offset = r.f32s().map_err(invalid)?;
                    Whitening::from_stored_parts(mean, projection, variances, offset)
                };
                Some(whitening.map_err(|e| invalid(e.to_string()))?)
            }
            other => return Err(invalid(format!("unknown whitening flag {other}"))),
        };
        r.finish().map_err(invalid)?;
        let spec = DescriptorSpec {
            kind,
            local: LocalSpec {
                root_sift,
                min_mass,
            },
            k: codebook.k(),
            pyramid,
            whiten: whitening.as_ref().map(Whitening::dims),
            multiscale,
            verify: None,
            cmd: cmd_spec,
        };
        if let Some(w) = &whitening
            && w.input_len() != spec.raw_len(codebook.dim())
        {
            return Err(invalid(format!(
                "whitening takes {} values, the descriptor has {}",
                w.input_len(),
                spec.raw_len(codebook.dim())
            )));
        }
        let encoder = Encoder::new(spec, codebook, cmd, whitening);
        if encoder.len() != header.dim as usize {
            return Err(invalid(format!(
                "header says descriptors of {}, the model makes {}",
                header.dim,
                encoder.len()
            )));
        }
        Ok(SiteModel {
            processing_width,
            dsift,
            encoder,
        })
    }
}

/// A place that can be announced.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// The label it was enrolled under (e.g. `floor10__hallway`).
    pub label: String,
    /// What is said (e.g. "floor 10, hallway").
    pub spoken: String,
}

/// One enrolled descriptor.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// Index into [`Site::places`].
    pub place: u32,
    /// Where it came from (file, clip and frame), for `landmarks list`.
    pub source: String,
    pub descriptor: Vec<f32>,
}

impl Landmark {
    /// The landmark's record (in `landmarks.bin` and the journal).
    pub(super) fn write(&self, w: &mut Writer) {
        w.u32(self.place);
        w.str(&self.source);
        w.f32s(&self.descriptor);
    }

    /// One record, its descriptor checked: `dim` finite values.
    pub(super) fn read(r: &mut impl Decode, dim: u32) -> Result<Landmark, String> {
        let place = r.u32()?;
        let source = r.str()?;
        let descriptor = r.f32s()?;
        if descriptor.len() != dim as usize || descriptor.iter().any(|v| !v.is_finite()) {
            return Err("malformed descriptor".into());
        }
        Ok(Landmark {
            place,
            source,
            descriptor,
        })
    }
}

/// A held lock on a site; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct SiteLock {
    _file: File,
}

impl SiteLock {
    /// The writer's lock: waits for other writers and readers to finish,
    /// then removes what a killed writer left (its temporary files).
    pub fn exclusive(dir: &Path) -> Result<SiteLock, LandmarkError> {
        let err = |source| LandmarkError::Lock {
            path: dir.to_owned(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(dir.join(LOCK_FILE))
            .map_err(err)?;
        match flock(&file, FlockOperation::NonBlockingLockExclusive) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                tracing::info!(site = %dir.display(), "waiting for another roomsense to finish changing the site");
                flock(&file, FlockOperation::LockExclusive).map_err(|e| err(e.into()))?;
            }
            Err(e) => return Err(err(e.into())),
        }
        binfile::remove_stale_temporaries(dir);
        Ok(SiteLock { _file: file })
    }

    /// The reader's lock, waiting at most [`READ_WAIT`]. `None` if the site
    /// has no lock file and none can be made (a read-only copy: nobody can
    /// write it either).
    pub fn shared(dir: &Path) -> Result<Option<SiteLock>, LandmarkError> {
        let path = dir.join(LOCK_FILE);
        let opened = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .or_else(|_| File::open(&path));
        let Ok(file) = opened else {
            return Ok(None);
        };
        let started = Instant::now();
        loop {
            match flock(&file, FlockOperation::NonBlockingLockShared) {
                Ok(()) => return Ok(Some(SiteLock { _file: file })),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if started.elapsed() >= READ_WAIT {
                        return Err(LandmarkError::Busy {
                            path: dir.to_owned(),
                            waited: READ_WAIT,
                        });
                    }
                    std::thread::sleep(LOCK_POLL);
                }
                Err(source) => {
                    return Err(LandmarkError::Lock {
                        path: dir.to_owned(),
                        source: source.into(),
                    });
                }
            }
        }
    }
}

/// A loaded site.
#[derive(Debug, Clone)]
pub struct Site {
    pub dir: PathBuf,
    pub model: SiteModel,
    pub places: Vec<Place>,
    pub landmarks: Vec<Landmark>,
    /// Floor name -> metres relative to the other floors (from
    /// `floors.json`, see [`super::floors`]); empty when no enrolment
    /// recorded pressure.
    pub floor_heights: BTreeMap<String, f64>,
    /// The places' names per language (`names.toml`, see [`super::names`]).
    pub names: super::names::SpokenNames,
    /// Which floors each building holds (`buildings.toml`, see
    /// [`super::buildings`]); empty for a site of one building.
    pub buildings: super::buildings::Buildings,
    /// Set by [`Site::load_for_matching`]: the landmarks as the matcher's
    /// gallery alone, and `landmarks` empty. Such a site is for recognising,
    /// not for editing: it refuses to be saved.
    pub matching: Option<Gallery>,
    /// Set by [`Site::load_to_enrol`]: the site's landmarks (this many)
    /// were left on disk, and `landmarks` holds only those enrolled since.
    /// Such a site is added to a site ([`super::place_edits::PlaceBook::append_from`]),
    /// not saved.
    pub landmarks_on_disk: Option<usize>,
}

/// Where a site's landmarks are loaded into: the list of them (every
/// descriptor and source, to edit) or the matcher's gallery alone (to
/// recognise: int16 rows, half the f32 descriptors, no sources). The base
/// file and each edit in the journal are applied through these three steps.
pub(super) trait LandmarkSink {
    fn count(&self) -> usize;
    fn push(&mut self, landmark: Landmark);
    /// Drop the landmarks at `removed` (increasing indices) and move each
    /// kept one's place through `map`; a kept landmark mapped to `gone` is
    /// an error naming it.
    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String>;
}

impl LandmarkSink for Vec<Landmark> {
    fn count(&self) -> usize {
        self.len()
    }

    fn push(&mut self, landmark: Landmark) {
        Vec::push(self, landmark);
    }

    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String> {
        keep_landmarks(removed, map, gone, |keep| {
            let mut index = 0;
            self.retain_mut(|l| {
                let k = keep(index, &mut l.place);
                index += 1;
                k
            });
        })
    }
}

impl LandmarkSink for Gallery {
    fn count(&self) -> usize {
        self.len()
    }

    fn push(&mut self, landmark: Landmark) {
        Gallery::push(self, &landmark.descriptor, landmark.place);
    }

    fn keep(&mut self, removed: &[u32], map: &dyn Fn(u32) -> u32, gone: u32) -> Result<(), String> {
        keep_landmarks(removed, map, gone, |keep| self.retain(keep))
    }
}

/// [`LandmarkSink::keep`] for a sink that `retain`s its landmarks in order
/// by a `keep(index, &mut place)` it is given.
pub(super) fn keep_landmarks(
    removed: &[u32],
    map: &dyn Fn(u32) -> u32,
    gone: u32,
    retain: impl FnOnce(&mut dyn FnMut(usize, &mut u32) -> bool),
) -> Result<(), String> {
    let mut removed = removed.iter().peekable();
    let mut stays_in_removed_place = None;
    retain(&mut |i, place| {
        if removed.next_if(|&&r| r as usize == i).is_some() {
            return false;
        }
        *place = map(*place);
        if *place == gone {
            stays_in_removed_place.get_or_insert(i);
        }
        true
    });
    match stays_in_removed_place {
        Some(i) => Err(format!("landmark {i} stays in a removed place")),
        None => Ok(()),
    }
}

/// What an edit loads, changes and writes back: the whole site
/// ([`Site::edit`]) or its places alone ([`Site::edit_places`]).
pub(super) trait Edited: Sized {
    /// What the edit's commit compares the changed state with.
    type Before;
    /// Loaded under the reader's lock, for a dry run.
    fn load_shared(dir: &Path) -> Result<Self, LandmarkError>;
    /// Loaded under the writer's lock, with what was found on disk.
    fn load_stored(dir: &Path) -> Result<(Self, Stored), LandmarkError>;
    fn before(&self) -> Self::Before;
    fn names(&self) -> &super::names::SpokenNames;
    /// Write what changed since `before`, `stored` being on disk.
    fn commit(&self, before: &Self::Before, stored: &Stored) -> Result<(), LandmarkError>;
}

/// An edit of `dir` under the writer's lock (see [`Site::edit`]): loaded,
/// the history kept, changed, committed, the names per language saved.
pub(super) fn edit_as<S: Edited, T, E>(
    dir: &Path,
    what: &str,
    dry_run: bool,
    change: impl FnOnce(&mut S) -> Result<T, E>,
) -> Result<(S, T), E>
where
    E: From<LandmarkError>,
{
    Site::require_site(dir)?;
    if dry_run {
        let mut state = S::load_shared(dir)?;
        let out = change(&mut state)?;
        return Ok((state, out));
    }
    let _lock = SiteLock::exclusive(dir)?;
    let (mut state, mut stored) = S::load_stored(dir)?;
    journal::repair(dir, &mut stored.journal).map_err(LandmarkError::from)?;
    let before = state.before();
    let names_before = state.names().clone();
    // Kept before the change, which may write a file of its own
    // (floors.json when a floor is renamed) as its last step.
    let kept = super::history::keep(dir, what).map_err(LandmarkError::from)?;
    let out = match change(&mut state) {
        Ok(out) => out,
        Err(e) => {
            super::history::discard(&kept);
            return Err(e);
        }
    };
    if let Err(e) = state.commit(&before, &stored) {
        super::history::discard(&kept);
        return Err(e.into());
    }
    if *state.names() != names_before {
        state.names().save(dir).map_err(LandmarkError::from)?;
    }
    Ok((state, out))
}

impl Edited for Site {
    type Before = Snapshot;

    fn load_shared(dir: &Path) -> Result<Site, LandmarkError> {
        Site::load(dir)
    }

    fn load_stored(dir: &Path) -> Result<(Site, Stored), LandmarkError> {
        Site::load_stored(dir)
    }

    fn before(&self) -> Snapshot {
        Snapshot::of(self)
    }

    fn names(&self) -> &super::names::SpokenNames {
        &self.names
    }

    fn commit(&self, before: &Snapshot, stored: &Stored) -> Result<(), LandmarkError> {
        Site::commit(self, before, stored)
    }
}

/// What a loaded site found on disk: the base's stamp and its journal.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stored {
    pub(super) base: binfile::Stamp,
    /// The base's header: the model and descriptors its journal's records
    /// name, and how many landmarks the base holds (live or removed by the
    /// journal since).
    pub(super) shape: Header,
    pub(super) journal: journal::Replayed,
}

impl Stored {
    /// Whether an edit adding `added` landmarks and leaving `live` ones
    /// would leave the files holding as many removed landmarks as live
    /// ones, or more: then it writes the site whole (see [`super::journal`]).
    pub(super) fn compacts(&self, added: usize, live: usize) -> bool {
        let on_disk = u64::from(self.shape.count) + self.journal.added + added as u64;
        on_disk >= 2 * live as u64
    }

    /// Append `delta` to the journal in `dir`: the edit's commit point.
    pub(super) fn append(&self, dir: &Path, delta: &Delta) -> Result<(), LandmarkError> {
        let record = delta.record(self.base, &self.shape);
        Ok(journal::append(dir, &self.journal, &record)?)
    }
}

/// A level of a place label (`floor10__hallway`): its floor or its kind of area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Floor,
    Area,
}

impl Level {
    /// This level of `label`: its first `__` part (the floor, as the
    /// decision filter groups places) or its last (the kind of area); a
    /// label of one part is both.
    pub fn of(self, label: &str) -> &str {
        match self {
            Level::Floor => label.split("__").next().unwrap_or(label),
            Level::Area => label.rsplit("__").next().unwrap_or(label),
        }
    }
}

/// The longest spoken name or place label: a sentence, not a document.
pub const MAX_NAME_LEN: usize = 200;

/// What both a label and a name must be: short, one line, and saying
/// something once `spoken` (a letter or a digit).
pub(super) fn check_text(text: &str, spoken: &str) -> Result<(), String> {
    if text.len() > MAX_NAME_LEN {
        return Err(format!(
            "is {} bytes long, at most {MAX_NAME_LEN}",
            text.len()
        ));
    }
    if text.chars().any(char::is_control) {
        return Err("holds control characters".into());
    }
    if !spoken.chars().any(char::is_alphanumeric) {
        return Err(format!("{text:?} has nothing to say"));
    }
    Ok(())
}

/// A place label must say something when spoken ("____" says nothing and
/// would be announced as "You are in ").
pub fn check_label(label: &str) -> Result<(), String> {
    check_text(label, &spoken_name(label))
}

/// A name to speak must have a letter or digit in it.
pub fn check_spoken(name: &str) -> Result<(), String> {
    check_text(name, name)
}

impl Site {
    /// Create a site with `model` and no landmarks (refuses to overwrite a
    /// site unless `force`; then the old landmarks are dropped, as they were
    /// computed with the old model).
    pub fn create(dir: &Path, model: SiteModel, force: bool) -> Result<Site, LandmarkError> {
        Site::check_can_create(dir, force)?;
        std::fs::create_dir_all(dir).map_err(|source| LandmarkError::CreateDir {
            path: dir.to_owned(),
            source,
        })?;
        let _lock = SiteLock::exclusive(dir)?;
        // Again under the lock: another writer may have made it meanwhile.
        Site::check_can_create(dir, force)?;
        let site = Site {
            dir: dir.to_owned(),
            model,
            places: Vec::new(),
            landmarks: Vec::new(),
            // Heights are physical and names are words: a new model keeps them.
            floor_heights: super::floors::FloorHeights::load(dir)?.heights(),
            names: super::names::SpokenNames::load(dir)?,
            buildings: super::buildings::Buildings::load(dir)?,
            matching: None,
            landmarks_on_disk: None,
        };
        let model_path = model_file(dir, site.model.fingerprint());
        binfile::write_atomic(
            &model_path,
            &binfile::encode(&site.model.header(), &site.model.payload()),
        )?;
        // The commit point: from here on the site is the new one.
        site.save_landmarks()?;
        site.remove_stale_models();
        Ok(site)
    }

    /// Whether [`Site::create`] would refuse `dir` (call it before spending
    /// minutes on training a model for it).
    pub fn check_can_create(dir: &Path, force: bool) -> Result<(), LandmarkError> {
        let lm_path = dir.join(LANDMARKS_FILE);
        match std::fs::symlink_metadata(&lm_path) {
            Ok(_) if !force => Err(LandmarkError::Exists {
                path: dir.to_owned(),
            }),
            Ok(_) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(source) => Err(LandmarkError::File(FileError::Read {
                path: lm_path,
                source,
            })),
        }
    }

    /// Load the site, change it with `change` and save it, holding the
    /// writer's lock throughout: no other writer's change can be lost. The
    /// edit is one step of the site's history: the files as they were are
    /// kept first (`landmarks undo` restores them; see [`super::history`])
    /// under the description `what`, and the places' names per language
    /// are saved with the landmarks. With `dry_run` the change is made on a
    /// copy and nothing is written: the returned site shows what the edit
    /// would make.
    pub fn edit<T, E>(
        dir: &Path,
        what: &str,
        dry_run: bool,
        change: impl FnOnce(&mut Site) -> Result<T, E>,
    ) -> Result<(Site, T), E>
    where
        E: From<LandmarkError>,
    {
        edit_as(dir, what, dry_run, change)
    }

    /// Undo the newest kept edit (`landmarks undo`): the site's files as
    /// they were before it. Returns what the edit was. Refused, changing
    /// nothing, when those landmarks belong to a model the site no longer
    /// has (it was retrained since).
    pub fn undo(dir: &Path) -> Result<super::history::Entry, LandmarkError> {
        Site::require_site(dir)?;
        let _lock = SiteLock::exclusive(dir)?;
        let entry = super::history::newest(dir)?;
        if let Some(kept) = entry.landmarks() {
            // The header alone (a campus's file is 200 MB): the kept file is
            // a link to one the site loaded, and the next load checks it whole.
            let header = binfile::read_header(&kept, LANDMARKS_MAGIC, LANDMARKS_VERSION)?;
            if !model_file(dir, header.fingerprint).exists() {
                return Err(LandmarkError::Invalid {
                    path: kept,
                    reason: "these landmarks belong to a model the site no longer has (it was retrained since); undo cannot restore them".into(),
                });
            }
        }
        super::history::restore(dir, &entry)?;
        Ok(entry)
    }

    pub(super) fn require_site(dir: &Path) -> Result<(), LandmarkError> {
        let lm_path = dir.join(LANDMARKS_FILE);
        match std::fs::metadata(&lm_path) {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(LandmarkError::NotASite {
                path: dir.to_owned(),
            }),
            // Permission denied and the like are not "not a site".
            Err(source) => Err(LandmarkError::File(FileError::Read {
                path: lm_path,
                source,
            })),
        }
    }

    /// Load and check both files (under the reader's lock).
    pub fn load(dir: &Path) -> Result<Site, LandmarkError> {
        Site::require_site(dir)?;
        let _lock = SiteLock::shared(dir)?;
        Site::load_unlocked(dir)
    }

    /// [`Site::load`] for recognising: the landmarks go straight into the
    /// matcher's gallery as the file is read ([`Site::matching`]), so their
    /// f32 descriptors and the file's bytes are never held whole. A campus
    /// of 100 000 landmarks then peaks at its gallery (100 MB) instead of
    /// file, descriptors and gallery at once (500 MB).
    pub fn load_for_matching(dir: &Path) -> Result<Site, LandmarkError> {
        Site::require_site(dir)?;
        let _lock = SiteLock::shared(dir)?;
        let (mut site, gallery, _) = Site::load_into(dir, Gallery::with_capacity)?;
        site.matching = Some(gallery);
        Ok(site)
    }

    /// [`Site::load`] for an enrolment: the model, the places and their
    /// names and heights, but not the landmarks, which stay on disk
    /// ([`Site::landmarks_on_disk`]): what the enrolment adds is then
    /// appended with [`super::place_edits::PlaceBook::append_from`]. Reads
    /// the model and the places, not a campus's 200 MB of landmarks.
    pub fn load_to_enrol(dir: &Path) -> Result<Site, LandmarkError> {
        Site::require_site(dir)?;
        let _lock = SiteLock::shared(dir)?;
        let (book, stored) = super::place_edits::PlaceBook::load(dir)?;
        let model = read_model(dir, stored.shape.fingerprint)?;
        let fingerprint = model.fingerprint();
        check_model_fits(
            &dir.join(LANDMARKS_FILE),
            &stored.shape,
            &model,
            fingerprint,
        )?;
        let landmarks_on_disk = Some(book.landmark_count());
        let (places, names) = book.into_places();
        Ok(Site {
            dir: dir.to_owned(),
            model,
            places,
            landmarks: Vec::new(),
            floor_heights: super::floors::FloorHeights::load(dir)?.heights(),
            names,
            buildings: super::buildings::Buildings::load(dir)?,
            matching: None,
            landmarks_on_disk,
        })
    }

    /// [`Site::load`] without taking the lock: for a writer that holds it.
    pub(super) fn load_unlocked(dir: &Path) -> Result<Site, LandmarkError> {
        Site::load_stored(dir).map(|(site, _)| site)
    }

    /// The base and its journal applied, and what was found on disk (for
    /// the next write).
    fn load_stored(dir: &Path) -> Result<(Site, Stored), LandmarkError> {
        let (mut site, landmarks, stored) =
            Site::load_into(dir, |_, count| Vec::with_capacity(count))?;
        site.landmarks = landmarks;
        Ok((site, stored))
    }

    /// The site without its landmarks, which go into the sink `make` gives
    /// (for the descriptors' length and the base's landmark count) as the
    /// base file is read, then through the journal's edits.
    fn load_into<S: LandmarkSink>(
        dir: &Path,
        make: impl FnOnce(usize, usize) -> S,
    ) -> Result<(Site, S, Stored), LandmarkError> {
        let lm_path = dir.join(LANDMARKS_FILE);
        Site::require_site(dir)?;
        let read_landmarks = |make| {
            binfile::read_streamed(&lm_path, LANDMARKS_MAGIC, LANDMARKS_VERSION, |header, r| {
                parse_landmarks(&lm_path, header, r, make)
            })
        };
        // The model the landmarks name is read first, so its fingerprint
        // (a hash of all its bytes, 8 MB: a tenth of the daemon's start to
        // its first frame) is computed on a thread of its own while the
        // landmarks and the journal load.
        // Errors are reported as if read in turn: the landmarks file's
        // own, then the model's, its fingerprint, its shape, the journal's.
        let named = binfile::read_header(&lm_path, LANDMARKS_MAGIC, LANDMARKS_VERSION)?;
        let model = match read_model(dir, named.fingerprint) {
            Ok(model) => model,
            Err(model_error) => {
                read_landmarks(make)?;
                return Err(model_error);
            }
        };
        let (loaded, fingerprint) = std::thread::scope(|scope| {
            // Without a thread to spare, it is hashed here, after.
            let hashing = std::thread::Builder::new()
                .name("fingerprint".into())
                .spawn_scoped(scope, || model.fingerprint())
                .ok();
            let loaded =
                read_landmarks(make).map(|(lm_header, (mut places, mut landmarks), base)| {
                    let shaped = lm_header.dim as usize == model.encoder.len()
                        && lm_header.kind == model.encoder.kind().code();
                    // Checked against the model's own fingerprint below.
                    let journal = shaped.then(|| {
                        journal::replay(dir, base, &lm_header, &mut places, &mut landmarks)
                    });
                    (lm_header, places, landmarks, base, journal)
                });
            let fingerprint = match hashing {
                Some(thread) => thread
                    .join()
                    .unwrap_or_else(|p| std::panic::resume_unwind(p)),
                None => model.fingerprint(),
            };
            (loaded, fingerprint)
        });
        let (lm_header, places, landmarks, base, journal) = loaded?;
        check_model_fits(&lm_path, &lm_header, &model, fingerprint)?;
        // Replayed whenever the model fits (checked just above).
        let journal = journal.ok_or_else(|| unfit_descriptors(&lm_path, &lm_header, &model))??;
        let site = Site {
            dir: dir.to_owned(),
            model,
            places,
            landmarks: Vec::new(),
            floor_heights: super::floors::FloorHeights::load(dir)?.heights(),
            names: super::names::SpokenNames::load(dir)?,
            buildings: super::buildings::Buildings::load(dir)?,
            matching: None,
            landmarks_on_disk: None,
        };
        let stored = Stored {
            base,
            shape: lm_header,
            journal,
        };
        Ok((site, landmarks, stored))
    }

    /// Write what an edit changed since `before` (the site as loaded, with
    /// `stored` on disk): appended to the journal, or the site whole when
    /// the change is no delta or the files would then hold as many removed
    /// landmarks as live ones, or more (see [`super::journal`]).
    fn commit(&self, before: &Snapshot, stored: &Stored) -> Result<(), LandmarkError> {
        match Delta::between(before, self) {
            Some(delta) if delta.is_empty() => Ok(()),
            Some(delta) if stored.compacts(delta.added(), self.landmarks.len()) => {
                self.save_landmarks()
            }
            Some(delta) => stored.append(&self.dir, &delta),
            None => self.save_landmarks(),
        }
    }

    /// Switch to `model` with every landmark re-described by it
    /// (`descriptors[i]` for landmark `i`), inside [`Site::edit`]: the new
    /// model file is written first, under its own name, and `edit`'s save
    /// of the landmarks is the commit point. Call
    /// [`Site::remove_stale_models`] once the edit is saved.
    pub fn replace_model(
        &mut self,
        model: SiteModel,
        descriptors: Vec<Vec<f32>>,
    ) -> Result<(), LandmarkError> {
        if descriptors.len() != self.landmarks.len() {
            return Err(LandmarkError::Invalid {
                path: self.dir.clone(),
                reason: format!(
                    "{} landmarks re-described for {} enrolled: the site changed meanwhile, retrain again",
                    descriptors.len(),
                    self.landmarks.len()
                ),
            });
        }
        let want = model.encoder.len();
        if let Some(d) = descriptors.iter().find(|d| d.len() != want) {
            return Err(LandmarkError::WrongLength { got: d.len(), want });
        }
        binfile::write_atomic(
            &model_file(&self.dir, model.fingerprint()),
            &binfile::encode(&model.header(), &model.payload()),
        )?;
        self.model = model;
        for (l, d) in self.landmarks.iter_mut().zip(descriptors) {
            l.descriptor = d;
        }
        Ok(())
    }

    /// Delete model files other than the current one (after a model change).
    pub fn remove_stale_models(&self) {
        let current = model_file(&self.dir, self.model.fingerprint());
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p != current && name.starts_with("model-") && name.ends_with(".bin") {
                if let Err(err) = std::fs::remove_file(&p) {
                    tracing::warn!(path = %p.display(), cause = %err, "cannot remove an old model file");
                }
            }
        }
    }

    /// Write the landmarks atomically, whole: a new base, and no journal.
    pub fn save_landmarks(&self) -> Result<(), LandmarkError> {
        // Its landmarks are int16 rows without sources, or on disk alone:
        // saving would lose them.
        let partial = if self.matching.is_some() {
            Some("a site loaded for matching cannot be saved")
        } else if self.landmarks_on_disk.is_some() {
            Some("a site loaded to enrol into holds only the new landmarks: it cannot be saved")
        } else {
            None
        };
        if let Some(reason) = partial {
            return Err(LandmarkError::Invalid {
                path: self.dir.join(LANDMARKS_FILE),
                reason: reason.into(),
            });
        }
        let mut w = Writer::default();
        w.u32(self.places.len() as u32);
        for p in &self.places {
            w.str(&p.label);
            w.str(&p.spoken);
        }
        for l in &self.landmarks {
            l.write(&mut w);
        }
        let header =
            self.model
                .rows_header(LANDMARKS_MAGIC, LANDMARKS_VERSION, self.landmarks.len());
        let bytes = binfile::encode(&header, &w.buf);
        // The old base's index goes first: never beside a base it does not index.
        landmark_index::remove(&self.dir)?;
        binfile::write_atomic(&self.dir.join(LANDMARKS_FILE), &bytes)?;
        // After the commit point: a journal left by a crash here follows
        // the old base and is ignored.
        journal::remove(&self.dir)?;
        let keys = self.landmarks.iter().map(|l| (l.place, l.source.as_str()));
        let of_place = landmark_index::grouped(self.places.len(), keys);
        if let Err(e) = landmark_index::write(&self.dir, Stamp::of(&bytes), &header, &of_place) {
            // The edit is saved; a removal will read the base instead.
            tracing::warn!(error = %e, "could not write the landmarks' index");
        }
        Ok(())
    }

    /// Rename a level of every place label: the floor (the first part,
    /// `floor10__hallway` -> `floor11__hallway`) or the kind of area (the
    /// last). A name derived from the old label is derived again; a name a
    /// helper gave stays. The places' names per language follow, and with
    /// `Level::Floor` the floor's stored height (written here, atomically:
    /// the caller keeps the history first). Returns the indices of the
    /// places relabelled; a label that would then exist twice is refused,
    /// changing nothing.
    pub fn relabel(
        &mut self,
        level: Level,
        from: &str,
        to: &str,
    ) -> Result<Vec<usize>, LandmarkError> {
        let relabelled = super::place_edits::relabel(
            &self.dir,
            &mut self.places,
            &mut self.names,
            level,
            from,
            to,
        )?;
        if let Some(heights) = relabelled.floor_heights {
            self.floor_heights = heights;
        }
        Ok(relabelled.places)
    }

    /// Index of the place `label`, adding it (with `spoken`, or the derived
    /// name) if new; a given `spoken` renames an existing place.
    pub fn place_index(&mut self, label: &str, spoken: Option<&str>) -> u32 {
        if let Some(i) = self.places.iter().position(|p| p.label == label) {
            if let Some(s) = spoken {
                self.places[i].spoken = s.to_owned();
            }
            return i as u32;
        }
        self.places.push(Place {
            label: label.to_owned(),
            spoken: spoken.map_or_else(|| spoken_name(label), str::to_owned),
        });
        (self.places.len() - 1) as u32
    }

    /// Enroll one descriptor (in memory; [`Site::save_landmarks`] writes).
    pub fn add(
        &mut self,
        label: &str,
        spoken: Option<&str>,
        source: String,
        descriptor: Vec<f32>,
    ) -> Result<(), LandmarkError> {
        let bad_name = |reason: String| LandmarkError::Invalid {
            path: self.dir.clone(),
            reason: format!("place {reason}"),
        };
        check_label(label).map_err(bad_name)?;
        if let Some(s) = spoken {
            check_spoken(s).map_err(|r| bad_name(format!("name {r}")))?;
        }
        if descriptor.len() != self.model.encoder.len() {
            return Err(LandmarkError::WrongLength {
                got: descriptor.len(),
                want: self.model.encoder.len(),
            });
        }
        let place = self.place_index(label, spoken);
        self.landmarks.push(Landmark {
            place,
            source,
            descriptor,
        });
        Ok(())
    }

    /// Remove the landmarks of `label` (only those whose source contains
    /// `source`, if given); a place left without landmarks is dropped.
    /// Returns how many landmarks went.
    /// Removes the landmarks of place `label` (those of one source only,
    /// matched whole: see [`source_matches`]); a place left with none goes.
    pub fn remove(&mut self, label: &str, source: Option<&str>) -> usize {
        let Some(p) = self.places.iter().position(|x| x.label == label) else {
            return 0;
        };
        let before = self.landmarks.len();
        self.landmarks.retain(|l| {
            !(l.place as usize == p && source.is_none_or(|s| source_matches(&l.source, s)))
        });
        let removed = before - self.landmarks.len();
        if !self.landmarks.iter().any(|l| l.place as usize == p) {
            self.places.remove(p);
            for l in &mut self.landmarks {
                if l.place as usize > p {
                    l.place -= 1;
                }
            }
        }
        removed
    }

    /// The distinct recordings (sources without their row or frame) of a
    /// place, for an error that says what there is.
    pub fn recordings_of(&self, label: &str) -> Vec<&str> {
        let mut out: Vec<&str> = self
            .landmarks
            .iter()
            .filter(|l| self.places[l.place as usize].label == label)
            .map(|l| recording(&l.source))
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Landmark count per place index.
    pub fn counts(&self) -> Vec<usize> {
        let mut c = vec![0; self.places.len()];
        for l in &self.landmarks {
            c[l.place as usize] += 1;
        }
        c
    }

    /// The matcher's gallery: one row per landmark, class = place index.
    pub fn gallery(&self) -> Gallery {
        if let Some(loaded) = &self.matching {
            return loaded.clone();
        }
        let mut g = Gallery::with_capacity(self.model.encoder.len(), self.landmarks.len());
        for l in &self.landmarks {
            g.push(&l.descriptor, l.place);
        }
        g
    }

    /// [`Site::gallery`], moved out of a site loaded for matching rather
    /// than copied, and the landmarks' f32 descriptors dropped: what
    /// matching keeps of the landmarks is the gallery alone.
    pub fn take_gallery(&mut self) -> Gallery {
        let gallery = match self.matching.take() {
            Some(loaded) => loaded,
            None => self.gallery(),
        };
        self.landmarks = Vec::new();
        gallery
    }

    /// Landmarks enrolled, in whichever form they were loaded.
    pub fn landmark_count(&self) -> usize {
        self.matching
            .as_ref()
            .map_or(self.landmarks.len(), Gallery::len)
            + self.landmarks_on_disk.unwrap_or(0)
    }
}

/// The model `<dir>/model-<fingerprint>.bin`, streamed: each array is read
/// straight into what holds it.
fn read_model(dir: &Path, fingerprint: u64) -> Result<SiteModel, LandmarkError> {
    let path = model_file(dir, fingerprint);
    binfile::read_streamed(&path, MODEL_MAGIC, MODEL_VERSION, |h, r| {
        SiteModel::from_file(&path, h, r)
    })
    .map(|(_, model, _)| model)
}

/// That the landmarks file at `path` (its header `header`) belongs to
/// `model`, whose fingerprint is `fingerprint`: the fingerprint it names,
/// then its descriptors' kind and length.
fn check_model_fits(
    path: &Path,
    header: &Header,
    model: &SiteModel,
    fingerprint: u64,
) -> Result<(), LandmarkError> {
    if fingerprint != header.fingerprint {
        return Err(LandmarkError::ModelMismatch {
            path: path.to_owned(),
            found: header.fingerprint,
            expected: fingerprint,
        });
    }
    if header.dim as usize != model.encoder.len() || header.kind != model.encoder.kind().code() {
        return Err(unfit_descriptors(path, header, model));
    }
    Ok(())
}

fn unfit_descriptors(path: &Path, header: &Header, model: &SiteModel) -> LandmarkError {
    LandmarkError::Invalid {
        path: path.to_owned(),
        reason: format!(
            "descriptors of kind {} and length {}, the model makes kind {} of length {}",
            header.kind,
            header.dim,
            model.encoder.kind().code(),
            model.encoder.len()
        ),
    }
}

/// `<dir>/model-<fingerprint>.bin`.
pub fn model_file(dir: &Path, fingerprint: u64) -> PathBuf {
    dir.join(format!("model-{fingerprint:016x}.bin"))
}

/// The smallest landmark record without its descriptor values: place (u32),
/// source length (u32), descriptor length (u64).
const LANDMARK_MIN_LEN: usize = 4 + 4 + 8;

/// The places at the head of `landmarks.bin`'s payload.
pub(super) fn parse_places(r: &mut impl Decode) -> Result<Vec<Place>, String> {
    let n_places = r.u32()?;
    let mut places = Vec::new();
    for _ in 0..n_places {
        let label = r.str()?;
        let spoken = r.str()?;
        // What `add` refuses is refused from a file too: a crafted site
        // must not make the daemon say "You are in ".
        check_label(&label).map_err(|e| format!("place {e}"))?;
        check_spoken(&spoken).map_err(|e| format!("place {label:?}: name {e}"))?;
        places.push(Place { label, spoken });
    }
    Ok(places)
}

/// The places and landmarks of `landmarks.bin`'s payload, the landmarks
/// into the sink `make` gives for (descriptor length, count).
pub(super) fn parse_landmarks<S: LandmarkSink>(
    path: &Path,
    header: &Header,
    r: &mut impl Decode,
    make: impl FnOnce(usize, usize) -> S,
) -> Result<(Vec<Place>, S), LandmarkError> {
    let invalid = |reason: String| LandmarkError::Invalid {
        path: path.to_owned(),
        reason,
    };
    let places = parse_places(r).map_err(invalid)?;
    let n_places = places.len() as u32;
    // The header's count is outside bytes: check it against what the payload
    // can hold before it sizes an allocation (a crafted count of 2^32 - 1
    // with a recomputed checksum would otherwise ask for hundreds of GB).
    let min_record = LANDMARK_MIN_LEN + 4 * header.dim as usize;
    let room = r.remaining() / min_record.max(1);
    if header.count as usize > room {
        return Err(invalid(format!(
            "header says {} landmarks, the {} bytes left hold at most {room}",
            header.count,
            r.remaining()
        )));
    }
    let mut landmarks = make(header.dim as usize, header.count as usize);
    for i in 0..header.count {
        let l = Landmark::read(r, header.dim).map_err(|e| invalid(format!("landmark {i}: {e}")))?;
        if l.place >= n_places {
            return Err(invalid(format!(
                "landmark {i} names place {} of {n_places}",
                l.place
            )));
        }
        landmarks.push(l);
    }
    r.finish().map_err(invalid)?;
    Ok((places, landmarks))
}

/// A landmark's recording: its source without the row (`labels.csv:12`) or
/// frame (`video walk.mp4 (...)#12`) it came from.
pub fn recording(source: &str) -> &str {
    match source.rfind(['#', ':']) {
        Some(i) if i + 1 < source.len() && source[i + 1..].bytes().all(|b| b.is_ascii_digit()) => {
            &source[..i]
        }
        _ => source,
    }
}

/// Whether `--source wanted` names this landmark's `source`, whole: the
/// source itself (`gallery.csv:12`), its recording (`gallery.csv`, or a
/// walk as `landmarks list --all` prints it without `#N`), the recording's
/// file (`clips/kitchen.mp4`) or that file's name (`kitchen.mp4`). Never a
/// part of a name: `gallery.csv:1` is not `gallery.csv:10`.
pub fn source_matches(source: &str, wanted: &str) -> bool {
    let rec = recording(source);
    if wanted == source || wanted == rec {
        return true;
    }
    // A walk's recording is "<kind> <path> (<details>)" (FrameSource::describe).
    let path = ["video ", "image folder ", "labels ", "camera "]
        .iter()
        .find_map(|kind| rec.strip_prefix(kind))
        .map_or(rec, |rest| rest.rsplit_once(" (").map_or(rest, |(p, _)| p));
    // Whole path components: `walks/kitchen.mp4` names
    // `/home/helper/walks/kitchen.mp4` (walks are stored by absolute path),
    // `kitchen.mp4` names it too, `chen.mp4` does not.
    !wanted.is_empty() && Path::new(path).ends_with(wanted)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::recognizer::binfile::Reader;

    pub(crate) fn tiny_model() -> SiteModel {
        let cb =
            Codebook::from_centroids(128, (0..128 * 4).map(|i| (i % 7) as f32 / 7.0).collect())
                .unwrap();
        SiteModel {
            processing_width: 320,
            dsift: DsiftOptions::default().validate().unwrap(),
            encoder: Encoder::untrained(DescriptorKind::Mdt, cb),
        }
    }

    #[test]
    fn site_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add(
            "floor1__hallway",
            None,
            "a.jpg".into(),
            vec![0.5, 0.1, 0.2, 0.3],
        )
        .unwrap();
        site.add(
            "kitchen",
            Some("the kitchen"),
            "b.jpg".into(),
            vec![0.1, 0.1, 0.9, 0.3],
        )
        .unwrap();
        site.save_landmarks().unwrap();
        let back = Site::load(dir.path()).unwrap();
        assert_eq!(back.places, site.places);
        assert_eq!(back.landmarks, site.landmarks);
        assert_eq!(back.model.fingerprint(), site.model.fingerprint());
        assert_eq!(back.places[0].spoken, "floor 1, hallway");
    }

    #[test]
    fn create_refuses_to_overwrite_without_force() {
        let dir = tempfile::tempdir().unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        assert!(matches!(
            Site::create(dir.path(), tiny_model(), false),
            Err(LandmarkError::Exists { .. })
        ));
        Site::create(dir.path(), tiny_model(), true).unwrap();
    }

    #[test]
    fn a_source_is_matched_whole() {
        let row = "clips/fullgal.csv:1";
        assert!(source_matches(row, "clips/fullgal.csv:1"));
        assert!(source_matches(row, "clips/fullgal.csv"));
        assert!(source_matches(row, "fullgal.csv"));
        assert!(!source_matches(
            "clips/fullgal.csv:10",
            "clips/fullgal.csv:1"
        ));
        assert!(!source_matches(row, "fullgal"));
        let frame = "video walks/kitchen.mp4 (H.264 High 640x360, 306 frames)#12";
        assert!(source_matches(frame, "kitchen.mp4"));
        assert!(source_matches(frame, "walks/kitchen.mp4"));
        assert!(source_matches(
            frame,
            "video walks/kitchen.mp4 (H.264 High 640x360, 306 frames)"
        ));
        assert!(!source_matches(frame, "kitchen"));
        assert!(!source_matches(frame, "High"));
        let absolute = "video /home/helper/walks/kitchen.mp4 (H.264 High 640x360, 306 frames)#12";
        assert!(source_matches(absolute, "walks/kitchen.mp4"));
        assert!(source_matches(absolute, "kitchen.mp4"));
        assert!(!source_matches(absolute, "chen.mp4"));
        assert!(!source_matches(absolute, ""));
        let folder = "image folder walks/hall (40 images)#3";
        assert!(source_matches(folder, "walks/hall"));
        assert!(source_matches(folder, "hall"));
    }

    #[test]
    fn remove_drops_empty_places_and_renumbers() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        for (p, s) in [("a", "1"), ("b", "2"), ("b", "3"), ("c", "4")] {
            site.add(p, None, s.into(), vec![0.0, 1.0, 2.0, 3.0])
                .unwrap();
        }
        assert_eq!(site.remove("b", Some("2")), 1);
        assert_eq!(site.places.len(), 3);
        assert_eq!(site.remove("a", None), 1);
        assert_eq!(
            site.places
                .iter()
                .map(|p| p.label.as_str())
                .collect::<Vec<_>>(),
            ["b", "c"]
        );
        assert_eq!(
            site.landmarks.iter().map(|l| l.place).collect::<Vec<_>>(),
            [0, 1]
        );
    }

    #[test]
    fn wrong_length_descriptor_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        assert!(matches!(
            site.add("a", None, "x".into(), vec![0.0; 3]),
            Err(LandmarkError::WrongLength { got: 3, want: 4 })
        ));
    }

    #[test]
    fn landmarks_pointing_at_a_missing_model_are_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let site = Site::create(dir.path(), tiny_model(), false).unwrap();
        std::fs::remove_file(model_file(dir.path(), site.model.fingerprint())).unwrap();
        let err = Site::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("model-"), "{err}");
    }

    #[test]
    fn load_errors_come_in_the_order_of_the_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add("a", None, "x".into(), vec![0.0, 1.0, 2.0, 3.0])
            .unwrap();
        site.save_landmarks().unwrap();
        let lm_path = dir.path().join(LANDMARKS_FILE);
        let model_path = model_file(dir.path(), site.model.fingerprint());
        let (lm_bytes, model_bytes) = (
            std::fs::read(&lm_path).unwrap(),
            std::fs::read(&model_path).unwrap(),
        );
        let load = || Site::load(dir.path()).unwrap_err();
        let load_matching = || Site::load_for_matching(dir.path()).unwrap_err();
        // A corrupt landmarks file before a missing model.
        let mut corrupt = lm_bytes.clone();
        let last = corrupt.len() - 5;
        corrupt[last] ^= 1;
        std::fs::write(&lm_path, &corrupt).unwrap();
        std::fs::remove_file(&model_path).unwrap();
        for err in [load(), load_matching()] {
            assert!(
                matches!(err, LandmarkError::File(FileError::Checksum { .. })),
                "{err}"
            );
        }
        std::fs::write(&lm_path, &lm_bytes).unwrap();
        assert!(load().to_string().contains("model-"));
        // A model whose bytes are another model's (same name): the mismatch,
        // though its descriptors' length differs too.
        let mut other = tiny_model();
        other.encoder = Encoder::untrained(
            DescriptorKind::Mdt,
            Codebook::from_centroids(128, vec![0.5; 128 * 6]).unwrap(),
        );
        assert_ne!(other.encoder.len(), site.model.encoder.len());
        std::fs::write(
            &model_path,
            binfile::encode(&other.header(), &other.payload()),
        )
        .unwrap();
        for err in [load(), load_matching()] {
            assert!(matches!(err, LandmarkError::ModelMismatch { .. }), "{err}");
        }
        std::fs::write(&model_path, &model_bytes).unwrap();
        assert_eq!(Site::load(dir.path()).unwrap().landmarks.len(), 1);
    }

    #[test]
    fn a_model_change_interrupted_before_the_commit_leaves_the_old_site() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add("a", None, "x".into(), vec![0.0, 1.0, 2.0, 3.0])
            .unwrap();
        site.save_landmarks().unwrap();
        // A new model written, then the process dies before landmarks.bin moves.
        let mut other = tiny_model();
        other.processing_width = 640;
        binfile::write_atomic(
            &model_file(dir.path(), other.fingerprint()),
            &binfile::encode(&other.header(), &other.payload()),
        )
        .unwrap();
        let back = Site::load(dir.path()).unwrap();
        assert_eq!(back.model.processing_width, 320);
        assert_eq!(back.landmarks.len(), 1);
        // Completing the change drops the old model file.
        Site::create(dir.path(), other, true).unwrap();
        let models = std::fs::read_dir(dir.path())
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .starts_with("model-")
            })
            .count();
        assert_eq!(models, 1);
        assert_eq!(Site::load(dir.path()).unwrap().model.processing_width, 640);
    }

    #[test]
    fn a_crafted_landmark_count_is_refused_before_allocating() {
        let dir = tempfile::tempdir().unwrap();
        let site = Site::create(dir.path(), tiny_model(), false).unwrap();
        let mut w = Writer::default();
        w.u32(0);
        let header = Header {
            magic: *LANDMARKS_MAGIC,
            version: LANDMARKS_VERSION,
            kind: site.model.encoder.kind().code(),
            dim: site.model.encoder.len() as u32,
            count: u32::MAX,
            fingerprint: site.model.fingerprint(),
        };
        // A valid container (checksum recomputed) with a lying count.
        std::fs::write(
            dir.path().join(LANDMARKS_FILE),
            binfile::encode(&header, &w.buf),
        )
        .unwrap();
        let err = Site::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("4294967295 landmarks"), "{err}");
    }

    #[test]
    fn concurrent_writers_lose_no_place() {
        let dir = tempfile::tempdir().unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        let writers: Vec<_> = (0..8)
            .map(|i| {
                let dir = dir.path().to_owned();
                std::thread::spawn(move || {
                    // As `enroll` does: compute on a copy, commit under the lock.
                    let mut scratch = Site::load_to_enrol(&dir).unwrap();
                    let before = scratch.landmarks.len();
                    scratch
                        .add(
                            &format!("place{i}"),
                            None,
                            "x".into(),
                            vec![0.0, 1.0, 2.0, 3.0],
                        )
                        .unwrap();
                    Site::edit_places(&dir, "test edit", false, |book| {
                        book.append_from(&scratch, before)
                    })
                    .unwrap();
                })
            })
            .collect();
        for w in writers {
            w.join().unwrap();
        }
        let site = Site::load(dir.path()).unwrap();
        assert_eq!(site.places.len(), 8, "{:?}", site.places);
        assert_eq!(site.landmarks.len(), 8);
    }

    #[test]
    fn a_writer_excludes_readers_for_a_bounded_wait_and_other_writers_until_done() {
        let dir = tempfile::tempdir().unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        let lock = SiteLock::exclusive(dir.path()).unwrap();
        let started = Instant::now();
        assert!(matches!(
            Site::load(dir.path()),
            Err(LandmarkError::Busy { .. })
        ));
        assert!(started.elapsed() >= READ_WAIT);
        let d = dir.path().to_owned();
        let writer = std::thread::spawn(move || {
            Site::edit(&d, "test edit", false, |site| {
                site.add("b", None, "y".into(), vec![0.0; 4])
            })
            .unwrap();
        });
        std::thread::sleep(Duration::from_millis(200));
        assert!(!writer.is_finished(), "a second writer waits");
        drop(lock);
        writer.join().unwrap();
        assert_eq!(Site::load(dir.path()).unwrap().places.len(), 1);
    }

    #[test]
    fn an_enrolment_against_a_model_replaced_meanwhile_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut scratch = Site::create(dir.path(), tiny_model(), false).unwrap();
        scratch.add("a", None, "x".into(), vec![0.0; 4]).unwrap();
        let mut other = tiny_model();
        other.processing_width = 640;
        Site::create(dir.path(), other, true).unwrap();
        let err = Site::edit_places(dir.path(), "test edit", false, |book| {
            book.append_from(&scratch, 0)
        })
        .unwrap_err();
        assert!(matches!(err, LandmarkError::ModelChanged { .. }), "{err}");
        let site = Site::load(dir.path()).unwrap();
        assert_eq!(site.model.processing_width, 640);
        assert!(site.landmarks.is_empty());
    }

    #[test]
    fn a_killed_writers_temporary_file_goes_at_the_next_write() {
        let dir = tempfile::tempdir().unwrap();
        let site = Site::create(dir.path(), tiny_model(), false).unwrap();
        let stale = dir.path().join(".landmarks.bin.tmp-999999");
        std::fs::write(&stale, b"half a file").unwrap();
        Site::load(dir.path()).unwrap();
        assert!(stale.exists(), "readers leave it (a writer may be running)");
        Site::edit(dir.path(), "test edit", false, |_| {
            Ok::<_, LandmarkError>(())
        })
        .unwrap();
        assert!(!stale.exists());
        assert_eq!(
            Site::load(dir.path()).unwrap().model.fingerprint(),
            site.model.fingerprint()
        );
    }

    #[test]
    fn permission_denied_is_not_reported_as_not_a_site() {
        let dir = tempfile::tempdir().unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        // A folder we may not search (root ignores modes: make it a file
        // path through a regular file instead, which fails with ENOTDIR).
        let file = dir.path().join("plain");
        std::fs::write(&file, b"").unwrap();
        let err = Site::load(&file.join("site")).unwrap_err();
        assert!(!matches!(err, LandmarkError::NotASite { .. }), "{err}");
        assert!(err.to_string().contains("cannot read"), "{err}");
    }

    #[test]
    fn train_into_an_existing_site_is_refused_up_front() {
        let dir = tempfile::tempdir().unwrap();
        Site::check_can_create(dir.path(), false).unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        assert!(matches!(
            Site::check_can_create(dir.path(), false),
            Err(LandmarkError::Exists { .. })
        ));
        Site::check_can_create(dir.path(), true).unwrap();
    }

    #[test]
    fn places_and_names_that_say_nothing_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        for label in ["", "____", "__", " ", "-_-", "a\nb"] {
            assert!(
                site.add(label, None, "x".into(), vec![0.0; 4]).is_err(),
                "label {label:?}"
            );
        }
        for name in ["", "   ", ",.", "x\u{7}"] {
            assert!(
                site.add("kitchen", Some(name), "x".into(), vec![0.0; 4])
                    .is_err(),
                "name {name:?}"
            );
        }
        assert!(site.landmarks.is_empty() && site.places.is_empty());
        site.add("kitchen", Some("the kitchen"), "x".into(), vec![0.0; 4])
            .unwrap();
        // And from a file, as a crafted landmarks.bin would hold them.
        site.places[0].spoken = "  ".into();
        site.save_landmarks().unwrap();
        let err = Site::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("nothing to say"), "{err}");
    }

    #[test]
    fn relabelling_a_floor_moves_its_places_names_and_height_and_undo_brings_them_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        for (label, name) in [
            ("floor10__hallway", None),
            ("floor10__lift", Some("the lifts")),
            ("floor12__hallway", None),
        ] {
            site.add(label, name, "x".into(), vec![0.0; 4]).unwrap();
        }
        site.names.set("es", "floor10__lift", "los ascensores");
        site.save_landmarks().unwrap();
        site.names.save(dir.path()).unwrap();
        let mut floors = super::super::floors::FloorHeights::default();
        floors.merge_session(&[("floor10".to_owned(), 0.0), ("floor12".to_owned(), 7.0)].into());
        floors.save(dir.path()).unwrap();

        let (site, relabelled) = Site::edit(dir.path(), "relabel", false, |s| {
            s.relabel(Level::Floor, "floor10", "floor11")
        })
        .unwrap();
        assert_eq!(relabelled, [0, 1]);
        let labels: Vec<(&str, &str)> = site
            .places
            .iter()
            .map(|p| (p.label.as_str(), p.spoken.as_str()))
            .collect();
        assert_eq!(
            labels,
            [
                ("floor11__hallway", "floor 11, hallway"),
                ("floor11__lift", "the lifts"),
                ("floor12__hallway", "floor 12, hallway")
            ]
        );
        let loaded = Site::load(dir.path()).unwrap();
        assert_eq!(
            loaded.names.get("es", "floor11__lift"),
            Some("los ascensores")
        );
        assert_eq!(loaded.floor_heights.get("floor11"), Some(&0.0));
        assert!(!loaded.floor_heights.contains_key("floor10"));
        // A rename that would make two places of one is refused whole.
        let err = Site::edit(dir.path(), "relabel", false, |s| {
            s.relabel(Level::Floor, "floor12", "floor11")
        })
        .unwrap_err();
        assert!(err.to_string().contains("would make two"), "{err}");
        assert_eq!(Site::load(dir.path()).unwrap().places, loaded.places);

        Site::undo(dir.path()).unwrap();
        let back = Site::load(dir.path()).unwrap();
        assert_eq!(back.places[0].label, "floor10__hallway");
        assert_eq!(
            back.names.get("es", "floor10__lift"),
            Some("los ascensores")
        );
        assert_eq!(back.floor_heights.get("floor10"), Some(&0.0));
    }

    #[test]
    fn not_a_site_says_how_to_make_one() {
        let dir = tempfile::tempdir().unwrap();
        let err = Site::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("train-codebook"), "{err}");
    }

    #[test]
    fn truncated_model_is_a_typed_error() {
        let dir = tempfile::tempdir().unwrap();
        Site::create(dir.path(), tiny_model(), false).unwrap();
        let p = model_file(dir.path(), tiny_model().fingerprint());
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(matches!(
            Site::load(dir.path()),
            Err(LandmarkError::File(FileError::Truncated { .. }))
        ));
    }

    /// Both files of a small site with two places, as bytes.
    fn site_bytes() -> (Vec<u8>, Vec<u8>) {
        static BYTES: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
        BYTES.get_or_init(make_site_bytes).clone()
    }

    fn make_site_bytes() -> (Vec<u8>, Vec<u8>) {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add(
            "floor1__hall",
            None,
            "a.jpg".into(),
            vec![0.5, 0.1, 0.2, 0.3],
        )
        .unwrap();
        site.add("kitchen", Some("the kitchen"), "b.jpg".into(), vec![0.1; 4])
            .unwrap();
        site.save_landmarks().unwrap();
        let model = std::fs::read(model_file(dir.path(), site.model.fingerprint())).unwrap();
        let landmarks = std::fs::read(dir.path().join(LANDMARKS_FILE)).unwrap();
        (model, landmarks)
    }

    /// Make mutated bytes a valid container again (length and checksum), as
    /// an attacker recomputing the CRC would: the parsers behind the
    /// checksum get the fuzzing, not just the checksum.
    fn reseal(mut bytes: Vec<u8>, fix_len: bool) -> Vec<u8> {
        let n = bytes.len();
        if n < binfile::HEADER_LEN + 4 {
            return bytes;
        }
        if fix_len {
            let payload = (n - binfile::HEADER_LEN - 4) as u64;
            bytes[32..40].copy_from_slice(&payload.to_le_bytes());
        }
        let crc = crc32fast::hash(&bytes[..n - 4]);
        bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
        bytes
    }

    fn load_bytes(model: &[u8], landmarks: &[u8]) {
        let p = Path::new("fuzz");
        let Ok((mh, mp)) = binfile::decode(p, model, MODEL_MAGIC, MODEL_VERSION) else {
            return;
        };
        let Ok(model) = SiteModel::from_file(p, &mh, &mut Reader::new(mp)) else {
            return;
        };
        let _ = model.scales();
        let Ok((lh, lp)) = binfile::decode(p, landmarks, LANDMARKS_MAGIC, LANDMARKS_VERSION) else {
            return;
        };
        // Into the list and into the gallery alike: the same places, the
        // same rows, or the same refusal.
        let listed = parse_landmarks(p, &lh, &mut Reader::new(lp), |_, n| Vec::with_capacity(n));
        let matched = parse_landmarks(p, &lh, &mut Reader::new(lp), Gallery::with_capacity);
        match (listed, matched) {
            (Ok((places, lms)), Ok((matched_places, gallery))) => {
                assert!(lms.iter().all(|l| (l.place as usize) < places.len()));
                assert_eq!(places, matched_places);
                let mut from_list = Gallery::with_capacity(lh.dim as usize, lms.len());
                lms.into_iter()
                    .for_each(|l| LandmarkSink::push(&mut from_list, l));
                assert_eq!(from_list, gallery);
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("listed {:?}, matched {:?}", a.err(), b.err()),
        }
    }

    /// What a site loaded to edit and one loaded to recognise hold alike.
    pub(crate) fn assert_loads_alike(dir: &Path) {
        match (Site::load(dir), Site::load_for_matching(dir)) {
            (Ok(listed), Ok(matched)) => {
                assert_eq!(listed.places, matched.places);
                assert!(matched.landmarks.is_empty());
                assert_eq!(matched.landmark_count(), listed.landmarks.len());
                assert_eq!(matched.matching.as_ref(), Some(&listed.gallery()));
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("load {:?}, load_for_matching {:?}", a.err(), b.err()),
        }
    }

    #[test]
    fn a_site_loaded_for_matching_holds_the_gallery_and_refuses_to_be_saved() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        for (i, label) in ["floor1__kitchen", "floor2__hallway", "floor1__kitchen"]
            .into_iter()
            .enumerate()
        {
            let d = vec![i as f32, 1.0, -2.0 * i as f32, 0.5];
            site.add(label, None, format!("walk.mp4#{i}"), d).unwrap();
        }
        site.save_landmarks().unwrap();
        assert_loads_alike(dir.path());
        let mut matched = Site::load_for_matching(dir.path()).unwrap();
        assert_eq!(matched.landmark_count(), 3);
        let err = matched.save_landmarks().unwrap_err().to_string();
        assert!(err.contains("loaded for matching"), "{err}");
        // Taking the gallery moves it out, as built from the landmarks.
        assert_eq!(matched.take_gallery(), site.gallery());
        assert_eq!(Site::load(dir.path()).unwrap().landmarks, site.landmarks);
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_site_files_never_panic(
            model in crate::fuzz::outside_bytes(vec![site_bytes().0]),
            landmarks in crate::fuzz::outside_bytes(vec![site_bytes().1]),
            which in 0u8..3,
            fix_len in proptest::bool::ANY,
        ) {
            let (good_model, good_landmarks) = site_bytes();
            match which {
                0 => load_bytes(&reseal(model, fix_len), &good_landmarks),
                1 => load_bytes(&good_model, &reseal(landmarks, fix_len)),
                _ => load_bytes(&reseal(model, fix_len), &reseal(landmarks, fix_len)),
            }
        }
    }
}
