//! The distributed actor-learner: rollouts by N actors, GAE, and PPO updates in `sync` or
//! `paper` mode (see [`DistMode`]). `actors = 1` is single-environment PPO (Alg. 1).
//!
//! One [`Trainer::update`] is one round of Alg. 2-3:
//!
//! ```text
//! 1. rollout  every actor steps its env `rollout_steps` times with the current weights; the
//!             policy runs once per step on the batch of all actors' observations (inference
//!             tape), each actor samples its action from its own stream, the envs step in parallel
//! 2. GAE      per actor, bootstrapped from V(last state) at a truncation
//! 3. update   sync:  for each epoch and minibatch index j, every actor computes the gradient of
//!                    its j-th minibatch (in parallel, each on its own tape); the learner averages
//!                    them in actor order, clips the global norm and takes one Adam step
//!             paper: every actor runs its E epochs locally (local copy, local Adam) and sends
//!                    the mean of its minibatch gradients; the learner averages the N gradients
//!                    in actor order, clips and steps once (U = N, a barrier)
//! ```
//!
//! Reproducibility: every random draw comes from a per-actor stream, all parallel work is per
//! actor or per element, and every sum over actors runs in actor-index order, so the same
//! config and seed give the same bits for any thread count.

use std::time::Instant;

use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::autodiff::{Tape, Tensor};
use crate::env::{ConfigError, Env, EnvError, Observation, ScenarioConfig};
use crate::nn::{gaussian_log_prob, ActorCritic, Adam, ModelConfig, NnError};

use super::config::{DistMode, PpoConfig, PpoConfigError};
use super::gae::{gae, Step};
use super::normalize::RewardScaler;
use super::obs::batch;
use super::ppo::{normalize_advantages, ppo_loss, LossStats, Minibatch};
use super::rollout::{Actor, EpisodeReport, RngState, Transition};

/// Everything that defines a training run (saved with every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The scenario.
    pub scenario: ScenarioConfig,
    /// The network (its `num_uavs` must match the scenario's).
    pub model: ModelConfig,
    /// PPO and actor-learner settings.
    pub ppo: PpoConfig,
    /// The run seed: weights, every actor's episode seeds, actions and shuffles derive from it.
    pub seed: u64,
    /// Episodes per actor (N_epi of Alg. 2).
    pub episodes: usize,
    /// Replay one fixed scenario (this episode seed) in every episode instead of fresh ones:
    /// a debugging aid (can the model fit one layout?) and the smoke test's task.
    pub fixed_scenario_seed: Option<u64>,
}

/// Why training could not start or continue.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An invalid scenario.
    #[error(transparent)]
    Scenario(#[from] ConfigError),
    /// An invalid PPO setting.
    #[error(transparent)]
    Ppo(#[from] PpoConfigError),
    /// The network failed (shape mismatch, bad checkpoint, ...).
    #[error(transparent)]
    Nn(#[from] NnError),
    /// The simulator failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The settings do not fit together.
    #[error("invalid training config: {0}")]
    Invalid(String),
    /// A checkpoint could not be parsed.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

/// What one update did, for logs and the learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    /// Update number (from 1).
    pub update: u64,
    /// Environment steps so far (all actors).
    pub env_steps: u64,
    /// The learning rate used.
    pub learning_rate: f64,
    /// Loss parts and diagnostics, averaged over the update's minibatches and actors.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Policy entropy.
    pub entropy: f64,
    /// Approximate KL.
    pub approx_kl: f64,
    /// Clip fraction.
    pub clip_fraction: f64,
    /// Mean pre-clip global gradient norm of the learner's steps.
    pub grad_norm: f64,
    /// `1 - Var(R - V) / Var(R)` over the update's data.
    pub explained_variance: f64,
    /// Mean fusion gate (graph, image), MM-DEGAT only.
    pub gate: Option<[f64; 2]>,
    /// Epochs actually run (fewer when the target-KL stop fired).
    pub epochs_run: usize,
    /// Episodes that finished during this update's rollout.
    pub episodes: Vec<EpisodeReport>,
}

/// Wall-clock split of one update (not part of any reproducible output).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timing {
    /// Policy inference during the rollout, s.
    pub inference_s: f64,
    /// Environment steps during the rollout, s.
    pub env_s: f64,
    /// GAE, minibatching, gradients and optimizer steps, s.
    pub update_s: f64,
}

impl Timing {
    /// Total seconds.
    pub fn total(&self) -> f64 {
        self.inference_s + self.env_s + self.update_s
    }
}

/// The state of a run that a checkpoint restores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// The run's config.
    pub config: TrainConfig,
    /// Updates done.
    pub update: u64,
    /// Environment steps done.
    pub env_steps: u64,
    /// Per actor: episodes done, the seed of the episode about to run, and the three stream
    /// positions (episodes, actions, shuffle).
    pub actors: Vec<(usize, u64, [RngState; 3])>,
    /// The reward scaler, if reward normalisation is on.
    pub reward_scaler: Option<RewardScaler>,
    /// The network and optimizer (the `nn::checkpoint` JSON format).
    pub network: serde_json::Value,
}

