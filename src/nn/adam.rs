//! The Adam optimizer (Kingma & Ba, with bias correction, as `torch.optim.Adam`) and global
//! gradient-norm clipping (as `torch.nn.utils.clip_grad_norm_`).
//!
//! ```text
//! clip:  n = sqrt(sum over all parameters of |g|^2)   (in f64, in a fixed order, see grad_norm)
//!        if n > max: g *= max / (n + 1e-6)
//! Adam:  t += 1;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
//!        p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
//! ```
//!
//! Gradients are a `Vec<Tensor>` in store order ([`crate::nn::Bound::grads`]), so several
//! actors' gradients can be averaged in a fixed order before one step.
//!
//! Both run over flat slices in fixed-size blocks, in parallel for large parameters. The Adam
//! update and the clipping scale are elementwise, so blocking changes no bit; the norm's sum is
//! blocked the same way on any thread count, so it is deterministic too.

use rayon::prelude::*;

use crate::autodiff::kernels::{wide, wide_fn};
use crate::autodiff::{Real, Tensor};

use super::error::{NnError, Result};
use super::params::ParamStore;

/// Adam's settings and state.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam<T: Real> {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator offset.
    pub eps: f64,
    /// Steps taken.
    pub t: u64,
    /// First moments, one per parameter in store order.
    pub m: Vec<Tensor<T>>,
    /// Second moments, one per parameter in store order.
    pub v: Vec<Tensor<T>>,
}

impl<T: Real> Adam<T> {
    /// Adam for `store`'s parameters with learning rate `lr` and the usual betas
    /// (0.9, 0.999) and eps 1e-8; moments start at zero.
    pub fn new(store: &ParamStore<T>, lr: f64) -> Self {
        let zeros = || store.values().iter().map(|p| Tensor::zeros(p.raw_dim())).collect();
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: zeros(), v: zeros() }
    }

    /// One update of every parameter with `grads` (store order, same shapes).
    pub fn step(&mut self, store: &mut ParamStore<T>, grads: &[Tensor<T>]) -> Result<()> {
        if grads.len() != store.len() || self.m.len() != store.len() {
            return Err(NnError::Param {
                name: "<all>".into(),
                reason: format!("{} gradients / {} moments for {} parameters", grads.len(), self.m.len(), store.len()),
            });
        }
        for ((name, p), g) in store.iter().zip(grads) {
            if p.shape() != g.shape() {
                return Err(NnError::Param {
                    name: name.into(),
                    reason: format!("gradient shape {:?}, parameter shape {:?}", g.shape(), p.shape()),
                });
            }
        }
        self.t += 1;
        let t = self.t as i32;
        let (b1, b2) = (T::c(self.beta1), T::c(self.beta2));
        let step = T::c(self.lr / (1.0 - self.beta1.powi(t)));
        let bc2 = T::c((1.0 - self.beta2.powi(t)).sqrt());
        let c = Coeffs { b1, b2, step, bc2, eps: T::c(self.eps) };
        let update = |p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]| adam_update(p, g, m, v, c);
        for (((p, g), m), v) in store.values_mut().iter_mut().zip(grads).zip(&mut self.m).zip(&mut self.v) {
            let (p, g, m, v) = (flat_mut(p), flat(g), flat_mut(m), flat_mut(v));
            if p.len() <= BLOCK {
                update(p, g, m, v);
            } else {
                p.par_chunks_mut(BLOCK)
                    .zip(g.par_chunks(BLOCK))
                    .zip(m.par_chunks_mut(BLOCK).zip(v.par_chunks_mut(BLOCK)))
                    .for_each(|((p, g), (m, v))| update(p, g, m, v));
            }
        }
        Ok(())
    }
}

/// One step's constants: the moment decays, the bias-corrected step size `lr / (1 - beta1^t)`,
/// `sqrt(1 - beta2^t)` and epsilon.
#[derive(Clone, Copy)]
struct Coeffs<T> {
    b1: T,
    b2: T,
    step: T,
    bc2: T,
    eps: T,
}

wide_fn! {
    /// Adam on one block: the moments, then `p -= step m / (sqrt(v) / bc2 + eps)`, element by element.
    fn adam_update<T: Real>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], c: Coeffs<T>) {
        let one = T::one();
        for i in 0..p.len() {
            m[i] = c.b1 * m[i] + (one - c.b1) * g[i];
            v[i] = c.b2 * v[i] + (one - c.b2) * g[i] * g[i];
            p[i] -= c.step * m[i] / (v[i].sqrt() / c.bc2 + c.eps);
        }
    }
}

/// Elements per block of the parallel loops (a constant, so the norm's summation order never
/// depends on the thread count).
const BLOCK: usize = 1 << 14;

/// A parameter-shaped array's elements (always row-major here: the store, the tape's
/// gradients and the moments all are).
fn flat<T: Real>(t: &Tensor<T>) -> &[T] {
    t.as_slice().expect("parameters, gradients and moments are row-major")
}

fn flat_mut<T: Real>(t: &mut Tensor<T>) -> &mut [T] {
    t.as_slice_mut().expect("parameters, gradients and moments are row-major")
}

/// `sum x^2` of one block in f64, with eight interleaved partial sums (so the adds do not form
/// one chain of dependent operations) combined in a fixed order.
fn block_sum_squares<T: Real>(x: &[T]) -> f64 {
    wide(|| {
        let mut acc = [0.0f64; 8];
        let mut lanes = x.chunks_exact(8);
        for c in &mut lanes {
            for l in 0..8 {
                acc[l] += c[l].f64() * c[l].f64();
            }
        }
        let tail: f64 = lanes.remainder().iter().map(|&v| v.f64() * v.f64()).sum();
        (((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))) + tail
    })
}

