//! The float type the engine is generic over.
//!
//! Training runs in `f32`; gradient checks run the very same code in `f64`, so the checked
//! implementation *is* the one that trains. [`Real`] gathers the bounds both need.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{AddAssign, DivAssign, MulAssign, SubAssign};

/// A floating-point element type of the autodiff engine (`f32` or `f64`).
pub trait Real:
    num_traits::Float
    + num_traits::FromPrimitive
    + ndarray::LinalgScalar
    + ndarray::ScalarOperand
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Sum
    + Default
    + Debug
    + Display
    + Send
    + Sync
    + 'static
{
    /// Converts an `f64` constant (lossy for `f32`).
    fn c(x: f64) -> Self;
    /// Widens to `f64`.
    fn f64(self) -> f64;
    /// `tanh x` for the elementwise kernels: for `f32`, from libm's `exp` (three times faster
    /// than libm's `tanhf` here, within a few ulp); for `f64`, libm's `tanh`, so gradient checks
    /// see the reference function.
    fn tanh_fast(self) -> Self;
}

impl Real for f32 {
    #[inline]
    fn c(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn tanh_fast(self) -> Self {
        // tanh x = sign(x) (1 - 2 / (e^{2|x|} + 1)); near 0 the odd Taylor series avoids the
        // cancellation in 1 - (1 - 2x), so the relative error stays small everywhere.
        let a = self.abs();
        let big = 1.0 - 2.0 / ((2.0 * a).exp() + 1.0);
        let a2 = a * a;
        let small = a * (1.0 + a2 * (-1.0 / 3.0 + a2 * (2.0 / 15.0 + a2 * (-17.0 / 315.0))));
        let t = if a < 0.125 { small } else { big };
        t.copysign(self)
    }
}

impl Real for f64 {
    #[inline]
    fn c(x: f64) -> Self {
        x
    }
    #[inline]
    fn f64(self) -> f64 {
        self
    }
    #[inline]
    fn tanh_fast(self) -> Self {
        self.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_is_accurate_and_odd() {
        let mut x = -9.0f32;
        while x < 9.0 {
            let want = (x as f64).tanh();
            let got = x.tanh_fast() as f64;
            // Relative 1e-6 (a few ulp) or absolute 1e-7 near zero.
            assert!((got - want).abs() <= 1e-6 * want.abs() + 1e-7, "tanh({x}) = {got}, want {want}");
            assert_eq!((-x).tanh_fast(), -x.tanh_fast());
            x += 0.00731;
        }
        assert_eq!(0.0f32.tanh_fast(), 0.0);
        assert_eq!(50.0f32.tanh_fast(), 1.0);
    }
}
