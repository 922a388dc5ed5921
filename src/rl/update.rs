//! One PPO update, end to end, in the order CleanRL's `ppo_continuous_action.py` shows it. With
//! `actors = 1` it is Alg. 1; with N actors it is the sync mode ([`DistMode::Sync`]): every
//! minibatch step averages one gradient per actor. The paper's barrier and asynchronous modes
//! ([`super::modes`]) are made of the same steps.
//!
//! ```text
//! 1. rollout     the log-std schedule; every actor steps its env `rollout_steps` times with the
//!                current weights (rollout::collect)
//! 2. normalise   each actor's rewards scaled by its running return statistics; the node features
//!                seen merged into the running statistics (frozen during the rollout)
//! 3. GAE         per actor and value stream, bootstrapped from V(s_T) at the truncation
//! 4. epochs      the learning rate (annealed if asked); for each of E epochs:
//!                  shuffle every actor's steps (its own stream) into minibatches of B
//!                  for each minibatch index j:
//!                    PPO loss of every actor's j-th minibatch and its gradient (in parallel)
//!                    mean of those gradients in actor order, global-norm clip, Adam step
//!                  stop early once the epoch's approximate KL exceeds `target_kl`
//! 5. statistics  loss means, gradient norm, explained variance: the UpdateReport
//! ```
//!
//! [`Trainer::collect`] is steps 1-3, [`Trainer::learn`] steps 4-5, [`Trainer::update`] both.

use std::time::Instant;

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::autodiff::{Tape, Tensor};
use crate::env::Observation;
use crate::nn::{clip_grad_norm, ActorCritic, Adam, NnError};

use super::config::{DistMode, PpoConfig};
use super::error::TrainError;
use super::gae::{gae, Step};
use super::learner::{explained_variance, GradSum, Grads, StatsAcc};
use super::modes::barrier_epochs;
use super::obs::batch;
use super::ppo::{normalize_advantages, ppo_loss, LossStats, Minibatch};
use super::rollout::{collect, Actor, EpisodeReport, RolloutTime, Transition};
use super::trainer::{Timing, Trainer, UpdateReport};

impl Trainer {
    /// One update: steps 1-3 ([`Self::collect`]) then 4-5 ([`Self::learn`]); in the asynchronous
    /// paper mode, which interleaves them, a round of [`super::modes`] instead.
    pub fn update(&mut self) -> Result<UpdateReport, TrainError> {
        if self.asynchronous() {
            return self.update_async();
        }
        let experience = self.collect()?;
        self.learn(experience)
    }

    /// Steps 1-3: rollout, normalisation, GAE (sync mode, and paper mode with U = N). The
    /// asynchronous paper mode has no separate collect phase.
    pub fn collect(&mut self) -> Result<Experience, TrainError> {
        if self.asynchronous() {
            return Err(TrainError::Invalid("the asynchronous paper mode has no separate collect phase".into()));
        }
        // 1. Rollout with the current weights and this update's log-std.
        self.set_log_std()?;
        let mut time = RolloutTime::default();
        let fixed = self.config.fixed_scenario_seed;
        let mut rollout =
            collect(&self.model, &mut self.actors, self.rollout_steps, self.obs_norm.as_ref(), fixed, &mut time)?;
        // 2. Normalise: scale the rewards; the node features were normalised as they arrived,
        // with statistics frozen for the rollout, which now take in the features it saw.
        scale_rewards(&mut self.actors, &mut rollout.trajectories);
        if let Some(stats) = &mut self.obs_norm {
            stats.update(&rollout.raw_nodes);
        }
        // 3. GAE, actor by actor.
        let (gamma, lambda) = (self.config.ppo.gamma, self.config.ppo.gae_lambda);
        let data: Vec<ActorData> = rollout
            .trajectories
            .into_iter()
            .zip(&rollout.bootstrap)
            .map(|(t, v)| advantages(t, v, gamma, lambda))
            .collect();
        Ok(Experience { data, episodes: rollout.finished, rollout: time })
    }

    /// Steps 4-5: PPO epochs over `experience` (from [`Self::collect`]), then the statistics.
    pub fn learn(&mut self, experience: Experience) -> Result<UpdateReport, TrainError> {
        // 4. Epochs of minibatch steps at this update's learning rate: sync here, or the paper's
        // barrier (every actor's local epochs, one averaged step).
        let lr = self.set_learning_rate();
        let t_update = Instant::now();
        let Experience { data, episodes, rollout } = experience;
        let (model, adam, actors, cfg) = (&mut self.model, &mut self.adam, &mut self.actors, &self.config.ppo);
        let (stats, epochs_run) = match cfg.mode {
            DistMode::Sync => sync_epochs(model, adam, actors, &data, cfg)?,
            DistMode::Paper => barrier_epochs(model, adam, actors, &data, cfg)?,
        };
        let timing = Timing {
            inference_s: rollout.inference_s,
            env_s: rollout.env_s,
            update_s: t_update.elapsed().as_secs_f64(),
        };
        // 5. Statistics.
        Ok(self.report(Round { data, episodes, stats, epochs_run, timing }, lr))
    }

