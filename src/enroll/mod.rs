//! Making and filling a site: train the model (codebook and the descriptor's
//! learned parts) on labelled frames, and enroll landmarks from a labels CSV
//! or from a helper's walk (a folder of images, a video, the camera).
//!
//! The same [`Describer`] (and quality gate) turns frames into descriptors
//! here, in the daemon and in the evaluation, so a landmark is exactly what
//! the daemon will compare a live frame with, and a frame the daemon would
//! call dark, covered or blurred is never enrolled, whether it comes from a
//! walk or a labels CSV.
//!
//! An enrolment with pressure (a sidecar track, or the board's barometer)
//! also records the floors' heights (`floors.json`, see
//! [`crate::recognizer::floors`]).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::capture::{CaptureError, FrameSource};
use crate::dataset::{Dataset, DatasetError};
use crate::eval::Progress;
use crate::features::DescriptorSpec;
use crate::features::codebook::KmeansOptions;
use crate::features::dsift::{DsiftOptions, DsiftSpec};
use crate::features::training::{FramePasses, TrainingError, build_encoder, train_codebook};
use crate::pressure::{FloorSpan, altitude_m};
use crate::recognizer::describe::{Describer, ExtractError, load_frame};
use crate::recognizer::floors::{FloorHeights, Merged, Reading};
use crate::recognizer::landmarks::{LandmarkError, Level, Site, SiteModel};
use crate::recognizer::quality::QualitySpec;

mod frames;
pub mod retrain;
pub use frames::{Chain, ImageFrames, SourceFrames};

#[derive(Debug, thiserror::Error)]
pub enum EnrollError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Extract(#[from] ExtractError),
    #[error(transparent)]
    Training(#[from] TrainingError),
    #[error(transparent)]
    Site(#[from] LandmarkError),
    #[error(transparent)]
    Capture(#[from] CaptureError),
    #[error(
        "{what} gave no usable frame to enroll ({unusable} were dark, covered or blurred; {undecodable} could not be decoded)"
    )]
    NothingUsable {
        what: String,
        unusable: usize,
        undecodable: u64,
    },
    #[error(
        "the descriptor {descriptor} needs more training frames than the {frames} there are: choose fewer whitened dimensions, or the default (sized to the frames)"
    )]
    TooFewFrames { descriptor: String, frames: usize },
    #[error(
        "cannot retrain: the frames of {landmarks} landmarks cannot be read again ({which}); remove those landmarks, or enroll their places again from a recording"
    )]
    CannotReadAgain { landmarks: usize, which: String },
    #[error(
        "cannot retrain: the frame of a landmark ({origin}) is no longer in its recording (was it replaced?)"
    )]
    FrameGone { origin: String },
}

/// How to train a site's model.
#[derive(Debug, Clone)]
pub struct TrainSpec {
    pub descriptor: DescriptorSpec,
    pub processing_width: u32,
    pub dsift: DsiftSpec,
    pub kmeans: KmeansOptions,
    pub sample: usize,
}

impl TrainSpec {
    /// The dense SIFT scales the model will describe frames at, in the
    /// order [`SiteModel::scales`] gives them.
    pub fn scales(&self) -> Result<Vec<DsiftSpec>, EnrollError> {
        let step = self.dsift.step();
        self.descriptor
            .bins(self.dsift.bin_size())
            .into_iter()
            .map(|bin_size| DsiftOptions { step, bin_size }.validate())
            .collect::<Result<_, _>>()
            .map_err(|e| EnrollError::Extract(ExtractError::Options(e)))
    }
}

/// Train a model on the frames of `dataset` (every frame: the codebook
/// learns what the camera sees, usable or not, as it always has), decoding
/// them anew on each pass: see [`ImageFrames`].
pub fn train_model(
    dataset: &Dataset,
    spec: &TrainSpec,
    progress: &dyn Progress,
) -> Result<SiteModel, EnrollError> {
    let paths: Vec<PathBuf> = dataset.frames.iter().map(|f| f.path.clone()).collect();
    let scales = spec.scales()?;
    let frames = ImageFrames {
        paths: &paths,
        processing_width: spec.processing_width,
        scales: &scales,
        progress,
    };
    train_model_on(&frames, spec)
}

