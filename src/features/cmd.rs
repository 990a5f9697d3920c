//! CMD, the paper's "covariance of the minimum distance" (Eq. 5-6, Fig. 1),
//! and how its loose equations are read here.
//!
//! The paper, for a frame's MDT vector `d` (length `K`), split into parts of
//! `n` values (Fig. 1, "n = better division(sb)"):
//!
//! ```text
//! (5)  cov(d) = 1/Sb · d · d'
//! (6)  cf = d × Ev × diag( sqrt(1 / (diag(Er) + 0.1)) × Ev ) × e^(mean(d)+std(d)) / (mean(d)·std(d))
//! ```
//!
//! with `Er`, `Ev` the eigenvalues and eigenvectors of the covariance.
//! Read literally, (6) projects `d` on `Ev`, divides by `sqrt(λ + 0.1)`, and
//! rotates back: a regularised **ZCA whitening** `W = Ev · diag((λ+ε)^-½) · Ev'`
//! with `ε = 0.1`, followed by a scalar gain. The one open question is *whose*
//! covariance, and there are two well-defined answers:
//!
//! - [`CmdReading::PerFrame`], the literal one: the covariance of one part
//!   `d_k` of one frame, `C = d_k d_k' / n`, is rank one. Its eigenvectors are
//!   not unique (any basis of the null space will do), so the projection
//!   alone (`d × Ev`, PCA whitening) is undefined; but the ZCA matrix `W` is
//!   a matrix function of `C` and therefore unique: `W = (λ₁+ε)^-½ u u' +
//!   ε^-½ (I - u u')` with `u = d_k/|d_k|`, `λ₁ = |d_k|²/n`. Since `d_k` lies
//!   along `u`, `d_k W = d_k / sqrt(|d_k|²/n + ε)`. Each part is rescaled,
//!   not rotated:
//!   `cf_k = d_k · (|d_k|²/n + ε)^-½ · e^(μ_k+σ_k)/(μ_k σ_k)`.
//!   With a single part the whole vector is scaled by one number and Pearson
//!   correlation (Eq. 7) cannot tell CMD from MDT (a unit test proves it):
//!   the sub-parts of Fig. 1 are what make CMD differ from MDT.
//! - [`CmdReading::Learned`]: the covariance of each part estimated over the
//!   enrolled (gallery) frames, full rank, so Eq. 6 is an ordinary
//!   regularised ZCA whitening per block of `n` centroids (a block-diagonal
//!   approximation of whitening the whole vector; Fig. 1's speed-up):
//!   `cf_k = (d_k - mean_k) W_k · gain`. `ε` is relative to the block's mean
//!   eigenvalue (`ε = 0.1 · tr(C_k)/n`), because an absolute 0.1 would dwarf
//!   the variances of MDT values (about 1e-3 for unit-norm SIFT) and leave the
//!   transform an identity.
//!
//! `mean` and `std` in the gain are taken over the part (MATLAB's `std`, with
//! `n - 1`); the gain is optional ([`CmdGain`]) so its effect is measurable.
//! Measured (floor top-1, source split, k-NN, README "CMD: which reading"):
//! the literal reading 19.0 % (below MDT's 26.8 %), 27.4 % without the
//! per-part gain (parts of 13: 17.2 %, of 52: 25.6 %); the learned
//! reading 36.7 % (37.4 % without the gain), above MDT and HBOF as the paper
//! reports. `cmd` therefore means the learned reading with the printed gain
//! and parts of 20; the literal one stays selectable (`--cmd-reading`).
//!
//! Invariants: [`CmdModel::apply`] writes exactly `K` finite values; the
//! whitening matrices are symmetric and positive definite.

use nalgebra::{DMatrix, SymmetricEigen};

use crate::options::InvalidValue;

/// The paper's regulariser in Eq. 6.
pub const PAPER_EPSILON: f32 = 0.1;
/// Part length: 20 divides K = 260 into 13 parts (Fig. 1's "better division":
/// a divisor near sqrt(K), balancing the parts' size against their number).
pub const DEFAULT_PART_LEN: usize = 20;
/// Smallest mean·std the gain divides by: guards flat parts.
const MIN_GAIN_DENOMINATOR: f32 = 1e-6;

/// Whose covariance Eq. 5 takes (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdReading {
    PerFrame,
    Learned,
}

/// The scalar factor of Eq. 6.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdGain {
    /// `e^(mean+std) / (mean·std)` per part, as printed.
    Paper,
    /// No gain: isolates the whitening.
    None,
}

