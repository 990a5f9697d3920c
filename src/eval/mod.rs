//! Evaluation protocols, metrics, tables and plots: the paper's Table 1
//! (descriptor x classifier), precision at N (Eq. 8), per-class accuracy,
//! confusion matrices (Fig. 5) and retrieval sheets (Fig. 3) on labelled
//! frames.
//!
//! The run: load the labels, plan the folds ([`protocol`]), compute every
//! frame's dense SIFT once on all cores
//! ([`crate::recognizer::describe::extract_all`], with the quality gate the
//! daemon uses), then for each run (a
//! codebook seed) train the codebook on frames no fold queries, encode every
//! frame with each descriptor, and classify each fold's queries by k-NN on
//! Pearson correlation and by a linear SVM.

pub mod ceiling;
pub mod confusers;
pub mod metrics;
pub mod npy;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod select;
pub mod sequence;
pub mod site;
pub mod walks;
pub mod window;

use std::borrow::Cow;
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
use crate::recognizer::describe::{ExtractError, FrameFeatures, StageTimes, extract_all};
use crate::recognizer::filter::DecisionOptions;
use crate::recognizer::matcher::{Gallery, Match, QueryScratch, knn_vote, rank_scores};
use crate::recognizer::quality::QualitySpec;
use crate::recognizer::svm::{LinearSvm, SvmSpec};
use confusers::{Confusers, Enrolled};
use metrics::{Confusion, mean_std, precision_at};
use protocol::{Plan, Protocol, ProtocolError, WalkKind};
use window::TemporalWindow;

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
    /// The quality gate frames pass (`[capture.quality]`): unusable frames
    /// bring no evidence in the sequence protocols.
    pub quality: QualitySpec,
    pub codebook: KmeansOptions,
    pub codebook_sample: usize,
    pub svm: SvmSpec,
    /// Decision options for the sequence protocol (and the calibration's base).
    pub decision: DecisionOptions,
    /// Precision the sequence calibration must reach.
    pub target_precision: f64,
    /// How the decision's calibration picks among the settings that reach
    /// it, and how the floor level's with a barometer does ([`mod@select`]).
    pub selection: select::Rule,
    pub floor_selection: select::Rule,
    /// Sequence protocols with routes and second visits: also replay walks
    /// of three floors with a simulated barometer ([`walks`]).
    pub pressure_sim: bool,
    /// Sequence protocol: write each clip's per-frame place scores (JSON)
    /// into this folder, for offline analysis of the decision.
    pub dump_scores: Option<PathBuf>,
    /// An experiment: descriptors averaged over the seconds before each
    /// frame (`--window-seconds`), which the daemon does not do.
    pub window: Option<TemporalWindow>,
    /// An experiment: the gallery's words that look alike on other floors
    /// suppressed (`--suppress-confusing`), which the daemon does not do.
    pub confusers: Option<Confusers>,
    /// `--scores` of several dumps calibrated as one pool of clips.
    pub pool_scores: bool,
    /// Sequence protocols: replay each walk from every this many seconds
    /// into it instead of from its start ([`sequence::started_into`]).
    pub start_into: Option<f64>,
    /// With `--buildings`: the walks matched as a site of these buildings
    /// would match them ([`sequence::searched_by_building`]).
    pub buildings: Option<crate::recognizer::buildings::Buildings>,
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
    #[error(
        "--start-into {seconds}: no walk lasts longer than {seconds} s, so none is left to replay"
    )]
    NoWalkThatLong { seconds: f64 },
    #[error("{path}: not a score file of --dump-scores: {problem}")]
    BadScores { path: PathBuf, problem: String },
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

