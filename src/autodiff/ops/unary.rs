//! Elementwise functions of one tensor: `y = f(x)`, so `dx += g * f'(x)`.
//!
//! Two versions of every kind, side by side:
//! - **the definition**, [`UnaryKind::value`] and [`UnaryKind::derivative`]: `f(x)` and `f'(x)`
//!   for one number, written from `x` alone with libm's functions. Read these to learn the op.
//! - **the fast loops**, `forward_kernel` and `backward_kernel`: the kind is matched once, then a
//!   monomorphised loop runs over the whole tensor (so it vectorises); `f32` uses the
//!   vectorisable `exp`/`tanh` of [`Real`], and the derivative is taken from the output `y`
//!   where that is cheaper (exp, sqrt, tanh, sigmoid, elu). A test checks the loops against the
//!   definition for every kind, in `f64` to 1e-12 and in `f32` to a few ulp.
//!
//! The derivatives of tanh (`1 - y^2`) and ReLU (`[x > 0]`), read back after `backward`:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![3], vec![-1.0, 0.0, 0.5]).unwrap());
//! let y = t.tanh(x);
//! let r = t.relu(x);
//! let both = t.add(y, r).unwrap();
//! let s = t.sum_all(both);
//! t.backward(s).unwrap();
//! let g = t.grad(x).unwrap();
//! for (i, (&xi, relu_slope)) in [-1.0f64, 0.0, 0.5].iter().zip([0.0, 0.0, 1.0]).enumerate() {
//!     assert!((g[i] - (1.0 - xi.tanh().powi(2) + relu_slope)).abs() < 1e-12);
//! }
//! ```

use crate::autodiff::kernels::{map1, map2, map3};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

/// An elementwise function of one input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnaryKind<T> {
    /// `y = -x`, `dy/dx = -1`.
    Neg,
    /// `y = x + c`, `dy/dx = 1`.
    AddScalar(T),
    /// `y = c x`, `dy/dx = c`.
    MulScalar(T),
    /// `y = e^x`, `dy/dx = y`.
    Exp,
    /// `y = ln x`, `dy/dx = 1/x`.
    Log,
    /// `y = sqrt x`, `dy/dx = 1 / (2 y)`.
    Sqrt,
    /// `y = x^2`, `dy/dx = 2x`.
    Square,
    /// `y = tanh x`, `dy/dx = 1 - y^2`.
    Tanh,
    /// `y = 1 / (1 + e^-x)`, `dy/dx = y (1 - y)`.
    Sigmoid,
    /// `y = max(x, 0)`, `dy/dx = [x > 0]`.
    Relu,
    /// `y = x` if `x > 0` else `slope x`; `dy/dx = 1` or `slope`.
    LeakyRelu(T),
    /// `y = x` if `x > 0` else `alpha (e^x - 1)`; `dy/dx = 1` or `y + alpha`.
    Elu(T),
    /// `y = min(max(x, lo), hi)`; `dy/dx = [lo < x < hi]`.
    Clamp(T, T),
}

impl<T: Real> UnaryKind<T> {
    /// The definition: `f(x)` for one number (libm's `exp` and `tanh`; the fast loops may use
    /// [`Real::exp_fast`] and [`Real::tanh_fast`]).
    ///
    /// ```
    /// use mmdegat::autodiff::ops::unary::UnaryKind;
    /// assert_eq!(UnaryKind::Clamp(-1.0, 1.0).value(3.0f64), 1.0);
    /// assert!((UnaryKind::<f64>::Sigmoid.value(0.0) - 0.5).abs() < 1e-15);
    /// ```
    pub fn value(self, x: T) -> T {
        let (zero, one) = (T::zero(), T::one());
        match self {
            UnaryKind::Neg => -x,
            UnaryKind::AddScalar(c) => x + c,
            UnaryKind::MulScalar(c) => c * x,
            UnaryKind::Exp => x.exp(),
            UnaryKind::Log => x.ln(),
            UnaryKind::Sqrt => x.sqrt(),
            UnaryKind::Square => x * x,
            UnaryKind::Tanh => x.tanh(),
            UnaryKind::Sigmoid => one / (one + (-x).exp()),
            UnaryKind::Relu => x.max(zero),
            UnaryKind::LeakyRelu(s) => {
                if x > zero {
                    x
                } else {
                    s * x
                }
            }
            UnaryKind::Elu(a) => {
                if x > zero {
                    x
                } else {
                    a * x.exp_m1()
                }
            }
            UnaryKind::Clamp(lo, hi) => x.max(lo).min(hi),
        }
    }

