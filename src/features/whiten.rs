//! PCA whitening of frame descriptors (Jégou & Chum, "Negative evidence and
//! co-occurrences in image retrieval", ECCV 2012): project on the top `D`
//! principal directions of the enrolled frames, divide each by the square
//! root of its (regularised) variance, then L2-normalise.
//!
//! Whitening down-weights the directions that every frame of a building
//! shares (the floors of a tower repeat one layout) and so lets the rarer,
//! distinctive ones decide the correlation.
//!
//! The principal directions come from a randomized range finder with power
//! iterations (Halko, Martinsson & Tropp, SIAM Review 2011, Alg. 4.4): every
//! large product is one SGEMM, so even 10^5-dimensional VLADs of a few
//! thousand frames train in seconds. The orthonormalisations use Cholesky QR
//! applied twice, stable for the well-conditioned bases the power iteration
//! produces.
//!
//! The projection is stored as int8, one scale per row, and applied in
//! integers ([`super::quantised`]): 4x smaller than f32 (the default model's
//! 33.5 MB become 8.4 MB) and 2-3x faster per frame, with the same bits on
//! every CPU. Quantising is a fixed change of the learned linear map, applied
//! alike to enrolled frames and queries, and measured to keep the accuracy
//! (README, "Cost"). Models written before keep their f32 projection exactly.
//!
//! Invariants: `apply` writes exactly `dims` finite values of unit L2 norm
//! (or zeros for a zero input); no I/O, no threads.

use nalgebra::{DMatrix, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::gemm::{Matrix, product};
use super::kernels::dot;
use super::quantised::{QuantisedQuery, QuantisedRows};

/// Extra random directions beyond `dims` (Halko et al. suggest 5-10; more
/// costs little and tightens the smaller components).
const OVERSAMPLING: usize = 16;
/// Power iterations: the spectrum of descriptor covariances decays slowly.
const POWER_ITERATIONS: usize = 3;
/// Variance regulariser, relative to the mean kept variance: keeps the
/// smallest kept directions from amplifying noise.
pub const DEFAULT_REGULARISER: f64 = 0.1;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WhitenError {
    #[error(
        "PCA to {dims} dimensions needs more than {dims} training frames, got {frames}: train on more frames, or choose a descriptor with fewer whitened dimensions (e.g. +pca{})",
        (frames.saturating_sub(1)).next_power_of_two() / 2
    )]
    TooFewFrames { dims: usize, frames: usize },
    #[error("PCA to {dims} dimensions of {len}-dimensional descriptors")]
    TooManyDims { dims: usize, len: usize },
    #[error("whitening of the wrong shape: {0}")]
    Shape(String),
}

/// A learned whitening: `y = P (x - mean)`, then `y / |y|`.
#[derive(Debug, Clone, PartialEq)]
pub struct Whitening {
    input: usize,
    mean: Vec<f32>,
    /// `dims x input`, row-major, rows already divided by sqrt(variance + reg).
    projection: Projection,
    /// Variance of each kept direction (descending).
    variances: Vec<f32>,
    /// `P mean`, so applying is one dot product per output.
    offset: Vec<f32>,
}

/// How the projection is held: int8 rows for every model trained now, f32
/// for a model file written before int8 (read and applied as it was).
#[derive(Debug, Clone, PartialEq)]
pub enum Projection {
    F32(Vec<f32>),
    Int8(QuantisedRows<i8>),
}

impl Projection {
    /// Bytes the projection takes in memory (and, near enough, on disk).
    pub fn bytes(&self) -> usize {
        match self {
            Projection::F32(p) => p.len() * 4,
            Projection::Int8(q) => q.bytes(),
        }
    }
}

