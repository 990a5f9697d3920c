//! Rows of integers with one f32 scale each, and their products with a
//! query quantised to i16: the whitening's projection is held as int8 (4x
//! smaller than f32, and read 2-3x faster per frame: the product is
//! memory-bound at f32), the matcher's gallery as int16 (2x smaller; int8
//! moved correlations by 4e-4, enough to change what the decision filter
//! said on a second visit, see README "Cost").
//!
//! The products are exact integer sums (`i16` pairs summed in i32 SIMD
//! lanes through `wide`: SSE2 `pmaddwd` on x86-64, NEON `smull` on arm64,
//! where widening int8 to i16 is plain code for the compiler to vectorise;
//! scalar elsewhere), so every CPU gives the same bits, like
//! [`super::kernels`].
//! Quantisation: a row is scaled so its largest magnitude is [`Value::ROW_MAX`],
//! a query so its largest is [`Value::QUERY_MAX`]; the error is at most
//! half a step of each.
//!
//! On x86-64 CPUs with AVX2 the same sums run 256 bits wide
//! (`quantised/avx2.rs`, chosen at run time), bit for bit the same.
//!
//! Invariants: no I/O, and no `unsafe` outside `avx2`; lanes cannot
//! overflow: they are flushed to i64 every [`Value::FLUSH`] values, which
//! bounds each lane's sum below 2^31 (see the constants).

use wide::{i8x16, i16x16, i32x8};

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Values per SIMD step.
const LANES: usize = 16;

/// A stored row value: i8 or i16.
pub trait Value: Copy + Default + PartialEq + std::fmt::Debug {
    /// The largest magnitude a row is scaled to.
    const ROW_MAX: f32;
    /// The largest magnitude a query is scaled to.
    const QUERY_MAX: f32;
    /// Values summed in the i32 lanes before an i64 takes them: each of the
    /// 8 lanes holds `FLUSH / 8` products of at most `ROW_MAX * QUERY_MAX`.
    const FLUSH: usize;
    fn from_f32(v: f32) -> Self;
    fn to_f32(self) -> f32;
    /// 16 values widened to i16.
    fn widen(values: &[Self]) -> i16x16;
    /// The fastest kernel of [`dot`] this CPU has (all give the same sums).
    fn dot_kernel() -> fn(&[Self], &[i16]) -> i64 {
        dot::<Self>
    }
    /// The fastest kernel of [`dot4`] this CPU has (all give the same sums).
    fn dot4_kernel() -> fn([&[Self]; 4], &[i16]) -> [i64; 4] {
        dot4::<Self>
    }
}

impl Value for i8 {
    const ROW_MAX: f32 = 127.0;
    const QUERY_MAX: f32 = 32767.0;
    // 128 products per lane of at most 127 * 32767: 5.3e8.
    const FLUSH: usize = 1024;
    fn from_f32(v: f32) -> i8 {
        round(v.clamp(-Self::ROW_MAX, Self::ROW_MAX)) as i8
    }
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn widen(values: &[i8]) -> i16x16 {
        i16x16::from_i8x16(i8x16::new(values.try_into().unwrap_or([0; LANES])))
    }
    fn dot_kernel() -> fn(&[i8], &[i16]) -> i64 {
        #[cfg(target_arch = "x86_64")]
        if let Some(kernel) = avx2::dot_i8_kernel() {
            return kernel;
        }
        dot::<i8>
    }
    fn dot4_kernel() -> fn([&[i8]; 4], &[i16]) -> [i64; 4] {
        #[cfg(target_arch = "x86_64")]
        if let Some(kernel) = avx2::dot4_i8_kernel() {
            return kernel;
        }
        dot4::<i8>
    }
}

impl Value for i16 {
    const ROW_MAX: f32 = 32767.0;
    // A standardised query's largest value is about 0.15: its step is then
    // 7e-5, and a correlation moves by about 2e-5.
    const QUERY_MAX: f32 = 2047.0;
    // 16 products per lane of at most 32767 * 2047: 1.07e9.
    const FLUSH: usize = 128;
    fn from_f32(v: f32) -> i16 {
        round(v.clamp(-Self::ROW_MAX, Self::ROW_MAX)) as i16
    }
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn widen(values: &[i16]) -> i16x16 {
        i16x16::new(values.try_into().unwrap_or([0; LANES]))
    }
    fn dot_kernel() -> fn(&[i16], &[i16]) -> i64 {
        #[cfg(target_arch = "x86_64")]
        if let Some(kernel) = avx2::dot_i16_kernel() {
            return kernel;
        }
        dot::<i16>
    }
    fn dot4_kernel() -> fn([&[i16]; 4], &[i16]) -> [i64; 4] {
        #[cfg(target_arch = "x86_64")]
        if let Some(kernel) = avx2::dot4_i16_kernel() {
            return kernel;
        }
        dot4::<i16>
    }
}

