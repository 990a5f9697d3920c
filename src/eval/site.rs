//! A recorded test walk scored against an enrolled site, as it is (`eval
//! --site S --queries CSV`): nothing is trained, every query frame is
//! described with the site's own model through the daemon's path (quality
//! gate included) and matched against the site's landmarks.
//!
//! Two results, as for the benchmark's protocols:
//! - per frame, the k-NN place (a cell of the usual table, with its
//!   confusion; a frame the gate refuses counts as wrong);
//! - per walk (a `clip` of the CSV, in `frame` order), what the daemon's
//!   decision would say, one row per kind of walk: an enrolled route when
//!   the walk's frames are themselves landmarks of the site (the same CSV
//!   row), an unenrolled floor when the site has no place on its floor, a
//!   second visit otherwise.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

use super::protocol::WalkKind;
use super::sequence::{ClipScores, FRAME_INTERVAL, clips_in_order, truth_in};
use super::{
    CellResult, Classifier, EvalError, EvalOutput, EvalSpec, Progress, QueryOutcome, Timing,
    sequence_result, walks,
};
use crate::dataset::{Dataset, LabelledFrame};
use crate::eval::metrics::Confusion;
use crate::recognizer::describe::{Describer, load_frame};
use crate::recognizer::filter::Hierarchy;
use crate::recognizer::landmarks::{Level, Site};
use crate::recognizer::matcher::{QueryScratch, class_scores, knn_vote, rank_scores};

/// Score `queries` against `site` (see the module doc).
pub fn run_on_site(
    spec: &EvalSpec,
    site: &Site,
    queries: &Dataset,
    progress: &dyn Progress,
) -> Result<EvalOutput, EvalError> {
    let started = Instant::now();
    queries.require_column("place")?;
    let model = &site.model;
    let scales = model.scales();
    progress.stage("describing the walk", queries.frames.len() as u64);
    // Per frame: its descriptor (None: the gate refused it) and seconds.
    type Described = (Option<Vec<f32>>, f64);
    let described: Vec<Result<Described, EvalError>> = queries
        .frames
        .par_iter()
        .map_init(
            || Describer::new(spec.quality),
            |describer, row| {
                let t = Instant::now();
                let gray = load_frame(&row.path, model.processing_width, &scales)?;
                let mut d = Vec::new();
                let usable = describer
                    .describe_usable(model, &scales, &gray, &mut d)
                    .is_ok();
                progress.tick();
                Ok((usable.then_some(d), t.elapsed().as_secs_f64()))
            },
        )
        .collect();
    progress.finish_stage();
    let described = described.into_iter().collect::<Result<Vec<_>, _>>()?;

    // The site's places first (their indices are the landmarks'), then
    // the walk's places the site lacks: true classes no frame can be
    // given.
    let mut classes: Vec<String> = site.places.iter().map(|p| p.label.clone()).collect();
    let enrolled = classes.len();
    let truth: Vec<u32> = queries
        .frames
        .iter()
        .map(|f| {
            let label = f.get("place").unwrap_or("");
            match classes.iter().position(|c| c == label) {
                Some(i) => i as u32,
                None => {
                    classes.push(label.to_owned());
                    (classes.len() - 1) as u32
                }
            }
        })
        .collect();

    let gallery = site.gallery();
    let labels = &classes[..enrolled];
    let hierarchy = Arc::new(Hierarchy::from_labels(labels));
    let t_match = Instant::now();
    let matched: Vec<(u32, Option<Vec<f32>>)> = described
        .par_iter()
        .map_init(
            || (QueryScratch::default(), Vec::new(), Vec::new()),
            |(scratch, scores, per_place), (d, _)| match d {
                None => (u32::MAX, None),
                Some(d) => {
                    gallery.correlations(d, scratch, scores);
                    let ranked = rank_scores(scores, gallery.classes());
                    let predicted = knn_vote(&ranked, spec.k).map_or(u32::MAX, |v| v.class);
                    class_scores(scores, gallery.classes(), enrolled, per_place);
                    (predicted, Some(per_place.clone()))
                }
            },
        )
        .collect();
    let match_seconds = t_match.elapsed().as_secs_f64() / described.len().max(1) as f64;

    let mut confusion = Confusion::new(classes.len());
    let outcomes: Vec<QueryOutcome> = matched
        .iter()
        .enumerate()
        .map(|(i, (predicted, _))| {
            if (*predicted as usize) < classes.len() {
                confusion.add(truth[i], *predicted);
            }
            QueryOutcome {
                frame: i,
                truth: truth[i],
                predicted: *predicted,
                top: Vec::new(),
            }
        })
        .collect();
    let accuracy = f64::from(confusion.correct()) / outcomes.len().max(1) as f64;
    let name = "site".to_owned();
    let cell = CellResult {
        descriptor: name.clone(),
        classifier: Classifier::Knn,
        accuracy: vec![accuracy],
        precision_at: None,
        confusion,
        first_run: outcomes,
        classify_seconds_per_query: match_seconds,
    };

    let sources = landmark_rows(site);
    let clips: Vec<ClipScores> = clips_in_order(&queries.frames, 0..queries.frames.len())
        .into_iter()
        .map(|(clip, order)| {
            let first = queries.frames[order[0]].frame_index();
            let label = queries.frames[order[0]]
                .get("place")
                .unwrap_or("")
                .to_owned();
            let truth = truth_in(&hierarchy, labels, &label);
            let kind = if order
                .iter()
                .any(|&i| is_landmark(&queries.frames[i], &sources))
            {
                WalkKind::Route
            } else if truth.floor.is_none() {
                WalkKind::OpenSet
            } else {
                WalkKind::SecondVisit
            };
            ClipScores {
                name: clip,
                kind,
                label,
                truth,
                hierarchy: Arc::clone(&hierarchy),
                frames: order
                    .iter()
                    .map(|&i| {
                        let t = (queries.frames[i].frame_index() - first) as f64 * FRAME_INTERVAL;
                        (t, matched[i].1.clone())
                    })
                    .collect(),
            }
        })
        .collect();
    if let Some(dir) = &spec.dump_scores {
        super::sequence::dump(dir, &name, 0, &clips)?;
    }
    // A site of buildings is matched as the daemon would match it, unless
    // --buildings gives other ones.
    let with_site_buildings;
    let spec = if spec.buildings.is_none() && site.buildings.0.len() >= 2 {
        with_site_buildings = EvalSpec {
            buildings: Some(site.buildings.clone()),
            ..spec.clone()
        };
        &with_site_buildings
    } else {
        spec
    };
    let sequences = vec![sequence_result(&name, &[&walks(spec, clips)?], spec, true)];
    let timing = Timing {
        decode: 0.0,
        dsift: 0.0,
        encode: BTreeMap::from([(name.clone(), super::mean(described.iter().map(|d| d.1)))]),
        knn_match: BTreeMap::from([(name, match_seconds)]),
        codebook_training_seconds: 0.0,
        total_seconds: started.elapsed().as_secs_f64(),
    };
    Ok(EvalOutput {
        label: "place".to_owned(),
        protocol: format!("site {}", site.dir.display()),
        folds: 1,
        gallery: site.landmarks.len(),
        queries: queries.frames.len(),
        classes,
        frames: queries.frames.clone(),
        cells: vec![cell],
        sequences,
        target_precision: spec.target_precision,
        timing,
        runs: 1,
        k: spec.k,
    })
}

