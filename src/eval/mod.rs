//! Evaluation protocols, metrics, tables and plots: the paper's Table 1
//! (descriptor x classifier), precision at N (Eq. 8), per-class accuracy,
//! confusion matrices (Fig. 5) and retrieval sheets (Fig. 3) on labelled
//! frames.
//!
//! The run: load the labels, plan the folds ([`protocol`]), compute every
//! frame's dense SIFT once on all cores ([`extract`]), then for each run (a
//! codebook seed) train the codebook on frames no fold queries, encode every
//! frame with each descriptor, and classify each fold's queries by k-NN on
//! Pearson correlation and by a linear SVM.

pub mod extract;
pub mod metrics;
pub mod npy;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod sequence;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

use crate::dataset::{Dataset, DatasetError, LabelledFrame};
use crate::features::codebook::{Codebook, KmeansOptions};
use crate::features::descriptor::{DescriptorSpec, EncodeWorkspace, Encoder, LocalFeatures};
use crate::features::dsift::DsiftSpec;
use crate::features::training::{TrainingError, build_encoder, train_codebook};
use crate::features::verify::{
    DEFAULT_MAX_KEYPOINTS, KeypointSet, VerifySpec, VerifyWorkspace, inliers, select,
};
use crate::recognizer::filter::{DecisionOptions, Hierarchy};
use crate::recognizer::matcher::{Gallery, Match, knn_vote, rank_scores};
use crate::recognizer::svm::{LinearSvm, SvmSpec};
use extract::{ExtractError, FrameFeatures, StageTimes, extract_all};
use metrics::{Confusion, mean_std, precision_at};
use protocol::{Plan, Protocol, ProtocolError};

/// The N of precision at N reported.
pub const PRECISION_AT: [usize; 3] = [1, 5, 10];

/// Where the frames come from.
#[derive(Debug, Clone)]
pub enum EvalData {
    /// One or more labels files split by a protocol.
    Protocol {
        csvs: Vec<PathBuf>,
        protocol: Protocol,
    },
    /// Every row of the gallery files against every row of the query files.
    Explicit {
        gallery: Vec<PathBuf>,
        queries: Vec<PathBuf>,
    },
}

/// A row of the results table: a descriptor and its settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DescriptorChoice {
    /// As printed: "hbof", "vlad+root+sp2", "default", ...
    pub name: String,
    pub spec: DescriptorSpec,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Classifier {
    Knn,
    Svm,
}

impl Classifier {
    pub fn name(self) -> &'static str {
        match self {
            Classifier::Knn => "knn",
            Classifier::Svm => "svm",
        }
    }
}

impl std::str::FromStr for Classifier {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "knn" => Ok(Classifier::Knn),
            "svm" => Ok(Classifier::Svm),
            _ => Err(format!("unknown classifier {s:?} (known: knn, svm)")),
        }
    }
}

