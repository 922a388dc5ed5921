//! Elementwise functions of one tensor: `y = f(x)`, so `dx += g * f'(x)`.
//!
//! Each function is one unit, a type implementing [`UnaryOp`], that holds everything about it:
//! its name, **the definition** ([`UnaryOp::f`] and [`UnaryOp::df`]: `f(x)` and `f'(x)` for one
//! number, from `x` alone with libm's functions; read these to learn the op) and **its fast
//! forms** where they differ ([`UnaryOp::fast_f`], e.g. the vectorisable `exp` of [`Real`] for
//! `f32`, and [`UnaryOp::fast_grad`], `g f'(x)` written from the output `y` where that is
//! cheaper: exp, sqrt, tanh, sigmoid, elu). Two generic loops apply any unit to a whole tensor
//! (the forward and the backward, monomorphised per op, so they vectorise), and one recorded op
//! (`Unary`) puts any unit on the tape. Adding a function is one unit, a one-line tape method,
//! its gradient-check entry in `checks.rs` and its line in this file's test, which checks every
//! unit's fast forms against its definition, in `f64` to 1e-12 and in `f32` to a few ulp.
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

/// What an op's fast gradient reads besides the output gradient `g`: only those arrays are
/// passed through the backward loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reads {
    /// `g` alone (a constant derivative).
    G,
    /// The input `x`.
    X,
    /// The output `y`.
    Y,
    /// Both `x` and `y`.
    XY,
}

/// One elementwise function of one input, kept as a unit: its name, its definition and its fast
/// forms.
///
/// ```
/// use mmdegat::autodiff::ops::unary::{Clamp, Sigmoid, UnaryOp};
/// assert_eq!(Clamp(-1.0, 1.0).f(3.0f64), 1.0);
/// assert!((Sigmoid.f(0.0f64) - 0.5).abs() < 1e-15);
/// ```
pub trait UnaryOp<T: Real>: Copy + Send + Sync + 'static {
    /// The op's name, as the profiler and the gradient checks show it (its tape method's name).
    const NAME: &'static str;
    /// What [`UnaryOp::fast_grad`] reads.
    const READS: Reads;
    /// The definition: `f(x)` for one number (libm's `exp` and `tanh`).
    fn f(self, x: T) -> T;
    /// The definition of the derivative: `f'(x)` for one number, from `x` alone. At a kink
    /// (ReLU and its relatives at 0, clamp at its bounds) it takes the one-sided value the fast
    /// form uses: the slope of the flat side.
    fn df(self, x: T) -> T;
    /// `f(x)` as the forward loop computes it; the definition unless a faster form exists.
    fn fast_f(self, x: T) -> T {
        self.f(x)
    }
    /// `g f'(x)` as the backward loop computes it, from `x`, the output `y = fast_f(x)` or both
    /// ([`UnaryOp::READS`] says which; the others are passed as 0).
    fn fast_grad(self, x: T, y: T, g: T) -> T;
}

/// `y = -x`, `dy/dx = -1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neg;

impl<T: Real> UnaryOp<T> for Neg {
    const NAME: &'static str = "neg";
    const READS: Reads = Reads::G;
    fn f(self, x: T) -> T {
        -x
    }
    fn df(self, _x: T) -> T {
        -T::one()
    }
    fn fast_grad(self, _x: T, _y: T, g: T) -> T {
        -g
    }
}

/// `y = x + c`, `dy/dx = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AddScalar<T>(pub T);

impl<T: Real> UnaryOp<T> for AddScalar<T> {
    const NAME: &'static str = "add_scalar";
    const READS: Reads = Reads::G;
    fn f(self, x: T) -> T {
        x + self.0
    }
    fn df(self, _x: T) -> T {
        T::one()
    }
    fn fast_grad(self, _x: T, _y: T, g: T) -> T {
        g
    }
}

/// `y = c x`, `dy/dx = c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MulScalar<T>(pub T);

impl<T: Real> UnaryOp<T> for MulScalar<T> {
    const NAME: &'static str = "mul_scalar";
    const READS: Reads = Reads::G;
    fn f(self, x: T) -> T {
        self.0 * x
    }
    fn df(self, _x: T) -> T {
        self.0
    }
    fn fast_f(self, x: T) -> T {
        x * self.0
    }
    fn fast_grad(self, _x: T, _y: T, g: T) -> T {
        g * self.0
    }
}

/// `y = e^x`, `dy/dx = y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exp;