/// A training run in progress.
pub struct Trainer {
    config: TrainConfig,
    model: ActorCritic<f32>,
    adam: Adam<f32>,
    actors: Vec<Actor>,
    update: u64,
    env_steps: u64,
    rollout_steps: usize,
    reward_scaler: Option<RewardScaler>,
    last_timing: Timing,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("model", &self.config.model.kind)
            .field("actors", &self.actors.len())
            .field("update", &self.update)
            .field("env_steps", &self.env_steps)
            .finish_non_exhaustive()
    }
}

impl Trainer {
    /// A fresh run.
    pub fn new(config: TrainConfig) -> Result<Self, TrainError> {
        config.scenario.validate()?;
        config.ppo.validate()?;
        if config.model.num_uavs != config.scenario.num_uavs {
            return Err(TrainError::Invalid(format!(
                "the model drives {} UAVs but the scenario has {}",
                config.model.num_uavs, config.scenario.num_uavs
            )));
        }
        let slots = config.scenario.episode_slots;
        let rollout_steps = config.ppo.rollout_steps.unwrap_or(slots);
        if slots % rollout_steps != 0 {
            return Err(TrainError::Invalid(format!(
                "rollout_steps {rollout_steps} must divide the episode length {slots}, so updates fall on episode boundaries"
            )));
        }
        if config.ppo.mode == DistMode::Paper && config.ppo.update_threshold.is_some_and(|u| u < config.ppo.actors) {
            return Err(TrainError::Invalid(
                "paper mode with update_threshold < actors (asynchronous Alg. 3) is not supported; use U = actors"
                    .into(),
            ));
        }
        let mut model = ActorCritic::new(config.model, config.seed)?;
        let log_std =
            model.params().id("actor.log_std").ok_or_else(|| TrainError::Invalid("no actor.log_std".into()))?;
        model.params_mut().values_mut()[log_std.index()].fill(config.ppo.init_log_std as f32);
        let adam = Adam::new(model.params(), config.ppo.learning_rate);
        let actors = (0..config.ppo.actors)
            .map(|i| Ok(Actor::new(i, Env::new(config.scenario.clone())?, config.seed, config.fixed_scenario_seed)))
            .collect::<Result<Vec<_>, TrainError>>()?;
        let reward_scaler = config.ppo.normalize_reward.then(|| RewardScaler::new(config.ppo.actors, config.ppo.gamma));
        Ok(Trainer {
            config,
            model,
            adam,
            actors,
            update: 0,
            env_steps: 0,
            rollout_steps,
            reward_scaler,
            last_timing: Timing::default(),
        })
    }

    /// The run's config.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The network being trained.
    pub fn model(&self) -> &ActorCritic<f32> {
        &self.model
    }

    /// Updates done.
    pub fn updates_done(&self) -> u64 {
        self.update
    }

    /// Updates the whole run takes: every actor runs `episodes` episodes.
    pub fn total_updates(&self) -> u64 {
        let per_episode = (self.config.scenario.episode_slots / self.rollout_steps) as u64;
        self.config.episodes as u64 * per_episode
    }

