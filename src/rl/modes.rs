//! The paper's Alg. 2-3 as written (`mode = paper`), made of the steps of one update
//! ([`super::update`]): each actor runs its E epochs locally and sends one gradient, and the
//! learner averages U of them per step.
//!
//! - Barrier (U = N, the default): after the update's rollout, normalisation and GAE, every actor
//!   runs its local epochs (on a local copy of the weights and of Adam) and sends the mean of its
//!   minibatch gradients; the learner averages the N gradients in actor order, clips and steps
//!   once. Reproducible, like the sync mode.
//! - Asynchronous (U < N): each actor syncs the learner's current weights when it starts, rolls
//!   out its segment alone, normalises, runs GAE and its local epochs, and sends its gradient;
//!   the learner steps as soon as it holds U gradients (in arrival order). Actors that start
//!   later see newer weights, so results depend on thread timing and are *not* reproducible. A
//!   remainder of fewer than U gradients left at the end of a round is applied then, so every
//!   round ends with every gradient applied (and a checkpoint loses nothing).

use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;

use crate::nn::{clip_grad_norm, ActorCritic, Adam, NnError};

use super::config::{DistMode, PpoConfig};
use super::error::TrainError;
use super::learner::{GradSum, Grads, StatsAcc};
use super::rollout::{collect, Actor, RolloutTime};
use super::trainer::{Timing, Trainer, UpdateReport};
use super::update::{advantages, learner_step, minibatch_gradient, scale_rewards, shuffled, ActorData, Round};

/// Step 4 in the barrier mode (U = N): every actor's local epochs in parallel, then one learner
/// step on the mean of their gradients, in actor order. Returns the loss statistics and the
/// epochs run.
pub fn barrier_epochs(
    model: &mut ActorCritic<f32>,
    adam: &mut Adam<f32>,
    actors: &mut [Actor],
    data: &[ActorData],
    cfg: &PpoConfig,
) -> Result<(StatsAcc, usize), TrainError> {
    let orders: Vec<Vec<Vec<usize>>> = actors
        .iter_mut()
        .zip(data)
        .map(|(a, d)| (0..cfg.epochs).map(|_| shuffled(d.traj.len(), &mut a.shuffle_rng)).collect())
        .collect();
    let (weights, optimizer) = (&*model, &*adam);
    let results: Vec<Result<_, NnError>> =
        data.par_iter().zip(orders.par_iter()).map(|(d, o)| local_epochs(weights, optimizer, d, o, cfg)).collect();
    let (mut sum, mut acc) = (GradSum::default(), StatsAcc::default());
    for r in results {
        let (g, a) = r?;
        acc.merge(&a);
        sum.add(&g);
    }
    learner_step(model, adam, &mut sum, &mut acc, cfg.max_grad_norm)?;
    Ok((acc, cfg.epochs))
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

impl Trainer {
    /// Paper mode with U < N: rollouts and learning interleave (see the module docs).
    pub(super) fn asynchronous(&self) -> bool {
        let cfg = &self.config.ppo;
        cfg.mode == DistMode::Paper && cfg.update_threshold.is_some_and(|u| u < cfg.actors)
    }

    /// One asynchronous update: this update's log-std and learning rate, the round, its report.
    pub(super) fn update_async(&mut self) -> Result<UpdateReport, TrainError> {
        self.set_log_std()?;
        let lr = self.set_learning_rate();
        let round = self.round_async()?;
        Ok(self.report(round, lr))
    }

    /// The asynchronous round: actors run on their own, the learner steps every U gradients.
    fn round_async(&mut self) -> Result<Round, TrainError> {
        let cfg = self.config.ppo.clone();
        let threshold = cfg.update_threshold.unwrap_or(cfg.actors);
        let (steps, fixed, obs_norm) = (self.rollout_steps, self.config.fixed_scenario_seed, self.obs_norm.clone());
        let learner = Mutex::new(AsyncLearner {
            model: &mut self.model,
            adam: &mut self.adam,
            pending: GradSum::default(),
            stats: StatsAcc::default(),
        });
        let t0 = Instant::now();
        let outcomes: Vec<Result<_, TrainError>> = self
            .actors
            .par_chunks_mut(1)
            .map(|actor| {
                // SyncWeights (Alg. 2 line 3): whatever the learner holds right now.
                let (model, adam) = {
                    let l = learner.lock().map_err(|_| TrainError::LearnerPoisoned)?;
                    (l.model.clone(), l.adam.clone())
                };
                let mut rt = RolloutTime::default();
                let mut ro = collect(&model, actor, steps, obs_norm.as_ref(), fixed, &mut rt)?;
                scale_rewards(actor, &mut ro.trajectories);
                let traj = ro.trajectories.pop().unwrap_or_default();
                let d = advantages(traj, &ro.bootstrap[0], cfg.gamma, cfg.gae_lambda);
                let orders: Vec<Vec<usize>> =
                    (0..cfg.epochs).map(|_| shuffled(d.traj.len(), &mut actor[0].shuffle_rng)).collect();
                let (g, acc) = local_epochs(&model, &adam, &d, &orders, &cfg)?;
                // SendGradients; the learner steps once it holds U of them (Alg. 3 lines 3-10).
                let mut l = learner.lock().map_err(|_| TrainError::LearnerPoisoned)?;
                l.stats.merge(&acc);
                l.pending.add(&g);
                if l.pending.count() >= threshold {
                    l.step(cfg.max_grad_norm)?;
                }
                Ok((d, ro.finished, ro.raw_nodes, rt))
            })
            .collect();
        let mut l = learner.into_inner().map_err(|_| TrainError::LearnerPoisoned)?;
        l.step(cfg.max_grad_norm)?;
        let stats = l.stats;
        let (mut data, mut episodes, mut timing) = (Vec::new(), Vec::new(), Timing::default());
        for o in outcomes {
            let (d, finished, raw, rt) = o?;
            // The node-feature statistics take in every actor's rollout, in actor order.
            if let Some(s) = &mut self.obs_norm {
                s.update(&raw);
            }
            data.push(d);
            episodes.extend(finished);
            timing.inference_s += rt.inference_s;
            timing.env_s += rt.env_s;
        }
        // Rollouts and learning overlap here; the rest of the wall time is learning.
        timing.update_s = (t0.elapsed().as_secs_f64() - timing.inference_s - timing.env_s).max(0.0);
        Ok(Round { data, episodes, stats, epochs_run: cfg.epochs, timing })
    }
}

/// The learner of an asynchronous round: the global weights and the gradients waiting for a step.
struct AsyncLearner<'a> {
    model: &'a mut ActorCritic<f32>,
    adam: &'a mut Adam<f32>,
    pending: GradSum,
    stats: StatsAcc,
}

impl AsyncLearner<'_> {
    /// Averages the pending gradients (in arrival order), clips and steps; nothing if none wait.
    fn step(&mut self, max_norm: f64) -> Result<(), NnError> {
        learner_step(self.model, self.adam, &mut self.pending, &mut self.stats, max_norm)
    }
}
