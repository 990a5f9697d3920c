//! The one path from a frame to what is compared: the quality verdict
//! (dark, covered, blurred) and, for a usable frame, dense SIFT at the
//! model's scales and the descriptor. The daemon's recognizer, both kinds of
//! enrolment and the evaluation go through here, with the configured
//! `[capture.quality]` thresholds, so a landmark is exactly what the daemon
//! will compare a live frame with, and what eval measures is what runs.
//!
//! [`Describer`] describes one frame at a time (the daemon, a walk
//! enrolment, a labels enrolment on every core); [`extract_all`] decodes a
//! list of image files once and keeps their dense features at several bin
//! sizes, for training a codebook and for an evaluation that compares
//! descriptors.
//!
//! Invariant: no I/O here except decoding the image files `extract_all` and
//! [`load_frame`] are given (through `capture::still`); nothing fails after
//! construction but a bad image.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::GrayImage;
use rayon::prelude::*;

use super::landmarks::SiteModel;
use crate::capture::still::{StillError, decode_gray_file};
use crate::features::descriptor::EncodeWorkspace;
use crate::features::dsift::{
    DenseDescriptors, DsiftOptions, DsiftSpec, DsiftWorkspace, compute_gray,
};
pub use crate::features::local::FrameFeatures;
use crate::features::local::{LocalWorkspace, describe};
use crate::frame::resize_to_width;
use crate::recognizer::quality::{FrameQuality, QualitySpec, assess};

/// Scratch for turning frames into descriptors with one model, and the
/// quality gate they pass first.
#[derive(Debug, Default)]
pub struct Describer {
    quality: QualitySpec,
    local: LocalWorkspace,
    features: FrameFeatures,
    encode: EncodeWorkspace,
}

impl Describer {
    pub fn new(quality: QualitySpec) -> Describer {
        Describer {
            quality,
            ..Describer::default()
        }
    }

    /// The thresholds frames are judged by.
    pub fn quality(&self) -> QualitySpec {
        self.quality
    }

    /// Whether `gray` shows anything (not dark, covered or blurred).
    pub fn assess(&self, gray: &GrayImage) -> FrameQuality {
        assess(gray, &self.quality)
    }

    /// The descriptor of `gray` (already at the model's processing width),
    /// whatever its quality: call [`Describer::assess`] first.
    pub fn describe(
        &mut self,
        model: &SiteModel,
        scales: &[DsiftSpec],
        gray: &GrayImage,
        out: &mut Vec<f32>,
    ) {
        describe(gray, scales, &mut self.local, &mut self.features);
        model
            .encoder
            .encode(self.features.view(), &mut self.encode, out);
    }

    /// The quality verdict of `gray` and, if it is usable, its descriptor in
    /// `out` (left empty otherwise).
    pub fn describe_usable(
        &mut self,
        model: &SiteModel,
        scales: &[DsiftSpec],
        gray: &GrayImage,
        out: &mut Vec<f32>,
    ) -> FrameQuality {
        out.clear();
        let quality = self.assess(gray);
        if quality.is_ok() {
            self.describe(model, scales, gray, out);
        }
        quality
    }
}

/// Wall time one frame spent in each stage, in seconds.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    pub decode: f64,
    /// Dense SIFT at every bin size any descriptor needs.
    pub dsift: f64,
    /// Whether the frame passed the quality gate (not dark, covered or
    /// blurred); unusable frames bring no evidence in sequences.
    pub usable: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error(transparent)]
    Image(#[from] StillError),
    #[error(
        "image {path} is {width}x{height} after resizing, smaller than one {frame}-pixel SIFT frame"
    )]
    TooSmall {
        path: PathBuf,
        width: u32,
        height: u32,
        frame: u32,
    },
    #[error("dense SIFT {0}")]
    Options(crate::options::InvalidValue),
}

/// Decode the image at `path` to gray at `processing_width` (0 keeps the
/// size), refusing one too small for any of `scales`.
pub fn load_frame(
    path: &Path,
    processing_width: u32,
    scales: &[DsiftSpec],
) -> Result<GrayImage, ExtractError> {
    let gray = resize_to_width(&decode_gray_file(path)?, processing_width);
    let (width, height) = gray.dimensions();
    if let Some(spec) = scales.iter().find(|s| s.keypoint_count(width, height) == 0) {
        return Err(ExtractError::TooSmall {
            path: path.to_owned(),
            width,
            height,
            frame: spec.frame_size(),
        });
    }
    Ok(gray)
}

/// Decode, resize, judge and describe every image at the bin sizes of each
/// of `scale_sets`, in parallel; returns the features per set (in set
/// order, then frame order). The first bad image aborts with an error
/// naming it. `progress` is ticked once per frame.
pub fn extract_all(
    paths: &[PathBuf],
    processing_width: u32,
    step: u32,
    scale_sets: &[Vec<u32>],
    quality: &QualitySpec,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<Vec<FrameFeatures>>, Vec<StageTimes>), ExtractError> {
    let mut bins: Vec<u32> = scale_sets.iter().flatten().copied().collect();
    bins.sort_unstable();
    bins.dedup();
    let specs = bins
        .iter()
        .map(|&bin_size| DsiftOptions { step, bin_size }.validate())
        .collect::<Result<Vec<_>, _>>()
        .map_err(ExtractError::Options)?;
    let results: Vec<Result<(Vec<FrameFeatures>, StageTimes), ExtractError>> = paths
        .par_iter()
        .map_init(DsiftWorkspace::default, |ws, path| {
            let r = (|| {
                let t0 = Instant::now();
                let gray = load_frame(path, processing_width, &specs)?;
                let t1 = Instant::now();
                let (width, height) = gray.dimensions();
                let usable = assess(&gray, quality).is_ok();
                let per_bin: Vec<DenseDescriptors> = specs
                    .iter()
                    .map(|spec| {
                        let mut dense = DenseDescriptors::default();
                        compute_gray(spec, &gray, ws, &mut dense);
                        dense
                    })
                    .collect();
                let t2 = Instant::now();
                let sets = scale_sets
                    .iter()
                    .map(|set| {
                        let mut f = FrameFeatures {
                            dense: DenseDescriptors::default(),
                            width,
                            height,
                        };
                        for b in set {
                            if let Ok(i) = bins.binary_search(b) {
                                f.extend(&per_bin[i]);
                            }
                        }
                        f
                    })
                    .collect();
                let times = StageTimes {
                    decode: (t1 - t0).as_secs_f64(),
                    dsift: (t2 - t1).as_secs_f64(),
                    usable,
                };
                Ok((sets, times))
            })();
            progress();
            r
        })
        .collect();
    let mut features: Vec<Vec<FrameFeatures>> =
        vec![Vec::with_capacity(paths.len()); scale_sets.len()];
    let mut times = Vec::with_capacity(paths.len());
    for r in results {
        let (sets, t) = r?;
        for (dst, f) in features.iter_mut().zip(sets) {
            dst.push(f);
        }
        times.push(t);
    }
    Ok((features, times))
}
