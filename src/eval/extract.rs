//! Dense features of every frame of an evaluation, computed once, on all
//! cores, with the per-stage time of each frame.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

use crate::capture::quality::{QualitySpec, assess};
use crate::capture::still::{StillError, decode_gray_file};
use crate::features::dsift::{DenseDescriptors, DsiftOptions, DsiftWorkspace, compute_gray};
pub use crate::features::local::FrameFeatures;
use crate::frame::resize_to_width;

/// Wall time one frame spent in each stage, in seconds.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    pub decode: f64,
    /// Dense SIFT at every bin size any descriptor needs.
    pub dsift: f64,
    /// Whether the frame passed the daemon's quality gate (not dark,
    /// covered or blurred); unusable frames bring no evidence in sequences.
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
    Options(crate::config::InvalidValue),
}

/// Decode, resize and describe every image at the bin sizes of each of
/// `scale_sets`, in parallel; returns the features per set (in set order,
/// then frame order). The first bad image aborts with an error naming it.
/// `progress` is ticked once per frame.
pub fn extract_all(
    paths: &[PathBuf],
    processing_width: u32,
    step: u32,
    scale_sets: &[Vec<u32>],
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
                let gray = resize_to_width(&decode_gray_file(path)?, processing_width);
                let t1 = Instant::now();
                let (width, height) = gray.dimensions();
                let usable = assess(&gray, &QualitySpec::default()).is_ok();
                let mut per_bin = Vec::with_capacity(specs.len());
                for spec in &specs {
                    if spec.keypoint_count(width, height) == 0 {
                        return Err(ExtractError::TooSmall {
                            path: path.clone(),
                            width,
                            height,
                            frame: spec.frame_size(),
                        });
                    }
                    let mut dense = DenseDescriptors::default();
                    compute_gray(spec, &gray, ws, &mut dense);
                    per_bin.push(dense);
                }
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