/// CMD settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmdSpec {
    pub reading: CmdReading,
    pub part_len: usize,
    pub epsilon: f32,
    pub gain: CmdGain,
}

impl Default for CmdSpec {
    fn default() -> Self {
        CmdSpec {
            // Measured: 36.7 % floor top-1 against 19.0 % for the literal
            // reading (README, "CMD: which reading").
            reading: CmdReading::Learned,
            part_len: DEFAULT_PART_LEN,
            epsilon: PAPER_EPSILON,
            gain: CmdGain::Paper,
        }
    }
}

impl CmdSpec {
    pub fn validate(&self, k: usize) -> Result<(), InvalidValue> {
        if self.part_len < 2 || self.part_len > k {
            return Err(InvalidValue::new(
                "part_len",
                format!(
                    "is {}, must be in 2..={k} (the codebook size)",
                    self.part_len
                ),
            ));
        }
        if !(self.epsilon > 0.0 && self.epsilon.is_finite()) {
            return Err(InvalidValue::new(
                "epsilon",
                format!("is {}, must be a positive number", self.epsilon),
            ));
        }
        Ok(())
    }
}

/// One part's learned whitening.
#[derive(Debug, Clone, PartialEq)]
pub struct CmdBlock {
    pub mean: Vec<f32>,
    /// Row-major `n x n`, symmetric.
    pub whitening: Vec<f32>,
}

/// CMD ready to apply: the spec plus, for the learned reading, one block per part.
#[derive(Debug, Clone, PartialEq)]
pub struct CmdModel {
    spec: CmdSpec,
    k: usize,
    blocks: Vec<CmdBlock>,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CmdError {
    #[error("learning CMD needs at least 2 training frames, got {0}")]
    TooFewFrames(usize),
    #[error("CMD model has {got} blocks where part length {part_len} over K = {k} needs {want}")]
    BlockCount {
        got: usize,
        want: usize,
        part_len: usize,
        k: usize,
    },
    #[error("CMD block {index} has the wrong size")]
    BlockShape { index: usize },
}

impl CmdModel {
    /// The literal per-frame reading: nothing to learn.
    pub fn per_frame(spec: CmdSpec, k: usize) -> CmdModel {
        CmdModel {
            spec: CmdSpec {
                reading: CmdReading::PerFrame,
                ..spec
            },
            k,
            blocks: Vec::new(),
        }
    }

    /// Fit the learned reading on MDT vectors of training frames (row-major,
    /// `k` per row). With `spec.reading == PerFrame` nothing is fitted.
    pub fn fit(spec: CmdSpec, k: usize, mdt: &[f32]) -> Result<CmdModel, CmdError> {
        if spec.reading == CmdReading::PerFrame {
            return Ok(CmdModel::per_frame(spec, k));
        }
        let n = mdt.len() / k;
        if n < 2 {
            return Err(CmdError::TooFewFrames(n));
        }
        let blocks = part_ranges(k, spec.part_len)
            .map(|(lo, hi)| fit_block(mdt, k, lo, hi, spec.epsilon))
            .collect();
        Ok(CmdModel { spec, k, blocks })
    }

    /// Rebuild a model read from a file, checking its shape.
    pub fn from_parts(
        spec: CmdSpec,
        k: usize,
        blocks: Vec<CmdBlock>,
    ) -> Result<CmdModel, CmdError> {
        if spec.reading == CmdReading::PerFrame {
            return Ok(CmdModel::per_frame(spec, k));
        }
        let want = part_ranges(k, spec.part_len).count();
        if blocks.len() != want {
            return Err(CmdError::BlockCount {
                got: blocks.len(),
                want,
                part_len: spec.part_len,
                k,
            });
        }
        for (index, ((lo, hi), b)) in part_ranges(k, spec.part_len).zip(&blocks).enumerate() {
            let n = hi - lo;
            if b.mean.len() != n || b.whitening.len() != n * n {
                return Err(CmdError::BlockShape { index });
            }
        }
        Ok(CmdModel { spec, k, blocks })
    }

    pub fn spec(&self) -> &CmdSpec {
        &self.spec
    }

    pub fn blocks(&self) -> &[CmdBlock] {
        &self.blocks
    }