impl<T: Real> UnaryOp<T> for Exp {
    const NAME: &'static str = "exp";
    const READS: Reads = Reads::Y;
    fn f(self, x: T) -> T {
        x.exp()
    }
    fn df(self, x: T) -> T {
        x.exp()
    }
    fn fast_f(self, x: T) -> T {
        x.exp_fast()
    }
    fn fast_grad(self, _x: T, y: T, g: T) -> T {
        g * y
    }
}

/// `y = ln x`, `dy/dx = 1/x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Log;

impl<T: Real> UnaryOp<T> for Log {
    const NAME: &'static str = "log";
    const READS: Reads = Reads::X;
    fn f(self, x: T) -> T {
        x.ln()
    }
    fn df(self, x: T) -> T {
        T::one() / x
    }
    fn fast_grad(self, x: T, _y: T, g: T) -> T {
        g / x
    }
}

/// `y = sqrt x`, `dy/dx = 1 / (2 y)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sqrt;

impl<T: Real> UnaryOp<T> for Sqrt {
    const NAME: &'static str = "sqrt";
    const READS: Reads = Reads::Y;
    fn f(self, x: T) -> T {
        x.sqrt()
    }
    fn df(self, x: T) -> T {
        T::one() / (T::c(2.0) * x.sqrt())
    }
    fn fast_grad(self, _x: T, y: T, g: T) -> T {
        g / (y + y)
    }
}

/// `y = x^2`, `dy/dx = 2x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square;

impl<T: Real> UnaryOp<T> for Square {
    const NAME: &'static str = "square";
    const READS: Reads = Reads::X;
    fn f(self, x: T) -> T {
        x * x
    }
    fn df(self, x: T) -> T {
        T::c(2.0) * x
    }
    fn fast_grad(self, x: T, _y: T, g: T) -> T {
        g * (x + x)
    }
}

/// `y = tanh x`, `dy/dx = 1 - y^2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tanh;

impl<T: Real> UnaryOp<T> for Tanh {
    const NAME: &'static str = "tanh";
    const READS: Reads = Reads::Y;
    fn f(self, x: T) -> T {
        x.tanh()
    }
    fn df(self, x: T) -> T {
        T::one() - x.tanh() * x.tanh()
    }
    fn fast_f(self, x: T) -> T {
        x.tanh_fast()
    }
    fn fast_grad(self, _x: T, y: T, g: T) -> T {
        g * (T::one() - y * y)
    }
}

/// `y = 1 / (1 + e^-x)`, `dy/dx = y (1 - y)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sigmoid;

impl<T: Real> UnaryOp<T> for Sigmoid {
    const NAME: &'static str = "sigmoid";
    const READS: Reads = Reads::Y;
    fn f(self, x: T) -> T {
        T::one() / (T::one() + (-x).exp())
    }
    fn df(self, x: T) -> T {
        let y = self.f(x);
        y * (T::one() - y)
    }
    fn fast_f(self, x: T) -> T {
        T::one() / (T::one() + (-x).exp_fast())
    }
    fn fast_grad(self, _x: T, y: T, g: T) -> T {
        g * y * (T::one() - y)
    }
}

/// `y = max(x, 0)`, `dy/dx = [x > 0]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relu;

impl<T: Real> UnaryOp<T> for Relu {
    const NAME: &'static str = "relu";
    const READS: Reads = Reads::X;
    fn f(self, x: T) -> T {
        x.max(T::zero())
    }
    fn df(self, x: T) -> T {
        if x > T::zero() {
            T::one()
        } else {
            T::zero()
        }
    }
    fn fast_f(self, x: T) -> T {
        if x > T::zero() {
            x
        } else {
            T::zero()
        }
    }
    fn fast_grad(self, x: T, _y: T, g: T) -> T {
        if x > T::zero() {
            g
        } else {
            T::zero()
        }
    }
}

/// `y = x` if `x > 0` else `slope x`; `dy/dx = 1` or `slope`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakyRelu<T>(pub T);

impl<T: Real> UnaryOp<T> for LeakyRelu<T> {
    const NAME: &'static str = "leaky_relu";
    const READS: Reads = Reads::X;
    fn f(self, x: T) -> T {
        if x > T::zero() {
            x
        } else {
            self.0 * x
        }
    }
    fn df(self, x: T) -> T {
        if x > T::zero() {
            T::one()
        } else {
            self.0
        }
    }
    fn fast_grad(self, x: T, _y: T, g: T) -> T {
        if x > T::zero() {
            g
        } else {
            g * self.0
        }
    }
}

