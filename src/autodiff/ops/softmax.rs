//! Softmax and log-softmax along an axis (max-subtracted for stability).
//!
//! - softmax: `y = e^{x - m} / sum e^{x - m}`; backward `dx = y (g - sum(g y))` along the axis.
//! - log-softmax: `y = x - m - ln sum e^{x - m}`; backward `dx = g - e^y sum(g)` along the axis.
//!
//! Softmax rows sum to 1, so the gradient of their sum with respect to the logits is zero:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2, 3], vec![1.0, 2.0, 3.0, -1.0, 0.0, 5.0]).unwrap());
//! let y = t.softmax(x, 1).unwrap();
//! for b in 0..2 {
//!     assert!(((0..3).map(|c| t.value(y)[[b, c]]).sum::<f64>() - 1.0).abs() < 1e-12);
//! }
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert!(t.grad(x).unwrap().iter().all(|g| g.abs() < 1e-12));
//! ```

use ndarray::{Axis, Zip};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, GradSlots, Tape, Tensor, Var};

/// A recorded softmax (or log-softmax) along `axis`: backward reads the output `y`.
pub(crate) struct Softmax {
    x: Var,
    axis: usize,
    log: bool,
}

impl<T: Real> Backward<T> for Softmax {
    fn name(&self) -> &'static str {
        if self.log {
            "log_softmax"
        } else {
            "softmax"
        }
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let Softmax { x, axis, log } = *self;
        let mut dx = acc.zeros(y.shape());
        Zip::from(dx.lanes_mut(Axis(axis))).and(y.lanes(Axis(axis))).and(g.lanes(Axis(axis))).for_each(
            |mut d, yl, gl| {
                if log {
                    let gsum: T = gl.iter().copied().sum();
                    Zip::from(&mut d).and(&yl).and(&gl).for_each(|d, &yv, &gv| *d = gv - yv.exp_fast() * gsum);
                } else {
                    let dot: T = yl.iter().zip(gl.iter()).map(|(&a, &b)| a * b).sum();
                    Zip::from(&mut d).and(&yl).and(&gl).for_each(|d, &yv, &gv| *d = yv * (gv - dot));
                }
            },
        );
        acc.add(x, dx);
    }
}

impl<T: Real> Tape<T> {
    fn softmax_impl(&mut self, x: Var, axis: usize, log: bool) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        if axis >= shape.len() {
            return Err(AutodiffError::Axis { op: if log { "log_softmax" } else { "softmax" }, axis, shape });
        }
        let mut y = self.overwritten(&shape);
        Zip::from(y.lanes_mut(Axis(axis))).and(self.value(x).lanes(Axis(axis))).for_each(|mut yl, xl| {
            let m = xl.iter().copied().fold(T::neg_infinity(), T::max);
            let den: T = xl.iter().map(|&v| (v - m).exp_fast()).sum();
            if log {
                let lse = m + den.ln();
                Zip::from(&mut yl).and(&xl).for_each(|o, &v| *o = v - lse);
            } else {
                Zip::from(&mut yl).and(&xl).for_each(|o, &v| *o = (v - m).exp_fast() / den);
            }
        });
        Ok(self.push(y, &[x], Softmax { x, axis, log }))
    }

    /// Softmax along `axis`.
    pub fn softmax(&mut self, x: Var, axis: usize) -> Result<Var> {
        self.softmax_impl(x, axis, false)
    }

    /// Log-softmax along `axis`.
    pub fn log_softmax(&mut self, x: Var, axis: usize) -> Result<Var> {
        self.softmax_impl(x, axis, true)
    }
}
