//! Retraining a site's model from what it enrolled: a site made by a
//! helper's first walk (`enroll` on a site that does not exist) has a model
//! trained on that walk alone; as walks are added, the model is trained
//! again on the frames of every walk the landmarks came from, and each
//! landmark is described again from its own frame.
//!
//! A landmark's source says where its frame is (`video <path> (...)#12`,
//! `image folder <path> (...)#3`, `<labels.csv>:7`), so nothing but the
//! recordings is kept; a camera walk is recorded into the site's `walks/`
//! folder first, for the same reason. A source that cannot be read again
//! (a deleted file, an old camera enrolment) stops the retraining before
//! any work, naming it.
//!
//! `training.toml` ([`TrainingRecord`]) says how the model was trained.
//! When enrolment made it, enrolment retrains it each time the landmarks
//! have doubled since (so the total work stays proportional to the site); a
//! model from `train-codebook` is the helper's choice and is only retrained
//! on request (`landmarks retrain`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use image::GrayImage;
use rayon::prelude::*;

use super::frames::{Chain, ImageFrames, SourceFrames};
use super::{EnrollError, TrainSpec, train_model_on};
use crate::capture::options::CaptureSpec;
use crate::capture::{self, CaptureError, FrameSource, SourceKind};
use crate::dataset::Dataset;
use crate::eval::Progress;
use crate::features::codebook::{DEFAULT_SAMPLE, KmeansOptions};
use crate::features::daemon_default_for;
use crate::recognizer::describe::{Describer, load_frame};
use crate::recognizer::landmarks::{Site, SiteModel};
use crate::recognizer::quality::QualitySpec;
pub use crate::recognizer::trained::{TRAINING_FILE, TrainingRecord};

/// Where a landmark's frame can be read again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// Frame `seq` of a walk: a video, a folder of images, a labels replay.
    Walk { recording: SourceKind, seq: u64 },
    /// The row on `line` of a labels CSV.
    Row { csv: PathBuf, line: u64 },
}

/// The origin a landmark's source names, as enrolment writes sources
/// (`FrameSource::describe` and `#seq`, or `csv:line`); None for a camera
/// frame, which only a recording could show again.
pub fn origin_of(source: &str) -> Option<Origin> {
    if let Some((recording, seq)) = source.rsplit_once('#')
        && let Ok(seq) = seq.parse()
    {
        type Kind = fn(PathBuf) -> SourceKind;
        let kinds: [(&str, Kind); 3] = [
            ("video ", SourceKind::Video),
            ("image folder ", SourceKind::Folder),
            ("labels ", SourceKind::Labels),
        ];
        return kinds.iter().find_map(|(prefix, kind)| {
            let rest = recording.strip_prefix(prefix)?;
            let path = rest.rsplit_once(" (").map_or(rest, |(p, _)| p);
            Some(Origin::Walk {
                recording: kind(PathBuf::from(path)),
                seq,
            })
        });
    }
    let (csv, line) = source.rsplit_once(':')?;
    Some(Origin::Row {
        csv: PathBuf::from(csv),
        line: line.parse().ok()?,
    })
}

/// A retrained model and every landmark described by it.
#[derive(Debug)]
pub struct Retrained {
    pub model: SiteModel,
    /// For landmark `i` of the site, in order.
    pub descriptors: Vec<Vec<f32>>,
    pub record: TrainingRecord,
    /// Distinct recordings (walks and labels files) trained on.
    pub recordings: usize,
}

/// Train `site`'s model again on every recording its landmarks came from,
/// and describe each landmark again from its frame. Writes nothing: see
/// [`Site::replace_model`]. `from_enrolment` sizes the default descriptor
/// to the frames; otherwise the site's own descriptor is kept.
pub fn retrain(
    site: &Site,
    from_enrolment: bool,
    capture: &CaptureSpec,
    progress: &dyn Progress,
) -> Result<Retrained, EnrollError> {
    let origins = origins(site)?;
    let width = site.model.processing_width;
    let capture = capture.at_width(width);
    let mut walks: Vec<SourceKind> = Vec::new();
    let mut csvs: BTreeMap<PathBuf, Dataset> = BTreeMap::new();
    for origin in &origins {
        match origin {
            Origin::Walk { recording, .. } if !walks.contains(recording) => {
                walks.push(recording.clone())
            }
            Origin::Row { csv, .. } if !csvs.contains_key(csv) => {
                csvs.insert(csv.clone(), Dataset::load(csv)?);
            }
            _ => {}
        }
    }
    let rows: Vec<PathBuf> = csvs
        .values()
        .flat_map(|d| d.frames.iter().map(|f| f.path.clone()))
        .collect();
    let scales = site.model.scales();
    let open = |i: usize| -> Result<Box<dyn FrameSource>, CaptureError> {
        capture::open_source(&walks[i], &capture)
    };
    let frames = Chain(
        ImageFrames {
            paths: &rows,
            processing_width: width,
            scales: &scales,
            progress,
        },
        SourceFrames::new(&open, walks.len(), &scales, progress),
    );
    let n = crate::features::training::FramePasses::frame_count(&frames)?;
    let descriptor = if from_enrolment {
        daemon_default_for(n)
    } else {
        *site.model.encoder.spec()
    };
    let spec = TrainSpec {
        descriptor,
        processing_width: width,
        dsift: site.model.dsift,
        kmeans: KmeansOptions::default(),
        sample: DEFAULT_SAMPLE,
    };
    if let Some(dims) = descriptor.whiten
        && dims >= n
    {
        return Err(EnrollError::TooFewFrames {
            descriptor: descriptor.to_string(),
            frames: n,
        });
    }
    let model = train_model_on(&frames, &spec)?;
    let descriptors = describe_again(&model, &origins, &csvs, &capture, progress)?;
    Ok(Retrained {
        model,
        descriptors,
        record: TrainingRecord {
            from_enrolment,
            landmarks: origins.len(),
            frames: n,
        },
        recordings: walks.len() + csvs.len(),
    })
}

