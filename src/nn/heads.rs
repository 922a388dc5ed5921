//! The policy and value heads shared by every model, and the Gaussian policy's log-probability
//! and entropy on the tape.
//!
//! ```text
//! per-UAV actor (default): for each UAV k of each state b, one shared MLP reads
//!         [u_{b,k} || f_b]  (UAV k's own embedding, the fused feature)  [B K, d_uav + d]
//!         -> Linear, tanh -> Linear -> 2  -> tanh  = mean [B, 2K] (UAV k's x, y at 2k, 2k + 1)
//! joint actor (the paper's): f [B, d] -> Linear d->h, tanh -> Linear h->2K (-> tanh) = mean [B, 2K]
//! log_std [2K] (a parameter, state-independent)
//! team critic (default): f [B, d] -> Linear d->h, tanh -> Linear h->1   = value [B]
//! per-UAV critic:        [u_{b,k} || f_b] -> the same MLP shape -> 1    = value [B, K]
//! ```
//!
//! The per-UAV critic (`model.critic_head = per-uav`, not in the paper) scores each UAV's own
//! return, that of its difference reward (`env::kpi::uav_reward_parts`); PPO then gives each UAV
//! its own advantage and its own probability ratio (`rl::ppo`).
//!
//! Why per UAV: the fused feature comes out of permutation-invariant pooling and carries no UAV
//! identity, so a joint head cannot tie output k to UAV k; the per-UAV head reads UAV k's own
//! embedding, and permuting the UAVs permutes the actions. Why tanh on the mean: the env clips
//! actions to `[-1, 1]`, and an unbounded mean drifts beyond it, where the policy then always
//! flies at full speed into the border; the Gaussian stays on the bounded mean (its log-probability
//! is of the unclipped sample, unchanged).
//!
//! Gains: sqrt 2 for the hidden layers, 0.01 for the actor output (initial means near 0),
//! 1 for the critic output; log-std starts at 0 (sigma = 1).

use serde::{Deserialize, Serialize};

use crate::autodiff::{Indices, Real, Tape, Var};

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

/// How the actor maps features to the 2K action means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorHeadKind {
    /// One shared MLP per UAV on `[UAV k's embedding || f_fused]` -> UAV k's 2 means (the default).
    #[default]
    PerUav,
    /// One MLP on `f_fused` -> all 2K means: the paper's literal reading, kept for the ablation.
    Joint,
}

impl ActorHeadKind {
    /// The config name (`per-uav`, `joint`).
    pub fn name(self) -> &'static str {
        match self {
            ActorHeadKind::PerUav => "per-uav",
            ActorHeadKind::Joint => "joint",
        }
    }
}

/// What the critic scores: the team's return or each UAV's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CriticHeadKind {
    /// One value per state, of the team reward's return (the paper's; the default).
    #[default]
    Team,
    /// One value per UAV and state, of that UAV's difference reward's return, from the same
    /// input as the per-UAV actor's: each UAV gets its own advantage.
    PerUav,
}

/// The per-UAV heads' input `[B K, d_uav + d (+ K)]`: row `b K + k` is `[u_{b,k} || f_b]`, with
/// UAV k's one-hot index appended when `identity` is set. `uavs` is `[B K, d_uav]`, state-major.
pub fn per_uav_input<T: Real>(tape: &mut Tape<T>, fused: Var, uavs: Var, k: usize, identity: bool) -> Result<Var> {
    let b = tape.shape(fused)[0];
    if tape.shape(uavs)[0] != b * k {
        return Err(NnError::Batch(format!("{} UAV embeddings for {b} states of {k} UAVs", tape.shape(uavs)[0])));
    }
    // Row b K + k of the repeated features is f_b.
    let repeat: Indices = (0..b * k).map(|r| r / k).collect::<Vec<_>>().into();
    let f = tape.index_select(fused, &repeat)?;
    let mut parts = vec![uavs, f];
    if identity {
        // Row b K + k is the one-hot of k: a constant, so it adds no gradient path.
        let mut one_hot = vec![T::zero(); b * k * k];
        for r in 0..b * k {
            one_hot[r * k + r % k] = T::one();
        }
        parts.push(tape.constant_from(&[b * k, k], &one_hot)?);
    }
    Ok(tape.concat(&parts, 1)?)
}

