//! The one door to SGEMM (`matrixmultiply::sgemm`): a [`Matrix`] view knows
//! its shape and strides, and [`sgemm`] checks that the shapes agree and that
//! every slice holds what the strides reach before the one `unsafe` call.
//!
//! [`Packed`] and [`sgemm_packed`] are the products by one matrix used for
//! every frame (the codebook's words): it is packed once, and an FMA kernel
//! gives the bits `matrixmultiply`'s would (see [`sgemm_packed`]).
//!
//! Architecture invariant: this and the AVX2 files of `features` are the
//! only `unsafe` in it (`tests/tidy.rs` keeps it so). The checks are
//! `assert!`s, not `debug_assert!`s: they are what makes the calls sound,
//! and they cost nothing next to the m x k x n multiply-adds.

/// A read-only view of an `f32` matrix: `rows x cols`, element `(i, j)` at
/// `data[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy, Debug)]
pub struct Matrix<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Matrix<'a> {
    /// The first `rows x cols` values of `data`, row-major.
    ///
    /// # Panics
    /// When `data` holds fewer than `rows * cols` values.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert!(
            rows.checked_mul(cols).is_some_and(|n| n <= data.len()),
            "a {rows} x {cols} matrix needs {rows} * {cols} values, the slice holds {}",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose, read in place (no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// `c = alpha * a · b`, with `c` row-major `a.rows() x b.cols()`; `c`'s
/// previous values are not read.
///
/// # Panics
/// When `a.cols() != b.rows()` or `c` does not hold exactly
/// `a.rows() * b.cols()` values.
pub fn sgemm(alpha: f32, a: Matrix<'_>, b: Matrix<'_>, c: &mut [f32]) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(
        k, b.rows,
        "sgemm of a {m} x {k} by a {} x {n} matrix",
        b.rows
    );
    assert_eq!(
        Some(c.len()),
        m.checked_mul(n),
        "sgemm's output must hold {m} x {n} values"
    );
    // Both views were built by `row_major` (which checked `rows * cols <=
    // len`) and `t` only swaps shape and strides together, so every element
    // they address is inside their slice. Strides fit in isize because they
    // are at most a slice's length.
    let stride = |s: usize| s as isize;
    // SAFETY: `a` addresses m x k values inside `a.data` and `b` k x n inside
    // `b.data` (above); `c` holds exactly m x n values, written row-major
    // (row stride n, column stride 1); with beta = 0 `c` is only written.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.data.as_ptr(),
            stride(a.row_stride),
            stride(a.col_stride),
            b.data.as_ptr(),
            stride(b.row_stride),
            stride(b.col_stride),
            0.0,
            c.as_mut_ptr(),
            stride(n),
            1,
        );
    }
}

/// `a · b` as a new row-major `a.rows() x b.cols()` vector.
pub fn product(a: Matrix<'_>, b: Matrix<'_>) -> Vec<f32> {
    let mut c = vec![0f32; a.rows * b.cols];
    sgemm(1.0, a, b, &mut c);
    c
}

/// Columns of [`Packed`] a kernel tile takes: two AVX registers.
#[cfg(target_arch = "x86_64")]
const TILE_COLS: usize = 16;
/// Rows of `a` a kernel tile takes: 6 x 2 accumulators, two values of the
/// packed matrix and one broadcast are 15 of the 16 AVX registers.
#[cfg(target_arch = "x86_64")]
const TILE_ROWS: usize = 6;
/// `matrixmultiply`'s depth block for f32 (`S_KC`, its default; its build
/// reads `MATMUL_SGEMM_KC`, and the proptest below, to depth 300, would
/// fail if it were set smaller): up to it, each of its sums is one chain of
/// FMAs; past it, a block's sum is added to the last.
#[cfg(target_arch = "x86_64")]
const ONE_BLOCK: usize = 256;

/// A row-major `rows x cols` matrix `b` kept as it is and packed for
/// [`sgemm_packed`], which multiplies by its transpose: in tiles of 16 of
/// its rows (the last padded with zeros), each tile column by column, so
/// each step of the kernel loads 16 consecutive values. Packed only where
/// the kernels run (x86-64; elsewhere `matrixmultiply` packs as before).
#[derive(Debug, Clone)]
pub struct Packed {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
    #[cfg(target_arch = "x86_64")]
    packed: Vec<f32>,
}

