//! Elementwise functions of one tensor: `y = f(x)`, so `dx += g * f'(x)`.
//!
//! Each kind's derivative is written next to it in [`UnaryKind`]'s docs and in `backward`. Where
//! the derivative is cheaper from the output (exp, sqrt, tanh, sigmoid, elu) it uses `y`.

use ndarray::Zip;

use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Grads, Op, Tape, Tensor, Var};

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
    /// The forward function.
    #[inline]
    fn f(self, x: T) -> T {
        let zero = T::zero();
        match self {
            UnaryKind::Neg => -x,
            UnaryKind::AddScalar(c) => x + c,
            UnaryKind::MulScalar(c) => x * c,
            UnaryKind::Exp => x.exp(),
            UnaryKind::Log => x.ln(),
            UnaryKind::Sqrt => x.sqrt(),
            UnaryKind::Square => x * x,
            UnaryKind::Tanh => x.tanh(),
            UnaryKind::Sigmoid => T::one() / (T::one() + (-x).exp()),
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

    /// The derivative `dy/dx`, from the input `x` and the output `y`.
    #[inline]
    fn df(self, x: T, y: T) -> T {
        let (zero, one) = (T::zero(), T::one());
        match self {
            UnaryKind::Neg => -one,
            UnaryKind::AddScalar(_) => one,
            UnaryKind::MulScalar(c) => c,
            UnaryKind::Exp => y,
            UnaryKind::Log => one / x,
            UnaryKind::Sqrt => one / (y + y),
            UnaryKind::Square => x + x,
            UnaryKind::Tanh => one - y * y,
            UnaryKind::Sigmoid => y * (one - y),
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
                    y + a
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

/// `dx += g * f'(x, y)`.
pub(crate) fn backward<T: Real>(acc: &mut Grads<'_, T>, x: Var, kind: &UnaryKind<T>, y: &Tensor<T>, g: &Tensor<T>) {
    let kind = *kind;
    let mut dx = acc.zeros(g.shape());
    Zip::from(&mut dx).and(acc.value(x)).and(y).and(g).for_each(|d, &xv, &yv, &gv| {
        *d = gv * kind.df(xv, yv);
    });
    acc.add(x, dx);
}

impl<T: Real> Tape<T> {
    fn unary(&mut self, x: Var, kind: UnaryKind<T>) -> Var {
        let mut y = self.zeros(self.shape(x).to_vec().as_slice());
        Zip::from(&mut y).and(self.value(x)).for_each(|o, &v| *o = kind.f(v));
        self.push(y, &[x], Op::Unary { x, kind })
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
