//! Reinforcement learning: PPO (Alg. 1) and the distributed actor-learner (Alg. 2-3).
//!
//! ```text
//! actors: env.step(clip(a)) <- a ~ N(mu, sigma) <- model(obs)  (inference tapes, batched)
//!    -> rollout buffer -> GAE (advantages, value targets)
//!    -> minibatches -> PPO loss on a recording tape -> gradients
//!    -> learner: average actors' gradients (fixed order) -> clip -> Adam -> new weights
//! ```
//!
//! - [`config`]: hyper-parameters (Table II defaults) and the distributed mode.
//! - [`gae`]: generalised advantage estimation with terminals and truncation.
//! - [`gaussian`]: seeded sampling and log-density of the diagonal Gaussian policy.
//! - [`learner`]: GAE per actor, minibatch gradients, local epochs, update statistics.
//! - [`normalize`]: optional running observation/reward normalisation.
//! - [`obs`]: env observations to network batches.
//! - [`policy`]: a trained network as an env policy (mean action) for evaluation.
//! - [`ppo`]: the clipped-surrogate loss of eq. (28).
//! - [`rollout`]: actors, their seeded streams, stored transitions.
//! - [`trainer`]: the actor-learner loop in sync and paper modes, checkpoints and resume.

pub mod config;
pub mod gae;
pub mod gaussian;
pub mod learner;
pub mod normalize;
pub mod obs;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod trainer;

pub use config::{DistMode, PpoConfig, PpoConfigError};
pub use policy::{ActionMode, LearnedPolicy};
pub use trainer::{
    observation_bytes, Experience, Timing, TrainConfig, TrainError, TrainState, Trainer, UpdateReport,
    MAX_ROLLOUT_BYTES,
};
