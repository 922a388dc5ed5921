//! Policies that drive the environment: the rule-based [`Greedy`] baseline of the paper (Section V),
//! a seeded [`RandomPolicy`], the hand-written [`Patrol`] reference (not in the paper) and
//! [`Replay`], which plays back actions taken elsewhere (e.g. by a Python policy). Learned
//! policies implement the same [`Policy`] trait, so one evaluation path serves all of them.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::observation::Observation;
use super::sim::Env;
use super::zones;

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

/// Plays back recorded actions, row `t` in slot `t`: an episode flown elsewhere (by a Python
/// policy, say) can then be traced, drawn and compared bit for bit. A slot without a row gets an
/// empty action, which [`Env::step`] refuses, so a short recording ends the episode with an error
/// rather than with made-up moves.
#[derive(Debug, Clone)]
pub struct Replay {
    actions: Vec<Vec<f64>>,
}

impl Replay {
    /// A policy that acts `actions[t]` in slot `t`.
    pub fn new(actions: Vec<Vec<f64>>) -> Self {
        Self { actions }
    }

    /// Number of recorded slots.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether no slot was recorded.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

impl Policy for Replay {
    fn name(&self) -> &str {
        "replay"
    }

    fn reset(&mut self, _env: &Env) {}

    fn act(&mut self, env: &Env, _obs: &Observation) -> Vec<f64> {
        self.actions.get(env.slot()).cloned().unwrap_or_default()
    }
}

/// Battery fraction below which [`Greedy`] and [`Patrol`] head for a station (the paper's 30 %).
pub const GREEDY_RETURN_FRACTION: f64 = 0.3;
/// Battery fraction up to which [`Greedy`] and [`Patrol`] keep charging before they leave (90 %).
pub const GREEDY_RESUME_FRACTION: f64 = 0.9;

/// The next charging mode of a UAV in charging mode `charging` at battery fraction `level`: entered
/// below [`GREEDY_RETURN_FRACTION`], left at [`GREEDY_RESUME_FRACTION`]. The gap between the two
/// keeps a UAV from leaving the station as soon as one slot has lifted it over 30 %.
fn next_charging_mode(charging: bool, level: f64) -> bool {
    if charging {
        level < GREEDY_RESUME_FRACTION
    } else {
        level < GREEDY_RETURN_FRACTION
    }
}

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
        let footprint_sq = c.footprint_sq_m2();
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

/// The action of every UAV for one slot: each UAV's charging mode is updated from its battery
/// ([`next_charging_mode`]), then it flies [`toward`] `target(k, position, charging)`; grounded
/// UAVs and UAVs without a target get a zero action. The rule of both hand-written policies.
fn fly_to_targets(
    env: &Env,
    charging_mode: &mut [bool],
    mut target: impl FnMut(usize, [f64; 2], bool) -> Option<[f64; 2]>,
) -> Vec<f64> {
    let capacity = env.config().battery_capacity_j;
    let mut action = Vec::with_capacity(2 * charging_mode.len());
    for (k, charging) in charging_mode.iter_mut().enumerate() {
        let q = env.uav_positions()[k];
        *charging = next_charging_mode(*charging, env.energies_j()[k] / capacity);
        // A target inside a no-fly zone moves just outside it (the nearest side of a rect, along
        // the radius of a disc), so a patrol circle that crosses a zone is bent around its edge.
        // There is no path planning: a UAV whose straight path meets a zone stops at it.
        let t = if env.grounded()[k] { None } else { target(k, q, *charging) }
            .map(|t| zones::push_outside(&env.config().no_fly_zones, t));
        action.extend(t.map_or([0.0, 0.0], |t| toward(env, q, t)));
    }
    action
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
        fly_to_targets(env, &mut self.charging_mode, |_, q, charging| {
            if charging {
                Self::nearest_station(env, q)
            } else {
                Self::cluster_target(env, q)
            }
        })
    }
}

/// Radius of the circle a [`Patrol`] UAV flies around its station, m. It lies outside the default
/// charging range R_cg = 80 m (a UAV in charging range serves nobody) and well inside the default
/// coverage footprint sqrt(R_cov^2 - h^2) = 335 m, so the users near the station stay covered.
pub const PATROL_RADIUS_M: f64 = 150.0;
/// Arc a [`Patrol`] UAV flies along its circle per slot, m: at [`PATROL_RADIUS_M`] an angular step
/// of 1 rad, a chord of 2 R sin(0.5) = 144 m, within the default 200 m one move can cover.
pub const PATROL_STEP_M: f64 = 150.0;

