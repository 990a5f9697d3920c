//! Small vector kernels with a fixed order of float operations: the same
//! bits on every CPU (Rust never fuses or reorders float operations on its
//! own), yet fast, because the fixed lanes map onto SIMD registers of any
//! width (SSE2, AVX, NEON).

/// Lanes the kernels accumulate in.
const LANES: usize = 8;

/// Squared Euclidean distance.
#[inline]
pub fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0f32; LANES];
    let mut ca = a.chunks_exact(LANES);
    let mut cb = b.chunks_exact(LANES);
    for (xa, xb) in ca.by_ref().zip(cb.by_ref()) {
        for l in 0..LANES {
            let d = xa[l] - xb[l];
            acc[l] += d * d;
        }
    }
    for (l, (x, y)) in ca.remainder().iter().zip(cb.remainder()).enumerate() {
        let d = x - y;
        acc[l] += d * d;
    }
    combine(acc)
}

/// Dot product.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0f32; LANES];
    let mut ca = a.chunks_exact(LANES);
    let mut cb = b.chunks_exact(LANES);
    for (xa, xb) in ca.by_ref().zip(cb.by_ref()) {
        for l in 0..LANES {
            acc[l] += xa[l] * xb[l];
        }
    }
    for (l, (x, y)) in ca.remainder().iter().zip(cb.remainder()).enumerate() {
        acc[l] += x * y;
    }
    combine(acc)
}

/// Pairwise sum of the lanes: a fixed tree, the same on every target.
#[inline]
fn combine(acc: [f32; LANES]) -> f32 {
    let s4 = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    (s4[0] + s4[2]) + (s4[1] + s4[3])
}

/// Rows summed side by side by [`row_sums`]: enough independent chains of
/// additions to fill the pipeline (an f32 add waits 3-4 cycles for the one
/// before it).
pub const SIDE_BY_SIDE: usize = 8;

/// For each of the `G` rows of `len` values at the start of `rows`
/// (row-major), the sum of `f(v)` over the row in index order, from 0.0:
/// the bits of a sequential `fold`, which is part of some results (dense
/// SIFT's, VLFeat's order). The rows go side by side so their sums, each
/// still sequential, overlap instead of waiting on one another (a frame's
/// 4 400 feature norms alone: 0.42-0.54 ms one at a time, 0.14-0.29 ms side
/// by side; the whole recognition about 3 % faster, README "Cost").
#[inline(always)]
pub fn side_by_side_sums<const G: usize>(
    rows: &[f32],
    len: usize,
    f: impl Fn(f32) -> f32,
) -> [f32; G] {
    let rows: [&[f32]; G] = std::array::from_fn(|j| &rows[j * len..(j + 1) * len]);
    let mut acc = [0.0f32; G];
    for k in 0..len {
        for (a, row) in acc.iter_mut().zip(&rows) {
            *a += f(row[k]);
        }
    }
    acc
}

/// [`side_by_side_sums`] of every row of `len` values in `rows`, appended
/// to `out` in row order ([`SIDE_BY_SIDE`] rows at a time, then the rest
/// one by one).
#[inline(always)]
pub fn row_sums(rows: &[f32], len: usize, f: impl Fn(f32) -> f32 + Copy, out: &mut Vec<f32>) {
    let len = len.max(1);
    let mut groups = rows.chunks_exact(SIDE_BY_SIDE * len);
    for g in groups.by_ref() {
        out.extend(side_by_side_sums::<SIDE_BY_SIDE>(g, len, f));
    }
    for row in groups.remainder().chunks_exact(len) {
        out.push(side_by_side_sums::<1>(row, len, f)[0]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Side by side or alone, each row's sum is the sequential fold's.
        #[test]
        fn row_sums_are_sequential_folds(
            values in proptest::collection::vec(-10.0f32..10.0, 0..400),
            len in 1usize..40,
        ) {
            let folds: Vec<u32> = values
                .chunks_exact(len)
                .map(|r| r.iter().fold(0.0f32, |acc, &v| acc + v * v).to_bits())
                .collect();
            let mut sums = Vec::new();
            row_sums(&values, len, |v| v * v, &mut sums);
            prop_assert_eq!(sums.iter().map(|s| s.to_bits()).collect::<Vec<_>>(), folds);
        }
    }

    proptest! {
        #[test]
        fn kernels_match_naive_sums(a in proptest::collection::vec(-10.0f32..10.0, 0..70)) {
            let b: Vec<f32> = a.iter().map(|v| v * 0.5 + 1.0).collect();
            let d: f64 = a.iter().zip(&b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
            let p: f64 = a.iter().zip(&b).map(|(x, y)| f64::from(*x) * f64::from(*y)).sum();
            prop_assert!((f64::from(squared_distance(&a, &b)) - d).abs() <= 1e-4 * d.max(1.0));
            prop_assert!((f64::from(dot(&a, &b)) - p).abs() <= 1e-4 * p.abs().max(1.0) * 10.0);
        }
    }
}
