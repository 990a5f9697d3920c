//! Dense features of every frame of an evaluation, computed once, on all
//! cores, with the per-stage time of each frame.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

use crate::capture::still::{StillError, decode_gray_file};
use crate::features::dsift::{DenseDescriptors, DsiftSpec, DsiftWorkspace, compute_gray};
use crate::frame::resize_to_width;

/// One frame's dense SIFT at the processing size.
#[derive(Debug, Clone)]
pub struct FrameFeatures {
    pub dense: DenseDescriptors,
    pub width: u32,
    pub height: u32,
}

/// Wall time one frame spent in each stage, in seconds.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    pub decode: f64,
    pub dsift: f64,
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
}

/// Decode, resize and describe every image, in parallel; the first bad image
/// aborts with an error naming it. `progress` is ticked once per frame.
pub fn extract_all(
    paths: &[PathBuf],
    processing_width: u32,
    dsift: &DsiftSpec,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<FrameFeatures>, Vec<StageTimes>), ExtractError> {
    let results: Vec<Result<(FrameFeatures, StageTimes), ExtractError>> = paths
        .par_iter()
        .map_init(DsiftWorkspace::default, |ws, path| {
            let r = extract_one(path, processing_width, dsift, ws);
            progress();
            r
        })
        .collect();
    let mut features = Vec::with_capacity(paths.len());
    let mut times = Vec::with_capacity(paths.len());
    for r in results {
        let (f, t) = r?;
        features.push(f);
        times.push(t);
    }
    Ok((features, times))
}

fn extract_one(
    path: &std::path::Path,
    processing_width: u32,
    dsift: &DsiftSpec,
    ws: &mut DsiftWorkspace,
) -> Result<(FrameFeatures, StageTimes), ExtractError> {
    let t0 = Instant::now();
    let gray = resize_to_width(&decode_gray_file(path)?, processing_width);
    let t1 = Instant::now();
    let (width, height) = gray.dimensions();
    if dsift.keypoint_count(width, height) == 0 {
        return Err(ExtractError::TooSmall {
            path: path.to_owned(),
            width,
            height,
            frame: dsift.frame_size(),
        });
    }
    let mut dense = DenseDescriptors::default();
    compute_gray(dsift, &gray, ws, &mut dense);
    let t2 = Instant::now();
    Ok((
        FrameFeatures {
            dense,
            width,
            height,
        },
        StageTimes {
            decode: (t1 - t0).as_secs_f64(),
            dsift: (t2 - t1).as_secs_f64(),
        },
    ))
}
