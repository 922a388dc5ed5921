//! Scenario generation (docs/PARAMETERS.md "Scenario generation"): user positions, station positions and
//! UAV start positions, all drawn from the episode seed.
//!
//! Each component draws from its own ChaCha8 stream of the seed ([`rng_for`]), so adding draws to one
//! component never shifts another's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::ScenarioConfig;
use super::zones::draw_outside;

/// The independent random components of an episode; each gets its own stream of the seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Hotspot centres and user positions.
    Users = 1,
    /// UAV start positions.
    UavStart = 2,
}

/// The RNG of one component: ChaCha8 keyed by `seed`, on the component's own stream.
pub fn rng_for(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream as u64);
    rng
}

/// The static layout of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// User positions (x, y), m, in [0, L]^2.
    pub users: Vec<[f64; 2]>,
    /// Hotspot centres (x, y), m, that the clustered users were drawn around.
    pub hotspots: Vec<[f64; 2]>,
    /// Station positions (x, y), m (copied from the config).
    pub stations: Vec<[f64; 2]>,
    /// UAV start positions (x, y), m, uniform in [0, L]^2 outside the no-fly zones; UAVs start
    /// at full battery.
    pub uav_start: Vec<[f64; 2]>,
}

/// A standard normal draw by the Box-Muller transform (rand 0.9 ships no normal distribution).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

impl Scenario {
    /// Draws the scenario of episode `seed`.
    ///
    /// Users: the first round(f N) users (f = `hotspot_fraction`) each pick one of the hotspots
    /// uniformly and are placed with an isotropic Gaussian offset (sigma = `hotspot_sigma_m`), clipped
    /// to the area; the rest are uniform over the area. Hotspot centres are uniform in the area
    /// shrunk by `hotspot_margin_m` on every side.
    pub fn generate(config: &ScenarioConfig, seed: u64) -> Self {
        let l = config.area_side_m;
        let mut rng = rng_for(seed, Stream::Users);
        let (lo, hi) = (config.hotspot_margin_m, l - config.hotspot_margin_m);
        let hotspots: Vec<[f64; 2]> =
            (0..config.hotspot_count).map(|_| [rng.random_range(lo..=hi), rng.random_range(lo..=hi)]).collect();
        let clustered = (config.hotspot_fraction * config.num_users as f64).round() as usize;
        let users = (0..config.num_users)
            .map(|i| {
                if i < clustered {
                    let c = hotspots[rng.random_range(0..hotspots.len())];
                    let x = c[0] + config.hotspot_sigma_m * standard_normal(&mut rng);
                    let y = c[1] + config.hotspot_sigma_m * standard_normal(&mut rng);
                    [x.clamp(0.0, l), y.clamp(0.0, l)]
                } else {
                    [rng.random_range(0.0..=l), rng.random_range(0.0..=l)]
                }
            })
            .collect();
        let mut rng = rng_for(seed, Stream::UavStart);
        // A start inside a no-fly zone is drawn again from the same stream; without zones every
        // UAV takes its first draw, as before zones existed.
        let uav_start = (0..config.num_uavs)
            .map(|_| draw_outside(&config.no_fly_zones, l, || [rng.random_range(0.0..=l), rng.random_range(0.0..=l)]))
            .collect();
        Self { users, hotspots, stations: config.stations.clone(), uav_start }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn same_seed_same_scenario_different_seed_different(seed in any::<u64>()) {
            let c = ScenarioConfig::default();
            let a = Scenario::generate(&c, seed);
            prop_assert_eq!(&a, &Scenario::generate(&c, seed));
            let b = Scenario::generate(&c, seed.wrapping_add(1));
            prop_assert_ne!(&a.users, &b.users);
            prop_assert_ne!(&a.uav_start, &b.uav_start);
        }

        #[test]
        fn everything_lies_in_the_area(seed in any::<u64>(), n in 1usize..300) {
            let c = ScenarioConfig { num_users: n, ..ScenarioConfig::default() };
            let s = Scenario::generate(&c, seed);
            prop_assert_eq!(s.users.len(), n);
            prop_assert_eq!(s.uav_start.len(), c.num_uavs);
            for p in s.users.iter().chain(&s.uav_start).chain(&s.hotspots) {
                prop_assert!((0.0..=1000.0).contains(&p[0]) && (0.0..=1000.0).contains(&p[1]));
            }
        }
    }

    #[test]
    fn most_users_sit_near_a_hotspot() {
        let c = ScenarioConfig::default();
        let s = Scenario::generate(&c, 7);
        let near =
            s.users.iter().filter(|u| s.hotspots.iter().any(|h| (u[0] - h[0]).hypot(u[1] - h[1]) < 3.0 * 60.0)).count();
        // 70 clustered users fall within 3 sigma with probability ~0.99 each.
        assert!(near >= 65, "only {near} users near a hotspot");
    }
}