/// `y = x` if `x > 0` else `alpha (e^x - 1)`; `dy/dx = 1` or `y + alpha`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Elu<T>(pub T);

impl<T: Real> UnaryOp<T> for Elu<T> {
    const NAME: &'static str = "elu";
    const READS: Reads = Reads::XY;
    fn f(self, x: T) -> T {
        if x > T::zero() {
            x
        } else {
            self.0 * x.exp_m1()
        }
    }
    fn df(self, x: T) -> T {
        if x > T::zero() {
            T::one()
        } else {
            self.0 * x.exp()
        }
    }
    /// `exp(x) - 1` rather than `exp_m1`: several times faster, and its absolute error (~1 ulp
    /// of 1) is far below f32 training noise. Both branches are computed and one selected, so
    /// the loop vectorises.
    fn fast_f(self, x: T) -> T {
        let neg = self.0 * (x.min(T::zero()).exp_fast() - T::one());
        if x > T::zero() {
            x
        } else {
            neg
        }
    }
    fn fast_grad(self, x: T, y: T, g: T) -> T {
        if x > T::zero() {
            g
        } else {
            g * (y + self.0)
        }
    }
}

/// `y = min(max(x, lo), hi)`; `dy/dx = [lo < x < hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamp<T>(pub T, pub T);

impl<T: Real> UnaryOp<T> for Clamp<T> {
    const NAME: &'static str = "clamp";
    const READS: Reads = Reads::X;
    fn f(self, x: T) -> T {
        x.max(self.0).min(self.1)
    }
    fn df(self, x: T) -> T {
        if x > self.0 && x < self.1 {
            T::one()
        } else {
            T::zero()
        }
    }
    fn fast_grad(self, x: T, _y: T, g: T) -> T {
        if x > self.0 && x < self.1 {
            g
        } else {
            T::zero()
        }
    }
}

/// `y = fast_f(x)` over a whole tensor: one monomorphised loop per op.
fn forward_kernel<T: Real, O: UnaryOp<T>>(op: O, x: &[T], y: &mut [T]) {
    map1(x, y, move |v| op.fast_f(v));
}

/// `dx = fast_grad(x, y, g)` over a whole tensor, passing only the arrays the op reads.
fn backward_kernel<T: Real, O: UnaryOp<T>>(op: O, x: &[T], y: &[T], g: &[T], dx: &mut [T]) {
    let zero = T::zero();
    match O::READS {
        Reads::G => map1(g, dx, move |gv| op.fast_grad(zero, zero, gv)),
        Reads::X => map2(x, g, dx, move |xv, gv| op.fast_grad(xv, zero, gv)),
        Reads::Y => map2(y, g, dx, move |yv, gv| op.fast_grad(zero, yv, gv)),
        Reads::XY => map3(x, y, g, dx, move |xv, yv, gv| op.fast_grad(xv, yv, gv)),
    }
}

/// A recorded elementwise function: backward reads `x` and the output `y`.
pub(crate) struct Unary<O> {
    x: Var,
    op: O,
}

impl<T: Real, O: UnaryOp<T>> Backward<T> for Unary<O> {
    fn name(&self) -> &'static str {
        O::NAME
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    /// `dx += g * f'(x, y)`.
    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let x = self.x;
        let mut dx = acc.overwritten(g.shape());
        let xs = acc.value(x).flat();
        let (ys, gs) = (y.flat(), g.flat());
        backward_kernel(self.op, xs, ys, gs, dx.flat_mut());
        acc.add(x, dx);
    }
}

impl<T: Real> Tape<T> {
    /// `op` applied to every element of `x`: the one recorded op behind every method below, and
    /// open to a caller's own [`UnaryOp`].
    pub fn unary<O: UnaryOp<T>>(&mut self, x: Var, op: O) -> Var {
        let mut y = self.overwritten(self.shape(x).to_vec().as_slice());
        forward_kernel(op, self.value(x).flat(), y.flat_mut());
        self.push(y, &[x], Unary { x, op })
    }