/// The global L2 norm of all gradients, in f64: each gradient is cut into blocks of 16,384
/// elements, each block is summed with eight interleaved partial sums (blocks in parallel), and
/// the block sums are added in store and block order.
pub fn grad_norm<T: Real>(grads: &[Tensor<T>]) -> f64 {
    let mut total = 0.0;
    for g in grads {
        let g = flat(g);
        if g.len() <= BLOCK {
            total += block_sum_squares(g);
        } else {
            let blocks: Vec<f64> = g.par_chunks(BLOCK).map(block_sum_squares).collect();
            total += blocks.iter().sum::<f64>();
        }
    }
    total.sqrt()
}

/// Scales all gradients so their global norm is at most `max_norm`; returns the norm before
/// clipping.
pub fn clip_grad_norm<T: Real>(grads: &mut [Tensor<T>], max_norm: f64) -> f64 {
    let total = grad_norm(grads);
    let coef = max_norm / (total + 1e-6);
    if coef < 1.0 {
        let c = T::c(coef);
        for g in grads.iter_mut() {
            flat_mut(g).par_chunks_mut(BLOCK).for_each(|b| wide(|| b.iter_mut().for_each(|x| *x *= c)));
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store(vals: &[f64]) -> ParamStore<f64> {
        let mut s = ParamStore::new();
        s.add("p", Tensor::from_shape_vec(vec![vals.len()], vals.to_vec()).unwrap()).unwrap();
        s
    }

    #[test]
    fn first_step_matches_the_hand_computed_update() {
        // After one step m_hat = g and v_hat = g^2, so p1 = p0 - lr g / (|g| + eps).
        let mut s = store(&[1.0, -2.0, 0.5]);
        let g = [0.3, -4.0, 1e-3];
        let mut adam = Adam::new(&s, 0.1);
        adam.step(&mut s, &[Tensor::from_shape_vec(vec![3], g.to_vec()).unwrap()]).unwrap();
        let p0 = [1.0, -2.0, 0.5];
        for i in 0..3 {
            let want = p0[i] - 0.1 * g[i] / (g[i].abs() + 1e-8);
            assert!((s.values()[0][i] - want).abs() < 1e-12, "{i}: {} vs {want}", s.values()[0][i]);
        }
        assert_eq!(adam.t, 1);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        // f(p) = sum c_i (p_i - target_i)^2 with very different curvatures.
        let (target, c) = ([3.0, -1.0, 0.25], [1.0, 50.0, 0.1]);
        let mut s = store(&[0.0, 0.0, 0.0]);
        let mut adam = Adam::new(&s, 0.05);
        for _ in 0..3000 {
            let p = &s.values()[0];
            let g: Vec<f64> = (0..3).map(|i| 2.0 * c[i] * (p[i] - target[i])).collect();
            adam.step(&mut s, &[Tensor::from_shape_vec(vec![3], g).unwrap()]).unwrap();
        }
        for (p, t) in s.values()[0].iter().zip(target) {
            assert!((p - t).abs() < 1e-3, "{:?}", s.values()[0]);
        }
    }

    #[test]
    fn mismatched_gradients_are_errors_naming_the_parameter() {
        let mut s = store(&[0.0, 0.0]);
        let mut adam = Adam::new(&s, 0.1);
        let err = adam.step(&mut s, &[Tensor::zeros(vec![3])]).unwrap_err();
        assert!(err.to_string().contains("\"p\""), "{err}");
        assert!(adam.step(&mut s, &[]).is_err());
        assert_eq!(adam.t, 0, "a refused step changes nothing");
    }

    #[test]
    fn clipping_scales_to_the_max_norm_only_when_above() {
        let mut g = vec![Tensor::from_shape_vec(vec![2], vec![3.0, 0.0]).unwrap(), Tensor::from_elem(vec![1], 4.0)];
        let n = clip_grad_norm(&mut g, 10.0);
        assert_eq!((n, g[0][0], g[1][0]), (5.0, 3.0, 4.0), "below the max: unchanged");
        let n = clip_grad_norm(&mut g, 1.0);
        assert_eq!(n, 5.0);
        assert!((grad_norm(&g) - 1.0).abs() < 1e-6);
        assert!((g[0][0] / g[1][0] - 0.75f64).abs() < 1e-12, "direction kept");
    }

    #[test]
    fn the_blocked_norm_is_the_norm_and_the_same_on_any_thread_count() {
        let big: Vec<f32> = (0..50_001).map(|i| ((i * 37 % 101) as f32 - 50.0) * 1e-3).collect();
        let grads = vec![
            Tensor::from_shape_vec(vec![3], vec![3.0f32, -4.0, 0.5]).unwrap(),
            Tensor::from_shape_vec(vec![big.len()], big.clone()).unwrap(),
        ];
        let want = (big.iter().chain(&[3.0, -4.0, 0.5]).map(|&x| x as f64 * x as f64).sum::<f64>()).sqrt();
        let on = |threads| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| grad_norm(&grads))
        };
        let (one, two) = (on(1), on(2));
        assert!((one - want).abs() < 1e-12 * want, "{one} vs {want}");
        assert_eq!(one.to_bits(), two.to_bits());
    }
}