    /// Whether the run is finished.
    pub fn is_done(&self) -> bool {
        self.update >= self.total_updates()
    }

    /// The wall-clock split of the last update.
    pub fn last_timing(&self) -> Timing {
        self.last_timing
    }

    /// One round: rollout, GAE, PPO update.
    pub fn update(&mut self) -> Result<UpdateReport, TrainError> {
        let lr = if self.config.ppo.anneal_lr {
            let frac = 1.0 - self.update as f64 / self.total_updates().max(1) as f64;
            self.config.ppo.learning_rate * frac
        } else {
            self.config.ppo.learning_rate
        };
        self.adam.lr = lr;
        let mut timing = Timing::default();
        let Rollout { trajectories, bootstrap, finished: episodes } = self.rollout(&mut timing)?;
        let t_update = Instant::now();
        let data = self.advantages(trajectories, &bootstrap);
        let (stats, grad_norm, epochs_run) = match self.config.ppo.mode {
            DistMode::Sync => self.update_sync(&data)?,
            DistMode::Paper => self.update_paper(&data)?,
        };
        timing.update_s = t_update.elapsed().as_secs_f64();
        self.update += 1;
        self.env_steps += (self.rollout_steps * self.actors.len()) as u64;
        self.last_timing = timing;
        Ok(UpdateReport {
            update: self.update,
            env_steps: self.env_steps,
            learning_rate: lr,
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
            grad_norm,
            explained_variance: explained_variance(&data),
            gate: stats.gate,
            epochs_run,
            episodes,
        })
    }

    /// Step 1: every actor collects `rollout_steps` transitions.
    fn rollout(&mut self, timing: &mut Timing) -> Result<Rollout, TrainError> {
        let n = self.actors.len();
        let mut trajectories: Vec<Vec<Transition>> = (0..n).map(|_| Vec::with_capacity(self.rollout_steps)).collect();
        let mut finished = Vec::new();
        let mut tape = Tape::<f32>::inference();
        let bound = self.model.bind(&mut tape);
        for _ in 0..self.rollout_steps {
            let t_inf = Instant::now();
            tape.truncate(bound.len());
            let obs: Vec<&Observation> = self.actors.iter().map(|a| &a.obs).collect();
            let ob = batch(&obs)?;
            let out = self.model.forward(&mut tape, &bound, &ob)?;
            let (mean, log_std, value) =
                (tape.value(out.mean).clone(), tape.value(out.log_std).clone(), tape.value(out.value).clone());
            let a_dim = log_std.len();
            let ls: Vec<f32> = log_std.iter().copied().collect();
            let actions: Vec<Vec<f32>> = self
                .actors
                .iter_mut()
                .enumerate()
                .map(|(i, a)| {
                    let mu: Vec<f32> = (0..a_dim).map(|k| mean[[i, k]]).collect();
                    super::gaussian::sample(&mu, &ls, &mut a.action_rng)
                })
                .collect();
            // log pi_old on the same tape code as the update's, so the first ratio is exactly 1.
            let flat: Vec<f32> = actions.iter().flatten().copied().collect();
            let av = tape.constant_from(&[n, a_dim], &flat).map_err(NnError::from)?;
            let lp = gaussian_log_prob(&mut tape, out.mean, out.log_std, av)?;
            let log_probs: Vec<f32> = tape.value(lp).iter().copied().collect();
            timing.inference_s += t_inf.elapsed().as_secs_f64();

            let t_env = Instant::now();
            let results: Vec<Result<(Transition, Option<EpisodeReport>), EnvError>> = self
                .actors
                .par_iter_mut()
                .zip(actions.into_par_iter())
                .enumerate()
                .map(|(i, (actor, action))| {
                    let clipped: Vec<f32> = action.iter().map(|a| a.clamp(-1.0, 1.0)).collect();
                    let step = actor.env.step(&clipped)?;
                    let c = &mut actor.current;
                    c.reward += step.reward;
                    c.reward_efficiency += step.parts.efficiency;
                    c.reward_fairness += step.parts.fairness;
                    c.penalty += step.parts.penalty;
                    let obs = std::mem::replace(&mut actor.obs, step.obs);
                    let t = Transition {
                        obs,
                        action,
                        log_prob: log_probs[i],
                        value: value[i],
                        reward: step.reward,
                        end: step.done,
                    };
                    let report = step.done.then(|| {
                        actor.current.kpis = actor.env.kpis();
                        let r = actor.current;
                        actor.episodes += 1;
                        r
                    });
                    Ok((t, report))
                })
                .collect();
            timing.env_s += t_env.elapsed().as_secs_f64();
            for (i, r) in results.into_iter().enumerate() {
                let (mut t, report) = r?;
                if let Some(scaler) = &mut self.reward_scaler {
                    t.reward = scaler.scale(i, t.reward, t.end);
                }
                trajectories[i].push(t);
                finished.extend(report);
            }
        }
        // Bootstrap values of the states reached, before any reset (truncation, not termination).
        let t_inf = Instant::now();
        tape.truncate(bound.len());
        let obs: Vec<&Observation> = self.actors.iter().map(|a| &a.obs).collect();
        let ob = batch(&obs)?;
        let out = self.model.forward(&mut tape, &bound, &ob)?;
        let bootstrap: Vec<f32> = tape.value(out.value).iter().copied().collect();
        timing.inference_s += t_inf.elapsed().as_secs_f64();
        let fixed = self.config.fixed_scenario_seed;
        for a in &mut self.actors {
            if a.env.slot() >= self.config.scenario.episode_slots {
                a.start_episode(fixed);
            }
        }
        Ok(Rollout { trajectories, bootstrap, finished })
    }

