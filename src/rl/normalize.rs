//! Running statistics for the optional observation and reward normalisation (off by default).
//!
//! [`RunningMeanStd`] keeps a per-feature mean and variance over everything seen so far, merged
//! batch by batch with Chan et al.'s parallel update, in `f64` and in a fixed order (so the
//! statistics, like everything else, are bit-reproducible). [`RewardScaler`] divides rewards by the
//! running standard deviation of the discounted return and clips them to +-10, as CleanRL's
//! `NormalizeReward` and `TransformReward` do, with one difference: it scales a whole rollout at a
//! time, *after* merging that rollout's returns into the statistics. So the very first rewards are
//! already divided by a measured standard deviation (a warm start); scaling step by step from
//! empty statistics divides the first reward by about sqrt(1e-8), i.e. multiplies it by 1e4.
//! The statistics are part of a checkpoint, so a resumed run normalises exactly as before.

use serde::{Deserialize, Serialize};

/// Per-feature running mean and variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunningMeanStd {
    /// Number of samples merged so far.
    pub count: f64,
    /// Per-feature mean.
    pub mean: Vec<f64>,
    /// Per-feature (population) variance.
    pub var: Vec<f64>,
}

impl RunningMeanStd {
    /// Empty statistics for `dim` features.
    pub fn new(dim: usize) -> Self {
        RunningMeanStd { count: 0.0, mean: vec![0.0; dim], var: vec![1.0; dim] }
    }

    /// Checks statistics read from a checkpoint: `dim` features, a finite count >= 0, finite
    /// means and finite variances >= 0 (anything else would normalise into NaN).
    pub fn check(&self, dim: usize) -> Result<(), String> {
        if self.mean.len() != dim || self.var.len() != dim {
            return Err(format!("{} means and {} variances for {dim} features", self.mean.len(), self.var.len()));
        }
        if !(self.count.is_finite() && self.count >= 0.0) {
            return Err(format!("count {} must be finite and >= 0", self.count));
        }
        if let Some(m) = self.mean.iter().find(|m| !m.is_finite()) {
            return Err(format!("mean {m} must be finite"));
        }
        match self.var.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            Some(v) => Err(format!("variance {v} must be finite and >= 0")),
            None => Ok(()),
        }
    }

    /// Merges a batch of samples, each a row of `dim` features, given as one flat slice.
    pub fn update(&mut self, rows: &[f64]) {
        let dim = self.mean.len();
        if dim == 0 || rows.is_empty() {
            return;
        }
        let n = (rows.len() / dim) as f64;
        let mut mean = vec![0.0; dim];
        for row in rows.chunks_exact(dim) {
            mean.iter_mut().zip(row).for_each(|(m, &x)| *m += x);
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0; dim];
        for row in rows.chunks_exact(dim) {
            var.iter_mut().zip(row.iter().zip(&mean)).for_each(|(v, (&x, &m))| *v += (x - m) * (x - m));
        }
        var.iter_mut().for_each(|v| *v /= n);
        let total = self.count + n;
        for i in 0..dim {
            let delta = mean[i] - self.mean[i];
            let m2 = self.var[i] * self.count + var[i] * n + delta * delta * self.count * n / total;
            self.mean[i] += delta * n / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }

    /// `(x - mean) / sqrt(var + eps)`, clipped to `[-clip, clip]`, feature by feature.
    pub fn normalize(&self, x: &mut [f32], clip: f64) {
        let dim = self.mean.len();
        for row in x.chunks_exact_mut(dim) {
            for (i, v) in row.iter_mut().enumerate() {
                let z = (*v as f64 - self.mean[i]) / (self.var[i] + 1e-8).sqrt();
                *v = z.clamp(-clip, clip) as f32;
            }
        }
    }
}

