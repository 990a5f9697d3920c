//! [`super::dot`] in AVX2, for the x86-64 CPUs that have it. The package
//! targets the x86-64 baseline (SSE2), where `wide` gives 128-bit
//! `pmaddwd`; a 256-bit `vpmaddwd` does twice the products per
//! instruction. Chosen at run time, once per query ([`super::Value::dot_kernel`]).
//!
//! The same exact integer sum as the portable kernel: the same i16 pair
//! products in the same i32 lanes, flushed to i64 every `T::FLUSH` values,
//! so the lane bound of [`super::Value::FLUSH`] holds here too, and the
//! result is bit for bit the portable one's (a proptest below holds them
//! equal).
//!
//! The only `unsafe` of the quantised products: loads of 16-value arrays,
//! and the call of an AVX2 function after the CPU said it has AVX2.

use std::arch::x86_64::{
    __m256i, _mm_loadu_si128, _mm256_add_epi32, _mm256_add_epi64, _mm256_castsi256_si128,
    _mm256_cvtepi8_epi16, _mm256_cvtepi32_epi64, _mm256_extracti128_si256, _mm256_loadu_si256,
    _mm256_madd_epi16, _mm256_setzero_si256, _mm256_storeu_si256,
};

use super::Value;

/// A kernel of [`super::dot`] for rows of `T`.
pub type Kernel<T> = fn(&[T], &[i16]) -> i64;

/// A kernel of [`super::dot4`] for rows of `T`.
pub type Kernel4<T> = fn([&[T]; 4], &[i16]) -> [i64; 4];

/// The AVX2 kernel of i8 rows, if this CPU has AVX2.
pub fn dot_i8_kernel() -> Option<Kernel<i8>> {
    std::arch::is_x86_feature_detected!("avx2").then_some(dot_i8 as Kernel<i8>)
}

/// The AVX2 kernel of i16 rows, if this CPU has AVX2.
pub fn dot_i16_kernel() -> Option<Kernel<i16>> {
    std::arch::is_x86_feature_detected!("avx2").then_some(dot_i16 as Kernel<i16>)
}

/// The AVX2 four-row kernel of i8 rows, if this CPU has AVX2.
pub fn dot4_i8_kernel() -> Option<Kernel4<i8>> {
    std::arch::is_x86_feature_detected!("avx2").then_some(dot4_i8 as Kernel4<i8>)
}

/// The AVX2 four-row kernel of i16 rows, if this CPU has AVX2.
pub fn dot4_i16_kernel() -> Option<Kernel4<i16>> {
    std::arch::is_x86_feature_detected!("avx2").then_some(dot4_i16 as Kernel4<i16>)
}

fn dot4_i8(rows: [&[i8]; 4], b: &[i16]) -> [i64; 4] {
    // SAFETY: handed out only by `dot4_i8_kernel`, after the CPU said AVX2.
    unsafe { dot4_i8_avx2(rows, b) }
}

fn dot4_i16(rows: [&[i16]; 4], b: &[i16]) -> [i64; 4] {
    // SAFETY: handed out only by `dot4_i16_kernel`, after the CPU said AVX2.
    unsafe { dot4_i16_avx2(rows, b) }
}

fn dot_i8(a: &[i8], b: &[i16]) -> i64 {
    // SAFETY: handed out only by `dot_i8_kernel`, after the CPU said AVX2.
    unsafe { dot_i8_avx2(a, b) }
}

fn dot_i16(a: &[i16], b: &[i16]) -> i64 {
    // SAFETY: handed out only by `dot_i16_kernel`, after the CPU said AVX2.
    unsafe { dot_i16_avx2(a, b) }
}

