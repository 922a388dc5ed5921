//! The environment: [`Env::reset`] draws an episode from a seed, [`Env::step`] advances one slot.
//!
//! One slot (duration dt) is: movement phase (dt_m; eqs. 16-17), charging check (C_k), association
//! (eqs. 5-7) and service of the associated users (dt_s; eqs. 1-4), then the energy update (eqs.
//! 8-13), the KPIs (eqs. 18-21) and the reward. Grounded UAVs (battery 0) do nothing.

use serde::{Deserialize, Serialize};

use super::association::{Associator, Link};
use super::channel::Channel;
use super::config::{ConfigError, DifferenceReward, FairnessReward, ScenarioConfig};
use super::energy::{update_battery, Charger, Propulsion};
use super::kpi::{efficiency, jain_index, max_efficiency, uav_reward_parts, Kpis, RewardParts, UavSlot};
use super::observation::{ObsState, Observation, ObservationBuilder};
use super::scenario::Scenario;
use super::zones;

/// Errors of the environment. None of them leaves the environment in a changed state.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The action does not hold 2 numbers per UAV.
    #[error("action has {got} numbers, expected 2 per UAV = {expected}")]
    ActionLength {
        /// 2 K.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An action entry is NaN or infinite.
    #[error("action[{index}] = {value} is not finite")]
    NonFiniteAction {
        /// The offending position in the action.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// `step` was called after the episode reached T_max; call `reset` first.
    #[error("the episode is over (T_max slots reached); call reset")]
    EpisodeDone,
}

/// Constraint violations of one slot, counted per UAV (the reward's r_p is their sum).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Violations {
    /// UAVs whose battery is below E_min after the slot (eq. 15); grounded UAVs included.
    pub below_min_energy: usize,
    /// UAVs whose move was clipped at the area's border (eq. 17).
    pub boundary: usize,
    /// UAVs grounded (battery 0), counted in every slot they stay grounded.
    pub grounded: usize,
    /// UAVs whose move was stopped short of a no-fly zone (not in the paper, which has none).
    /// Left out of the JSON when 0, so a zone-free trace keeps its bytes.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub zone: usize,
}

/// Serde's test for leaving a zero count out of the JSON (also used by the evaluation records).
pub(crate) fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Violations {
    /// The total count r_p.
    pub fn total(&self) -> usize {
        self.below_min_energy + self.boundary + self.grounded + self.zone
    }
}

/// What happened in one slot, beyond the reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Index of the slot just simulated, 0-based.
    pub slot: usize,
    /// Each UAV's speed during the movement phase, m/s (actual displacement / dt_m).
    pub speeds_mps: Vec<f64>,
    /// Whether each UAV's move was clipped at the border.
    pub boundary_clipped: Vec<bool>,
    /// Whether each UAV's move was stopped short of a no-fly zone; empty when the scenario has
    /// none (and then left out of the JSON).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zone_blocked: Vec<bool>,
    /// The slot's associations, in assignment order.
    pub links: Vec<Link>,
    /// Bits delivered in the slot (sum of R dt_s over links).
    pub slot_bits: f64,
    /// Propulsion energy spent in the slot, J: eq. (11) summed over the UAVs not grounded at the
    /// slot's start (in full, also for a UAV whose battery runs out during the slot).
    pub slot_energy_j: f64,
    /// Constraint violations of the slot.
    pub violations: Violations,
    /// The episode's running KPIs after the slot.
    pub kpis: Kpis,
}

/// The outcome of [`Env::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// The observation after the slot.
    pub obs: Observation,
    /// r(t) = w_E r_E + w_F r_F + w_p r_p.
    pub reward: f64,
    /// The reward's three parts, unweighted.
    pub parts: RewardParts,
    /// Each UAV's own reward, its difference reward `w_E r_E,k + w_F r_F,k + w_p r_p,k` (not in
    /// the paper; see [`uav_reward_parts`]): what the per-UAV critic learns from.
    pub uav_rewards: Vec<f64>,
    /// Each UAV's own reward parts, unweighted.
    pub uav_parts: Vec<RewardParts>,
    /// True when the slot was the episode's last (T_max reached).
    pub done: bool,
    /// Details of the slot.
    pub info: StepInfo,
}