/// Scales rewards by the running standard deviation of the discounted return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardScaler {
    /// The discount of the tracked return.
    pub gamma: f64,
    /// The running discounted return of each reward stream (one, or one per UAV with the
    /// per-UAV critic).
    pub returns: Vec<f64>,
    /// Statistics of those returns.
    pub stats: RunningMeanStd,
}

impl RewardScaler {
    /// A scaler for `streams` reward streams of one environment, which share one scale.
    pub fn new(streams: usize, gamma: f64) -> Self {
        RewardScaler { gamma, returns: vec![0.0; streams], stats: RunningMeanStd::new(1) }
    }

    /// Checks a scaler read from a checkpoint against the run's discount and stream count.
    pub fn check(&self, gamma: f64, streams: usize) -> Result<(), String> {
        if self.gamma != gamma {
            return Err(format!("discount {} differs from the run's gamma {gamma}", self.gamma));
        }
        if self.returns.len() != streams {
            return Err(format!("{} returns for {streams} reward streams", self.returns.len()));
        }
        if let Some(r) = self.returns.iter().find(|r| !r.is_finite()) {
            return Err(format!("return {r} must be finite"));
        }
        self.stats.check(1)
    }

    /// Scales a rollout in place: with G streams, `rewards[t G + g]` is stream g's reward of
    /// step t and `ends[t]` whether an episode ended with step t (the returns restart after it).
    /// Every stream's discounted returns of the rollout are merged into the one statistic first,
    /// then every reward is divided by its standard deviation and clipped to
    /// `[-REWARD_CLIP, REWARD_CLIP]`. Rewards beyond `ends.len()` steps are left alone.
    pub fn scale_rollout(&mut self, rewards: &mut [f64], ends: &[bool]) {
        let g = self.returns.len();
        let mut returns = Vec::with_capacity(rewards.len());
        for (step, &end) in rewards.chunks_exact(g).zip(ends) {
            for (ret, &r) in self.returns.iter_mut().zip(step) {
                *ret = *ret * self.gamma + r;
                returns.push(*ret);
                if end {
                    *ret = 0.0;
                }
            }
        }
        self.stats.update(&returns);
        let sd = (self.stats.var[0] + 1e-8).sqrt();
        rewards.iter_mut().for_each(|r| *r = (*r / sd).clamp(-REWARD_CLIP, REWARD_CLIP));
    }
}