/// The sequence protocols' outcome for one descriptor, one row per kind
/// of walk.
#[derive(Debug, Clone)]
pub struct SequenceResult {
    pub descriptor: String,
    /// With the given decision options.
    pub fixed: sequence::Rows,
    /// With options calibrated by nested leave-one-clip-out (held out).
    pub calibrated: sequence::Rows,
    /// How often each calibrated setting was chosen.
    pub chosen: BTreeMap<String, usize>,
    /// The setting calibrated on every clip at once (first run), with its
    /// rows: where the daemon's defaults come from. Not a held-out number.
    pub on_all: Option<(DecisionOptions, sequence::Rows)>,
    /// Walks of three floors (with `pressure_sim`), per way of replaying,
    /// with the given decision options.
    pub walks: walks::WalkRows,
    /// The same walks with the barometer, the floor level's settings
    /// calibrated leave-one-walk-out (held out).
    pub walks_calibrated: walks::WalkCalibration,
    /// How each calibration chose (the decision's, the floor level's).
    pub selection: (select::Rule, select::Rule),
    /// Per run (dump, codebook): each row's ceiling at each level, what a
    /// clairvoyant decision could say from these scores.
    pub ceilings: Vec<Vec<ceiling::LevelCeiling>>,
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
                Protocol::SequenceAll | Protocol::SequenceOpen => {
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

/// Run the evaluation the spec's protocol asks for: Table 1 on single
/// frames, or the sequence protocols' walks through the decision filter.
pub fn run(spec: &EvalSpec, progress: &dyn Progress) -> Result<EvalOutput, EvalError> {
    match &spec.data {
        EvalData::Protocol { csvs, protocol } if protocol.is_sequence() => {
            run_sequences(spec, csvs, *protocol, progress)
        }
        _ => run_table(spec, progress),
    }
}

/// Every frame's dense SIFT, once per distinct list of bin sizes the
/// descriptors need.
struct Extracted {
    scale_sets: Vec<Vec<u32>>,
    features: Vec<Vec<FrameFeatures>>,
    times: Vec<StageTimes>,
}

impl Extracted {
    fn new(
        spec: &EvalSpec,
        frames: &[LabelledFrame],
        progress: &dyn Progress,
    ) -> Result<Extracted, EvalError> {
        let paths: Vec<PathBuf> = frames.iter().map(|f| f.path.clone()).collect();
        progress.stage("dense SIFT", paths.len() as u64);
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
            &spec.quality,
            &|| progress.tick(),
        )?;
        progress.finish_stage();
        Ok(Extracted {
            scale_sets,
            features,
            times,
        })
    }

    fn timing(&self) -> Timing {
        Timing {
            decode: mean(self.times.iter().map(|t| t.decode)),
            dsift: mean(self.times.iter().map(|t| t.dsift)),
            ..Timing::default()
        }
    }

    fn views(&self) -> Vec<Vec<LocalFeatures<'_>>> {
        self.features
            .iter()
            .map(|set| set.iter().map(FrameFeatures::view).collect())
            .collect()
    }

    /// Which feature set `choice` reads.
    fn set_of(&self, spec: &EvalSpec, choice: &DescriptorChoice) -> usize {
        self.scale_sets
            .iter()
            .position(|b| *b == choice.spec.bins(spec.dsift.bin_size()))
            .unwrap_or(0)
    }
}

