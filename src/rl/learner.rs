//! The learning half of an update: GAE on each actor's trajectory, PPO gradients of minibatches,
//! an actor's local epochs (paper mode), and the statistics an update reports.

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::autodiff::{Tape, Tensor};
use crate::env::Observation;
use crate::nn::{clip_grad_norm, ActorCritic, Adam, NnError};

use super::config::PpoConfig;
use super::gae::{gae, Step};
use super::obs::batch;
use super::ppo::{normalize_advantages, ppo_loss, LossStats, Minibatch};
use super::rollout::Transition;

/// Gradients of every parameter, in store order.
pub type Grads = Vec<Tensor<f32>>;

/// One actor's trajectory with its advantages and value targets.
#[derive(Clone)]
pub struct ActorData {
    /// The transitions, oldest first.
    pub traj: Vec<Transition>,
    /// GAE advantages.
    pub adv: Vec<f64>,
    /// Value targets.
    pub ret: Vec<f64>,
}

/// GAE over one trajectory that ends in a truncation bootstrapped with `v_last` = V(s_T).
pub fn actor_data(traj: Vec<Transition>, v_last: f32, gamma: f64, lambda: f64) -> ActorData {
    let steps: Vec<Step> = (0..traj.len())
        .map(|t| Step {
            reward: traj[t].reward,
            value: traj[t].value as f64,
            next_value: traj.get(t + 1).map_or(v_last as f64, |n| n.value as f64),
            terminal: false,
            end: traj[t].end || t + 1 == traj.len(),
        })
        .collect();
    let (adv, ret) = gae(&steps, gamma, lambda);
    ActorData { traj, adv, ret }
}

/// A fresh shuffle of a trajectory's step indices from the actor's own stream.
pub fn shuffled(len: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut order: Vec<usize> = (0..len).collect();
    order.shuffle(rng);
    order
}

/// The PPO gradient of the minibatch `idx` of `d` under `model`'s current weights.
pub fn minibatch_gradient(
    model: &ActorCritic<f32>,
    d: &ActorData,
    idx: &[usize],
    cfg: &PpoConfig,
) -> Result<(Grads, LossStats), NnError> {
    let obs: Vec<&Observation> = idx.iter().map(|&i| &d.traj[i].obs).collect();
    let a_dim = d.traj[0].action.len();
    let actions: Vec<f32> = idx.iter().flat_map(|&i| d.traj[i].action.iter().copied()).collect();
    let mb = Minibatch {
        obs: batch(&obs)?,
        actions: Tensor::from_shape_vec(vec![idx.len(), a_dim], actions).map_err(|e| NnError::Batch(e.to_string()))?,
        old_log_probs: idx.iter().map(|&i| d.traj[i].log_prob).collect(),
        advantages: normalize_advantages(&idx.iter().map(|&i| d.adv[i]).collect::<Vec<_>>()),
        returns: idx.iter().map(|&i| d.ret[i] as f32).collect(),
        old_values: idx.iter().map(|&i| d.traj[i].value).collect(),
    };
    let mut tape = Tape::<f32>::new();
    let bound = model.bind(&mut tape);
    let (loss, stats) = ppo_loss(&mut tape, model, &bound, &mb, cfg)?;
    tape.backward(loss)?;
    Ok((bound.grads(&tape), stats))
}

/// Alg. 2 lines 11-13 for one actor: E epochs of minibatch steps on its own trajectory with a
/// local copy of the weights and of the optimizer; returns the mean of the minibatch gradients
/// (what the actor sends to the learner) and the loss statistics.
pub fn local_epochs(
    model: &ActorCritic<f32>,
    adam: &Adam<f32>,
    d: &ActorData,
    orders: &[Vec<usize>],
    cfg: &PpoConfig,
) -> Result<(Grads, StatsAcc), NnError> {
    let mut local = model.clone();
    let mut local_adam = adam.clone();
    let mut sum = GradSum::default();
    let mut acc = StatsAcc::default();
    for order in orders {
        for idx in order.chunks(cfg.minibatch_size) {
            let (mut g, s) = minibatch_gradient(&local, d, idx, cfg)?;
            acc.add(&s);
            sum.add(&g);
            clip_grad_norm(&mut g, cfg.max_grad_norm);
            local_adam.step(local.params_mut(), &g)?;
        }
    }
    Ok((sum.mean().unwrap_or_default(), acc))
}

