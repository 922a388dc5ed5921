//! The policy and value heads shared by every model, and the Gaussian policy's log-probability
//! and entropy on the tape.
//!
//! ```text
//! actor:  f [B, d] -> Linear d->h, tanh -> Linear h->2K  = mean [B, 2K];  log_std [2K] (a parameter)
//! critic: f [B, d] -> Linear d->h, tanh -> Linear h->1   = value [B]
//! ```
//!
//! Gains: sqrt 2 for the hidden layers, 0.01 for the actor output (initial means near 0),
//! 1 for the critic output; log-std starts at 0 (sigma = 1).

use crate::autodiff::{Real, Tape, Var};

use super::error::{NnError, Result};
use super::init::{tensor, Init, GAIN_ACTOR_OUT, GAIN_HIDDEN, GAIN_LINEAR};
use super::linear::Linear;
use super::params::{Bound, ParamId, ParamStore};

/// A two-layer tanh MLP head.
#[derive(Debug, Clone)]
pub struct MlpHead {
    /// Hidden layer.
    pub hidden: Linear,
    /// Output layer.
    pub out: Linear,
}

impl MlpHead {
    /// Registers `{name}.l1` (gain sqrt 2) and `{name}.l2` (gain `out_gain`).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_hidden: usize,
        d_out: usize,
        out_gain: f64,
    ) -> Result<Self> {
        let hidden = Linear::new(store, init, &format!("{name}.l1"), d_in, d_hidden, GAIN_HIDDEN, true)?;
        let out = Linear::new(store, init, &format!("{name}.l2"), d_hidden, d_out, out_gain, true)?;
        Ok(MlpHead { hidden, out })
    }

    /// `[B, d_in] -> [B, d_out]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, f: Var) -> Result<Var> {
        let h = self.hidden.forward(tape, p, f)?;
        let h = tape.tanh(h);
        self.out.forward(tape, p, h)
    }
}

/// The actor head: the Gaussian mean and a state-independent log-std.
#[derive(Debug, Clone)]
pub struct ActorHead {
    /// The mean MLP.
    pub mlp: MlpHead,
    /// `log_std` `[action_dim]`.
    pub log_std: ParamId,
}

impl ActorHead {
    /// Registers `{name}.l1`, `{name}.l2` (gain 0.01) and `{name}.log_std` (zeros).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_hidden: usize,
        action_dim: usize,
    ) -> Result<Self> {
        let mlp = MlpHead::new(store, init, name, d_in, d_hidden, action_dim, GAIN_ACTOR_OUT)?;
        let log_std = store.add(format!("{name}.log_std"), tensor(&[action_dim], &vec![0.0; action_dim]))?;
        Ok(ActorHead { mlp, log_std })
    }
}

/// The critic head.
#[derive(Debug, Clone)]
pub struct CriticHead {
    /// The value MLP (one output).
    pub mlp: MlpHead,
}

impl CriticHead {
    /// Registers `{name}.l1`, `{name}.l2` (gain 1).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_hidden: usize,
    ) -> Result<Self> {
        Ok(CriticHead { mlp: MlpHead::new(store, init, name, d_in, d_hidden, 1, GAIN_LINEAR)? })
    }

    /// Values `[B]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, f: Var) -> Result<Var> {
        let v = self.mlp.forward(tape, p, f)?;
        let b = tape.shape(v)[0];
        Ok(tape.reshape(v, &[b])?)
    }
}

