//! The air-to-ground channel, eqs. (1)-(4): LoS probability, mixed path-loss exponent, SNR per
//! subchannel and Shannon rate with an SNR gap.
//!
//! All UAVs fly at the same altitude h, so every quantity here is a function of the horizontal
//! UAV-user distance alone. SNR is strictly decreasing in that distance (a tested law), which is what
//! lets [`crate::env::association`] rank pairs by distance instead of evaluating the channel for
//! every pair.

use super::config::ScenarioConfig;

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// Converts decibels to a linear power ratio.
pub fn db_to_linear(db: f64) -> f64 {
    10f64.powf(db / 10.0)
}

/// Converts a linear power ratio to decibels.
pub fn linear_to_db(x: f64) -> f64 {
    10.0 * x.log10()
}

/// The channel constants of one scenario, with the products precomputed.
#[derive(Debug, Clone)]
pub struct Channel {
    altitude_m: f64,
    los_a: f64,
    los_b: f64,
    alpha_los: f64,
    alpha_nlos: f64,
    /// beta0 * P_tx/N_s * G_t * G_r / (N0 * B_m): the SNR at unit distance with exponent applied later.
    snr_numerator: f64,
    gap: f64,
    bandwidth_hz: f64,
}

impl Channel {
    /// Precomputes the channel constants of `config`.
    pub fn new(config: &ScenarioConfig) -> Self {
        let wavelength = SPEED_OF_LIGHT_MPS / config.carrier_frequency_hz;
        let beta0 = (wavelength / (4.0 * std::f64::consts::PI)).powi(2);
        let noise_w_per_hz = db_to_linear(config.noise_psd_dbm_per_hz) * 1e-3;
        let p_sub = config.transmit_power_w / config.num_subchannels as f64;
        Self {
            altitude_m: config.uav_altitude_m,
            los_a: config.los_a,
            los_b: config.los_b,
            alpha_los: config.path_loss_exponent_los,
            alpha_nlos: config.path_loss_exponent_nlos,
            snr_numerator: p_sub * config.tx_antenna_gain * config.rx_antenna_gain * beta0
                / (noise_w_per_hz * config.subchannel_bandwidth_hz),
            gap: db_to_linear(config.snr_gap_db),
            bandwidth_hz: config.subchannel_bandwidth_hz,
        }
    }

    /// Elevation angle theta = arctan(h / d) in radians, for horizontal distance `d` (m).
    pub fn elevation_rad(&self, horizontal_m: f64) -> f64 {
        self.altitude_m.atan2(horizontal_m)
    }

    /// Eq. (1): P_LoS(theta) = 1 / (1 + a exp(-b (180/pi theta - a))), theta in radians.
    pub fn los_probability(&self, elevation_rad: f64) -> f64 {
        let deg = elevation_rad.to_degrees();
        1.0 / (1.0 + self.los_a * (-self.los_b * (deg - self.los_a)).exp())
    }

    /// Eq. (2): alpha = P_LoS alpha_LoS + (1 - P_LoS) alpha_NLoS.
    pub fn path_loss_exponent(&self, elevation_rad: f64) -> f64 {
        let p = self.los_probability(elevation_rad);
        p * self.alpha_los + (1.0 - p) * self.alpha_nlos
    }

    /// Eq. (3): omega = P_tx,m G_t G_r G_kj / (N0 B_m), with G_kj = beta0 d^-alpha and d the 3-D
    /// distance, for a user at horizontal distance `horizontal_m` (linear ratio).
    pub fn snr(&self, horizontal_m: f64) -> f64 {
        let alpha = self.path_loss_exponent(self.elevation_rad(horizontal_m));
        let d3_sq = horizontal_m * horizontal_m + self.altitude_m * self.altitude_m;
        // d^-alpha = exp(-alpha/2 * ln d^2): one log, no square root.
        self.snr_numerator * (-0.5 * alpha * d3_sq.ln()).exp()
    }

    /// Eq. (4): R = B_m log2(1 + gamma omega), bit/s, for a linear SNR `omega`.
    pub fn rate_bps(&self, snr: f64) -> f64 {
        self.bandwidth_hz * (1.0 + self.gap * snr).log2()
    }

    /// Eqs. (3)-(4) together: the rate at horizontal distance `horizontal_m`, bit/s.
    pub fn rate_at(&self, horizontal_m: f64) -> f64 {
        self.rate_bps(self.snr(horizontal_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn channel() -> Channel {
        Channel::new(&ScenarioConfig::default())
    }

    /// Sanity values of docs/PARAMETERS.md (rounded there to 0.1 dB and 0.01 Mbit/s).
    #[test]
    fn sanity_values_match_parameters_md() {
        let ch = channel();
        for (d, snr_db, mbps) in [(0.0, 55.5, 15.72), (200.0, 34.8, 8.85), (335.0, 15.7, 2.74)] {
            let snr = ch.snr(d);
            let got_db = linear_to_db(snr);
            let got_mbps = ch.rate_bps(snr) / 1e6;
            assert!((got_db - snr_db).abs() < 0.1, "{d} m: {got_db} dB vs {snr_db}");
            assert!((got_mbps - mbps).abs() < 0.02, "{d} m: {got_mbps} Mbit/s vs {mbps}");
        }
    }

    #[test]
    fn snr_gap_factor() {
        assert!((db_to_linear(-8.2) - 0.151).abs() < 5e-4);
    }

    proptest! {
        #[test]
        fn los_probability_in_unit_interval_and_increasing(a in 0.0f64..1.55, b in 0.0f64..1.55) {
            let ch = channel();
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            let (plo, phi) = (ch.los_probability(lo), ch.los_probability(hi));
            prop_assert!(plo > 0.0 && plo < 1.0);
            prop_assert!(phi > 0.0 && phi < 1.0);
            if hi - lo > 1e-6 {
                prop_assert!(phi > plo);
            }
        }

        #[test]
        fn path_loss_exponent_between_los_and_nlos(theta in 0.0f64..std::f64::consts::FRAC_PI_2) {
            let ch = channel();
            let alpha = ch.path_loss_exponent(theta);
            prop_assert!(alpha > 2.0 && alpha < 3.5);
        }

        #[test]
        fn snr_and_rate_strictly_decrease_with_distance(d in 0.0f64..1500.0, step in 0.01f64..200.0) {
            let ch = channel();
            let (near, far) = (ch.snr(d), ch.snr(d + step));
            prop_assert!(far < near);
            prop_assert!(ch.rate_bps(far) < ch.rate_bps(near));
            prop_assert!(ch.rate_bps(far) >= 0.0);
        }
    }
}