/// `v.round()` (half away from zero) for `|v| < 2^22`, without the libm
/// call `round` is on x86-64's baseline (a quarter of loading a site went
/// there) and without a float-to-int conversion, which saturates in Rust
/// and kept the loops that quantise a row scalar: adding 1.5 * 2^23 rounds
/// `v` to an integer (half to even) held in the sum's low mantissa bits,
/// exactly in that range; a tie that went towards zero then steps away.
/// Checked against `f32::round` on every f32 of magnitude up to 32767 (the
/// largest a row value is clamped to), and by a proptest below.
fn round(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    let sum = v + MAGIC;
    let rest = v - (sum - MAGIC);
    // The bit patterns of `sum` and `MAGIC` differ by the integer.
    let whole = (sum.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    whole
        .wrapping_add(i32::from((rest == 0.5) & (v > 0.0)))
        .wrapping_sub(i32::from((rest == -0.5) & (v < 0.0)))
}

/// `rows x cols` integers, row-major, row `r` standing for
/// `values[r] * scales[r]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QuantisedRows<T> {
    cols: usize,
    values: Vec<T>,
    scales: Vec<f32>,
}

impl<T: Value> QuantisedRows<T> {
    /// Empty rows of `cols` values each (append with [`QuantisedRows::push`]).
    pub fn new(cols: usize) -> QuantisedRows<T> {
        QuantisedRows {
            cols,
            values: Vec::new(),
            scales: Vec::new(),
        }
    }

    /// Empty rows with room for `rows` rows, allocated once.
    pub fn with_capacity(cols: usize, rows: usize) -> QuantisedRows<T> {
        QuantisedRows {
            cols,
            values: Vec::with_capacity(cols * rows),
            scales: Vec::with_capacity(rows),
        }
    }