impl Packed {
    /// # Panics
    /// When `data` holds fewer than `rows * cols` values.
    pub fn new(data: &[f32], rows: usize, cols: usize) -> Packed {
        let b = Matrix::row_major(data, rows, cols);
        #[cfg(target_arch = "x86_64")]
        let packed = {
            let tiles = rows.div_ceil(TILE_COLS);
            let mut packed = vec![0.0; tiles * cols * TILE_COLS];
            for (r, row) in b.data.chunks_exact(cols.max(1)).take(rows).enumerate() {
                let tile = &mut packed[(r / TILE_COLS) * cols * TILE_COLS..];
                for (p, &v) in row.iter().enumerate() {
                    tile[p * TILE_COLS + r % TILE_COLS] = v;
                }
            }
            packed
        };
        Packed {
            rows,
            cols,
            data: b.data[..rows * cols].to_vec(),
            #[cfg(target_arch = "x86_64")]
            packed,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// `c = alpha * a · bᵀ`, bit for bit what [`sgemm`] gives for
/// `(alpha, a, Matrix::row_major(b).t(), c)` on this CPU (a proptest holds
/// them equal). `matrixmultiply` with FMA and AVX2 computes each value as
/// one chain of FMAs in the order of the depth, from zero, then `alpha`
/// times it by an FMA onto zero (for depths up to its block, 256); this
/// kernel does the same in tiles of 6 x 16 values, with no packing of `a`
/// and `b` packed once. Elsewhere (no FMA, a deeper product, arm64) it is
/// that [`sgemm`]. For the features' distances to the words: about 8 % of
/// the ratio bench's samples were the SGEMM and its packing of the
/// codebook, 18 times a frame.
///
/// # Panics
/// When `a.cols() != b`'s columns, or `c` does not hold `a.rows() x
/// b.rows()` values.
pub fn sgemm_packed(alpha: f32, a: Matrix<'_>, b: &Packed, c: &mut [f32]) {
    let (m, k, n) = (a.rows, a.cols, b.rows);
    assert_eq!(
        k, b.cols,
        "a {m} x {k} matrix by a {k} x {n} one's transpose"
    );
    assert_eq!(
        Some(c.len()),
        m.checked_mul(n),
        "sgemm's output must hold {m} x {n} values"
    );
    #[cfg(target_arch = "x86_64")]
    if a.col_stride == 1
        && (1..=ONE_BLOCK).contains(&k)
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        // SAFETY: the CPU has just said it has AVX2 and FMA; the shapes
        // were checked above, and `a` is row-major with k columns.
        unsafe { packed_avx2(alpha, a, b, c) };
        return;
    }
    sgemm(alpha, a, Matrix::row_major(&b.data, n, k).t(), c);
}

/// [`sgemm_packed`] in tiles of 6 rows of `a` by 16 of `b`, each written
/// straight into `c` when whole.
///
/// # Safety
/// The CPU must have AVX2 and FMA; `a` must be row-major (`col_stride`
/// 1) with `b.cols` columns, and `c` hold `a.rows x b.rows` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn packed_avx2(alpha: f32, a: Matrix<'_>, b: &Packed, c: &mut [f32]) {
    use std::arch::x86_64::_mm256_storeu_ps;
    let (m, k, n) = (a.rows, b.cols, b.rows);
    let zeros = vec![0.0; k];
    for (i, c_rows) in (0..m).step_by(TILE_ROWS).zip(c.chunks_mut(TILE_ROWS * n)) {
        let rows: [&[f32]; TILE_ROWS] = std::array::from_fn(|r| match i + r < m {
            true => &a.data[(i + r) * a.row_stride..][..k],
            false => &zeros[..],
        });
        let whole_rows = c_rows.len() == TILE_ROWS * n;
        for (t, tile) in b.packed.chunks_exact(k * TILE_COLS).enumerate() {
            // SAFETY: AVX2 and FMA are there (the caller's promise); each
            // of `rows` holds k values and `tile` k x 16.
            let sums = unsafe { tile_6x16(alpha, rows, tile) };
            let j = t * TILE_COLS;
            if whole_rows && j + TILE_COLS <= n {
                for (r, [lo, hi]) in sums.into_iter().enumerate() {
                    let at = &mut c_rows[r * n + j..][..TILE_COLS];
                    // SAFETY: `at` holds 16 values.
                    unsafe {
                        _mm256_storeu_ps(at.as_mut_ptr(), lo);
                        _mm256_storeu_ps(at.as_mut_ptr().add(8), hi);
                    }
                }
                continue;
            }
            let cols = j..(j + TILE_COLS).min(n);
            for (row, [lo, hi]) in c_rows.chunks_exact_mut(n).zip(sums) {
                let mut all = [0.0; TILE_COLS];
                // SAFETY: `all` holds 16 values.
                unsafe {
                    _mm256_storeu_ps(all.as_mut_ptr(), lo);
                    _mm256_storeu_ps(all.as_mut_ptr().add(8), hi);
                }
                row[cols.clone()].copy_from_slice(&all[..cols.len()]);
            }
        }
    }
}

/// For each row `i` of `a`, the first `j` (the lowest among equals) with
/// the smallest `max((-2 a_i · b_j + a_norms[i]) + b_norms[j], 0)`, each
/// value rounded as [`sgemm_packed`] then those additions round it (the
/// features' squared distances to the words, as `descriptor` computes them
/// from a table), appended to `out`; without the table, which is 128 KB a
/// block of 256 features, written and read again. False, appending
/// nothing, where the FMA kernel is not there (the caller then makes the
/// table). A proptest holds it to the table's nearest words, ties among
/// them.
///
/// # Panics
/// When the shapes or the norms' lengths do not agree.
pub fn nearest_rows(
    a: Matrix<'_>,
    b: &Packed,
    (a_norms, b_norms): (&[f32], &[f32]),
    out: &mut Vec<u32>,
) -> bool {
    let (m, k, n) = (a.rows, a.cols, b.rows);
    assert_eq!(
        k, b.cols,
        "a {m} x {k} matrix by a {k} x {n} one's transpose"
    );
    assert_eq!((a_norms.len(), b_norms.len()), (m, n), "a norm per row");
    #[cfg(target_arch = "x86_64")]
    if a.col_stride == 1
        && (1..=ONE_BLOCK).contains(&k)
        && n > 0
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        // Padded columns lie past every value: +inf is never smaller.
        let mut padded = b_norms.to_vec();
        padded.resize(n.div_ceil(TILE_COLS) * TILE_COLS, f32::INFINITY);
        out.reserve(m);
        // SAFETY: the CPU has just said it has AVX2 and FMA; the shapes
        // were checked above, `padded` holds a norm per packed column.
        unsafe { nearest_avx2(a, b, (a_norms, &padded), out) };
        return true;
    }
    let _ = out;
    false
}

