//! Matrix products, the engine's main arithmetic. `C = A B` gives `dA += G B^T` and
//! `dB += A^T G`. The forward product runs on the engine's row kernel
//! ([`crate::autodiff::kernels::rowgemm`]); the two gradient products go through
//! [`crate::autodiff::kernels::products`], which picks a kernel for each by its shape.
//!
//! The same backward written the plain way, one `dot` per product, is
//! [`matmul_backward_reference`]: read it first, then the fast one as the same two products on
//! faster kernels (a test checks that they agree).
//!
//! Supported shapes:
//! - `[m, k] x [k, n] -> [m, n]`
//! - `[b, m, k] x [b, k, n] -> [b, m, n]` (one product per batch entry)
//! - `[b, m, k] x [k, n] -> [b, m, n]` (a shared right matrix: computed as one `[b m, k]` GEMM)
//!
//! `C = A B` with `L = sum(C)`, so `G` is all ones: `dA = G B^T` holds the row sums of `B`, and
//! `dB = A^T G` repeats `A`'s entries along each row:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let a = t.param(Tensor::from_shape_vec(vec![1, 2], vec![1.0, 2.0]).unwrap());
//! let b = t.param(Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap());
//! let c = t.matmul(a, b).unwrap();
//! assert_eq!(t.value(c).as_slice().unwrap(), &[7.0, 10.0]);
//! let s = t.sum_all(c);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(a).unwrap().as_slice().unwrap(), &[3.0, 7.0]);
//! assert_eq!(t.grad(b).unwrap().as_slice().unwrap(), &[1.0, 1.0, 2.0, 2.0]);
//! ```

use ndarray::{Axis, Ix2};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::kernels::products;
use crate::autodiff::kernels::rowgemm::gemm_rows;
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

#[derive(Clone, Copy)]
enum Layout {
    /// `[m, k] x [k, n]`, or `[b, m, k] x [k, n]` flattened to `[b m, k] x [k, n]`.
    Flat { rows: usize },
    /// `[b, m, k] x [b, k, n]`.
    Batched,
}

fn layout(a: &[usize], b: &[usize]) -> Result<(Layout, Vec<usize>)> {
    let err = |reason: String| AutodiffError::Shape { op: "matmul", lhs: a.to_vec(), rhs: b.to_vec(), reason };
    match (a.len(), b.len()) {
        (2, 2) | (3, 2) => {
            let (k, n) = (b[0], b[1]);
            if a[a.len() - 1] != k {
                return Err(err(format!("inner dimensions {} and {k} differ", a[a.len() - 1])));
            }
            let rows = a[..a.len() - 1].iter().product();
            let mut out = a[..a.len() - 1].to_vec();
            out.push(n);
            Ok((Layout::Flat { rows }, out))
        }
        (3, 3) => {
            if a[0] != b[0] {
                return Err(err(format!("batch sizes {} and {} differ", a[0], b[0])));
            }
            if a[2] != b[1] {
                return Err(err(format!("inner dimensions {} and {} differ", a[2], b[1])));
            }
            Ok((Layout::Batched, vec![a[0], a[1], b[2]]))
        }
        _ => Err(err("expected [m,k]x[k,n], [b,m,k]x[b,k,n] or [b,m,k]x[k,n]".into())),
    }
}

/// The recorded product `a b`: backward reads the two inputs' values, nothing is saved.
pub(crate) struct Matmul {
    a: Var,
    b: Var,
}

impl<T: Real> Backward<T> for Matmul {
    fn name(&self) -> &'static str {
        "matmul"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.a, self.b]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let Matmul { a, b } = *self;
        let (sa, sb) = (acc.value(a).shape().to_vec(), acc.value(b).shape().to_vec());
        let (lay, _) = layout(&sa, &sb).expect("checked in forward");
        // Per product: (batch entries, rows m, inner k, columns n) of `[m, k] x [k, n]`.
        let (batch, m, k, n) = match lay {
            Layout::Flat { rows } => (1, rows, sb[0], sb[1]),
            Layout::Batched => (sa[0], sa[1], sa[2], sb[2]),
        };
        let gs = g.flat();
        let batched = matches!(lay, Layout::Batched);
        if acc.wants(a) {
            // dA = G B^T, for each product.
            let mut da = acc.overwritten(&sa);
            {
                let (bs, das) = (acc.value(b).flat(), da.flat_mut());
                for i in 0..batch {
                    let bi = if batched { &bs[i * k * n..(i + 1) * k * n] } else { bs };
                    let (gi, di) = (&gs[i * m * n..(i + 1) * m * n], &mut das[i * m * k..(i + 1) * m * k]);
                    products::grad_lhs(gi, bi, di, m, n, k);
                }
            }
            acc.add(a, da);
        }
        if acc.wants(b) {
            // dB = A^T G, for each product.
            let mut db = acc.overwritten(&sb);
            {
                let (as_, dbs) = (acc.value(a).flat(), db.flat_mut());
                for i in 0..batch {
                    let ai = &as_[i * m * k..(i + 1) * m * k];
                    let gi = &gs[i * m * n..(i + 1) * m * n];
                    let di = if batched { &mut dbs[i * k * n..(i + 1) * k * n] } else { &mut dbs[..] };
                    products::grad_rhs(ai, gi, di, m, k, n);
                }
            }
            acc.add(b, db);
        }
    }
}

