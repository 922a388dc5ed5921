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
//! With `mode = paper` and `update_threshold` U < N the round is asynchronous, as Alg. 2-3:
//! each actor syncs the learner's current weights when it starts, rolls out its episode alone,
//! runs its local epochs and sends its gradient; the learner steps as soon as it holds U
//! gradients (in arrival order). Actors that start later see newer weights, so results depend on
//! thread timing and are *not* reproducible. A remainder of fewer than U gradients left at the end
//! of a round is applied then, so every round ends with every gradient applied (and a checkpoint
//! loses nothing).
//!
//! Reproducibility (sync, and paper with U = N): every random draw comes from a per-actor
//! stream, all parallel work is per actor or per element, and every sum over actors runs in
//! actor-index order, so the same config and seed give the same bits for any thread count.

use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::{ConfigError, Env, EnvError, ScenarioConfig};
use crate::nn::{clip_grad_norm, ActorCritic, Adam, ModelConfig, NnError};

use super::config::{DistMode, PpoConfig, PpoConfigError};
use super::learner::{
    actor_data, explained_variance, local_epochs, minibatch_gradient, shuffled, ActorData, GradSum, StatsAcc,
};
use super::normalize::RunningMeanStd;
use super::policy::LearnedPolicy;
use super::rollout::{collect, Actor, EpisodeReport, RngState, RolloutError, RolloutTime};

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
    /// A parallel actor panicked while it held the shared learner (a bug, not a bad setting).
    #[error("an actor thread panicked while holding the learner; the run cannot go on")]
    LearnerPoisoned,
}

impl From<RolloutError> for TrainError {
    fn from(e: RolloutError) -> Self {
        match e {
            RolloutError::Nn(e) => TrainError::Nn(e),
            RolloutError::Env(e) => TrainError::Env(e),
        }
    }
}

