//! Key performance indicators and the reward: efficiency (eqs. 18-19), Jain's fairness index
//! (eqs. 20-21), the composite score (eq. 14) and the per-slot reward of Section III-E.

use serde::{Deserialize, Serialize};

use super::channel::Channel;
use super::config::ScenarioConfig;
use super::energy::Propulsion;

/// Eq. (18): communication efficiency, delivered bits over propulsion energy (bit/J); 0 when no
/// energy has been spent.
pub fn efficiency(bits: f64, energy_j: f64) -> f64 {
    if energy_j > 0.0 {
        bits / energy_j
    } else {
        0.0
    }
}

/// Eq. (20): Jain's fairness index (sum Theta)^2 / (N sum Theta^2) over all users' accumulated
/// throughput; defined as 0 when nobody has been served (docs/PARAMETERS.md).
pub fn jain_index(throughput: &[f64]) -> f64 {
    let (sum, sum_sq) = throughput.iter().fold((0.0, 0.0), |(s, q), &t| (s + t, q + t * t));
    if sum_sq > 0.0 {
        sum * sum / (throughput.len() as f64 * sum_sq)
    } else {
        0.0
    }
}

/// The normalisation E_max of eq. (19), bit/J, derived from the config (docs/PARAMETERS.md): one UAV
/// hovering and using all N_s subchannels at the rate directly below it,
/// eps_max = N_s R(0) dt_s / (P(0) dt).
pub fn max_efficiency(config: &ScenarioConfig, channel: &Channel, propulsion: &Propulsion) -> f64 {
    config.num_subchannels as f64 * channel.rate_at(0.0) * config.service_duration_s
        / (propulsion.hover_power_w() * config.slot_duration_s)
}

/// The running KPIs of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kpis {
    /// Eq. (18): total bits / total propulsion energy so far, bit/J.
    pub efficiency_bit_per_j: f64,
    /// Eq. (19): efficiency / eps_max.
    pub efficiency_norm: f64,
    /// Eqs. (20)-(21): Jain's index of the accumulated throughput.
    pub fairness: f64,
    /// Eq. (14) objective: w_F F + w_E E_norm (the paper's "Comp" with w = 0.5).
    pub composite: f64,
}

impl Kpis {
    /// Computes the KPIs from the episode's totals and the users' accumulated throughput.
    pub fn compute(
        config: &ScenarioConfig,
        eps_max: f64,
        total_bits: f64,
        total_energy_j: f64,
        throughput: &[f64],
    ) -> Self {
        let eff = efficiency(total_bits, total_energy_j);
        let efficiency_norm = eff / eps_max;
        let fairness = jain_index(throughput);
        Self {
            efficiency_bit_per_j: eff,
            efficiency_norm,
            fairness,
            composite: config.weight_fairness * fairness + config.weight_efficiency * efficiency_norm,
        }
    }
}

/// The three parts of a slot's reward r(t) = w_E r_E + w_F r_F + w_p r_p (Section III-E, docs/PARAMETERS.md).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RewardParts {
    /// r_E: the slot's bits over the slot's propulsion energy, over eps_max (0 if no energy spent).
    pub efficiency: f64,
    /// r_F: with [`FairnessReward::Increment`](super::config::FairnessReward) (default)
    /// `T_max (J_t - J_{t-1})`, with `Running` Jain's index J_t of the accumulated throughput
    /// after the slot.
    pub fairness: f64,
    /// r_p: the number of constraint violations in the slot (a count, >= 0; weighted by w_p < 0).
    pub penalty: f64,
}

impl RewardParts {
    /// The weighted sum w_E r_E + w_F r_F + w_p r_p.
    pub fn total(&self, config: &ScenarioConfig) -> f64 {
        config.weight_efficiency * self.efficiency
            + config.weight_fairness * self.fairness
            + config.penalty_weight * self.penalty
    }
}

/// What one UAV did in a slot, for its own reward ([`uav_reward_parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UavSlot {
    /// Propulsion energy it spent in the slot, J (0 when it was grounded at the slot's start).
    pub energy_j: f64,
    /// Its own constraint violations in the slot (below E_min, clipped at the border, grounded).
    pub violations: usize,
}

