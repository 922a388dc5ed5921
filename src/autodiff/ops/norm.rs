//! Layer normalisation over the last axis, as one fused op (eqs. 24-25 of the paper):
//! `xhat = (x - mean) * rstd`, `rstd = 1 / sqrt(var + eps)` (biased variance), `y = gamma xhat + beta`.
//!
//! Backward, per row of length `D` with `dxhat = g gamma`:
//! `dx = rstd (dxhat - mean(dxhat) - xhat mean(dxhat xhat))`, `dgamma = sum_rows g xhat`,
//! `dbeta = sum_rows g`.
//!
//! A row `[1, 2, 3, 4]` (mean 2.5, variance 1.25) normalised with `gamma = 1`, `beta = 0`; a
//! normalised row always sums to 0, so `d sum(y) / dx = 0` while `d sum(y) / d beta = 1`:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![1, 4], vec![1.0, 2.0, 3.0, 4.0]).unwrap());
//! let gamma = t.param(Tensor::from_shape_vec(vec![4], vec![1.0; 4]).unwrap());
//! let beta = t.param(Tensor::from_shape_vec(vec![4], vec![0.0; 4]).unwrap());
//! let y = t.layer_norm(x, gamma, beta, 1e-5).unwrap();
//! assert!((t.value(y)[[0, 3]] - 1.5 / (1.25f64 + 1e-5).sqrt()).abs() < 1e-12);
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert!(t.grad(x).unwrap().iter().all(|g| g.abs() < 1e-12));
//! assert_eq!(t.grad(beta).unwrap().as_slice().unwrap(), &[1.0; 4]);
//! ```

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::pool::BufferPool;
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

/// A recorded layer normalisation, with the normalised input `xhat` and each row's `1/std`
/// saved for backward.
pub(crate) struct LayerNorm<T> {
    x: Var,
    gamma: Var,
    beta: Var,
    xhat: Tensor<T>,
    rstd: Vec<T>,
}

impl<T: Real> Backward<T> for LayerNorm<T> {
    fn name(&self) -> &'static str {
        "layer_norm"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x, self.gamma, self.beta]
    }

    fn recycle(self: Box<Self>, pool: &mut BufferPool<T>) {
        pool.recycle(self.xhat);
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, gamma, beta, xhat, rstd) = (self.x, self.gamma, self.beta, &self.xhat, &self.rstd[..]);
        let d = *xhat.shape().last().expect("rank >= 1");
        let (xh, gs) = (xhat.flat(), g.flat());
        if acc.wants(gamma) || acc.wants(beta) {
            let (mut dg, mut db) = (vec![T::zero(); d], vec![T::zero(); d]);
            for (xr, gr) in xh.chunks_exact(d).zip(gs.chunks_exact(d)) {
                for i in 0..d {
                    dg[i] += gr[i] * xr[i];
                    db[i] += gr[i];
                }
            }
            let (dg, db) = (Tensor::from_shape_vec(vec![d], dg), Tensor::from_shape_vec(vec![d], db));
            acc.add(gamma, dg.expect("length d"));
            acc.add(beta, db.expect("length d"));
        }
        if acc.wants(x) {
            let inv_d = T::one() / T::c(d as f64);
            let (gam, dx) = acc.value_and_slot(gamma, x);
            let (gam, dx) = (gam.as_slice().expect("1-D"), dx.flat_mut());
            for (r, ((xr, gr), dr)) in
                xh.chunks_exact(d).zip(gs.chunks_exact(d)).zip(dx.chunks_exact_mut(d)).enumerate()
            {
                let (mut m1, mut m2) = (T::zero(), T::zero());
                for i in 0..d {
                    let dxh = gr[i] * gam[i];
                    m1 += dxh;
                    m2 += dxh * xr[i];
                }
                m1 *= inv_d;
                m2 *= inv_d;
                for i in 0..d {
                    dr[i] += rstd[r] * (gr[i] * gam[i] - m1 - xr[i] * m2);
                }
            }
        }
    }
}

impl<T: Real> Tape<T> {
    /// Layer normalisation of `x` (`[..., D]`) over its last axis with affine `gamma`, `beta` (`[D]`).
    pub fn layer_norm(&mut self, x: Var, gamma: Var, beta: Var, eps: T) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        let Some(&d) = shape.last() else {
            return Err(AutodiffError::Invalid { op: "layer_norm", reason: "needs rank >= 1".into() });
        };
        for p in [gamma, beta] {
            if self.shape(p) != [d] {
                return Err(AutodiffError::Shape {
                    op: "layer_norm",
                    lhs: shape.clone(),
                    rhs: self.shape(p).to_vec(),
                    reason: format!("gamma and beta must have shape [{d}]"),
                });
            }
        }
        if d == 0 {
            return Err(AutodiffError::Invalid { op: "layer_norm", reason: "last axis is empty".into() });
        }
        let rows = self.value(x).len() / d;
        let mut xhat = self.overwritten(&shape);
        let mut y = self.overwritten(&shape);
        let mut rstd = vec![T::zero(); rows];
        {
            let xs = self.value(x).flat();
            let (gam, bet) = (self.value(gamma).as_slice().expect("1-D"), self.value(beta).as_slice().expect("1-D"));
            let inv_d = T::one() / T::c(d as f64);
            let xh = xhat.flat_mut();
            let ys = y.flat_mut();
            for r in 0..rows {
                let row = &xs[r * d..(r + 1) * d];
                let mean = row.iter().copied().sum::<T>() * inv_d;
                let var = row.iter().map(|&v| (v - mean) * (v - mean)).sum::<T>() * inv_d;
                let rs = T::one() / (var + eps).sqrt();
                rstd[r] = rs;
                for i in 0..d {
                    let h = (row[i] - mean) * rs;
                    xh[r * d + i] = h;
                    ys[r * d + i] = h * gam[i] + bet[i];
                }
            }
        }
        Ok(self.push(y, &[x, gamma, beta], LayerNorm { x, gamma, beta, xhat, rstd }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    #[test]
    fn rows_are_normalised_before_the_affine_map() {
        let mut g = Gen::new(9);
        let mut tape = Tape::<f64>::new();
        let x = tape.constant(g.uniform(&[5, 16], -3.0, 7.0));
        let one = tape.constant(Tensor::ones(vec![16]));
        let zero = tape.constant(Tensor::zeros(vec![16]));
        let y = tape.layer_norm(x, one, zero, 1e-12).unwrap();
        for row in tape.value(y).rows() {
            let mean = row.mean().unwrap();
            let var = row.mapv(|v| (v - mean).powi(2)).mean().unwrap();
            assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-9, "mean {mean} var {var}");
        }
        let bad = tape.constant(Tensor::ones(vec![15]));
        assert!(tape.layer_norm(x, bad, zero, 1e-5).is_err());
    }
}
