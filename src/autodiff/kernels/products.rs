//! The matrix product's gradients below the op ([`crate::autodiff::ops::matmul`]): for each of
//! `dA = G B^T` and `dB = A^T G`, which kernel runs it, chosen by shape. Either choice computes
//! the same product; the thresholds only trade a transposed copy or a strided read for speed.
//!
//! ```text
//! grad_lhs  m >= ROW_KERNEL_MIN_ROWS: B^T copied once, then the row kernel (rowgemm)
//!           fewer rows: the strided GEMM (matrixmultiply) reads B^T as a view
//! grad_rhs  n >= ROW_KERNEL_MIN_COLS: the row kernel reads A by columns in place
//!           narrower: the strided GEMM
//! ```

use ndarray::{ArrayView2, ArrayViewMut2};

use super::gemm::gemm as par_gemm;
use super::rowgemm::{gemm_rows, gemm_rows_at, transpose};
use crate::autodiff::scalar::Real;

/// Output columns from which a weight gradient runs on the row kernel (one full tile).
pub(crate) const ROW_KERNEL_MIN_COLS: usize = 32;

/// Rows from which an input gradient runs on the row kernel, paying for a transposed copy of
/// the right operand (`k n` elements against the product's `m k n` multiply-adds).
pub(crate) const ROW_KERNEL_MIN_ROWS: usize = 256;

/// `da [m, k] = g [m, n] b^T` with `b [k, n]`, all row-major; `da` is overwritten.
pub(crate) fn grad_lhs<T: Real>(g: &[T], b: &[T], da: &mut [T], m: usize, n: usize, k: usize) {
    if m >= ROW_KERNEL_MIN_ROWS {
        // With many rows, B^T is formed once and the row kernel runs.
        let mut bt = vec![T::zero(); k * n];
        transpose(b, k, n, &mut bt);
        gemm_rows(g, &bt, da, m, n, k);
    } else {
        // With few, the transposed copy of a large weight would cost more than the product, so
        // the general GEMM reads B^T as a strided view.
        let bv = ArrayView2::from_shape((k, n), b).expect("k x n");
        let gv = ArrayView2::from_shape((m, n), g).expect("m x n");
        par_gemm(gv, bv.t(), T::zero(), ArrayViewMut2::from_shape((m, k), da).expect("m x k"));
    }
}

/// `db [k, n] = a^T g` with `a [m, k]`, `g [m, n]`, all row-major; `db` is overwritten.
pub(crate) fn grad_rhs<T: Real>(a: &[T], g: &[T], db: &mut [T], m: usize, k: usize, n: usize) {
    if n >= ROW_KERNEL_MIN_COLS {
        // With at least one full tile of columns the row kernel reads A by columns in place.
        gemm_rows_at(a, g, db, k, m, n, false);
    } else {
        let av = ArrayView2::from_shape((m, k), a).expect("m x k");
        let gv = ArrayView2::from_shape((m, n), g).expect("m x n");
        par_gemm(av.t(), gv, T::zero(), ArrayViewMut2::from_shape((k, n), db).expect("k x n"));
    }
}
