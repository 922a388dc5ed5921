//! A trained network as an [`env::Policy`](crate::env::Policy), so learned policies and the
//! rule-based baselines share one evaluation path.
//!
//! Evaluation acts either with the Gaussian's mean (the deterministic policy, [`ActionMode::Mean`])
//! or with a sample of it as in training ([`ActionMode::Sampled`], drawn from a ChaCha8 stream
//! keyed by the episode seed, so an evaluation is reproducible), clipped to `[-1, 1]` like the
//! training actions. The network runs on an inference tape reused across steps.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::autodiff::Tape;
use crate::env::{Env, Observation, Policy};
use crate::nn::{ActorCritic, Bound, NnError};

use super::gaussian;
use super::normalize::RunningMeanStd;
use super::obs::batch;

/// The stream id of evaluation sampling (apart from the random policy's stream 0 of the same seed).
const SAMPLING_STREAM: u64 = 7;

/// How a learned policy picks its action from the Gaussian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionMode {
    /// The mean (deterministic).
    Mean,
    /// A sample, as the training episodes act.
    Sampled,
}

impl ActionMode {
    /// The name used in reports (`mean`, `sampled`).
    pub fn name(self) -> &'static str {
        match self {
            ActionMode::Mean => "mean",
            ActionMode::Sampled => "sampled",
        }
    }
}

/// A trained actor-critic acting with its mean or sampled action.
pub struct LearnedPolicy {
    model: ActorCritic<f32>,
    tape: Tape<f32>,
    bound: Bound,
    last_gate: Option<[f64; 2]>,
    error: Option<NnError>,
    obs_norm: Option<RunningMeanStd>,
    mode: ActionMode,
    rng: ChaCha8Rng,
}

impl LearnedPolicy {
    /// Wraps a network.
    pub fn new(model: ActorCritic<f32>) -> Self {
        let mut tape = Tape::inference();
        let bound = model.bind(&mut tape);
        let rng = ChaCha8Rng::seed_from_u64(0);
        LearnedPolicy { model, tape, bound, last_gate: None, error: None, obs_norm: None, mode: ActionMode::Mean, rng }
    }

    /// Acts with `mode` (the mean by default).
    pub fn with_mode(mut self, mode: ActionMode) -> Self {
        self.mode = mode;
        self
    }

    /// How this policy picks its actions.
    pub fn mode(&self) -> ActionMode {
        self.mode
    }

    /// Applies the training run's node-feature normalisation (frozen) to every observation.
    pub fn with_obs_norm(mut self, stats: Option<RunningMeanStd>) -> Self {
        self.obs_norm = stats;
        self
    }

    /// The action for one observation in this policy's mode, clipped to `[-1, 1]`; records the
    /// fusion gate (MM-DEGAT only).
    pub fn action(&mut self, obs: &Observation) -> Result<Vec<f32>, NnError> {
        self.tape.truncate(self.bound.len());
        let ob = match &self.obs_norm {
            Some(stats) => {
                let mut o = obs.clone();
                stats.normalize(&mut o.graph.node_features, 10.0);
                batch(&[&o])?
            }
            None => batch(&[obs])?,
        };
        let out = self.model.forward(&mut self.tape, &self.bound, &ob)?;
        self.last_gate = out.gate.map(|g| {
            let v = self.tape.value(g);
            [v[[0, 0]] as f64, v[[0, 1]] as f64]
        });
        let mean: Vec<f32> = self.tape.value(out.mean).iter().copied().collect();
        let action = match self.mode {
            ActionMode::Mean => mean,
            ActionMode::Sampled => {
                let log_std: Vec<f32> = self.tape.value(out.log_std).iter().copied().collect();
                gaussian::sample(&mean, &log_std, &mut self.rng)
            }
        };
        Ok(action.into_iter().map(|a| a.clamp(-1.0, 1.0)).collect())
    }

    /// The first error [`Policy::act`] met (it cannot return one), taken out.
    pub fn take_error(&mut self) -> Option<NnError> {
        self.error.take()
    }

    /// The fusion gate of the last action (graph weight, image weight), MM-DEGAT only.
    pub fn last_gate(&self) -> Option<[f64; 2]> {
        self.last_gate
    }
}

impl Clone for LearnedPolicy {
    /// The same network, normalisation and mode with a fresh inference tape (a pending error is
    /// not copied; the sampling stream restarts at the next episode's reset anyway).
    fn clone(&self) -> Self {
        LearnedPolicy::new(self.model.clone()).with_obs_norm(self.obs_norm.clone()).with_mode(self.mode)
    }
}

impl Policy for LearnedPolicy {
    fn name(&self) -> &str {
        self.model.config().kind.name()
    }

    /// Restarts the sampling stream from the episode's seed, so every episode's draws are fixed
    /// by its layout alone.
    fn reset(&mut self, env: &Env) {
        self.rng = ChaCha8Rng::seed_from_u64(env.seed());
        self.rng.set_stream(SAMPLING_STREAM);
    }

    /// The action. If the network cannot read the observation (a model built for another
    /// scenario shape), the UAVs hover and the error is kept for [`LearnedPolicy::take_error`].
    fn act(&mut self, env: &Env, obs: &Observation) -> Vec<f64> {
        match self.action(obs) {
            Ok(a) => a.into_iter().map(f64::from).collect(),
            Err(e) => {
                self.error.get_or_insert(e);
                vec![0.0; 2 * env.config().num_uavs]
            }
        }
    }
}
