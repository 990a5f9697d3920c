//! A linear support vector machine, one-vs-rest, for the paper's SVM column
//! (Table 1; the paper used WEKA's SMO with its default linear kernel).
//!
//! Each binary problem is the L2-regularised, squared-hinge-loss SVM
//! `min_w ½|w|² + C Σ max(0, 1 - y_i w·x_i)²`, solved in the dual by
//! coordinate descent (Hsieh et al., ICML 2008: "A dual coordinate descent
//! method for large-scale linear SVM", LIBLINEAR's default solver). A bias is
//! learned as the weight of a constant feature. Features are standardised
//! with the training set's mean and deviation first, as WEKA's SMO normalises
//! its attributes, so no descriptor dominates by its scale.
//!
//! Invariants: training is deterministic for a seed (the only randomness is
//! the visiting order); no I/O, no threads; prediction never fails.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// LIBLINEAR's default cost.
pub const DEFAULT_C: f64 = 1.0;
/// LIBLINEAR's default tolerance on the projected-gradient gap.
pub const DEFAULT_TOLERANCE: f64 = 0.1;
/// Passes over the data at most per binary problem.
pub const DEFAULT_MAX_EPOCHS: usize = 1000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvmSpec {
    pub c: f64,
    pub tolerance: f64,
    pub max_epochs: usize,
    pub seed: u64,
}

impl Default for SvmSpec {
    fn default() -> Self {
        SvmSpec {
            c: DEFAULT_C,
            tolerance: DEFAULT_TOLERANCE,
            max_epochs: DEFAULT_MAX_EPOCHS,
            seed: 0,
        }
    }
}

/// One weight vector (plus bias as the last weight) per class.
#[derive(Debug, Clone)]
pub struct LinearSvm {
    dim: usize,
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    /// `n_classes x (dim + 1)`.
    weights: Vec<f32>,
    n_classes: usize,
}

impl LinearSvm {
    /// Train on `x` (row-major, `dim` per row) with labels `y < n_classes`.
    /// A class without training rows gets a weight vector that never wins.
    pub fn train(x: &[f32], dim: usize, y: &[u32], n_classes: usize, spec: &SvmSpec) -> LinearSvm {
        let n = y.len();
        debug_assert_eq!(x.len(), n * dim);
        let (mean, inv_std) = standardisation(x, dim, n);
        let width = dim + 1;
        // Standardised rows with the constant bias feature appended.
        let mut z = Vec::with_capacity(n * width);
        for r in x.chunks_exact(dim) {
            z.extend(
                r.iter()
                    .zip(&mean)
                    .zip(&inv_std)
                    .map(|((v, m), s)| f64::from((v - m) * s)),
            );
            z.push(1.0);
        }
        let sq_norms: Vec<f64> = z
            .chunks_exact(width)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        let mut weights = Vec::with_capacity(n_classes * width);
        for class in 0..n_classes {
            let labels: Vec<f64> = y
                .iter()
                .map(|&c| if c as usize == class { 1.0 } else { -1.0 })
                .collect();
            let w = if labels.iter().any(|&l| l > 0.0) {
                solve_binary(&z, width, &sq_norms, &labels, spec, class as u64)
            } else {
                let mut w = vec![0.0; width];
                w[dim] = -1e6;
                w
            };
            weights.extend(w.iter().map(|&v| v as f32));
        }
        LinearSvm {
            dim,
            mean,
            inv_std,
            weights,
            n_classes,
        }
    }

    /// Decision value of every class for one row.
    pub fn decision_values(&self, x: &[f32], out: &mut Vec<f32>) {
        out.clear();
        let width = self.dim + 1;
        for w in self.weights.chunks_exact(width) {
            let mut s = w[self.dim];
            for (((v, m), is), wi) in x.iter().zip(&self.mean).zip(&self.inv_std).zip(w) {
                s += (v - m) * is * wi;
            }
            out.push(s);
        }
    }

    /// The class with the largest decision value (ties to the lower index).
    pub fn predict(&self, x: &[f32]) -> u32 {
        let mut scores = Vec::with_capacity(self.n_classes);
        self.decision_values(x, &mut scores);
        let mut best = 0;
        for (i, &s) in scores.iter().enumerate() {
            if s > scores[best] {
                best = i;
            }
        }
        best as u32
    }
}