/// `sum a[i] * b[i]` in 16-value steps taken by two accumulators in turn
/// (the two multiply ports), each flushed to four i64 lanes once it has
/// taken `T::FLUSH` values (so each of its eight i32 lanes holds at most
/// `T::FLUSH / 8` products, the bound of [`Value::FLUSH`]); the last fewer
/// than 16 values in plain i64. `$widen` loads 16 row values as i16 lanes.
macro_rules! avx2_dot {
    ($name:ident, $t:ty, $widen:expr) => {
        /// # Safety
        /// The CPU must have AVX2.
        #[target_feature(enable = "avx2")]
        unsafe fn $name(a: &[$t], b: &[i16]) -> i64 {
            debug_assert_eq!(a.len(), b.len());
            let n = a.len().min(b.len()) / 16 * 16;
            let (a_steps, b_steps) = (&a[..n], &b[..n]);
            let block = 2 * <$t as Value>::FLUSH;
            // SAFETY: AVX2 is there (the caller's promise); every load reads
            // a chunk of exactly 16 values (chunks of 32 split in halves, or
            // the block's remainder, a multiple of 16 below 32); loadu and
            // storeu need no alignment.
            unsafe {
                let mut total = _mm256_setzero_si256();
                for (block_a, block_b) in a_steps.chunks(block).zip(b_steps.chunks(block)) {
                    let (mut acc0, mut acc1) = (_mm256_setzero_si256(), _mm256_setzero_si256());
                    let mut pairs_a = block_a.chunks_exact(32);
                    let mut pairs_b = block_b.chunks_exact(32);
                    for (xa, xb) in pairs_a.by_ref().zip(pairs_b.by_ref()) {
                        let (pa, pb) = (xa.as_ptr(), xb.as_ptr());
                        acc0 = _mm256_add_epi32(acc0, _mm256_madd_epi16($widen(pa), load_i16(pb)));
                        acc1 = _mm256_add_epi32(
                            acc1,
                            _mm256_madd_epi16($widen(pa.add(16)), load_i16(pb.add(16))),
                        );
                    }
                    let (rest_a, rest_b) = (pairs_a.remainder(), pairs_b.remainder());
                    if rest_a.len() == 16 && rest_b.len() == 16 {
                        let step =
                            _mm256_madd_epi16($widen(rest_a.as_ptr()), load_i16(rest_b.as_ptr()));
                        acc0 = _mm256_add_epi32(acc0, step);
                    }
                    total = _mm256_add_epi64(total, widen_i64(acc0));
                    total = _mm256_add_epi64(total, widen_i64(acc1));
                }
                let mut out = [0i64; 4];
                _mm256_storeu_si256(out.as_mut_ptr().cast(), total);
                let tail: i64 = a[n..]
                    .iter()
                    .zip(&b[n..])
                    .map(|(&x, &y)| x.to_f32() as i64 * i64::from(y))
                    .sum();
                out.iter().sum::<i64>() + tail
            }
        }
    };
}

avx2_dot!(dot_i8_avx2, i8, load_i8);
avx2_dot!(dot_i16_avx2, i16, load_i16);

/// Four rows' sums with the query, each 16 query values loaded once for
/// the four rows (one row at a time, the 32 KB i16 query of the whitening
/// is read again for every row, from L2: a frame's whitening took 0.43-0.47
/// ms one row at a time, 0.25-0.29 ms four at a time). Each row has one
/// accumulator, flushed to i64 every `T::FLUSH` values: the lane bound of
/// [`Value::FLUSH`]. The last fewer than 16 values in plain i64.
macro_rules! avx2_dot4 {
    ($name:ident, $t:ty, $widen:expr) => {
        /// # Safety
        /// The CPU must have AVX2.
        #[target_feature(enable = "avx2")]
        unsafe fn $name(rows: [&[$t]; 4], b: &[i16]) -> [i64; 4] {
            debug_assert!(rows.iter().all(|r| r.len() == b.len()));
            let len = rows.iter().fold(b.len(), |n, r| n.min(r.len()));
            let n = len / 16 * 16;
            let block = <$t as Value>::FLUSH;
            let mut sums = [0i64; 4];
            // SAFETY: AVX2 is there (the caller's promise); every load reads
            // 16 values at an offset `i` with `i + 16 <= n`, within every
            // row and the query; loadu and storeu need no alignment.
            unsafe {
                let mut totals = [_mm256_setzero_si256(); 4];
                let mut start = 0;
                while start < n {
                    let end = (start + block).min(n);
                    let mut acc = [_mm256_setzero_si256(); 4];
                    let mut i = start;
                    while i < end {
                        let q = load_i16(b.as_ptr().add(i));
                        for (a, row) in acc.iter_mut().zip(&rows) {
                            *a = _mm256_add_epi32(
                                *a,
                                _mm256_madd_epi16($widen(row.as_ptr().add(i)), q),
                            );
                        }
                        i += 16;
                    }
                    for (t, a) in totals.iter_mut().zip(acc) {
                        *t = _mm256_add_epi64(*t, widen_i64(a));
                    }
                    start = end;
                }
                for (sum, (total, row)) in sums.iter_mut().zip(totals.iter().zip(&rows)) {
                    let mut out = [0i64; 4];
                    _mm256_storeu_si256(out.as_mut_ptr().cast(), *total);
                    let tail: i64 = row[n..len]
                        .iter()
                        .zip(&b[n..len])
                        .map(|(&x, &y)| x.to_f32() as i64 * i64::from(y))
                        .sum();
                    *sum = out.iter().sum::<i64>() + tail;
                }
            }
            sums
        }
    };
}