/// [`nearest_rows`] in tiles of 6 rows by 16 columns: each lane keeps its
/// smallest value and the first column it saw it in (tiles in column
/// order, replaced only by a smaller one), then the 16 lanes' smallest,
/// the lowest column among equals.
///
/// # Safety
/// The CPU must have AVX2 and FMA; `a` must be row-major with `b.cols`
/// columns, `a_norms` hold `a.rows` values and `b_norms` one per packed
/// column.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nearest_avx2(
    a: Matrix<'_>,
    b: &Packed,
    (a_norms, b_norms): (&[f32], &[f32]),
    out: &mut Vec<u32>,
) {
    use std::arch::x86_64::{
        _CMP_LT_OQ, _mm256_add_epi32, _mm256_add_ps, _mm256_blendv_epi8, _mm256_blendv_ps,
        _mm256_castps_si256, _mm256_cmp_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_set1_epi32,
        _mm256_set1_ps, _mm256_setr_epi32, _mm256_setzero_ps, _mm256_storeu_ps,
        _mm256_storeu_si256,
    };
    let (m, k) = (a.rows, b.cols);
    let zeros = vec![0.0; k];
    // SAFETY: AVX2 and FMA are there (the caller's promise); `b_norms`
    // holds 16 norms a tile; stores are of 8 values into arrays of 8.
    unsafe {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        for i in (0..m).step_by(TILE_ROWS) {
            let rows: [&[f32]; TILE_ROWS] = std::array::from_fn(|r| match i + r < m {
                true => &a.data[(i + r) * a.row_stride..][..k],
                false => &zeros[..],
            });
            let row_norms: [_; TILE_ROWS] =
                std::array::from_fn(|r| _mm256_set1_ps(a_norms.get(i + r).copied().unwrap_or(0.0)));
            let mut best = [[_mm256_set1_ps(f32::INFINITY); 2]; TILE_ROWS];
            let mut at = [[_mm256_set1_epi32(0); 2]; TILE_ROWS];
            for (t, tile) in b.packed.chunks_exact(k * TILE_COLS).enumerate() {
                let sums = tile_6x16(-2.0, rows, tile);
                let j = t * TILE_COLS;
                let col_norms = [
                    _mm256_loadu_ps(b_norms.as_ptr().add(j)),
                    _mm256_loadu_ps(b_norms.as_ptr().add(j + 8)),
                ];
                let cols = [
                    _mm256_add_epi32(lanes, _mm256_set1_epi32(j as i32)),
                    _mm256_add_epi32(lanes, _mm256_set1_epi32(j as i32 + 8)),
                ];
                for r in 0..TILE_ROWS {
                    for h in 0..2 {
                        let d =
                            _mm256_add_ps(_mm256_add_ps(sums[r][h], row_norms[r]), col_norms[h]);
                        let d = _mm256_max_ps(d, _mm256_setzero_ps());
                        let smaller = _mm256_cmp_ps::<_CMP_LT_OQ>(d, best[r][h]);
                        best[r][h] = _mm256_blendv_ps(best[r][h], d, smaller);
                        at[r][h] =
                            _mm256_blendv_epi8(at[r][h], cols[h], _mm256_castps_si256(smaller));
                    }
                }
            }
            for r in 0..TILE_ROWS.min(m - i) {
                let (mut values, mut columns) = ([0.0f32; TILE_COLS], [0u32; TILE_COLS]);
                for h in 0..2 {
                    _mm256_storeu_ps(values.as_mut_ptr().add(8 * h), best[r][h]);
                    _mm256_storeu_si256(columns.as_mut_ptr().add(8 * h).cast(), at[r][h]);
                }
                let (mut v, mut c) = (values[0], columns[0]);
                for (&x, &y) in values.iter().zip(&columns).skip(1) {
                    if x < v || (x == v && y < c) {
                        (v, c) = (x, y);
                    }
                }
                out.push(c);
            }
        }
    }
}