    /// CMD of one MDT vector (`d.len() == k`) into `out`.
    pub fn apply(&self, d: &[f32], out: &mut [f32]) {
        debug_assert_eq!(d.len(), self.k);
        for (b, (lo, hi)) in part_ranges(self.k, self.spec.part_len).enumerate() {
            let part = &d[lo..hi];
            let gain = match self.spec.gain {
                CmdGain::Paper => paper_gain(part),
                CmdGain::None => 1.0,
            };
            let dst = &mut out[lo..hi];
            match self.blocks.get(b) {
                None => {
                    let n = part.len() as f32;
                    let energy: f32 = part.iter().map(|v| v * v).sum::<f32>() / n;
                    let scale = gain / (energy + self.spec.epsilon).sqrt();
                    for (o, &v) in dst.iter_mut().zip(part) {
                        *o = v * scale;
                    }
                }
                Some(block) => {
                    let n = part.len();
                    for (r, o) in dst.iter_mut().enumerate() {
                        let w = &block.whitening[r * n..(r + 1) * n];
                        let s: f32 = part
                            .iter()
                            .zip(&block.mean)
                            .zip(w)
                            .map(|((v, m), w)| (v - m) * w)
                            .sum();
                        *o = s * gain;
                    }
                }
            }
        }
        for o in out.iter_mut() {
            if !o.is_finite() {
                *o = 0.0;
            }
        }
    }
}

/// `[lo, hi)` of each part; the last part is shorter when `n` does not divide `k`.
fn part_ranges(k: usize, n: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..k)
        .step_by(n.max(1))
        .map(move |lo| (lo, (lo + n).min(k)))
}

/// `e^(μ+σ) / (μσ)` over one part (sample standard deviation).
fn paper_gain(part: &[f32]) -> f32 {
    let n = part.len() as f32;
    let mean = part.iter().sum::<f32>() / n;
    let var = part.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / (n - 1.0).max(1.0);
    let std = var.sqrt();
    (mean + std).exp() / (mean * std).max(MIN_GAIN_DENOMINATOR)
}

