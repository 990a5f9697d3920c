//! The visual codebook: k-means (the paper's Eq. 1 with p = 2) over a sample
//! of dense SIFT descriptors, seeded with k-means++.
//!
//! Eq. 1, `KCL(K) = sum_i min_j ||f_i - x'_j||^2`, is minimised by Lloyd's
//! iterations from a k-means++ start (Arthur & Vassilvitskii 2007), as
//! VLFeat's `vl_kmeans` does with `Initialization = plusplus`.
//!
//! Invariants:
//! - Determinism across machines: for the same samples, `k` and seed, training
//!   gives bit-identical centroids on x86-64 and aarch64. Random draws come
//!   from ChaCha8 (a portable, specified generator), and every sum the
//!   training takes runs in a fixed order of IEEE operations: Rust never fuses
//!   a multiply and an add on its own, and [`squared_distance`] splits a
//!   vector into a fixed number of lanes whatever SIMD the CPU has. (The
//!   per-frame encoder may use a faster BLAS kernel: its results are compared
//!   on one machine only.)
//! - Every centroid index handed out is `< k`; a codebook never has empty or
//!   non-finite centroids.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::gemm::{Matrix, sgemm};
use crate::options::InvalidValue;

/// The paper's codebook size ("cluster number 260").
pub const DEFAULT_K: usize = 260;
/// Lloyd iterations at most; k-means on SIFT converges well before this.
pub const DEFAULT_MAX_ITERATIONS: usize = 50;
/// Stop when fewer than this fraction of samples change cluster in an iteration.
pub const DEFAULT_CONVERGENCE: f64 = 1e-3;
/// Descriptors sampled for training: ~400 per cluster at K = 260, plenty for
/// stable centroids while keeping training to seconds.
pub const DEFAULT_SAMPLE: usize = 100_000;

/// k-means settings before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct KmeansOptions {
    pub k: usize,
    pub max_iterations: usize,
    pub convergence: f64,
    pub seed: u64,
}

impl Default for KmeansOptions {
    fn default() -> Self {
        KmeansOptions {
            k: DEFAULT_K,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            convergence: DEFAULT_CONVERGENCE,
            seed: 0,
        }
    }
}

/// Validated k-means settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KmeansSpec {
    k: usize,
    max_iterations: usize,
    convergence: f64,
    seed: u64,
}

impl KmeansOptions {
    pub fn validate(&self) -> Result<KmeansSpec, InvalidValue> {
        if !(2..=65_536).contains(&self.k) {
            return Err(InvalidValue::new(
                "k",
                format!("is {}, must be in 2..=65536", self.k),
            ));
        }
        if self.max_iterations == 0 {
            return Err(InvalidValue::new("max_iterations", "must be at least 1"));
        }
        if !(0.0..1.0).contains(&self.convergence) {
            return Err(InvalidValue::new(
                "convergence",
                format!("is {}, must be in [0, 1)", self.convergence),
            ));
        }
        Ok(KmeansSpec {
            k: self.k,
            max_iterations: self.max_iterations,
            convergence: self.convergence,
            seed: self.seed,
        })
    }
}

impl KmeansSpec {
    pub fn k(&self) -> usize {
        self.k
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// K centroids of dimension `dim`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Codebook {
    dim: usize,
    centroids: Vec<f32>,
}

/// Why centroids could not form a codebook.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodebookError {
    #[error("codebook of dimension 0")]
    ZeroDimension,
    #[error("{len} centroid values do not divide into rows of {dim}")]
    Ragged { len: usize, dim: usize },
    #[error("codebook needs at least 2 centroids, has {0}")]
    TooFew(usize),
    #[error("centroid {index} has a non-finite value")]
    NonFinite { index: usize },
    #[error("{samples} training descriptors cannot make {k} clusters")]
    TooFewSamples { samples: usize, k: usize },
}

/// What training did, for logs and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingReport {
    pub iterations: usize,
    /// Eq. 1's objective (sum of squared distances) after the last iteration.
    pub objective: f64,
    /// Clusters that went empty and were re-seeded.
    pub reseeded: usize,
}

