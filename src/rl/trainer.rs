//! A training run: its config ([`TrainConfig`]), the checks that config passes before anything
//! is allocated, and the [`Trainer`] that holds the network, the optimizer and the actors between
//! updates, with the log-std and learning-rate schedules and the report of an update.
//!
//! Where the rest is: one update, end to end, is [`super::update`] (the sync mode, and Alg. 1 with
//! `actors = 1`); the paper's barrier and asynchronous modes are [`super::modes`]; checkpoints
//! and resume are [`super::checkpoint`].
//!
//! Reproducibility (sync, and paper with U = N): every random draw comes from a per-actor
//! stream, all parallel work is per actor or per element, and every sum over actors runs in
//! actor-index order, so the same config and seed give the same bits for any thread count.

use serde::{Deserialize, Serialize};

use crate::env::{Env, ScenarioConfig};
use crate::nn::{ActorCritic, Adam, ModelConfig, NnError};

use super::config::PpoConfig;
use super::error::TrainError;
use super::normalize::RunningMeanStd;
use super::policy::LearnedPolicy;
use super::rollout::{Actor, EpisodeReport};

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
    /// A name for a run that departs from its preset on purpose (an ablation row, such as
    /// `no-index`): reports show it as the method `{model}/{variant}`. Lower-case letters, digits
    /// and `-`; left out of configs when `None`, so older configs and checkpoints keep their bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
}

impl TrainConfig {
    /// The method name reports use: the model's (`mm-degat`), with `/{variant}` for a variant.
    pub fn method_label(&self) -> String {
        match &self.variant {
            Some(v) => format!("{}/{v}", self.model.kind.name()),
            None => self.model.kind.name().to_owned(),
        }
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

/// A training run in progress.
pub struct Trainer {
    /// The run's config.
    pub(super) config: TrainConfig,
    /// The network being trained (the learner's weights).
    pub(super) model: ActorCritic<f32>,
    /// The learner's optimizer.
    pub(super) adam: Adam<f32>,
    /// The actors, in index order.
    pub(super) actors: Vec<Actor>,
    /// Updates done.
    pub(super) update: u64,
    /// Environment steps done (all actors).
    pub(super) env_steps: u64,
    /// Steps every actor collects per update.
    pub(super) rollout_steps: usize,
    /// Node-feature statistics, if observation normalisation is on.
    pub(super) obs_norm: Option<RunningMeanStd>,
    /// The wall-clock split of the last update.
    pub(super) last_timing: Timing,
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
        if let Some(v) = &config.variant {
            let ok = !v.is_empty()
                && v.len() <= 64
                && v.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
            if !ok {
                return Err(TrainError::Invalid(format!(
                    "variant {v:?} must be 1 to 64 lower-case letters, digits and '-'"
                )));
            }
        }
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
                let per_uav = config.model.value_streams() > 1;
                Ok(Actor::new(i, env, config.seed, config.fixed_scenario_seed, reward_gamma, per_uav))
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

    /// With a log-std schedule (`final_log_std`), sets the log-std this update acts and learns
    /// with: `init + (final - init) min(1, u / (a (U - 1)))` at update u (from 0) of U, `a` the
    /// `log_std_decay_fraction`, so the first update uses `init_log_std` and, with `a = 1`, the
    /// last `final_log_std`; with `a < 1` the value is reached at update `a (U - 1)` and held.
    pub(super) fn set_log_std(&mut self) -> Result<(), TrainError> {
        let Some(last) = self.config.ppo.final_log_std else { return Ok(()) };
        let first = self.config.ppo.init_log_std;
        let span = (self.total_updates().max(2) - 1) as f64 * self.config.ppo.log_std_decay_fraction;
        let frac = self.update as f64 / span;
        let value = first + (last - first) * frac.min(1.0);
        let id =
            self.model.params().id("actor.log_std").ok_or_else(|| TrainError::Invalid("no actor.log_std".into()))?;
        self.model.params_mut().values_mut()[id.index()].fill(value as f32);
        Ok(())
    }

    /// Sets (and returns) this update's learning rate, annealed if asked.
    pub(super) fn set_learning_rate(&mut self) -> f64 {
        let lr = if self.config.ppo.anneal_lr {
            let frac = 1.0 - self.update as f64 / self.total_updates().max(1) as f64;
            self.config.ppo.learning_rate * frac
        } else {
            self.config.ppo.learning_rate
        };
        self.adam.lr = lr;
        lr
    }
}