/// Scaled rewards are clipped to this magnitude (CleanRL: 10).
pub const REWARD_CLIP: f64 = 10.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_equal_the_statistics_of_all_the_data() {
        let data: Vec<f64> = (0..30).map(|i| ((i * 37) % 11) as f64 * 0.5 - 2.0).collect();
        let mut rs = RunningMeanStd::new(3);
        rs.update(&data[..9]);
        rs.update(&data[9..21]);
        rs.update(&data[21..]);
        for f in 0..3 {
            let col: Vec<f64> = data.iter().skip(f).step_by(3).copied().collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((rs.mean[f] - mean).abs() < 1e-12 && (rs.var[f] - var).abs() < 1e-12);
        }
        assert_eq!(rs.count, 10.0);
    }

    #[test]
    fn the_first_scaled_rewards_already_have_unit_scale() {
        // Small, nearly constant rewards (like this env's): unscaled, the return's sd is ~0.03.
        let raw: Vec<f64> = (0..50).map(|t| 0.01 + 0.002 * ((t * 7) % 5) as f64).collect();
        let ends: Vec<bool> = (0..50).map(|t| t == 49).collect();
        let mut scaler = RewardScaler::new(1, 0.99);
        let mut r = raw.clone();
        scaler.scale_rollout(&mut r, &ends);
        // The scaled rollout's discounted returns have unit (population) variance, from update 1.
        let mut g = 0.0;
        let rets: Vec<f64> = r
            .iter()
            .map(|&x| {
                g = 0.99 * g + x;
                g
            })
            .collect();
        let mean = rets.iter().sum::<f64>() / 50.0;
        let var = rets.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 50.0;
        assert!((var - 1.0).abs() < 1e-6, "variance of the scaled returns {var}");
        assert!(r.iter().all(|x| x.abs() <= REWARD_CLIP) && r.iter().zip(&raw).all(|(s, x)| s / x > 1.0));
        // Clipping: after 500 ordinary returns, one huge reward is ~sqrt(500) of the (now huge)
        // standard deviation, and stops at +-10.
        let mut more = raw.repeat(9);
        scaler.scale_rollout(&mut more, &vec![false; 450]);
        let mut big = vec![1e6];
        scaler.scale_rollout(&mut big, &[true]);
        assert_eq!(big, vec![REWARD_CLIP]);
        // The return restarts after an episode end: the scaler's running return is 0 again.
        assert_eq!(scaler.returns[0], 0.0);
    }

    #[test]
    fn streams_keep_their_own_returns_and_share_one_scale() {
        // Two streams, interleaved step by step: stream 1 is stream 0 doubled.
        let a: Vec<f64> = (0..40).map(|t| 0.1 + 0.05 * ((t * 3) % 7) as f64).collect();
        let mut both: Vec<f64> = a.iter().flat_map(|&x| [x, 2.0 * x]).collect();
        let ends: Vec<bool> = (0..40).map(|t| t == 39).collect();
        let mut scaler = RewardScaler::new(2, 0.9);
        scaler.scale_rollout(&mut both, &ends);
        // Each stream's return is its own: the doubled stream keeps its factor 2 after scaling.
        for t in 0..40 {
            assert!((both[2 * t + 1] - 2.0 * both[2 * t]).abs() < 1e-12, "step {t}");
        }
        // One scale for both: the statistics saw 80 returns, those of the two streams together.
        assert_eq!(scaler.stats.count, 80.0);
        let (mut g0, mut g1) = (0.0, 0.0);
        let rets: Vec<f64> = a
            .iter()
            .flat_map(|&x| {
                g0 = 0.9 * g0 + x;
                g1 = 0.9 * g1 + 2.0 * x;
                [g0, g1]
            })
            .collect();
        let mean = rets.iter().sum::<f64>() / 80.0;
        let sd = (rets.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 80.0).sqrt();
        assert!((both[0] - a[0] / sd).abs() < 1e-3 * both[0], "{} against {}", both[0], a[0] / sd);
        assert_eq!(scaler.returns, vec![0.0, 0.0]);
    }

    #[test]
    fn normalised_features_have_zero_mean_and_unit_variance() {
        let data: Vec<f64> = (0..200).map(|i| (i as f64 * 0.7).sin() * 5.0 + 3.0).collect();
        let mut rs = RunningMeanStd::new(2);
        rs.update(&data);
        let mut x: Vec<f32> = data.iter().map(|&v| v as f32).collect();
        rs.normalize(&mut x, 10.0);
        for f in 0..2 {
            let col: Vec<f64> = x.iter().skip(f).step_by(2).map(|&v| v as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!(mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4, "mean {mean} var {var}");
        }
    }

    #[test]
    fn checks_refuse_statistics_that_would_normalise_into_nan() {
        let good = RunningMeanStd::new(3);
        good.check(3).unwrap();
        assert!(good.check(2).unwrap_err().contains("for 2 features"));
        let broken: [fn(&mut RunningMeanStd); 3] =
            [|s| s.var[1] = -1.0, |s| s.mean[0] = f64::INFINITY, |s| s.count = f64::NAN];
        for break_it in broken {
            let mut s = good.clone();
            break_it(&mut s);
            assert!(s.check(3).is_err(), "{s:?}");
        }
        let scaler = RewardScaler::new(1, 0.99);
        scaler.check(0.99, 1).unwrap();
        assert!(scaler.check(0.9, 1).unwrap_err().contains("discount"));
        assert!(scaler.check(0.99, 2).unwrap_err().contains("1 returns for 2"));
    }
}