impl Whitening {
    /// Learn from `rows` (row-major, `input` values per frame). The rows
    /// are taken, and centred in place: training holds one copy of them.
    pub fn fit(
        mut rows: Vec<f32>,
        input: usize,
        dims: usize,
        regulariser: f64,
        seed: u64,
    ) -> Result<Whitening, WhitenError> {
        let n = rows.len() / input.max(1);
        if dims >= n {
            return Err(WhitenError::TooFewFrames { dims, frames: n });
        }
        if dims > input {
            return Err(WhitenError::TooManyDims { dims, len: input });
        }
        let mut mean = vec![0f64; input];
        for r in rows.chunks_exact(input) {
            for (m, &v) in mean.iter_mut().zip(r) {
                *m += f64::from(v);
            }
        }
        let mean: Vec<f32> = mean.iter().map(|m| (m / n as f64) as f32).collect();
        for r in rows.chunks_exact_mut(input) {
            for (v, m) in r.iter_mut().zip(&mean) {
                *v -= m;
            }
        }
        let x = rows;
        let l = (dims + OVERSAMPLING).min(n).min(input);
        // Range finder on the row space: Z (input x l) spans the top
        // principal directions after the power iterations.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let omega: Vec<f32> = (0..input * l)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let xm = Matrix::row_major(&x, n, input);
        let mut y = product(xm, Matrix::row_major(&omega, input, l)); // n x l
        drop(omega);
        orthonormalise(&mut y, n, l);
        let mut z = Vec::new();
        for _ in 0..POWER_ITERATIONS {
            z = product(xm.t(), Matrix::row_major(&y, n, l)); // input x l
            orthonormalise(&mut z, input, l);
            y = product(xm, Matrix::row_major(&z, input, l)); // n x l
            orthonormalise(&mut y, n, l);
        }
        let _ = z;
        // B = Y^T X (l x input); the eigenvectors of B B^T give the top
        // directions V = B^T U / sigma.
        let b = product(Matrix::row_major(&y, n, l).t(), xm); // l x input
        let bm = Matrix::row_major(&b, l, input);
        let bbt = product(bm, bm.t()); // l x l
        let m = DMatrix::from_fn(l, l, |i, j| {
            f64::from(bbt[i * l + j] + bbt[j * l + i]) * 0.5
        });
        let eig = SymmetricEigen::new(m);
        let mut order: Vec<usize> = (0..l).collect();
        order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]));
        let kept: Vec<usize> = order.into_iter().take(dims).collect();
        let variances: Vec<f64> = kept
            .iter()
            .map(|&i| eig.eigenvalues[i].max(0.0) / (n - 1) as f64)
            .collect();
        let reg = regulariser * variances.iter().sum::<f64>() / dims as f64;
        let mut projection = vec![0f32; dims * input];
        for (row, &i) in kept.iter().enumerate() {
            let sigma = eig.eigenvalues[i].max(0.0).sqrt();
            let scale = if sigma > 0.0 {
                1.0 / (sigma * (variances[row] + reg).sqrt())
            } else {
                0.0
            };
            let dst = &mut projection[row * input..(row + 1) * input];
            for (t, u) in (0..l).map(|t| (t, eig.eigenvectors[(t, i)])) {
                let brow = &b[t * input..(t + 1) * input];
                let w = (u * scale) as f32;
                for (d, &bv) in dst.iter_mut().zip(brow) {
                    *d += w * bv;
                }
            }
        }
        let projection = Projection::Int8(QuantisedRows::quantise(&projection, input));
        Ok(Whitening::assemble(
            mean,
            projection,
            variances.iter().map(|&v| v as f32).collect(),
        ))
    }

    fn assemble(mean: Vec<f32>, projection: Projection, variances: Vec<f32>) -> Whitening {
        let input = mean.len();
        let offset = match &projection {
            Projection::F32(p) => p.chunks_exact(input).map(|p| dot(p, &mean)).collect(),
            Projection::Int8(q) => q.dot_f32(&mean),
        };
        Whitening {
            input,
            mean,
            projection,
            variances,
            offset,
        }
    }

    /// [`Whitening::from_parts`] with `P mean` as stored beside them (an
    /// int8 model's file holds it: computing it reads every value of the
    /// projection, the slowest step of loading a site).
    pub fn from_stored_parts(
        mean: Vec<f32>,
        projection: Projection,
        variances: Vec<f32>,
        offset: Vec<f32>,
    ) -> Result<Whitening, WhitenError> {
        if offset.len() != variances.len() || offset.iter().any(|v| !v.is_finite()) {
            return Err(WhitenError::Shape(format!(
                "{} offsets for {} dimensions",
                offset.len(),
                variances.len()
            )));
        }
        let input = mean.len();
        Whitening::check_parts(&mean, &projection, &variances)?;
        Ok(Whitening {
            input,
            mean,
            projection,
            variances,
            offset,
        })
    }

    /// Rebuild from stored parts, checking their shapes.
    pub fn from_parts(
        mean: Vec<f32>,
        projection: Projection,
        variances: Vec<f32>,
    ) -> Result<Whitening, WhitenError> {
        Whitening::check_parts(&mean, &projection, &variances)?;
        Ok(Whitening::assemble(mean, projection, variances))
    }

    fn check_parts(
        mean: &[f32],
        projection: &Projection,
        variances: &[f32],
    ) -> Result<(), WhitenError> {
        let input = mean.len();
        let dims = variances.len();
        let (values, cols) = match projection {
            Projection::F32(p) => (p.len(), input),
            Projection::Int8(q) => (q.values().len(), q.cols()),
        };
        if input == 0 || dims == 0 || cols != input || values != input * dims {
            return Err(WhitenError::Shape(format!(
                "mean {input}, variances {dims}, projection of {values} values in rows of {cols}"
            )));
        }
        let finite_projection = match projection {
            Projection::F32(p) => p.iter().all(|v| v.is_finite()),
            Projection::Int8(q) => q.scales().iter().all(|v| v.is_finite()),
        };
        if !finite_projection || mean.iter().chain(variances).any(|v| !v.is_finite()) {
            return Err(WhitenError::Shape("non-finite values".into()));
        }
        Ok(())
    }

    pub fn dims(&self) -> usize {
        self.variances.len()
    }

    pub fn input_len(&self) -> usize {
        self.input
    }

    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    pub fn projection(&self) -> &Projection {
        &self.projection
    }

    pub fn variances(&self) -> &[f32] {
        &self.variances
    }

    /// `P mean`, subtracted from every projection.
    pub fn offset(&self) -> &[f32] {
        &self.offset
    }

    /// Whiten one descriptor into `out` (`dims` values, unit L2 or zero);
    /// `query` is scratch for the int8 projection.
    pub fn apply(&self, x: &[f32], query: &mut QuantisedQuery, out: &mut Vec<f32>) {
        out.clear();
        if x.len() != self.input || x.iter().all(|&v| v == 0.0) {
            out.resize(self.dims(), 0.0);
            return;
        }
        // P (x - mean) = P x - P mean; P mean is folded into `offset`.
        match &self.projection {
            Projection::F32(p) => out.extend(
                p.chunks_exact(self.input)
                    .zip(&self.offset)
                    .map(|(p, o)| dot(p, x) - o),
            ),
            Projection::Int8(q) => {
                q.dot_query(x, query, out);
                out.iter_mut().zip(&self.offset).for_each(|(v, o)| *v -= o);
            }
        }
        let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 && norm.is_finite() {
            out.iter_mut().for_each(|v| *v /= norm);
        } else {
            out.iter_mut().for_each(|v| *v = 0.0);
        }
    }
}