    /// The definition of the derivative: `f'(x)` for one number, from `x` alone. At a kink
    /// (ReLU and its relatives at 0, clamp at its bounds) it takes the one-sided value the
    /// fast loops use: the slope of the flat side.
    ///
    /// ```
    /// use mmdegat::autodiff::ops::unary::UnaryKind;
    /// let x = 0.3f64;
    /// assert!((UnaryKind::Tanh.derivative(x) - (1.0 - x.tanh().powi(2))).abs() < 1e-15);
    /// assert_eq!(UnaryKind::Relu.derivative(0.0f64), 0.0);
    /// ```
    pub fn derivative(self, x: T) -> T {
        let (zero, one) = (T::zero(), T::one());
        match self {
            UnaryKind::Neg => -one,
            UnaryKind::AddScalar(_) => one,
            UnaryKind::MulScalar(c) => c,
            UnaryKind::Exp => x.exp(),
            UnaryKind::Log => one / x,
            UnaryKind::Sqrt => one / (T::c(2.0) * x.sqrt()),
            UnaryKind::Square => T::c(2.0) * x,
            UnaryKind::Tanh => one - x.tanh() * x.tanh(),
            UnaryKind::Sigmoid => {
                let y = self.value(x);
                y * (one - y)
            }
            UnaryKind::Relu => {
                if x > zero {
                    one
                } else {
                    zero
                }
            }
            UnaryKind::LeakyRelu(s) => {
                if x > zero {
                    one
                } else {
                    s
                }
            }
            UnaryKind::Elu(a) => {
                if x > zero {
                    one
                } else {
                    a * x.exp()
                }
            }
            UnaryKind::Clamp(lo, hi) => {
                if x > lo && x < hi {
                    one
                } else {
                    zero
                }
            }
        }
    }
}

impl<T> UnaryKind<T> {
    /// The op's name, as the profiler shows it.
    pub(crate) fn name(&self) -> &'static str {
        match self {
            UnaryKind::Neg => "neg",
            UnaryKind::AddScalar(_) => "add_scalar",
            UnaryKind::MulScalar(_) => "mul_scalar",
            UnaryKind::Exp => "exp",
            UnaryKind::Log => "log",
            UnaryKind::Sqrt => "sqrt",
            UnaryKind::Square => "square",
            UnaryKind::Tanh => "tanh",
            UnaryKind::Sigmoid => "sigmoid",
            UnaryKind::Relu => "relu",
            UnaryKind::LeakyRelu(_) => "leaky_relu",
            UnaryKind::Elu(_) => "elu",
            UnaryKind::Clamp(..) => "clamp",
        }
    }
}

