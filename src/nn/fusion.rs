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
//!
//! Where the gate starts is [`GateInit`]: the paper does not say, and it matters
//! (docs/EXPERIMENTS.md, "Interpretations of the paper"). With orthogonal `W_g` the starting graph weight is whatever the seed draws
//! (0.56, 0.94 and 0.43 on the study's three seeds), and Adam then pushes the gate further the way
//! it leaned: where it started near one half it shut the graph out (weight 0.02-0.06 after 40
//! updates) and the UAVs flew at full speed. [`GateInit::Graph`] starts every seed at graph weight
//! 0.95.

use serde::{Deserialize, Serialize};

use crate::autodiff::{Real, Tape, Var};

use super::error::Result;
use super::init::{tensor, Init, GAIN_LINEAR};
use super::linear::Linear;
use super::norm::LayerNorm;
use super::params::{Bound, ParamStore};

/// Where the fusion gate starts (`model.gate_init`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GateInit {
    /// `W_g` orthogonal (gain 1), `b_g = 0`, like every other linear layer: the starting gate
    /// depends on the state and the seed (the default; the paper does not specify one).
    #[default]
    Random,
    /// `W_g = 0`, `b_g = [1.5, -1.5]`: every state starts at graph weight
    /// `1 / (1 + e^-3) = 0.953`, and the gradient still reaches `W_g` (it is `[f_g || f_i]`
    /// times the logits' gradient), so the gate learns to depend on the state from there.
    Graph,
}

impl GateInit {
    /// `b_g`'s graph entry under [`GateInit::Graph`] (the image entry is its negative).
    pub const GRAPH_LOGIT: f64 = 1.5;

    /// The config name (`random`, `graph`).
    pub fn name(self) -> &'static str {
        match self {
            GateInit::Random => "random",
            GateInit::Graph => "graph",
        }
    }
}

/// Which losses train the fusion gate (`model.gate_gradient`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GateGradient {
    /// Actor and critic read the same fused vector, so both losses move the gate (the default;
    /// the paper feeds one fused vector to both heads).
    #[default]
    All,
    /// The critic reads the fused vector through a copy of the gate that passes no gradient
    /// ([`GatedFusion::fuse_for_critic`]): only the actor's loss moves the gate, while both
    /// losses still train the two branches. Not in the paper, and in no preset: it tests
    /// whether the critic is what moves the gate. Early in training the value term's gradient
    /// is many times the policy term's in the shared layers (`mmdegat diagnose`), yet with the
    /// critic cut off the gate left the graph as fast (docs/EXPERIMENTS.md).
    Actor,
    /// Neither head's loss moves the gate: it stays where [`GateInit`] puts it. Not in the paper,
    /// and in no preset: with `gate_init = graph` it asks what MM-DEGAT does with the image
    /// held at weight 0.05, i.e. how much of its gap to DEGAT-PPO the learned gate explains.
    Frozen,
}

impl GateGradient {
    /// The config name (`all`, `actor`).
    pub fn name(self) -> &'static str {
        match self {
            GateGradient::All => "all",
            GateGradient::Actor => "actor",
            GateGradient::Frozen => "frozen",
        }
    }

    /// Whether this is the default (left out of configs, so older ones keep their bytes).
    pub fn is_default(&self) -> bool {
        *self == GateGradient::All
    }
}

/// Fusion's outputs.
#[derive(Debug, Clone, Copy)]
pub struct FusionOutput {
    /// `f_fused`, `[B, d]`.
    pub fused: Var,
    /// `[g_1, g_2]` per state, `[B, 2]` (rows sum to 1).
    pub gate: Var,
    /// The graph branch after its residual and LN, `f_g`, `[B, d]`.
    pub graph: Var,
    /// The image branch after its residual and LN, `f_i`, `[B, d]`.
    pub image: Var,
}

/// Gated fusion (module docs).
///
/// The gate is a softmax, so each state's two gate values are positive and sum to 1; and the
/// fused vector mixes two layer-normalised rows (initial scale 1, shift 0), so each of its rows
/// has mean 0:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::{fusion::{GateInit, GatedFusion}, init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let fusion = GatedFusion::new(&mut store, &mut Init::new(0), "fuse", 3, GateInit::Random).unwrap();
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
    /// Registers `{name}.ln_g`, `{name}.ln_i`, `{name}.gate`, the gate initialised as
    /// `gate_init` says.
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d: usize,
        gate_init: GateInit,
    ) -> Result<Self> {
        let ln_graph = LayerNorm::new(store, &format!("{name}.ln_g"), d)?;
        let ln_img = LayerNorm::new(store, &format!("{name}.ln_i"), d)?;
        // The orthogonal draw happens either way, so that every later layer gets the same
        // initial weights under both settings and a comparison differs in the gate alone.
        let gate = Linear::new(store, init, &format!("{name}.gate"), 2 * d, 2, GAIN_LINEAR, true)?;
        if gate_init == GateInit::Graph {
            store.values_mut()[gate.w.index()] = tensor(&[2 * d, 2], &vec![0.0; 4 * d]);
            if let Some(b) = gate.b {
                store.values_mut()[b.index()] = tensor(&[2], &[GateInit::GRAPH_LOGIT, -GateInit::GRAPH_LOGIT]);
            }
        }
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
        let fused = weighted_sum(tape, fg, fi, gate)?;
        debug_assert_eq!(tape.shape(fused)[1], d);
        Ok(FusionOutput { fused, gate, graph: fg, image: fi })
    }

    /// The fused vector of `out` again, with the gate's values taken as constants: gradients
    /// reach the two branches but not the gate ([`GateGradient::Actor`]'s critic input).
    pub fn fuse_for_critic<T: Real>(tape: &mut Tape<T>, out: &FusionOutput) -> Result<Var> {
        let fixed = tape.value(out.gate).clone();
        let gate = tape.constant(fixed);
        weighted_sum(tape, out.graph, out.image, gate)
    }
}