/// Train a model on `frames` (at `spec`'s processing width and scales).
pub fn train_model_on<P>(frames: &P, spec: &TrainSpec) -> Result<SiteModel, EnrollError>
where
    P: FramePasses<Error = EnrollError> + ?Sized,
{
    let (codebook, report) = train_codebook(frames, &spec.descriptor, &spec.kmeans, spec.sample)?;
    tracing::info!(
        k = codebook.k(),
        iterations = report.iterations,
        "codebook trained"
    );
    let encoder = build_encoder(&spec.descriptor, &codebook, frames, spec.kmeans.seed)?;
    Ok(SiteModel {
        processing_width: spec.processing_width,
        dsift: spec.dsift,
        encoder,
    })
}

/// What a labels enrolment did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelsReport {
    pub enrolled: usize,
    /// Rows the quality gate refused (dark, covered or blurred).
    pub unusable: usize,
}

/// Enroll every usable row of `dataset` as a landmark of its `label`
/// column (in memory; call [`Site::save_landmarks`] to commit). Rows the
/// quality gate refuses are skipped, as in [`enroll_walk`].
pub fn enroll_labels(
    site: &mut Site,
    dataset: &Dataset,
    label: &str,
    quality: &QualitySpec,
    progress: &dyn Progress,
) -> Result<LabelsReport, EnrollError> {
    dataset.require_column(label)?;
    let model = &site.model;
    let scales = model.scales();
    progress.stage("describing frames", dataset.frames.len() as u64);
    let descriptors: Vec<Result<Option<Vec<f32>>, ExtractError>> = dataset
        .frames
        .par_iter()
        .map_init(
            || Describer::new(*quality),
            |describer, row| {
                let gray = load_frame(&row.path, model.processing_width, &scales)?;
                let mut d = Vec::new();
                let verdict = describer.describe_usable(model, &scales, &gray, &mut d);
                progress.tick();
                Ok(verdict.is_ok().then_some(d))
            },
        )
        .collect();
    progress.finish_stage();
    let mut report = LabelsReport::default();
    for (row, d) in dataset.frames.iter().zip(descriptors) {
        let Some(d) = d? else {
            report.unusable += 1;
            continue;
        };
        let source = format!("{}:{}", row.source.display(), row.line);
        site.add(row.get(label).unwrap_or(""), None, source, d)?;
        report.enrolled += 1;
    }
    if report.enrolled == 0 && report.unusable > 0 {
        return Err(EnrollError::NothingUsable {
            what: "the labels".into(),
            unusable: report.unusable,
            undecodable: 0,
        });
    }
    Ok(report)
}

/// What a walk enrolment did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WalkReport {
    pub enrolled: usize,
    /// Frames the quality gate refused.
    pub unusable: usize,
    /// Frames the decoder refused (corrupt or truncated images).
    pub undecodable: u64,
    /// Frames skipped by `every`.
    pub thinned: usize,
}

/// Enroll frames of a walk through one place: every `every`-th usable
/// frame, for at most `limit` of source time (camera). Unusable frames are
/// never enrolled.
pub fn enroll_walk(
    site: &mut Site,
    source: &mut dyn FrameSource,
    place: &str,
    spoken: Option<&str>,
    every: usize,
    limit: Option<Duration>,
    quality: &QualitySpec,
) -> Result<WalkReport, EnrollError> {
    let scales = site.model.scales();
    let mut describer = Describer::new(*quality);
    let mut report = WalkReport::default();
    let started = Instant::now();
    let what = source.describe();
    let mut n = 0usize;
    while let Some(frame) = source.next_frame()? {
        if limit.is_some_and(|l| started.elapsed() >= l) {
            break;
        }
        if !describer.assess(&frame.gray).is_ok() {
            report.unusable += 1;
            continue;
        }
        n += 1;
        if (n - 1) % every.max(1) != 0 {
            report.thinned += 1;
            continue;
        }
        let mut d = Vec::new();
        describer.describe(&site.model, &scales, &frame.gray, &mut d);
        let source_name = format!("{what}#{}", frame.seq);
        site.add(place, spoken, source_name, d)?;
        report.enrolled += 1;
    }
    report.undecodable = source.skipped();
    if report.enrolled == 0 {
        return Err(EnrollError::NothingUsable {
            what,
            unusable: report.unusable,
            undecodable: report.undecodable,
        });
    }
    Ok(report)
}

