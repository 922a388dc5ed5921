//! Gated fusion of the two modalities (eqs. 24-27):
//!
//! ```text
//! f_g = LN(f_graph + enh_g)          f_i = LN(f_img + enh_i)
//! g   = softmax(W_g [f_g || f_i] + b_g)   in R^2 (per state)
//! f_fused = g_1 f_g + g_2 f_i
//! ```
//!
//! The gate is returned with the fused vector: it says how much the policy relies on each
//! modality, which the trainer logs.

use crate::autodiff::{Real, Tape, Var};

use super::error::Result;
use super::init::{Init, GAIN_LINEAR};
use super::linear::Linear;
use super::norm::LayerNorm;
use super::params::{Bound, ParamStore};

/// Fusion's outputs.
#[derive(Debug, Clone, Copy)]
pub struct FusionOutput {
    /// `f_fused`, `[B, d]`.
    pub fused: Var,
    /// `[g_1, g_2]` per state, `[B, 2]` (rows sum to 1).
    pub gate: Var,
}

/// Gated fusion (module docs).
///
/// The gate is a softmax, so each state's two gate values are positive and sum to 1; and the
/// fused vector mixes two layer-normalised rows (initial scale 1, shift 0), so each of its rows
/// has mean 0:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::{fusion::GatedFusion, init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let fusion = GatedFusion::new(&mut store, &mut Init::new(0), "fuse", 3).unwrap();
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let mut input = |k: usize| {
///     let v: Vec<f64> = (0..6).map(|i| ((i + 2 * k) % 5) as f64 - 2.0).collect();
///     tape.constant(Tensor::from_shape_vec(vec![2, 3], v).unwrap())
/// };
/// let (f_graph, enh_g, f_img, enh_i) = (input(0), input(1), input(2), input(3));
/// let out = fusion.forward(&mut tape, &p, f_graph, enh_g, f_img, enh_i).unwrap();
/// let (gate, fused) = (tape.value(out.gate), tape.value(out.fused));
/// assert_eq!((gate.shape(), fused.shape()), (&[2, 2][..], &[2, 3][..]));
/// for b in 0..2 {
///     assert!(gate[[b, 0]] > 0.0 && gate[[b, 1]] > 0.0);
///     assert!((gate[[b, 0]] + gate[[b, 1]] - 1.0).abs() < 1e-12);
///     assert!((0..3).map(|c| fused[[b, c]]).sum::<f64>().abs() < 1e-12);
/// }
/// ```
#[derive(Debug, Clone)]
pub struct GatedFusion {
    /// LN of the graph branch.
    pub ln_graph: LayerNorm,
    /// LN of the image branch.
    pub ln_img: LayerNorm,
    /// `W_g`, `b_g`: `2 d -> 2`.
    pub gate: Linear,
}

impl GatedFusion {
    /// Registers `{name}.ln_g`, `{name}.ln_i`, `{name}.gate` (orthogonal gain 1, zero bias:
    /// the gate starts near one half each).
    pub fn new<T: Real>(store: &mut ParamStore<T>, init: &mut Init, name: &str, d: usize) -> Result<Self> {
        let ln_graph = LayerNorm::new(store, &format!("{name}.ln_g"), d)?;
        let ln_img = LayerNorm::new(store, &format!("{name}.ln_i"), d)?;
        let gate = Linear::new(store, init, &format!("{name}.gate"), 2 * d, 2, GAIN_LINEAR, true)?;
        Ok(GatedFusion { ln_graph, ln_img, gate })
    }

    /// Fuses `f_graph + enh_g` with `f_img + enh_i` (all `[B, d]`).
    pub fn forward<T: Real>(
        &self,
        tape: &mut Tape<T>,
        p: &Bound,
        f_graph: Var,
        enh_g: Var,
        f_img: Var,
        enh_i: Var,
    ) -> Result<FusionOutput> {
        let d = self.ln_graph.d;
        let sg = tape.add(f_graph, enh_g)?;
        let fg = self.ln_graph.forward(tape, p, sg)?;
        let si = tape.add(f_img, enh_i)?;
        let fi = self.ln_img.forward(tape, p, si)?;
        let both = tape.concat(&[fg, fi], 1)?;
        let logits = self.gate.forward(tape, p, both)?;
        let gate = tape.softmax(logits, 1)?;
        let g1 = tape.slice(gate, 1, 0, 1)?;
        let g2 = tape.slice(gate, 1, 1, 2)?;
        let a = tape.mul(fg, g1)?;
        let b = tape.mul(fi, g2)?;
        debug_assert_eq!(tape.shape(a)[1], d);
        Ok(FusionOutput { fused: tape.add(a, b)?, gate })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    #[test]
    fn fusion_gradient_and_gate_rows_sum_to_one() {
        let mut store = ParamStore::<f64>::new();
        let fu = GatedFusion::new(&mut store, &mut Init::new(1), "fuse", 4).unwrap();
        let mut g = Gen::new(3);
        let mut inputs: Vec<_> = store.values().iter().map(|v| g.uniform(v.shape(), -1.0, 1.0)).collect();
        let n = inputs.len();
        for _ in 0..4 {
            inputs.push(g.uniform(&[3, 4], -1.0, 1.0));
        }
        let run = |t: &mut Tape<f64>, v: &[Var]| {
            fu.forward(t, &Bound::from_vars(v[..n].to_vec()), v[n], v[n + 1], v[n + 2], v[n + 3])
        };
        let report = gradcheck(&inputs, |t, v| Ok(run(t, v)?.fused));
        assert!(report.passed(), "{report}");
        let report = gradcheck(&inputs, |t, v| Ok(run(t, v)?.gate));
        assert!(report.passed(), "{report}");

        let mut tape = Tape::inference();
        let vars: Vec<Var> = inputs.iter().map(|x| tape.constant(x.clone())).collect();
        let out = run(&mut tape, &vars).unwrap();
        let gate = tape.value(out.gate);
        for row in gate.rows() {
            assert!((row.sum() - 1.0).abs() < 1e-12 && row.iter().all(|&x| x > 0.0));
        }
    }
}