/// Train `choice`'s codebook on `training` (or reuse `codebook`) and its
/// learned parts, then encode every frame of `views`.
#[allow(clippy::too_many_arguments)]
fn train_and_encode(
    spec: &EvalSpec,
    choice: &DescriptorChoice,
    views: &[LocalFeatures<'_>],
    training: &[usize],
    seed: u64,
    codebook: Option<Codebook>,
    label: &str,
    timing: &mut Timing,
    progress: &dyn Progress,
) -> Result<(Encoder, Vec<f32>), EvalError> {
    let training: Vec<LocalFeatures<'_>> = training.iter().map(|&i| views[i]).collect();
    let codebook = match codebook {
        Some(cb) => cb,
        None => {
            progress.stage(&format!("{label}: codebook K={}", choice.spec.k), 1);
            let t = Instant::now();
            let kmeans = KmeansOptions {
                seed,
                ..spec.codebook.clone()
            };
            let (cb, _) =
                train_codebook(&training[..], &choice.spec, &kmeans, spec.codebook_sample)?;
            timing.codebook_training_seconds += t.elapsed().as_secs_f64();
            progress.finish_stage();
            cb
        }
    };
    let encoder = build_encoder(&choice.spec, &codebook, &training[..], seed)?;
    progress.stage(&format!("{label}: {}", choice.name), views.len() as u64);
    let (descriptors, seconds) = encode_all(&encoder, views, progress);
    progress.finish_stage();
    *timing.encode.entry(choice.name.clone()).or_default() += seconds;
    Ok((encoder, descriptors))
}

/// Table 1: single frames classified by k-NN and the SVM.
fn run_table(spec: &EvalSpec, progress: &dyn Progress) -> Result<EvalOutput, EvalError> {
    let started = Instant::now();
    let (dataset, plan, protocol_name) = plan(&spec.data, &spec.label)?;
    let (classes, truth) = class_index(&dataset.frames, &spec.label);
    let extracted = Extracted::new(spec, &dataset.frames, progress)?;
    let mut timing = extracted.timing();
    let views = extracted.views();
    let origins = confusers::Origins::of(&dataset.frames, place_column(&dataset, &spec.label));

    let mut cells: Vec<CellResult> = Vec::new();
    let runs = spec.runs.max(1);
    for run in 0..runs {
        let seed = spec.seed.wrapping_add(run as u64);
        // Descriptors that prepare features alike share one codebook per run.
        let mut codebooks: Vec<((bool, bool, u32, usize), Codebook)> = Vec::new();
        for choice in &spec.descriptors {
            let views = &views[extracted.set_of(spec, choice)];
            let key = choice.spec.codebook_key();
            let cached = codebooks
                .iter()
                .find(|(k, _)| *k == key)
                .map(|(_, cb)| cb.clone());
            let is_new = cached.is_none();
            let (encoder, descriptors) = train_and_encode(
                spec,
                choice,
                views,
                &plan.training,
                seed,
                cached,
                &format!("run {}/{runs}", run + 1),
                &mut timing,
                progress,
            )?;
            if is_new {
                codebooks.push((key, encoder.codebook().clone()));
            }
            let dim = encoder.len();
            let enrolled = enrolled_rows(
                spec,
                &encoder,
                (views, &descriptors),
                &origins,
                &plan.training,
            );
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
                    dim,
                    &truth,
                    classes.len(),
                    &plan,
                    spec,
                    seed,
                    choice.spec.verify.map(|n| (n, keypoints.as_slice())),
                    spec.window.as_ref().map(|w| (w, dataset.frames.as_slice())),
                    enrolled.as_ref(),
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
    timing.encode.values_mut().for_each(|v| *v /= runs as f64);
    timing.codebook_training_seconds /= runs as f64;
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
        sequences: Vec::new(),
        target_precision: spec.target_precision,
        timing,
        runs,
        k: spec.k,
    })
}

/// The sequence protocols' plans, each with its own training set: enrolled
/// routes and second visits share one (as Table 1's cross-clip does), each
/// open-set split trains without the floors it leaves out.
fn sequence_plans(d: &Dataset, protocol: Protocol) -> Result<Vec<Plan>, EvalError> {
    let routes = || -> Result<Plan, EvalError> {
        d.require_column(crate::dataset::SPLIT_COLUMN)?;
        Ok(protocol::source_split(d)?)
    };
    let second = || protocol::cross_clip(d, "place", protocol);
    Ok(match protocol {
        Protocol::SequenceSource => vec![routes()?],
        Protocol::Sequence => vec![second()?],
        Protocol::SequenceOpen => protocol::open_set(d, "place")?,
        _ => {
            let mut plans = vec![protocol::merge(routes()?, second()?)];
            plans.extend(protocol::open_set(d, "place")?);
            plans
        }
    })
}

/// The sequence protocols: every held-out walk replayed through the
/// daemon's decision filter, reported per kind of walk.
fn run_sequences(
    spec: &EvalSpec,
    csvs: &[PathBuf],
    protocol: Protocol,
    progress: &dyn Progress,
) -> Result<EvalOutput, EvalError> {
    let started = Instant::now();
    let dataset = Dataset::load_all(csvs)?;
    // Sequences are always about places: the decision's fallback levels
    // (floor, kind of area) come from `floor__area` place labels.
    if !dataset.columns.iter().any(|c| c == "place") {
        return Err(EvalError::NoPlaceColumn);
    }
    let plans = sequence_plans(&dataset, protocol)?;
    for p in plans
        .iter()
        .filter(|p| p.folds.iter().all(|f| f.kind != WalkKind::OpenSet))
    {
        protocol::check_classes(p, &dataset.frames, "place")?;
    }
    let (places, place_of) = class_index(&dataset.frames, "place");
    let extracted = Extracted::new(spec, &dataset.frames, progress)?;
    let mut timing = extracted.timing();
    let views = extracted.views();
    let usable: Vec<bool> = extracted.times.iter().map(|t| t.usable).collect();
    let origins = confusers::Origins::of(&dataset.frames, "place");
    let runs = spec.runs.max(1);
    let mut sequences: Vec<SequenceResult> = Vec::new();
    for run in 0..runs {
        let seed = spec.seed.wrapping_add(run as u64);
        for choice in &spec.descriptors {
            let views = &views[extracted.set_of(spec, choice)];
            let mut clips = Vec::new();
            for (k, plan) in plans.iter().enumerate() {
                let (encoder, descriptors) = train_and_encode(
                    spec,
                    choice,
                    views,
                    &plan.training,
                    seed,
                    None,
                    &format!("run {}/{runs}, site {}/{}", run + 1, k + 1, plans.len()),
                    &mut timing,
                    progress,
                )?;
                let dim = encoder.len();
                let enrolled = enrolled_rows(
                    spec,
                    &encoder,
                    (views, &descriptors),
                    &origins,
                    &plan.training,
                );
                clips.extend(sequence::clip_scores(
                    plan,
                    &dataset.frames,
                    &places,
                    &place_of,
                    &descriptors,
                    dim,
                    &usable,
                    spec.window.as_ref(),
                    enrolled.as_ref(),
                ));
            }
            if let Some(dir) = &spec.dump_scores {
                sequence::dump(dir, &choice.name, run, &clips)?;
            }
            progress.stage(&format!("run {}/{runs}: {} walks", run + 1, choice.name), 1);
            let result = sequence_result(&choice.name, &[&walks(spec, clips)?], spec, run == 0);
            progress.finish_stage();
            merge_sequence(&mut sequences, result);
        }
    }
    // Each descriptor was trained and encoded once per run and site.
    let per_descriptor = (runs * plans.len()).max(1) as f64;
    timing
        .encode
        .values_mut()
        .for_each(|v| *v /= per_descriptor);
    timing.codebook_training_seconds /= per_descriptor * spec.descriptors.len().max(1) as f64;
    timing.total_seconds = started.elapsed().as_secs_f64();
    Ok(sequence_output(
        spec,
        protocol.name(),
        dataset.frames,
        sequences,
        timing,
    ))
}

/// Replay walks from score files written by `--dump-scores`, without
/// recomputing any descriptor: the decision alone, in seconds.
pub fn run_from_scores(spec: &EvalSpec, paths: &[PathBuf]) -> Result<EvalOutput, EvalError> {
    let started = Instant::now();
    let mut sequences: Vec<SequenceResult> = Vec::new();
    if spec.pool_scores {
        // One pool per descriptor; the same clip of every dump shares a
        // name, so the nested calibration holds them out together.
        let mut pools: Vec<(String, Vec<Vec<sequence::ClipScores>>)> = Vec::new();
        for path in paths {
            let (descriptor, clips) = sequence::load_dump(path)?;
            let clips = walks(spec, clips)?;
            match pools.iter_mut().find(|(d, _)| *d == descriptor) {
                Some((_, pool)) => pool.push(clips),
                None => pools.push((descriptor, vec![clips])),
            }
        }
        for (descriptor, pool) in pools {
            let runs: Vec<&[sequence::ClipScores]> = pool.iter().map(Vec::as_slice).collect();
            sequences.push(sequence_result(&descriptor, &runs, spec, true));
        }
    } else {
        for path in paths {
            let (descriptor, clips) = sequence::load_dump(path)?;
            merge_sequence(
                &mut sequences,
                sequence_result(&descriptor, &[&walks(spec, clips)?], spec, true),
            );
        }
    }
    let timing = Timing {
        total_seconds: started.elapsed().as_secs_f64(),
        ..Timing::default()
    };
    let mut out = sequence_output(spec, "scores", Vec::new(), sequences, timing);
    // One run per dump (of one codebook each), pooled or not.
    out.runs = paths.len().max(1);
    Ok(out)
}

/// The walks to replay: the clips from their starts, or, with
/// `--start-into`, the walks begun into them ([`sequence::started_into`]);
/// with `--buildings`, matched one building at a time.
fn walks(
    spec: &EvalSpec,
    clips: Vec<sequence::ClipScores>,
) -> Result<Vec<sequence::ClipScores>, EvalError> {
    let walks = match spec.start_into {
        None => clips,
        Some(seconds) => {
            let walks = sequence::started_into(&clips, seconds);
            if walks.is_empty() {
                return Err(EvalError::NoWalkThatLong { seconds });
            }
            walks
        }
    };
    Ok(match &spec.buildings {
        Some(b) => {
            let (walks, share) = sequence::searched_by_building(&walks, b, &spec.decision);
            tracing::info!(
                "--buildings: {} of {} usable frames matched against one building alone",
                share.one_building,
                share.usable
            );
            walks
        }
        None => walks,
    })
}

/// The rows of `runs` (one dump's or run's clips each), calibrated on all of
/// them at once (one run, or `--pool-scores`).
fn sequence_result(
    descriptor: &str,
    runs: &[&[sequence::ClipScores]],
    spec: &EvalSpec,
    keep_on_all: bool,
) -> SequenceResult {
    // One run is read in place; a pool is copied into one list once.
    let clips: Cow<'_, [sequence::ClipScores]> = match runs {
        [one] => Cow::Borrowed(one),
        _ => Cow::Owned(runs.iter().flat_map(|r| r.iter().cloned()).collect()),
    };
    let fixed = sequence::replay_all(&clips, &spec.decision);
    let sequence::Calibration {
        nested,
        chosen,
        on_all,
    } = sequence::calibrate(
        &clips,
        &spec.decision,
        spec.target_precision,
        spec.selection,
    );
    let (walks, walks_calibrated) = if spec.pressure_sim {
        let mut rows = walks::WalkRows::default();
        for run in runs {
            for (way, r) in walks::replay_all(run, &spec.decision, spec.seed) {
                rows.entry(way).or_default().merge(&r);
            }
        }
        (
            rows,
            walks::calibrate_pooled(
                runs,
                &spec.decision,
                spec.target_precision,
                spec.floor_selection,
                spec.seed,
            ),
        )
    } else {
        Default::default()
    };
    SequenceResult {
        descriptor: descriptor.to_owned(),
        fixed,
        calibrated: nested,
        chosen,
        // The all-clip setting is reported for the first run only.
        on_all: on_all.filter(|_| keep_on_all),
        walks,
        walks_calibrated,
        selection: (spec.selection, spec.floor_selection),
        ceilings: runs
            .iter()
            .map(|run| ceiling::ceilings(run, spec.target_precision))
            .collect(),
    }
}

