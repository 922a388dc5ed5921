//! The diagonal Gaussian policy's sampling outside the tape (rollouts and evaluation):
//! `a = mu + sigma * eps`, `eps ~ N(0, I)` drawn by the Box-Muller transform from a seeded
//! ChaCha stream (portable and stable: the same bits on every platform and crate version).
//!
//! The log-density `log pi(a) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i -
//! log(2 pi) / 2 ]` is written once, on the tape ([`crate::nn::heads::gaussian_log_prob`]): the
//! rollouts and the PPO loss both take it from there.

use rand::Rng;

/// One standard normal draw (Box-Muller; uses two uniforms, discards the second normal so each
/// draw consumes a fixed amount of the stream).
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]: ln is finite
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Samples an action from `N(mu, exp(log_std)^2)`.
pub fn sample(mu: &[f32], log_std: &[f32], rng: &mut impl Rng) -> Vec<f32> {
    mu.iter().zip(log_std).map(|(&m, &ls)| (m as f64 + (ls as f64).exp() * standard_normal(rng)) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn samples_have_the_requested_mean_and_spread() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mu, ls) = ([0.5f32, -1.0], [(0.2f32).ln(), (2.0f32).ln()]);
        let n = 20_000;
        let draws: Vec<Vec<f32>> = (0..n).map(|_| sample(&mu, &ls, &mut rng)).collect();
        for d in 0..2 {
            let xs: Vec<f64> = draws.iter().map(|a| a[d] as f64).collect();
            let mean = xs.iter().sum::<f64>() / n as f64;
            let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
            let want_sd = (ls[d] as f64).exp();
            // 5 standard errors of the mean / of the sd.
            assert!((mean - mu[d] as f64).abs() < 5.0 * want_sd / (n as f64).sqrt(), "mean {mean}");
            assert!((sd - want_sd).abs() < 5.0 * want_sd / (2.0 * n as f64).sqrt(), "sd {sd}");
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_actions() {
        let draw = |seed| sample(&[0.0; 8], &[0.0; 8], &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
    }
}
