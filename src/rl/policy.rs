//! A trained network as an [`env::Policy`](crate::env::Policy), so learned policies and the
//! rule-based baselines share one evaluation path.
//!
//! Evaluation acts with the Gaussian's mean (the deterministic policy), clipped to `[-1, 1]`
//! like the training actions; the network runs on an inference tape reused across steps.

use crate::autodiff::Tape;
use crate::env::{Env, Observation, Policy};
use crate::nn::{ActorCritic, Bound, NnError};

use super::normalize::RunningMeanStd;
use super::obs::batch;

/// The mean action of a trained actor-critic.
pub struct LearnedPolicy {
    model: ActorCritic<f32>,
    tape: Tape<f32>,
    bound: Bound,
    last_gate: Option<[f64; 2]>,
    error: Option<NnError>,
    obs_norm: Option<RunningMeanStd>,
}

impl LearnedPolicy {
    /// Wraps a network.
    pub fn new(model: ActorCritic<f32>) -> Self {
        let mut tape = Tape::inference();
        let bound = model.bind(&mut tape);
        LearnedPolicy { model, tape, bound, last_gate: None, error: None, obs_norm: None }
    }

    /// Applies the training run's node-feature normalisation (frozen) to every observation.
    pub fn with_obs_norm(mut self, stats: Option<RunningMeanStd>) -> Self {
        self.obs_norm = stats;
        self
    }

    /// The mean action for one observation, and the fusion gate (MM-DEGAT only).
    pub fn mean_action(&mut self, obs: &Observation) -> Result<Vec<f32>, NnError> {
        self.tape.truncate(self.bound.len());
        let ob = match &self.obs_norm {
            Some(stats) => {
                let mut o = obs.clone();
                stats.normalize(o.graph.node_features.as_flattened_mut(), 10.0);
                batch(&[&o])?
            }
            None => batch(&[obs])?,
        };
        let out = self.model.forward(&mut self.tape, &self.bound, &ob)?;
        self.last_gate = out.gate.map(|g| {
            let v = self.tape.value(g);
            [v[[0, 0]] as f64, v[[0, 1]] as f64]
        });
        Ok(self.tape.value(out.mean).iter().map(|&m| m.clamp(-1.0, 1.0)).collect())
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
    /// The same network and normalisation with a fresh inference tape (a pending error is not
    /// copied).
    fn clone(&self) -> Self {
        LearnedPolicy::new(self.model.clone()).with_obs_norm(self.obs_norm.clone())
    }
}

impl Policy for LearnedPolicy {
    fn name(&self) -> &str {
        self.model.config().kind.name()
    }

    fn reset(&mut self, _env: &Env) {}

    /// The mean action. If the network cannot read the observation (a model built for another
    /// scenario shape), the UAVs hover and the error is kept for [`LearnedPolicy::take_error`].
    fn act(&mut self, env: &Env, obs: &Observation) -> Vec<f64> {
        match self.mean_action(obs) {
            Ok(a) => a.into_iter().map(f64::from).collect(),
            Err(e) => {
                self.error.get_or_insert(e);
                vec![0.0; 2 * env.config().num_uavs]
            }
        }
    }
}
