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
//! Computed reassociated, which is exact but avoids projecting every token to width `d`
//! (`B T kdim d` multiply-adds each for keys and values, the bulk of the work otherwise):
//!
//! ```text
//! u[b, head]   = Wk_head q_head                          [B, heads, kdim]
//! score[b, t, head] = tok[b, t] . u[b, head] / sqrt(dh)  (+ q_head . bk_head, the same for every
//!                                                          t: softmax cancels it)
//! p[b, head]   = sum_t a[b, t, head] tok[b, t]            [B, heads, vdim]
//! ctx[b, head] = p[b, head] Wv_head + bv_head             (the weights sum to 1)
//! ```
//!
//! The key bias therefore has no effect (in PyTorch either; its gradient is exactly zero); it
//! is kept so the parameters are those of `nn.MultiheadAttention`. Per-head blocks are picked
//! with a constant 0/1 mask `[heads, d]`. Projections are orthogonal with gain 1 (no
//! nonlinearity follows), biases zero.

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
///
/// Two states each query 4 tokens of width 3 with 2 heads: one output vector per state, and each
/// head's weights over the tokens sum to 1:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::attention::{AttentionConfig, CrossAttention};
/// use mmdegat::nn::{init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// // d_query 5, kdim = vdim = 3, width d = 4, 2 heads.
/// let config = AttentionConfig { d_query: 5, kdim: 3, vdim: 3, d: 4, heads: 2 };
/// let att = CrossAttention::new(&mut store, &mut Init::new(0), "x", config).unwrap();
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let q = tape.constant(Tensor::from_shape_vec(vec![2, 5], (0..10).map(|i| i as f64 / 10.0).collect()).unwrap());
/// let tok: Vec<f64> = (0..24).map(|i| ((i * 5) % 11) as f64 / 11.0 - 0.5).collect();
/// let tokens = tape.constant(Tensor::from_shape_vec(vec![2, 4, 3], tok).unwrap());
/// let out = att.forward(&mut tape, &p, q, tokens).unwrap();
/// assert_eq!(tape.shape(out.out), &[2, 4]);
/// let w = tape.value(out.weights); // [B, T, heads]
/// assert_eq!(w.shape(), &[2, 4, 2]);
/// for (b, head) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
///     assert!(((0..4).map(|t| w[[b, t, head]]).sum::<f64>() - 1.0).abs() < 1e-12);
/// }
/// ```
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

/// The sizes of a [`CrossAttention`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionConfig {
    /// Width of the query.
    pub d_query: usize,
    /// Width of the keys' input.
    pub kdim: usize,
    /// Width of the values' input.
    pub vdim: usize,
    /// Width of the attention (and of the output); a multiple of `heads`.
    pub d: usize,
    /// Heads.
    pub heads: usize,
}

impl AttentionConfig {
    /// Queries of width `d_query` over tokens of width `tokens` (keys and values alike), `d`
    /// wide with `heads` heads.
    pub fn new(d_query: usize, tokens: usize, d: usize, heads: usize) -> Self {
        AttentionConfig { d_query, kdim: tokens, vdim: tokens, d, heads }
    }
}

