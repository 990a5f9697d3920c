//! Evaluation protocols: which frames are the gallery (the enrolled
//! landmarks) and which are queried, in one or more folds.
//!
//! - `source-split`: the labels file's own `split` column (gallery / query).
//! - `cross-clip`: leave one clip out. Every clip of a place that has two or
//!   more clips is held out once as the queries; all other frames stay in the
//!   gallery. This is a second visit to a known place (often walking the other
//!   way), the honest test of a wearable that was enrolled once.
//! - explicit: `--gallery CSV... --queries CSV...`, every row, split ignored.
//! - `sequence-open`: walks through places nobody enrolled. The floors are
//!   dealt, in natural order, into [`OPEN_SET_SPLITS`] groups (floor i goes
//!   to group i mod 5, so alike neighbouring floors land in different
//!   groups); each group is left out of the site whole and every one of its
//!   clips is walked. Every floor is unenrolled in exactly one split.
//!
//! The sequence protocols report each [`WalkKind`] on its own row; they are
//! never pooled.
//!
//! Anything learned without labels (the codebook) is trained on frames that
//! are in the gallery of every fold, so no fold ever trains on its queries.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::str::FromStr;

use crate::dataset::{Dataset, LabelledFrame, SPLIT_COLUMN};
use crate::recognizer::landmarks::Level;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    SourceSplit,
    CrossClip,
    /// Held-out clips replayed in order through the daemon's decision logic.
    Sequence,
    /// The source split's queries, clip by clip in frame order, through the
    /// decision logic: walking a route that was enrolled.
    SequenceSource,
    /// Walks through floors left out of the site (open set).
    SequenceOpen,
    /// Every kind of walk (enrolled routes, second visits, unenrolled
    /// floors), each on its own row: what the daemon's decision defaults
    /// are calibrated on, for the worst row.
    SequenceAll,
}

/// Groups of floors left out, one at a time, by the open-set protocol.
pub const OPEN_SET_SPLITS: usize = 5;

/// What a walk of a sequence protocol is, from the site's point of view.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum WalkKind {
    /// A route whose neighbouring frames were enrolled (the source split).
    Route,
    /// A second visit: the whole clip was left out, its place enrolled from
    /// another clip (often walked the other way).
    SecondVisit,
    /// A floor nobody enrolled: naming any place or floor is wrong.
    OpenSet,
}

impl WalkKind {
    pub const ALL: [WalkKind; 3] = [WalkKind::Route, WalkKind::SecondVisit, WalkKind::OpenSet];

    pub fn name(self) -> &'static str {
        match self {
            WalkKind::Route => "enrolled route",
            WalkKind::SecondVisit => "second visit",
            WalkKind::OpenSet => "unenrolled floor",
        }
    }
}

impl Protocol {
    pub const ALL: [Protocol; 6] = [
        Protocol::SourceSplit,
        Protocol::CrossClip,
        Protocol::Sequence,
        Protocol::SequenceSource,
        Protocol::SequenceOpen,
        Protocol::SequenceAll,
    ];

    /// Whether the protocol replays walks through the decision filter.
    pub fn is_sequence(self) -> bool {
        matches!(
            self,
            Protocol::Sequence
                | Protocol::SequenceSource
                | Protocol::SequenceOpen
                | Protocol::SequenceAll
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            Protocol::SourceSplit => "source-split",
            Protocol::CrossClip => "cross-clip",
            Protocol::Sequence => "sequence",
            Protocol::SequenceSource => "sequence-source",
            Protocol::SequenceOpen => "sequence-open",
            Protocol::SequenceAll => "sequence-all",
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Protocol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Protocol::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Protocol::ALL.iter().map(|p| p.name()).collect();
                format!("unknown protocol {s:?} (known: {})", names.join(", "))
            })
    }
}

/// One gallery / query partition, by index into the dataset's frames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fold {
    /// Short name for reports (e.g. the held-out clip).
    pub name: String,
    /// What its queries are to the site (for the sequence protocols' rows).
    pub kind: WalkKind,
    pub gallery: Vec<usize>,
    pub queries: Vec<usize>,
}

/// The folds of a protocol and the frames unsupervised training may use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    pub folds: Vec<Fold>,
    /// Frames in every fold's gallery.
    pub training: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    #[error("{path}, line {line}: split is {value:?}, expected \"gallery\" or \"query\"")]
    BadSplit {
        path: String,
        line: u64,
        value: String,
    },
    #[error("the {protocol} protocol found no query frames{hint}")]
    NoQueries { protocol: Protocol, hint: String },
    #[error("the {protocol} protocol found no gallery frames")]
    NoGallery { protocol: Protocol },
    #[error(
        "class {class:?} has queries but no gallery frame in fold {fold}: nothing could ever recognise it"
    )]
    EmptyClass { class: String, fold: String },
}

