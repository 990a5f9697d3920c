//! The one door to SGEMM (`matrixmultiply::sgemm`): a [`Matrix`] view knows
//! its shape and strides, and [`sgemm`] checks that the shapes agree and that
//! every slice holds what the strides reach before the one `unsafe` call.
//!
//! Architecture invariant: this is the only `unsafe` in `features`
//! (`tests/tidy.rs` keeps it so). The checks are `assert!`s, not
//! `debug_assert!`s: they are what makes the call sound, and they cost
//! nothing next to the m x k x n multiply-adds.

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