/// `log N(a; mean, diag(exp(log_std))^2)` summed over action dimensions:
/// `sum_k -0.5 ((a_k - mu_k) / sigma_k)^2 - log sigma_k - 0.5 ln(2 pi)`, shape `[B]`.
/// `mean` and `action` are `[B, A]`, `log_std` is `[A]`.
pub fn gaussian_log_prob<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, action: Var) -> Result<Var> {
    let (ms, ls) = (tape.shape(mean).to_vec(), tape.shape(log_std).to_vec());
    if ms.len() != 2 || ls != [ms[1]] || tape.shape(action) != ms.as_slice() {
        return Err(NnError::Batch(format!(
            "log-prob of actions {:?} under mean {ms:?} and log-std {ls:?}",
            tape.shape(action)
        )));
    }
    let diff = tape.sub(action, mean)?;
    let inv_std = tape.neg(log_std);
    let inv_std = tape.exp(inv_std);
    let z = tape.mul(diff, inv_std)?;
    let z2 = tape.square(z);
    let quad = tape.mul_scalar(z2, T::c(-0.5));
    let lp = tape.sub(quad, log_std)?;
    let lp = tape.add_scalar(lp, T::c(-0.5 * std::f64::consts::TAU.ln()));
    Ok(tape.sum_axes(lp, &[1], false)?)
}

/// The Gaussian's entropy `sum_k log_std_k + 0.5 ln(2 pi e)` (a scalar; the same for every
/// state, since the log-std does not depend on it).
pub fn gaussian_entropy<T: Real>(tape: &mut Tape<T>, log_std: Var) -> Var {
    let a = tape.value(log_std).len() as f64;
    let s = tape.sum_all(log_std);
    tape.add_scalar(s, T::c(a * 0.5 * (std::f64::consts::TAU * std::f64::consts::E).ln()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    #[test]
    fn heads_gradients() {
        let mut store = ParamStore::<f64>::new();
        let actor = ActorHead::new(&mut store, &mut Init::new(1), "actor", 4, 5, 3).unwrap();
        let critic = CriticHead::new(&mut store, &mut Init::new(2), "critic", 4, 5).unwrap();
        let mut g = Gen::new(3);
        let mut inputs: Vec<_> = store.values().iter().map(|v| g.uniform(v.shape(), -1.0, 1.0)).collect();
        let n = inputs.len();
        inputs.push(g.uniform(&[2, 4], -1.0, 1.0));
        let report = gradcheck(&inputs, |t, v| {
            let p = Bound::from_vars(v[..n].to_vec());
            let m = actor.mlp.forward(t, &p, v[n])?;
            let c = critic.forward(t, &p, v[n])?;
            let c = t.reshape(c, &[2, 1])?;
            Ok(t.concat(&[m, c], 1)?)
        });
        assert!(report.passed(), "{report}");
    }

    #[test]
    fn log_prob_and_entropy_match_the_closed_form_and_have_correct_gradients() {
        let mut g = Gen::new(4);
        let (mu, ls, a) = (g.uniform(&[3, 2], -1.0, 1.0), g.uniform(&[2], -0.5, 0.5), g.uniform(&[3, 2], -1.0, 1.0));
        let mut tape = Tape::inference();
        let (mv, lv, av) = (tape.constant(mu.clone()), tape.constant(ls.clone()), tape.constant(a.clone()));
        let lp = gaussian_log_prob(&mut tape, mv, lv, av).unwrap();
        for b in 0..3 {
            let want: f64 = (0..2)
                .map(|k| {
                    let s = ls[k].exp();
                    -(a[[b, k]] - mu[[b, k]]).powi(2) / (2.0 * s * s) - (s * (2.0 * std::f64::consts::PI).sqrt()).ln()
                })
                .sum();
            assert!((tape.value(lp)[b] - want).abs() < 1e-12);
        }
        let h = gaussian_entropy(&mut tape, lv);
        let want: f64 = (0..2).map(|k| 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + ls[k]).sum();
        assert!((tape.value(h)[[]] - want).abs() < 1e-12);
        let report = gradcheck(&[mu, ls, a], |t, v| gaussian_log_prob(t, v[0], v[1], v[2]));
        assert!(report.passed(), "{report}");
        assert!(matches!(gaussian_log_prob(&mut tape, mv, av, av), Err(NnError::Batch(_))));
    }
}