/// One tile: `alpha * (rows[r] · column j of tile)` for 6 rows and 16
/// columns, each sum one chain of FMAs in the order of the depth, then
/// scaled as matrixmultiply scales (an FMA onto zero: its beta is 0).
///
/// # Safety
/// The CPU must have AVX2 and FMA; each row must hold `k` values and
/// `tile` `k x 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn tile_6x16(
    alpha: f32,
    rows: [&[f32]; TILE_ROWS],
    tile: &[f32],
) -> [[std::arch::x86_64::__m256; 2]; TILE_ROWS] {
    use std::arch::x86_64::{_mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_setzero_ps};
    let k = tile.len() / TILE_COLS;
    assert!(rows.iter().all(|r| r.len() == k), "rows of {k} values");
    let t = tile.as_ptr();
    // SAFETY: AVX2 and FMA are there (the caller's promise); p < k, the
    // length of every row, and the tile holds k x 16 values.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; TILE_ROWS];
        for p in 0..k {
            let b0 = _mm256_loadu_ps(t.add(p * TILE_COLS));
            let b1 = _mm256_loadu_ps(t.add(p * TILE_COLS + 8));
            for r in 0..TILE_ROWS {
                let av = _mm256_set1_ps(*rows[r].get_unchecked(p));
                acc[r][0] = _mm256_fmadd_ps(av, b0, acc[r][0]);
                acc[r][1] = _mm256_fmadd_ps(av, b1, acc[r][1]);
            }
        }
        // A loop, not a closure: a closure does not take this function's
        // target features.
        let (alpha, zero) = (_mm256_set1_ps(alpha), _mm256_setzero_ps());
        for sums in &mut acc {
            for v in sums {
                *v = _mm256_fmadd_ps(alpha, *v, zero);
            }
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The naive triple loop over the same views.
    fn naive(alpha: f32, a: &Matrix<'_>, b: &Matrix<'_>) -> Vec<f32> {
        let at = |m: &Matrix<'_>, i: usize, j: usize| m.data[i * m.row_stride + j * m.col_stride];
        let mut c = Vec::new();
        for i in 0..a.rows {
            for j in 0..b.cols {
                let s: f32 = (0..a.cols).map(|p| at(a, i, p) * at(b, p, j)).sum();
                c.push(alpha * s);
            }
        }
        c
    }

    #[test]
    fn products_match_the_naive_loop_in_every_orientation() {
        let a: Vec<f32> = (0..6).map(|v| v as f32).collect(); // 2 x 3
        let b: Vec<f32> = (0..12).map(|v| (v as f32) * 0.5 - 2.0).collect(); // 3 x 4
        let bt: Vec<f32> = (0..12).map(|v| (v as f32) - 5.0).collect(); // 4 x 3
        let cases = [
            (Matrix::row_major(&a, 2, 3), Matrix::row_major(&b, 3, 4)),
            (
                Matrix::row_major(&a, 2, 3),
                Matrix::row_major(&bt, 4, 3).t(),
            ),
            (Matrix::row_major(&a, 3, 2).t(), Matrix::row_major(&b, 3, 4)),
            (
                Matrix::row_major(&a, 3, 2).t(),
                Matrix::row_major(&bt, 4, 3).t(),
            ),
        ];
        for (x, y) in cases {
            let mut c = vec![f32::NAN; x.rows() * y.cols()];
            sgemm(-2.0, x, y, &mut c);
            assert_eq!(c, naive(-2.0, &x, &y));
            assert_eq!(product(x, y), naive(1.0, &x, &y));
        }
    }

    proptest::proptest! {
        /// The packed kernel gives sgemm's bits: any shape (tiles cut off
        /// in rows and columns, depths past the unrolling), zeros of
        /// either sign among the values.
        #[test]
        fn the_packed_product_is_sgemm_bit_for_bit(
            (m, k, n) in (0usize..20, 1usize..300, 1usize..40),
            seed in proptest::prelude::any::<u64>(),
            alpha in proptest::prop_oneof![proptest::strategy::Just(-2.0f32), -3.0f32..3.0],
        ) {
            let mut state = seed | 1;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                match state % 11 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0,
                }
            };
            let a: Vec<f32> = (0..m * k).map(|_| next()).collect();
            let b: Vec<f32> = (0..n * k).map(|_| next()).collect();
            let (x, packed) = (Matrix::row_major(&a, m, k), Packed::new(&b, n, k));
            let mut expected = vec![f32::NAN; m * n];
            sgemm(alpha, x, Matrix::row_major(&b, n, k).t(), &mut expected);
            let mut got = vec![f32::NAN; m * n];
            sgemm_packed(alpha, x, &packed, &mut got);
            let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            proptest::prop_assert_eq!(bits(&got), bits(&expected));
        }
    }

    #[test]
    fn a_view_may_use_the_front_of_a_longer_slice() {
        let data = [1.0, 2.0, 3.0, 4.0, 99.0];
        let a = Matrix::row_major(&data, 2, 2);
        assert_eq!(product(a, a.t()), [5.0, 11.0, 11.0, 25.0]);
    }

    #[test]
    fn empty_shapes_give_empty_or_zero_products() {
        let a = Matrix::row_major(&[], 0, 3);
        assert_eq!(
            product(a, Matrix::row_major(&[0.0; 6], 3, 2)),
            Vec::<f32>::new()
        );
        let x = [1.0, 2.0];
        assert_eq!(
            product(Matrix::row_major(&x, 2, 0), Matrix::row_major(&[], 0, 2)),
            [0.0; 4]
        );
    }

    #[test]
    fn shapes_are_checked_before_the_call() {
        let short = std::panic::catch_unwind(|| Matrix::row_major(&[1.0, 2.0, 3.0], 2, 2));
        assert!(short.is_err(), "a slice too short for its shape is refused");
        let data = [1.0; 6];
        let mismatched = std::panic::catch_unwind(|| {
            product(
                Matrix::row_major(&data, 2, 3),
                Matrix::row_major(&data, 2, 3),
            )
        });
        assert!(mismatched.is_err(), "inner dimensions must agree");
        let wrong_out = std::panic::catch_unwind(|| {
            let mut c = [0.0; 3];
            sgemm(
                1.0,
                Matrix::row_major(&data, 2, 3),
                Matrix::row_major(&data, 3, 2),
                &mut c,
            );
        });
        assert!(wrong_out.is_err(), "the output must hold m x n values");
    }
}