/// `y = f(x)` for one kind: the kind is matched once, then a monomorphised loop runs.
fn forward_kernel<T: Real>(kind: UnaryKind<T>, x: &[T], y: &mut [T]) {
    let zero = T::zero();
    match kind {
        UnaryKind::Neg => map1(x, y, |v| -v),
        UnaryKind::AddScalar(c) => map1(x, y, move |v| v + c),
        UnaryKind::MulScalar(c) => map1(x, y, move |v| v * c),
        UnaryKind::Exp => map1(x, y, |v| v.exp_fast()),
        UnaryKind::Log => map1(x, y, |v| v.ln()),
        UnaryKind::Sqrt => map1(x, y, |v| v.sqrt()),
        UnaryKind::Square => map1(x, y, |v| v * v),
        UnaryKind::Tanh => map1(x, y, |v| v.tanh_fast()),
        UnaryKind::Sigmoid => map1(x, y, |v| T::one() / (T::one() + (-v).exp_fast())),
        UnaryKind::Relu => map1(x, y, move |v| if v > zero { v } else { zero }),
        UnaryKind::LeakyRelu(s) => map1(x, y, move |v| if v > zero { v } else { s * v }),
        // exp(v) - 1 rather than exp_m1: several times faster, and its absolute error (~1 ulp of 1)
        // is far below f32 training noise.
        // Both branches are computed and one selected, so the loop vectorises.
        UnaryKind::Elu(a) => map1(x, y, move |v| {
            let neg = a * (v.min(zero).exp_fast() - T::one());
            if v > zero {
                v
            } else {
                neg
            }
        }),
        UnaryKind::Clamp(lo, hi) => map1(x, y, move |v| v.max(lo).min(hi)),
    }
}

/// `dx = g * f'(x)`, with `f'` written from `x` or from the output `y`, whichever is cheaper.
fn backward_kernel<T: Real>(kind: UnaryKind<T>, x: &[T], y: &[T], g: &[T], dx: &mut [T]) {
    let (zero, one) = (T::zero(), T::one());
    match kind {
        UnaryKind::Neg => map1(g, dx, |gv| -gv),
        UnaryKind::AddScalar(_) => dx.copy_from_slice(g),
        UnaryKind::MulScalar(c) => map1(g, dx, move |gv| gv * c),
        UnaryKind::Exp => map2(y, g, dx, |yv, gv| gv * yv),
        UnaryKind::Log => map2(x, g, dx, |xv, gv| gv / xv),
        UnaryKind::Sqrt => map2(y, g, dx, |yv, gv| gv / (yv + yv)),
        UnaryKind::Square => map2(x, g, dx, |xv, gv| gv * (xv + xv)),
        UnaryKind::Tanh => map2(y, g, dx, move |yv, gv| gv * (one - yv * yv)),
        UnaryKind::Sigmoid => map2(y, g, dx, move |yv, gv| gv * yv * (one - yv)),
        UnaryKind::Relu => map2(x, g, dx, move |xv, gv| if xv > zero { gv } else { zero }),
        UnaryKind::LeakyRelu(s) => map2(x, g, dx, move |xv, gv| if xv > zero { gv } else { gv * s }),
        UnaryKind::Elu(a) => map3(x, y, g, dx, move |xv, yv, gv| if xv > zero { gv } else { gv * (yv + a) }),
        UnaryKind::Clamp(lo, hi) => map2(x, g, dx, move |xv, gv| if xv > lo && xv < hi { gv } else { zero }),
    }
}

/// A recorded elementwise function: backward reads `x` and the output `y`.
pub(crate) struct Unary<T> {
    x: Var,
    kind: UnaryKind<T>,
}

impl<T: Real> Backward<T> for Unary<T> {
    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    /// `dx += g * f'(x, y)`.
    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let (x, kind) = (self.x, &self.kind);
        let mut dx = acc.overwritten(g.shape());
        let xs = acc.value(x).flat();
        let (ys, gs) = (y.flat(), g.flat());
        backward_kernel(*kind, xs, ys, gs, dx.flat_mut());
        acc.add(x, dx);
    }
}

impl<T: Real> Tape<T> {
    fn unary(&mut self, x: Var, kind: UnaryKind<T>) -> Var {
        let mut y = self.overwritten(self.shape(x).to_vec().as_slice());
        forward_kernel(kind, self.value(x).flat(), y.flat_mut());
        self.push(y, &[x], Unary { x, kind })
    }