/// Each UAV's own reward parts for one slot: the *difference reward* of the team's slot reward,
/// `D_k = r(all UAVs) - r(the same slot without UAV k's contribution)` (Wolpert and Tumer's
/// difference rewards; the counterfactual COMA estimates with a critic). Not in the paper: it
/// gives each UAV a reward that its own action moves, for the per-UAV critic
/// (`model.critic_head = per-uav`).
///
/// "Without UAV k" removes k's propulsion energy from the slot and delivers what the slot would
/// have delivered without k. With `reassociated = None` (`DifferenceReward::KeepLinks`) that is the
/// other UAVs' links as they were: the association is not re-solved, so a user k served is not
/// re-assigned to another UAV. With `Some(w)` (`DifferenceReward::Reassociate`), `w[k]` lists the
/// `(user, bits)` of the association solved again without k, where k's users may go to the others:
/// ```text
/// r_F,k = s (J(Theta) - J(Theta_-k))     s = T_max for the increment, 1 for the running index
/// r_E,k = eff(b, e) / eps_max - eff(b_-k, e - e_k) / eps_max
/// r_p,k = UAV k's own violations
/// ```
/// with `Theta` the users' accumulated throughput after the slot, `Theta_-k` and `b_-k` the
/// throughput and the slot's bits without k, `b`, `e` the slot's bits and energy and `e_k` k's
/// energy. A UAV that served nobody and spent nothing (grounded) gets only its penalty; with one
/// UAV and the increment, `D_0` is the team's reward exactly (both facts are tested, as is a UAV
/// that only duplicates another's service earning no throughput credit when re-associated).
///
/// `links` are the slot's associations as `(uav, user, bits)`; `before` and `after` are `Theta`
/// before and after the slot; `uavs` holds one [`UavSlot`] per UAV; `fairness_scale` is `s`.
/// `Theta_-k` is built as `before` plus the deliveries without k, so that with one UAV it is
/// `before` bit for bit.
pub fn uav_reward_parts(
    links: &[(usize, usize, f64)],
    reassociated: Option<&[Vec<(usize, f64)>]>,
    before: &[f64],
    after: &[f64],
    uavs: &[UavSlot],
    eps_max: f64,
    fairness_scale: f64,
) -> Vec<RewardParts> {
    let slot_bits: f64 = links.iter().map(|l| l.2).sum();
    let slot_energy: f64 = uavs.iter().map(|u| u.energy_j).sum();
    let jain = jain_index(after);
    let r_e = efficiency(slot_bits, slot_energy) / eps_max;
    let mut without = before.to_vec();
    uavs.iter()
        .enumerate()
        .map(|(k, u)| {
            without.copy_from_slice(before);
            let mut others_bits = 0.0;
            let mut deliver = |user: usize, bits: f64| {
                without[user] += bits;
                others_bits += bits;
            };
            match reassociated {
                None => links.iter().filter(|l| l.0 != k).for_each(|&(_, user, bits)| deliver(user, bits)),
                Some(w) => w[k].iter().for_each(|&(user, bits)| deliver(user, bits)),
            }
            let fairness = fairness_scale * (jain - jain_index(&without));
            let others_energy: f64 = uavs.iter().enumerate().filter(|&(i, _)| i != k).map(|(_, v)| v.energy_j).sum();
            let r_e_without = efficiency(others_bits, others_energy) / eps_max;
            RewardParts { efficiency: r_e - r_e_without, fairness, penalty: u.violations as f64 }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn eps_max_is_about_467_kbit_per_j() {
        let c = ScenarioConfig::default();
        let e = max_efficiency(&c, &Channel::new(&c), &Propulsion::new(&c));
        assert!((e / 1e3 - 467.0).abs() < 1.0, "eps_max = {e}");
    }

    #[test]
    fn jain_special_cases() {
        assert_eq!(jain_index(&[0.0; 5]), 0.0);
        assert!((jain_index(&[3.0, 0.0, 0.0, 0.0]) - 0.25).abs() < 1e-12);
        assert!((jain_index(&[1.0, 1.0, 0.0, 0.0]) - 0.5).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn jain_in_bounds_when_anyone_served(
            mut t in prop::collection::vec(0.0f64..1e9, 1..200), pick in any::<prop::sample::Index>()
        ) {
            let i = pick.index(t.len());
            t[i] += 1.0;
            let f = jain_index(&t);
            let n = t.len() as f64;
            prop_assert!(f >= 1.0 / n - 1e-12 && f <= 1.0 + 1e-12);
        }

        #[test]
        fn jain_is_one_for_equal_throughputs(v in 1e-3f64..1e9, n in 1usize..200) {
            prop_assert!((jain_index(&vec![v; n]) - 1.0).abs() < 1e-12);
        }

        #[test]
        fn efficiency_is_non_negative(bits in 0.0f64..1e12, energy in 0.0f64..1e9) {
            prop_assert!(efficiency(bits, energy) >= 0.0);
        }
    }
}
