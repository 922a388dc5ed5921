//! Energy: rotary-wing propulsion power (eq. (8), corrected), the slot's consumption (eqs. (9)-(11)),
//! wireless charging (eq. (12), calibrated) and the battery update (eq. (13)).

use super::config::ScenarioConfig;

/// The rotary-wing propulsion model of Zeng, Xu and Zhang (IEEE TWC 2019), eq. (8) of the paper.
#[derive(Debug, Clone)]
pub struct Propulsion {
    p0: f64,
    p_i: f64,
    u_tip_sq: f64,
    v0_sq: f64,
    /// 1/2 d0 rho s A, the parasite-power coefficient.
    parasite: f64,
}

impl Propulsion {
    /// Reads the propulsion constants of `config`.
    pub fn new(config: &ScenarioConfig) -> Self {
        Self {
            p0: config.blade_profile_power_w,
            p_i: config.induced_power_w,
            u_tip_sq: config.rotor_tip_speed_mps.powi(2),
            v0_sq: config.hover_induced_velocity_mps.powi(2),
            parasite: 0.5
                * config.fuselage_drag_ratio
                * config.air_density_kg_m3
                * config.rotor_solidity
                * config.rotor_disc_area_m2,
        }
    }

    /// Eq. (8), corrected as in Zeng et al.: propulsion power at speed `v` (m/s), W:
    ///
    /// P(v) = P0 (1 + 3 v^2 / U_tip^2) + P_I sqrt( sqrt(1 + v^4 / (4 v0^4)) - v^2 / (2 v0^2) )
    ///        + 1/2 d0 rho s A v^3.
    ///
    /// The paper prints the induced term without the inner square root, which makes power grow with
    /// speed (1210 W at 20 m/s). The inner difference sqrt(1 + x^2) - x, x = v^2 / (2 v0^2), is
    /// evaluated as 1 / (sqrt(1 + x^2) + x) to avoid cancellation at high speed.
    pub fn power_w(&self, v: f64) -> f64 {
        let v_sq = v * v;
        let x = v_sq / (2.0 * self.v0_sq);
        let induced = (1.0 / ((1.0 + x * x).sqrt() + x)).sqrt();
        self.p0 * (1.0 + 3.0 * v_sq / self.u_tip_sq) + self.p_i * induced + self.parasite * v_sq * v
    }

    /// Hover power P(0) = P0 + P_I, W (eq. (10)).
    pub fn hover_power_w(&self) -> f64 {
        self.p0 + self.p_i
    }

    /// Eqs. (9)-(11): E_cs = P(v) dt_m + P(0) dt_s, J, for a UAV that flew at speed `v` (m/s) during
    /// the movement phase `dt_m` and hovered during the service phase `dt_s` (s).
    pub fn slot_energy_j(&self, v: f64, dt_m: f64, dt_s: f64) -> f64 {
        self.power_w(v) * dt_m + self.hover_power_w() * dt_s
    }
}

/// Wireless charging received by a UAV, eq. (12) with a calibrated constant.
///
/// Eq. (12) is P_cg = P_c G_c G_k^RX eta (lambda_c / (4 pi d))^2. With physical antennas at 915 MHz it
/// delivers microwatts at 100 m, so (docs/PARAMETERS.md) the constant product is calibrated so that the
/// power received directly above a station (d = h) is P_cg0: P_cg(d) = P_cg0 (h / d)^2. The
/// free-space 1/d^2 law of eq. (12) is kept.
#[derive(Debug, Clone)]
pub struct Charger {
    p_at_altitude_w: f64,
    altitude_sq: f64,
    radius_sq: f64,
}

impl Charger {
    /// Reads the charging constants of `config`.
    pub fn new(config: &ScenarioConfig) -> Self {
        Self {
            p_at_altitude_w: config.charging_power_at_altitude_w,
            altitude_sq: config.uav_altitude_m.powi(2),
            radius_sq: config.charging_radius_m.powi(2),
        }
    }

