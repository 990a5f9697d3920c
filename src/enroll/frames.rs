//! Training frames read anew on every pass ([`FramePasses`]): image files
//! decoded in parallel, or a recording (or any [`FrameSource`]) decoded in
//! order and described in parallel a batch at a time. Training then holds
//! the codebook's sample and the whitening's descriptors, never every
//! frame's dense SIFT (2.5 GB for the benchmark's 2043 frames).

use std::path::PathBuf;
use std::sync::OnceLock;

use rayon::prelude::*;

use super::EnrollError;
use crate::capture::{CaptureError, FrameSource};
use crate::eval::Progress;
use crate::features::descriptor::LocalFeatures;
use crate::features::dsift::DsiftSpec;
use crate::features::local::{LocalWorkspace, describe};
use crate::features::training::{FramePasses, PassScratch};
use crate::recognizer::describe::{FrameFeatures, load_frame};

/// Frames decoded from a recording per batch described in parallel: a few
/// MB of grey frames, enough to keep every core busy.
const BATCH: usize = 32;

/// Per-thread scratch: dense SIFT and the pass's own.
#[derive(Default)]
struct Scratch {
    local: LocalWorkspace,
    features: FrameFeatures,
    pass: PassScratch,
}

/// Image files, in order.
pub struct ImageFrames<'a> {
    pub paths: &'a [PathBuf],
    pub processing_width: u32,
    pub scales: &'a [DsiftSpec],
    pub progress: &'a dyn Progress,
}

impl std::fmt::Debug for ImageFrames<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageFrames")
            .field("frames", &self.paths.len())
            .field("processing_width", &self.processing_width)
            .finish_non_exhaustive()
    }
}

impl FramePasses for ImageFrames<'_> {
    type Error = EnrollError;

    fn pass<T: Send>(
        &self,
        stage: &str,
        visit: &(dyn Fn(&mut PassScratch, usize, LocalFeatures<'_>) -> T + Sync),
    ) -> Result<Vec<T>, EnrollError> {
        if self.paths.is_empty() {
            return Ok(Vec::new());
        }
        self.progress.stage(stage, self.paths.len() as u64);
        let results: Vec<Result<T, EnrollError>> = self
            .paths
            .par_iter()
            .enumerate()
            .map_init(Scratch::default, |s, (i, path)| {
                let gray = load_frame(path, self.processing_width, self.scales)?;
                describe(&gray, self.scales, &mut s.local, &mut s.features);
                let out = visit(&mut s.pass, i, s.features.view());
                self.progress.tick();
                Ok(out)
            })
            .collect();
        self.progress.finish_stage();
        results.into_iter().collect()
    }

    fn frame_count(&self) -> Result<usize, EnrollError> {
        Ok(self.paths.len())
    }
}

/// Opens source `i` of a [`SourceFrames`], at the processing width.
pub type OpenSource<'a> = dyn Fn(usize) -> Result<Box<dyn FrameSource>, CaptureError> + Sync + 'a;

/// Frame sources (video files, folders of images), opened anew and read
/// one after the other on every pass.
pub struct SourceFrames<'a> {
    open: &'a OpenSource<'a>,
    sources: usize,
    scales: &'a [DsiftSpec],
    progress: &'a dyn Progress,
    /// Learned on the first pass: how many frames the sources give.
    count: OnceLock<usize>,
}

impl<'a> SourceFrames<'a> {
    pub fn new(
        open: &'a OpenSource<'a>,
        sources: usize,
        scales: &'a [DsiftSpec],
        progress: &'a dyn Progress,
    ) -> SourceFrames<'a> {
        SourceFrames {
            open,
            sources,
            scales,
            progress,
            count: OnceLock::new(),
        }
    }
}

impl std::fmt::Debug for SourceFrames<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SourceFrames")
            .field("sources", &self.sources)
            .field("count", &self.count.get())
            .finish_non_exhaustive()
    }
}

impl FramePasses for SourceFrames<'_> {
    type Error = EnrollError;

    fn pass<T: Send>(
        &self,
        stage: &str,
        visit: &(dyn Fn(&mut PassScratch, usize, LocalFeatures<'_>) -> T + Sync),
    ) -> Result<Vec<T>, EnrollError> {
        if self.sources == 0 {
            return Ok(Vec::new());
        }
        self.progress
            .stage(stage, self.count.get().copied().unwrap_or(0) as u64);
        let mut out = Vec::new();
        let mut batch = Vec::with_capacity(BATCH);
        let mut next = 0;
        let mut source = None;
        loop {
            batch.clear();
            while batch.len() < BATCH {
                if source.is_none() {
                    if next == self.sources {
                        break;
                    }
                    source = Some((self.open)(next)?);
                    next += 1;
                }
                match source.as_mut().map(|s| s.next_frame()).transpose()? {
                    Some(Some(frame)) => batch.push(frame.gray),
                    _ => source = None,
                }
            }
            if batch.is_empty() {
                break;
            }
            let base = out.len();
            let described: Vec<T> = batch
                .par_iter()
                .enumerate()
                .map_init(Scratch::default, |s, (j, gray)| {
                    describe(gray, self.scales, &mut s.local, &mut s.features);
                    let r = visit(&mut s.pass, base + j, s.features.view());
                    self.progress.tick();
                    r
                })
                .collect();
            out.extend(described);
        }
        self.progress.finish_stage();
        let count = *self.count.get_or_init(|| out.len());
        if count != out.len() {
            return Err(crate::features::training::TrainingError::FramesChanged {
                first: count,
                then: out.len(),
            }
            .into());
        }
        Ok(out)
    }

    fn frame_count(&self) -> Result<usize, EnrollError> {
        if let Some(&n) = self.count.get() {
            return Ok(n);
        }
        // Decoding alone: no dense SIFT to count.
        let mut n = 0;
        for i in 0..self.sources {
            let mut source = (self.open)(i)?;
            while source.next_frame()?.is_some() {
                n += 1;
            }
        }
        Ok(*self.count.get_or_init(|| n))
    }
}

/// Two kinds of frames one after the other (a site's labels rows, then its
/// walks), as one.
#[derive(Debug)]
pub struct Chain<A, B>(pub A, pub B);

impl<A, B, E> FramePasses for Chain<A, B>
where
    A: FramePasses<Error = E>,
    B: FramePasses<Error = E>,
    E: From<crate::features::training::TrainingError>,
{
    type Error = E;

    fn pass<T: Send>(
        &self,
        stage: &str,
        visit: &(dyn Fn(&mut PassScratch, usize, LocalFeatures<'_>) -> T + Sync),
    ) -> Result<Vec<T>, E> {
        let mut out = self.0.pass(stage, visit)?;
        let n = out.len();
        out.extend(self.1.pass(stage, &|s, i, f| visit(s, n + i, f))?);
        Ok(out)
    }

    fn frame_count(&self) -> Result<usize, E> {
        Ok(self.0.frame_count()? + self.1.frame_count()?)
    }
}
