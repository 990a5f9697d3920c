//! Training what a descriptor needs from enrolment data: the codebook
//! (k-means on a seeded sample of prepared dense SIFT descriptors), CMD's
//! learned whitening, and PCA whitening.
//!
//! Pure computation: the frames come through [`FramePasses`], from memory or
//! from whatever the caller decodes them from.

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use super::cmd::{CmdError, CmdModel, CmdReading};
use super::codebook::{Codebook, CodebookError, KmeansOptions, TrainingReport};
use super::descriptor::{
    DescriptorKind, DescriptorSpec, EncodeWorkspace, Encoder, LocalFeatures, LocalSpec, prepare,
};
use super::whiten::{DEFAULT_REGULARISER, WhitenError, Whitening};

#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    #[error("codebook: {0}")]
    Codebook(#[from] CodebookError),
    #[error("codebook option {0}")]
    CodebookOption(crate::options::InvalidValue),
    #[error("cmd: {0}")]
    Cmd(#[from] CmdError),
    #[error("whitening: {0}")]
    Whiten(#[from] WhitenError),
    #[error(
        "the training frames changed between passes ({first} frames, then {then}): was a file replaced during training?"
    )]
    FramesChanged { first: usize, then: usize },
}

/// Frames that training goes over more than once: the codebook's sample
/// needs every frame's feature count before it draws, and the descriptor's
/// learned parts need the codebook. Each pass visits the same frames and
/// returns one result per frame, in frame order.
///
/// In memory (`[LocalFeatures]`, the evaluation's folds) a pass is a loop;
/// a site's training implements it over files decoded anew each pass
/// (`crate::enroll`), so the frames' features never have to fit in memory
/// at once (2043 frames of multi-scale dense SIFT are 2.5 GB).
pub trait FramePasses {
    /// What reading the frames can fail with; training's own errors
    /// convert into it.
    type Error: From<TrainingError>;