fn standardisation(x: &[f32], dim: usize, n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut mean = vec![0f64; dim];
    for r in x.chunks_exact(dim) {
        for (m, &v) in mean.iter_mut().zip(r) {
            *m += f64::from(v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= n.max(1) as f64);
    let mut var = vec![0f64; dim];
    for r in x.chunks_exact(dim) {
        for ((s, &v), m) in var.iter_mut().zip(r).zip(&mean) {
            *s += (f64::from(v) - m).powi(2);
        }
    }
    let inv_std = var
        .iter()
        .map(|&s| {
            let sd = (s / n.max(1) as f64).sqrt();
            // A constant attribute carries nothing: weight it out.
            if sd > 1e-12 { (1.0 / sd) as f32 } else { 0.0 }
        })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), inv_std)
}

/// Dual coordinate descent for the squared-hinge SVM (Hsieh et al. 2008,
/// Algorithm 1 with U = inf and D_ii = 1/(2C)).
fn solve_binary(
    z: &[f64],
    width: usize,
    sq_norms: &[f64],
    y: &[f64],
    spec: &SvmSpec,
    stream: u64,
) -> Vec<f64> {
    let n = y.len();
    let diag = 1.0 / (2.0 * spec.c);
    let mut alpha = vec![0f64; n];
    let mut w = vec![0f64; width];
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    for _ in 0..spec.max_epochs {
        order.shuffle(&mut rng);
        let (mut pg_max, mut pg_min) = (f64::NEG_INFINITY, f64::INFINITY);
        for &i in &order {
            let xi = &z[i * width..(i + 1) * width];
            let g =
                y[i] * xi.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>() - 1.0 + diag * alpha[i];
            let pg = if alpha[i] == 0.0 { g.min(0.0) } else { g };
            pg_max = pg_max.max(pg);
            pg_min = pg_min.min(pg);
            if pg.abs() > 1e-12 {
                let old = alpha[i];
                alpha[i] = (old - g / (sq_norms[i] + diag)).max(0.0);
                let step = (alpha[i] - old) * y[i];
                for (wj, xj) in w.iter_mut().zip(xi) {
                    *wj += step * xj;
                }
            }
        }
        if pg_max - pg_min < spec.tolerance {
            break;
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    /// Three Gaussian blobs in 5-D, separable.
    fn blobs(n_per: usize, seed: u64) -> (Vec<f32>, Vec<u32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centers = [
            [0.0f32, 0.0, 0.0, 0.0, 0.0],
            [3.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 3.0, 0.0, 1.0, 5.0],
        ];
        let mut x = Vec::new();
        let mut y = Vec::new();
        for _ in 0..n_per {
            for (c, center) in centers.iter().enumerate() {
                x.extend(center.iter().map(|&v| v + rng.random::<f32>() - 0.5));
                y.push(c as u32);
            }
        }
        (x, y)
    }

    #[test]
    fn separates_blobs_it_has_not_seen() {
        let (x, y) = blobs(30, 1);
        let svm = LinearSvm::train(&x, 5, &y, 3, &SvmSpec::default());
        let (tx, ty) = blobs(20, 2);
        let right = tx
            .chunks(5)
            .zip(&ty)
            .filter(|(r, c)| svm.predict(r) == **c)
            .count();
        assert_eq!(right, ty.len());
    }

    #[test]
    fn margin_of_a_one_dimensional_problem() {
        // Points at -2, -1 (class 0) and 1, 2 (class 1): the separating
        // hyperplane of class 1 is at 0 after standardisation.
        let x = [-2.0f32, -1.0, 1.0, 2.0];
        let y = [0u32, 0, 1, 1];
        let svm = LinearSvm::train(
            &x,
            1,
            &y,
            2,
            &SvmSpec {
                c: 100.0,
                tolerance: 1e-6,
                ..SvmSpec::default()
            },
        );
        let mut d = Vec::new();
        svm.decision_values(&[0.0], &mut d);
        assert!(d[1].abs() < 0.05, "{d:?}");
        assert_eq!(svm.predict(&[0.5]), 1);
        assert_eq!(svm.predict(&[-0.5]), 0);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let (x, y) = blobs(10, 3);
        let a = LinearSvm::train(&x, 5, &y, 3, &SvmSpec::default());
        let b = LinearSvm::train(&x, 5, &y, 3, &SvmSpec::default());
        assert_eq!(a.weights, b.weights);
    }

    #[test]
    fn class_without_rows_never_wins() {
        let (x, y) = blobs(5, 4);
        let svm = LinearSvm::train(&x, 5, &y, 4, &SvmSpec::default());
        assert!(x.chunks(5).all(|r| svm.predict(r) != 3));
    }
}
