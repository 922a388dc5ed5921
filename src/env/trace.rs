//! Episode traces for debugging, teaching and plotting: a [`TraceHeader`] with the scenario, then
//! one [`SlotRecord`] per slot. The CLI writes them as JSON lines (`mmdegat trace`).

use serde::{Deserialize, Serialize};

use super::association::Link;
use super::config::ScenarioConfig;
use super::kpi::{Kpis, RewardParts};
use super::policy::Policy;
use super::sim::{Env, EnvError, StepResult, Violations};

/// The first line of a trace: everything static about the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceHeader {
    /// The policy's name.
    pub policy: String,
    /// The episode seed.
    pub seed: u64,
    /// The full configuration.
    pub config: ScenarioConfig,
    /// User positions (x, y), m.
    pub users: Vec<[f64; 2]>,
    /// Station positions (x, y), m.
    pub stations: Vec<[f64; 2]>,
    /// UAV start positions (x, y), m.
    pub uav_start: Vec<[f64; 2]>,
    /// The efficiency normalisation eps_max of eq. (19), bit/J.
    pub eps_max_bit_per_j: f64,
}

/// One slot of a trace: the state after the slot and what happened in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotRecord {
    /// Slot index, 0-based.
    pub slot: usize,
    /// UAV positions after the movement phase, m.
    pub uav_positions: Vec<[f64; 2]>,
    /// UAV speeds during the movement phase, m/s.
    pub speeds_mps: Vec<f64>,
    /// UAV batteries after the slot, J.
    pub energies_j: Vec<f64>,
    /// Whether each UAV charged in the slot.
    pub charging: Vec<bool>,
    /// Whether each UAV is grounded.
    pub grounded: Vec<bool>,
    /// Every association of the slot (UAV, subchannel, user, SNR, rate).
    pub links: Vec<Link>,
    /// Accumulated throughput per user after the slot, bit.
    pub throughput_bits: Vec<f64>,
    /// Bits delivered in the slot.
    pub slot_bits: f64,
    /// Propulsion energy spent in the slot, J.
    pub slot_energy_j: f64,
    /// The slot's reward.
    pub reward: f64,
    /// The reward's parts.
    pub reward_parts: RewardParts,
    /// Each UAV's own (difference) reward parts, unweighted (see `env::kpi::uav_reward_parts`;
    /// absent from traces written before they existed).
    #[serde(default)]
    pub uav_reward_parts: Vec<RewardParts>,
    /// The slot's constraint violations.
    pub violations: Violations,
    /// The running KPIs after the slot.
    pub kpis: Kpis,
}

impl TraceHeader {
    /// The header of the episode `env` is currently in, driven by `policy`.
    pub fn of(env: &Env, policy: &str) -> Self {
        Self {
            policy: policy.to_owned(),
            seed: env.seed(),
            config: env.config().clone(),
            users: env.scenario().users.clone(),
            stations: env.scenario().stations.clone(),
            uav_start: env.scenario().uav_start.clone(),
            eps_max_bit_per_j: env.eps_max(),
        }
    }
}

impl SlotRecord {
    /// The record of the slot that produced `result`, with the state of `env` after it.
    pub fn of(env: &Env, result: &StepResult) -> Self {
        let info = &result.info;
        Self {
            slot: info.slot,
            uav_positions: env.uav_positions().to_vec(),
            speeds_mps: info.speeds_mps.clone(),
            energies_j: env.energies_j().to_vec(),
            charging: env.charging().to_vec(),
            grounded: env.grounded().to_vec(),
            links: info.links.clone(),
            throughput_bits: env.throughput_bits().to_vec(),
            slot_bits: info.slot_bits,
            slot_energy_j: info.slot_energy_j,
            reward: result.reward,
            reward_parts: result.parts,
            uav_reward_parts: result.uav_parts.clone(),
            violations: info.violations,
            kpis: info.kpis,
        }
    }
}

/// A whole recorded episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// The static part.
    pub header: TraceHeader,
    /// One record per simulated slot.
    pub slots: Vec<SlotRecord>,
}

/// Runs `policy` on a fresh episode of `seed` for `steps` slots (at most T_max) and records it.
pub fn record_episode(
    config: ScenarioConfig,
    policy: &mut dyn Policy,
    seed: u64,
    steps: usize,
) -> Result<Trace, EnvError> {
    let mut env = Env::new(config)?;
    let mut obs = env.reset(seed);
    policy.reset(&env);
    let header = TraceHeader::of(&env, policy.name());
    let steps = steps.min(env.config().episode_slots);
    let mut slots = Vec::with_capacity(steps);
    for _ in 0..steps {
        let action = policy.act(&env, &obs);
        let result = env.step(&action)?;
        slots.push(SlotRecord::of(&env, &result));
        obs = result.obs;
    }
    Ok(Trace { header, slots })
}