/// The source split: the `split` column decides.
pub fn source_split(data: &Dataset) -> Result<Plan, ProtocolError> {
    let mut gallery = Vec::new();
    let mut queries = Vec::new();
    for (i, f) in data.frames.iter().enumerate() {
        match f.get(SPLIT_COLUMN).unwrap_or("") {
            "gallery" | "train" => gallery.push(i),
            "query" | "test" => queries.push(i),
            other => {
                return Err(ProtocolError::BadSplit {
                    path: f.source.display().to_string(),
                    line: f.line,
                    value: other.to_owned(),
                });
            }
        }
    }
    let fold = Fold {
        name: "source-split".into(),
        kind: WalkKind::Route,
        gallery: gallery.clone(),
        queries,
    };
    finish(Protocol::SourceSplit, vec![fold], "")
}

/// Leave one clip out over the places (values of `place_column`) with two or more clips.
pub fn cross_clip(
    data: &Dataset,
    place_column: &str,
    protocol: Protocol,
) -> Result<Plan, ProtocolError> {
    let mut clips_of: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    for f in &data.frames {
        clips_of
            .entry(f.get(place_column).unwrap_or(""))
            .or_default()
            .insert(f.clip());
    }
    let held_out: BTreeSet<String> = clips_of
        .values()
        .filter(|clips| clips.len() >= 2)
        .flatten()
        .cloned()
        .collect();
    let folds = held_out
        .iter()
        .map(|clip| {
            let (queries, gallery) =
                (0..data.frames.len()).partition(|&i| data.frames[i].clip() == *clip);
            Fold {
                name: clip.clone(),
                kind: WalkKind::SecondVisit,
                gallery,
                queries,
            }
        })
        .collect();
    finish(protocol, folds, " (no place has two or more clips)")
}

/// The open-set splits: one plan per group of floors left out (see the
/// module doc), each trained on its own gallery, since a site that never
/// enrolled a floor never saw its frames. Floors are the first `__` part of
/// `place_column`.
pub fn open_set(data: &Dataset, place_column: &str) -> Result<Vec<Plan>, ProtocolError> {
    let floor_of = |f: &LabelledFrame| -> String {
        let place = f.get(place_column).unwrap_or("");
        Level::Floor.of(place).to_owned()
    };
    let mut floors: Vec<String> = data.frames.iter().map(floor_of).collect();
    floors.sort_by(|a, b| crate::dataset::natural_cmp(a, b));
    floors.dedup();
    if floors.len() < 2 {
        return Err(ProtocolError::NoQueries {
            protocol: Protocol::SequenceOpen,
            hint: " (the open set needs two or more floors)".into(),
        });
    }
    let splits = OPEN_SET_SPLITS.min(floors.len());
    (0..splits)
        .map(|k| {
            let left_out: BTreeSet<&str> = floors
                .iter()
                .enumerate()
                .filter(|(i, _)| i % splits == k)
                .map(|(_, f)| f.as_str())
                .collect();
            let (queries, gallery) = (0..data.frames.len())
                .partition(|&i| left_out.contains(floor_of(&data.frames[i]).as_str()));
            let name = left_out.iter().copied().collect::<Vec<_>>().join("+");
            finish(
                Protocol::SequenceOpen,
                vec![Fold {
                    name: format!("without {name}"),
                    kind: WalkKind::OpenSet,
                    gallery,
                    queries,
                }],
                "",
            )
        })
        .collect()
}

/// Two plans as one: all folds of both, training on what every fold's
/// gallery holds.
pub fn merge(a: Plan, b: Plan) -> Plan {
    let mut folds = a.folds;
    folds.extend(b.folds);
    let keep: BTreeSet<usize> = b.training.into_iter().collect();
    let training = a
        .training
        .into_iter()
        .filter(|i| keep.contains(i))
        .collect();
    Plan { folds, training }
}

/// Every row of `gallery` against every row of `queries` (indices follow
/// the concatenation gallery-then-queries).
pub fn explicit(n_gallery: usize, n_queries: usize) -> Result<Plan, ProtocolError> {
    let fold = Fold {
        name: "explicit".into(),
        kind: WalkKind::Route,
        gallery: (0..n_gallery).collect(),
        queries: (n_gallery..n_gallery + n_queries).collect(),
    };
    finish(Protocol::SourceSplit, vec![fold], "")
}

fn finish(protocol: Protocol, folds: Vec<Fold>, hint: &str) -> Result<Plan, ProtocolError> {
    if folds.iter().all(|f| f.queries.is_empty()) {
        return Err(ProtocolError::NoQueries {
            protocol,
            hint: hint.into(),
        });
    }
    if folds.iter().any(|f| f.gallery.is_empty()) {
        return Err(ProtocolError::NoGallery { protocol });
    }
    let mut training: BTreeSet<usize> = folds[0].gallery.iter().copied().collect();
    for f in &folds[1..] {
        let g: BTreeSet<usize> = f.gallery.iter().copied().collect();
        training = training.intersection(&g).copied().collect();
    }
    Ok(Plan {
        folds,
        training: training.into_iter().collect(),
    })
}

