//! Policies that drive the environment: the rule-based [`Greedy`] baseline of the paper (Section V)
//! and a seeded [`RandomPolicy`]. Learned policies implement the same [`Policy`] trait, so one
//! evaluation path serves all of them.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::observation::Observation;
use super::sim::Env;

/// Anything that maps the environment's state to an action of 2 K numbers in [-1, 1].
pub trait Policy {
    /// A short name, e.g. `greedy`.
    fn name(&self) -> &str;

    /// Called after every [`Env::reset`], before the first [`Policy::act`] of the episode.
    fn reset(&mut self, env: &Env);

    /// The action for the current slot. `env` gives read-only access to the state (rule-based
    /// policies use it); `obs` is what a learned policy sees.
    fn act(&mut self, env: &Env, obs: &Observation) -> Vec<f64>;
}

/// Uniform random actions in [-1, 1]^(2K), from its own seeded ChaCha8 stream.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    /// A random policy whose draws are fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed) }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }

    fn reset(&mut self, _env: &Env) {}

    fn act(&mut self, env: &Env, _obs: &Observation) -> Vec<f64> {
        (0..2 * env.config().num_uavs).map(|_| self.rng.random_range(-1.0..=1.0)).collect()
    }
}

/// Battery fraction below which [`Greedy`] heads for a station (the paper's 30 %).
pub const GREEDY_RETURN_FRACTION: f64 = 0.3;
/// Battery fraction up to which [`Greedy`] keeps charging before it leaves (90 %).
pub const GREEDY_RESUME_FRACTION: f64 = 0.9;

/// The paper's Greedy baseline: "UAVs move towards the center of the largest nearby user cluster
/// and fly to the nearest charging station below a 30% battery threshold".
///
/// Precisely, per UAV and slot:
/// - Grounded UAVs get a zero action.
/// - **Charging mode** is entered when the battery falls below 30 % of E_max and left once it has
///   reached 90 %. In it the UAV flies straight to the nearest station (horizontal distance; ties to
///   the lowest index) and hovers exactly above it, where eq. (12) delivers the most power.
/// - Otherwise (**serving mode**), *nearby* users are those within horizontal distance R_cov of
///   the UAV (about the users it can reach from where it is). The *cluster* of a nearby user u is the set of nearby users within the coverage
///   footprint r = sqrt(R_cov^2 - h^2) of u, i.e. the users a UAV hovering above u could reach. The
///   largest cluster (unweighted count; ties to the lowest user index u) is chosen and the UAV flies
///   toward its centroid. With no nearby user it hovers. Repeated every slot, this climbs to a
///   local peak of user density (like mean shift); UAVs that start apart may meet at the same peak,
///   and a peak within R_cg of a station makes the UAV charge (and so not serve) while it hovers
///   there: that is the environment's rule, not the policy's choice.
/// - "Fly toward p" is the velocity (p - q) / dt_m, norm-clipped to V_max, divided by V_max: full
///   speed when far, arriving exactly when p is within one move.
#[derive(Debug, Clone, Default)]
pub struct Greedy {
    charging_mode: Vec<bool>,
}

impl Greedy {
    /// A Greedy policy; its per-UAV modes are set up by [`Policy::reset`].
    pub fn new() -> Self {
        Self::default()
    }

    /// The centroid of the largest nearby user cluster of a UAV at `q`, if any user is nearby.
    pub fn cluster_target(env: &Env, q: [f64; 2]) -> Option<[f64; 2]> {
        let c = env.config();
        let nearby_sq = c.coverage_radius_m.powi(2);
        let footprint_sq = c.coverage_radius_m.powi(2) - c.uav_altitude_m.powi(2);
        let dist_sq = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
        let nearby: Vec<[f64; 2]> =
            env.scenario().users.iter().copied().filter(|&p| dist_sq(p, q) <= nearby_sq).collect();
        let mut best: Option<(usize, [f64; 2])> = None;
        for &u in &nearby {
            let (mut count, mut sx, mut sy) = (0usize, 0.0, 0.0);
            for &p in &nearby {
                if dist_sq(p, u) <= footprint_sq {
                    count += 1;
                    sx += p[0];
                    sy += p[1];
                }
            }
            if best.is_none_or(|(n, _)| count > n) {
                best = Some((count, [sx / count as f64, sy / count as f64]));
            }
        }
        best.map(|(_, centre)| centre)
    }

