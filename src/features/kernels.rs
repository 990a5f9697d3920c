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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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
