//! Ops defined outside the crate: the caller computes the output value from the inputs' values
//! and supplies the backward as a closure, which returns one gradient per input (each the shape
//! of its input); the tape accumulates them like any op's.
//!
//! `y = x^3` with its derivative `3 x^2` written by hand:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2], vec![1.0, 2.0]).unwrap());
//! let y = t.value(x).mapv(|v| v * v * v);
//! let y = t.custom(&[x], y, Box::new(|g, xs, _y| vec![g * &xs[0].mapv(|v| 3.0 * v * v)]));
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[3.0, 12.0]);
//! ```

use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{row_major, Backward, GradSlots, Tape, Tensor, Var};

/// A user-supplied backward for [`Tape::custom`]: given the output gradient, the inputs' values
/// and the output value, return one gradient per input (same shapes as the inputs).
pub type CustomBackward<T> = Box<dyn Fn(&Tensor<T>, &[&Tensor<T>], &Tensor<T>) -> Vec<Tensor<T>> + Send + Sync>;

/// A recorded custom op: its inputs and the caller's backward closure.
pub(crate) struct Custom<T> {
    inputs: Vec<Var>,
    backward: CustomBackward<T>,
}

impl<T: Real> Backward<T> for Custom<T> {
    fn name(&self) -> &'static str {
        "custom"
    }

    fn inputs(&self) -> Vec<Var> {
        self.inputs.clone()
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let (inputs, backward) = (&self.inputs, &self.backward);
        let values: Vec<&Tensor<T>> = inputs.iter().map(|v| acc.value(*v)).collect();
        let gs = backward(g, &values, y);
        for (v, gv) in inputs.iter().zip(gs) {
            acc.add(*v, gv);
        }
    }
}

impl<T: Real> Tape<T> {
    /// Records an op defined outside the crate: its output `value` (computed by the caller from
    /// the inputs' values) and a `backward` closure returning one gradient per input.
    pub fn custom(&mut self, inputs: &[Var], value: Tensor<T>, backward: CustomBackward<T>) -> Var {
        let op = Custom { inputs: inputs.to_vec(), backward };
        self.push(row_major(value), inputs, op)
    }
}
