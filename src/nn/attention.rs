//! Multi-head cross-attention of one query vector per state against a set of tokens, with the
//! semantics of `torch.nn.MultiheadAttention(d, heads, kdim, vdim)` for a length-1 query:
//!
//! ```text
//! q = Wq f + bq               [B, d]        -> heads x dh   (dh = d / heads)
//! k = Wk tok + bk, v = Wv tok + bv   [B, T, d] -> heads x dh
//! a[b, t, head] = softmax over t of  q_head . k_{t, head} / sqrt(dh)
//! out = Wo concat_head( sum_t a[t, head] v_{t, head} ) + bo     [B, d]
//! ```
//!
//! MM-DEGAT uses it both ways: f_graph queries the image tokens (kdim = vdim = 32), f_img
//! queries the node embeddings (kdim = vdim = 64). One query against a single token would make
//! softmax identically 1 (the paper's vector-vector reading): attending over tokens is what
//! makes the attention do anything.
//!
//! With one query, scores and context are plain broadcast products summed over an axis, so no
//! head transposes or per-head matrix products are needed. Projections are orthogonal with
//! gain 1 (no nonlinearity follows), biases zero.

use crate::autodiff::{Real, Tape, Var};

use super::error::{NnError, Result};
use super::init::{Init, GAIN_LINEAR};
use super::linear::Linear;
use super::params::{Bound, ParamStore};

/// Cross-attention's outputs.
#[derive(Debug, Clone, Copy)]
pub struct AttentionOutput {
    /// The attended vector `[B, d]`.
    pub out: Var,
    /// Weights `[B, T, heads]` (sum to 1 over `T`).
    pub weights: Var,
}

/// Multi-head cross-attention (module docs).
#[derive(Debug, Clone)]
pub struct CrossAttention {
    /// Query projection `d_query -> d`.
    pub q: Linear,
    /// Key projection `kdim -> d`.
    pub k: Linear,
    /// Value projection `vdim -> d`.
    pub v: Linear,
    /// Output projection `d -> d`.
    pub o: Linear,
    /// Heads.
    pub heads: usize,
}

