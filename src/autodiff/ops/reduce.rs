//! Sums and means over axes: `y = scale * sum_{axes} x`, so every input element receives
//! `dx = scale * g` broadcast back over the reduced axes.

use ndarray::{Axis, IxDyn};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Grads, Op, Tape, Tensor, Var};

pub(crate) fn backward<T: Real>(
    acc: &mut Grads<'_, T>,
    x: Var,
    axes: &[usize],
    keepdim: bool,
    scale: T,
    g: &Tensor<T>,
) {
    let xs = acc.value(x).shape().to_vec();
    let mut gk = g.view();
    if !keepdim {
        // Reinsert the reduced axes (ascending, so earlier insertions don't shift later ones).
        for &ax in axes {
            gk = gk.insert_axis(Axis(ax));
        }
    }
    let gb = gk.broadcast(IxDyn(&xs)).expect("reduced shape broadcasts back");
    let mut dx = acc.zeros(&xs);
    ndarray::Zip::from(&mut dx).and(&gb).for_each(|d, &gv| *d = gv * scale);
    acc.add(x, dx);
}

impl<T: Real> Tape<T> {
    fn reduce(&mut self, op: &'static str, x: Var, axes: &[usize], keepdim: bool, mean: bool) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        let mut axes = axes.to_vec();
        axes.sort_unstable();
        axes.dedup();
        if let Some(&ax) = axes.iter().find(|&&a| a >= shape.len()) {
            return Err(AutodiffError::Axis { op, axis: ax, shape });
        }
        let count: usize = axes.iter().map(|&a| shape[a]).product();
        let scale = if mean { T::one() / T::c(count.max(1) as f64) } else { T::one() };
        let mut y = self.value(x).clone();
        for &ax in axes.iter().rev() {
            y = y.sum_axis(Axis(ax));
        }
        if keepdim {
            for &ax in &axes {
                y = y.insert_axis(Axis(ax));
            }
        }
        if mean {
            y.mapv_inplace(|v| v * scale);
        }
        Ok(self.push(y, &[x], Op::Sum { x, axes, keepdim, scale }))
    }

    /// Sum over `axes` (dropped from the shape unless `keepdim`).
    pub fn sum_axes(&mut self, x: Var, axes: &[usize], keepdim: bool) -> Result<Var> {
        self.reduce("sum_axes", x, axes, keepdim, false)
    }

    /// Mean over `axes` (dropped from the shape unless `keepdim`).
    pub fn mean_axes(&mut self, x: Var, axes: &[usize], keepdim: bool) -> Result<Var> {
        self.reduce("mean_axes", x, axes, keepdim, true)
    }

    /// Sum of every element, as a 0-d tensor.
    pub fn sum_all(&mut self, x: Var) -> Var {
        let axes: Vec<usize> = (0..self.shape(x).len()).collect();
        self.reduce("sum_all", x, &axes, false, false).expect("all axes are in range")
    }

    /// Mean of every element, as a 0-d tensor.
    pub fn mean_all(&mut self, x: Var) -> Var {
        let axes: Vec<usize> = (0..self.shape(x).len()).collect();
        self.reduce("mean_all", x, &axes, false, true).expect("all axes are in range")
    }
}