    /// Step 2: GAE per actor.
    fn advantages(&self, trajectories: Vec<Vec<Transition>>, bootstrap: &[f32]) -> Vec<ActorData> {
        let (gamma, lambda) = (self.config.ppo.gamma, self.config.ppo.gae_lambda);
        trajectories
            .into_iter()
            .zip(bootstrap)
            .map(|(traj, &v_last)| {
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
            })
            .collect()
    }

    /// Step 3, sync mode.
    fn update_sync(&mut self, data: &[ActorData]) -> Result<(LossStats, f64, usize), TrainError> {
        let cfg = self.config.ppo.clone();
        let mut acc = StatsAcc::default();
        let mut epochs_run = 0;
        for _ in 0..cfg.epochs {
            let orders: Vec<Vec<usize>> = self.actors.iter_mut().zip(data).map(|(a, d)| shuffled(d, a)).collect();
            let steps = orders.iter().map(|o| o.len().div_ceil(cfg.minibatch_size)).max().unwrap_or(0);
            let (mut epoch_kl, mut epoch_n) = (0.0, 0usize);
            for j in 0..steps {
                let model = &self.model;
                let results: Vec<Result<Option<(Grads, LossStats)>, TrainError>> = data
                    .par_iter()
                    .zip(orders.par_iter())
                    .map(|(d, order)| {
                        let lo = j * cfg.minibatch_size;
                        if lo >= order.len() {
                            return Ok(None);
                        }
                        let idx = &order[lo..(lo + cfg.minibatch_size).min(order.len())];
                        actor_gradient(model, d, idx, &cfg).map(Some)
                    })
                    .collect();
                let mut grads: Option<Grads> = None;
                let mut count = 0usize;
                for r in results {
                    if let Some((g, s)) = r? {
                        acc.add(&s);
                        epoch_kl += s.approx_kl;
                        epoch_n += 1;
                        count += 1;
                        match &mut grads {
                            None => grads = Some(g),
                            Some(total) => total.iter_mut().zip(&g).for_each(|(t, x)| *t += x),
                        }
                    }
                }
                if let Some(mut g) = grads {
                    let inv = 1.0 / count as f32;
                    g.iter_mut().for_each(|t| t.mapv_inplace(|x| x * inv));
                    acc.grad_norm += crate::nn::clip_grad_norm(&mut g, cfg.max_grad_norm);
                    acc.steps += 1;
                    self.adam.step(self.model.params_mut(), &g)?;
                }
            }
            epochs_run += 1;
            // Target-KL early stop (off by default): skip the remaining epochs once the policy
            // has moved too far from the one that collected the data.
            if cfg.target_kl.is_some_and(|k| epoch_kl / epoch_n.max(1) as f64 > k) {
                break;
            }
        }
        Ok((acc.mean(), acc.grad_norm / acc.steps.max(1) as f64, epochs_run))
    }