avx2_dot4!(dot4_i8_avx2, i8, load_i8);
avx2_dot4!(dot4_i16_avx2, i16, load_i16);

/// 16 i8 values at `p`, widened to i16 lanes.
///
/// # Safety
/// The CPU must have AVX2, and `p` point to 16 readable values.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn load_i8(p: *const i8) -> __m256i {
    // SAFETY: the caller's promise; loadu needs no alignment.
    unsafe { _mm256_cvtepi8_epi16(_mm_loadu_si128(p.cast())) }
}

/// 16 i16 values at `p`.
///
/// # Safety
/// The CPU must have AVX2, and `p` point to 16 readable values.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn load_i16(p: *const i16) -> __m256i {
    // SAFETY: the caller's promise; loadu needs no alignment.
    unsafe { _mm256_loadu_si256(p.cast()) }
}

/// The sums of lanes `i` and `i + 4` of eight i32 lanes, as four i64 lanes.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn widen_i64(lanes: __m256i) -> __m256i {
    // SAFETY: register operations only; AVX2 is the caller's promise.
    // (Unsafe to call before Rust 1.87, the MSRV is 1.85.)
    #[allow(unused_unsafe)]
    unsafe {
        _mm256_add_epi64(
            _mm256_cvtepi32_epi64(_mm256_castsi256_si128(lanes)),
            _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(lanes)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn avx2_dots_are_the_portable_dots(
            pairs in proptest::collection::vec((any::<i8>(), any::<i16>(), -2047i16..=2047), 0..3000)
        ) {
            let (Some(k8), Some(k16)) = (dot_i8_kernel(), dot_i16_kernel()) else {
                // No AVX2 here: the portable kernel is the one used.
                return Ok(());
            };
            let a8: Vec<i8> = pairs.iter().map(|p| p.0.max(-127)).collect();
            let b8: Vec<i16> = pairs.iter().map(|p| p.1.max(-32767)).collect();
            prop_assert_eq!(k8(&a8, &b8), super::super::dot(&a8, &b8));
            let b16: Vec<i16> = pairs.iter().map(|p| p.2).collect();
            prop_assert_eq!(k16(&b8, &b16), super::super::dot(&b8, &b16));
        }

        /// Four rows at a time: each row's sum is the portable one's.
        #[test]
        fn avx2_four_row_dots_are_the_portable_dots(
            values in proptest::collection::vec((any::<i8>(), any::<i16>(), -2047i16..=2047), 0..12000),
            len in 0usize..3000,
        ) {
            let (Some(k8), Some(k16)) = (dot4_i8_kernel(), dot4_i16_kernel()) else {
                return Ok(());
            };
            let len = len.min(values.len() / 4);
            let rows8: Vec<i8> = values.iter().map(|p| p.0.max(-127)).collect();
            let rows16: Vec<i16> = values.iter().map(|p| p.1.max(-32767)).collect();
            let query16: Vec<i16> = values.iter().take(len).map(|p| p.2).collect();
            let query8: Vec<i16> = rows16[..len].to_vec();
            let quad8: [&[i8]; 4] = std::array::from_fn(|r| &rows8[r * len..(r + 1) * len]);
            let quad16: [&[i16]; 4] = std::array::from_fn(|r| &rows16[r * len..(r + 1) * len]);
            prop_assert_eq!(k8(quad8, &query8), quad8.map(|r| super::super::dot(r, &query8)));
            prop_assert_eq!(k16(quad16, &query16), quad16.map(|r| super::super::dot(r, &query16)));
        }
    }

    #[test]
    fn the_largest_magnitudes_stay_exact() {
        let Some(k8) = dot_i8_kernel() else { return };
        let Some(k16) = dot_i16_kernel() else { return };
        let (Some(q8), Some(q16)) = (dot4_i8_kernel(), dot4_i16_kernel()) else {
            return;
        };
        for n in [16, 31, 1024, 1040, 5000] {
            let (a, b) = (vec![-127i8; n], vec![-32767i16; n]);
            assert_eq!(k8(&a, &b), 127 * 32767 * n as i64);
            assert_eq!(q8([&a[..]; 4], &b), [127 * 32767 * n as i64; 4]);
            let (a, b) = (vec![-32767i16; n], vec![-2047i16; n]);
            assert_eq!(k16(&a, &b), 32767 * 2047 * n as i64);
            assert_eq!(q16([&a[..]; 4], &b), [32767 * 2047 * n as i64; 4]);
        }
    }
}
