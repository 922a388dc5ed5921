//! Summary statistics of a sample: mean, sample standard deviation and the half-width of the
//! two-sided 95% confidence interval of the mean from Student's t distribution.

use serde::{Deserialize, Serialize};

/// t_{0.975, df} for df = 1..=30 (standard tables).
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// The 0.975 quantile of Student's t with `df` degrees of freedom (`df >= 1`): the table up to
/// 30, then the Cornish-Fisher expansion around the normal quantile (error below 1e-3).
pub fn t_975(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T975[df - 1],
        _ => {
            let z: f64 = 1.959_963_985;
            let n = df as f64;
            z + (z.powi(3) + z) / (4.0 * n) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
        }
    }
}

/// Mean and 95% confidence interval of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    /// Sample size.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (n - 1 in the denominator); `None` for n < 2.
    pub std: Option<f64>,
    /// Half-width of the 95% CI of the mean, `t_{0.975,n-1} s / sqrt(n)`; `None` for n < 2.
    pub ci95: Option<f64>,
}

impl Summary {
    /// Summarises `xs` (empty gives n = 0 and a NaN mean).
    pub fn of(xs: &[f64]) -> Self {
        let n = xs.len();
        let mean = xs.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Summary { n, mean, std: None, ci95: None };
        }
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        Summary { n, mean, std: Some(std), ci95: Some(t_975(n - 1) * std / (n as f64).sqrt()) }
    }

    /// `mean ± ci` with `digits` decimals (`mean (n=1)` without an interval).
    pub fn display(&self, digits: usize) -> String {
        match self.ci95 {
            Some(ci) => format!("{:.digits$} ± {:.digits$}", self.mean, ci),
            None => format!("{:.digits$} (n={})", self.mean, self.n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_matches_a_hand_computation() {
        // mean 2, s = 1, n = 3: ci = 4.303 / sqrt(3).
        let s = Summary::of(&[1.0, 2.0, 3.0]);
        assert_eq!((s.n, s.mean, s.std), (3, 2.0, Some(1.0)));
        assert!((s.ci95.unwrap() - 4.303 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(Summary::of(&[5.0]).ci95, None);
        assert_eq!(Summary::of(&[1.0, 2.0, 3.0]).display(2), "2.00 ± 2.48");
    }

    #[test]
    fn t_quantile_expansion_joins_the_table() {
        // t_{0.975} for 40 and 120 df from tables: 2.021, 1.980.
        assert!((t_975(40) - 2.021).abs() < 1e-3);
        assert!((t_975(120) - 1.980).abs() < 1e-3);
        assert!(t_975(31) < t_975(30));
    }
}
