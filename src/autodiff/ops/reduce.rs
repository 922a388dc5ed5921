//! Sums and means over axes: `y = scale * sum_{axes} x`, so every input element receives
//! `dx = scale * g` broadcast back over the reduced axes.
//!
//! The mean of each row of a `[2, 3]` tensor: every input element gets `1/3` of its row's gradient:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap());
//! let m = t.mean_axes(x, &[1], false).unwrap();
//! assert_eq!(t.shape(m), &[2]);
//! assert!((t.value(m)[0] - 2.0).abs() < 1e-12 && (t.value(m)[1] - 5.0).abs() < 1e-12);
//! let s = t.sum_all(m);
//! t.backward(s).unwrap();
//! assert!(t.grad(x).unwrap().iter().all(|&g| (g - 1.0 / 3.0).abs() < 1e-15));
//! ```

use ndarray::{Axis, IxDyn};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

/// A recorded sum (or mean, with `scale = 1/count`) over the sorted, deduplicated `axes`.
pub(crate) struct Sum<T> {
    x: Var,
    axes: Vec<usize>,
    keepdim: bool,
    scale: T,
}

impl<T: Real> Backward<T> for Sum<T> {
    fn name(&self) -> &'static str {
        "sum"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, axes, keepdim, scale) = (self.x, &self.axes, self.keepdim, self.scale);
        let xs = acc.value(x).shape().to_vec();
        let mut dx = acc.zeros(&xs);
        let gs = g.flat();
        let d = dx.flat_mut();
        match layout(&xs, axes) {
            // Each output element fanned in one contiguous run (trailing axes) or one element of
            // every row (leading axes): write the gradient straight back.
            Layout::Trailing if !gs.is_empty() => {
                let run = d.len() / gs.len();
                d.chunks_exact_mut(run).zip(gs).for_each(|(c, &gv)| c.fill(gv * scale));
            }
            Layout::Leading if !gs.is_empty() => {
                d.chunks_exact_mut(gs.len())
                    .for_each(|row| row.iter_mut().zip(gs).for_each(|(o, &gv)| *o = gv * scale));
            }
            _ => {
                let mut gk = g.view();
                if !keepdim {
                    // Reinsert the reduced axes (ascending, so earlier insertions don't shift
                    // later ones).
                    for &ax in axes {
                        gk = gk.insert_axis(Axis(ax));
                    }
                }
                let gb = gk.broadcast(IxDyn(&xs)).expect("reduced shape broadcasts back");
                ndarray::Zip::from(&mut dx).and(&gb).for_each(|d, &gv| *d = gv * scale);
            }
        }
        acc.add(x, dx);
    }
}

/// Where the reduced axes sit.
enum Layout {
    /// The last axes: each output element sums one contiguous run.
    Trailing,
    /// The first axes: the input is a stack of output-shaped rows.
    Leading,
    /// Anywhere else.
    Mixed,
}

/// Classifies sorted, deduplicated `axes` of a tensor of `shape`.
fn layout(shape: &[usize], axes: &[usize]) -> Layout {
    let first = axes.first().copied().unwrap_or(shape.len());
    let contiguous = axes.iter().enumerate().all(|(i, &a)| a == first + i);
    if contiguous && axes.last() == Some(&(shape.len().wrapping_sub(1))) {
        Layout::Trailing
    } else if contiguous && first == 0 {
        Layout::Leading
    } else {
        Layout::Mixed
    }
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
        let mut kept = shape.clone();
        axes.iter().for_each(|&a| kept[a] = 1);
        // The reduced axes are trailing (rows of contiguous runs) or leading (sum of rows) in
        // the common cases; both are plain loops. Anything else goes through ndarray.
        let n: usize = kept.iter().product();
        let mut data = self.pool.zeros(n);
        let xs = self.value(x).flat();
        let kind = layout(&shape, &axes);
        if n == 0 || xs.is_empty() {
            // Nothing to sum: a sum over an empty axis is zero.
        } else if matches!(kind, Layout::Trailing) {
            let run = xs.len() / n;
            data.iter_mut().zip(xs.chunks_exact(run)).for_each(|(o, c)| *o = c.iter().copied().sum::<T>() * scale);
        } else if matches!(kind, Layout::Leading) {
            for row in xs.chunks_exact(n) {
                data.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
            }
            data.iter_mut().for_each(|o| *o *= scale);
        } else {
            let mut y = self.value(x).clone();
            for &ax in axes.iter().rev() {
                y = y.sum_axis(Axis(ax));
            }
            data.iter_mut().zip(y.iter()).for_each(|(o, &v)| *o = v * scale);
        }
        let out_shape: Vec<usize> = if keepdim {
            kept
        } else {
            shape.iter().enumerate().filter(|(i, _)| !axes.contains(i)).map(|(_, &d)| d).collect()
        };
        let y = self.array(&out_shape, data);
        Ok(self.push(y, &[x], Sum { x, axes, keepdim, scale }))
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