impl CrossAttention {
    /// Registers `{name}.q`, `.k`, `.v`, `.o`. `d` must be a multiple of `heads`.
    #[allow(clippy::too_many_arguments)]
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_query: usize,
        kdim: usize,
        vdim: usize,
        d: usize,
        heads: usize,
    ) -> Result<Self> {
        if heads == 0 || d % heads != 0 {
            return Err(NnError::Param {
                name: name.into(),
                reason: format!("width {d} is not a multiple of {heads} heads"),
            });
        }
        let q = Linear::new(store, init, &format!("{name}.q"), d_query, d, GAIN_LINEAR, true)?;
        let k = Linear::new(store, init, &format!("{name}.k"), kdim, d, GAIN_LINEAR, true)?;
        let v = Linear::new(store, init, &format!("{name}.v"), vdim, d, GAIN_LINEAR, true)?;
        let o = Linear::new(store, init, &format!("{name}.o"), d, d, GAIN_LINEAR, true)?;
        Ok(CrossAttention { q, k, v, o, heads })
    }

    /// Attends from `query [B, d_query]` over `tokens [B, T, kdim]` (keys and values).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, query: Var, tokens: Var) -> Result<AttentionOutput> {
        let s = tape.shape(tokens).to_vec();
        if s.len() != 3 {
            return Err(NnError::Batch(format!("tokens {s:?} must be [B, T, d]")));
        }
        let (b, t, d, h) = (s[0], s[1], self.o.d_in, self.heads);
        let dh = d / h;
        let q = self.q.forward(tape, p, query)?;
        let q = tape.reshape(q, &[b, 1, h, dh])?;
        let k = self.k.forward(tape, p, tokens)?;
        let k = tape.reshape(k, &[b, t, h, dh])?;
        let qk = tape.mul(k, q)?;
        let scores = tape.sum_axes(qk, &[3], false)?;
        let scores = tape.mul_scalar(scores, T::c(1.0 / (dh as f64).sqrt()));
        let weights = tape.softmax(scores, 1)?;
        let v = self.v.forward(tape, p, tokens)?;
        let v = tape.reshape(v, &[b, t, h, dh])?;
        let w4 = tape.reshape(weights, &[b, t, h, 1])?;
        let wv = tape.mul(v, w4)?;
        let ctx = tape.sum_axes(wv, &[1], false)?;
        let ctx = tape.reshape(ctx, &[b, d])?;
        Ok(AttentionOutput { out: self.o.forward(tape, p, ctx)?, weights })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    fn small(store: &mut ParamStore<f64>) -> CrossAttention {
        CrossAttention::new(store, &mut Init::new(3), "x", 5, 3, 3, 4, 2).unwrap()
    }

    #[test]
    fn cross_attention_gradient_wrt_query_tokens_and_parameters() {
        let mut store = ParamStore::<f64>::new();
        let att = small(&mut store);
        let mut g = Gen::new(9);
        let mut inputs: Vec<_> = store.values().iter().map(|v| g.uniform(v.shape(), -1.0, 1.0)).collect();
        let n = inputs.len();
        inputs.push(g.uniform(&[2, 5], -1.0, 1.0));
        inputs.push(g.uniform(&[2, 4, 3], -1.0, 1.0));
        let report =
            gradcheck(&inputs, |t, v| Ok(att.forward(t, &Bound::from_vars(v[..n].to_vec()), v[n], v[n + 1])?.out));
        assert!(report.passed(), "{report}");
    }

    #[test]
    fn one_token_gives_the_output_projection_of_its_value() {
        let mut store = ParamStore::<f64>::new();
        let att = small(&mut store);
        let mut g = Gen::new(2);
        for v in store.values_mut() {
            *v = g.uniform(v.shape(), -1.0, 1.0);
        }
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let q = tape.constant(g.uniform(&[3, 5], -1.0, 1.0));
        let tok = tape.constant(g.uniform(&[3, 1, 3], -1.0, 1.0));
        let out = att.forward(&mut tape, &p, q, tok).unwrap();
        let tok2 = tape.reshape(tok, &[3, 3]).unwrap();
        let v = att.v.forward(&mut tape, &p, tok2).unwrap();
        let want = att.o.forward(&mut tape, &p, v).unwrap();
        let diff = (tape.value(out.out) - tape.value(want)).mapv(f64::abs);
        assert!(diff.iter().all(|d| *d < 1e-12), "{diff}");
    }

    #[test]
    fn weights_sum_to_one_over_tokens_and_match_scaled_dot_products() {
        let mut store = ParamStore::<f64>::new();
        let att = small(&mut store);
        let mut g = Gen::new(5);
        for v in store.values_mut() {
            *v = g.uniform(v.shape(), -1.0, 1.0);
        }
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let (qx, tx) = (g.uniform(&[1, 5], -1.0, 1.0), g.uniform(&[1, 4, 3], -1.0, 1.0));
        let (q, tok) = (tape.constant(qx), tape.constant(tx));
        let out = att.forward(&mut tape, &p, q, tok).unwrap();
        let w = tape.value(out.weights).clone();
        // Independent computation of head 1's weights from the projected q and k.
        let qp = att.q.forward(&mut tape, &p, q).unwrap();
        let kp = att.k.forward(&mut tape, &p, tok).unwrap();
        let (qp, kp) = (tape.value(qp), tape.value(kp));
        let s: Vec<f64> =
            (0..4).map(|t| (2..4).map(|c| qp[[0, c]] * kp[[0, t, c]]).sum::<f64>() / 2f64.sqrt()).collect();
        let z: f64 = s.iter().map(|x| x.exp()).sum();
        for t in 0..4 {
            assert!((w[[0, t, 1]] - s[t].exp() / z).abs() < 1e-12);
        }
        for head in 0..2 {
            assert!(((0..4).map(|t| w[[0, t, head]]).sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