    /// One pass: `visit(scratch, i, features)` for every frame `i`, on any
    /// thread, each thread with its own scratch; `stage` names the pass for
    /// progress output.
    fn pass<T: Send>(
        &self,
        stage: &str,
        visit: &(dyn Fn(&mut PassScratch, usize, LocalFeatures<'_>) -> T + Sync),
    ) -> Result<Vec<T>, Self::Error>;

    /// How many frames a pass visits (a pass, unless the source knows).
    fn frame_count(&self) -> Result<usize, Self::Error> {
        Ok(self.pass("counting frames", &|_, _, _| ())?.len())
    }
}

/// Per-thread scratch of a pass.
#[derive(Debug, Default)]
pub struct PassScratch {
    prepared: Vec<f32>,
    cells: Vec<u32>,
    encode: EncodeWorkspace,
    out: Vec<f32>,
}

impl FramePasses for [LocalFeatures<'_>] {
    type Error = TrainingError;

    fn pass<T: Send>(
        &self,
        _stage: &str,
        visit: &(dyn Fn(&mut PassScratch, usize, LocalFeatures<'_>) -> T + Sync),
    ) -> Result<Vec<T>, TrainingError> {
        let mut scratch = PassScratch::default();
        Ok(self
            .iter()
            .enumerate()
            .map(|(i, f)| visit(&mut scratch, i, *f))
            .collect())
    }

    fn frame_count(&self) -> Result<usize, TrainingError> {
        Ok(self.len())
    }
}

/// At most this many frames train the PCA whitening (evenly spread over
/// the frames when there are more): 8 per kept dimension of the default's
/// 512 is ample, and it caps training's largest matrix (4096 raw VLADs of
/// 16384 values, 268 MB) however many frames a site has.
pub const MAX_WHITENING_FRAMES: usize = 4096;

/// Which features of each frame a uniform draw of up to `max` of all
/// `counts` picks (without replacement, seeded): sorted indices per frame.
/// The draw depends only on the counts, so a streamed pass and one over
/// features in memory pick the same features.
fn plan_sample(counts: &[usize], max: usize, seed: u64) -> Vec<Vec<u32>> {
    let total: usize = counts.iter().sum();
    let mut picks: Vec<usize> = if total <= max {
        (0..total).collect()
    } else {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        sample(&mut rng, total, max).into_vec()
    };
    picks.sort_unstable();
    let mut plan = vec![Vec::new(); counts.len()];
    let (mut frame, mut offset) = (0usize, 0usize);
    for p in picks {
        while p >= offset + counts[frame] {
            offset += counts[frame];
            frame += 1;
        }
        plan[frame].push((p - offset) as u32);
    }
    plan
}

/// Draw up to `max` prepared descriptors uniformly (without replacement)
/// from the union of `frames`, seeded; deterministic for the same inputs.
/// Two passes: count, then gather what the draw picked. Returns the rows
/// and their length (0 without frames).
pub fn sample_descriptors<P: FramePasses + ?Sized>(
    frames: &P,
    local: &LocalSpec,
    max: usize,
    seed: u64,
) -> Result<(Vec<f32>, usize), P::Error> {
    let counted = frames.pass("counting features", &|s, _, f| {
        prepare(local, f, 0, &mut s.prepared, &mut s.cells);
        (s.prepared.len() / f.dim.max(1), f.dim)
    })?;
    let dim = counted.first().map_or(0, |c| c.1);
    let counts: Vec<usize> = counted.iter().map(|c| c.0).collect();
    let plan = plan_sample(&counts, max, seed);
    let picked = frames.pass("sampling features", &|s, i, f| {
        prepare(local, f, 0, &mut s.prepared, &mut s.cells);
        let dim = f.dim;
        let mut rows = Vec::with_capacity(plan.get(i).map_or(0, Vec::len) * dim);
        for &p in plan.get(i).into_iter().flatten() {
            let p = p as usize;
            if let Some(row) = s.prepared.get(p * dim..(p + 1) * dim) {
                rows.extend_from_slice(row);
            }
        }
        rows
    })?;
    if picked.len() != counts.len() {
        return Err(TrainingError::FramesChanged {
            first: counts.len(),
            then: picked.len(),
        }
        .into());
    }
    Ok((picked.concat(), dim))
}

/// Train the codebook `spec` needs on a seeded sample of the frames'
/// prepared descriptors.
pub fn train_codebook<P: FramePasses + ?Sized>(
    frames: &P,
    spec: &DescriptorSpec,
    kmeans: &KmeansOptions,
    sample_size: usize,
) -> Result<(Codebook, TrainingReport), P::Error> {
    let kspec = KmeansOptions {
        k: spec.k,
        ..kmeans.clone()
    }
    .validate()
    .map_err(TrainingError::CodebookOption)?;
    let (samples, dim) = sample_descriptors(frames, &spec.local, sample_size, kspec.seed())?;
    Ok(Codebook::train(&samples, dim, &kspec).map_err(TrainingError::from)?)
}

/// An encoder for `spec` on `codebook`; CMD's learned reading and PCA
/// whitening are fitted on `frames` (the whitening on at most
/// [`MAX_WHITENING_FRAMES`] of them).
pub fn build_encoder<P: FramePasses + ?Sized>(
    spec: &DescriptorSpec,
    codebook: &Codebook,
    frames: &P,
    seed: u64,
) -> Result<Encoder, P::Error> {
    let k = codebook.k();
    let cmd = if spec.kind == DescriptorKind::Cmd && spec.cmd.reading == CmdReading::Learned {
        let probe = Encoder::new(
            *spec,
            codebook.clone(),
            CmdModel::per_frame(spec.cmd, k),
            None,
        );
        let rows = frames.pass("fitting CMD", &|s, _, f| {
            probe.mdt(f, &mut s.encode, &mut s.out);
            s.out.clone()
        })?;
        CmdModel::fit(spec.cmd, k, &rows.concat()).map_err(TrainingError::from)?
    } else {
        CmdModel::per_frame(spec.cmd, k)
    };
    let raw = Encoder::new(*spec, codebook.clone(), cmd.clone(), None);
    let whitening = match spec.whiten {
        None => None,
        Some(dims) => Some(fit_whitening(&raw, frames, dims, seed)?),
    };
    Ok(Encoder::new(*spec, codebook.clone(), cmd, whitening))
}

/// PCA whitening to `dims` of `raw`'s descriptors of (up to
/// [`MAX_WHITENING_FRAMES`]) frames, an evenly spread subset of them.
fn fit_whitening<P: FramePasses + ?Sized>(
    raw: &Encoder,
    frames: &P,
    dims: usize,
    seed: u64,
) -> Result<Whitening, P::Error> {
    let len = raw.raw_len();
    let n = frames.frame_count()?;
    let kept = n.min(MAX_WHITENING_FRAMES);
    // Frame i is kept when it starts a new stride of n / kept frames.
    let keeps = |i: usize| i * kept / n.max(1) != (i + 1) * kept / n.max(1);
    let rows = frames.pass("describing frames", &|s, i, f| {
        if !keeps(i) {
            return Vec::new();
        }
        raw.encode_raw(f, &mut s.encode, &mut s.out);
        s.out.clone()
    })?;
    // One copy of the rows, built as each frame's is dropped.
    let mut all = Vec::with_capacity(kept * len);
    for r in rows {
        all.extend_from_slice(&r);
    }
    Ok(Whitening::fit(all, len, dims, DEFAULT_REGULARISER, seed).map_err(TrainingError::from)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_is_deterministic_and_drawn_from_the_frames() {
        let a: Vec<f32> = (0..20).map(|v| v as f32).collect();
        let b: Vec<f32> = (100..130).map(|v| v as f32).collect();
        let frames = [
            LocalFeatures::values_only(&a, 2),
            LocalFeatures::values_only(&b, 2),
        ];
        let local = LocalSpec {
            root_sift: false,
            min_mass: 0.0,
        };
        let s1 = sample_descriptors(&frames[..], &local, 7, 3).unwrap().0;
        let s2 = sample_descriptors(&frames[..], &local, 7, 3).unwrap().0;
        assert_eq!(s1, s2);
        assert_eq!(s1.len(), 14);
        for pair in s1.chunks(2) {
            // Rows stay intact: (2i, 2i+1) pairs from either frame.
            assert_eq!(pair[1], pair[0] + 1.0);
            assert_eq!(pair[0] as i32 % 2, 0);
        }
        let all = sample_descriptors(&frames[..], &local, 100, 3).unwrap();
        assert_eq!((all.0.len(), all.1), (50, 2));
    }
}
