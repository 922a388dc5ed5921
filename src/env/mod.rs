//! The multi-UAV coverage simulator of Section III of the paper, with the observations of Section
//! IV-A and the Greedy baseline.
//!
//! Data flow of one slot ([`Env::step`]):
//!
//! ```text
//! action (2K) --movement, eqs. 16-17--> positions --charging check--> C_k
//!   --association, eqs. 5-7 (channel, eqs. 1-4)--> links, rates --> throughput Theta_j
//!   --energy, eqs. 8-13--> batteries, grounding --> KPIs, eqs. 18-21 --> reward (r_E, r_F, r_p)
//!   --> observation (image + graph)
//! ```
//!
//! **Action space**: 2K numbers, UAV k's x and y velocity at indices `2k` and `2k + 1`. Each is
//! clipped to [-1, 1] and scaled by V_max (`max_speed_mps`); the velocity is norm-clipped to V_max,
//! flown for `movement_duration_s`, and the position clipped to the area (eqs. 16-17, [`Env::step`])
//! and stopped short of the first no-fly zone its straight path would enter ([`zones`]).
//! **Observation space**: the 2-channel image and the graph of [`observation`] (every channel,
//! node feature and edge in order).
//!
//! Modules, one per concept: [`config`] (every constant), [`scenario`] (seeded layout),
//! [`channel`], [`association`], [`energy`] (propulsion and charging), [`kpi`] (efficiency, Jain,
//! reward), [`observation`] (image and graph), [`sim`] (the [`Env`]), [`policy`] (Greedy, random, Patrol, replay)
//! [`trace`] (episode records) and [`zones`] (no-fly zones, not in the paper). Physics is f64 throughout; observations are f32. Everything
//! random is drawn from ChaCha8 streams derived from the episode seed, so the same seed and actions
//! give the same bits.

pub mod association;
pub mod channel;
pub mod config;
pub mod energy;
pub mod kpi;
pub mod observation;
pub mod policy;
pub mod scenario;
pub mod sim;
pub mod trace;
pub mod zones;

#[cfg(test)]
mod tests;

pub use config::{ConfigError, DifferenceReward, FairnessReward, Preset, ScenarioConfig};
pub use observation::{Graph, Image, Observation};
pub use policy::{Greedy, Patrol, Policy, RandomPolicy, Replay};
pub use sim::{Env, EnvError, StepInfo, StepResult};
pub use zones::Zone;