/// A hand-written reference policy, **not a method of the paper**: every UAV circles a charging
/// station. It is a sensible hand-made reference to set learning against, not a ceiling (learned
/// policies beat it on k4n100).
///
/// Precisely, per UAV k and slot t (`env.slot()`, the slot about to be played, from 0):
/// - UAV k belongs to station s = `stations[k mod M]` (M the config's station count). With no
///   station at all (which [`ScenarioConfig::validate`](crate::env::ScenarioConfig::validate) refuses) it hovers (zero action).
/// - Grounded UAVs get a zero action.
/// - **Charging mode** is entered when the battery falls below 30 % of E_max and left once it has
///   reached 90 % ([`GREEDY_RETURN_FRACTION`], [`GREEDY_RESUME_FRACTION`], as for [`Greedy`]). In it
///   the UAV flies straight to its own station s (not the nearest one) and hovers exactly above it.
/// - Otherwise (**serving mode**) it flies toward the waypoint of slot t on the circle of radius
///   [`PATROL_RADIUS_M`] around s: the point at angle phi_k + t w, with w = [`PATROL_STEP_M`] /
///   [`PATROL_RADIUS_M`] (1 rad per slot) and the start phase phi_k the angle of the UAV's position
///   at [`Policy::reset`] as seen from s (`atan2`; 0 if it starts exactly above s). So at t = 0 the
///   waypoint is the point of the circle nearest the start, and the waypoint moves on by 150 m of
///   arc per slot whether or not the UAV is on the circle: a UAV far from it (at the start, or
///   back from charging) chases the moving waypoint at full speed, and since one move (V_max dt_m,
///   200 m by default) is longer than the waypoint's chord (144 m), it catches it and then stays on
///   the circle.
/// - "Fly toward p" is the velocity (p - q) / dt_m, norm-clipped to V_max, divided by V_max, as in
///   [`Greedy`]: full speed when far, arriving exactly when p is within one move.
///
/// In the default layout the four stations sit at the centres of the four quadrants, so with
/// K >= 4 every quadrant gets a UAV whose footprint sweeps around it, instead of several UAVs
/// meeting at one density peak as [`Greedy`]'s may. UAVs sharing a station (K > M) keep the
/// phases of their start positions.
#[derive(Debug, Clone, Default)]
pub struct Patrol {
    phase: Vec<f64>,
    charging_mode: Vec<bool>,
}

impl Patrol {
    /// A Patrol policy; its per-UAV phases and modes are set up by [`Policy::reset`].
    pub fn new() -> Self {
        Self::default()
    }

    /// The station UAV `k` patrols (`stations[k mod M]`), if there is any station.
    pub fn station(env: &Env, k: usize) -> Option<[f64; 2]> {
        let stations = &env.config().stations;
        (!stations.is_empty()).then(|| stations[k % stations.len()])
    }

    /// The waypoint of slot `slot` on the circle around `station`, for a UAV of start phase `phase`
    /// (rad): the angle advances by [`PATROL_STEP_M`] / [`PATROL_RADIUS_M`] per slot.
    pub fn waypoint(station: [f64; 2], phase: f64, slot: usize) -> [f64; 2] {
        let angle = phase + slot as f64 * PATROL_STEP_M / PATROL_RADIUS_M;
        [station[0] + PATROL_RADIUS_M * angle.cos(), station[1] + PATROL_RADIUS_M * angle.sin()]
    }

    /// Sets every UAV's start phase from its current position and clears the charging modes.
    fn start(&mut self, env: &Env) {
        self.phase = (0..env.config().num_uavs)
            .map(|k| {
                let q = env.uav_positions()[k];
                Self::station(env, k).map_or(0.0, |s| (q[1] - s[1]).atan2(q[0] - s[0]))
            })
            .collect();
        self.charging_mode = vec![false; env.config().num_uavs];
    }
}

impl Policy for Patrol {
    fn name(&self) -> &str {
        "patrol"
    }

    fn reset(&mut self, env: &Env) {
        self.start(env);
    }

