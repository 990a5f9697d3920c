//! Geometric verification of local feature matches, for re-ranking the best
//! few landmarks of a frame (Philbin et al., "Object retrieval with large
//! vocabularies and fast spatial matching", CVPR 2007).
//!
//! A frame keeps a compact set of its most textured dense SIFT features
//! (highest VLFeat mass, RootSIFT). Two sets are matched by nearest
//! neighbour with Lowe's ratio test and a mutual check; a RANSAC fit of a 2-D
//! affine map then counts the matches that agree on one geometry. Frames of
//! the same spot agree on many; frames of an alike room elsewhere (the same
//! layout on another floor) match features one by one but not as a whole.
//!
//! Invariants: pure math, deterministic (RANSAC draws from a seeded ChaCha8);
//! no I/O, no threads.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::descriptor::LocalFeatures;
use super::gemm::{Matrix, sgemm};

/// Features kept per frame: enough to cover the frame, few enough that
/// matching ten candidates stays within a few milliseconds.
pub const DEFAULT_MAX_KEYPOINTS: usize = 256;
/// Lowe's ratio (SIFT, IJCV 2004): a match must be clearly better than the
/// second best.
pub const DEFAULT_RATIO: f32 = 0.85;
/// Inlier distance in pixels of the processing image (320 wide): about one
/// dense-grid step, as the grid quantises positions to 8 pixels.
pub const DEFAULT_INLIER_PX: f32 = 8.0;
pub const DEFAULT_ITERATIONS: usize = 200;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifySpec {
    pub max_keypoints: usize,
    pub ratio: f32,
    pub inlier_px: f32,
    pub iterations: usize,
}

impl Default for VerifySpec {
    fn default() -> Self {
        VerifySpec {
            max_keypoints: DEFAULT_MAX_KEYPOINTS,
            ratio: DEFAULT_RATIO,
            inlier_px: DEFAULT_INLIER_PX,
            iterations: DEFAULT_ITERATIONS,
        }
    }
}

/// A frame's compact local features.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KeypointSet {
    pub dim: usize,
    pub positions: Vec<[f32; 2]>,
    /// RootSIFT, unit L2, `dim` per keypoint.
    pub descriptors: Vec<f32>,
}

impl KeypointSet {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Bytes this set occupies (for memory budgets).
    pub fn bytes(&self) -> usize {
        self.positions.len() * 8 + self.descriptors.len() * 4
    }
}

/// The `max` most textured features of a frame, as RootSIFT.
pub fn select(features: LocalFeatures<'_>, max: usize) -> KeypointSet {
    let dim = features.dim;
    let n = features.len();
    let mut order: Vec<usize> = (0..n).collect();
    if features.masses.len() == n {
        order.sort_by(|&a, &b| {
            features.masses[b]
                .total_cmp(&features.masses[a])
                .then(a.cmp(&b))
        });
    }
    order.truncate(max);
    order.sort_unstable();
    let mut set = KeypointSet {
        dim,
        positions: Vec::with_capacity(order.len()),
        descriptors: Vec::with_capacity(order.len() * dim),
    };
    for i in order {
        let f = &features.values[i * dim..(i + 1) * dim];
        let l1: f32 = f.iter().map(|v| v.abs()).sum();
        if l1 <= 0.0 {
            continue;
        }
        set.descriptors
            .extend(f.iter().map(|v| (v.abs() / l1).sqrt()));
        set.positions
            .push(features.positions.get(i).copied().unwrap_or([0.0, 0.0]));
    }
    set
}

/// Scratch for [`inliers`].
#[derive(Debug, Default)]
pub struct VerifyWorkspace {
    similarity: Vec<f32>,
    matches: Vec<([f32; 2], [f32; 2])>,
}

/// Matches of `a` in `b` that pass the ratio test and are mutual.
fn match_sets(a: &KeypointSet, b: &KeypointSet, ratio: f32, ws: &mut VerifyWorkspace) {
    ws.matches.clear();
    let (m, n, dim) = (a.len(), b.len(), a.dim);
    if m == 0 || n < 2 || a.dim != b.dim {
        return;
    }
    ws.similarity.clear();
    ws.similarity.resize(m * n, 0.0);
    // b is n x dim, read transposed as dim x n.
    sgemm(
        1.0,
        Matrix::row_major(&a.descriptors, m, dim),
        Matrix::row_major(&b.descriptors, n, dim).t(),
        &mut ws.similarity,
    );
    // Best row for every column, for the mutual check.
    let mut best_in_col = vec![(f32::NEG_INFINITY, usize::MAX); n];
    for (i, row) in ws.similarity.chunks_exact(n).enumerate() {
        for (j, &s) in row.iter().enumerate() {
            if s > best_in_col[j].0 {
                best_in_col[j] = (s, i);
            }
        }
    }
    let r2 = ratio * ratio;
    for (i, row) in ws.similarity.chunks_exact(n).enumerate() {
        let (mut b1, mut b2, mut j1) = (f32::NEG_INFINITY, f32::NEG_INFINITY, 0);
        for (j, &s) in row.iter().enumerate() {
            if s > b1 {
                b2 = b1;
                b1 = s;
                j1 = j;
            } else if s > b2 {
                b2 = s;
            }
        }
        // Unit vectors: squared distance = 2 - 2 similarity.
        let (d1, d2) = ((2.0 - 2.0 * b1).max(0.0), (2.0 - 2.0 * b2).max(0.0));
        if d1 < r2 * d2 && best_in_col[j1].1 == i {
            ws.matches.push((a.positions[i], b.positions[j1]));
        }
    }
}