    /// Step 5: counts the update and turns its round into the report.
    pub(super) fn report(&mut self, round: Round, lr: f64) -> UpdateReport {
        self.update += 1;
        self.env_steps += (self.rollout_steps * self.actors.len()) as u64;
        self.last_timing = round.timing;
        let stats = round.stats.mean();
        UpdateReport {
            update: self.update,
            env_steps: self.env_steps,
            learning_rate: lr,
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
            grad_norm: round.stats.mean_grad_norm(),
            explained_variance: explained_variance(&round.data),
            gate: stats.gate,
            epochs_run: round.epochs_run,
            episodes: round.episodes,
        }
    }
}

/// Step 2 for rewards: with reward normalisation on, scales each actor's trajectory by its own
/// running return statistics, a rollout at a time (see `RewardScaler::scale_rollout`).
pub fn scale_rewards(actors: &mut [Actor], trajectories: &mut [Vec<Transition>]) {
    for (a, traj) in actors.iter_mut().zip(trajectories) {
        if let Some(scaler) = &mut a.reward_scaler {
            let mut rewards: Vec<f64> = traj.iter().flat_map(|t| t.reward.iter().copied()).collect();
            let ends: Vec<bool> = traj.iter().map(|t| t.end).collect();
            scaler.scale_rollout(&mut rewards, &ends);
            for (r, scaled) in traj.iter_mut().flat_map(|t| t.reward.iter_mut()).zip(rewards) {
                *r = scaled;
            }
        }
    }
}

/// One actor's trajectory with its advantages and value targets.
#[derive(Clone)]
pub struct ActorData {
    /// The transitions, oldest first.
    pub traj: Vec<Transition>,
    /// GAE advantages, step-major: with G value streams, stream g of step t at `t G + g`.
    pub adv: Vec<f64>,
    /// Value targets, in the same layout.
    pub ret: Vec<f64>,
}

impl ActorData {
    /// Value streams per step (1 for the team critic, K for the per-UAV one).
    pub fn streams(&self) -> usize {
        self.traj.first().map_or(1, |t| t.value.len())
    }
}

/// Step 3: GAE over one trajectory that ends in a truncation bootstrapped with `v_last` = V(s_T),
/// for each value stream on its own (its rewards, its values).
pub fn advantages(traj: Vec<Transition>, v_last: &[f32], gamma: f64, lambda: f64) -> ActorData {
    let streams = v_last.len();
    let (mut adv, mut ret) = (vec![0.0; traj.len() * streams], vec![0.0; traj.len() * streams]);
    for g in 0..streams {
        let steps: Vec<Step> = (0..traj.len())
            .map(|t| Step {
                reward: traj[t].reward[g],
                value: traj[t].value[g] as f64,
                next_value: traj.get(t + 1).map_or(v_last[g], |n| n.value[g]) as f64,
                terminal: false,
                end: traj[t].end || t + 1 == traj.len(),
            })
            .collect();
        let (a, r) = gae(&steps, gamma, lambda);
        for t in 0..traj.len() {
            adv[t * streams + g] = a[t];
            ret[t * streams + g] = r[t];
        }
    }
    ActorData { traj, adv, ret }
}

/// Step 4 in sync mode: E epochs; at every minibatch index each actor computes the gradient of its
/// own minibatch, and the learner averages them in actor order and steps once. Returns the loss
/// statistics and the epochs run.
pub fn sync_epochs(
    model: &mut ActorCritic<f32>,
    adam: &mut Adam<f32>,
    actors: &mut [Actor],
    data: &[ActorData],
    cfg: &PpoConfig,
) -> Result<(StatsAcc, usize), TrainError> {
    let mut acc = StatsAcc::default();
    let mut epochs_run = 0;
    for _ in 0..cfg.epochs {
        // Every actor shuffles its own steps; the longest trajectory sets the minibatch count.
        let orders: Vec<Vec<usize>> =
            actors.iter_mut().zip(data).map(|(a, d)| shuffled(d.traj.len(), &mut a.shuffle_rng)).collect();
        let minibatches = orders.iter().map(|o| o.len().div_ceil(cfg.minibatch_size)).max().unwrap_or(0);
        let mut epoch = StatsAcc::default();
        for j in 0..minibatches {
            // The loss and gradient of every actor's j-th minibatch (if it has one), in parallel.
            let weights = &*model;
            let results: Vec<Result<Option<_>, NnError>> = data
                .par_iter()
                .zip(orders.par_iter())
                .map(|(d, order)| {
                    let lo = j * cfg.minibatch_size;
                    let idx = order.get(lo..(lo + cfg.minibatch_size).min(order.len()));
                    idx.filter(|i| !i.is_empty()).map(|idx| minibatch_gradient(weights, d, idx, cfg)).transpose()
                })
                .collect();
            // Their mean in actor order, clipped, one Adam step.
            let mut sum = GradSum::default();
            for r in results {
                if let Some((g, s)) = r? {
                    epoch.add(&s);
                    sum.add(&g);
                }
            }
            learner_step(model, adam, &mut sum, &mut acc, cfg.max_grad_norm)?;
        }
        acc.merge(&epoch);
        epochs_run += 1;
        // Target-KL early stop (off by default): skip the remaining epochs once the policy has
        // moved too far from the one that collected the data.
        if cfg.target_kl.is_some_and(|k| epoch.mean().approx_kl > k) {
            break;
        }
    }
    Ok((acc, epochs_run))
}