/// The multi-UAV coverage environment.
#[derive(Debug, Clone)]
pub struct Env {
    config: ScenarioConfig,
    channel: Channel,
    propulsion: Propulsion,
    charger: Charger,
    associator: Associator,
    builder: ObservationBuilder,
    eps_max: f64,
    seed: u64,
    scenario: Scenario,
    uavs: Vec<[f64; 2]>,
    energies_j: Vec<f64>,
    charging: Vec<bool>,
    /// Each UAV's last move `(dx, dy) / (V_max dt_m)` (the observation's velocity features).
    velocities: Vec<[f64; 2]>,
    grounded: Vec<bool>,
    throughput_bits: Vec<f64>,
    /// Jain's index after the previous slot (J_{t-1}; 0 before the first), for r_F's increment.
    last_jain: f64,
    slot: usize,
    total_bits: f64,
    total_energy_j: f64,
    links: Vec<Link>,
}

impl Env {
    /// Validates `config` and prepares the episode of seed 0 (call [`Env::reset`] to choose one).
    pub fn new(config: ScenarioConfig) -> Result<Self, EnvError> {
        config.validate()?;
        let channel = Channel::new(&config);
        let propulsion = Propulsion::new(&config);
        let eps_max = max_efficiency(&config, &channel, &propulsion);
        let scenario = Scenario::generate(&config, 0);
        let builder = ObservationBuilder::new(&config, &scenario.users);
        let mut env = Self {
            charger: Charger::new(&config),
            associator: Associator::new(config.uav_altitude_m, config.coverage_radius_m, config.num_subchannels),
            channel,
            propulsion,
            builder,
            eps_max,
            seed: 0,
            scenario,
            uavs: Vec::new(),
            energies_j: Vec::new(),
            charging: Vec::new(),
            velocities: Vec::new(),
            grounded: Vec::new(),
            throughput_bits: Vec::new(),
            last_jain: 0.0,
            slot: 0,
            total_bits: 0.0,
            total_energy_j: 0.0,
            links: Vec::new(),
            config,
        };
        env.reset(0);
        Ok(env)
    }

    /// Starts the episode of `seed`: draws the scenario, puts the UAVs at their start positions with
    /// full batteries, clears all throughput, and returns the first observation.
    pub fn reset(&mut self, seed: u64) -> Observation {
        let k = self.config.num_uavs;
        self.seed = seed;
        self.scenario = Scenario::generate(&self.config, seed);
        self.builder = ObservationBuilder::new(&self.config, &self.scenario.users);
        self.uavs = self.scenario.uav_start.clone();
        self.energies_j = vec![self.config.battery_capacity_j; k];
        self.charging = vec![false; k];
        self.velocities = vec![[0.0; 2]; k];
        self.grounded = vec![false; k];
        self.throughput_bits = vec![0.0; self.config.num_users];
        self.last_jain = 0.0;
        self.slot = 0;
        self.total_bits = 0.0;
        self.total_energy_j = 0.0;
        self.links.clear();
        self.observation()
    }

    /// Checks an action: 2 K finite numbers, returned as f64.
    fn parse_action<A: Copy + Into<f64>>(&self, action: &[A]) -> Result<Vec<f64>, EnvError> {
        let expected = 2 * self.config.num_uavs;
        if action.len() != expected {
            return Err(EnvError::ActionLength { expected, got: action.len() });
        }
        let values: Vec<f64> = action.iter().map(|&a| a.into()).collect();
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        Ok(values)
    }

    /// Eqs. (16)-(17): moves UAV `k` by its action `(ax, ay)`; returns (speed m/s, clipped at the
    /// border?, stopped by a no-fly zone?).
    ///
    /// Each component is clipped to [-1, 1] and scaled by V_max; the velocity is then norm-clipped
    /// to V_max, applied for dt_m, and the position clipped to [0, L]^2. The straight segment to
    /// that point then stops short of the first no-fly zone it would enter ([`zones::blocked_move`]).
    /// The speed returned is the actual displacement over dt_m, which is what the propulsion model
    /// is charged for.
    fn move_uav(&mut self, k: usize, ax: f64, ay: f64) -> (f64, bool, bool) {
        let c = &self.config;
        let (mut vx, mut vy) = (ax.clamp(-1.0, 1.0) * c.max_speed_mps, ay.clamp(-1.0, 1.0) * c.max_speed_mps);
        let norm = vx.hypot(vy);
        if norm > c.max_speed_mps {
            let s = c.max_speed_mps / norm;
            vx *= s;
            vy *= s;
        }
        let q = self.uavs[k];
        let target = [q[0] + vx * c.movement_duration_s, q[1] + vy * c.movement_duration_s];
        let clipped = [target[0].clamp(0.0, c.area_side_m), target[1].clamp(0.0, c.area_side_m)];
        let (next, blocked) = zones::blocked_move(&c.no_fly_zones, q, clipped);
        self.uavs[k] = next;
        let longest = c.max_speed_mps * c.movement_duration_s;
        self.velocities[k] = [(next[0] - q[0]) / longest, (next[1] - q[1]) / longest];
        let speed = ((next[0] - q[0]).hypot(next[1] - q[1]) / c.movement_duration_s).min(c.max_speed_mps);
        (speed, clipped != target, blocked)
    }

