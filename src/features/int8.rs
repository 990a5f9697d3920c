//! Int8 rows with one f32 scale each, and their products with a query
//! quantised to i16: the whitening's projection and the matcher's gallery
//! are held this way, 4x smaller than f32 and read 2-3x faster per frame
//! (the products are memory-bound at f32).
//!
//! The products are exact integer sums (`i16 x i8` pairs summed in i32 SIMD
//! lanes through `wide`: SSE2 `pmaddwd` on x86-64, NEON on arm64, scalar
//! elsewhere), so every CPU gives the same bits, like [`super::kernels`].
//! Quantisation: a row is scaled so its largest magnitude is 127 (error at
//! most half a step, 0.4 % of that magnitude); a query so its largest is
//! 32767 (0.0015 %).
//!
//! Invariants: no `unsafe`, no I/O; lanes cannot overflow (they are flushed
//! to i64 every [`FLUSH`] values: 128 products of at most 127 x 32767 each).

use wide::{i8x16, i16x16, i32x8};

/// Values per SIMD step.
const LANES: usize = 16;
/// Values summed in the i32 lanes before they are added into an i64: each
/// of the 8 lanes then holds 128 products, at most 5.3e8 < 2^31.
const FLUSH: usize = 1024;
/// The largest magnitude of a stored row value.
const ROW_MAX: f32 = 127.0;
/// The largest magnitude of a query value.
const QUERY_MAX: f32 = 32767.0;

/// `rows x cols` int8 values, row-major, row `r` standing for
/// `values[r] * scales[r]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QuantisedRows {
    cols: usize,
    values: Vec<i8>,
    scales: Vec<f32>,
}

impl QuantisedRows {
    /// Empty rows of `cols` values each (append with [`QuantisedRows::push`]).
    pub fn new(cols: usize) -> QuantisedRows {
        QuantisedRows {
            cols,
            ..QuantisedRows::default()
        }
    }

    /// Empty rows with room for `rows` rows, allocated once.
    pub fn with_capacity(cols: usize, rows: usize) -> QuantisedRows {
        QuantisedRows {
            cols,
            values: Vec::with_capacity(cols * rows),
            scales: Vec::with_capacity(rows),
        }
    }

    /// Quantise the row-major `rows` (`cols` values each); non-finite values
    /// count as 0.
    pub fn quantise(rows: &[f32], cols: usize) -> QuantisedRows {
        let mut q = QuantisedRows::new(cols);
        for r in rows.chunks_exact(cols.max(1)) {
            q.push(r);
        }
        q
    }

    /// Append one row (`cols` values), quantised.
    pub fn push(&mut self, row: &[f32]) {
        debug_assert_eq!(row.len(), self.cols);
        let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
        let largest = row.iter().fold(0f32, |m, &v| m.max(finite(v).abs()));
        let scale = if largest > 0.0 {
            largest / ROW_MAX
        } else {
            0.0
        };
        let inv = if scale > 0.0 { 1.0 / scale } else { 0.0 };
        self.values.extend(
            row.iter()
                .map(|&v| (finite(v) * inv).round().clamp(-ROW_MAX, ROW_MAX) as i8),
        );
        self.scales.push(scale);
    }

    /// Rebuild from stored parts, checking their shapes.
    pub fn from_parts(cols: usize, values: Vec<i8>, scales: Vec<f32>) -> Result<Self, String> {
        if cols == 0 || values.len() != cols * scales.len() {
            return Err(format!(
                "{} int8 values for {} rows of {cols}",
                values.len(),
                scales.len()
            ));
        }
        if scales.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err("a row scale is negative or not finite".into());
        }
        Ok(QuantisedRows {
            cols,
            values,
            scales,
        })
    }

    pub fn rows(&self) -> usize {
        self.scales.len()
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn values(&self) -> &[i8] {
        &self.values
    }

    pub fn scales(&self) -> &[f32] {
        &self.scales
    }

    /// Bytes held: one per value, four per row scale.
    pub fn bytes(&self) -> usize {
        self.values.len() + self.scales.len() * 4
    }

    /// Row `r` as the f32 values it stands for.
    pub fn row(&self, r: usize) -> Vec<f32> {
        let s = self.scales[r];
        self.values[r * self.cols..(r + 1) * self.cols]
            .iter()
            .map(|&v| f32::from(v) * s)
            .collect()
    }

    /// Each row (as the f32 values it stands for) dotted with `v`, in f64.
    pub fn dot_f32(&self, v: &[f32]) -> Vec<f32> {
        self.values
            .chunks_exact(self.cols.max(1))
            .zip(&self.scales)
            .map(|(r, &s)| {
                let sum: f64 = r
                    .iter()
                    .zip(v)
                    .map(|(&a, &b)| f64::from(a) * f64::from(b))
                    .sum();
                (sum * f64::from(s)) as f32
            })
            .collect()
    }

    /// Each row dotted with the query, appended to `out` in row order.
    pub fn dot_query(&self, query: &QuantisedQuery, out: &mut Vec<f32>) {
        debug_assert_eq!(query.values.len(), self.cols);
        if query.scale == 0.0 {
            out.extend(std::iter::repeat_n(0.0, self.rows()));
            return;
        }
        let inv = 1.0 / f64::from(query.scale);
        out.extend(
            self.values
                .chunks_exact(self.cols.max(1))
                .zip(&self.scales)
                .map(|(r, &s)| (dot_i8_i16(r, &query.values) as f64 * f64::from(s) * inv) as f32),
        );
    }
}