/// A running sum of gradients, combined in the order they are added.
#[derive(Default)]
pub struct GradSum {
    total: Option<Grads>,
    count: usize,
}

impl GradSum {
    /// Adds one gradient.
    pub fn add(&mut self, g: &[Tensor<f32>]) {
        match &mut self.total {
            None => self.total = Some(g.to_vec()),
            Some(t) => t.iter_mut().zip(g).for_each(|(t, x)| *t += x),
        }
        self.count += 1;
    }

    /// How many were added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The mean, or `None` if nothing was added; resets the sum.
    pub fn mean(&mut self) -> Option<Grads> {
        let inv = 1.0 / self.count.max(1) as f32;
        self.count = 0;
        self.total.take().map(|mut t| {
            t.iter_mut().for_each(|x| x.mapv_inplace(|v| v * inv));
            t
        })
    }
}

/// `1 - Var(R - V) / Var(R)` over all actors' data: how much of the return the critic explains.
pub fn explained_variance(data: &[ActorData]) -> f64 {
    let pairs: Vec<(f64, f64)> =
        data.iter().flat_map(|d| d.ret.iter().zip(&d.traj).map(|(&r, t)| (r, t.value as f64))).collect();
    let n = pairs.len().max(1) as f64;
    let var = |xs: Vec<f64>| {
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let var_r = var(pairs.iter().map(|p| p.0).collect());
    let var_res = var(pairs.iter().map(|p| p.0 - p.1).collect());
    if var_r == 0.0 {
        0.0
    } else {
        1.0 - var_res / var_r
    }
}

/// Running sums of loss statistics and learner steps.
#[derive(Debug, Clone, Default)]
pub struct StatsAcc {
    n: usize,
    sum: LossStats,
    gate_n: usize,
    gate: [f64; 2],
    /// Sum of pre-clip global gradient norms of the learner's steps.
    pub grad_norm: f64,
    /// Learner steps taken.
    pub steps: usize,
}

impl StatsAcc {
    /// Adds one minibatch's statistics.
    pub fn add(&mut self, s: &LossStats) {
        self.n += 1;
        self.sum.policy_loss += s.policy_loss;
        self.sum.value_loss += s.value_loss;
        self.sum.entropy += s.entropy;
        self.sum.approx_kl += s.approx_kl;
        self.sum.clip_fraction += s.clip_fraction;
        if let Some(g) = s.gate {
            self.gate_n += 1;
            self.gate[0] += g[0];
            self.gate[1] += g[1];
        }
    }

    /// Adds another accumulator's minibatch statistics.
    pub fn merge(&mut self, o: &StatsAcc) {
        self.n += o.n;
        self.sum.policy_loss += o.sum.policy_loss;
        self.sum.value_loss += o.sum.value_loss;
        self.sum.entropy += o.sum.entropy;
        self.sum.approx_kl += o.sum.approx_kl;
        self.sum.clip_fraction += o.sum.clip_fraction;
        self.gate_n += o.gate_n;
        self.gate[0] += o.gate[0];
        self.gate[1] += o.gate[1];
    }

    /// The means.
    pub fn mean(&self) -> LossStats {
        let n = self.n.max(1) as f64;
        LossStats {
            policy_loss: self.sum.policy_loss / n,
            value_loss: self.sum.value_loss / n,
            entropy: self.sum.entropy / n,
            approx_kl: self.sum.approx_kl / n,
            clip_fraction: self.sum.clip_fraction / n,
            gate: (self.gate_n > 0).then(|| [self.gate[0] / self.gate_n as f64, self.gate[1] / self.gate_n as f64]),
        }
    }

    /// Mean pre-clip gradient norm per learner step.
    pub fn mean_grad_norm(&self) -> f64 {
        self.grad_norm / self.steps.max(1) as f64
    }
}
