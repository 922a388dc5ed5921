//! Reinforcement learning: PPO (Alg. 1) and the distributed actor-learner (Alg. 2-3).
//!
//! ```text
//! actors: env.step(clip(a)) <- a ~ N(mu, sigma) <- model(obs)  (inference tapes, batched)
//!    -> rollout buffer -> normalisation -> GAE (advantages, value targets)
//!    -> minibatches -> PPO loss on a recording tape -> gradients
//!    -> learner: average actors' gradients (fixed order) -> clip -> Adam -> new weights
//! ```
//!
//! Start at [`update`]: one PPO update, end to end, in the order above.
//!
//! Rewards, values, log-probabilities and advantages come in *value streams*: one (the team's)
//! with the paper's critic, or one per UAV with the per-UAV critic (`model.critic_head =
//! per-uav`), where UAV k's stream holds its own difference reward, its value and the
//! log-probability of its own two action dimensions. Per step they are stored stream by stream
//! (`t G + g`); GAE runs on each stream alone, and the loss treats each (state, stream) as a sample.
//!
//! - [`update`]: one update (rollout, normalisation, GAE, epochs of minibatch steps, statistics);
//!   the sync mode, and Alg. 1 with one actor.
//! - [`diagnose`]: one update's gradients split by loss term and branch; how far each branch moved.
//! - [`modes`]: the paper's barrier and asynchronous modes (local epochs, U gradients per step).
//! - [`trainer`]: the run's config and checks, the [`Trainer`] state, schedules, the report.
//! - [`checkpoint`]: a run's [`TrainState`], taken and checked for bit-identical resume.
//! - [`error`]: why training could not start or continue ([`TrainError`]).
//! - [`config`]: hyper-parameters (Table II defaults) and the distributed mode.
//! - [`rollout`]: actors, their seeded streams, stored transitions, the rollout itself.
//! - [`gae`]: generalised advantage estimation with terminals and truncation.
//! - [`ppo`]: the clipped-surrogate loss of eq. (28).
//! - [`learner`]: gradient sums in a fixed order, loss statistics, explained variance.
//! - [`gaussian`]: seeded sampling and log-density of the diagonal Gaussian policy.
//! - [`normalize`]: optional running observation/reward normalisation.
//! - [`obs`]: env observations to network batches.
//! - [`policy`]: a trained network as an env policy (mean action) for evaluation.

pub mod checkpoint;
pub mod config;
pub mod diagnose;
pub mod error;
pub mod gae;
pub mod gaussian;
pub mod learner;
pub mod modes;
pub mod normalize;
pub mod obs;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod trainer;
pub mod update;

pub use checkpoint::TrainState;
pub use config::{DistMode, PpoConfig, PpoConfigError};
pub use error::TrainError;
pub use policy::{ActionMode, LearnedPolicy};
pub use trainer::{observation_bytes, Timing, TrainConfig, Trainer, UpdateReport, MAX_ROLLOUT_BYTES};
pub use update::Experience;