impl From<crate::autodiff::AutodiffError> for TrainError {
    fn from(e: crate::autodiff::AutodiffError) -> Self {
        TrainError::Nn(e.into())
    }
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
#[serde(deny_unknown_fields)]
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
    /// Per-actor reward scalers, if reward normalisation is on.
    pub reward_scalers: Option<Vec<super::normalize::RewardScaler>>,
    /// Node-feature statistics, if observation normalisation is on.
    pub obs_norm: Option<RunningMeanStd>,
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
    obs_norm: Option<RunningMeanStd>,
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

/// Most bytes the stored rollout of one update may take (16 GiB, so that a run with its network
/// and tapes stays inside a 24 GiB machine).
pub const MAX_ROLLOUT_BYTES: u64 = 16 << 30;

/// The most bytes one stored observation of `s` can take: the image, the node features, and the
/// edges when every UAV is linked to every user and every station (the graph's largest case).
pub fn observation_bytes(s: &ScenarioConfig) -> u64 {
    let (k, n, m) = (s.num_uavs as u64, s.num_users as u64, s.stations.len() as u64);
    let image = 2 * (s.image_cells as u64).pow(2) * 4;
    let nodes = (k + n + m) * (crate::env::observation::node_features(s) as u64 * 4);
    let edges = (k + n + m) + 2 * k * (n + m);
    let per_edge = crate::env::observation::EDGE_FEATURES as u64 * 4 + 2 * std::mem::size_of::<usize>() as u64;
    image + nodes + edges * per_edge
}

impl Trainer {
    /// A fresh run.
    pub fn new(config: TrainConfig) -> Result<Self, TrainError> {
        config.scenario.validate().map_err(|e| e.within("scenario"))?;
        config.ppo.validate()?;
        // Each field on its own before the checks of how model and scenario fit together.
        config.model.validate()?;
        // The network must read what the simulator produces (`nn` knows nothing of `env`).
        let m = &config.model;
        let node_dim = crate::env::observation::node_features(&config.scenario);
        let produced = [
            ("model.node_dim", m.node_dim, node_dim),
            ("model.edge_dim", m.edge_dim, crate::env::observation::EDGE_FEATURES),
            ("model.cnn.in_channels", m.cnn.in_channels, crate::env::observation::IMAGE_CHANNELS),
        ];
        for (field, got, want) in produced {
            if got != want {
                let reason = format!("must be {want}, what the simulator produces (got {got})");
                return Err(TrainError::Nn(NnError::config(field, reason)));
            }
        }
        if config.model.num_uavs != config.scenario.num_uavs {
            return Err(TrainError::Invalid(format!(
                "model.num_uavs is {} but scenario.num_uavs is {}: the network drives the scenario's UAVs",
                config.model.num_uavs, config.scenario.num_uavs
            )));
        }
        if config.model.kind.uses_image() && config.model.cnn.image_size != config.scenario.image_cells {
            return Err(TrainError::Invalid(format!(
                "the model's CNN reads {0}x{0} images but the scenario renders {1}x{1} (image_cells)",
                config.model.cnn.image_size, config.scenario.image_cells
            )));
        }
        let slots = config.scenario.episode_slots;
        // A segment longer than the episode is one episode.
        let rollout_steps = config.ppo.rollout_steps.unwrap_or(slots).min(slots);
        if !slots.is_multiple_of(rollout_steps) {
            return Err(TrainError::Invalid(format!(
                "rollout_steps {rollout_steps} must divide the episode length {slots}, so updates fall on episode boundaries"
            )));
        }
        // Every actor keeps one observation per step of its segment until the update.
        let rollout_bytes = (config.ppo.actors * rollout_steps) as u64 * observation_bytes(&config.scenario);
        if rollout_bytes > MAX_ROLLOUT_BYTES {
            return Err(TrainError::Invalid(format!(
                "the rollout of {} actors x {rollout_steps} steps would hold up to {:.1} GiB of observations, more than \
                 the {} GiB limit: use fewer ppo.actors, a shorter ppo.rollout_steps or a smaller scenario.image_cells",
                config.ppo.actors,
                rollout_bytes as f64 / (1u64 << 30) as f64,
                MAX_ROLLOUT_BYTES >> 30
            )));
        }
        let mut model = ActorCritic::new(config.model, config.seed)?;
        let log_std =
            model.params().id("actor.log_std").ok_or_else(|| TrainError::Invalid("no actor.log_std".into()))?;
        model.params_mut().values_mut()[log_std.index()].fill(config.ppo.init_log_std as f32);
        let adam = Adam::new(model.params(), config.ppo.learning_rate);
        let reward_gamma = config.ppo.normalize_reward.then_some(config.ppo.gamma);
        let actors = (0..config.ppo.actors)
            .map(|i| {
                let env = Env::new(config.scenario.clone())?;
                Ok(Actor::new(i, env, config.seed, config.fixed_scenario_seed, reward_gamma))
            })
            .collect::<Result<Vec<_>, TrainError>>()?;
        let obs_norm = config
            .ppo
            .normalize_obs
            .then(|| RunningMeanStd::new(crate::env::observation::node_features(&config.scenario)));
        Ok(Trainer {
            config,
            model,
            adam,
            actors,
            update: 0,
            env_steps: 0,
            rollout_steps,
            obs_norm,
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

    /// Environment steps done (all actors).
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Updates per episode: `episode_slots / rollout_steps` (a whole number, checked in [`Self::new`]).
    pub fn updates_per_episode(&self) -> u64 {
        (self.config.scenario.episode_slots / self.rollout_steps) as u64
    }

    /// Updates the whole run takes: every actor runs `episodes` episodes.
    pub fn total_updates(&self) -> u64 {
        self.config.episodes as u64 * self.updates_per_episode()
    }

    /// Whether the last update ended on an episode boundary, the only place a checkpoint
    /// ([`Self::state`]) can be taken: every actor's environment is between episodes.
    pub fn on_episode_boundary(&self) -> bool {
        self.update.is_multiple_of(self.updates_per_episode())
    }

    /// Whether the run is finished.
    pub fn is_done(&self) -> bool {
        self.update >= self.total_updates()
    }

    /// Changes the run's length to `episodes` per actor, e.g. to extend a finished run.
    ///
    /// Nothing a run does before its end depends on its length, except two schedules that
    /// interpolate over the whole run: the log-std decay (`ppo.final_log_std`) and learning-rate
    /// annealing (`ppo.anneal_lr`). Without them the run continues exactly as one configured
    /// with `episodes` from the start, bit for bit; with either on, the change is refused, as is
    /// a length shorter than the updates already done.
    pub fn set_episodes(&mut self, episodes: usize) -> Result<(), TrainError> {
        let from = self.config.episodes;
        if episodes == from {
            return Ok(());
        }
        let schedule = match (&self.config.ppo.final_log_std, self.config.ppo.anneal_lr) {
            (Some(_), _) => Some("ppo.final_log_std decays the log-std"),
            (None, true) => Some("ppo.anneal_lr anneals the learning rate"),
            (None, false) => None,
        };
        if let Some(what) = schedule {
            return Err(TrainError::Invalid(format!(
                "cannot change the run's length from {from} to {episodes} episodes: {what} over the whole run, \
                 so the result would not be a run of {episodes} episodes; train a new run instead"
            )));
        }
        if episodes == 0 {
            return Err(TrainError::Invalid("a run takes at least 1 episode".into()));
        }
        if (episodes as u64) * self.updates_per_episode() < self.update {
            return Err(TrainError::Invalid(format!(
                "cannot change the run's length from {from} to {episodes} episodes: {} updates are done already",
                self.update
            )));
        }
        self.config.episodes = episodes;
        Ok(())
    }

    /// The wall-clock split of the last update.
    pub fn last_timing(&self) -> Timing {
        self.last_timing
    }

    /// The trained network as an evaluation policy (with the observation normalisation, if any).
    pub fn policy(&self) -> LearnedPolicy {
        LearnedPolicy::new(self.model.clone()).with_obs_norm(self.obs_norm.clone())
    }

    /// One round: rollout, GAE, PPO update.
    pub fn update(&mut self) -> Result<UpdateReport, TrainError> {
        if self.asynchronous() {
            self.set_log_std()?;
            let lr = self.set_learning_rate();
            let round = self.round_async()?;
            return Ok(self.finish(round, lr));
        }
        let experience = self.collect()?;
        self.learn(experience)
    }

    /// The first half of a round (sync mode, and paper mode with U = N): every actor rolls out
    /// with the current weights, and GAE runs on its trajectory. [`Trainer::learn`] is the
    /// second half; [`Trainer::update`] does both. The asynchronous mode interleaves the two
    /// and has no separate halves.
    pub fn collect(&mut self) -> Result<Experience, TrainError> {
        if self.asynchronous() {
            return Err(TrainError::Invalid("the asynchronous paper mode has no separate collect phase".into()));
        }
        self.set_log_std()?;
        let mut rt = RolloutTime::default();
        let fixed = self.config.fixed_scenario_seed;
        let ro = collect(&self.model, &mut self.actors, self.rollout_steps, self.obs_norm.as_ref(), fixed, &mut rt)?;
        if let Some(stats) = &mut self.obs_norm {
            stats.update(&ro.raw_nodes);
        }
        let (gamma, lambda) = (self.config.ppo.gamma, self.config.ppo.gae_lambda);
        let data: Vec<ActorData> =
            ro.trajectories.into_iter().zip(&ro.bootstrap).map(|(t, &v)| actor_data(t, v, gamma, lambda)).collect();
        Ok(Experience { data, episodes: ro.finished, rollout: rt })
    }

    /// The second half of a round: PPO epochs over `experience` (from [`Trainer::collect`]).
    pub fn learn(&mut self, experience: Experience) -> Result<UpdateReport, TrainError> {
        let lr = self.set_learning_rate();
        let t_update = Instant::now();
        let Experience { data, episodes, rollout } = experience;
        let (stats, epochs_run) = match self.config.ppo.mode {
            DistMode::Sync => self.learn_sync(&data)?,
            DistMode::Paper => self.learn_barrier(&data)?,
        };
        let timing = Timing {
            inference_s: rollout.inference_s,
            env_s: rollout.env_s,
            update_s: t_update.elapsed().as_secs_f64(),
        };
        Ok(self.finish(Round { data, episodes, stats, epochs_run, timing }, lr))
    }

    /// Paper mode with U < N: rollouts and learning interleave (see the module docs).
    fn asynchronous(&self) -> bool {
        let cfg = &self.config.ppo;
        cfg.mode == DistMode::Paper && cfg.update_threshold.is_some_and(|u| u < cfg.actors)
    }

    /// With a log-std schedule (`final_log_std`), sets the log-std this update acts and learns
    /// with: `init + (final - init) u / (U - 1)` at update u of U, so the first update uses
    /// `init_log_std` and the last `final_log_std`.
    fn set_log_std(&mut self) -> Result<(), TrainError> {
        let Some(last) = self.config.ppo.final_log_std else { return Ok(()) };
        let first = self.config.ppo.init_log_std;
        let frac = self.update as f64 / (self.total_updates().max(2) - 1) as f64;
        let value = first + (last - first) * frac.min(1.0);
        let id =
            self.model.params().id("actor.log_std").ok_or_else(|| TrainError::Invalid("no actor.log_std".into()))?;
        self.model.params_mut().values_mut()[id.index()].fill(value as f32);
        Ok(())
    }

    /// Sets (and returns) this update's learning rate, annealed if asked.
    fn set_learning_rate(&mut self) -> f64 {
        let lr = if self.config.ppo.anneal_lr {
            let frac = 1.0 - self.update as f64 / self.total_updates().max(1) as f64;
            self.config.ppo.learning_rate * frac
        } else {
            self.config.ppo.learning_rate
        };
        self.adam.lr = lr;
        lr
    }

    /// Counts the round and turns it into its report.
    fn finish(&mut self, round: Round, lr: f64) -> UpdateReport {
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

    /// Sync mode: every minibatch step averages one minibatch gradient per actor, in actor order.
    fn learn_sync(&mut self, data: &[ActorData]) -> Result<(StatsAcc, usize), TrainError> {
        let cfg = self.config.ppo.clone();
        let mut acc = StatsAcc::default();
        let mut epochs_run = 0;
        for _ in 0..cfg.epochs {
            let orders: Vec<Vec<usize>> =
                self.actors.iter_mut().zip(data).map(|(a, d)| shuffled(d.traj.len(), &mut a.shuffle_rng)).collect();
            let steps = orders.iter().map(|o| o.len().div_ceil(cfg.minibatch_size)).max().unwrap_or(0);
            let mut epoch = StatsAcc::default();
            for j in 0..steps {
                let model = &self.model;
                let results: Vec<Result<Option<_>, NnError>> = data
                    .par_iter()
                    .zip(orders.par_iter())
                    .map(|(d, order)| {
                        let lo = j * cfg.minibatch_size;
                        let idx = order.get(lo..(lo + cfg.minibatch_size).min(order.len()));
                        idx.filter(|i| !i.is_empty()).map(|idx| minibatch_gradient(model, d, idx, &cfg)).transpose()
                    })
                    .collect();
                let mut sum = GradSum::default();
                for r in results {
                    if let Some((g, s)) = r? {
                        epoch.add(&s);
                        sum.add(&g);
                    }
                }
                learner_step(&mut self.model, &mut self.adam, &mut sum, &mut acc, cfg.max_grad_norm)?;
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

    /// Paper mode with U = N: every actor's local epochs, then one averaged learner step.
    fn learn_barrier(&mut self, data: &[ActorData]) -> Result<(StatsAcc, usize), TrainError> {
        let cfg = self.config.ppo.clone();
        let orders: Vec<Vec<Vec<usize>>> = self
            .actors
            .iter_mut()
            .zip(data)
            .map(|(a, d)| (0..cfg.epochs).map(|_| shuffled(d.traj.len(), &mut a.shuffle_rng)).collect())
            .collect();
        let (model, adam) = (&self.model, &self.adam);
        let results: Vec<Result<_, NnError>> =
            data.par_iter().zip(orders.par_iter()).map(|(d, o)| local_epochs(model, adam, d, o, &cfg)).collect();
        let (mut sum, mut acc) = (GradSum::default(), StatsAcc::default());
        for r in results {
            let (g, a) = r?;
            acc.merge(&a);
            sum.add(&g);
        }
        learner_step(&mut self.model, &mut self.adam, &mut sum, &mut acc, cfg.max_grad_norm)?;
        Ok((acc, cfg.epochs))
    }

    /// Paper mode with U < N: actors run on their own, the learner steps every U gradients.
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
                let traj = ro.trajectories.pop().unwrap_or_default();
                let d = actor_data(traj, ro.bootstrap[0], cfg.gamma, cfg.gae_lambda);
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
            reward_scalers: self
                .config
                .ppo
                .normalize_reward
                .then(|| self.actors.iter().filter_map(|a| a.reward_scaler.clone()).collect()),
            obs_norm: self.obs_norm.clone(),
            network,
        })
    }

    /// Continues a run from its state: the result is bit-identical to never having stopped.
    ///
    /// The whole state is checked before it is used, so that a checkpoint that parses but does
    /// not fit is an error here rather than a NaN or a panic later: the config (as for a fresh
    /// run), the update and step counts, one state per actor on that actor's own random streams,
    /// the network and optimizer (names, shapes, finite values; [`crate::nn::checkpoint`]), and
    /// the normalisation statistics the config asks for.
    pub fn resume(state: TrainState) -> Result<Self, TrainError> {
        let mut t = Trainer::new(state.config.clone())?;
        let bad = TrainError::Checkpoint;
        let actors = t.actors.len();
        if state.actors.len() != actors {
            return Err(bad(format!("{} actor states for {actors} actors", state.actors.len())));
        }
        let total = t.total_updates();
        if state.update > total {
            return Err(bad(format!("update {} is past the run's {total} updates", state.update)));
        }
        // Every update steps every actor `rollout_steps` times.
        let steps = state.update * (actors * t.rollout_steps) as u64;
        if state.env_steps != steps {
            return Err(bad(format!("{} env steps after {} updates, expected {steps}", state.env_steps, state.update)));
        }
        for (i, (a, (_, _, streams))) in t.actors.iter().zip(&state.actors).enumerate() {
            // Each stream is the actor's own (key and id from the run seed); only the position moves.
            let own = [RngState::of(&a.episode_rng), RngState::of(&a.action_rng), RngState::of(&a.shuffle_rng)];
            if own.iter().zip(streams).any(|(o, s)| (o.seed, o.stream) != (s.seed, s.stream)) {
                return Err(bad(format!("actors[{i}]: random streams of another seed or actor")));
            }
        }
        let gamma = state.config.ppo.gamma;
        match (&state.reward_scalers, state.config.ppo.normalize_reward) {
            (Some(scalers), true) => {
                if scalers.len() != actors {
                    return Err(bad(format!("{} reward scalers for {actors} actors", scalers.len())));
                }
                for (i, s) in scalers.iter().enumerate() {
                    s.check(gamma, 1).map_err(|e| bad(format!("reward_scalers[{i}]: {e}")))?;
                }
            }
            (None, false) => {}
            (_, on) => return Err(bad(format!("reward_scalers must be given exactly when normalize_reward is {on}"))),
        }
        match (&state.obs_norm, state.config.ppo.normalize_obs) {
            (Some(stats), true) => stats
                .check(crate::env::observation::node_features(&state.config.scenario))
                .map_err(|e| bad(format!("obs_norm: {e}")))?,
            (None, false) => {}
            (_, on) => return Err(bad(format!("obs_norm must be given exactly when normalize_obs is {on}"))),
        }
        crate::nn::checkpoint::from_value(state.network, "network", &mut t.model, Some(&mut t.adam))?;
        for (a, (episodes, seed, [ep, act, sh])) in t.actors.iter_mut().zip(state.actors) {
            a.episodes = episodes;
            a.episode_rng = ep.restore();
            a.action_rng = act.restore();
            a.shuffle_rng = sh.restore();
            // The pending episode's seed was drawn before the checkpoint: replay it, don't redraw.
            a.begin(seed);
        }
        if let Some(scalers) = state.reward_scalers {
            t.actors.iter_mut().zip(scalers).for_each(|(a, s)| a.reward_scaler = Some(s));
        }
        t.update = state.update;
        t.env_steps = state.env_steps;
        t.obs_norm = state.obs_norm;
        Ok(t)
    }
}

/// Experience of one round (every actor's trajectory with advantages), from
/// [`Trainer::collect`] for [`Trainer::learn`].
#[derive(Clone)]
pub struct Experience {
    data: Vec<ActorData>,
    episodes: Vec<EpisodeReport>,
    rollout: RolloutTime,
}

impl Experience {
    /// Transitions held (all actors).
    pub fn len(&self) -> usize {
        self.data.iter().map(|d| d.traj.len()).sum()
    }

    /// Whether no transition is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What one round of rollouts and learning produced.
struct Round {
    data: Vec<ActorData>,
    episodes: Vec<EpisodeReport>,
    stats: StatsAcc,
    epochs_run: usize,
    timing: Timing,
}

/// One learner step (Alg. 3 lines 7-8): the mean of the summed gradients, clipped to a global
/// norm of `max_norm`, applied by Adam; counted in `stats`. Nothing happens if none were summed.
fn learner_step(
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
