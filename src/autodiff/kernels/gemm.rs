//! The general matrix product: `C = A B + beta C` on 2-D views of any strides, split across
//! rayon threads. The engine's own row kernel ([`super::rowgemm`]) does the forward products
//! and most weight gradients; this one is for the matmul backward's products whose operands are
//! strided views (`G B^T` with few rows, narrow weight gradients `A^T G`). Convolutions do not use
//! it: they run on their own kernels (`kernels/conv.rs`).
//!
//! Large products are cut into blocks of rows of `C` (or, when `C` has few rows, blocks of
//! columns), halved recursively with `rayon::join` so that work stealing spreads them over
//! however many threads the pool has. Each block is one `matrixmultiply` call
//! (`ndarray::linalg::general_mat_mul`). Splitting rows or columns never changes how any single
//! output element is summed — the same products over `k`, accumulated in the same order —
//! so the result is bit-identical for any thread count (tested below). The inner dimension is
//! never split, because that would change the summation order.

use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2, Axis};

use crate::autodiff::scalar::Real;

/// Below this many multiply-adds a product runs on the calling thread: a split would cost
/// more in packing and scheduling than it saves.
const MIN_PARALLEL_WORK: usize = 1 << 18;

/// Blocks are never thinner than this many rows/columns, to keep the kernels' tiles full.
const MIN_BLOCK: usize = 32;

/// `c = a b + beta c`.
pub fn gemm<T: Real>(a: ArrayView2<'_, T>, b: ArrayView2<'_, T>, beta: T, mut c: ArrayViewMut2<'_, T>) {
    debug_assert_eq!(a.ncols(), b.nrows());
    debug_assert_eq!((a.nrows(), b.ncols()), c.dim());
    if rayon::current_num_threads() == 1 {
        general_mat_mul(T::one(), &a, &b, beta, &mut c);
    } else {
        split(a, b, beta, c);
    }
}

fn split<T: Real>(a: ArrayView2<'_, T>, b: ArrayView2<'_, T>, beta: T, mut c: ArrayViewMut2<'_, T>) {
    let (m, n, k) = (c.nrows(), c.ncols(), a.ncols());
    if m * n * k < MIN_PARALLEL_WORK || (m < 2 * MIN_BLOCK && n < 2 * MIN_BLOCK) {
        general_mat_mul(T::one(), &a, &b, beta, &mut c);
    } else if m >= n || n < 2 * MIN_BLOCK {
        let mid = (m / 2).max(MIN_BLOCK);
        let (c1, c2) = c.split_at(Axis(0), mid);
        let (a1, a2) = a.split_at(Axis(0), mid);
        rayon::join(|| split(a1, b, beta, c1), || split(a2, b, beta, c2));
    } else {
        let mid = (n / 2).max(MIN_BLOCK);
        let (c1, c2) = c.split_at(Axis(1), mid);
        let (b1, b2) = b.split_at(Axis(1), mid);
        rayon::join(|| split(a, b1, beta, c1), || split(a, b2, beta, c2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use ndarray::Array2;

    fn product(a: &Array2<f32>, b: &Array2<f32>, threads: usize) -> Array2<f32> {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut c = Array2::from_elem((a.nrows(), b.ncols()), 0.5f32);
        pool.install(|| gemm(a.view(), b.view(), 0.25, c.view_mut()));
        c
    }

    #[test]
    fn splitting_rows_or_columns_gives_the_same_bits_as_one_call() {
        let mut g = Gen::new(4);
        // Tall (row split), wide (column split) and transposed-operand cases, awkward sizes.
        for (m, k, n) in [(301, 97, 77), (37, 211, 403), (130, 130, 130)] {
            let a = g.uniform(&[m, k], -1.0, 1.0).mapv(|v| v as f32).into_dimensionality().unwrap();
            let b = g.uniform(&[k, n], -1.0, 1.0).mapv(|v| v as f32).into_dimensionality().unwrap();
            let mut one_call = Array2::from_elem((m, n), 0.5f32);
            general_mat_mul(1.0, &a, &b, 0.25, &mut one_call);
            for threads in [1, 2, 3] {
                assert_eq!(product(&a, &b, threads), one_call, "{m}x{k}x{n} on {threads} threads");
            }
            let bt: Array2<f32> = b.t().as_standard_layout().into_owned();
            let mut c = Array2::from_elem((m, n), 0.5f32);
            rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap()
                .install(|| gemm(a.view(), bt.t(), 0.25, c.view_mut()));
            assert_eq!(c, one_call, "transposed view operand");
        }
    }

    #[test]
    fn the_product_is_right() {
        let a = Array2::from_shape_fn((70, 40), |(i, j)| (i as f64 - j as f64) * 0.01);
        let b = Array2::from_shape_fn((40, 90), |(i, j)| ((i * j) % 7) as f64 - 3.0);
        let mut c = Array2::zeros((70, 90));
        rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| gemm(a.view(), b.view(), 0.0, c.view_mut()));
        for (i, j) in [(0, 0), (69, 89), (33, 45)] {
            let want: f64 = (0..40).map(|l| a[[i, l]] * b[[l, j]]).sum();
            assert!((c[[i, j]] - want).abs() < 1e-12);
        }
    }
}