    /// Step 3, paper mode (Alg. 2 lines 11-13 on every actor, Alg. 3 with U = N).
    fn update_paper(&mut self, data: &[ActorData]) -> Result<(LossStats, f64, usize), TrainError> {
        let cfg = self.config.ppo.clone();
        let orders_per_epoch: Vec<Vec<Vec<usize>>> =
            self.actors.iter_mut().zip(data).map(|(a, d)| (0..cfg.epochs).map(|_| shuffled(d, a)).collect()).collect();
        let (model, adam) = (&self.model, &self.adam);
        let results: Vec<Result<(Grads, StatsAcc), TrainError>> = data
            .par_iter()
            .zip(orders_per_epoch.par_iter())
            .map(|(d, orders)| {
                let mut local = model.clone();
                let mut local_adam = adam.clone();
                let mut sum: Option<Grads> = None;
                let mut acc = StatsAcc::default();
                let mut count = 0usize;
                for order in orders {
                    for idx in order.chunks(cfg.minibatch_size) {
                        let (mut g, s) = actor_gradient(&local, d, idx, &cfg)?;
                        acc.add(&s);
                        count += 1;
                        match &mut sum {
                            None => sum = Some(g.clone()),
                            Some(total) => total.iter_mut().zip(&g).for_each(|(t, x)| *t += x),
                        }
                        crate::nn::clip_grad_norm(&mut g, cfg.max_grad_norm);
                        local_adam.step(local.params_mut(), &g)?;
                    }
                }
                let mut sum = sum.unwrap_or_default();
                let inv = 1.0 / count.max(1) as f32;
                sum.iter_mut().for_each(|t| t.mapv_inplace(|x| x * inv));
                Ok((sum, acc))
            })
            .collect();
        let mut total: Option<Grads> = None;
        let mut acc = StatsAcc::default();
        let n = results.len();
        for r in results {
            let (g, a) = r?;
            acc.merge(&a);
            match &mut total {
                None => total = Some(g),
                Some(t) => t.iter_mut().zip(&g).for_each(|(t, x)| *t += x),
            }
        }
        let mut grad_norm = 0.0;
        if let Some(mut g) = total {
            let inv = 1.0 / n as f32;
            g.iter_mut().for_each(|t| t.mapv_inplace(|x| x * inv));
            grad_norm = crate::nn::clip_grad_norm(&mut g, cfg.max_grad_norm);
            self.adam.step(self.model.params_mut(), &g)?;
        }
        Ok((acc.mean(), grad_norm, cfg.epochs))
    }

    /// The run's state, for a checkpoint. Only defined between updates that end on an episode
    /// boundary (every update does when `rollout_steps` is a whole episode, the default).
    pub fn state(&self) -> Result<TrainState, TrainError> {
        if self.actors.iter().any(|a| a.env.slot() != 0) {
            return Err(TrainError::Checkpoint("a checkpoint can only be taken on an episode boundary".into()));
        }
        let network = crate::nn::checkpoint::to_json(&self.model, Some(&self.adam))?;
        let network = serde_json::from_str(&network).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        Ok(TrainState {
            config: self.config.clone(),
            update: self.update,
            env_steps: self.env_steps,
            actors: self
                .actors
                .iter()
                .map(|a| {
                    let streams =
                        [RngState::of(&a.episode_rng), RngState::of(&a.action_rng), RngState::of(&a.shuffle_rng)];
                    (a.episodes, a.current.seed, streams)
                })
                .collect(),
            reward_scaler: self.reward_scaler.clone(),
            network,
        })
    }