/// Everything one evaluation needs.
#[derive(Debug, Clone)]
pub struct EvalSpec {
    pub data: EvalData,
    pub label: String,
    pub descriptors: Vec<DescriptorChoice>,
    pub classifiers: Vec<Classifier>,
    pub k: usize,
    pub runs: usize,
    pub seed: u64,
    pub processing_width: u32,
    pub dsift: DsiftSpec,
    pub codebook: KmeansOptions,
    pub codebook_sample: usize,
    pub svm: SvmSpec,
    /// Decision options for the sequence protocol (and the calibration's base).
    pub decision: DecisionOptions,
    /// Precision the sequence calibration must reach.
    pub target_precision: f64,
    /// Sequence protocol: write each clip's per-frame place scores (JSON)
    /// into this folder, for offline analysis of the decision.
    pub dump_scores: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    #[error(transparent)]
    Extract(#[from] ExtractError),
    #[error("training failed: {0}")]
    Training(#[from] TrainingError),
    #[error("the sequence protocol needs `floor__area` place labels in a `place` column")]
    NoPlaceColumn,
    #[error("cannot write scores to {path}: {source}")]
    Dump {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Progress callbacks, so the CLI can draw bars and tests stay quiet.
pub trait Progress: Sync {
    fn stage(&self, name: &str, total: u64);
    fn tick(&self);
    fn finish_stage(&self);
}

/// No progress output.
#[derive(Debug, Default)]
pub struct Quiet;

impl Progress for Quiet {
    fn stage(&self, _: &str, _: u64) {}
    fn tick(&self) {}
    fn finish_stage(&self) {}
}

/// One query's outcome under one descriptor / classifier in one run.
#[derive(Debug, Clone)]
pub struct QueryOutcome {
    /// Index into [`EvalOutput::frames`].
    pub frame: usize,
    pub truth: u32,
    pub predicted: u32,
    /// Best gallery frames (k-NN only), at most `max(PRECISION_AT)`.
    pub top: Vec<Match>,
}

/// Results of one descriptor x classifier cell over all runs.
#[derive(Debug, Clone)]
pub struct CellResult {
    pub descriptor: String,
    pub classifier: Classifier,
    /// Accuracy of each run.
    pub accuracy: Vec<f64>,
    /// Precision at each N of [`PRECISION_AT`], mean over runs (k-NN only).
    pub precision_at: Option<[f64; 3]>,
    /// Summed over runs.
    pub confusion: Confusion,
    /// Outcomes of the first run (for plots).
    pub first_run: Vec<QueryOutcome>,
    /// Seconds per query spent classifying (mean over runs).
    pub classify_seconds_per_query: f64,
}

/// The sequence protocol's outcome for one descriptor.
#[derive(Debug, Clone)]
pub struct SequenceResult {
    pub descriptor: String,
    /// With the given decision options.
    pub fixed: sequence::SequenceCounts,
    /// With options calibrated by nested leave-one-clip-out.
    pub calibrated: sequence::SequenceCounts,
    /// How often each calibrated setting was chosen.
    pub chosen: BTreeMap<String, usize>,
    /// The setting calibrated on every clip at once (first run), with its
    /// counts: where the daemon's defaults come from. Not a held-out number.
    pub on_all: Option<(DecisionOptions, sequence::SequenceCounts)>,
}

/// Everything an evaluation measured.
#[derive(Debug)]
pub struct EvalOutput {
    pub label: String,
    pub protocol: String,
    pub folds: usize,
    pub gallery: usize,
    pub queries: usize,
    pub classes: Vec<String>,
    pub frames: Vec<LabelledFrame>,
    pub cells: Vec<CellResult>,
    /// Sequence protocol results, per descriptor.
    pub sequences: Vec<SequenceResult>,
    pub target_precision: f64,
    pub timing: Timing,
    pub runs: usize,
    pub k: usize,
}

/// Mean seconds per frame of each stage, and per-run training costs.
#[derive(Debug, Clone, Default)]
pub struct Timing {
    pub decode: f64,
    pub dsift: f64,
    /// Per descriptor name.
    pub encode: BTreeMap<String, f64>,
    /// k-NN per descriptor: correlation with every gallery frame, ranking and vote.
    pub knn_match: BTreeMap<String, f64>,
    pub codebook_training_seconds: f64,
    pub total_seconds: f64,
}

/// Labels as class indices, names in natural order (`floor3` before
/// `floor10`, so a floor's places stay together in tables and plots).
fn class_index(frames: &[LabelledFrame], label: &str) -> (Vec<String>, Vec<u32>) {
    fn label_of<'a>(f: &'a LabelledFrame, label: &str) -> &'a str {
        f.get(label).unwrap_or("")
    }
    let mut names: Vec<&str> = frames.iter().map(|f| label_of(f, label)).collect();
    names.sort_by(|a, b| crate::dataset::natural_cmp(a, b));
    names.dedup();
    let index: std::collections::HashMap<&str, u32> = names
        .iter()
        .enumerate()
        .map(|(i, &n)| (n, i as u32))
        .collect();
    let ids = frames.iter().map(|f| index[label_of(f, label)]).collect();
    (names.into_iter().map(str::to_owned).collect(), ids)
}

/// The column whose values are places: `place` if the CSV has it.
fn place_column<'a>(d: &Dataset, label: &'a str) -> &'a str {
    if d.columns.iter().any(|c| c == "place") {
        "place"
    } else {
        label
    }
}

/// Load the frames and plan the folds of `data`.
pub fn plan(data: &EvalData, label: &str) -> Result<(Dataset, Plan, String), EvalError> {
    let (dataset, plan, name) = match data {
        EvalData::Protocol { csvs, protocol } => {
            let d = Dataset::load_all(csvs)?;
            d.require_column(label)?;
            let plan = match protocol {
                Protocol::SourceSplit | Protocol::SequenceSource => {
                    d.require_column(crate::dataset::SPLIT_COLUMN)?;
                    protocol::source_split(&d)?
                }
                Protocol::CrossClip | Protocol::Sequence => {
                    protocol::cross_clip(&d, place_column(&d, label), *protocol)?
                }
                Protocol::SequenceAll => {
                    d.require_column(crate::dataset::SPLIT_COLUMN)?;
                    protocol::merge(
                        protocol::source_split(&d)?,
                        protocol::cross_clip(&d, place_column(&d, label), *protocol)?,
                    )
                }
            };
            (d, plan, protocol.name().to_owned())
        }
        EvalData::Explicit { gallery, queries } => {
            let g = Dataset::load_all(gallery)?;
            let q = Dataset::load_all(queries)?;
            g.require_column(label)?;
            q.require_column(label)?;
            let plan = protocol::explicit(g.frames.len(), q.frames.len())?;
            let mut frames = g.frames;
            frames.extend(q.frames);
            (
                Dataset {
                    frames,
                    columns: g.columns,
                },
                plan,
                "explicit".to_owned(),
            )
        }
    };
    protocol::check_classes(&plan, &dataset.frames, label)?;
    Ok((dataset, plan, name))
}

