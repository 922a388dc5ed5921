//! The affine layer `y = x W + b`, with `W` stored as `[in, out]` so a batch of rows
//! (`[n, in]` or `[b, n, in]`) multiplies it directly, and `b` broadcast over rows.

use crate::autodiff::{Real, Tape, Var};

use super::error::Result;
use super::init::{tensor, Init};
use super::params::{Bound, ParamId, ParamStore};

/// A fully connected layer.
///
/// With hand-set weights the layer computes `x W + b` exactly, and `d sum(y) / d b` is one per row:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::{init::Init, linear::Linear, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let lin = Linear::new(&mut store, &mut Init::new(0), "l", 2, 2, 1.0, true).unwrap();
/// store.values_mut()[lin.w.index()] = Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
/// store.values_mut()[lin.b.unwrap().index()] = Tensor::from_shape_vec(vec![2], vec![0.5, -0.5]).unwrap();
/// let mut tape = Tape::new();
/// let p = store.bind(&mut tape);
/// let x = tape.constant(Tensor::from_shape_vec(vec![2, 2], vec![1.0, 1.0, 2.0, 0.0]).unwrap());
/// let y = lin.forward(&mut tape, &p, x).unwrap();
/// // Row [1, 1] gives [1 + 3, 2 + 4] + b; row [2, 0] gives [2, 4] + b.
/// assert_eq!(tape.value(y).shape(), &[2, 2]);
/// assert_eq!(tape.value(y).as_slice().unwrap(), &[4.5, 5.5, 2.5, 3.5]);
/// let s = tape.sum_all(y);
/// tape.backward(s).unwrap();
/// assert_eq!(tape.grad(p.var(lin.b.unwrap())).unwrap().as_slice().unwrap(), &[2.0, 2.0]);
/// ```
#[derive(Debug, Clone)]
pub struct Linear {
    /// Weight `[d_in, d_out]`.
    pub w: ParamId,
    /// Bias `[d_out]`, if the layer has one.
    pub b: Option<ParamId>,
    /// Input width.
    pub d_in: usize,
    /// Output width.
    pub d_out: usize,
}

impl Linear {
    /// Registers `{name}.w` (orthogonal with `gain`) and, if `bias`, `{name}.b` (zeros).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_out: usize,
        gain: f64,
        bias: bool,
    ) -> Result<Self> {
        let w = store.add(format!("{name}.w"), tensor(&[d_in, d_out], &init.orthogonal(d_in, d_out, gain)))?;
        let b = if bias { Some(store.add(format!("{name}.b"), tensor(&[d_out], &vec![0.0; d_out]))?) } else { None };
        Ok(Linear { w, b, d_in, d_out })
    }

    /// `x W + b` for `x` of shape `[n, d_in]` or `[b, n, d_in]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, x: Var) -> Result<Var> {
        let y = tape.matmul(x, p.var(self.w))?;
        match self.b {
            Some(b) => Ok(tape.add(y, p.var(b))?),
            None => Ok(y),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    #[test]
    fn linear_gradient_wrt_input_and_parameters() {
        let mut store = ParamStore::<f64>::new();
        let lin = Linear::new(&mut store, &mut Init::new(1), "l", 5, 3, 1.0, true).unwrap();
        let mut g = Gen::new(2);
        let mut inputs = store.values().to_vec();
        // A non-zero bias, so the check does not sit at the initial zeros.
        inputs[1] = g.uniform(&[3], -1.0, 1.0);
        inputs.push(g.uniform(&[2, 4, 5], -1.0, 1.0));
        let report = gradcheck(&inputs, |t, v| lin.forward(t, &Bound::from_vars(v[..2].to_vec()), v[2]));
        assert!(report.passed(), "{report}");
    }

    #[test]
    fn forward_is_x_w_plus_b() {
        let mut store = ParamStore::<f64>::new();
        let lin = Linear::new(&mut store, &mut Init::new(1), "l", 2, 2, 1.0, true).unwrap();
        store.values_mut()[0] = ndarray::array![[1.0, 2.0], [3.0, 4.0]].into_dyn();
        store.values_mut()[1] = ndarray::array![0.5, -0.5].into_dyn();
        let mut tape = Tape::new();
        let p = store.bind(&mut tape);
        let x = tape.constant(ndarray::array![[1.0, 1.0], [2.0, 0.0]].into_dyn());
        let y = lin.forward(&mut tape, &p, x).unwrap();
        assert_eq!(tape.value(y).as_slice().unwrap(), &[4.5, 5.5, 2.5, 3.5]);
    }
}