    /// The nearest station to `q` (ties to the lowest index).
    fn nearest_station(env: &Env, q: [f64; 2]) -> Option<[f64; 2]> {
        let mut best: Option<(f64, [f64; 2])> = None;
        for &s in &env.config().stations {
            let d = (s[0] - q[0]).powi(2) + (s[1] - q[1]).powi(2);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, s));
            }
        }
        best.map(|(_, s)| s)
    }
}

/// The action that flies from `q` toward `target`, arriving exactly when within one move.
fn toward(env: &Env, q: [f64; 2], target: [f64; 2]) -> [f64; 2] {
    let c = env.config();
    let (mut vx, mut vy) = ((target[0] - q[0]) / c.movement_duration_s, (target[1] - q[1]) / c.movement_duration_s);
    let norm = vx.hypot(vy);
    if norm > c.max_speed_mps {
        vx *= c.max_speed_mps / norm;
        vy *= c.max_speed_mps / norm;
    }
    [vx / c.max_speed_mps, vy / c.max_speed_mps]
}

impl Policy for Greedy {
    fn name(&self) -> &str {
        "greedy"
    }

    fn reset(&mut self, env: &Env) {
        self.charging_mode = vec![false; env.config().num_uavs];
    }

    fn act(&mut self, env: &Env, _obs: &Observation) -> Vec<f64> {
        let k_count = env.config().num_uavs;
        self.charging_mode.resize(k_count, false);
        let capacity = env.config().battery_capacity_j;
        let mut action = Vec::with_capacity(2 * k_count);
        for k in 0..k_count {
            let q = env.uav_positions()[k];
            let level = env.energies_j()[k] / capacity;
            if self.charging_mode[k] && level >= GREEDY_RESUME_FRACTION {
                self.charging_mode[k] = false;
            } else if !self.charging_mode[k] && level < GREEDY_RETURN_FRACTION {
                self.charging_mode[k] = true;
            }
            let target = if env.grounded()[k] {
                None
            } else if self.charging_mode[k] {
                Self::nearest_station(env, q)
            } else {
                Self::cluster_target(env, q)
            };
            action.extend(target.map_or([0.0, 0.0], |t| toward(env, q, t)));
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::ScenarioConfig;

    fn run_greedy(config: ScenarioConfig, seed: u64, slots: usize) -> (Env, Vec<f64>) {
        let mut env = Env::new(config).unwrap();
        let mut obs = env.reset(seed);
        let mut greedy = Greedy::new();
        greedy.reset(&env);
        let mut min_level = vec![1.0f64; env.config().num_uavs];
        for _ in 0..slots {
            let a = greedy.act(&env, &obs);
            obs = env.step(&a).unwrap().obs;
            for (m, e) in min_level.iter_mut().zip(env.energies_j()) {
                *m = m.min(e / env.config().battery_capacity_j);
            }
        }
        (env, min_level)
    }

    #[test]
    fn greedy_recharges_and_never_grounds() {
        // 500 slots drain a full battery about four times over: Greedy must go charging.
        let (env, min_level) = run_greedy(ScenarioConfig::default(), 3, 500);
        assert!(env.grounded().iter().all(|&g| !g));
        for m in min_level {
            assert!(m < GREEDY_RETURN_FRACTION && m > 0.2, "lowest battery fraction {m}");
        }
        assert!(env.kpis().fairness > 0.0 && env.kpis().efficiency_norm > 0.0);
    }

    #[test]
    fn greedy_heads_for_the_largest_cluster() {
        let mut env = Env::new(ScenarioConfig::default()).unwrap();
        env.reset(5);
        let q = [500.0, 500.0];
        let t = Greedy::cluster_target(&env, q).unwrap();
        let footprint_sq = 350f64.powi(2) - 100f64.powi(2);
        let covered = |c: [f64; 2]| {
            env.scenario()
                .users
                .iter()
                .filter(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) <= footprint_sq)
                .count()
        };
        // The target sits in a dense place: its footprint covers at least the average user density.
        let average = 100.0 * std::f64::consts::PI * footprint_sq / 1e6;
        assert!(covered(t) as f64 > average, "{} users around target", covered(t));
    }

    #[test]
    fn random_policy_is_seeded_and_bounded() {
        let env = Env::new(ScenarioConfig::default()).unwrap();
        let obs = env.observation();
        let (mut a, mut b) = (RandomPolicy::new(9), RandomPolicy::new(9));
        let (x, y) = (a.act(&env, &obs), b.act(&env, &obs));
        assert_eq!(x, y);
        assert_eq!(x.len(), 8);
        assert!(x.iter().all(|v| (-1.0..=1.0).contains(v)));
        assert_ne!(x, RandomPolicy::new(10).act(&env, &obs));
    }
}
