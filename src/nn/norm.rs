//! Layer normalisation (eqs. 24-25): a learned scale `gamma` (ones) and shift `beta` (zeros)
//! around the engine's fused `layer_norm` op, over the last axis, `eps = 1e-5` as in PyTorch.

use crate::autodiff::{Real, Tape, Var};

use super::error::Result;
use super::init::tensor;
use super::params::{Bound, ParamId, ParamStore};

/// `LN(x) = gamma (x - mean) / sqrt(var + eps) + beta` over the last axis.
///
/// With the initial `gamma = 1`, `beta = 0`, the row `[1, 2, 3]` (mean 2, variance 2/3) becomes
/// `[-1, 0, 1] / sqrt(2/3 + eps)`; every row is normalised on its own:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::{norm::LayerNorm, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let ln = LayerNorm::new(&mut store, "ln", 3).unwrap();
/// let mut tape = Tape::new();
/// let p = store.bind(&mut tape);
/// let x = tape.constant(Tensor::from_shape_vec(vec![2, 3], vec![1.0, 2.0, 3.0, 10.0, 10.0, 40.0]).unwrap());
/// let y = ln.forward(&mut tape, &p, x).unwrap();
/// let s = (2.0f64 / 3.0 + 1e-5).sqrt();
/// let want = [-1.0 / s, 0.0, 1.0 / s];
/// let got = tape.value(y).as_slice().unwrap().to_vec();
/// assert!(got[..3].iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12));
/// // The second row, [10, 10, 40], has mean 20 and variance 200: [-1, -1, 2] / sqrt(2 + eps / 100).
/// assert!((got[5] - 2.0 / (2.0f64 + 1e-7).sqrt()).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct LayerNorm {
    /// Scale `[d]`.
    pub gamma: ParamId,
    /// Shift `[d]`.
    pub beta: ParamId,
    /// Normalised width.
    pub d: usize,
    /// Variance offset.
    pub eps: f64,
}

impl LayerNorm {
    /// Registers `{name}.gamma` (ones) and `{name}.beta` (zeros).
    pub fn new<T: Real>(store: &mut ParamStore<T>, name: &str, d: usize) -> Result<Self> {
        let gamma = store.add(format!("{name}.gamma"), tensor(&[d], &vec![1.0; d]))?;
        let beta = store.add(format!("{name}.beta"), tensor(&[d], &vec![0.0; d]))?;
        Ok(LayerNorm { gamma, beta, d, eps: 1e-5 })
    }

    /// Normalises `x` (`[..., d]`).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, x: Var) -> Result<Var> {
        Ok(tape.layer_norm(x, p.var(self.gamma), p.var(self.beta), T::c(self.eps))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    #[test]
    fn layer_norm_gradient_and_normalised_rows() {
        let mut store = ParamStore::<f64>::new();
        let ln = LayerNorm::new(&mut store, "ln", 6).unwrap();
        let mut g = Gen::new(4);
        let x = g.uniform(&[3, 6], -2.0, 2.0);
        let mut tape = Tape::new();
        let p = store.bind(&mut tape);
        let xv = tape.constant(x.clone());
        let y = ln.forward(&mut tape, &p, xv).unwrap();
        for row in tape.value(y).rows() {
            let mean = row.sum() / 6.0;
            let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 6.0;
            assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-4, "mean {mean} var {var}");
        }
        let inputs = vec![g.uniform(&[6], 0.5, 1.5), g.uniform(&[6], -0.5, 0.5), x];
        let report = gradcheck(&inputs, |t, v| ln.forward(t, &Bound::from_vars(v[..2].to_vec()), v[2]));
        assert!(report.passed(), "{report}");
    }
}