/// Affine map `[x', y'] = A [x, y] + t` through three point pairs.
fn affine_from(p: &[([f32; 2], [f32; 2]); 3]) -> Option<[f32; 6]> {
    let ([x1, y1], [x2, y2], [x3, y3]) = (p[0].0, p[1].0, p[2].0);
    let det = x1 * (y2 - y3) - x2 * (y1 - y3) + x3 * (y1 - y2);
    if det.abs() < 1e-3 {
        return None;
    }
    let solve = |u1: f32, u2: f32, u3: f32| {
        let a = (u1 * (y2 - y3) - u2 * (y1 - y3) + u3 * (y1 - y2)) / det;
        let b = (x1 * (u2 - u3) - x2 * (u1 - u3) + x3 * (u1 - u2)) / det;
        let c =
            (x1 * (y2 * u3 - y3 * u2) - x2 * (y1 * u3 - y3 * u1) + x3 * (y1 * u2 - y2 * u1)) / det;
        (a, b, c)
    };
    let (a, b, c) = solve(p[0].1[0], p[1].1[0], p[2].1[0]);
    let (d, e, f) = solve(p[0].1[1], p[1].1[1], p[2].1[1]);
    Some([a, b, c, d, e, f])
}

/// Matches consistent with one affine map (RANSAC, seeded by `seed`).
pub fn inliers(
    a: &KeypointSet,
    b: &KeypointSet,
    spec: &VerifySpec,
    seed: u64,
    ws: &mut VerifyWorkspace,
) -> usize {
    match_sets(a, b, spec.ratio, ws);
    let n = ws.matches.len();
    if n < 3 {
        return 0;
    }
    let tol2 = spec.inlier_px * spec.inlier_px;
    let count = |m: &[f32; 6]| {
        ws.matches
            .iter()
            .filter(|(p, q)| {
                let x = m[0] * p[0] + m[1] * p[1] + m[2];
                let y = m[3] * p[0] + m[4] * p[1] + m[5];
                (x - q[0]).powi(2) + (y - q[1]).powi(2) <= tol2
            })
            .count()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best = 0;
    for _ in 0..spec.iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        let k = rng.random_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let sample = [ws.matches[i], ws.matches[j], ws.matches[k]];
        if let Some(m) = affine_from(&sample) {
            // Reject degenerate or absurd maps (mirror images, huge zooms):
            // a chest camera moves, it does not flip the world.
            let det = m[0] * m[4] - m[1] * m[3];
            if !(0.25..=4.0).contains(&det) {
                continue;
            }
            best = best.max(count(&m));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set_from(points: &[[f32; 2]], descs: &[Vec<f32>]) -> KeypointSet {
        KeypointSet {
            dim: descs[0].len(),
            positions: points.to_vec(),
            descriptors: descs.iter().flatten().copied().collect(),
        }
    }

    fn unit(i: usize, dim: usize) -> Vec<f32> {
        let mut v = vec![0.0; dim];
        v[i] = 1.0;
        v
    }

    #[test]
    fn affine_through_three_points() {
        let m = affine_from(&[
            ([0.0, 0.0], [1.0, 2.0]),
            ([1.0, 0.0], [3.0, 2.0]),
            ([0.0, 1.0], [1.0, 5.0]),
        ])
        .unwrap();
        let want = [2.0, 0.0, 1.0, 0.0, 3.0, 2.0];
        for (g, w) in m.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{m:?}");
        }
    }

    #[test]
    fn a_shifted_copy_is_all_inliers_a_shuffled_one_is_not() {
        let dim = 16;
        let pts: Vec<[f32; 2]> = (0..16)
            .map(|i| [(i % 4) as f32 * 40.0, (i / 4) as f32 * 30.0])
            .collect();
        let descs: Vec<Vec<f32>> = (0..16).map(|i| unit(i, dim)).collect();
        let a = set_from(&pts, &descs);
        let shifted: Vec<[f32; 2]> = pts.iter().map(|p| [p[0] + 10.0, p[1] - 5.0]).collect();
        let b = set_from(&shifted, &descs);
        let mut ws = VerifyWorkspace::default();
        let spec = VerifySpec::default();
        assert_eq!(inliers(&a, &b, &spec, 1, &mut ws), 16);
        // Same descriptors, positions permuted: matches exist, geometry does not.
        // (A reversal would be a 180-degree rotation, itself affine.)
        let perm = [5, 12, 3, 9, 0, 14, 7, 1, 10, 15, 2, 8, 13, 4, 11, 6];
        let scrambled: Vec<[f32; 2]> = perm.iter().map(|&i| shifted[i]).collect();
        let c = set_from(&scrambled, &descs);
        assert!(inliers(&a, &c, &spec, 1, &mut ws) < 8);
    }

    #[test]
    fn select_keeps_the_most_textured_as_rootsift() {
        let values = [0.6f32, 0.8, 0.0, 0.0, 0.0, 1.0];
        let f = LocalFeatures {
            values: &values,
            dim: 2,
            positions: &[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],
            masses: &[0.5, 0.0, 0.9],
            width: 10,
            height: 10,
        };
        let s = select(f, 2);
        assert_eq!(s.positions, vec![[0.0, 0.0], [2.0, 2.0]]);
        let n: f32 = s.descriptors[..2].iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-6);
    }
}