/// Every landmark's origin; an error naming those that cannot be read
/// again.
fn origins(site: &Site) -> Result<Vec<Origin>, EnrollError> {
    let mut lost: BTreeMap<&str, usize> = BTreeMap::new();
    let mut out = Vec::with_capacity(site.landmarks.len());
    for l in &site.landmarks {
        let origin = origin_of(&l.source);
        let readable = match &origin {
            Some(Origin::Walk { recording, .. }) => match recording {
                SourceKind::Video(p) | SourceKind::Folder(p) | SourceKind::Labels(p) => p.exists(),
                SourceKind::Camera(_) => false,
            },
            Some(Origin::Row { csv, .. }) => csv.exists(),
            None => false,
        };
        match origin {
            Some(o) if readable => out.push(o),
            _ => {
                *lost
                    .entry(crate::recognizer::landmarks::recording(&l.source))
                    .or_default() += 1
            }
        }
    }
    if lost.is_empty() {
        return Ok(out);
    }
    let list: Vec<String> = lost
        .iter()
        .map(|(rec, n)| format!("{n} from {rec}"))
        .collect();
    Err(EnrollError::CannotReadAgain {
        landmarks: lost.values().sum(),
        which: list.join("; "),
    })
}

/// Each landmark described by `model` from its frame, read again.
fn describe_again(
    model: &SiteModel,
    origins: &[Origin],
    csvs: &BTreeMap<PathBuf, Dataset>,
    capture: &CaptureSpec,
    progress: &dyn Progress,
) -> Result<Vec<Vec<f32>>, EnrollError> {
    let scales = model.scales();
    let describe = |describer: &mut Describer, gray: &GrayImage| {
        let mut d = Vec::new();
        describer.describe(model, &scales, gray, &mut d);
        progress.tick();
        d
    };
    progress.stage("describing landmarks again", origins.len() as u64);
    let mut out: Vec<Option<Vec<f32>>> = vec![None; origins.len()];
    // Rows of labels files: decoded in parallel.
    let rows: Vec<(usize, PathBuf)> = origins
        .iter()
        .enumerate()
        .filter_map(|(i, o)| match o {
            Origin::Row { csv, line } => csvs[csv]
                .frames
                .iter()
                .find(|f| f.line == *line)
                .map(|f| (i, f.path.clone())),
            Origin::Walk { .. } => None,
        })
        .collect();
    let described: Vec<(usize, Result<Vec<f32>, EnrollError>)> = rows
        .par_iter()
        .map_init(
            || Describer::new(QualitySpec::default()),
            |describer, (i, path)| {
                let gray = load_frame(path, model.processing_width, &scales);
                (
                    *i,
                    gray.map(|g| describe(describer, &g)).map_err(Into::into),
                )
            },
        )
        .collect();
    for (i, d) in described {
        out[i] = Some(d?);
    }
    // Walks: each read once, in order; the wanted frames described in
    // parallel a batch at a time.
    let mut by_walk: Vec<(&SourceKind, BTreeMap<u64, Vec<usize>>)> = Vec::new();
    for (i, o) in origins.iter().enumerate() {
        if let Origin::Walk { recording, seq } = o {
            let at = match by_walk.iter().position(|(r, _)| *r == recording) {
                Some(at) => at,
                None => {
                    by_walk.push((recording, BTreeMap::new()));
                    by_walk.len() - 1
                }
            };
            by_walk[at].1.entry(*seq).or_default().push(i);
        }
    }
    for (recording, wanted) in by_walk {
        let mut source = capture::open_source(recording, capture)?;
        let mut batch: Vec<(GrayImage, &Vec<usize>)> = Vec::new();
        loop {
            let frame = source.next_frame()?;
            let end = frame.is_none();
            if let Some(f) = frame
                && let Some(landmarks) = wanted.get(&f.seq)
            {
                batch.push((f.gray, landmarks));
            }
            if batch.len() >= 32 || (end && !batch.is_empty()) {
                let done: Vec<(Vec<f32>, &Vec<usize>)> = batch
                    .par_drain(..)
                    .map_init(
                        || Describer::new(QualitySpec::default()),
                        |describer, (gray, landmarks)| (describe(describer, &gray), landmarks),
                    )
                    .collect();
                for (d, landmarks) in done {
                    for &i in landmarks {
                        out[i] = Some(d.clone());
                    }
                }
            }
            if end {
                break;
            }
        }
    }
    progress.finish_stage();
    out.into_iter()
        .zip(origins)
        .map(|(d, o)| {
            d.ok_or_else(|| EnrollError::FrameGone {
                origin: format!("{o:?}"),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_name_where_their_frames_are() {
        assert_eq!(
            origin_of("video /w/clips/a b.mp4 (H.264 640x360, 120 frames)#12"),
            Some(Origin::Walk {
                recording: SourceKind::Video("/w/clips/a b.mp4".into()),
                seq: 12
            })
        );
        assert_eq!(
            origin_of("image folder /site/walks/3 (40 images)#0"),
            Some(Origin::Walk {
                recording: SourceKind::Folder("/site/walks/3".into()),
                seq: 0
            })
        );
        assert_eq!(
            origin_of("data/gallery.csv:17"),
            Some(Origin::Row {
                csv: "data/gallery.csv".into(),
                line: 17
            })
        );
        assert_eq!(
            origin_of("camera /dev/video0 640x360 YUYV @ 15 fps#4"),
            None
        );
        assert_eq!(origin_of("a.jpg"), None);
    }
}
