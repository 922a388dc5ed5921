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
    /// `e^x` for the elementwise kernels: a branch-free polynomial that the compiler vectorises
    /// for `f32` (within 2 ulp of the correctly rounded result), the exact libm `exp` for `f64`,
    /// so gradient checks see the reference function.
    fn exp_fast(self) -> Self;
    /// `tanh x` from [`Real::exp_fast`], for the same reasons.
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
    fn exp_fast(self) -> Self {
        exp_f32(self)
    }
    #[inline]
    fn tanh_fast(self) -> Self {
        // tanh x = sign(x) (1 - 2 / (e^{2|x|} + 1)); near 0 the odd Taylor series avoids the
        // cancellation in 1 - (1 - 2x), so the relative error stays small everywhere.
        let a = self.abs();
        let big = 1.0 - 2.0 / (exp_f32(2.0 * a) + 1.0);
        let a2 = a * a;
        let small = a * (1.0 + a2 * (-1.0 / 3.0 + a2 * (2.0 / 15.0 + a2 * (-17.0 / 315.0))));
        let t = if a < 0.125 { small } else { big };
        t.copysign(self)
    }
}

/// `e^x` in f32 by range reduction: `x = n ln 2 + r`, `|r| <= ln 2 / 2`, `e^x = 2^n e^r` with a
/// degree-7 Taylor polynomial for `e^r` (truncation error below 1e-8 relative) and `2^n`
/// assembled in the exponent bits. Inputs are clamped to `[-87.3, 88.3]` first, so the result
/// saturates (near `f32::MIN_POSITIVE` and near `2^127`) instead of reaching 0 or infinity.
#[inline]
fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in a high part exact in f32 and a low correction (Cody-Waite).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.3, 88.3);
    let n = (x * LOG2E).round();
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    p * scale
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
    fn exp_fast(self) -> Self {
        self.exp()
    }
    #[inline]
    fn tanh_fast(self) -> Self {
        self.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two positive finite f32s.
    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
    }

    #[test]
    fn fast_exp_is_within_two_ulp_over_the_whole_range() {
        let mut worst = 0;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp() as f32;
            worst = worst.max(ulps(x.exp_fast(), want));
            x += 0.0137;
        }
        assert!(worst <= 2, "worst error {worst} ulp");
        assert_eq!(0.0f32.exp_fast(), 1.0);
        assert!(200.0f32.exp_fast().is_finite() && (-200.0f32).exp_fast() >= 0.0);
    }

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