    /// Quantise the row-major `rows` (`cols` values each); non-finite values
    /// count as 0.
    pub fn quantise(rows: &[f32], cols: usize) -> QuantisedRows<T> {
        let mut q = QuantisedRows::with_capacity(cols, rows.len() / cols.max(1));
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
            largest / T::ROW_MAX
        } else {
            0.0
        };
        let inv = if scale > 0.0 { 1.0 / scale } else { 0.0 };
        self.values
            .extend(row.iter().map(|&v| T::from_f32(finite(v) * inv)));
        self.scales.push(scale);
    }

    /// Keep, in order, the rows `r` for which `keep(r)` is true.
    pub fn retain(&mut self, mut keep: impl FnMut(usize) -> bool) {
        let cols = self.cols;
        let mut to = 0;
        for r in 0..self.rows() {
            if keep(r) {
                if to != r {
                    self.values.copy_within(r * cols..(r + 1) * cols, to * cols);
                    self.scales[to] = self.scales[r];
                }
                to += 1;
            }
        }
        self.values.truncate(to * cols);
        self.scales.truncate(to);
    }

    /// Rebuild from stored parts, checking their shapes.
    pub fn from_parts(cols: usize, values: Vec<T>, scales: Vec<f32>) -> Result<Self, String> {
        if cols == 0 || values.len() != cols * scales.len() {
            return Err(format!(
                "{} values for {} rows of {cols}",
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

    pub fn values(&self) -> &[T] {
        &self.values
    }

    pub fn scales(&self) -> &[f32] {
        &self.scales
    }

    /// Bytes held: the values, four per row scale.
    pub fn bytes(&self) -> usize {
        std::mem::size_of_val(self.values.as_slice()) + self.scales.len() * 4
    }

    /// Row `r` as the f32 values it stands for.
    pub fn row(&self, r: usize) -> Vec<f32> {
        let s = self.scales[r];
        self.values[r * self.cols..(r + 1) * self.cols]
            .iter()
            .map(|&v| v.to_f32() * s)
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
                    .map(|(&a, &b)| f64::from(a.to_f32()) * f64::from(b))
                    .sum();
                (sum * f64::from(s)) as f32
            })
            .collect()
    }

    /// Each row dotted with `x`, appended to `out` in row order; `query`
    /// is scratch (`x` quantised for these rows).
    pub fn dot_query(&self, x: &[f32], query: &mut QuantisedQuery, out: &mut Vec<f32>) {
        self.dot_query_rows(std::slice::from_ref(&(0..self.rows())), x, query, out);
    }

    /// [`QuantisedRows::dot_query`] of the rows in `rows` alone, range after
    /// range (each the same product as in the whole pass, bit for bit; `x`
    /// quantised once).
    pub fn dot_query_rows(
        &self,
        rows: &[std::ops::Range<usize>],
        x: &[f32],
        query: &mut QuantisedQuery,
        out: &mut Vec<f32>,
    ) {
        debug_assert_eq!(x.len(), self.cols);
        query.set(x, T::QUERY_MAX);
        if query.scale == 0.0 {
            let n = rows.iter().map(|r| r.len()).sum();
            out.extend(std::iter::repeat_n(0.0, n));
            return;
        }
        let inv = 1.0 / f64::from(query.scale);
        let value = |sum: i64, scale: f32| (sum as f64 * f64::from(scale) * inv) as f32;
        let (dot, dot4) = (T::dot_kernel(), T::dot4_kernel());
        let cols = self.cols.max(1);
        for r in rows {
            let (values, scales) = (
                &self.values[r.start * cols..r.end * cols],
                &self.scales[r.clone()],
            );
            // Four rows at a time share each load of the query, then the rest.
            let mut quads = values.chunks_exact(4 * cols);
            let mut quad_scales = scales.chunks_exact(4);
            for (quad, s) in quads.by_ref().zip(quad_scales.by_ref()) {
                let sums = dot4(
                    std::array::from_fn(|i| &quad[i * cols..(i + 1) * cols]),
                    &query.values,
                );
                out.extend(sums.iter().zip(s).map(|(&sum, &s)| value(sum, s)));
            }
            out.extend(
                quads
                    .remainder()
                    .chunks_exact(cols)
                    .zip(quad_scales.remainder())
                    .map(|(row, &s)| value(dot(row, &query.values), s)),
            );
        }
    }

    /// Put the rows in the order `order` gives (row `i` becomes the one
    /// that was row `order[i]`; `order` a permutation), in place: one row
    /// of scratch, not a second copy of the rows.
    pub fn permute(&mut self, order: &[usize]) {
        debug_assert_eq!(order.len(), self.rows());
        let cols = self.cols;
        let mut done = vec![false; order.len()];
        let mut held = vec![T::default(); cols];
        for start in 0..order.len() {
            if done[start] || order[start] == start {
                continue;
            }
            held.copy_from_slice(&self.values[start * cols..(start + 1) * cols]);
            let held_scale = self.scales[start];
            let mut to = start;
            loop {
                done[to] = true;
                let from = order[to];
                if from == start {
                    self.values[to * cols..(to + 1) * cols].copy_from_slice(&held);
                    self.scales[to] = held_scale;
                    break;
                }
                self.values
                    .copy_within(from * cols..(from + 1) * cols, to * cols);
                self.scales[to] = self.scales[from];
                to = from;
            }
        }
    }
}

/// A query vector as i16, `values[i] ≈ x[i] * scale`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QuantisedQuery {
    values: Vec<i16>,
    scale: f32,
}

impl QuantisedQuery {
    /// Quantise `x` so its largest magnitude is `max` (reusing the buffer);
    /// an all-zero or non-finite `x` gives scale 0, whose products are 0.
    fn set(&mut self, x: &[f32], max: f32) {
        self.values.clear();
        let largest = x.iter().fold(0f32, |m, &v| m.max(v.abs()));
        if !(largest > 0.0 && largest.is_finite()) {
            self.scale = 0.0;
            self.values.resize(x.len(), 0);
            return;
        }
        self.scale = max / largest;
        let scale = self.scale;
        // `round` of the clamped value, not `f32::round`: the same integers
        // (`max` is whole), without a libm call per element (0.8 M instructions a frame).
        self.values.extend(
            x.iter()
                .map(|&v| round((v * scale).clamp(-max, max)) as i16),
        );
    }
}

/// Exact `sum a[i] * b[i]` of equally long slices, `b` within
/// `T::QUERY_MAX`.
pub fn dot<T: Value>(a: &[T], b: &[i16]) -> i64 {
    debug_assert_eq!(a.len(), b.len());
    let mut total = 0i64;
    let mut blocks_a = a.chunks_exact(T::FLUSH);
    let mut blocks_b = b.chunks_exact(T::FLUSH);
    for (xa, xb) in blocks_a.by_ref().zip(blocks_b.by_ref()) {
        total += simd_block(xa, xb);
    }
    let (ra, rb) = (blocks_a.remainder(), blocks_b.remainder());
    let whole = ra.len() / LANES * LANES;
    total += simd_block(&ra[..whole], &rb[..whole]);
    total += ra[whole..]
        .iter()
        .zip(&rb[whole..])
        .map(|(&x, &y)| x.to_f32() as i64 * i64::from(y))
        .sum::<i64>();
    total
}

