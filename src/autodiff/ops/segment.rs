//! Softmax within groups of rows: for every segment `s` and column `c`,
//! `y[e, c] = exp(x[e, c] - m[s, c]) / sum_{e': idx[e'] = s} exp(x[e', c] - m[s, c])`,
//! where `idx[e] = s` and `m[s, c]` is the segment's maximum (subtracted so `exp` never
//! overflows; it cancels in the ratio). This is attention over a node's incoming edges.
//!
//! Backward, per segment and column (the softmax Jacobian `diag(y) - y y^T` applied to `g`):
//! `dx[e] = y[e] (g[e] - sum_{e' in s} y[e'] g[e'])`.
//!
//! This op has no separate fast path: its forward and backward are the plain loops over the
//! rows that these formulas describe, so the code below is its own reference.
//!
//! Three equal scores in segment 0 get weight 1/3 each and the lone row of segment 1 weight 1;
//! the gradient of `y_0` is `y_0 (1 - y_0) = 2/9` for row 0 and `-y_0 y_1 = -1/9` for rows 1, 2:
//!
//! ```
//! use mmdegat::autodiff::{Indices, Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![4, 1], vec![0.0, 0.0, 0.0, 7.0]).unwrap());
//! let idx: Indices = vec![0, 0, 0, 1].into();
//! let y = t.segment_softmax(x, &idx, 2).unwrap();
//! let want = [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 1.0];
//! assert!(t.value(y).iter().zip(want).all(|(&v, w)| (v - w).abs() < 1e-12));
//! let pick = t.constant(Tensor::from_shape_vec(vec![4, 1], vec![1.0, 0.0, 0.0, 0.0]).unwrap());
//! let y0 = t.mul(y, pick).unwrap();
//! let s = t.sum_all(y0);
//! t.backward(s).unwrap();
//! let want = [2.0 / 9.0, -1.0 / 9.0, -1.0 / 9.0, 0.0];
//! assert!(t.grad(x).unwrap().iter().zip(want).all(|(&g, w)| (g - w).abs() < 1e-12));
//! ```

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::ops::index::{check_indices, row_len};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Indices, Tape, Tensor, Var};

/// A recorded segment softmax over `num` segments: backward reads the output `y`.
pub(crate) struct SegmentSoftmax {
    x: Var,
    index: Indices,
    num: usize,
}

impl<T: Real> Backward<T> for SegmentSoftmax {
    fn name(&self) -> &'static str {
        "segment_softmax"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let (x, index, num) = (self.x, &self.index[..], self.num);
        let rl = row_len(y.shape());
        let (ys, gs) = (y.flat(), g.flat());
        // dot[s, c] = sum over the segment of y * g.
        let mut dot = vec![T::zero(); num * rl];
        for (e, &s) in index.iter().enumerate() {
            for c in 0..rl {
                dot[s * rl + c] += ys[e * rl + c] * gs[e * rl + c];
            }
        }
        let dx = acc.slot(x).flat_mut();
        for (e, &s) in index.iter().enumerate() {
            for c in 0..rl {
                let k = e * rl + c;
                dx[k] += ys[k] * (gs[k] - dot[s * rl + c]);
            }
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
        let mut y = self.overwritten(&shape);
        {
            let xs = self.value(x).flat();
            let ys = y.flat_mut();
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
                    // libm's exp: this indexed loop does not vectorise, and one scalar call
                    // beats the scalar polynomial.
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
        Ok(self.push(y, &[x], SegmentSoftmax { x, index: index.clone(), num }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn each_segment_sums_to_one_and_empty_segments_are_fine() {
        let mut tape = Tape::<f64>::new();
        // Huge scores: without max subtraction exp would overflow to inf.
        let x = tape.constant(
            Tensor::from_shape_vec(vec![5, 2], vec![1000.0, 1.0, 999.0, 2.0, -5.0, 3.0, 0.0, 4.0, 7.0, -1.0]).unwrap(),
        );
        let idx: Indices = Arc::from(vec![2, 2, 0, 2, 0]);
        let y = tape.segment_softmax(x, &idx, 4).unwrap();
        let v = tape.value(y);
        assert!(v.iter().all(|p| p.is_finite() && *p >= 0.0));
        for seg in [0, 2] {
            for col in 0..2 {
                let s: f64 = (0..5).filter(|&e| idx[e] == seg).map(|e| v[[e, col]]).sum();
                assert!((s - 1.0).abs() < 1e-12, "segment {seg} column {col} sums to {s}");
            }
        }
        // The single-column ratio of the two big scores is e^1 : 1.
        assert!((v[[0, 0]] / v[[1, 0]] - 1f64.exp()).abs() < 1e-9);
    }

    #[test]
    fn bad_indices_are_errors() {
        let mut tape = Tape::<f64>::new();
        let x = tape.constant(Tensor::zeros(vec![3, 2]));
        let msg = tape.segment_softmax(x, &Arc::from(vec![0, 5, 1]), 4).unwrap_err().to_string();
        assert!(msg.contains("index 5") && msg.contains("bound 4"), "{msg}");
        assert!(tape.segment_softmax(x, &Arc::from(vec![0, 1]), 4).is_err(), "length mismatch");
        assert!(tape.scatter_add(x, &Arc::from(vec![0, 1]), 4).is_err(), "length mismatch");
        assert!(tape.index_select(x, &Arc::from(vec![3])).is_err(), "row 3 of 3");
    }

    #[test]
    fn scatter_add_is_the_adjoint_of_index_select() {
        // <index_select(x), y> == <x, scatter_add(y)> for any x, y.
        let idx: Indices = Arc::from(vec![1, 0, 1, 1, 3]);
        let x = Tensor::from_shape_fn(vec![4, 2], |d| (d[0] * 2 + d[1]) as f64 - 3.0);
        let y = Tensor::from_shape_fn(vec![5, 2], |d| 0.5 * (d[0] as f64) - (d[1] as f64));
        let mut tape = Tape::new();
        let (xi, yi) = (tape.constant(x.clone()), tape.constant(y.clone()));
        let gx = tape.index_select(xi, &idx).unwrap();
        let sy = tape.scatter_add(yi, &idx, 4).unwrap();
        let lhs: f64 = (tape.value(gx) * &y).sum();
        let rhs: f64 = (&x * tape.value(sy)).sum();
        assert!((lhs - rhs).abs() < 1e-12);
    }
}
