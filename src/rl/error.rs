//! Why training could not start or continue: [`TrainError`], which every fallible step of a run
//! (config checks, rollouts, gradients, checkpoints) returns.

use crate::env::{ConfigError, EnvError};
use crate::nn::NnError;

use super::config::PpoConfigError;
use super::rollout::RolloutError;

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
