//! Running statistics for the optional observation and reward normalisation (off by default).
//!
//! [`RunningMeanStd`] keeps a per-feature mean and variance over everything seen so far, merged
//! batch by batch with Chan et al.'s parallel update, in `f64` and in a fixed order (so the
//! statistics, like everything else, are bit-reproducible). [`RewardScaler`] divides rewards by the
//! running standard deviation of the discounted return, as in CleanRL's `NormalizeReward`.
//! The statistics are part of a checkpoint, so a resumed run normalises exactly as before.

use serde::{Deserialize, Serialize};

/// Per-feature running mean and variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
pub struct RewardScaler {
    /// The discount of the tracked return.
    pub gamma: f64,
    /// The running discounted return of each environment.
    pub returns: Vec<f64>,
    /// Statistics of those returns.
    pub stats: RunningMeanStd,
}

impl RewardScaler {
    /// A scaler for `envs` parallel environments.
    pub fn new(envs: usize, gamma: f64) -> Self {
        RewardScaler { gamma, returns: vec![0.0; envs], stats: RunningMeanStd::new(1) }
    }

    /// Scales one reward of environment `env`; `end` resets that environment's return afterwards.
    pub fn scale(&mut self, env: usize, reward: f64, end: bool) -> f64 {
        self.returns[env] = self.returns[env] * self.gamma + reward;
        self.stats.update(&[self.returns[env]]);
        if end {
            self.returns[env] = 0.0;
        }
        reward / (self.stats.var[0] + 1e-8).sqrt()
    }
}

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
}
