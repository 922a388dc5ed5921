//! The float type the engine is generic over.
//!
//! Training runs in `f32`; gradient checks run the very same op code in `f64`, so the checked
//! forward and backward formulas *are* the ones that train. The one place the two types part is
//! the elementary function under `exp` and `tanh` ([`Real::exp_fast`], [`Real::tanh_fast`]): `f64`
//! calls libm so the checks see the reference function, `f32` uses faster forms (the vectorisable
//! polynomial [`exp_f32`], within 2 ulp, and a `tanh` built from `exp`; both tested against libm
//! below). [`Real`] gathers the bounds both need.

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
    /// `e^x` for the elementwise kernels: for `f32`, a branch-free range reduction and
    /// polynomial ([`exp_f32`]) that the compiler vectorises, where libm's `expf` is a call per
    /// element; for `f64`, libm's `exp`, so gradient checks see the reference function.
    fn exp_fast(self) -> Self;
}

/// `e^x` in `f32` within 2 ulp of the exact value, branch-free so loops over it vectorise.
///
/// Range reduction: `x = n ln 2 + r` with `n = round(x / ln 2)` (by the add-and-subtract
/// `1.5 * 2^23` trick, which needs no rounding instruction) and `|r| <= ln 2 / 2`, with `ln 2`
/// split in two parts so `n ln 2` is subtracted without rounding error; then
/// `e^r ~ 1 + r + r^2 p(r)` with Cephes' degree-5 minimax `p`, and `2^n` is built from its
/// exponent bits. Near the top of the range the scale is applied in two steps so `2^n` never
/// overflows early. Results below the smallest normal `f32` (x < -87.34) are flushed to 0,
/// above `f32::MAX` they are infinity, and NaN stays NaN.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LO: f32 = -87.336_54; // ln(f32::MIN_POSITIVE)
    const HI: f32 = 88.722_83; // ln(f32::MAX)
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23
    let xc = x.clamp(LO, HI);
    let t = xc * LOG2E + ROUND;
    let n = t - ROUND;
    // The same n as an integer, read from t's low mantissa bits (a float-to-int `as` cast
    // would be scalarised for its saturation rules).
    let ni = t.to_bits() as i32 - ROUND.to_bits() as i32;
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e = (p * r * r + r) + 1.0;
    // At the very top n is 128 and 2^n overflows: scale by 2^(n-1), then double.
    let top = ni > 127;
    let ni = if top { ni - 1 } else { ni };
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    let y = e * scale;
    let y = if top { y * 2.0 } else { y };
    if x < LO {
        0.0
    } else if x > HI {
        f32::INFINITY
    } else {
        y
    }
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
        let big = 1.0 - 2.0 / (exp_f32(2.0 * a) + 1.0);
        let a2 = a * a;
        let small = a * (1.0 + a2 * (-1.0 / 3.0 + a2 * (2.0 / 15.0 + a2 * (-17.0 / 315.0))));
        let t = if a < 0.125 { small } else { big };
        t.copysign(self)
    }
    #[inline]
    fn exp_fast(self) -> Self {
        exp_f32(self)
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
    #[inline]
    fn exp_fast(self) -> Self {
        self.exp()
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

    #[test]
    fn fast_exp_is_within_two_ulp_over_the_whole_range() {
        let mut worst = 0.0f64;
        let mut x = -87.3f32;
        while x < 88.72 {
            let want = (x as f64).exp();
            let got = exp_f32(x) as f64;
            // One ulp of the f32 result is 2^-23 relative (at most).
            worst = worst.max((got - want).abs() / want / f32::EPSILON as f64);
            x += 0.000_913;
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        // Exact points, the edges of the range, and special values.
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(exp_f32(-0.0), 1.0);
        let top = exp_f32(88.72) as f64;
        assert!(((top - (88.72f32 as f64).exp()) / top).abs() < 2.0 * f32::EPSILON as f64, "{top}");
        assert_eq!(exp_f32(-88.0), 0.0, "below the normal range results flush to zero");
        assert_eq!(exp_f32(-1e30), 0.0);
        assert_eq!(exp_f32(89.0), f32::INFINITY);
        assert_eq!(exp_f32(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
        assert!(exp_f32(f32::NAN).is_nan());
    }
}
