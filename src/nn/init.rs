//! Seeded parameter initialisation: orthogonal matrices (as in PPO implementations) and
//! small Gaussian vectors.
//!
//! Orthogonal init of a `rows x cols` matrix: draw a Gaussian matrix of the *tall* orientation
//! (`max x min`), orthonormalise its columns by modified Gram-Schmidt (twice, so the columns stay
//! orthogonal to rounding in f64), transpose back if the matrix is wide, and scale by `gain`.
//! Gram-Schmidt yields the QR factor whose `R` has a positive diagonal, which is exactly the
//! sign correction `Q diag(sign(diag R))` of a Householder QR: the result is Haar-distributed.
//! So `W^T W = gain^2 I` (square or tall) or `W W^T = gain^2 I` (wide).
//!
//! Every number comes from one `ChaCha8Rng` consumed in parameter registration order: the same
//! seed gives the same bits on every machine.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::autodiff::{Real, Tensor};

/// Gain for hidden layers followed by ReLU/tanh.
pub const GAIN_HIDDEN: f64 = std::f64::consts::SQRT_2;
/// Gain of the actor's output layer (a near-zero initial mean).
pub const GAIN_ACTOR_OUT: f64 = 0.01;
/// Gain of the critic's output layer, and of projections not followed by a nonlinearity.
pub const GAIN_LINEAR: f64 = 1.0;

/// A seeded source of initial parameter values (in `f64`; layers convert).
pub struct Init {
    rng: ChaCha8Rng,
}

impl Init {
    /// An initialiser with a fixed seed.
    pub fn new(seed: u64) -> Self {
        Init { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// The underlying generator (for callers that draw other seeded values).
    pub fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    /// One standard normal draw.
    pub fn gaussian(&mut self) -> f64 {
        gaussian(&mut self.rng)
    }

    /// `n` draws from `N(0, std^2)`.
    pub fn normal(&mut self, n: usize, std: f64) -> Vec<f64> {
        (0..n).map(|_| std * self.gaussian()).collect()
    }

    /// A row-major `rows x cols` orthogonal matrix scaled by `gain` (see the module docs).
    pub fn orthogonal(&mut self, rows: usize, cols: usize, gain: f64) -> Vec<f64> {
        let (tall, short) = (rows.max(cols), rows.min(cols));
        // Columns of the tall matrix, each contiguous.
        let mut q: Vec<Vec<f64>> = (0..short).map(|_| self.normal(tall, 1.0)).collect();
        for j in 0..short {
            for _pass in 0..2 {
                for i in 0..j {
                    let (done, rest) = q.split_at_mut(j);
                    let dot: f64 = done[i].iter().zip(&rest[0]).map(|(a, b)| a * b).sum();
                    rest[0].iter_mut().zip(&done[i]).for_each(|(x, qi)| *x -= dot * qi);
                }
            }
            let norm = q[j].iter().map(|x| x * x).sum::<f64>().sqrt();
            q[j].iter_mut().for_each(|x| *x /= norm);
        }
        let mut out = vec![0.0; rows * cols];
        for (j, col) in q.iter().enumerate() {
            for (i, &v) in col.iter().enumerate() {
                // Tall: column j of the matrix. Wide: row j (the transpose).
                let at = if rows >= cols { i * cols + j } else { j * cols + i };
                out[at] = gain * v;
            }
        }
        out
    }
}

/// A tensor of `shape` from row-major `f64` values (rounded to `T`).
pub fn tensor<T: Real>(shape: &[usize], data: &[f64]) -> Tensor<T> {
    Tensor::from_shape_vec(shape.to_vec(), data.iter().map(|&x| T::c(x)).collect())
        .expect("internal: initial values match their shape")
}

/// A standard normal draw by the Box-Muller transform (rand_distr is not a dependency).
pub fn gaussian<R: Rng>(rng: &mut R) -> f64 {
    // 1 - u lies in (0, 1], so the log is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// max |A^T A - g^2 I| for a row-major `rows x cols` matrix, over its columns
    /// (`by_columns`) or its rows.
    fn gram_error(a: &[f64], rows: usize, cols: usize, gain: f64, by_columns: bool) -> f64 {
        let (n, len) = if by_columns { (cols, rows) } else { (rows, cols) };
        let at = |v: usize, k: usize| if by_columns { a[k * cols + v] } else { a[v * cols + k] };
        let mut worst = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                let dot: f64 = (0..len).map(|k| at(i, k) * at(j, k)).sum();
                let want = if i == j { gain * gain } else { 0.0 };
                worst = worst.max((dot - want).abs());
            }
        }
        worst
    }

    #[test]
    fn orthogonal_matrices_have_orthonormal_columns_or_rows_times_gain() {
        let mut init = Init::new(3);
        for (rows, cols, gain) in [(16, 16, GAIN_HIDDEN), (40, 7, 1.0), (5, 33, 0.01), (200, 64, 2.0)] {
            let w = init.orthogonal(rows, cols, gain);
            let tall = rows >= cols;
            let err = gram_error(&w, rows, cols, gain, tall);
            assert!(err < 1e-12 * gain * gain.max(1.0), "{rows}x{cols}: {err}");
            // The other Gram matrix is *not* the identity unless square: the test can tell.
            if rows != cols {
                assert!(gram_error(&w, rows, cols, gain, !tall) > 0.1 * gain * gain);
            }
        }
    }

    #[test]
    fn same_seed_same_bits_other_seed_other_values() {
        let a = Init::new(9).orthogonal(8, 5, 1.0);
        assert_eq!(a, Init::new(9).orthogonal(8, 5, 1.0));
        assert_ne!(a, Init::new(10).orthogonal(8, 5, 1.0));
    }

    #[test]
    fn gaussian_draws_have_unit_moments() {
        let x = Init::new(1).normal(20000, 1.0);
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }
}