/// The actor head: the Gaussian mean and a state-independent log-std.
///
/// A bounded per-UAV actor and a critic on 3 states of K = 2 UAVs: the actor gives 2K means per
/// state, all inside `(-1, 1)` (tanh), and a log-std of width 2K; the critic one value per state:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::heads::{ActorHead, ActorHeadConfig, CriticHead, CriticHeadConfig, CriticHeadKind};
/// use mmdegat::nn::{init::Init, ActorHeadKind, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let mut init = Init::new(0);
/// let (d_in, d_uav, d_hidden, num_uavs) = (4, 3, 8, 2);
/// let kind = ActorHeadKind::PerUav;
/// let actor_config = ActorHeadConfig { kind, d_in, d_uav, d_hidden, num_uavs, bounded: true, identity: false };
/// let actor = ActorHead::new(&mut store, &mut init, "actor", actor_config).unwrap();
/// let kind = CriticHeadKind::Team;
/// let critic_config = CriticHeadConfig { kind, d_in, d_uav, d_hidden, num_uavs, identity: false };
/// let critic = CriticHead::new(&mut store, &mut init, "critic", critic_config).unwrap();
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let fused = tape.constant(Tensor::from_shape_vec(vec![3, 4], (0..12).map(|i| i as f64 - 6.0).collect()).unwrap());
/// // UAV k of state b is row 2 b + k.
/// let uavs = tape.constant(Tensor::from_shape_vec(vec![6, 3], (0..18).map(|i| (i % 4) as f64).collect()).unwrap());
/// let mean = actor.forward(&mut tape, &p, fused, Some(uavs)).unwrap();
/// assert_eq!(tape.shape(mean), &[3, 4]); // [B, 2K]: UAV k's (x, y) at 2k, 2k + 1
/// assert!(tape.value(mean).iter().all(|m| m.abs() < 1.0));
/// assert_eq!(store.get(actor.log_std).shape(), &[4]);
/// let value = critic.forward(&mut tape, &p, fused, None).unwrap();
/// assert_eq!(tape.shape(value), &[3]); // [B]
/// ```
#[derive(Debug, Clone)]
pub struct ActorHead {
    /// The mean MLP (per-UAV: `d_uav + d_in -> 2`; joint: `d_in -> 2K`).
    pub mlp: MlpHead,
    /// `log_std` `[2K]`.
    pub log_std: ParamId,
    /// Per-UAV or joint.
    pub kind: ActorHeadKind,
    /// K.
    pub num_uavs: usize,
    /// Squash the mean with tanh into `(-1, 1)`.
    pub bounded: bool,
    /// Per-UAV head only: append the one-hot index of UAV k to its input.
    pub identity: bool,
}

/// The shape of an [`ActorHead`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorHeadConfig {
    /// Per-UAV or joint.
    pub kind: ActorHeadKind,
    /// Width of the fused features.
    pub d_in: usize,
    /// Width of a UAV's own embedding (read by the per-UAV head only).
    pub d_uav: usize,
    /// Hidden width of the MLP.
    pub d_hidden: usize,
    /// K.
    pub num_uavs: usize,
    /// Squash the mean with tanh into `(-1, 1)`.
    pub bounded: bool,
    /// Append UAV k's one-hot index (K wide) to its input (per-UAV head only).
    pub identity: bool,
}

impl ActorHead {
    /// Registers `{name}.l1`, `{name}.l2` (gain 0.01) and `{name}.log_std` (zeros).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        config: ActorHeadConfig,
    ) -> Result<Self> {
        let ActorHeadConfig { kind, d_in, d_uav, d_hidden, num_uavs, bounded, identity } = config;
        let action_dim = 2 * num_uavs;
        let d_id = if identity { num_uavs } else { 0 };
        let mlp = match kind {
            ActorHeadKind::PerUav => MlpHead::new(store, init, name, d_uav + d_in + d_id, d_hidden, 2, GAIN_ACTOR_OUT)?,
            ActorHeadKind::Joint => MlpHead::new(store, init, name, d_in, d_hidden, action_dim, GAIN_ACTOR_OUT)?,
        };
        let log_std = store.add(format!("{name}.log_std"), tensor(&[action_dim], &vec![0.0; action_dim]))?;
        Ok(ActorHead { mlp, log_std, kind, num_uavs, bounded, identity: identity && kind == ActorHeadKind::PerUav })
    }

    /// The means `[B, 2K]` from the fused features `fused` `[B, d_in]` and, for the per-UAV
    /// head, the UAVs' own embeddings `uavs` `[B K, d_uav]` (state-major: row `b K + k` is UAV k
    /// of state b).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, fused: Var, uavs: Option<Var>) -> Result<Var> {
        let b = tape.shape(fused)[0];
        let k = self.num_uavs;
        let mean = match self.kind {
            ActorHeadKind::Joint => self.mlp.forward(tape, p, fused)?,
            ActorHeadKind::PerUav => {
                let uavs = uavs.ok_or_else(|| NnError::Batch("the per-UAV actor needs UAV embeddings".into()))?;
                let x = per_uav_input(tape, fused, uavs, k, self.identity)?;
                let m = self.mlp.forward(tape, p, x)?;
                tape.reshape(m, &[b, 2 * k])?
            }
        };
        Ok(if self.bounded { tape.tanh(mean) } else { mean })
    }
}

