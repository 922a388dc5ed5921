//! What the learner accumulates over an update: sums of gradients, combined in a fixed order
//! so that their mean has the same bits on any thread count, sums of the minibatches' loss
//! statistics, and the explained variance the update reports.

use crate::autodiff::Tensor;

use super::ppo::LossStats;
use super::update::ActorData;

/// Gradients of every parameter, in store order.
pub type Grads = Vec<Tensor<f32>>;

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
    let pairs: Vec<(f64, f64)> = data
        .iter()
        .flat_map(|d| d.ret.iter().zip(d.traj.iter().flat_map(|t| &t.value)).map(|(&r, &v)| (r, v as f64)))
        .collect();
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