/// The matmul backward in plain tensor form: `dA = G B^T` and `dB = A^T G` for each product,
/// with ndarray's `dot`, for inputs `a`, `b` (any shapes [`Tape::matmul`] accepts) and output
/// gradient `g`; returns `(dA, dB)`.
///
/// It is the definition the tape's backward is tested against. That one computes the same
/// products on faster kernels chosen by shape, so the two agree to rounding, and bit for bit
/// where it uses the strided GEMM (the same `matrixmultiply` product `dot` runs).
///
/// ```
/// use mmdegat::autodiff::ops::matmul::matmul_backward_reference;
/// use mmdegat::autodiff::Tensor;
/// let a = Tensor::from_shape_vec(vec![1, 2], vec![1.0, 2.0]).unwrap();
/// let b = Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
/// let (da, db) = matmul_backward_reference(&a, &b, &Tensor::ones(vec![1, 2])).unwrap();
/// assert_eq!(da.as_slice().unwrap(), &[3.0, 7.0]); // row sums of B
/// assert_eq!(db.as_slice().unwrap(), &[1.0, 1.0, 2.0, 2.0]); // A's entries along each row
/// ```
pub fn matmul_backward_reference<T: Real>(
    a: &Tensor<T>,
    b: &Tensor<T>,
    g: &Tensor<T>,
) -> Result<(Tensor<T>, Tensor<T>)> {
    let (lay, out) = layout(a.shape(), b.shape())?;
    super::check_output_grad("matmul_backward_reference", &out, g.shape())?;
    match lay {
        // One product; a batch sharing the right matrix is one product of its stacked rows.
        Layout::Flat { rows } => {
            let (k, n) = (b.shape()[0], b.shape()[1]);
            let a2 = a.to_shape((rows, k)).expect("rows x k");
            let b2 = b.to_shape((k, n)).expect("k x n");
            let g2 = g.to_shape((rows, n)).expect("rows x n");
            let da = g2.dot(&b2.t());
            let db = a2.t().dot(&g2);
            Ok((da.to_shape(a.shape()).expect("a's shape").into_owned(), db.into_dyn()))
        }
        // One product per batch entry.
        Layout::Batched => {
            let (mut da, mut db) = (Tensor::zeros(a.raw_dim()), Tensor::zeros(b.raw_dim()));
            for i in 0..a.shape()[0] {
                let [ai, bi, gi] =
                    [a, b, g].map(|t| t.index_axis(Axis(0), i).into_dimensionality::<Ix2>().expect("2-D"));
                da.index_axis_mut(Axis(0), i).assign(&gi.dot(&bi.t()));
                db.index_axis_mut(Axis(0), i).assign(&ai.t().dot(&gi));
            }
            Ok((da, db))
        }
    }
}

impl<T: Real> Tape<T> {
    /// Matrix product (see the module docs for the accepted shapes).
    pub fn matmul(&mut self, a: Var, b: Var) -> Result<Var> {
        let (lay, out_shape) = layout(self.shape(a), self.shape(b))?;
        let mut y = self.overwritten(&out_shape);
        // The forward product runs on `rowgemm`, whose rows do not depend on how many rows the
        // product has (see there); the backward products keep the general strided GEMM.
        let n = out_shape[out_shape.len() - 1];
        let (av, bv) = (self.value(a).flat(), self.value(b).flat());
        let ys = y.flat_mut();
        match lay {
            Layout::Flat { rows } => gemm_rows(av, bv, ys, rows, av.len() / rows.max(1), n),
            Layout::Batched => {
                let (batch, m) = (out_shape[0], out_shape[1]);
                let k = self.shape(a)[2];
                for i in 0..batch {
                    let (ai, bi) = (&av[i * m * k..(i + 1) * m * k], &bv[i * k * n..(i + 1) * k * n]);
                    gemm_rows(ai, bi, &mut ys[i * m * n..(i + 1) * m * n], m, k, n);
                }
            }
        }
        Ok(self.push(y, &[a, b], Matmul { a, b }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::autodiff::kernels::products::{ROW_KERNEL_MIN_COLS, ROW_KERNEL_MIN_ROWS};

    fn naive(a: &Tensor<f64>, b: &Tensor<f64>) -> Vec<f64> {
        let (m, k, n) = (a.shape()[0], a.shape()[1], b.shape()[1]);
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|l| a[[i, l]] * b[[l, j]]).sum();
            }
        }
        out
    }