/// Regularised ZCA of columns `lo..hi` over the rows of `mdt`.
fn fit_block(mdt: &[f32], k: usize, lo: usize, hi: usize, epsilon: f32) -> CmdBlock {
    let n = hi - lo;
    let rows = mdt.len() / k;
    let mut mean = vec![0f64; n];
    for r in mdt.chunks_exact(k) {
        for (m, &v) in mean.iter_mut().zip(&r[lo..hi]) {
            *m += f64::from(v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows as f64);
    let mut cov = DMatrix::<f64>::zeros(n, n);
    for r in mdt.chunks_exact(k) {
        let c: Vec<f64> = r[lo..hi]
            .iter()
            .zip(&mean)
            .map(|(&v, m)| f64::from(v) - m)
            .collect();
        for i in 0..n {
            for j in i..n {
                cov[(i, j)] += c[i] * c[j];
            }
        }
    }
    for i in 0..n {
        for j in i..n {
            let v = cov[(i, j)] / (rows - 1) as f64;
            cov[(i, j)] = v;
            cov[(j, i)] = v;
        }
    }
    let eps = f64::from(epsilon) * (cov.trace() / n as f64).max(f64::MIN_POSITIVE);
    let eig = SymmetricEigen::new(cov);
    let inv_sqrt =
        DMatrix::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / (l.max(0.0) + eps).sqrt()));
    let w = &eig.eigenvectors * inv_sqrt * eig.eigenvectors.transpose();
    let mut whitening = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            // Average the two triangles: exact symmetry despite rounding.
            whitening.push(((w[(i, j)] + w[(j, i)]) * 0.5) as f32);
        }
    }
    CmdBlock {
        mean: mean.iter().map(|&m| m as f32).collect(),
        whitening,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognizer::matcher::pearson;
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};

    fn apply(model: &CmdModel, d: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; d.len()];
        model.apply(d, &mut out);
        out
    }

    fn whole(reading: CmdReading, gain: CmdGain, k: usize) -> CmdSpec {
        CmdSpec {
            reading,
            part_len: k,
            epsilon: PAPER_EPSILON,
            gain,
        }
    }

    #[test]
    fn rank_one_zca_is_a_rescaling_of_each_part() {
        let d = [0.3f32, 0.4, 0.5, 0.2, 0.9, 0.1];
        let spec = CmdSpec {
            part_len: 3,
            gain: CmdGain::None,
            ..CmdSpec::default()
        };
        let cf = apply(&CmdModel::per_frame(spec, 6), &d);
        for (part, got) in d.chunks(3).zip(cf.chunks(3)) {
            let energy: f32 = part.iter().map(|v| v * v).sum::<f32>() / 3.0;
            let s = 1.0 / (energy + 0.1).sqrt();
            for (v, g) in part.iter().zip(got) {
                assert!((v * s - g).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn rank_one_zca_matches_the_explicit_matrix() {
        // Build W = Ev diag((λ+ε)^-½) Ev' for C = d d'/n with nalgebra, any
        // eigenbasis it picks, and compare with the closed form.
        let d = [0.3f64, 0.4, 0.5, 0.2];
        let v = nalgebra::DVector::from_row_slice(&d);
        let c = &v * v.transpose() / 4.0;
        let eig = SymmetricEigen::new(c);
        let w = &eig.eigenvectors
            * DMatrix::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / (l.max(0.0) + 0.1).sqrt()))
            * eig.eigenvectors.transpose();
        let explicit = v.transpose() * w;
        let spec = CmdSpec {
            part_len: 4,
            gain: CmdGain::None,
            ..CmdSpec::default()
        };
        let df: Vec<f32> = d.iter().map(|&x| x as f32).collect();
        let closed = apply(&CmdModel::per_frame(spec, 4), &df);
        for (e, c) in explicit.iter().zip(&closed) {
            assert!((*e as f32 - c).abs() < 1e-5, "{explicit} vs {closed:?}");
        }
    }

    #[test]
    fn learned_whitening_is_symmetric_positive_definite_and_whitens() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let k = 6;
        let rows: Vec<f32> = (0..500)
            .flat_map(|_| {
                let a: f32 = rng.random();
                let b: f32 = rng.random();
                vec![a, a + 0.1 * b, b, 0.5 * a + b, a - b, 2.0 * b]
            })
            .collect();
        let spec = CmdSpec {
            reading: CmdReading::Learned,
            part_len: 3,
            gain: CmdGain::None,
            ..CmdSpec::default()
        };
        let model = CmdModel::fit(spec, k, &rows).unwrap();
        for b in model.blocks() {
            let w = DMatrix::from_row_slice(
                3,
                3,
                &b.whitening
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect::<Vec<_>>(),
            );
            assert!((&w - w.transpose()).abs().max() < 1e-6);
            assert!(SymmetricEigen::new(w).eigenvalues.iter().all(|&l| l > 0.0));
        }
        // Whitened training data has a covariance close to identity scaled by 1/(1+ε-ish).
        let out: Vec<Vec<f32>> = rows.chunks(k).map(|r| apply(&model, r)).collect();
        let var0: f32 = out.iter().map(|o| o[0] * o[0]).sum::<f32>() / out.len() as f32;
        assert!(var0 > 0.3 && var0 < 1.1, "{var0}");
    }

    #[test]
    fn wrong_block_count_is_rejected() {
        let spec = CmdSpec {
            reading: CmdReading::Learned,
            part_len: 3,
            ..CmdSpec::default()
        };
        assert!(matches!(
            CmdModel::from_parts(spec, 6, vec![]),
            Err(CmdError::BlockCount {
                got: 0,
                want: 2,
                ..
            })
        ));
    }

    #[test]
    fn part_length_is_validated() {
        let spec = CmdSpec {
            part_len: 1,
            ..CmdSpec::default()
        };
        assert_eq!(spec.validate(260).unwrap_err().key, "part_len");
    }

    proptest! {
        /// With one part, literal CMD is MDT times a positive scalar, so
        /// Pearson correlation is the same for CMD and MDT.
        #[test]
        fn single_part_per_frame_cmd_correlates_like_mdt(
            a in proptest::collection::vec(0.05f32..1.4, 12),
            b in proptest::collection::vec(0.05f32..1.4, 12),
        ) {
            let model = CmdModel::per_frame(whole(CmdReading::PerFrame, CmdGain::Paper, 12), 12);
            let (ca, cb) = (apply(&model, &a), apply(&model, &b));
            prop_assert!((pearson(&ca, &cb) - pearson(&a, &b)).abs() < 1e-4);
        }

        #[test]
        fn output_is_finite_and_full_length(
            d in proptest::collection::vec(0.0f32..2.0, 26),
            part_len in 2usize..26,
        ) {
            let spec = CmdSpec { part_len, ..CmdSpec::default() };
            let out = apply(&CmdModel::per_frame(spec, 26), &d);
            prop_assert_eq!(out.len(), 26);
            prop_assert!(out.iter().all(|v| v.is_finite()));
        }
    }
}