/// A fresh shuffle of a trajectory's step indices from the actor's own stream.
pub fn shuffled(len: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut order: Vec<usize> = (0..len).collect();
    order.shuffle(rng);
    order
}

/// The minibatch loss and its gradient: the PPO loss of eq. (28) of the steps `idx` of `d`
/// (advantages normalised over the minibatch) under `model`'s current weights, recorded on a
/// fresh tape and differentiated.
pub fn minibatch_gradient(
    model: &ActorCritic<f32>,
    d: &ActorData,
    idx: &[usize],
    cfg: &PpoConfig,
) -> Result<(Grads, LossStats), NnError> {
    let obs: Vec<&Observation> = idx.iter().map(|&i| &d.traj[i].obs).collect();
    let a_dim = d.traj[0].action.len();
    let actions: Vec<f32> = idx.iter().flat_map(|&i| d.traj[i].action.iter().copied()).collect();
    // Every per-step quantity has one entry per value stream, step-major.
    let g = d.streams();
    let rows = |i: usize| i * g..(i + 1) * g;
    let mb = Minibatch {
        obs: batch(&obs)?,
        actions: Tensor::from_shape_vec(vec![idx.len(), a_dim], actions).map_err(|e| NnError::Batch(e.to_string()))?,
        old_log_probs: idx.iter().flat_map(|&i| d.traj[i].log_prob.iter().copied()).collect(),
        advantages: normalize_advantages(&idx.iter().flat_map(|&i| d.adv[rows(i)].iter().copied()).collect::<Vec<_>>()),
        returns: idx.iter().flat_map(|&i| d.ret[rows(i)].iter().map(|&r| r as f32)).collect(),
        old_values: idx.iter().flat_map(|&i| d.traj[i].value.iter().copied()).collect(),
    };
    let mut tape = Tape::<f32>::new();
    let bound = model.bind(&mut tape);
    let (loss, stats) = ppo_loss(&mut tape, model, &bound, &mb, cfg)?;
    tape.backward(loss)?;
    Ok((bound.grads(&tape), stats))
}

/// One learner step (Alg. 3 lines 7-8): the mean of the summed gradients, clipped to a global
/// norm of `max_norm`, applied by Adam; counted in `stats`. Nothing happens if none were summed.
pub fn learner_step(
    model: &mut ActorCritic<f32>,
    adam: &mut Adam<f32>,
    sum: &mut GradSum,
    stats: &mut StatsAcc,
    max_norm: f64,
) -> Result<(), NnError> {
    if let Some(mut g) = sum.mean() {
        stats.grad_norm += clip_grad_norm(&mut g, max_norm);
        stats.steps += 1;
        adam.step(model.params_mut(), &g)?;
    }
    Ok(())
}

/// Experience of one update (every actor's trajectory with advantages), from
/// [`Trainer::collect`] for [`Trainer::learn`].
#[derive(Clone)]
pub struct Experience {
    data: Vec<ActorData>,
    episodes: Vec<EpisodeReport>,
    rollout: RolloutTime,
}

impl Experience {
    /// Every actor's trajectory with its advantages, in actor order.
    pub fn data(&self) -> &[ActorData] {
        &self.data
    }

    /// Transitions held (all actors).
    pub fn len(&self) -> usize {
        self.data.iter().map(|d| d.traj.len()).sum()
    }

    /// Whether no transition is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What one update's rollouts and learning produced, for its report.
pub(super) struct Round {
    /// Every actor's data, in actor order.
    pub(super) data: Vec<ActorData>,
    /// Episodes that finished.
    pub(super) episodes: Vec<EpisodeReport>,
    /// Loss statistics and learner steps.
    pub(super) stats: StatsAcc,
    /// Epochs run.
    pub(super) epochs_run: usize,
    /// Wall-clock split.
    pub(super) timing: Timing,
}