/// Fail when a fold queries a class that its gallery lacks ("an empty class").
pub fn check_classes(
    plan: &Plan,
    frames: &[LabelledFrame],
    label: &str,
) -> Result<(), ProtocolError> {
    for fold in &plan.folds {
        let known: BTreeSet<&str> = fold
            .gallery
            .iter()
            .filter_map(|&i| frames[i].get(label))
            .collect();
        if let Some(q) = fold
            .queries
            .iter()
            .find(|&&i| !known.contains(frames[i].get(label).unwrap_or("")))
        {
            return Err(ProtocolError::EmptyClass {
                class: frames[*q].get(label).unwrap_or("").to_owned(),
                fold: fold.name.clone(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn frame(place: &str, clip: &str, split: &str) -> LabelledFrame {
        LabelledFrame {
            path: PathBuf::from(format!("{clip}.jpg")),
            columns: [("place", place), ("clip", clip), ("split", split)]
                .into_iter()
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .collect(),
            line: 2,
            source: PathBuf::from("labels.csv"),
        }
    }

    fn data(rows: &[(&str, &str, &str)]) -> Dataset {
        Dataset {
            frames: rows.iter().map(|(p, c, s)| frame(p, c, s)).collect(),
            columns: vec!["place".into(), "clip".into(), "split".into()],
        }
    }

    #[test]
    fn source_split_follows_the_column() {
        let d = data(&[
            ("a", "c1", "gallery"),
            ("a", "c1", "query"),
            ("b", "c2", "gallery"),
        ]);
        let plan = source_split(&d).unwrap();
        assert_eq!(plan.folds[0].gallery, vec![0, 2]);
        assert_eq!(plan.folds[0].queries, vec![1]);
        assert_eq!(plan.training, vec![0, 2]);
    }

    #[test]
    fn bad_split_value_names_the_line() {
        let d = data(&[("a", "c1", "validation")]);
        let err = source_split(&d).unwrap_err().to_string();
        assert!(
            err.contains("validation") && err.contains("line 2"),
            "{err}"
        );
    }

    #[test]
    fn cross_clip_holds_out_each_clip_of_multi_clip_places() {
        let d = data(&[
            ("a", "a1", "gallery"),
            ("a", "a2", "gallery"),
            ("a", "a2", "query"),
            ("b", "b1", "gallery"),
        ]);
        let plan = cross_clip(&d, "place", Protocol::CrossClip).unwrap();
        let names: Vec<_> = plan.folds.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["a1", "a2"]);
        assert_eq!(plan.folds[1].queries, vec![1, 2]);
        assert_eq!(plan.folds[1].gallery, vec![0, 3]);
        // Only b1 is in both galleries: codebooks never see a query.
        assert_eq!(plan.training, vec![3]);
    }

    #[test]
    fn cross_clip_without_repeated_places_is_a_clear_error() {
        let d = data(&[("a", "a1", "gallery"), ("b", "b1", "gallery")]);
        let err = cross_clip(&d, "place", Protocol::CrossClip)
            .unwrap_err()
            .to_string();
        assert!(err.contains("two or more clips"), "{err}");
    }

    #[test]
    fn open_set_leaves_every_floor_out_once_and_trains_without_it() {
        let rows: Vec<(String, String)> = (1..=7)
            .map(|f| (format!("floor{f}__hall"), format!("c{f}")))
            .collect();
        let d = data(
            &rows
                .iter()
                .map(|(p, c)| (p.as_str(), c.as_str(), "gallery"))
                .collect::<Vec<_>>(),
        );
        let plans = open_set(&d, "place").unwrap();
        assert_eq!(plans.len(), OPEN_SET_SPLITS);
        let mut queried: Vec<usize> = plans
            .iter()
            .flat_map(|p| p.folds[0].queries.clone())
            .collect();
        queried.sort();
        assert_eq!(queried, (0..7).collect::<Vec<_>>());
        for p in &plans {
            assert_eq!(p.folds[0].kind, WalkKind::OpenSet);
            // Nothing a split queries is in its training or its gallery.
            for q in &p.folds[0].queries {
                assert!(!p.training.contains(q) && !p.folds[0].gallery.contains(q));
            }
        }
        // Floors 1 and 6 (positions 0 and 5) share the first split; 1 and 2 never do.
        assert_eq!(plans[0].folds[0].queries, vec![0, 5]);
        assert_eq!(plans[0].folds[0].name, "without floor1+floor6");
    }

    #[test]
    fn empty_class_is_reported() {
        let d = data(&[("a", "a1", "gallery"), ("b", "b1", "query")]);
        let plan = source_split(&d).unwrap();
        let err = check_classes(&plan, &d.frames, "place")
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"b\""), "{err}");
    }
}