    fn act(&mut self, env: &Env, _obs: &Observation) -> Vec<f64> {
        let k_count = env.config().num_uavs;
        // Acting without a reset (or after the UAV count changed) starts from where the UAVs are.
        if self.phase.len() != k_count {
            self.start(env);
        }
        let phase = &self.phase;
        fly_to_targets(env, &mut self.charging_mode, |k, _, charging| {
            let station = Self::station(env, k)?;
            Some(if charging { station } else { Self::waypoint(station, phase[k], env.slot()) })
        })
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

    /// One slot of a recorded episode: battery fractions when the policy acted, then the
    /// positions, speeds and charging flags the step produced.
    struct Slot {
        level: Vec<f64>,
        positions: Vec<[f64; 2]>,
        charging: Vec<bool>,
    }

    fn record(config: ScenarioConfig, policy: &mut dyn Policy, seed: u64, slots: usize) -> (Env, Vec<Slot>) {
        let mut env = Env::new(config).unwrap();
        let mut obs = env.reset(seed);
        policy.reset(&env);
        let mut out = Vec::new();
        for _ in 0..slots {
            let level = env.energies_j().iter().map(|e| e / env.config().battery_capacity_j).collect();
            let a = policy.act(&env, &obs);
            let step = env.step(&a).unwrap();
            obs = step.obs;
            out.push(Slot { level, positions: env.uav_positions().to_vec(), charging: env.charging().to_vec() });
        }
        (env, out)
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn patrol_flies_to_a_far_station_at_full_speed() {
        let config = ScenarioConfig::default();
        let mut far = 0;
        for seed in 0..10 {
            let mut env = Env::new(config.clone()).unwrap();
            let obs = env.reset(seed);
            let mut patrol = Patrol::new();
            patrol.reset(&env);
            let start = env.uav_positions().to_vec();
            let step = env.step(&patrol.act(&env, &obs)).unwrap();
            for (k, &q) in start.iter().enumerate() {
                let s = config.stations[k % config.stations.len()];
                if dist(q, s) < 400.0 {
                    continue;
                }
                far += 1;
                assert!((step.info.speeds_mps[k] - config.max_speed_mps).abs() < 1e-9, "seed {seed} UAV {k}");
                // The first waypoint is the circle's point nearest the start, on the line to the
                // station, so a whole move (200 m) comes off the distance.
                let closer = dist(q, s) - dist(env.uav_positions()[k], s);
                assert!(closer > 199.0, "seed {seed} UAV {k}: only {closer} m closer");
            }
        }
        assert!(far >= 5, "only {far} UAVs started far from their station");
    }

    #[test]
    fn patrol_stays_on_its_circle() {
        let config = ScenarioConfig::default();
        let (_, slots) = record(config.clone(), &mut Patrol::new(), 3, 60);
        let chord = 2.0 * PATROL_RADIUS_M * (0.5 * PATROL_STEP_M / PATROL_RADIUS_M).sin();
        for k in 0..config.num_uavs {
            let s = config.stations[k % config.stations.len()];
            let radius = |t: usize| dist(slots[t].positions[k], s);
            let on = (0..slots.len()).find(|&t| (radius(t) - PATROL_RADIUS_M).abs() < 1e-6);
            let on = on.unwrap_or_else(|| panic!("UAV {k} never reached its circle"));
            assert!(on < 10, "UAV {k} took {on} slots to reach its circle");
            for t in on + 1..slots.len() {
                assert!(slots[t].level[k] >= GREEDY_RETURN_FRACTION, "UAV {k} went charging");
                assert!((radius(t) - PATROL_RADIUS_M).abs() < 3.0, "UAV {k} slot {t}: radius {}", radius(t));
                // It circles rather than hovering at one point of the circle.
                let moved = dist(slots[t].positions[k], slots[t - 1].positions[k]);
                assert!((moved - chord).abs() < 1e-6, "UAV {k} slot {t}: moved {moved} m");
                assert!(!slots[t].charging[k]);
            }
        }
    }

    #[test]
    fn patrol_charges_below_30_percent_and_leaves_at_90() {
        let config = ScenarioConfig::default();
        let (env, slots) = record(config.clone(), &mut Patrol::new(), 3, 400);
        assert!(env.grounded().iter().all(|&g| !g));
        for k in 0..config.num_uavs {
            let s = config.stations[k % config.stations.len()];
            let low = (0..slots.len()).find(|&t| slots[t].level[k] < GREEDY_RETURN_FRACTION);
            let low = low.unwrap_or_else(|| panic!("UAV {k} never fell below 30 %"));
            assert!(slots[..low].iter().all(|x| !x.charging[k]), "UAV {k} charged on its circle");
            let full = (low..slots.len()).find(|&t| slots[t].level[k] >= GREEDY_RESUME_FRACTION);
            let full = full.unwrap_or_else(|| panic!("UAV {k} never charged back to 90 %"));
            // From its circle the station is one move away: it is above it and charging from the
            // slot it turned back in until the slot the battery shows 90 %.
            for (t, slot) in slots.iter().enumerate().take(full).skip(low) {
                assert!(dist(slot.positions[k], s) < 1e-6, "UAV {k} slot {t} is not above its station");
                assert!(slot.charging[k], "UAV {k} slot {t} is not charging");
            }
            assert!(slots[full].level[k] > slots[low].level[k]);
            // At 90 % it leaves for its circle, out of charging range.
            assert!((dist(slots[full].positions[k], s) - PATROL_RADIUS_M).abs() < 1e-6, "UAV {k} did not leave");
            assert!(!slots[full].charging[k]);
        }
    }

    #[test]
    fn patrol_beats_greedy_and_random_on_the_default_scenario() {
        let config = ScenarioConfig { episode_slots: 50, ..ScenarioConfig::default() };
        let seeds = [1, 2, 3, 4, 5];
        let mean = |make: &dyn Fn(u64) -> Box<dyn Policy>| {
            let composite = |seed: u64| record(config.clone(), make(seed).as_mut(), seed, 50).0.kpis().composite;
            seeds.iter().map(|&seed| composite(seed)).sum::<f64>() / seeds.len() as f64
        };
        let patrol = mean(&|_| Box::new(Patrol::new()));
        let greedy = mean(&|_| Box::new(Greedy::new()));
        let random = mean(&|seed| Box::new(RandomPolicy::new(seed)));
        assert!(patrol > greedy + 0.05 && patrol > random + 0.05, "patrol {patrol}, greedy {greedy}, random {random}");
    }
}