/// [`dot`] of four rows with one query.
pub fn dot4<T: Value>(rows: [&[T]; 4], b: &[i16]) -> [i64; 4] {
    rows.map(|r| dot(r, b))
}

/// The SIMD sum of at most `T::FLUSH` values, a multiple of [`LANES`].
#[inline]
fn simd_block<T: Value>(a: &[T], b: &[i16]) -> i64 {
    let mut acc = i32x8::ZERO;
    for (xa, xb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        let wb = i16x16::new(xb.try_into().unwrap_or([0; LANES]));
        acc += T::widen(xa).dot(wb);
    }
    acc.to_array().iter().map(|&v| i64::from(v)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn exact<T: Value>(a: &[T], b: &[i16]) -> i64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| x.to_f32() as i64 * i64::from(y))
            .sum()
    }

    proptest! {
        #[test]
        fn integer_dots_are_exact(
            pairs in proptest::collection::vec((any::<i8>(), any::<i16>(), -2047i16..=2047), 0..3000)
        ) {
            let a8: Vec<i8> = pairs.iter().map(|p| p.0.max(-127)).collect();
            let b8: Vec<i16> = pairs.iter().map(|p| p.1.max(-32767)).collect();
            prop_assert_eq!(dot(&a8, &b8), exact(&a8, &b8));
            let a16: Vec<i16> = pairs.iter().map(|p| p.1.max(-32767)).collect();
            let b16: Vec<i16> = pairs.iter().map(|p| p.2).collect();
            prop_assert_eq!(dot(&a16, &b16), exact(&a16, &b16));
        }

        /// Rows four at a time and one at a time: the same values, bit
        /// for bit, in row order, whatever the ranges.
        #[test]
        fn four_rows_at_a_time_are_each_rows_product(
            values in proptest::collection::vec(-3.0f32..3.0, 0..=11 * 37),
            x in proptest::collection::vec(-1.0f32..1.0, 37..=37),
            split in 0usize..12,
        ) {
            let n = values.len() / 37;
            let q8 = QuantisedRows::<i8>::quantise(&values[..n * 37], 37);
            let q16 = QuantisedRows::<i16>::quantise(&values[..n * 37], 37);
            let split = split.min(n);
            let ranges = [0..split, split..n];
            let mut query = QuantisedQuery::default();
            let (mut got8, mut got16) = (Vec::new(), Vec::new());
            q8.dot_query_rows(&ranges, &x, &mut query, &mut got8);
            q16.dot_query_rows(&ranges, &x, &mut query, &mut got16);
            fn one_by_one<T: Value>(q: &QuantisedRows<T>, x: &[f32]) -> Vec<u32> {
                let mut query = QuantisedQuery::default();
                query.set(x, T::QUERY_MAX);
                let inv = 1.0 / f64::from(query.scale);
                (0..q.rows())
                    .map(|r| {
                        let row = &q.values()[r * q.cols()..(r + 1) * q.cols()];
                        let sum = dot(row, &query.values) as f64;
                        ((sum * f64::from(q.scales()[r]) * inv) as f32).to_bits()
                    })
                    .collect()
            }
            let bits = |v: &[f32]| v.iter().map(|s| s.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&got8), one_by_one(&q8, &x));
            prop_assert_eq!(bits(&got16), one_by_one(&q16, &x));
        }

        #[test]
        fn quantised_products_are_within_the_steps(
            rows in proptest::collection::vec(-3.0f32..3.0, 40..=40),
            x in proptest::collection::vec(-1.0f32..1.0, 20..=20),
        ) {
            let q8 = QuantisedRows::<i8>::quantise(&rows, 20);
            let q16 = QuantisedRows::<i16>::quantise(&rows, 20);
            let mut query = QuantisedQuery::default();
            let (mut got8, mut got16) = (Vec::new(), Vec::new());
            q8.dot_query(&x, &mut query, &mut got8);
            q16.dot_query(&x, &mut query, &mut got16);
            let x_sum: f32 = x.iter().map(|v| v.abs()).sum();
            let x_max = x.iter().fold(0f32, |m, v| m.max(v.abs()));
            for ((r, g8), g16) in rows.chunks_exact(20).zip(&got8).zip(&got16) {
                let want: f32 = r.iter().zip(&x).map(|(a, b)| a * b).sum();
                let row_max = r.iter().fold(0f32, |m, v| m.max(v.abs()));
                let row_sum: f32 = r.iter().map(|v| v.abs()).sum();
                // Half a row step per value, plus half a query step per value.
                let bound = |rmax: f32, qmax: f32| {
                    row_max / rmax / 2.0 * x_sum + x_max / qmax / 2.0 * row_sum * 1.01 + 1e-5
                };
                prop_assert!((g8 - want).abs() <= bound(127.0, 32767.0), "{g8} vs {want}");
                prop_assert!((g16 - want).abs() <= bound(32767.0, 2047.0), "{g16} vs {want}");
            }
        }
    }

    #[test]
    fn the_largest_magnitudes_stay_exact() {
        let (a, b) = (vec![-127i8; 5000], vec![-32767i16; 5000]);
        assert_eq!(dot(&a, &b), exact(&a, &b));
        let (a, b) = (vec![-32767i16; 5000], vec![-2047i16; 5000]);
        assert_eq!(dot(&a, &b), exact(&a, &b));
    }

    #[test]
    fn zero_query_and_zero_rows_give_zeros() {
        let q = QuantisedRows::<i8>::quantise(&[0.0, 0.0, 1.0, -2.0], 2);
        assert_eq!(q.scales()[0], 0.0);
        let mut query = QuantisedQuery::default();
        let mut out = Vec::new();
        q.dot_query(&[0.0, 0.0], &mut query, &mut out);
        assert_eq!(out, vec![0.0, 0.0]);
        out.clear();
        q.dot_query(&[1.0, 0.0], &mut query, &mut out);
        assert_eq!(out[0], 0.0);
        assert!((out[1] - 1.0).abs() < 1e-2, "{out:?}");
    }

    #[test]
    fn parts_are_checked() {
        assert!(QuantisedRows::<i8>::from_parts(2, vec![0; 4], vec![1.0, 1.0]).is_ok());
        assert!(QuantisedRows::<i8>::from_parts(2, vec![0; 3], vec![1.0, 1.0]).is_err());
        assert!(QuantisedRows::<i8>::from_parts(2, vec![0; 4], vec![1.0, f32::NAN]).is_err());
    }

    proptest! {
        #[test]
        fn round_is_f32_round(v in -40000f32..40000f32, bits in proptest::num::u32::ANY) {
            prop_assert_eq!(round(v), v.round() as i32);
            // Every representable magnitude up to the rows' largest, halves included.
            let w = f32::from_bits(bits & 0x807f_ffff | 0x3f00_0000) * 32767.0;
            prop_assert_eq!(round(w), w.round() as i32);
        }

        #[test]
        fn a_query_is_quantised_as_by_f32_round(x in proptest::collection::vec(-1e3f32..1e3, 1..64)) {
            for max in [i8::QUERY_MAX, i16::QUERY_MAX] {
                let mut query = QuantisedQuery::default();
                query.set(&x, max);
                let want: Vec<i16> = x
                    .iter()
                    .map(|&v| (v * query.scale).round().clamp(-max, max) as i16)
                    .collect();
                prop_assert_eq!(&query.values, &want);
            }
        }
    }

    #[test]
    fn round_takes_halves_away_from_zero() {
        for (v, want) in [
            (0.5, 1),
            (-0.5, -1),
            (1.5, 2),
            (2.5, 3),
            (-2.5, -3),
            (0.49999997, 0),
        ] {
            assert_eq!(round(v), want, "{v}");
            assert_eq!(round(v), v.round() as i32, "{v}");
        }
    }

    #[test]
    fn retain_keeps_the_rows_asked_for_in_order() {
        let rows: Vec<f32> = (0..10).map(|v| v as f32 + 1.0).collect();
        let mut q = QuantisedRows::<i16>::quantise(&rows, 2);
        q.retain(|r| r != 1 && r != 4);
        let kept: Vec<Vec<f32>> = (0..q.rows()).map(|r| q.row(r)).collect();
        let want = QuantisedRows::<i16>::quantise(&[1.0, 2.0, 5.0, 6.0, 7.0, 8.0], 2);
        assert_eq!(q, want, "{kept:?}");
        q.retain(|_| false);
        assert_eq!((q.rows(), q.values().len()), (0, 0));
    }
}
