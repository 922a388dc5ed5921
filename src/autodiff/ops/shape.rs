//! Ops that move data without arithmetic. Each backward is the inverse movement of the gradient:
//! reshape back, permute by the inverse permutation, split a concatenation, zero-pad a slice.
//! Every output is row-major, so later ops can treat values as flat slices.
//!
//! A slice keeps columns 1..3 of each row; its backward zero-pads the gradient back to the input's
//! shape, so the dropped column gets nothing:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap());
//! let y = t.slice(x, 1, 1, 3).unwrap();
//! assert_eq!(t.value(y).as_slice().unwrap(), &[2.0, 3.0, 5.0, 6.0]);
//! let flat = t.reshape(y, &[4]).unwrap(); // same elements, row-major
//! let s = t.sum_all(flat);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[0.0, 1.0, 1.0, 0.0, 1.0, 1.0]);
//! ```

use ndarray::{Axis, IxDyn, Slice};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

/// A recorded reshape: backward copies the gradient back into the input's shape.
pub(crate) struct Reshape {
    x: Var,
}

impl<T: Real> Backward<T> for Reshape {
    fn name(&self) -> &'static str {
        "reshape"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let x = self.x;
        let xs = acc.value(x).shape().to_vec();
        let mut dx = acc.zeros(&xs);
        dx.flat_mut().copy_from_slice(g.flat());
        acc.add(x, dx);
    }
}

/// A recorded axis permutation: output axis `i` is input axis `axes[i]`.
pub(crate) struct Permute {
    x: Var,
    axes: Vec<usize>,
}

impl<T: Real> Backward<T> for Permute {
    fn name(&self) -> &'static str {
        "permute"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, axes) = (self.x, &self.axes);
        let mut inverse = vec![0; axes.len()];
        for (i, &a) in axes.iter().enumerate() {
            inverse[a] = i;
        }
        let xs = acc.value(x).shape().to_vec();
        let mut dx = acc.zeros(&xs);
        dx.assign(&g.view().permuted_axes(IxDyn(&inverse)));
        acc.add(x, dx);
    }
}

/// A recorded concatenation of `xs` along `axis`.
pub(crate) struct Concat {
    xs: Vec<Var>,
    axis: usize,
}

impl<T: Real> Backward<T> for Concat {
    fn name(&self) -> &'static str {
        "concat"
    }

    fn inputs(&self) -> Vec<Var> {
        self.xs.clone()
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (xs, axis) = (&self.xs, self.axis);
        let mut start = 0;
        for &x in xs {
            let len = acc.value(x).shape()[axis];
            if acc.wants(x) {
                let shape = acc.value(x).shape().to_vec();
                let mut dx = acc.zeros(&shape);
                dx.assign(&g.slice_axis(Axis(axis), Slice::from(start..start + len)));
                acc.add(x, dx);
            }
            start += len;
        }
    }
}

/// A recorded slice along `axis` from `start` (its length is the gradient's).
pub(crate) struct AxisSlice {
    x: Var,
    axis: usize,
    start: usize,
}

impl<T: Real> Backward<T> for AxisSlice {
    fn name(&self) -> &'static str {
        "slice"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let AxisSlice { x, axis, start } = *self;
        let len = g.shape()[axis];
        acc.slot(x).slice_axis_mut(Axis(axis), Slice::from(start..start + len)).scaled_add(T::one(), g);
    }
}

impl<T: Real> Tape<T> {
    /// The same elements (row-major order) in a new shape with the same element count.
    pub fn reshape(&mut self, x: Var, shape: &[usize]) -> Result<Var> {
        if shape.iter().product::<usize>() != self.value(x).len() {
            return Err(AutodiffError::Shape {
                op: "reshape",
                lhs: self.shape(x).to_vec(),
                rhs: shape.to_vec(),
                reason: "element counts differ".into(),
            });
        }
        let mut y = self.overwritten(shape);
        y.flat_mut().copy_from_slice(self.value(x).flat());
        Ok(self.push(y, &[x], Reshape { x }))
    }

    /// Reorders axes: output axis `i` is input axis `axes[i]`.
    pub fn permute(&mut self, x: Var, axes: &[usize]) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        let mut seen = vec![false; shape.len()];
        let valid = axes.len() == shape.len()
            && axes.iter().all(|&a| a < shape.len() && !std::mem::replace(&mut seen[a], true));
        if !valid {
            return Err(AutodiffError::Shape {
                op: "permute",
                lhs: shape,
                rhs: axes.to_vec(),
                reason: "axes must be a permutation of 0..rank".into(),
            });
        }
        let out_shape: Vec<usize> = axes.iter().map(|&a| shape[a]).collect();
        let mut y = self.overwritten(&out_shape);
        y.assign(&self.value(x).view().permuted_axes(IxDyn(axes)));
        Ok(self.push(y, &[x], Permute { x, axes: axes.to_vec() }))
    }

    /// Swaps two axes.
    pub fn transpose(&mut self, x: Var, a1: usize, a2: usize) -> Result<Var> {
        let rank = self.shape(x).len();
        for a in [a1, a2] {
            if a >= rank {
                return Err(AutodiffError::Axis { op: "transpose", axis: a, shape: self.shape(x).to_vec() });
            }
        }
        let mut axes: Vec<usize> = (0..rank).collect();
        axes.swap(a1, a2);
        self.permute(x, &axes)
    }

    /// Concatenates along `axis`; all other axes must agree.
    pub fn concat(&mut self, xs: &[Var], axis: usize) -> Result<Var> {
        let Some(&first) = xs.first() else {
            return Err(AutodiffError::Invalid { op: "concat", reason: "no inputs".into() });
        };
        let s0 = self.shape(first).to_vec();
        if axis >= s0.len() {
            return Err(AutodiffError::Axis { op: "concat", axis, shape: s0 });
        }
        let mut total = 0;
        for &x in xs {
            let s = self.shape(x);
            let same_rest = s.len() == s0.len() && (0..s0.len()).all(|i| i == axis || s[i] == s0[i]);
            if !same_rest {
                return Err(AutodiffError::Shape {
                    op: "concat",
                    lhs: s0,
                    rhs: s.to_vec(),
                    reason: format!("all axes but {axis} must agree"),
                });
            }
            total += s[axis];
        }
        let mut out_shape = s0;
        out_shape[axis] = total;
        let mut y = self.overwritten(&out_shape);
        let mut start = 0;
        for &x in xs {
            let v = self.value(x);
            let len = v.shape()[axis];
            y.slice_axis_mut(Axis(axis), Slice::from(start..start + len)).assign(v);
            start += len;
        }
        Ok(self.push(y, xs, Concat { xs: xs.to_vec(), axis }))
    }

    /// The elements `start..end` along `axis`.
    pub fn slice(&mut self, x: Var, axis: usize, start: usize, end: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        if axis >= shape.len() {
            return Err(AutodiffError::Axis { op: "slice", axis, shape });
        }
        if start > end || end > shape[axis] {
            return Err(AutodiffError::Invalid {
                op: "slice",
                reason: format!("range {start}..{end} does not fit axis {axis} of length {}", shape[axis]),
            });
        }
        let mut out_shape = shape;
        out_shape[axis] = end - start;
        let mut y = self.overwritten(&out_shape);
        y.assign(&self.value(x).slice_axis(Axis(axis), Slice::from(start..end)));
        Ok(self.push(y, &[x], AxisSlice { x, axis, start }))
    }
}