/// Run the frame-classification evaluation (Table 1).
pub fn run(spec: &EvalSpec, progress: &dyn Progress) -> Result<EvalOutput, EvalError> {
    let is_sequence = matches!(
        spec.data,
        EvalData::Protocol {
            protocol: Protocol::Sequence | Protocol::SequenceSource | Protocol::SequenceAll,
            ..
        }
    );
    let started = Instant::now();
    let (dataset, plan, protocol_name) = plan(&spec.data, &spec.label)?;
    let (classes, truth) = class_index(&dataset.frames, &spec.label);
    // Sequences are always about places: the decision's fallback levels
    // (floor, kind of area) come from `floor__area` place labels.
    let (places, place_of) = if is_sequence {
        if !dataset.columns.iter().any(|c| c == "place") {
            return Err(EvalError::NoPlaceColumn);
        }
        class_index(&dataset.frames, "place")
    } else {
        (Vec::new(), Vec::new())
    };
    let hierarchy = Hierarchy::from_labels(&places);
    let paths: Vec<PathBuf> = dataset.frames.iter().map(|f| f.path.clone()).collect();

    progress.stage("dense SIFT", paths.len() as u64);
    // One feature set per distinct list of bin sizes the descriptors need.
    let mut scale_sets: Vec<Vec<u32>> = Vec::new();
    for d in &spec.descriptors {
        let bins = d.spec.bins(spec.dsift.bin_size());
        if !scale_sets.contains(&bins) {
            scale_sets.push(bins);
        }
    }
    let (features, times) = extract_all(
        &paths,
        spec.processing_width,
        spec.dsift.step(),
        &scale_sets,
        &|| progress.tick(),
    )?;
    progress.finish_stage();

    let mut timing = Timing {
        decode: mean(times.iter().map(|t: &StageTimes| t.decode)),
        dsift: mean(times.iter().map(|t| t.dsift)),
        ..Timing::default()
    };
    let views: Vec<Vec<LocalFeatures<'_>>> = features
        .iter()
        .map(|set| set.iter().map(FrameFeatures::view).collect())
        .collect();
    let training_of = |set: usize| -> Vec<LocalFeatures<'_>> {
        plan.training.iter().map(|&i| views[set][i]).collect()
    };

    let mut cells: Vec<CellResult> = Vec::new();
    let mut sequences: Vec<SequenceResult> = Vec::new();
    let runs = spec.runs.max(1);
    for run in 0..runs {
        let seed = spec.seed.wrapping_add(run as u64);
        // Descriptors that prepare features alike share one codebook per run.
        let mut codebooks: Vec<((bool, bool, u32, usize), Codebook)> = Vec::new();
        for choice in &spec.descriptors {
            let set = scale_sets
                .iter()
                .position(|b| *b == choice.spec.bins(spec.dsift.bin_size()))
                .unwrap_or(0);
            let training = training_of(set);
            let views = &views[set];
            let key = choice.spec.codebook_key();
            let codebook = match codebooks.iter().find(|(k, _)| *k == key) {
                Some((_, cb)) => cb.clone(),
                None => {
                    progress.stage(
                        &format!("run {}/{runs}: codebook K={}", run + 1, choice.spec.k),
                        1,
                    );
                    let t = Instant::now();
                    let kmeans = KmeansOptions {
                        seed,
                        ..spec.codebook.clone()
                    };
                    let (cb, _) =
                        train_codebook(&training, &choice.spec, &kmeans, spec.codebook_sample)?;
                    timing.codebook_training_seconds += t.elapsed().as_secs_f64();
                    progress.finish_stage();
                    codebooks.push((key, cb.clone()));
                    cb
                }
            };
            let encoder = build_encoder(&choice.spec, &codebook, &training, seed)?;
            progress.stage(
                &format!("run {}/{runs}: {}", run + 1, choice.name),
                views.len() as u64,
            );
            let (descriptors, seconds) = encode_all(&encoder, views, progress);
            progress.finish_stage();
            *timing.encode.entry(choice.name.clone()).or_default() += seconds / runs as f64;
            if is_sequence {
                progress.stage(
                    &format!("run {}/{runs}: {} sequences", run + 1, choice.name),
                    1,
                );
                let usable: Vec<bool> = times.iter().map(|t| t.usable).collect();
                let clips = sequence::clip_scores(
                    &plan,
                    &dataset.frames,
                    &place_of,
                    places.len(),
                    &descriptors,
                    encoder.len(),
                    &usable,
                );
                if let Some(dir) = &spec.dump_scores {
                    sequence::dump(dir, &choice.name, run, &places, &clips)?;
                }
                let fixed = sequence::replay_all(&clips, &spec.decision, &hierarchy);
                let sequence::Calibration {
                    nested: calibrated,
                    chosen,
                    on_all,
                } = sequence::calibrate(&clips, &spec.decision, &hierarchy, spec.target_precision);
                // The all-clip setting is reported for the first run only.
                let on_all = on_all.filter(|_| run == 0);
                progress.finish_stage();
                match sequences
                    .iter_mut()
                    .find(|s: &&mut SequenceResult| s.descriptor == choice.name)
                {
                    Some(s) => {
                        s.fixed.merge(&fixed);
                        s.calibrated.merge(&calibrated);
                        for (k, v) in chosen {
                            *s.chosen.entry(k).or_default() += v;
                        }
                    }
                    None => sequences.push(SequenceResult {
                        descriptor: choice.name.clone(),
                        fixed,
                        calibrated,
                        chosen,
                        on_all,
                    }),
                }
                continue;
            }
            let keypoints: Vec<KeypointSet> = match choice.spec.verify {
                Some(_) => views
                    .par_iter()
                    .map(|v| select(*v, DEFAULT_MAX_KEYPOINTS))
                    .collect(),
                None => Vec::new(),
            };
            for &classifier in &spec.classifiers {
                let t = Instant::now();
                let outcomes = classify(
                    classifier,
                    &descriptors,
                    encoder.len(),
                    &truth,
                    classes.len(),
                    &plan,
                    spec,
                    seed,
                    choice.spec.verify.map(|n| (n, keypoints.as_slice())),
                );
                let per_query = t.elapsed().as_secs_f64() / outcomes.len().max(1) as f64;
                if classifier == Classifier::Knn {
                    *timing.knn_match.entry(choice.name.clone()).or_default() +=
                        per_query / runs as f64;
                }
                record(
                    &mut cells,
                    choice,
                    classifier,
                    outcomes,
                    classes.len(),
                    per_query,
                    runs,
                );
            }
        }
    }
    timing.codebook_training_seconds /= spec.runs.max(1) as f64;
    timing.total_seconds = started.elapsed().as_secs_f64();
    let queries = plan.folds.iter().map(|f| f.queries.len()).sum();
    let gallery = plan
        .folds
        .iter()
        .map(|f| f.gallery.len())
        .max()
        .unwrap_or(0);
    Ok(EvalOutput {
        label: spec.label.clone(),
        protocol: protocol_name,
        folds: plan.folds.len(),
        gallery,
        queries,
        classes,
        frames: dataset.frames,
        cells,
        sequences,
        target_precision: spec.target_precision,
        timing,
        runs: spec.runs.max(1),
        k: spec.k,
    })
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// Re-rank the `n` best matches of query `q` by geometric verification:
/// most inliers first, correlation breaking ties.
fn rerank(ranked: &mut [Match], n: usize, q: usize, gallery: &[usize], sets: &[KeypointSet]) {
    let n = n.min(ranked.len());
    let mut ws = VerifyWorkspace::default();
    let spec = VerifySpec::default();
    let mut scored: Vec<(usize, Match)> = ranked[..n]
        .iter()
        .map(|m| {
            let g = gallery[m.index];
            (
                inliers(&sets[q], &sets[g], &spec, (q * 7919 + g) as u64, &mut ws),
                *m,
            )
        })
        .collect();
    scored.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.score.total_cmp(&a.1.score)));
    for (slot, (_, m)) in ranked[..n].iter_mut().zip(scored) {
        *slot = m;
    }
}