    /// For `DifferenceReward::Reassociate`: for each UAV k, the `(user, bits)` the slot's service
    /// phase delivers when the association is solved again with k taken out of `active` (the
    /// same association as the slot's own when k was not active anyway).
    fn deliveries_without_each(&mut self, active: &[bool], dt_s: f64) -> Vec<Vec<(usize, f64)>> {
        let mut links = Vec::new();
        (0..active.len())
            .map(|k| {
                let mut others = active.to_vec();
                others[k] = false;
                self.associator.associate(&self.uavs, &others, &self.scenario.users, &self.channel, &mut links);
                links.iter().map(|l| (l.user, l.rate_bps * dt_s)).collect()
            })
            .collect()
    }

    /// Squared horizontal distance from `q` to the nearest station.
    fn nearest_station_sq(&self, q: [f64; 2]) -> f64 {
        self.config.stations.iter().map(|s| (s[0] - q[0]).powi(2) + (s[1] - q[1]).powi(2)).fold(f64::INFINITY, f64::min)
    }

    /// Advances one slot with `action`: 2 K numbers (x then y velocity per UAV, in [-1, 1] after
    /// clipping), f32 or f64. Implements eqs. (1)-(13) and (16)-(21) in the order of the module
    /// docs. Errors (wrong length, NaN or infinite entries, episode over) leave the environment
    /// untouched.
    pub fn step<A: Copy + Into<f64>>(&mut self, action: &[A]) -> Result<StepResult, EnvError> {
        if self.slot >= self.config.episode_slots {
            return Err(EnvError::EpisodeDone);
        }
        let action = self.parse_action(action)?;
        let k_count = self.config.num_uavs;
        let dt_s = self.config.service_duration_s;

        // Movement phase.
        let mut speeds = vec![0.0; k_count];
        let mut clipped = vec![false; k_count];
        let mut blocked = vec![false; k_count];
        for k in 0..k_count {
            self.velocities[k] = [0.0; 2];
            if !self.grounded[k] {
                (speeds[k], clipped[k], blocked[k]) = self.move_uav(k, action[2 * k], action[2 * k + 1]);
            }
        }

        // Service phase: charging UAVs and grounded UAVs serve nobody.
        let station_sq: Vec<f64> = self.uavs.iter().map(|&q| self.nearest_station_sq(q)).collect();
        for (k, &d_sq) in station_sq.iter().enumerate() {
            self.charging[k] = !self.grounded[k] && self.charger.in_range(d_sq);
        }
        let active: Vec<bool> = (0..k_count).map(|k| !self.grounded[k] && !self.charging[k]).collect();
        let throughput_before = self.throughput_bits.clone();
        self.associator.associate(&self.uavs, &active, &self.scenario.users, &self.channel, &mut self.links);
        let mut slot_bits = 0.0;
        for l in &self.links {
            let bits = l.rate_bps * dt_s;
            self.throughput_bits[l.user] += bits;
            slot_bits += bits;
        }

        // Energy, eqs. (9)-(13).
        let mut slot_energy_j = 0.0;
        let mut uav_energy_j = vec![0.0; k_count];
        for k in 0..k_count {
            if self.grounded[k] {
                continue;
            }
            let used = self.propulsion.slot_energy_j(speeds[k], self.config.movement_duration_s, dt_s);
            uav_energy_j[k] = used;
            let charged = if self.charging[k] { self.charger.received_power_w(station_sq[k]) * dt_s } else { 0.0 };
            self.energies_j[k] = update_battery(self.energies_j[k], used, charged, self.config.battery_capacity_j);
            slot_energy_j += used;
            if self.energies_j[k] <= 0.0 {
                self.grounded[k] = true;
                self.charging[k] = false;
            }
        }
        self.total_bits += slot_bits;
        self.total_energy_j += slot_energy_j;

        let e_min = self.config.min_energy_j();
        let violations = Violations {
            below_min_energy: self.energies_j.iter().filter(|&&e| e < e_min).count(),
            boundary: clipped.iter().filter(|&&c| c).count(),
            grounded: self.grounded.iter().filter(|&&g| g).count(),
            zone: blocked.iter().filter(|&&b| b).count(),
        };
        let jain = jain_index(&self.throughput_bits);
        let (fairness, fairness_scale) = match self.config.fairness_reward {
            FairnessReward::Running => (jain, 1.0),
            FairnessReward::Increment => {
                let t = self.config.episode_slots as f64;
                (t * (jain - self.last_jain), t)
            }
        };
        self.last_jain = jain;
        let parts = RewardParts {
            efficiency: efficiency(slot_bits, slot_energy_j) / self.eps_max,
            fairness,
            penalty: violations.total() as f64,
        };
        let uav_slots: Vec<UavSlot> = (0..k_count)
            .map(|k| UavSlot {
                energy_j: uav_energy_j[k],
                violations: usize::from(self.energies_j[k] < e_min)
                    + usize::from(clipped[k])
                    + usize::from(self.grounded[k])
                    + usize::from(blocked[k]),
            })
            .collect();
        let link_bits: Vec<(usize, usize, f64)> =
            self.links.iter().map(|l| (l.uav, l.user, l.rate_bps * dt_s)).collect();
        let reassociated = match self.config.difference_reward {
            DifferenceReward::KeepLinks => None,
            DifferenceReward::Reassociate => Some(self.deliveries_without_each(&active, dt_s)),
        };
        let uav_parts = uav_reward_parts(
            &link_bits,
            reassociated.as_deref(),
            &throughput_before,
            &self.throughput_bits,
            &uav_slots,
            self.eps_max,
            fairness_scale,
        );
        let info = StepInfo {
            slot: self.slot,
            speeds_mps: speeds,
            boundary_clipped: clipped,
            zone_blocked: if self.config.no_fly_zones.is_empty() { Vec::new() } else { blocked },
            links: self.links.clone(),
            slot_bits,
            slot_energy_j,
            violations,
            kpis: self.kpis(),
        };
        self.slot += 1;
        Ok(StepResult {
            obs: self.observation(),
            reward: parts.total(&self.config),
            parts,
            uav_rewards: uav_parts.iter().map(|p| p.total(&self.config)).collect(),
            uav_parts,
            done: self.slot >= self.config.episode_slots,
            info,
        })
    }