    /// `-x`.
    pub fn neg(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Neg)
    }
    /// `x + c`.
    pub fn add_scalar(&mut self, x: Var, c: T) -> Var {
        self.unary(x, UnaryKind::AddScalar(c))
    }
    /// `c x`.
    pub fn mul_scalar(&mut self, x: Var, c: T) -> Var {
        self.unary(x, UnaryKind::MulScalar(c))
    }
    /// `e^x`.
    pub fn exp(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Exp)
    }
    /// Natural logarithm.
    pub fn log(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Log)
    }
    /// Square root.
    pub fn sqrt(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Sqrt)
    }
    /// `x^2`.
    pub fn square(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Square)
    }
    /// Hyperbolic tangent.
    pub fn tanh(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Tanh)
    }
    /// Logistic sigmoid.
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Sigmoid)
    }
    /// `max(x, 0)`.
    pub fn relu(&mut self, x: Var) -> Var {
        self.unary(x, UnaryKind::Relu)
    }
    /// Leaky ReLU with negative `slope` (0.2 in GATv2 attention scores).
    pub fn leaky_relu(&mut self, x: Var, slope: T) -> Var {
        self.unary(x, UnaryKind::LeakyRelu(slope))
    }
    /// ELU with scale `alpha` (1.0 in the DEGAT layers).
    pub fn elu(&mut self, x: Var, alpha: T) -> Var {
        self.unary(x, UnaryKind::Elu(alpha))
    }
    /// Clamp into `[lo, hi]` (gradient zero outside, as in PPO's ratio clipping).
    pub fn clamp(&mut self, x: Var, lo: T, hi: T) -> Var {
        self.unary(x, UnaryKind::Clamp(lo, hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    /// Every kind once, with the constants the layers use.
    fn kinds<T: Real>() -> Vec<UnaryKind<T>> {
        use UnaryKind::*;
        let c = T::c;
        vec![
            Neg,
            AddScalar(c(0.7)),
            MulScalar(c(-1.3)),
            Exp,
            Log,
            Sqrt,
            Square,
            Tanh,
            Sigmoid,
            Relu,
            LeakyRelu(c(0.2)),
            Elu(c(1.0)),
            Clamp(c(-0.5), c(0.8)),
        ]
    }

    /// The fast loops against the definition on 2 000 inputs per kind, kinks included
    /// (0 and the clamp bounds), positive inputs for log and sqrt. Returns the largest error
    /// relative to `1 + |reference|`, of the values and of `g f'(x)`.
    fn worst<T: Real>() -> f64 {
        let mut gen = Gen::new(11);
        let mut worst = 0.0f64;
        for kind in kinds::<T>() {
            let positive = matches!(kind, UnaryKind::Log | UnaryKind::Sqrt);
            let (lo, hi) = if positive { (1e-3, 6.0) } else { (-6.0, 6.0) };
            let mut x: Vec<T> = gen.uniform(&[2000], lo, hi).iter().map(|&v| T::c(v)).collect();
            if !positive {
                x[..4].copy_from_slice(&[T::zero(), T::c(-0.5), T::c(0.8), -T::zero()]);
            }
            let g: Vec<T> = gen.uniform(&[2000], -2.0, 2.0).iter().map(|&v| T::c(v)).collect();
            let mut y = vec![T::zero(); x.len()];
            forward_kernel(kind, &x, &mut y);
            let mut dx = vec![T::zero(); x.len()];
            backward_kernel(kind, &x, &y, &g, &mut dx);
            for i in 0..x.len() {
                let (v, d) = (kind.value(x[i]).f64(), (g[i] * kind.derivative(x[i])).f64());
                let err_v = (y[i].f64() - v).abs() / (1.0 + v.abs());
                let err_d = (dx[i].f64() - d).abs() / (1.0 + d.abs());
                assert!(err_v.is_finite() && err_d.is_finite(), "{} at {}", kind.name(), x[i]);
                worst = worst.max(err_v).max(err_d);
            }
        }
        worst
    }

    #[test]
    fn the_fast_loops_compute_the_definition_for_every_kind() {
        // f64: the same libm functions, so only the order of a few operations differs.
        let w64 = worst::<f64>();
        assert!(w64 < 1e-12, "f64: {w64}");
        // f32: the polynomial exp and the exp-built tanh are within a few ulp of libm.
        let w32 = worst::<f32>();
        assert!(w32 < 1e-5, "f32: {w32}");
    }
}
