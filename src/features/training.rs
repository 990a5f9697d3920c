//! Training what a descriptor needs from enrolment data: the codebook
//! (k-means on a seeded sample of prepared dense SIFT descriptors), CMD's
//! learned whitening, and PCA whitening.
//!
//! Pure computation over features already in memory; callers decide where
//! the frames come from.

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
}

/// Draw up to `max` prepared descriptors uniformly (without replacement)
/// from the union of `frames`, seeded; deterministic for the same inputs.
pub fn sample_descriptors(
    frames: &[LocalFeatures<'_>],
    local: &LocalSpec,
    max: usize,
    seed: u64,
) -> Vec<f32> {
    let dim = frames.first().map_or(0, |f| f.dim);
    let mut prepared: Vec<Vec<f32>> = Vec::with_capacity(frames.len());
    let mut cells = Vec::new();
    for f in frames {
        let mut out = Vec::new();
        prepare(local, *f, 0, &mut out, &mut cells);
        prepared.push(out);
    }
    let counts: Vec<usize> = prepared.iter().map(|p| p.len() / dim.max(1)).collect();
    let total: usize = counts.iter().sum();
    let mut picks: Vec<usize> = if total <= max {
        (0..total).collect()
    } else {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        sample(&mut rng, total, max).into_vec()
    };
    picks.sort_unstable();
    let mut out = Vec::with_capacity(picks.len() * dim);
    let (mut frame, mut offset) = (0usize, 0usize);
    for p in picks {
        while p >= offset + counts[frame] {
            offset += counts[frame];
            frame += 1;
        }
        let i = p - offset;
        out.extend_from_slice(&prepared[frame][i * dim..(i + 1) * dim]);
    }
    out
}

/// Train the codebook `spec` needs on a seeded sample of the frames'
/// prepared descriptors.
pub fn train_codebook(
    frames: &[LocalFeatures<'_>],
    spec: &DescriptorSpec,
    kmeans: &KmeansOptions,
    sample_size: usize,
) -> Result<(Codebook, TrainingReport), TrainingError> {
    let dim = frames.first().map_or(0, |f| f.dim);
    let kspec = KmeansOptions {
        k: spec.k,
        ..kmeans.clone()
    }
    .validate()
    .map_err(TrainingError::CodebookOption)?;
    let samples = sample_descriptors(frames, &spec.local, sample_size, kspec.seed());
    Ok(Codebook::train(&samples, dim, &kspec)?)
}

/// An encoder for `spec` on `codebook`; CMD's learned reading and PCA
/// whitening are fitted on `frames`.
pub fn build_encoder(
    spec: &DescriptorSpec,
    codebook: &Codebook,
    frames: &[LocalFeatures<'_>],
    seed: u64,
) -> Result<Encoder, TrainingError> {
    let k = codebook.k();
    let cmd = if spec.kind == DescriptorKind::Cmd && spec.cmd.reading == CmdReading::Learned {
        let probe = Encoder::new(
            *spec,
            codebook.clone(),
            CmdModel::per_frame(spec.cmd, k),
            None,
        );
        let mut ws = EncodeWorkspace::default();
        let mut one = Vec::new();
        let mut all = Vec::with_capacity(frames.len() * k);
        for f in frames {
            probe.mdt(*f, &mut ws, &mut one);
            all.extend_from_slice(&one);
        }
        CmdModel::fit(spec.cmd, k, &all)?
    } else {
        CmdModel::per_frame(spec.cmd, k)
    };
    let raw = Encoder::new(*spec, codebook.clone(), cmd.clone(), None);
    let whitening = match spec.whiten {
        None => None,
        Some(dims) => {
            let len = raw.raw_len();
            let mut ws = EncodeWorkspace::default();
            let mut one = Vec::new();
            let mut all = Vec::with_capacity(frames.len() * len);
            for f in frames {
                raw.encode_raw(*f, &mut ws, &mut one);
                all.extend_from_slice(&one);
            }
            Some(Whitening::fit(&all, len, dims, DEFAULT_REGULARISER, seed)?)
        }
    };
    Ok(Encoder::new(*spec, codebook.clone(), cmd, whitening))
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
        let s1 = sample_descriptors(&frames, &local, 7, 3);
        let s2 = sample_descriptors(&frames, &local, 7, 3);
        assert_eq!(s1, s2);
        assert_eq!(s1.len(), 14);
        for pair in s1.chunks(2) {
            // Rows stay intact: (2i, 2i+1) pairs from either frame.
            assert_eq!(pair[1], pair[0] + 1.0);
            assert_eq!(pair[0] as i32 % 2, 0);
        }
        assert_eq!(sample_descriptors(&frames, &local, 100, 3).len(), 50);
    }
}