/// When each floor is on screen in a labels enrolment replayed as a walk
/// (rows in walk order, one every `interval`, as `replay --frames` plays
/// them): the clock a sidecar pressure track of that walk is on.
pub fn labels_floor_spans(dataset: &Dataset, label: &str, interval: Duration) -> Vec<FloorSpan> {
    let step = interval.as_secs_f64();
    dataset
        .in_walk_order()
        .iter()
        .enumerate()
        .filter_map(|(i, row)| {
            let floor = Level::Floor.of(row.get(label)?);
            let start = i as f64 * step;
            Some(FloorSpan {
                floor: floor.to_owned(),
                start,
                end: start + step,
            })
        })
        .collect()
}

/// Add one enrolment session's floor heights (metres on any common zero)
/// to the site's `floors.json` and to `site.floor_heights`; says how the
/// session was aligned with what the site knew.
pub fn record_floor_heights(
    site: &mut Site,
    session: &BTreeMap<String, f64>,
) -> Result<Merged, EnrollError> {
    let mut floors = FloorHeights::load(&site.dir).map_err(LandmarkError::from)?;
    let merged = floors.merge_session(session);
    save_floors(site, &floors)?;
    Ok(merged)
}

/// Add a single-floor barometer reading (a camera enrolment: `mean_hpa`
/// on `floor`, now), linked to the previous one if it was recent.
pub fn record_floor_reading(
    site: &mut Site,
    floor: &str,
    mean_hpa: f64,
) -> Result<Merged, EnrollError> {
    let mut floors = FloorHeights::load(&site.dir).map_err(LandmarkError::from)?;
    let unix_seconds = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let merged = floors.add_reading(Reading {
        floor: floor.to_owned(),
        altitude_m: altitude_m(mean_hpa),
        unix_seconds,
    });
    save_floors(site, &floors)?;
    Ok(merged)
}