/// A query vector as i16, `values[i] ≈ x[i] * scale`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QuantisedQuery {
    values: Vec<i16>,
    scale: f32,
}

impl QuantisedQuery {
    /// Quantise `x` into this query (reusing its buffer); an all-zero or
    /// non-finite `x` gives scale 0, whose products are all 0.
    pub fn set(&mut self, x: &[f32]) {
        self.values.clear();
        let largest = x.iter().fold(0f32, |m, &v| m.max(v.abs()));
        if !(largest > 0.0 && largest.is_finite()) {
            self.scale = 0.0;
            self.values.resize(x.len(), 0);
            return;
        }
        self.scale = QUERY_MAX / largest;
        let scale = self.scale;
        self.values.extend(
            x.iter()
                .map(|&v| (v * scale).round().clamp(-QUERY_MAX, QUERY_MAX) as i16),
        );
    }
}

/// Exact `sum a[i] * b[i]` of equally long slices.
pub fn dot_i8_i16(a: &[i8], b: &[i16]) -> i64 {
    debug_assert_eq!(a.len(), b.len());
    let mut total = 0i64;
    let mut blocks_a = a.chunks_exact(FLUSH);
    let mut blocks_b = b.chunks_exact(FLUSH);
    for (xa, xb) in blocks_a.by_ref().zip(blocks_b.by_ref()) {
        total += simd_block(xa, xb);
    }
    let (ra, rb) = (blocks_a.remainder(), blocks_b.remainder());
    let whole = ra.len() / LANES * LANES;
    total += simd_block(&ra[..whole], &rb[..whole]);
    total += ra[whole..]
        .iter()
        .zip(&rb[whole..])
        .map(|(&x, &y)| i64::from(x) * i64::from(y))
        .sum::<i64>();
    total
}

/// The SIMD sum of at most [`FLUSH`] values, a multiple of [`LANES`].
#[inline]
fn simd_block(a: &[i8], b: &[i16]) -> i64 {
    let mut acc = i32x8::ZERO;
    for (xa, xb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        let wa = i16x16::from_i8x16(i8x16::new(xa.try_into().unwrap_or([0; LANES])));
        let wb = i16x16::new(xb.try_into().unwrap_or([0; LANES]));
        acc += wa.dot(wb);
    }
    acc.to_array().iter().map(|&v| i64::from(v)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn integer_dot_is_exact(pairs in proptest::collection::vec((any::<i8>(), any::<i16>()), 0..3000)) {
            let (a, b): (Vec<i8>, Vec<i16>) = pairs.into_iter().unzip();
            let want: i64 = a.iter().zip(&b).map(|(&x, &y)| i64::from(x) * i64::from(y)).sum();
            prop_assert_eq!(dot_i8_i16(&a, &b), want);
        }

        #[test]
        fn quantised_products_are_within_the_steps(
            rows in proptest::collection::vec(-3.0f32..3.0, 40..=40),
            x in proptest::collection::vec(-1.0f32..1.0, 20..=20),
        ) {
            let q = QuantisedRows::quantise(&rows, 20);
            let mut query = QuantisedQuery::default();
            query.set(&x);
            let mut got = Vec::new();
            q.dot_query(&query, &mut got);
            for (r, g) in rows.chunks_exact(20).zip(&got) {
                let exact: f32 = r.iter().zip(&x).map(|(a, b)| a * b).sum();
                let row_max = r.iter().fold(0f32, |m, v| m.max(v.abs()));
                let x_sum: f32 = x.iter().map(|v| v.abs()).sum();
                // Half a row step per value plus the query's rounding.
                let bound = row_max / 254.0 * x_sum + row_max * 20.0 / 32767.0 + 1e-5;
                prop_assert!((g - exact).abs() <= bound, "{g} vs {exact}, bound {bound}");
            }
        }
    }

    #[test]
    fn overflowing_magnitudes_stay_exact() {
        let a = vec![-128i8; 5000];
        let b = vec![i16::MIN; 5000];
        assert_eq!(dot_i8_i16(&a, &b), 5000 * 128 * 32768);
    }

    #[test]
    fn zero_query_and_zero_rows_give_zeros() {
        let q = QuantisedRows::quantise(&[0.0, 0.0, 1.0, -2.0], 2);
        assert_eq!(q.scales()[0], 0.0);
        let mut query = QuantisedQuery::default();
        query.set(&[0.0, 0.0]);
        let mut out = Vec::new();
        q.dot_query(&query, &mut out);
        assert_eq!(out, vec![0.0, 0.0]);
        query.set(&[1.0, 0.0]);
        out.clear();
        q.dot_query(&query, &mut out);
        assert_eq!(out[0], 0.0);
        assert!((out[1] - 1.0).abs() < 1e-2, "{out:?}");
    }

    #[test]
    fn parts_are_checked() {
        assert!(QuantisedRows::from_parts(2, vec![0; 4], vec![1.0, 1.0]).is_ok());
        assert!(QuantisedRows::from_parts(2, vec![0; 3], vec![1.0, 1.0]).is_err());
        assert!(QuantisedRows::from_parts(2, vec![0; 4], vec![1.0, f32::NAN]).is_err());
    }
}