    #[test]
    fn products_match_the_definition_for_every_layout() {
        let mut g = Gen::new(11);
        let (a, b) = (g.uniform(&[5, 7], -1.0, 1.0), g.uniform(&[7, 3], -1.0, 1.0));
        let mut tape = Tape::new();
        let (ai, bi) = (tape.constant(a.clone()), tape.constant(b.clone()));
        let y = tape.matmul(ai, bi).unwrap();
        let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-12);
        assert!(close(tape.value(y).as_slice().unwrap(), &naive(&a, &b)));
        // Batched and shared-right layouts agree with per-batch 2-D products.
        let a3 = g.uniform(&[2, 5, 7], -1.0, 1.0);
        let b3 = g.uniform(&[2, 7, 3], -1.0, 1.0);
        let (a3i, b3i) = (tape.constant(a3.clone()), tape.constant(b3.clone()));
        let yb = tape.matmul(a3i, b3i).unwrap();
        let ys = tape.matmul(a3i, bi).unwrap();
        for i in 0..2 {
            let ai2 = a3.index_axis(Axis(0), i).to_owned().into_dyn();
            let bi2 = b3.index_axis(Axis(0), i).to_owned().into_dyn();
            assert!(close(tape.value(yb).index_axis(Axis(0), i).to_owned().as_slice().unwrap(), &naive(&ai2, &bi2)));
            assert!(close(tape.value(ys).index_axis(Axis(0), i).to_owned().as_slice().unwrap(), &naive(&ai2, &b)));
        }
    }

    /// The tape's `(dA, dB)` for the output gradient `g`.
    fn fast_backward(a: &Tensor<f64>, b: &Tensor<f64>, g: &Tensor<f64>) -> (Tensor<f64>, Tensor<f64>) {
        let mut tape = Tape::new();
        let (ai, bi) = (tape.param(a.clone()), tape.param(b.clone()));
        let y = tape.matmul(ai, bi).unwrap();
        tape.backward_with(y, g.clone()).unwrap();
        (tape.grad(ai).unwrap().clone(), tape.grad(bi).unwrap().clone())
    }

    fn bits(t: &Tensor<f64>) -> Vec<u64> {
        t.iter().map(|v| v.to_bits()).collect()
    }

    fn max_diff(x: &Tensor<f64>, y: &Tensor<f64>) -> f64 {
        assert_eq!(x.shape(), y.shape());
        x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn backward_matches_the_plain_reference_on_every_layout_and_kernel() {
        let mut gen = Gen::new(12);
        // Every layout, with each gradient on the strided GEMM (dA with few rows, narrow dB) and
        // on the row kernel (ROW_KERNEL_MIN_ROWS rows or more, ROW_KERNEL_MIN_COLS columns).
        let cases: [(&[usize], &[usize]); 7] = [
            (&[5, 7], &[7, 3]),
            (&[6, 9], &[9, 40]),
            (&[300, 8], &[8, 5]),
            (&[3, 100, 4], &[4, 2]),
            (&[2, 4, 6], &[6, 33]),
            (&[2, 5, 7], &[2, 7, 3]),
            (&[2, 260, 3], &[2, 3, 36]),
        ];
        for (sa, sb) in cases {
            let (a, b) = (gen.uniform(sa, -1.0, 1.0), gen.uniform(sb, -1.0, 1.0));
            let (_, out) = layout(sa, sb).unwrap();
            let g = gen.uniform(&out, -1.0, 1.0);
            let (da, db) = fast_backward(&a, &b, &g);
            let (ra, rb) = matmul_backward_reference(&a, &b, &g).unwrap();
            assert!(max_diff(&da, &ra) < 1e-12, "{sa:?}x{sb:?} dA: {}", max_diff(&da, &ra));
            assert!(max_diff(&db, &rb) < 1e-12, "{sa:?}x{sb:?} dB: {}", max_diff(&db, &rb));
            // The rows of one product: all of a's rows when b is shared, a batch entry's otherwise.
            let m = if sb.len() == 2 { sa[..sa.len() - 1].iter().product() } else { sa[1] };
            if m < ROW_KERNEL_MIN_ROWS {
                assert_eq!(bits(&da), bits(&ra), "{sa:?}x{sb:?}: dA on the strided GEMM");
            }
            if sb[sb.len() - 1] < ROW_KERNEL_MIN_COLS {
                assert_eq!(bits(&db), bits(&rb), "{sa:?}x{sb:?}: dB on the strided GEMM");
            }
        }
        let (a, b) = (Tensor::<f64>::zeros(vec![2, 3]), Tensor::zeros(vec![3, 4]));
        assert!(matmul_backward_reference(&a, &b, &Tensor::zeros(vec![2, 5])).is_err(), "g of the wrong shape");
    }

    #[test]
    fn mismatched_shapes_name_both() {
        let mut tape = Tape::<f32>::new();
        let a = tape.constant(Tensor::zeros(vec![2, 3]));
        let b = tape.constant(Tensor::zeros(vec![4, 5]));
        let msg = tape.matmul(a, b).unwrap_err().to_string();
        assert!(msg.contains("[2, 3]") && msg.contains("[4, 5]") && msg.contains("inner"), "{msg}");
        let c = tape.constant(Tensor::zeros(vec![2, 2, 2, 2]));
        assert!(tape.matmul(c, b).is_err());
    }
}