/// The critic head.
#[derive(Debug, Clone)]
pub struct CriticHead {
    /// The value MLP (one output; per-UAV: `d_uav + d_in (+ K) -> 1`, team: `d_in -> 1`).
    pub mlp: MlpHead,
    /// Team or per-UAV.
    pub kind: CriticHeadKind,
    /// K.
    pub num_uavs: usize,
    /// Per-UAV critic only: append the one-hot index of UAV k to its input.
    pub identity: bool,
}

/// The shape of a [`CriticHead`]; `d_uav`, `num_uavs` and `identity` are read by the per-UAV
/// critic only, as in [`ActorHeadConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CriticHeadConfig {
    /// Team or per-UAV.
    pub kind: CriticHeadKind,
    /// Width of the fused features.
    pub d_in: usize,
    /// Width of a UAV's own embedding.
    pub d_uav: usize,
    /// Hidden width of the MLP.
    pub d_hidden: usize,
    /// K.
    pub num_uavs: usize,
    /// Append UAV k's one-hot index to its input.
    pub identity: bool,
}

impl CriticHead {
    /// Registers `{name}.l1`, `{name}.l2` (gain 1).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        config: CriticHeadConfig,
    ) -> Result<Self> {
        let CriticHeadConfig { kind, d_in, d_uav, d_hidden, num_uavs, identity } = config;
        let identity = identity && kind == CriticHeadKind::PerUav;
        let d = match kind {
            CriticHeadKind::Team => d_in,
            CriticHeadKind::PerUav => d_uav + d_in + if identity { num_uavs } else { 0 },
        };
        Ok(CriticHead { mlp: MlpHead::new(store, init, name, d, d_hidden, 1, GAIN_LINEAR)?, kind, num_uavs, identity })
    }

    /// Values: `[B]` for the team critic; `[B, K]` for the per-UAV one, which needs the UAVs'
    /// embeddings `uavs` `[B K, d_uav]` (as [`ActorHead::forward`]).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, fused: Var, uavs: Option<Var>) -> Result<Var> {
        let b = tape.shape(fused)[0];
        match self.kind {
            CriticHeadKind::Team => {
                let v = self.mlp.forward(tape, p, fused)?;
                Ok(tape.reshape(v, &[b])?)
            }
            CriticHeadKind::PerUav => {
                let uavs = uavs.ok_or_else(|| NnError::Batch("the per-UAV critic needs UAV embeddings".into()))?;
                let x = per_uav_input(tape, fused, uavs, self.num_uavs, self.identity)?;
                let v = self.mlp.forward(tape, p, x)?;
                Ok(tape.reshape(v, &[b, self.num_uavs])?)
            }
        }
    }
}

/// `log N(a; mean, diag(exp(log_std))^2)` summed over action dimensions:
/// `sum_k -0.5 ((a_k - mu_k) / sigma_k)^2 - log sigma_k - 0.5 ln(2 pi)`, shape `[B]`.
/// `mean` and `action` are `[B, A]`, `log_std` is `[A]`.
pub fn gaussian_log_prob<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, action: Var) -> Result<Var> {
    let lp = gaussian_log_density(tape, mean, log_std, action)?;
    Ok(tape.sum_axes(lp, &[1], false)?)
}