    /// `-x`.
    pub fn neg(&mut self, x: Var) -> Var {
        self.unary(x, Neg)
    }
    /// `x + c`.
    pub fn add_scalar(&mut self, x: Var, c: T) -> Var {
        self.unary(x, AddScalar(c))
    }
    /// `c x`.
    pub fn mul_scalar(&mut self, x: Var, c: T) -> Var {
        self.unary(x, MulScalar(c))
    }
    /// `e^x`.
    pub fn exp(&mut self, x: Var) -> Var {
        self.unary(x, Exp)
    }
    /// Natural logarithm.
    pub fn log(&mut self, x: Var) -> Var {
        self.unary(x, Log)
    }
    /// Square root.
    pub fn sqrt(&mut self, x: Var) -> Var {
        self.unary(x, Sqrt)
    }
    /// `x^2`.
    pub fn square(&mut self, x: Var) -> Var {
        self.unary(x, Square)
    }
    /// Hyperbolic tangent.
    pub fn tanh(&mut self, x: Var) -> Var {
        self.unary(x, Tanh)
    }
    /// Logistic sigmoid.
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.unary(x, Sigmoid)
    }
    /// `max(x, 0)`.
    pub fn relu(&mut self, x: Var) -> Var {
        self.unary(x, Relu)
    }
    /// Leaky ReLU with negative `slope` (0.2 in GATv2 attention scores).
    pub fn leaky_relu(&mut self, x: Var, slope: T) -> Var {
        self.unary(x, LeakyRelu(slope))
    }
    /// ELU with scale `alpha` (1.0 in the DEGAT layers).
    pub fn elu(&mut self, x: Var, alpha: T) -> Var {
        self.unary(x, Elu(alpha))
    }
    /// Clamp into `[lo, hi]` (gradient zero outside, as in PPO's ratio clipping).
    pub fn clamp(&mut self, x: Var, lo: T, hi: T) -> Var {
        self.unary(x, Clamp(lo, hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    /// One op's fast forms against its definition on 2 000 inputs, kinks included (0 and the
    /// clamp bounds) unless `positive` (log and sqrt, drawn in (0, 6)). Returns the largest error
    /// relative to `1 + |reference|`, of the values and of `g f'(x)`.
    fn worst_of<T: Real, O: UnaryOp<T>>(op: O, positive: bool, gen: &mut Gen) -> f64 {
        let (lo, hi) = if positive { (1e-3, 6.0) } else { (-6.0, 6.0) };
        let mut x: Vec<T> = gen.uniform(&[2000], lo, hi).iter().map(|&v| T::c(v)).collect();
        if !positive {
            x[..4].copy_from_slice(&[T::zero(), T::c(-0.5), T::c(0.8), -T::zero()]);
        }
        let g: Vec<T> = gen.uniform(&[2000], -2.0, 2.0).iter().map(|&v| T::c(v)).collect();
        let mut y = vec![T::zero(); x.len()];
        forward_kernel(op, &x, &mut y);
        let mut dx = vec![T::zero(); x.len()];
        backward_kernel(op, &x, &y, &g, &mut dx);
        let mut worst = 0.0f64;
        for i in 0..x.len() {
            let (v, d) = (op.f(x[i]).f64(), (g[i] * op.df(x[i])).f64());
            let err_v = (y[i].f64() - v).abs() / (1.0 + v.abs());
            let err_d = (dx[i].f64() - d).abs() / (1.0 + d.abs());
            assert!(err_v.is_finite() && err_d.is_finite(), "{} at {}", O::NAME, x[i]);
            worst = worst.max(err_v).max(err_d);
        }
        worst
    }

    /// Every op once, with the constants the layers use.
    fn worst<T: Real>() -> f64 {
        let (mut gen, c) = (Gen::new(11), T::c);
        let g = &mut gen;
        [
            worst_of::<T, _>(Neg, false, g),
            worst_of(AddScalar(c(0.7)), false, g),
            worst_of(MulScalar(c(-1.3)), false, g),
            worst_of::<T, _>(Exp, false, g),
            worst_of::<T, _>(Log, true, g),
            worst_of::<T, _>(Sqrt, true, g),
            worst_of::<T, _>(Square, false, g),
            worst_of::<T, _>(Tanh, false, g),
            worst_of::<T, _>(Sigmoid, false, g),
            worst_of::<T, _>(Relu, false, g),
            worst_of(LeakyRelu(c(0.2)), false, g),
            worst_of(Elu(c(1.0)), false, g),
            worst_of(Clamp(c(-0.5), c(0.8)), false, g),
        ]
        .into_iter()
        .fold(0.0, f64::max)
    }

    #[test]
    fn the_fast_loops_compute_the_definition_for_every_op() {
        // f64: the same libm functions, so only the order of a few operations differs.
        let w64 = worst::<f64>();
        assert!(w64 < 1e-12, "f64: {w64}");
        // f32: the polynomial exp and the exp-built tanh are within a few ulp of libm.
        let w32 = worst::<f32>();
        assert!(w32 < 1e-5, "f32: {w32}");
    }
}
