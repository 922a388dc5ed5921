//! Softmax within groups of rows: for every segment `s` and column `c`,
//! `y[e, c] = exp(x[e, c] - m[s, c]) / sum_{e': idx[e'] = s} exp(x[e', c] - m[s, c])`,
//! where `idx[e] = s` and `m[s, c]` is the segment's maximum (subtracted so `exp` never
//! overflows; it cancels in the ratio). This is attention over a node's incoming edges.
//!
//! Backward, per segment and column (the softmax Jacobian `diag(y) - y y^T` applied to `g`):
//! `dx[e] = y[e] (g[e] - sum_{e' in s} y[e'] g[e'])`.

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::ops::index::{check_indices, row_len};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Grads, Indices, Op, Tape, Tensor, Var};

pub(crate) fn segment_softmax_backward<T: Real>(
    acc: &mut Grads<'_, T>,
    x: Var,
    index: &[usize],
    num: usize,
    y: &Tensor<T>,
    g: &Tensor<T>,
) {
    let rl = row_len(y.shape());
    let (ys, gs) = (y.as_slice().expect("row-major"), g.as_slice().expect("row-major"));
    // dot[s, c] = sum over the segment of y * g.
    let mut dot = vec![T::zero(); num * rl];
    for (e, &s) in index.iter().enumerate() {
        for c in 0..rl {
            dot[s * rl + c] += ys[e * rl + c] * gs[e * rl + c];
        }
    }
    let dx = acc.slot(x).as_slice_mut().expect("row-major");
    for (e, &s) in index.iter().enumerate() {
        for c in 0..rl {
            let k = e * rl + c;
            dx[k] += ys[k] * (gs[k] - dot[s * rl + c]);
        }
    }
}

impl<T: Real> Tape<T> {
    /// Softmax over the rows that share a segment id, column by column (see the module docs).
    /// `x` is `[E, ...]`, `index` has `E` entries `< num`. Segments with no rows are allowed.
    pub fn segment_softmax(&mut self, x: Var, index: &Indices, num: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        if shape.is_empty() || index.len() != shape[0] {
            return Err(AutodiffError::Shape {
                op: "segment_softmax",
                lhs: shape,
                rhs: vec![index.len()],
                reason: "the index must have one entry per row of x".into(),
            });
        }
        check_indices("segment_softmax", index, num)?;
        let rl = row_len(&shape);
        let mut y = self.zeros(&shape);
        {
            let xs = self.value(x).as_slice().expect("row-major");
            let ys = y.as_slice_mut().expect("row-major");
            let mut max = vec![T::neg_infinity(); num * rl];
            for (e, &s) in index.iter().enumerate() {
                for c in 0..rl {
                    let m = &mut max[s * rl + c];
                    *m = m.max(xs[e * rl + c]);
                }
            }
            let mut den = vec![T::zero(); num * rl];
            for (e, &s) in index.iter().enumerate() {
                for c in 0..rl {
                    let v = (xs[e * rl + c] - max[s * rl + c]).exp();
                    ys[e * rl + c] = v;
                    den[s * rl + c] += v;
                }
            }
            for (e, &s) in index.iter().enumerate() {
                for c in 0..rl {
                    ys[e * rl + c] /= den[s * rl + c];
                }
            }
        }
        Ok(self.push(y, &[x], Op::SegmentSoftmax { x, index: index.clone(), num }))
    }
}