impl Codebook {
    /// Wrap centroids (row-major, `dim` per row), checking they are usable.
    pub fn from_centroids(dim: usize, centroids: Vec<f32>) -> Result<Codebook, CodebookError> {
        if dim == 0 {
            return Err(CodebookError::ZeroDimension);
        }
        if centroids.len() % dim != 0 {
            return Err(CodebookError::Ragged {
                len: centroids.len(),
                dim,
            });
        }
        let k = centroids.len() / dim;
        if k < 2 {
            return Err(CodebookError::TooFew(k));
        }
        if let Some(i) = centroids.iter().position(|v| !v.is_finite()) {
            return Err(CodebookError::NonFinite { index: i / dim });
        }
        Ok(Codebook { dim, centroids })
    }

    /// Train on `samples` (row-major, `dim` per row) with k-means++ and Lloyd.
    pub fn train(
        samples: &[f32],
        dim: usize,
        spec: &KmeansSpec,
    ) -> Result<(Codebook, TrainingReport), CodebookError> {
        if dim == 0 {
            return Err(CodebookError::ZeroDimension);
        }
        let n = samples.len() / dim;
        if n < spec.k {
            return Err(CodebookError::TooFewSamples {
                samples: n,
                k: spec.k,
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let mut centroids = plus_plus_seeds(samples, dim, spec.k, &mut rng);
        let mut assignment = vec![usize::MAX; n];
        let mut distance = vec![0f32; n];
        let mut report = TrainingReport {
            iterations: 0,
            objective: 0.0,
            reseeded: 0,
        };
        for iteration in 1..=spec.max_iterations {
            let mut changed = 0usize;
            assign_all(samples, dim, &centroids, &mut |i, j, d| {
                if assignment[i] != j {
                    changed += 1;
                    assignment[i] = j;
                }
                distance[i] = d;
            });
            report.iterations = iteration;
            report.objective = distance.iter().map(|&d| f64::from(d)).sum();
            report.reseeded +=
                update_centroids(samples, dim, &assignment, &distance, &mut centroids);
            if (changed as f64) <= spec.convergence * n as f64 {
                break;
            }
        }
        let codebook = Codebook::from_centroids(dim, centroids)?;
        Ok((codebook, report))
    }

    pub fn k(&self) -> usize {
        self.centroids.len() / self.dim
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row-major centroid values.
    pub fn centroids(&self) -> &[f32] {
        &self.centroids
    }

    pub fn centroid(&self, j: usize) -> &[f32] {
        row(&self.centroids, self.dim, j)
    }

    /// Index and squared distance of the centroid nearest to `x`.
    pub fn nearest(&self, x: &[f32]) -> (usize, f32) {
        nearest(&self.centroids, self.dim, x)
    }

    /// 64-bit FNV-1a of the shape and centroid bits: identifies the codebook
    /// in file headers, so descriptors are never compared across codebooks.
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv64::new();
        h.write(&(self.dim as u64).to_le_bytes());
        h.write(&(self.k() as u64).to_le_bytes());
        for v in &self.centroids {
            h.write(&v.to_bits().to_le_bytes());
        }
        h.finish()
    }
}

pub use super::kernels::squared_distance;

fn row(data: &[f32], dim: usize, i: usize) -> &[f32] {
    &data[i * dim..(i + 1) * dim]
}

/// Samples per SGEMM block in [`assign_all`]: bounds the score buffer to a
/// few MB at K = 260.
const ASSIGN_BLOCK: usize = 2048;
/// Candidates whose fast score is within this of the best are re-ranked
/// exactly. SGEMM's rounding on 128-d unit vectors is ~1e-5; 1e-3 leaves two
/// orders of magnitude of margin, so the exact kernel always decides.
const RERANK_MARGIN: f32 = 1e-3;

/// Nearest centroid of every sample, calling `found(i, j, squared distance)`.
///
/// Fast and still bit-reproducible across machines: SGEMM scores every
/// centroid (`|c|^2 - 2 x.c`; its rounding differs between CPUs), then every
/// centroid scoring within [`RERANK_MARGIN`] of the best is compared with the
/// fixed-order [`squared_distance`], which alone picks the winner (ties to
/// the lower index) and gives the distance.
fn assign_all(
    samples: &[f32],
    dim: usize,
    centroids: &[f32],
    found: &mut dyn FnMut(usize, usize, f32),
) {
    let n = samples.len() / dim;
    let k = centroids.len() / dim;
    let c_norms: Vec<f32> = centroids
        .chunks_exact(dim)
        .map(|c| c.iter().map(|v| v * v).sum())
        .collect();
    let mut scores = vec![0f32; ASSIGN_BLOCK.min(n) * k];
    for start in (0..n).step_by(ASSIGN_BLOCK) {
        let rows = ASSIGN_BLOCK.min(n - start);
        let block = &samples[start * dim..(start + rows) * dim];
        // Centroids are k x dim, read transposed as dim x k.
        sgemm(
            -2.0,
            Matrix::row_major(block, rows, dim),
            Matrix::row_major(centroids, k, dim).t(),
            &mut scores[..rows * k],
        );
        for r in 0..rows {
            let srow = &mut scores[r * k..(r + 1) * k];
            for (s, cn) in srow.iter_mut().zip(&c_norms) {
                *s += cn;
            }
            let fast_best = srow.iter().copied().fold(f32::INFINITY, f32::min);
            let x = row(block, dim, r);
            let mut best = (usize::MAX, f32::INFINITY);
            for (j, &s) in srow.iter().enumerate() {
                if s <= fast_best + RERANK_MARGIN {
                    let d = squared_distance(x, row(centroids, dim, j));
                    if d < best.1 || best.0 == usize::MAX {
                        best = (j, d);
                    }
                }
            }
            found(start + r, best.0, best.1);
        }
    }
}

/// Nearest centroid; ties go to the lower index.
fn nearest(centroids: &[f32], dim: usize, x: &[f32]) -> (usize, f32) {
    let mut best = (0, f32::INFINITY);
    for (j, c) in centroids.chunks_exact(dim).enumerate() {
        let d = squared_distance(x, c);
        if d < best.1 {
            best = (j, d);
        }
    }
    best
}

/// k-means++: the first seed uniformly, each next one with probability
/// proportional to its squared distance to the seeds so far.
fn plus_plus_seeds(samples: &[f32], dim: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = samples.len() / dim;
    let mut centroids = Vec::with_capacity(k * dim);
    let first = rng.random_range(0..n);
    centroids.extend_from_slice(row(samples, dim, first));
    let mut min_d: Vec<f32> = (0..n)
        .map(|i| squared_distance(row(samples, dim, i), row(samples, dim, first)))
        .collect();
    while centroids.len() < k * dim {
        let total: f64 = min_d.iter().map(|&d| f64::from(d)).sum();
        let pick = if total > 0.0 {
            let target = rng.random::<f64>() * total;
            let mut acc = 0.0;
            let mut chosen = n - 1;
            for (i, &d) in min_d.iter().enumerate() {
                acc += f64::from(d);
                if acc > target {
                    chosen = i;
                    break;
                }
            }
            chosen
        } else {
            // Fewer distinct samples than clusters: any sample will do, and
            // Lloyd's re-seeding keeps the duplicates from staying empty.
            rng.random_range(0..n)
        };
        let seed = row(samples, dim, pick).to_vec();
        for (i, d) in min_d.iter_mut().enumerate() {
            *d = d.min(squared_distance(row(samples, dim, i), &seed));
        }
        centroids.extend_from_slice(&seed);
    }
    centroids
}

/// Move each centroid to the mean of its samples (sums in f64, sample order).
/// An empty cluster takes the sample farthest from its own centroid, which
/// is then claimed so two empty clusters do not take the same one.
/// Returns how many clusters were re-seeded.
fn update_centroids(
    samples: &[f32],
    dim: usize,
    assignment: &[usize],
    distance: &[f32],
    centroids: &mut [f32],
) -> usize {
    let k = centroids.len() / dim;
    let mut sums = vec![0f64; k * dim];
    let mut counts = vec![0usize; k];
    for (i, &j) in assignment.iter().enumerate() {
        counts[j] += 1;
        for (s, &v) in sums[j * dim..(j + 1) * dim]
            .iter_mut()
            .zip(row(samples, dim, i))
        {
            *s += f64::from(v);
        }
    }
    let mut claimed = vec![false; assignment.len()];
    let mut reseeded = 0;
    for j in 0..k {
        let c = &mut centroids[j * dim..(j + 1) * dim];
        if counts[j] > 0 {
            let inv = 1.0 / counts[j] as f64;
            for (cv, s) in c.iter_mut().zip(&sums[j * dim..(j + 1) * dim]) {
                *cv = (s * inv) as f32;
            }
            continue;
        }
        let far = (0..assignment.len())
            .filter(|&i| !claimed[i])
            .max_by(|&a, &b| distance[a].total_cmp(&distance[b]).then(b.cmp(&a)));
        if let Some(i) = far {
            claimed[i] = true;
            c.copy_from_slice(row(samples, dim, i));
            reseeded += 1;
        }
    }
    reseeded
}

/// FNV-1a, 64 bit: tiny, specified, and stable across platforms and versions.
#[derive(Debug)]
pub struct Fnv64(u64);

impl Fnv64 {
    pub fn new() -> Self {
        Fnv64(0xcbf2_9ce4_8422_2325)
    }
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub fn finish(&self) -> u64 {
        self.0
    }
}

impl Default for Fnv64 {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn blobs(seed: u64, per: usize, dim: usize, centers: &[f32]) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for _ in 0..per {
            for &c in centers {
                for _ in 0..dim {
                    out.push(c + rng.random::<f32>() * 0.1);
                }
            }
        }
        out
    }

    fn spec(k: usize, seed: u64) -> KmeansSpec {
        KmeansOptions {
            k,
            seed,
            ..KmeansOptions::default()
        }
        .validate()
        .unwrap()
    }

    #[test]
    fn finds_well_separated_blobs() {
        let data = blobs(1, 50, 4, &[0.0, 5.0, 10.0]);
        let (cb, report) = Codebook::train(&data, 4, &spec(3, 7)).unwrap();
        let mut firsts: Vec<f32> = (0..3).map(|j| cb.centroid(j)[0]).collect();
        firsts.sort_by(f32::total_cmp);
        for (got, want) in firsts.iter().zip([0.05, 5.05, 10.05]) {
            assert!((got - want).abs() < 0.05, "{firsts:?}");
        }
        assert!(report.iterations >= 1);
    }

    #[test]
    fn same_seed_same_codebook_other_seed_other_start() {
        let data = blobs(2, 40, 8, &[0.0, 1.0, 2.0, 3.0, 4.0]);
        let a = Codebook::train(&data, 8, &spec(6, 11)).unwrap().0;
        let b = Codebook::train(&data, 8, &spec(6, 11)).unwrap().0;
        let c = Codebook::train(&data, 8, &spec(6, 12)).unwrap().0;
        assert_eq!(a, b);
        assert_eq!(a.fingerprint(), b.fingerprint());
        assert_ne!(a.fingerprint(), c.fingerprint());
    }

    #[test]
    fn pinned_fingerprint_across_machines() {
        // Pinned on x86-64; the aarch64 CI run checks the same number under
        // qemu, which is what "the same codebook on every machine" means.
        let data = blobs(3, 30, 16, &[0.0, 0.5, 1.0, 1.5]);
        let (cb, _) = Codebook::train(&data, 16, &spec(5, 99)).unwrap();
        assert_eq!(
            cb.fingerprint(),
            PINNED_FINGERPRINT,
            "{:#x}",
            cb.fingerprint()
        );
    }
    const PINNED_FINGERPRINT: u64 = 0x0fd4_36e3_91f6_f942;

    #[test]
    fn duplicate_samples_never_leave_empty_or_nan_centroids() {
        let data = vec![1.0f32; 10 * 4];
        let (cb, _) = Codebook::train(&data, 4, &spec(5, 0)).unwrap();
        assert!(cb.centroids().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn too_few_samples_is_an_error() {
        let data = vec![0.0f32; 3 * 4];
        assert_eq!(
            Codebook::train(&data, 4, &spec(5, 0)).unwrap_err(),
            CodebookError::TooFewSamples { samples: 3, k: 5 }
        );
    }

    #[test]
    fn options_are_checked() {
        let bad = KmeansOptions {
            k: 1,
            ..KmeansOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "k");
    }

    #[test]
    fn from_centroids_rejects_bad_shapes() {
        assert_eq!(
            Codebook::from_centroids(3, vec![0.0; 7]).unwrap_err(),
            CodebookError::Ragged { len: 7, dim: 3 }
        );
        assert_eq!(
            Codebook::from_centroids(2, vec![0.0, f32::NAN, 1.0, 1.0]).unwrap_err(),
            CodebookError::NonFinite { index: 0 }
        );
    }

    proptest! {
        #[test]
        fn nearest_index_is_in_range_and_truly_nearest(
            cents in proptest::collection::vec(-1.0f32..1.0, 4 * 3..=4 * 12),
            x in proptest::collection::vec(-1.0f32..1.0, 4),
        ) {
            let usable = cents.len() / 4 * 4;
            let cb = Codebook::from_centroids(4, cents[..usable].to_vec()).unwrap();
            let (j, d) = cb.nearest(&x);
            prop_assert!(j < cb.k());
            for i in 0..cb.k() {
                prop_assert!(d <= squared_distance(&x, cb.centroid(i)));
            }
        }

    }
}