/// Encode every frame (parallel); returns the row-major descriptors and the
/// mean seconds per frame one core spent.
fn encode_all(
    encoder: &Encoder,
    views: &[LocalFeatures<'_>],
    progress: &dyn Progress,
) -> (Vec<f32>, f64) {
    let dim = encoder.len();
    let rows: Vec<(Vec<f32>, f64)> = views
        .par_iter()
        .map_init(EncodeWorkspace::default, |ws, v| {
            let t = Instant::now();
            let mut out = Vec::with_capacity(dim);
            encoder.encode(*v, ws, &mut out);
            progress.tick();
            (out, t.elapsed().as_secs_f64())
        })
        .collect();
    let seconds = mean(rows.iter().map(|r| r.1));
    (rows.into_iter().flat_map(|r| r.0).collect(), seconds)
}

#[allow(clippy::too_many_arguments)]
fn classify(
    classifier: Classifier,
    descriptors: &[f32],
    dim: usize,
    truth: &[u32],
    n_classes: usize,
    plan: &Plan,
    spec: &EvalSpec,
    seed: u64,
    verify: Option<(usize, &[KeypointSet])>,
) -> Vec<QueryOutcome> {
    let row = |i: usize| &descriptors[i * dim..(i + 1) * dim];
    let top_n = PRECISION_AT[PRECISION_AT.len() - 1];
    let mut outcomes = Vec::new();
    for fold in &plan.folds {
        match classifier {
            Classifier::Knn => {
                let mut gallery = Gallery::new(dim);
                for &i in &fold.gallery {
                    gallery.push(row(i), truth[i]);
                }
                let fold_out: Vec<QueryOutcome> = fold
                    .queries
                    .par_iter()
                    .map_init(
                        || (Vec::new(), Vec::new()),
                        |(scratch, scores), &q| {
                            gallery.correlations(row(q), scratch, scores);
                            let mut ranked = rank_scores(scores, gallery.classes());
                            if let Some((n, sets)) = verify {
                                rerank(&mut ranked, n, q, &fold.gallery, sets);
                            }
                            let vote = knn_vote(&ranked, spec.k);
                            let predicted = vote.map_or(u32::MAX, |v| v.class);
                            QueryOutcome {
                                frame: q,
                                truth: truth[q],
                                predicted,
                                top: ranked
                                    .iter()
                                    .take(top_n)
                                    .map(|m| Match {
                                        index: fold.gallery[m.index],
                                        ..*m
                                    })
                                    .collect(),
                            }
                        },
                    )
                    .collect();
                outcomes.extend(fold_out);
            }
            Classifier::Svm => {
                let x: Vec<f32> = fold
                    .gallery
                    .iter()
                    .flat_map(|&i| row(i).iter().copied())
                    .collect();
                let y: Vec<u32> = fold.gallery.iter().map(|&i| truth[i]).collect();
                let svm = LinearSvm::train(&x, dim, &y, n_classes, &SvmSpec { seed, ..spec.svm });
                outcomes.extend(fold.queries.iter().map(|&q| QueryOutcome {
                    frame: q,
                    truth: truth[q],
                    predicted: svm.predict(row(q)),
                    top: Vec::new(),
                }));
            }
        }
    }
    outcomes
}

fn record(
    cells: &mut Vec<CellResult>,
    choice: &DescriptorChoice,
    classifier: Classifier,
    outcomes: Vec<QueryOutcome>,
    n_classes: usize,
    per_query: f64,
    runs: usize,
) {
    let mut confusion = Confusion::new(n_classes);
    for o in &outcomes {
        if (o.predicted as usize) < n_classes {
            confusion.add(o.truth, o.predicted);
        }
    }
    // A query the classifier could not place counts as wrong.
    let accuracy = f64::from(confusion.correct()) / outcomes.len().max(1) as f64;
    let precision = (classifier == Classifier::Knn).then(|| {
        let mut p = [0.0; 3];
        for (slot, &n) in p.iter_mut().zip(&PRECISION_AT) {
            *slot = mean(outcomes.iter().map(|o| precision_at(&o.top, o.truth, n))) / runs as f64;
        }
        p
    });
    match cells
        .iter_mut()
        .find(|c| c.descriptor == choice.name && c.classifier == classifier)
    {
        Some(cell) => {
            cell.accuracy.push(accuracy);
            cell.confusion.merge(&confusion);
            if let (Some(a), Some(b)) = (cell.precision_at.as_mut(), precision) {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
            }
            cell.classify_seconds_per_query += per_query / runs as f64;
        }
        None => cells.push(CellResult {
            descriptor: choice.name.clone(),
            classifier,
            accuracy: vec![accuracy],
            precision_at: precision,
            confusion,
            first_run: outcomes,
            classify_seconds_per_query: per_query / runs as f64,
        }),
    }
}

impl CellResult {
    pub fn accuracy_mean_std(&self) -> (f64, f64) {
        mean_std(&self.accuracy)
    }
}