/// Each UAV's own log-probability, `[B, K]`: [`gaussian_log_prob`] summed over UAV k's two
/// action dimensions `2k, 2k + 1` only (what the per-UAV critic's probability ratios use; the
/// row sums are [`gaussian_log_prob`]).
pub fn gaussian_log_prob_per_uav<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, action: Var) -> Result<Var> {
    let lp = gaussian_log_density(tape, mean, log_std, action)?;
    let (b, a) = (tape.shape(lp)[0], tape.shape(lp)[1]);
    if a % 2 != 0 {
        return Err(NnError::Batch(format!("{a} action dimensions are not 2 per UAV")));
    }
    let lp = tape.reshape(lp, &[b, a / 2, 2])?;
    Ok(tape.sum_axes(lp, &[2], false)?)
}

/// The per-dimension terms of [`gaussian_log_prob`], `[B, A]`, after checking the shapes.
fn gaussian_log_density<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, action: Var) -> Result<Var> {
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
    Ok(tape.add_scalar(lp, T::c(-0.5 * std::f64::consts::TAU.ln())))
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

    /// Heads on fused width 4, UAV embedding width 3, hidden 5, K = 3.
    fn actor_config(kind: ActorHeadKind, bounded: bool, identity: bool) -> ActorHeadConfig {
        ActorHeadConfig { kind, d_in: 4, d_uav: 3, d_hidden: 5, num_uavs: 3, bounded, identity }
    }

    fn critic_config(kind: CriticHeadKind, identity: bool) -> CriticHeadConfig {
        CriticHeadConfig { kind, d_in: 4, d_uav: 3, d_hidden: 5, num_uavs: 3, identity }
    }

    #[test]
    fn heads_gradients() {
        // Both actor kinds, with and without the tanh bound and the UAV index, on 2 states of 3 UAVs.
        for (kind, bounded, identity) in [
            (ActorHeadKind::PerUav, true, true),
            (ActorHeadKind::PerUav, false, false),
            (ActorHeadKind::Joint, true, false),
        ] {
            let mut store = ParamStore::<f64>::new();
            let actor = ActorHead::new(&mut store, &mut Init::new(1), "actor", actor_config(kind, bounded, identity));
            let actor = actor.unwrap();
            let critic = critic_config(CriticHeadKind::Team, false);
            let critic = CriticHead::new(&mut store, &mut Init::new(2), "critic", critic).unwrap();
            let uav_critic = critic_config(CriticHeadKind::PerUav, identity);
            let uav_critic = CriticHead::new(&mut store, &mut Init::new(5), "uav_critic", uav_critic).unwrap();
            let mut g = Gen::new(3);
            let mut inputs: Vec<_> = store.values().iter().map(|v| g.uniform(v.shape(), -1.0, 1.0)).collect();
            let n = inputs.len();
            inputs.push(g.uniform(&[2, 4], -1.0, 1.0));
            inputs.push(g.uniform(&[6, 3], -1.0, 1.0));
            let report = gradcheck(&inputs, |t, v| {
                let p = Bound::from_vars(v[..n].to_vec());
                let m = actor.forward(t, &p, v[n], Some(v[n + 1]))?;
                let c = critic.forward(t, &p, v[n], None)?;
                let c = t.reshape(c, &[2, 1])?;
                let cu = uav_critic.forward(t, &p, v[n], Some(v[n + 1]))?;
                Ok(t.concat(&[m, c, cu], 1)?)
            });
            assert!(report.passed(), "{kind:?} bounded {bounded} identity {identity}: {report}");
        }
    }

    /// A per-UAV head on 2 states of 3 UAVs with random weights in `[-scale, scale]`, as a function
    /// from the UAV embeddings `[6, 3]` to the means `[2, 6]`.
    fn per_uav_means(
        identity: bool,
        scale: f64,
    ) -> impl Fn(&crate::autodiff::Tensor<f64>) -> crate::autodiff::Tensor<f64> {
        let mut store = ParamStore::<f64>::new();
        let config = actor_config(ActorHeadKind::PerUav, true, identity);
        let actor = ActorHead::new(&mut store, &mut Init::new(1), "actor", config).unwrap();
        let mut g = Gen::new(7);
        let values: Vec<_> = store.values().iter().map(|v| g.uniform(v.shape(), -scale, scale)).collect();
        let fused = g.uniform(&[2, 4], -1.0, 1.0);
        move |uavs| {
            let mut t = Tape::inference();
            let vars: Vec<Var> = values.iter().map(|v| t.constant(v.clone())).collect();
            let (f, u) = (t.constant(fused.clone()), t.constant(uavs.clone()));
            let m = actor.forward(&mut t, &Bound::from_vars(vars), f, Some(u)).unwrap();
            t.value(m).clone()
        }
    }

    #[test]
    fn without_the_index_the_per_uav_head_permutes_its_means_with_the_uavs_and_bounds_them() {
        // Large weights, so that an unbounded mean would leave [-1, 1].
        let means = per_uav_means(false, 3.0);
        let uavs = Gen::new(8).uniform(&[6, 3], -1.0, 1.0);
        let base = means(&uavs);
        assert!(base.iter().all(|m| m.abs() < 1.0));
        // Swap UAVs 0 and 2 of state 1 (rows 3 and 5): its means swap pairs, state 0 is unchanged.
        let mut swapped = uavs.clone();
        for c in 0..3 {
            swapped.swap([3, c], [5, c]);
        }
        let m = means(&swapped);
        let perm = [2, 1, 0];
        for b in 0..2 {
            for k in 0..3 {
                let from = if b == 1 { perm[k] } else { k };
                for axis in 0..2 {
                    assert_eq!(m[[b, 2 * k + axis]], base[[b, 2 * from + axis]], "state {b} UAV {k}");
                }
            }
        }
        assert_ne!(m, base);
    }

    #[test]
    fn the_uav_index_tells_two_uavs_in_the_same_state_apart() {
        // UAVs 0 and 1 of state 0 have the same embedding (two UAVs at one place, same battery).
        let mut uavs = Gen::new(8).uniform(&[6, 3], -1.0, 1.0);
        for c in 0..3 {
            uavs[[1, c]] = uavs[[0, c]];
        }
        let same = per_uav_means(false, 0.5)(&uavs);
        assert_eq!((same[[0, 0]], same[[0, 1]]), (same[[0, 2]], same[[0, 3]]), "without the index they must act alike");
        let told = per_uav_means(true, 0.5)(&uavs);
        for axis in 0..2 {
            assert!((told[[0, axis]] - told[[0, 2 + axis]]).abs() > 1e-3, "axis {axis}: {told:?}");
        }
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

    #[test]
    fn per_uav_log_probs_split_the_joint_one_by_uav_and_have_correct_gradients() {
        // 3 states of K = 2 UAVs: UAV k's log-probability is the sum over dimensions 2k, 2k + 1.
        let mut g = Gen::new(9);
        let (mu, ls, a) = (g.uniform(&[3, 4], -1.0, 1.0), g.uniform(&[4], -0.5, 0.5), g.uniform(&[3, 4], -1.0, 1.0));
        let mut tape = Tape::inference();
        let (mv, lv, av) = (tape.constant(mu.clone()), tape.constant(ls.clone()), tape.constant(a.clone()));
        let per = gaussian_log_prob_per_uav(&mut tape, mv, lv, av).unwrap();
        assert_eq!(tape.shape(per), &[3, 2]);
        for b in 0..3 {
            for k in 0..2 {
                // The joint log-probability of UAV k's two dimensions alone.
                let dims = [2 * k, 2 * k + 1];
                let one = |t: &mut Tape<f64>, x: &crate::autodiff::Tensor<f64>, cols: &[usize]| {
                    let v: Vec<f64> = cols.iter().map(|&c| if x.ndim() == 1 { x[c] } else { x[[b, c]] }).collect();
                    let shape = if x.ndim() == 1 { vec![2] } else { vec![1, 2] };
                    t.constant(crate::autodiff::Tensor::from_shape_vec(shape, v).unwrap())
                };
                let (m1, l1, a1) = (one(&mut tape, &mu, &dims), one(&mut tape, &ls, &dims), one(&mut tape, &a, &dims));
                let want = gaussian_log_prob(&mut tape, m1, l1, a1).unwrap();
                assert!((tape.value(per)[[b, k]] - tape.value(want)[0]).abs() < 1e-12, "state {b} UAV {k}");
            }
        }
        let report = gradcheck(&[mu, ls, a], |t, v| gaussian_log_prob_per_uav(t, v[0], v[1], v[2]));
        assert!(report.passed(), "{report}");
        let (odd_m, odd_l) = (tape.constant(g.uniform(&[3, 3], -1.0, 1.0)), tape.constant(g.uniform(&[3], -0.5, 0.5)));
        assert!(matches!(gaussian_log_prob_per_uav(&mut tape, odd_m, odd_l, odd_m), Err(NnError::Batch(_))));
    }
}
