//! The gradient checker: analytic gradients from the tape against central finite differences,
//! both in `f64`.
//!
//! For a function `f` of inputs `x_1..x_n` with any output shape, the checker fixes a seeded
//! random projection `w` (entries uniform in `[-1, 1]`) and checks the scalar
//! `L(x) = sum(f(x) * w)`: backward is seeded with `dL/df = w`, and every input element is
//! perturbed to get `(L(x + eps e) - L(x - eps e)) / (2 eps)`. A random `w` (rather than all
//! ones) means an error that cancels under a plain sum, such as a gradient routed to the wrong
//! output position, still shows.
//!
//! An element passes when `|analytic - numeric| <= atol + rtol * |numeric|`. Defaults and why:
//! - `eps = 1e-6`: the central difference's truncation error is `O(eps^2) ~ 1e-12` and its
//!   rounding error about `1e-16 |L| / eps ~ 1e-10 |L|`; for the `|L| <~ 100` of the test
//!   problems both stay below `1e-8`.
//! - `atol = 1e-7`: an order of magnitude above that noise floor, so a pass is not luck.
//! - `rtol = 1e-5`: large gradients get proportionally larger rounding noise; any real bug
//!   (a wrong factor, a missing term, a transposed index) is off by far more than 1e-5.
//!
//! Points where `f` is not differentiable (ReLU at 0, clamp bounds, ties of min/max) must be
//! avoided by the caller's choice of inputs.

use std::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::error::Result;
use super::tape::{row_major, Flat, Tape, Tensor, Var};

/// Settings of a gradient check (see the module docs for the defaults' rationale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradCheck {
    /// Finite-difference step.
    pub eps: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance (relative to the numeric derivative).
    pub rtol: f64,
    /// Seed of the random output projection.
    pub seed: u64,
}

impl Default for GradCheck {
    fn default() -> Self {
        GradCheck { eps: 1e-6, atol: 1e-7, rtol: 1e-5, seed: 0x5eed }
    }
}

/// One input element whose analytic and numeric derivatives disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// Which input.
    pub input: usize,
    /// Row-major element index within that input.
    pub element: usize,
    /// The tape's derivative.
    pub analytic: f64,
    /// The central finite difference.
    pub numeric: f64,
}

/// The outcome of a gradient check.
#[derive(Debug, Clone, PartialEq)]
pub struct GradReport {
    /// Input elements compared.
    pub checked: usize,
    /// Largest `|analytic - numeric|`.
    pub max_abs_err: f64,
    /// Largest `|analytic - numeric| / (atol + rtol |numeric|)`: below 1 everywhere means pass.
    pub max_ratio: f64,
    /// The elements that failed (empty on a pass).
    pub failures: Vec<Mismatch>,
}

impl GradReport {
    /// Whether every element passed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

impl fmt::Display for GradReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} elements, max |err| {:.2e}, max err/tol {:.3}", self.checked, self.max_abs_err, self.max_ratio)?;
        if let Some(m) = self.failures.first() {
            write!(
                f,
                "; {} FAILED, first: input {} element {}: analytic {:.9e} vs numeric {:.9e}",
                self.failures.len(),
                m.input,
                m.element,
                m.analytic,
                m.numeric
            )?;
        }
        Ok(())
    }
}

impl GradCheck {
    /// Checks `f`'s gradient with respect to every element of every input.
    pub fn run<F>(&self, f: F, inputs: &[Tensor<f64>]) -> Result<GradReport>
    where
        F: Fn(&mut Tape<f64>, &[Var]) -> Result<Var>,
    {
        let inputs: Vec<Tensor<f64>> = inputs.iter().cloned().map(row_major).collect();
        // Analytic: one recorded pass, backward seeded with the projection.
        let mut tape = Tape::new();
        let vars: Vec<Var> = inputs.iter().map(|x| tape.param(x.clone())).collect();
        let out = f(&mut tape, &vars)?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let proj = tape.value(out).mapv(|_| rng.random_range(-1.0..1.0));
        tape.backward_with(out, proj.clone())?;
        let analytic: Vec<Tensor<f64>> = vars
            .iter()
            .zip(&inputs)
            .map(|(&v, x)| tape.grad(v).cloned().unwrap_or_else(|| Tensor::zeros(x.raw_dim())))
            .collect();

        // Numeric: two inference passes per input element.
        let loss = |xs: &[Tensor<f64>]| -> Result<f64> {
            let mut t = Tape::inference();
            let vs: Vec<Var> = xs.iter().map(|x| t.constant(x.clone())).collect();
            let o = f(&mut t, &vs)?;
            Ok(t.value(o).iter().zip(proj.iter()).map(|(a, b)| a * b).sum())
        };
        let mut xs = inputs.clone();
        let mut report = GradReport { checked: 0, max_abs_err: 0.0, max_ratio: 0.0, failures: Vec::new() };
        for i in 0..xs.len() {
            for e in 0..xs[i].len() {
                let orig = xs[i].flat()[e];
                xs[i].flat_mut()[e] = orig + self.eps;
                let plus = loss(&xs)?;
                xs[i].flat_mut()[e] = orig - self.eps;
                let minus = loss(&xs)?;
                xs[i].flat_mut()[e] = orig;
                let numeric = (plus - minus) / (2.0 * self.eps);
                let a = analytic[i].flat()[e];
                let err = (a - numeric).abs();
                let ratio = err / (self.atol + self.rtol * numeric.abs());
                report.checked += 1;
                report.max_abs_err = report.max_abs_err.max(err);
                report.max_ratio = report.max_ratio.max(ratio);
                if ratio > 1.0 || !a.is_finite() {
                    report.failures.push(Mismatch { input: i, element: e, analytic: a, numeric });
                }
            }
        }
        Ok(report)
    }
}
