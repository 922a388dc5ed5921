//! Laws of the whole simulator, checked over random actions and seeds.

use proptest::prelude::*;

use super::config::{DifferenceReward, FairnessReward, ScenarioConfig};
use super::energy::Propulsion;
use super::kpi::RewardParts;
use super::policy::{Greedy, Policy, RandomPolicy};
use super::sim::{Env, EnvError};
use super::trace::record_episode;

/// Action entries from ordinary to absurd magnitudes.
fn entry() -> impl Strategy<Value = f64> {
    prop_oneof![-1.5f64..1.5, -1e12f64..1e12, Just(1.0), Just(-1.0), Just(0.0)]
}

fn actions(k: usize, slots: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    prop::collection::vec(prop::collection::vec(entry(), 2 * k), slots)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn movement_respects_speed_and_area(seed in any::<u64>(), acts in actions(4, 30)) {
        let mut env = Env::new(ScenarioConfig::default()).unwrap();
        env.reset(seed);
        for a in &acts {
            let before = env.uav_positions().to_vec();
            let r = env.step(a).unwrap();
            for (k, (q, p)) in env.uav_positions().iter().zip(&before).enumerate() {
                prop_assert!((0.0..=1000.0).contains(&q[0]) && (0.0..=1000.0).contains(&q[1]));
                let moved = (q[0] - p[0]).hypot(q[1] - p[1]);
                prop_assert!(moved <= 20.0 * 10.0 + 1e-9, "UAV {} moved {} m", k, moved);
                prop_assert!(r.info.speeds_mps[k] <= 20.0 + 1e-12);
            }
        }
    }

    #[test]
    fn velocity_features_are_the_last_move(seed in any::<u64>(), acts in actions(4, 30)) {
        // A small battery so that some UAVs ground within the episode.
        let config = ScenarioConfig { uav_velocity_features: true, battery_capacity_j: 30e3, ..ScenarioConfig::default() };
        let mut env = Env::new(config).unwrap();
        let first = env.reset(seed);
        prop_assert_eq!(first.graph.node_dim, 10);
        for k in 0..4 {
            prop_assert_eq!(&first.graph.node(k)[8..], &[0.0f32, 0.0][..], "UAV {} starts at rest", k);
        }
        for a in &acts {
            let before = env.uav_positions().to_vec();
            let was_grounded = env.grounded().to_vec();
            let r = env.step(a).unwrap();
            let g = &r.obs.graph;
            for k in 0..4 {
                let (q, p) = (env.uav_positions()[k], before[k]);
                // The displacement over the movement phase, as a fraction of V_max dt_m = 200 m.
                let want = if was_grounded[k] { [0.0, 0.0] } else { [(q[0] - p[0]) / 200.0, (q[1] - p[1]) / 200.0] };
                let got = &g.node(k)[8..];
                prop_assert!(got.iter().all(|v| (-1.0..=1.0).contains(v)));
                prop_assert!((got[0] as f64 - want[0]).abs() < 1e-6 && (got[1] as f64 - want[1]).abs() < 1e-6,
                    "UAV {}: {:?}, moved {:?}", k, got, want);
            }
            for i in 4..g.num_nodes() {
                prop_assert_eq!(&g.node(i)[8..], &[0.0f32, 0.0][..]);
            }
        }
    }

    #[test]
    fn battery_follows_eqs_9_to_13(seed in any::<u64>(), acts in actions(4, 40)) {
        let config = ScenarioConfig { battery_capacity_j: 20e3, ..ScenarioConfig::default() };
        let propulsion = Propulsion::new(&config);
        let mut env = Env::new(config).unwrap();
        env.reset(seed);
        for a in &acts {
            let before = env.energies_j().to_vec();
            let was_grounded = env.grounded().to_vec();
            let r = env.step(a).unwrap();
            let mut spent = 0.0;
            for k in 0..4 {
                let e = env.energies_j()[k];
                prop_assert!((0.0..=20e3).contains(&e));
                let q = env.uav_positions()[k];
                let near = env.config().stations.iter().any(|s| (s[0] - q[0]).hypot(s[1] - q[1]) <= 80.0);
                if env.charging()[k] {
                    prop_assert!(near, "UAV {} charges out of range", k);
                }
                if was_grounded[k] {
                    prop_assert_eq!(e, 0.0);
                    prop_assert_eq!(r.info.speeds_mps[k], 0.0);
                    continue;
                }
                let used = propulsion.slot_energy_j(r.info.speeds_mps[k], 10.0, 10.0);
                spent += used;
                if !near && before[k] - used > 0.0 {
                    prop_assert!((before[k] - e - used).abs() < 1e-6, "UAV {}: {} J spent, eq. (11) says {}", k, before[k] - e, used);
                }
                if near && before[k] - used > 0.0 {
                    prop_assert!(e > before[k] - used || e == 20e3);
                }
            }
            prop_assert!((r.info.slot_energy_j - spent).abs() < 1e-6);
            for l in &r.info.links {
                prop_assert!(!env.charging()[l.uav] && !was_grounded[l.uav]);
            }
        }
    }

    #[test]
    fn same_seed_and_actions_give_identical_traces(seed in any::<u64>(), acts in actions(3, 10)) {
        let config = ScenarioConfig { num_uavs: 3, ..ScenarioConfig::default() };
        let run = |config: ScenarioConfig| {
            let mut env = Env::new(config).unwrap();
            let first = env.reset(seed);
            let steps: Vec<_> = acts.iter().map(|a| env.step(a).unwrap()).collect();
            (first, steps)
        };
        prop_assert_eq!(run(config.clone()), run(config));
    }

    #[test]
    fn reward_is_the_weighted_sum_of_its_parts(seed in any::<u64>(), acts in actions(4, 10)) {
        for variant in [FairnessReward::Increment, FairnessReward::Running] {
            let config = ScenarioConfig { fairness_reward: variant, episode_slots: 10, ..Default::default() };
            let mut env = Env::new(config).unwrap();
            env.reset(seed);
            let (mut fairness_sum, mut last) = (0.0, 0.0);
            for a in &acts {
                let r = env.step(a).unwrap();
                let want = 0.5 * r.parts.efficiency + 0.5 * r.parts.fairness - 0.1 * r.parts.penalty;
                prop_assert!((r.reward - want).abs() < 1e-12);
                prop_assert_eq!(r.parts.penalty, r.info.violations.total() as f64);
                prop_assert!(r.parts.efficiency >= 0.0 && r.parts.efficiency <= 1.0 + 1e-9);
                let j = r.info.kpis.fairness;
                match variant {
                    FairnessReward::Running => prop_assert_eq!(r.parts.fairness, j),
                    FairnessReward::Increment => prop_assert!((r.parts.fairness - 10.0 * (j - last)).abs() < 1e-12),
                }
                fairness_sum += r.parts.fairness;
                last = j;
            }
            if variant == FairnessReward::Increment {
                // The sum telescopes: T_max times the final index, the fairness the tables report.
                prop_assert!((fairness_sum - 10.0 * env.kpis().fairness).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn with_one_uav_its_own_reward_is_the_team_reward(seed in any::<u64>(), acts in actions(1, 12)) {
        // Without its only UAV a slot delivers nothing and spends nothing, so with the increment
        // the difference reward is the whole slot reward, part by part and bit for bit. With the
        // running index, whose team value without the UAV is still J_{t-1}, it is the increment
        // J_t - J_{t-1}.
        // Both counterfactuals agree here: there is no other UAV to re-associate to.
        let variants = [FairnessReward::Increment, FairnessReward::Running]
            .into_iter()
            .flat_map(|v| [DifferenceReward::KeepLinks, DifferenceReward::Reassociate].map(|d| (v, d)));
        for (variant, difference_reward) in variants {
            let config = ScenarioConfig { num_uavs: 1, fairness_reward: variant, difference_reward, ..Default::default() };
            let mut env = Env::new(config).unwrap();
            env.reset(seed);
            let mut last = 0.0;
            for a in &acts {
                let r = env.step(a).unwrap();
                match variant {
                    FairnessReward::Increment => {
                        prop_assert_eq!(&r.uav_parts, &vec![r.parts]);
                        prop_assert_eq!(&r.uav_rewards, &vec![r.reward]);
                    }
                    FairnessReward::Running => {
                        let want = RewardParts { fairness: r.parts.fairness - last, ..r.parts };
                        prop_assert_eq!(&r.uav_parts, &vec![want]);
                    }
                }
                last = r.info.kpis.fairness;
            }
        }
    }

    #[test]
    fn uav_rewards_credit_each_uav_with_what_it_did(seed in any::<u64>(), acts in actions(4, 40)) {
        // Battery small enough that some UAVs ground within the episode.
        let config = ScenarioConfig { battery_capacity_j: 60e3, ..Default::default() };
        let mut env = Env::new(config).unwrap();
        env.reset(seed);
        for a in &acts {
            let was_grounded = env.grounded().to_vec();
            let r = env.step(a).unwrap();
            // The own penalties add up to the team's count.
            let own: f64 = r.uav_parts.iter().map(|p| p.penalty).sum();
            prop_assert_eq!(own, r.parts.penalty);
            for (k, p) in r.uav_parts.iter().enumerate() {
                let served = r.info.links.iter().any(|l| l.uav == k);
                if !served {
                    // Serving nobody leaves the fairness index unchanged by k.
                    prop_assert_eq!(p.fairness, 0.0);
                }
                if was_grounded[k] {
                    // A grounded UAV neither serves nor spends: only its penalty is left.
                    prop_assert_eq!(p.efficiency, 0.0);
                    prop_assert!(p.penalty >= 2.0, "grounded and below E_min: {}", p.penalty);
                }
                let want = 0.5 * p.efficiency + 0.5 * p.fairness - 0.1 * p.penalty;
                prop_assert!((r.uav_rewards[k] - want).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn a_uav_that_only_duplicates_another_earns_no_throughput_credit_when_reassociated() {
    // Two UAVs pushed into the corner (0, 0) sit at exactly the same point (the border clamps
    // both to 0). With a subchannel for every user, UAV 0 wins every tie and serves every user in
    // range; without either UAV the other would serve the same users at the same rates. Re-solved,
    // neither UAV adds throughput (fairness credit exactly 0) and each is charged for its energy;
    // with the links kept, UAV 0 is credited with the whole slot.
    let base = ScenarioConfig { num_uavs: 2, num_subchannels: 100, ..ScenarioConfig::default() };
    let mut served_slots = 0;
    for seed in 0..20 {
        let mut keep = Env::new(base.clone()).unwrap();
        let config = ScenarioConfig { difference_reward: DifferenceReward::Reassociate, ..base.clone() };
        let mut re = Env::new(config).unwrap();
        keep.reset(seed);
        re.reset(seed);
        for slot in 0..12 {
            let (a, b) = (keep.step(&[-1.0; 4]).unwrap(), re.step(&[-1.0; 4]).unwrap());
            // The team's slot does not depend on the counterfactual.
            assert_eq!((a.parts, &a.info.links), (b.parts, &b.info.links));
            if slot < 8 || a.info.links.is_empty() {
                continue;
            }
            assert_eq!(re.uav_positions()[0], re.uav_positions()[1]);
            assert!(a.info.links.iter().all(|l| l.uav == 0), "UAV 0 wins every tie");
            served_slots += 1;
            for k in 0..2 {
                assert_eq!(b.uav_parts[k].fairness, 0.0, "seed {seed} slot {slot} UAV {k}");
                assert!(b.uav_parts[k].efficiency < 0.0, "{:?}", b.uav_parts[k]);
            }
            // Kept links: without UAV 0 nobody is served, so UAV 0 is credited with the team's
            // whole fairness and efficiency parts.
            assert!((a.uav_parts[0].fairness - a.parts.fairness).abs() < 1e-12, "{:?} {:?}", a.uav_parts[0], a.parts);
            assert!((a.uav_parts[0].efficiency - a.parts.efficiency).abs() < 1e-12);
        }
    }
    assert!(served_slots > 10, "too few slots with users in range of the corner: {served_slots}");
}

#[test]
fn greedy_traces_are_reproducible_and_seed_dependent() {
    let c = ScenarioConfig::default();
    let a = record_episode(c.clone(), &mut Greedy::new(), 11, 60).unwrap();
    let b = record_episode(c.clone(), &mut Greedy::new(), 11, 60).unwrap();
    assert_eq!(a, b);
    let other = record_episode(c, &mut Greedy::new(), 12, 60).unwrap();
    assert_ne!(a.header.users, other.header.users);
    assert_ne!(a.slots, other.slots);
}

#[test]
fn bad_actions_are_errors_and_change_nothing() {
    let mut env = Env::new(ScenarioConfig::default()).unwrap();
    env.reset(1);
    let before = (env.uav_positions().to_vec(), env.slot());
    assert!(matches!(env.step(&[0.0f64; 7]), Err(EnvError::ActionLength { expected: 8, got: 7 })));
    let mut a = [0.5f32; 8];
    a[3] = f32::NAN;
    assert!(matches!(env.step(&a), Err(EnvError::NonFiniteAction { index: 3, .. })));
    a[3] = f32::INFINITY;
    assert!(matches!(env.step(&a), Err(EnvError::NonFiniteAction { index: 3, .. })));
    assert_eq!((env.uav_positions().to_vec(), env.slot()), before);
    assert!(env.step(&[0.5f32; 8]).is_ok());
}

#[test]
fn episode_ends_at_t_max() {
    let c = ScenarioConfig { episode_slots: 5, ..ScenarioConfig::default() };
    let mut env = Env::new(c).unwrap();
    env.reset(2);
    let mut policy = RandomPolicy::new(2);
    policy.reset(&env);
    for t in 0..5 {
        let obs = env.observation();
        let r = env.step(&policy.act(&env, &obs)).unwrap();
        assert_eq!(r.done, t == 4);
        assert_eq!(r.info.slot, t);
    }
    assert!(matches!(env.step(&[0.0; 8]), Err(EnvError::EpisodeDone)));
    env.reset(2);
    assert!(env.step(&[0.0; 8]).is_ok());
}

#[test]
fn a_uav_with_no_energy_is_grounded_for_good() {
    // A battery of 4 kJ lasts one slot of hovering plus a little (3.37 kJ per hover slot).
    let c = ScenarioConfig { battery_capacity_j: 4e3, ..ScenarioConfig::default() };
    let mut env = Env::new(c).unwrap();
    env.reset(4);
    let far: Vec<bool> = env
        .uav_positions()
        .iter()
        .map(|q| env.config().stations.iter().all(|s| (s[0] - q[0]).hypot(s[1] - q[1]) > 80.0))
        .collect();
    assert!(far.iter().any(|&f| f), "seed 4 should start some UAV away from the stations");
    env.step(&[0.0; 8]).unwrap();
    let r = env.step(&[0.0; 8]).unwrap();
    for (k, _) in far.iter().enumerate().filter(|(_, &f)| f) {
        assert!(env.grounded()[k]);
        assert_eq!(env.energies_j()[k], 0.0);
    }
    let grounded = env.grounded().to_vec();
    let parked = env.uav_positions().to_vec();
    let later = env.step(&[1.0; 8]).unwrap();
    for k in 0..4 {
        if grounded[k] {
            assert_eq!(env.uav_positions()[k], parked[k]);
            assert!(later.info.links.iter().all(|l| l.uav != k));
        }
    }
    assert_eq!(later.info.violations.grounded, grounded.iter().filter(|&&g| g).count());
    assert!(r.parts.penalty >= later.info.violations.grounded as f64);
}

#[test]
fn charging_above_a_station_refills_and_serves_nobody() {
    let mut env = Env::new(ScenarioConfig::default()).unwrap();
    env.reset(6);
    // Fly every UAV to station 0 and keep it there.
    for _ in 0..10 {
        let a: Vec<f64> = env
            .uav_positions()
            .iter()
            .flat_map(|q| {
                let (dx, dy) = ((250.0 - q[0]) / 10.0, (250.0 - q[1]) / 10.0);
                let s = (dx.hypot(dy) / 20.0).max(1.0);
                [dx / s / 20.0, dy / s / 20.0]
            })
            .collect();
        let r = env.step(&a).unwrap();
        for k in 0..4 {
            if env.charging()[k] {
                assert!(r.info.links.iter().all(|l| l.uav != k));
            }
        }
    }
    assert!(env.charging().iter().all(|&c| c));
    assert!(env.energies_j().iter().all(|&e| e == 500e3));
}

/// A scenario with random no-fly zones that passes validation: rectangles and discs off the
/// default stations, covering at most about a third of the area.
fn zone_config() -> impl Strategy<Value = ScenarioConfig> {
    use super::zones::Zone;
    let zone = prop_oneof![
        (0.0..900.0f64, 0.0..900.0f64, 1.0..250.0f64, 1.0..250.0f64)
            .prop_map(|(x, y, w, h)| Zone::Rect { min: [x, y], max: [(x + w).min(1000.0), (y + h).min(1000.0)] }),
        (100.0..900.0f64, 100.0..900.0f64, 1.0..100.0f64)
            .prop_map(|(x, y, r)| Zone::Circle { centre: [x, y], radius: r }),
    ];
    prop::collection::vec(zone, 1..6).prop_filter_map("zones must validate", |zones| {
        let c = ScenarioConfig { no_fly_zones: zones, episode_slots: 40, ..ScenarioConfig::default() };
        c.validate().is_ok().then_some(c)
    })
}

/// The action that flies every UAV at full speed towards the centre of the zone nearest it: the
/// adversary of the zone physics.
fn into_the_nearest_zone(env: &Env) -> Vec<f64> {
    use super::zones::Zone;
    let centre = |z: &Zone| match *z {
        Zone::Rect { min, max } => [(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0],
        Zone::Circle { centre, .. } => centre,
    };
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    env.uav_positions()
        .iter()
        .flat_map(|&q| {
            let c =
                env.config().no_fly_zones.iter().map(centre).min_by(|a, b| d(q, *a).total_cmp(&d(q, *b))).unwrap_or(q);
            let n = d(q, c).max(1e-9);
            [(c[0] - q[0]) / n, (c[1] - q[1]) / n]
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn no_policy_flies_into_or_through_a_zone(config in zone_config(), seed in any::<u64>(), which in 0usize..4) {
        use super::policy::Patrol;
        use super::zones::{inside_any, tests::segment_meets};
        let mut env = Env::new(config).unwrap();
        env.reset(seed);
        let mut policy: Option<Box<dyn Policy>> = match which {
            0 => Some(Box::new(RandomPolicy::new(seed))),
            1 => Some(Box::new(Greedy::new())),
            2 => Some(Box::new(Patrol::new())),
            _ => None,
        };
        if let Some(p) = policy.as_mut() {
            p.reset(&env);
        }
        let zones = env.config().no_fly_zones.clone();
        for q in env.uav_positions() {
            prop_assert!(!inside_any(&zones, *q), "start {q:?} in a zone");
        }
        let mut blocked_seen = 0;
        for _ in 0..env.config().episode_slots {
            let obs = env.observation();
            let action = match policy.as_mut() {
                Some(p) => p.act(&env, &obs),
                None => into_the_nearest_zone(&env),
            };
            let before = env.uav_positions().to_vec();
            let r = env.step(&action).unwrap();
            blocked_seen += r.info.violations.zone;
            prop_assert_eq!(r.info.zone_blocked.iter().filter(|&&b| b).count(), r.info.violations.zone);
            for (k, (q, p)) in env.uav_positions().iter().zip(&before).enumerate() {
                prop_assert!(!inside_any(&zones, *q), "UAV {k} at {q:?} is in a zone");
                for z in &zones {
                    prop_assert!(!segment_meets(z, *p, *q), "UAV {k}: {p:?} -> {q:?} crosses {z:?}");
                }
            }
        }
        // The adversary runs into its zone within 40 slots of full speed (5 moves cross the area).
        if which == 3 {
            prop_assert!(blocked_seen > 0);
        }
    }

    #[test]
    fn the_image_marks_exactly_the_cells_whose_centres_lie_in_zones(config in zone_config()) {
        use super::observation::{ObsState, ObservationBuilder, ZONE_MARK};
        use super::zones::inside_any;
        // No station and no UAV, so channel 1 holds only the zone mark.
        let config = ScenarioConfig { stations: Vec::new(), ..config };
        let builder = ObservationBuilder::new(&config, &[]);
        let state = ObsState { uavs: &[], energies_j: &[], charging: &[], throughput_bits: &[], velocities: &[] };
        let image = builder.build(&state).image;
        let (s, cell) = (config.image_cells, config.area_side_m / config.image_cells as f64);
        for r in 0..s {
            for c in 0..s {
                let centre = [(c as f64 + 0.5) * cell, (r as f64 + 0.5) * cell];
                let want = if inside_any(&config.no_fly_zones, centre) { ZONE_MARK } else { 0.0 };
                prop_assert_eq!(image.at(1, r, c), want, "cell ({}, {})", r, c);
            }
        }
    }

    #[test]
    fn the_zone_free_image_is_the_zoned_image_plus_the_mask(config in zone_config(), seed in any::<u64>()) {
        use super::zones::inside_any;
        let mut zoned = Env::new(config.clone()).unwrap();
        let obs = zoned.reset(seed);
        // The same UAV positions and stations without zones.
        let free = ScenarioConfig { no_fly_zones: Vec::new(), ..config.clone() };
        let builder = super::observation::ObservationBuilder::new(&free, &zoned.scenario().users);
        let plain_obs = builder.build(&zoned.obs_state());
        let plain = &plain_obs.image;
        let (s, cell) = (config.image_cells, config.area_side_m / config.image_cells as f64);
        for i in 0..s * s {
            let centre = [((i % s) as f64 + 0.5) * cell, ((i / s) as f64 + 0.5) * cell];
            let mask = if inside_any(&config.no_fly_zones, centre) { 1.0 } else { 0.0 };
            prop_assert!((obs.image.data[s * s + i] + mask - plain.data[s * s + i]).abs() < 1e-6);
            prop_assert_eq!(obs.image.data[i], plain.data[i], "channel 0 does not see zones");
        }
        prop_assert_eq!(&obs.graph, &plain_obs.graph, "the graph does not see zones");
    }
}

#[test]
fn zone_free_configs_serialise_without_the_field() {
    let json = serde_json::to_string(&ScenarioConfig::default()).unwrap();
    assert!(!json.contains("no_fly_zones"), "{json}");
    let step = Env::new(ScenarioConfig::default()).unwrap().step(&[0.5; 8]).unwrap();
    let json = serde_json::to_string(&step.info).unwrap();
    assert!(!json.contains("zone"), "{json}");
}

#[test]
fn a_zone_config_reads_as_the_issue_spells_it_and_bad_zones_name_their_index() {
    let json = r#"{"no_fly_zones": [{"rect": {"min": [480, 0], "max": [520, 700]}},
                                   {"circle": {"centre": [250, 500], "radius": 60}}]}"#;
    let c: ScenarioConfig = serde_json::from_str(json).unwrap();
    assert!(c.validate().is_ok());
    assert_eq!(c.no_fly_zones.len(), 2);
    let bad = r#"{"no_fly_zones": [{"rect": {"min": [480, 0], "max": [520, 700]}},
                                  {"circle": {"centre": [250, 500], "radius": -1}}]}"#;
    let c: ScenarioConfig = serde_json::from_str(bad).unwrap();
    let err = c.validate().unwrap_err().to_string();
    assert!(err.contains("no_fly_zones[1]") && err.contains("radius"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn the_zone_graph_has_one_node_per_zone_and_edges_to_the_uavs_near_it(
        config in zone_config(),
        seed in any::<u64>(),
        velocity in any::<bool>(),
    ) {
        use super::observation::zone_edge_range_m;
        let config = ScenarioConfig { zone_graph: true, uav_velocity_features: velocity, ..config };
        let blind = ScenarioConfig { zone_graph: false, ..config.clone() };
        let mut env = Env::new(config.clone()).unwrap();
        let mut blind_env = Env::new(blind).unwrap();
        let g = env.reset(seed).graph;
        let b = blind_env.reset(seed).graph;
        let (k, base, z) = (config.num_uavs, b.num_nodes(), config.no_fly_zones.len());
        prop_assert_eq!((g.num_zones, g.num_nodes()), (z, base + z));
        // The blind graph's nodes come first, unchanged.
        prop_assert_eq!(&g.node_features[..base * g.node_dim], &b.node_features[..]);
        let l = config.area_side_m;
        for (i, zone) in config.no_fly_zones.iter().enumerate() {
            let row = g.node(base + i);
            let f = zone.features(l);
            prop_assert_eq!(&row[..3], &[0.0f32, 0.0, 0.0][..]);
            for (got, want) in row[3..8].iter().zip(f) {
                prop_assert_eq!(*got, want as f32);
            }
            prop_assert!(row[8..].iter().all(|&v| v == 0.0));
        }
        // Every edge of the blind graph, in order, then exactly the UAV-zone pairs in range, both
        // ways, with the zone's nearest point as its position.
        let edges = |g: &super::observation::Graph| -> Vec<(usize, usize, [f32; 3])> {
            (0..g.num_edges()).map(|e| (g.src[e], g.dst[e], g.edge_features[e])).collect()
        };
        let (all, blind_edges) = (edges(&g), edges(&b));
        let loops = base + z;
        prop_assert!(all[..loops].iter().enumerate().all(|(i, e)| e.0 == i && e.1 == i));
        let not_zone = |e: &&(usize, usize, [f32; 3])| e.0 < base && e.1 < base;
        let kept: Vec<_> = all[loops..].iter().filter(not_zone).collect();
        let blind_rest: Vec<_> = blind_edges[base..].iter().collect();
        prop_assert_eq!(kept, blind_rest);
        let range = zone_edge_range_m(&config);
        for a in 0..k {
            let q = env.uav_positions()[a];
            for (i, zone) in config.no_fly_zones.iter().enumerate() {
                let p = zone.nearest_point(q);
                let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                let out: Vec<_> = all.iter().filter(|e| e.0 == a && e.1 == base + i).collect();
                let back: Vec<_> = all.iter().filter(|e| e.0 == base + i && e.1 == a).collect();
                if d <= range * (1.0 - 1e-12) {
                    prop_assert_eq!((out.len(), back.len()), (1, 1));
                    let want = [((p[0] - q[0]) / l) as f32, ((p[1] - q[1]) / l) as f32, (d / l) as f32];
                    prop_assert_eq!(out[0].2, want);
                    prop_assert_eq!(back[0].2, [-want[0], -want[1], want[2]]);
                } else if d > range * (1.0 + 1e-12) {
                    prop_assert_eq!((out.len(), back.len()), (0, 0));
                }
            }
        }
        // Zone nodes touch nothing but UAVs and themselves.
        prop_assert!(all.iter().all(|e| (e.0 < base && e.1 < base) || e.0 == e.1 || e.0 < k || e.1 < k));
    }
}