/// `g_1 f_g + g_2 f_i` (eq. 27), `gate` `[B, 2]`.
fn weighted_sum<T: Real>(tape: &mut Tape<T>, fg: Var, fi: Var, gate: Var) -> Result<Var> {
    let g1 = tape.slice(gate, 1, 0, 1)?;
    let g2 = tape.slice(gate, 1, 1, 2)?;
    let a = tape.mul(fg, g1)?;
    let b = tape.mul(fi, g2)?;
    Ok(tape.add(a, b)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    #[test]
    fn fusion_gradient_and_gate_rows_sum_to_one() {
        let mut store = ParamStore::<f64>::new();
        let fu = GatedFusion::new(&mut store, &mut Init::new(1), "fuse", 4, GateInit::Random).unwrap();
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

    #[test]
    fn the_critics_copy_of_the_fused_vector_has_its_values_and_no_gate_gradient() {
        let mut store = ParamStore::<f64>::new();
        let fu = GatedFusion::new(&mut store, &mut Init::new(2), "fuse", 4, GateInit::Random).unwrap();
        let mut g = Gen::new(7);
        let mut tape = Tape::new();
        let p = store.bind(&mut tape);
        let x: Vec<Var> = (0..4).map(|_| tape.param(g.uniform(&[3, 4], -2.0, 2.0))).collect();
        let out = fu.forward(&mut tape, &p, x[0], x[1], x[2], x[3]).unwrap();
        let critic = GatedFusion::fuse_for_critic(&mut tape, &out).unwrap();
        assert_eq!(tape.value(critic), tape.value(out.fused), "the same values");
        // (A plain sum would be 0: every fused row has mean 0.)
        let w = tape.constant(g.uniform(&[3, 4], -1.0, 1.0));
        let loss = tape.mul(critic, w).unwrap();
        let loss = tape.sum_all(loss);
        tape.backward(loss).unwrap();
        // The branches (here the inputs) get a gradient; the gate's weights get none.
        assert!(tape.grad(x[0]).unwrap().iter().any(|v| v.abs() > 1e-9));
        assert!(tape.grad(x[2]).unwrap().iter().any(|v| v.abs() > 1e-9));
        let dw = tape.grad(p.var(fu.gate.w));
        assert!(dw.is_none_or(|d| d.iter().all(|&v| v == 0.0)), "{dw:?}");
        // Through the actor's fused vector the same loss does move the gate.
        let mut tape = Tape::new();
        let p = store.bind(&mut tape);
        let x: Vec<Var> = (0..4).map(|_| tape.param(g.uniform(&[3, 4], -2.0, 2.0))).collect();
        let out = fu.forward(&mut tape, &p, x[0], x[1], x[2], x[3]).unwrap();
        let w = tape.constant(g.uniform(&[3, 4], -1.0, 1.0));
        let loss = tape.mul(out.fused, w).unwrap();
        let loss = tape.sum_all(loss);
        tape.backward(loss).unwrap();
        assert!(tape.grad(p.var(fu.gate.w)).unwrap().iter().any(|v| v.abs() > 1e-9));
    }

    #[test]
    fn the_graph_init_starts_every_state_at_the_same_graph_weight_and_still_learns_the_gate() {
        let mut store = ParamStore::<f64>::new();
        let fu = GatedFusion::new(&mut store, &mut Init::new(1), "fuse", 4, GateInit::Graph).unwrap();
        let mut g = Gen::new(5);
        let mut tape = Tape::new();
        let p = store.bind(&mut tape);
        let x: Vec<Var> = (0..4).map(|_| tape.constant(g.uniform(&[3, 4], -2.0, 2.0))).collect();
        let out = fu.forward(&mut tape, &p, x[0], x[1], x[2], x[3]).unwrap();
        let want = 1.0 / (1.0 + (-2.0 * GateInit::GRAPH_LOGIT).exp());
        for row in tape.value(out.gate).rows() {
            assert!((row[0] - want).abs() < 1e-12 && (row[0] - 0.953).abs() < 1e-3, "{row}");
        }
        // A loss that prefers the image branch in some states moves W_g, not only b_g.
        let img = tape.slice(out.gate, 1, 1, 2).unwrap();
        let w = tape.constant(g.uniform(&[3, 1], -1.0, 1.0));
        let loss = tape.mul(img, w).unwrap();
        let loss = tape.sum_all(loss);
        tape.backward(loss).unwrap();
        let dw = tape.grad(p.var(fu.gate.w)).unwrap();
        assert!(dw.iter().any(|v| v.abs() > 1e-6), "{dw}");
    }
}
