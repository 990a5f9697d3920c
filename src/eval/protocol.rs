//! Evaluation protocols: which frames are the gallery (the enrolled
//! landmarks) and which are queried, in one or more folds.
//!
//! - `source-split`: the labels file's own `split` column (gallery / query).
//! - `cross-clip`: leave one clip out. Every clip of a place that has two or
//!   more clips is held out once as the queries; all other frames stay in the
//!   gallery. This is a second visit to a known place (often walking the other
//!   way), the honest test of a wearable that was enrolled once.
//! - explicit: `--gallery CSV... --queries CSV...`, every row, split ignored.
//!
//! Anything learned without labels (the codebook) is trained on frames that
//! are in the gallery of every fold, so no fold ever trains on its queries.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::str::FromStr;

use crate::dataset::{Dataset, LabelledFrame, SPLIT_COLUMN};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    SourceSplit,
    CrossClip,
    /// Held-out clips replayed in order through the daemon's decision logic.
    Sequence,
    /// The source split's queries, clip by clip in frame order, through the
    /// decision logic: walking a route that was enrolled.
    SequenceSource,
    /// Both sequence protocols together: what the daemon's decision
    /// defaults are calibrated on (both situations happen to a wearer).
    SequenceAll,
}

impl Protocol {
    pub const ALL: [Protocol; 5] = [
        Protocol::SourceSplit,
        Protocol::CrossClip,
        Protocol::Sequence,
        Protocol::SequenceSource,
        Protocol::SequenceAll,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Protocol::SourceSplit => "source-split",
            Protocol::CrossClip => "cross-clip",
            Protocol::Sequence => "sequence",
            Protocol::SequenceSource => "sequence-source",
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
                gallery,
                queries,
            }
        })
        .collect();
    finish(protocol, folds, " (no place has two or more clips)")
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
    fn empty_class_is_reported() {
        let d = data(&[("a", "a1", "gallery"), ("b", "b1", "query")]);
        let plan = source_split(&d).unwrap();
        let err = check_classes(&plan, &d.frames, "place")
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"b\""), "{err}");
    }
}
