//! Checkpoints of a training run: [`TrainState`] is everything a run needs to continue,
//! [`Trainer::state`] takes it between updates and [`Trainer::resume`] checks it in full and
//! continues from it, bit-identically to a run that never stopped.
//!
//! A state holds the run's config, the update and step counts, every actor's episode count,
//! pending episode seed and random-stream positions, the optional normalisation statistics, and
//! the network with its optimizer (the [`crate::nn::checkpoint`] JSON format).

use serde::{Deserialize, Serialize};

use super::error::TrainError;
use super::normalize::{RewardScaler, RunningMeanStd};
use super::rollout::RngState;
use super::trainer::{TrainConfig, Trainer};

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
    pub reward_scalers: Option<Vec<RewardScaler>>,
    /// Node-feature statistics, if observation normalisation is on.
    pub obs_norm: Option<RunningMeanStd>,
    /// The network and optimizer (the `nn::checkpoint` JSON format).
    pub network: serde_json::Value,
}

impl Trainer {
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
                let streams = state.config.model.value_streams();
                for (i, s) in scalers.iter().enumerate() {
                    s.check(gamma, streams).map_err(|e| bad(format!("reward_scalers[{i}]: {e}")))?;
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
        t.check_outputs()?;
        Ok(t)
    }

    /// Checks that the network's outputs (means, log-std, values) on every actor's current
    /// observation are finite. Weights that are each finite can still be so large that the
    /// forward pass overflows; such a checkpoint is refused here, before a resume touches any
    /// file of the run, rather than as a NaN action mid-update. Reads the state, changes nothing.
    fn check_outputs(&self) -> Result<(), TrainError> {
        let mut tape = crate::autodiff::Tape::inference();
        let bound = self.model.bind(&mut tape);
        for (i, a) in self.actors.iter().enumerate() {
            let mut obs = a.obs.clone();
            if let Some(stats) = &self.obs_norm {
                stats.normalize(&mut obs.graph.node_features, 10.0);
            }
            tape.truncate(bound.len());
            let out = self.model.forward(&mut tape, &bound, &super::obs::batch(&[&obs])?)?;
            for (name, var) in [("action mean", out.mean), ("log-std", out.log_std), ("value", out.value)] {
                if tape.value(var).iter().any(|v| !v.is_finite()) {
                    return Err(TrainError::Checkpoint(format!(
                        "the network's {name} on actor {i}'s observation is not finite: its weights are finite \
                         but so large that the forward pass overflows"
                    )));
                }
            }
        }
        Ok(())
    }
}