    /// The observation of the current state.
    pub fn observation(&self) -> Observation {
        self.builder.build(&self.obs_state())
    }

    /// The dynamic state observations are built from.
    pub fn obs_state(&self) -> ObsState<'_> {
        ObsState {
            uavs: &self.uavs,
            energies_j: &self.energies_j,
            charging: &self.charging,
            velocities: &self.velocities,
            throughput_bits: &self.throughput_bits,
        }
    }

    /// The episode's running KPIs.
    pub fn kpis(&self) -> Kpis {
        Kpis::compute(&self.config, self.eps_max, self.total_bits, self.total_energy_j, &self.throughput_bits)
    }

    /// The configuration.
    pub fn config(&self) -> &ScenarioConfig {
        &self.config
    }

    /// The current episode's static layout (users, stations, UAV start positions).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Slots simulated so far in this episode.
    pub fn slot(&self) -> usize {
        self.slot
    }

    /// UAV positions (x, y), m.
    pub fn uav_positions(&self) -> &[[f64; 2]] {
        &self.uavs
    }

    /// UAV battery energies, J.
    pub fn energies_j(&self) -> &[f64] {
        &self.energies_j
    }

    /// Whether each UAV charged in the last slot (C_k).
    pub fn charging(&self) -> &[bool] {
        &self.charging
    }

    /// Whether each UAV is grounded (battery exhausted).
    pub fn grounded(&self) -> &[bool] {
        &self.grounded
    }

    /// Users' accumulated throughput Theta_j, bit.
    pub fn throughput_bits(&self) -> &[f64] {
        &self.throughput_bits
    }

    /// The last slot's associations, in assignment order (empty after a reset).
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// The efficiency normalisation eps_max of eq. (19), bit/J.
    pub fn eps_max(&self) -> f64 {
        self.eps_max
    }

    /// The channel model of this scenario.
    pub fn channel(&self) -> &Channel {
        &self.channel
    }

    /// The propulsion model of this scenario.
    pub fn propulsion(&self) -> &Propulsion {
        &self.propulsion
    }
}