    /// Continues a run from its state: the result is bit-identical to never having stopped.
    pub fn resume(state: TrainState) -> Result<Self, TrainError> {
        let mut t = Trainer::new(state.config.clone())?;
        if state.actors.len() != t.actors.len() {
            return Err(TrainError::Checkpoint(format!(
                "{} actor states for {} actors",
                state.actors.len(),
                t.actors.len()
            )));
        }
        let net = serde_json::to_string(&state.network).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        crate::nn::checkpoint::from_json(&net, &mut t.model, Some(&mut t.adam))?;
        for (a, (episodes, seed, [ep, act, sh])) in t.actors.iter_mut().zip(state.actors) {
            a.episodes = episodes;
            a.episode_rng = ep.restore();
            a.action_rng = act.restore();
            a.shuffle_rng = sh.restore();
            // The pending episode's seed was drawn before the checkpoint: replay it, don't redraw.
            a.begin(seed);
        }
        t.update = state.update;
        t.env_steps = state.env_steps;
        t.reward_scaler = state.reward_scaler;
        Ok(t)
    }
}

/// Gradients of every parameter, in store order.
type Grads = Vec<Tensor<f32>>;

/// What a rollout produced.
struct Rollout {
    /// One trajectory per actor.
    trajectories: Vec<Vec<Transition>>,
    /// V(s_T) of every actor's last state reached.
    bootstrap: Vec<f32>,
    /// Episodes that finished.
    finished: Vec<EpisodeReport>,
}

/// One actor's trajectory with its advantages and value targets.
struct ActorData {
    traj: Vec<Transition>,
    adv: Vec<f64>,
    ret: Vec<f64>,
}

/// A fresh shuffle of an actor's step indices from its own stream.
fn shuffled(d: &ActorData, actor: &mut Actor) -> Vec<usize> {
    let mut order: Vec<usize> = (0..d.traj.len()).collect();
    order.shuffle(&mut actor.shuffle_rng);
    order
}

/// The PPO gradient of one actor's minibatch `idx` under `model`'s current weights.
fn actor_gradient(
    model: &ActorCritic<f32>,
    d: &ActorData,
    idx: &[usize],
    cfg: &PpoConfig,
) -> Result<(Grads, LossStats), TrainError> {
    let obs: Vec<&Observation> = idx.iter().map(|&i| &d.traj[i].obs).collect();
    let a_dim = d.traj[0].action.len();
    let actions: Vec<f32> = idx.iter().flat_map(|&i| d.traj[i].action.iter().copied()).collect();
    let mb = Minibatch {
        obs: batch(&obs)?,
        actions: Tensor::from_shape_vec(vec![idx.len(), a_dim], actions)
            .map_err(|e| TrainError::Invalid(e.to_string()))?,
        old_log_probs: idx.iter().map(|&i| d.traj[i].log_prob).collect(),
        advantages: normalize_advantages(&idx.iter().map(|&i| d.adv[i]).collect::<Vec<_>>()),
        returns: idx.iter().map(|&i| d.ret[i] as f32).collect(),
        old_values: idx.iter().map(|&i| d.traj[i].value).collect(),
    };
    let mut tape = Tape::<f32>::new();
    let bound = model.bind(&mut tape);
    let (loss, stats) = ppo_loss(&mut tape, model, &bound, &mb, cfg)?;
    tape.backward(loss).map_err(NnError::from)?;
    Ok((bound.grads(&tape), stats))
}

fn explained_variance(data: &[ActorData]) -> f64 {
    let pairs: Vec<(f64, f64)> =
        data.iter().flat_map(|d| d.ret.iter().zip(&d.traj).map(|(&r, t)| (r, t.value as f64))).collect();
    let n = pairs.len().max(1) as f64;
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let var_r = var(&mut pairs.iter().map(|p| p.0));
    let var_res = var(&mut pairs.iter().map(|p| p.0 - p.1));
    if var_r == 0.0 {
        0.0
    } else {
        1.0 - var_res / var_r
    }
}

/// Running sums of loss statistics.
#[derive(Debug, Clone, Default)]
struct StatsAcc {
    n: usize,
    sum: LossStats,
    gate_n: usize,
    gate: [f64; 2],
    grad_norm: f64,
    steps: usize,
}

impl StatsAcc {
    fn add(&mut self, s: &LossStats) {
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

    fn merge(&mut self, o: &StatsAcc) {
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

    fn mean(&self) -> LossStats {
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
}