impl CrossAttention {
    /// Registers `{name}.q`, `.k`, `.v`, `.o`. `d` must be a multiple of `heads`.
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        config: AttentionConfig,
    ) -> Result<Self> {
        let AttentionConfig { d_query, kdim, vdim, d, heads } = config;
        if heads == 0 || !d.is_multiple_of(heads) {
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

    /// Attends from `query [B, d_query]` over `tokens [B, T, kdim]` (keys and values:
    /// `kdim` must equal `vdim`).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, query: Var, tokens: Var) -> Result<AttentionOutput> {
        let s = tape.shape(tokens).to_vec();
        if s.len() != 3 || s[2] != self.k.d_in || s[2] != self.v.d_in {
            return Err(NnError::Batch(format!("tokens {s:?} must be [B, T, {}]", self.k.d_in)));
        }
        let (b, d, h) = (s[0], self.o.d_in, self.heads);
        let dh = d / h;
        let mask: Vec<T> = (0..h * d).map(|i| if (i % d) / dh == i / d { T::one() } else { T::zero() }).collect();
        let mask = tape.constant_from(&[h, d], &mask)?;
        let q = self.q.forward(tape, p, query)?;
        let q = tape.reshape(q, &[b, 1, d])?;
        let q_heads = tape.mul(q, mask)?;
        let wk_t = tape.transpose(p.var(self.k.w), 0, 1)?;
        let u = tape.matmul(q_heads, wk_t)?;
        let u_t = tape.transpose(u, 1, 2)?;
        let scores = tape.matmul(tokens, u_t)?;
        let scores = tape.mul_scalar(scores, T::c(1.0 / (dh as f64).sqrt()));
        let weights = tape.softmax(scores, 1)?;
        let w_t = tape.transpose(weights, 1, 2)?;
        let pooled = tape.matmul(w_t, tokens)?;
        let ctx = tape.matmul(pooled, p.var(self.v.w))?;
        let ctx = tape.mul(ctx, mask)?;
        let ctx = tape.sum_axes(ctx, &[1], false)?;
        let ctx = match self.v.b {
            Some(bv) => tape.add(ctx, p.var(bv))?,
            None => ctx,
        };
        Ok(AttentionOutput { out: self.o.forward(tape, p, ctx)?, weights })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::autodiff::Tensor;
    use crate::nn::testing::gradcheck;

    fn small(store: &mut ParamStore<f64>) -> CrossAttention {
        CrossAttention::new(store, &mut Init::new(3), "x", AttentionConfig::new(5, 3, 4, 2)).unwrap()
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
    fn output_matches_multi_head_attention_computed_directly() {
        let mut store = ParamStore::<f64>::new();
        let att = small(&mut store);
        let mut g = Gen::new(8);
        for v in store.values_mut() {
            *v = g.uniform(v.shape(), -1.0, 1.0);
        }
        let (qx, tx) = (g.uniform(&[2, 5], -1.0, 1.0), g.uniform(&[2, 4, 3], -1.0, 1.0));
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let (q, tok) = (tape.constant(qx.clone()), tape.constant(tx.clone()));
        let out = att.forward(&mut tape, &p, q, tok).unwrap().out;
        let got = tape.value(out).clone();
        // Project q, every key and value to width 4 (biases included), attend per head.
        let lin = |w: &Tensor<f64>, b: &Tensor<f64>, x: &[f64]| -> Vec<f64> {
            (0..4).map(|c| b[c] + x.iter().enumerate().map(|(r, v)| v * w[[r, c]]).sum::<f64>()).collect()
        };
        let val = |l: &Linear| (store.get(l.w).clone(), store.get(l.b.unwrap()).clone());
        let ((wq, bq), (wk, bk), (wv, bv), (wo, bo)) = (val(&att.q), val(&att.k), val(&att.v), val(&att.o));
        for b in 0..2 {
            let qp = lin(&wq, &bq, &qx.index_axis(ndarray::Axis(0), b).iter().copied().collect::<Vec<_>>());
            let tok_t = |t: usize| (0..3).map(|c| tx[[b, t, c]]).collect::<Vec<f64>>();
            let (kp, vp): (Vec<_>, Vec<_>) =
                (0..4).map(|t| (lin(&wk, &bk, &tok_t(t)), lin(&wv, &bv, &tok_t(t)))).unzip();
            let mut ctx = vec![0.0; 4];
            for h in 0..2 {
                let s: Vec<f64> =
                    (0..4).map(|t| (2 * h..2 * h + 2).map(|c| qp[c] * kp[t][c]).sum::<f64>() / 2f64.sqrt()).collect();
                let z: f64 = s.iter().map(|x| x.exp()).sum();
                for c in 2 * h..2 * h + 2 {
                    ctx[c] = (0..4).map(|t| s[t].exp() / z * vp[t][c]).sum();
                }
            }
            let want = lin(&wo, &bo, &ctx);
            for c in 0..4 {
                assert!((got[[b, c]] - want[c]).abs() < 1e-12, "{b} {c}: {} vs {}", got[[b, c]], want[c]);
            }
        }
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