fn save_floors(site: &mut Site, floors: &FloorHeights) -> Result<(), EnrollError> {
    floors.save(&site.dir).map_err(LandmarkError::from)?;
    site.floor_heights = floors.heights();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::images::ImageFolderSource;
    use crate::recognizer::landmarks::tests::tiny_model;

    /// Frames decoded anew on each pass (files, a folder source) train the
    /// same model as their features held in memory (the evaluation's path):
    /// streaming changes the memory, never the model.
    #[test]
    fn streamed_training_equals_training_in_memory() {
        use crate::capture::images::ImageFolderSource;
        use crate::features::training;
        use crate::recognizer::describe::extract_all;
        use std::str::FromStr;

        let dir = tempfile::tempdir().unwrap();
        let mut paths = Vec::new();
        for i in 0..12u32 {
            let frame = image::GrayImage::from_fn(96, 64, |x, y| {
                image::Luma([((x * (3 + i) + y * (5 + 2 * i) + (x * y * i) % 23) % 251) as u8])
            });
            let path = dir.path().join(format!("{i:02}.png"));
            frame.save(&path).unwrap();
            paths.push(path);
        }
        // The folder is read twice, as two walks: a pass chains its sources.
        let paths = [paths.clone(), paths].concat();
        let spec = TrainSpec {
            descriptor: DescriptorSpec::from_str("vlad+ms+root+contrast+k8+pca6").unwrap(),
            processing_width: 0,
            dsift: DsiftOptions {
                step: 8,
                bin_size: 4,
            }
            .validate()
            .unwrap(),
            kmeans: KmeansOptions::default(),
            sample: 700,
        };
        let scales = spec.scales().unwrap();
        let quiet = crate::eval::Quiet;
        let from_files = train_model_on(
            &ImageFrames {
                paths: &paths,
                processing_width: 0,
                scales: &scales,
                progress: &quiet,
            },
            &spec,
        )
        .unwrap();
        let open = |_| -> Result<Box<dyn FrameSource>, CaptureError> {
            Ok(Box::new(ImageFolderSource::open(
                dir.path(),
                0,
                Duration::from_secs(1),
            )?))
        };
        let from_folder =
            train_model_on(&SourceFrames::new(&open, 2, &scales, &quiet), &spec).unwrap();

        let bins: Vec<u32> = scales.iter().map(|s| s.bin_size()).collect();
        let (mut sets, _) =
            extract_all(&paths, 0, 8, &[bins], &QualitySpec::default(), &|| {}).unwrap();
        let features = sets.pop().unwrap();
        let views: Vec<_> = features.iter().map(|f| f.view()).collect();
        let (codebook, _) =
            training::train_codebook(&views[..], &spec.descriptor, &spec.kmeans, spec.sample)
                .unwrap();
        let in_memory = SiteModel {
            processing_width: 0,
            dsift: spec.dsift,
            encoder: training::build_encoder(&spec.descriptor, &codebook, &views[..], 0).unwrap(),
        };
        assert_eq!(from_files.fingerprint(), in_memory.fingerprint());
        assert_eq!(from_folder.fingerprint(), in_memory.fingerprint());
    }

    #[test]
    fn a_labels_enrolment_skips_the_frames_the_quality_gate_refuses() {
        let dir = tempfile::tempdir().unwrap();
        let textured = image::GrayImage::from_fn(160, 120, |x, y| {
            image::Luma([((x * 7 + y * 13 + (x * y) % 17) % 251) as u8])
        });
        let dark = image::GrayImage::new(160, 120);
        textured.save(dir.path().join("lit.png")).unwrap();
        dark.save(dir.path().join("dark.png")).unwrap();
        let csv = dir.path().join("labels.csv");
        std::fs::write(
            &csv,
            "path,place\nlit.png,floor1__kitchen\ndark.png,floor1__kitchen\n",
        )
        .unwrap();
        let dataset = Dataset::load(&csv).unwrap();
        let mut site = Site::create(&dir.path().join("site"), tiny_model(), false).unwrap();
        let report = enroll_labels(
            &mut site,
            &dataset,
            "place",
            &QualitySpec::default(),
            &crate::eval::Quiet,
        )
        .unwrap();
        assert_eq!(
            report,
            LabelsReport {
                enrolled: 1,
                unusable: 1
            }
        );
        assert_eq!(site.landmarks.len(), 1);

        let only_dark = dir.path().join("dark.csv");
        std::fs::write(&only_dark, "path,place\ndark.png,floor1__kitchen\n").unwrap();
        let dataset = Dataset::load(&only_dark).unwrap();
        let err = enroll_labels(
            &mut site,
            &dataset,
            "place",
            &QualitySpec::default(),
            &crate::eval::Quiet,
        )
        .unwrap_err();
        assert!(
            matches!(err, EnrollError::NothingUsable { unusable: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn frames_the_decoder_refused_are_not_called_dark_or_blurred() {
        let dir = tempfile::tempdir().unwrap();
        let walk = dir.path().join("walk");
        std::fs::create_dir(&walk).unwrap();
        for i in 0..3 {
            std::fs::write(
                walk.join(format!("{i}.jpg")),
                [0xFF, 0xD8, 0xFF, 0x00, 1, 2],
            )
            .unwrap();
        }
        let mut site = Site::create(&dir.path().join("site"), tiny_model(), false).unwrap();
        let mut source = ImageFolderSource::open(&walk, 0, Duration::from_secs(1)).unwrap();
        let err = enroll_walk(
            &mut site,
            &mut source,
            "kitchen",
            None,
            1,
            None,
            &QualitySpec::default(),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                EnrollError::NothingUsable {
                    unusable: 0,
                    undecodable: 3,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("3 could not be decoded"), "{err}");
    }
}