/// The labels rows the site's landmarks came from (`csv:line`), by the
/// CSV's absolute path (made from the path as given, against the current
/// folder: a CSV enrolled from another folder by a relative path is not
/// recognised, and its walks count as second visits): a walk whose rows are
/// among them was enrolled.
fn landmark_rows(site: &Site) -> BTreeMap<std::path::PathBuf, Vec<u64>> {
    let mut rows: BTreeMap<std::path::PathBuf, Vec<u64>> = BTreeMap::new();
    for l in &site.landmarks {
        if let Some((csv, line)) = l.source.rsplit_once(':')
            && let Ok(line) = line.parse()
        {
            let csv = canonical(Path::new(csv));
            rows.entry(csv).or_default().push(line);
        }
    }
    rows
}

fn is_landmark(frame: &LabelledFrame, rows: &BTreeMap<std::path::PathBuf, Vec<u64>>) -> bool {
    rows.get(&canonical(&frame.source))
        .is_some_and(|lines| lines.contains(&frame.line))
}

fn canonical(path: &Path) -> std::path::PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_owned())
}

/// Per-frame top-1 at the floor level: how often the predicted place is on
/// the true floor (frames the gate refused count as wrong).
pub fn floor_accuracy(out: &EvalOutput) -> Option<f64> {
    let cell = out.cells.first()?;
    let right = cell
        .first_run
        .iter()
        .filter(|o| {
            out.classes.get(o.predicted as usize).is_some_and(|p| {
                Level::Floor.of(p) == Level::Floor.of(&out.classes[o.truth as usize])
            })
        })
        .count();
    Some(right as f64 / cell.first_run.len().max(1) as f64)
}
