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
//! - [`normalize`]: optional running observation/reward normalisation.

pub mod config;
pub mod gae;
pub mod gaussian;
pub mod normalize;

pub use config::{DistMode, PpoConfig, PpoConfigError};