    /// Whether a UAV at squared horizontal distance `horizontal_sq` (m^2) from a station is within
    /// the charging range R_cg (C_k = 1 of Section III-D).
    pub fn in_range(&self, horizontal_sq: f64) -> bool {
        horizontal_sq <= self.radius_sq
    }

    /// Eq. (12), calibrated: received power, W, at squared horizontal distance `horizontal_sq` (m^2)
    /// from the station; the 3-D distance squared is `horizontal_sq + h^2`.
    pub fn received_power_w(&self, horizontal_sq: f64) -> f64 {
        self.p_at_altitude_w * self.altitude_sq / (horizontal_sq + self.altitude_sq)
    }
}

/// Eq. (13), with the lower bound of the battery made explicit:
/// E(t+1) = max(0, min(E_max, E(t) - E_cs(t) + E_cg(t))), J.
pub fn update_battery(energy_j: f64, consumed_j: f64, charged_j: f64, capacity_j: f64) -> f64 {
    (energy_j - consumed_j + charged_j).min(capacity_j).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn model() -> Propulsion {
        Propulsion::new(&ScenarioConfig::default())
    }

    /// Minimises `f` on [lo, hi] by golden-section search (f unimodal there).
    fn argmin(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
        let g = (5f64.sqrt() - 1.0) / 2.0;
        for _ in 0..200 {
            let a = hi - g * (hi - lo);
            let b = lo + g * (hi - lo);
            if f(a) < f(b) {
                hi = b;
            } else {
                lo = a;
            }
        }
        0.5 * (lo + hi)
    }

    /// Reference values of Zeng et al. (2019), quoted in docs/PARAMETERS.md.
    #[test]
    fn propulsion_matches_zeng_reference_values() {
        let p = model();
        assert!((p.power_w(0.0) - (79.86 + 88.63)).abs() < 1e-9);
        assert!((p.power_w(0.0) - 168.49).abs() < 0.01);
        assert!((p.power_w(10.0) - 126.03).abs() < 0.05);
        assert!((p.power_w(20.0) - 178.3).abs() < 0.1);
        let v_min = argmin(|v| p.power_w(v), 1.0, 20.0);
        assert!((v_min - 10.21).abs() < 0.05, "P minimised at {v_min}");
        assert!((p.power_w(v_min) - 126.01).abs() < 0.05);
        let v_range = argmin(|v| p.power_w(v) / v, 5.0, 30.0);
        assert!((v_range - 18.3).abs() < 0.1, "P/v minimised at {v_range}");
        assert!((p.power_w(v_range) / v_range - 8.83).abs() < 0.01);
    }

    #[test]
    fn calibrated_charging_power() {
        let c = Charger::new(&ScenarioConfig::default());
        assert!((c.received_power_w(0.0) - 5000.0).abs() < 1e-9);
        // 3-D distance sqrt(2) h: half the power (1/d^2 law).
        assert!((c.received_power_w(100.0 * 100.0) - 2500.0).abs() < 1e-9);
        assert!(c.in_range(80.0 * 80.0) && !c.in_range(80.01 * 80.01));
    }

    proptest! {
        #[test]
        fn propulsion_is_positive_and_minimised_near_max_endurance(v in 0.0f64..40.0) {
            let p = model();
            prop_assert!(p.power_w(v) > 0.0);
            prop_assert!(p.power_w(v) >= p.power_w(10.21) - 1e-3);
        }

        #[test]
        fn battery_update_stays_in_bounds(
            e in 0.0f64..500e3, used in 0.0f64..1e6, charged in 0.0f64..1e6
        ) {
            let next = update_battery(e, used, charged, 500e3);
            prop_assert!((0.0..=500e3).contains(&next));
            if e - used + charged >= 0.0 && e - used + charged <= 500e3 {
                prop_assert!((next - (e - used + charged)).abs() < 1e-6);
            }
        }
    }
}