/// Orthonormalise the `cols` columns of the row-major `rows x cols` matrix
/// in place, through the eigen-decomposition of its Gram matrix
/// (`Q <- Q V diag(λ^-½)`), twice for accuracy. Directions whose Gram
/// eigenvalue is negligible (the data has lower rank than `cols`) are zeroed
/// instead of amplified, which is what keeps the power iteration bounded.
fn orthonormalise(q: &mut [f32], rows: usize, cols: usize) {
    for _ in 0..2 {
        let qm = Matrix::row_major(q, rows, cols);
        let g = product(qm.t(), qm); // cols x cols
        let gm = DMatrix::from_fn(cols, cols, |i, j| {
            f64::from(g[i * cols + j] + g[j * cols + i]) * 0.5
        });
        let eig = SymmetricEigen::new(gm);
        let top = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
        let floor = top * 1e-10;
        let mut m = vec![0f32; cols * cols];
        for j in 0..cols {
            let l = eig.eigenvalues[j];
            if l > floor && l > 0.0 {
                let s = 1.0 / l.sqrt();
                for i in 0..cols {
                    m[i * cols + j] = (eig.eigenvectors[(i, j)] * s) as f32;
                }
            }
        }
        let out = product(
            Matrix::row_major(q, rows, cols),
            Matrix::row_major(&m, cols, cols),
        );
        q.copy_from_slice(&out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    /// Data with variances 9, 4, 1 along three orthogonal directions in 6-D.
    fn data(n: usize) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dirs = [
            [1.0f32, 1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 1.0],
        ];
        let sd = [3.0f32, 2.0, 1.0];
        let mut out = Vec::new();
        for _ in 0..n {
            let mut row = [5.0f32; 6];
            for (d, s) in dirs.iter().zip(sd) {
                let z: f32 = StandardNormal.sample(&mut rng);
                for (r, v) in row.iter_mut().zip(d) {
                    *r += z * s * v / 2f32.sqrt();
                }
            }
            row[0] += rng.random::<f32>() * 1e-3;
            out.extend_from_slice(&row);
        }
        out
    }

    #[test]
    fn finds_the_principal_variances() {
        let w = Whitening::fit(data(4000), 6, 3, 0.0, 7).unwrap();
        let v = w.variances();
        for (got, want) in v.iter().zip([9.0, 4.0, 1.0]) {
            assert!((got - want).abs() / want < 0.1, "{v:?}");
        }
    }

    #[test]
    fn whitened_training_data_is_decorrelated_with_unit_norm_rows() {
        let x = data(3000);
        let w = Whitening::fit(x.clone(), 6, 3, 0.0, 7).unwrap();
        let mut out = Vec::new();
        let mut cov = [[0f64; 3]; 3];
        let mut raw = Vec::new();
        let mut query = QuantisedQuery::default();
        let Projection::Int8(projection) = w.projection() else {
            panic!("a fitted whitening is int8");
        };
        let rows: Vec<Vec<f32>> = (0..3).map(|r| projection.row(r)).collect();
        for r in x.chunks_exact(6) {
            w.apply(r, &mut query, &mut out);
            let n: f32 = out.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4);
            // Un-normalised projection for the covariance check.
            raw.clear();
            raw.extend(rows.iter().map(|p| {
                p.iter()
                    .zip(r)
                    .zip(w.mean())
                    .map(|((a, b), m)| a * (b - m))
                    .sum::<f32>()
            }));
            for i in 0..3 {
                for j in 0..3 {
                    cov[i][j] += f64::from(raw[i] * raw[j]) / 3000.0;
                }
            }
        }
        for (i, row) in cov.iter().enumerate() {
            for (j, &c) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((c - want).abs() < 0.1, "{cov:?}");
            }
        }
    }

    #[test]
    fn too_few_frames_is_an_error() {
        assert_eq!(
            Whitening::fit(data(3), 6, 3, 0.1, 0).unwrap_err(),
            WhitenError::TooFewFrames { dims: 3, frames: 3 }
        );
    }

    #[test]
    fn parts_round_trip_and_shape_is_checked() {
        let w = Whitening::fit(data(100), 6, 2, 0.1, 0).unwrap();
        let back = Whitening::from_parts(
            w.mean().to_vec(),
            w.projection().clone(),
            w.variances().to_vec(),
        )
        .unwrap();
        assert_eq!(back, w);
        let stored = Whitening::from_stored_parts(
            w.mean().to_vec(),
            w.projection().clone(),
            w.variances().to_vec(),
            w.offset().to_vec(),
        )
        .unwrap();
        assert_eq!(stored, w);
        let offsets = vec![0.0; 3];
        let parts = (
            w.mean().to_vec(),
            w.projection().clone(),
            w.variances().to_vec(),
        );
        assert!(Whitening::from_stored_parts(parts.0, parts.1, parts.2, offsets).is_err());
        let short = Projection::F32(vec![0.0; 5]);
        assert!(Whitening::from_parts(vec![0.0; 6], short, vec![1.0]).is_err());
        let wide = Projection::Int8(QuantisedRows::quantise(&[1.0; 7], 7));
        assert!(Whitening::from_parts(vec![0.0; 6], wide, vec![1.0]).is_err());
    }

    #[test]
    fn int8_projection_whitens_like_its_f32_values() {
        // The same rows held as f32 (how a model written before int8 is
        // read) whiten alike: only the query's i16 rounding differs.
        let x = data(500);
        let w = Whitening::fit(x.clone(), 6, 3, 0.1, 7).unwrap();
        let Projection::Int8(q) = w.projection() else {
            panic!("a fitted whitening is int8");
        };
        let rows: Vec<f32> = (0..3).flat_map(|r| q.row(r)).collect();
        let f32_whitening = Whitening::from_parts(
            w.mean().to_vec(),
            Projection::F32(rows),
            w.variances().to_vec(),
        )
        .unwrap();
        let (mut a, mut b, mut query) = (Vec::new(), Vec::new(), QuantisedQuery::default());
        for r in x.chunks_exact(6).take(50) {
            w.apply(r, &mut query, &mut a);
            f32_whitening.apply(r, &mut query, &mut b);
            for (u, v) in a.iter().zip(&b) {
                assert!((u - v).abs() < 1e-3, "{a:?} vs {b:?}");
            }
        }
    }
}