fn merge_sequence(sequences: &mut Vec<SequenceResult>, r: SequenceResult) {
    match sequences.iter_mut().find(|s| s.descriptor == r.descriptor) {
        Some(s) => {
            s.fixed.merge(&r.fixed);
            s.calibrated.merge(&r.calibrated);
            for (k, v) in r.chosen {
                *s.chosen.entry(k).or_default() += v;
            }
            for (way, rows) in r.walks {
                s.walks.entry(way).or_default().merge(&rows);
            }
            s.walks_calibrated.nested.merge(&r.walks_calibrated.nested);
            s.walks_calibrated
                .of_dump
                .extend(r.walks_calibrated.of_dump);
            for (k, v) in r.walks_calibrated.chosen {
                *s.walks_calibrated.chosen.entry(k).or_default() += v;
            }
            s.ceilings.extend(r.ceilings);
        }
        None => sequences.push(r),
    }
}

fn sequence_output(
    spec: &EvalSpec,
    protocol: &str,
    frames: Vec<LabelledFrame>,
    sequences: Vec<SequenceResult>,
    timing: Timing,
) -> EvalOutput {
    EvalOutput {
        label: "place".to_owned(),
        protocol: protocol.to_owned(),
        folds: 0,
        gallery: 0,
        queries: 0,
        classes: Vec::new(),
        frames,
        cells: Vec::new(),
        sequences,
        target_precision: spec.target_precision,
        timing,
        runs: spec.runs.max(1),
        k: spec.k,
    }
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

/// With `--suppress-confusing` or `--drop-confusing`: the gallery as the
/// experiment holds it, else `None` (the gallery holds what queries see).
/// Says on stderr how much was suppressed or left out.
fn enrolled_rows(
    spec: &EvalSpec,
    encoder: &Encoder,
    (views, descriptors): (&[LocalFeatures<'_>], &[f32]),
    origins: &confusers::Origins,
    training: &[usize],
) -> Option<Enrolled> {
    let dim = encoder.len();
    match spec.confusers.as_ref()? {
        Confusers::Words(words) => {
            let Some((rows, s)) = words.gallery_rows(encoder, views, origins, training) else {
                eprintln!(
                    "suppress-confusing: {} is not a whitened VLAD of one pyramid level, left as it is",
                    encoder.spec()
                );
                return None;
            };
            eprintln!(
                "suppress-confusing {}: {} of {} words present in frames suppressed ({:.1} %)",
                words.threshold,
                s.suppressed,
                s.present,
                100.0 * s.suppressed as f64 / s.present.max(1) as f64
            );
            Some(Enrolled {
                rows: Some(rows),
                dropped: Vec::new(),
                dim,
            })
        }
        Confusers::Landmarks(landmarks) => {
            let dropped = landmarks.dropped(descriptors, dim, origins, training);
            let n = dropped.iter().filter(|&&d| d).count();
            eprintln!(
                "drop-confusing {}: {n} of {} frames left out of the gallery ({:.1} %)",
                landmarks.threshold,
                dropped.len(),
                100.0 * n as f64 / dropped.len().max(1) as f64
            );
            Some(Enrolled {
                rows: None,
                dropped,
                dim,
            })
        }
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
    window: Option<(&TemporalWindow, &[LabelledFrame])>,
    enrolled: Option<&Enrolled>,
) -> Vec<QueryOutcome> {
    let top_n = PRECISION_AT[PRECISION_AT.len() - 1];
    let mut outcomes = Vec::new();
    for fold in &plan.folds {
        let rows: Cow<'_, [f32]> = match window {
            Some((w, frames)) => Cow::Owned(w.apply(
                frames,
                descriptors,
                dim,
                (&fold.gallery, &fold.queries),
                None,
            )),
            None => Cow::Borrowed(descriptors),
        };
        let row = |i: usize| &rows[i * dim..(i + 1) * dim];
        let enrolled_row = |i: usize| enrolled.map_or(Some(row(i)), |e| e.row(i, row(i)));
        match classifier {
            Classifier::Knn => {
                let mut gallery = Gallery::new(dim);
                for &i in &fold.gallery {
                    if let Some(r) = enrolled_row(i) {
                        gallery.push(r, truth[i]);
                    }
                }
                let fold_out: Vec<QueryOutcome> = fold
                    .queries
                    .par_iter()
                    .map_init(
                        || (QueryScratch::default(), Vec::new()),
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
                    .filter_map(|&i| enrolled_row(i))
                    .flatten()
                    .copied()
                    .collect();
                let y: Vec<u32> = fold
                    .gallery
                    .iter()
                    .filter(|&&i| enrolled_row(i).is_some())
                    .map(|&i| truth[i])
                    .collect();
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
