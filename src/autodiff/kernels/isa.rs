//! Which instruction-set copy of the kernels runs: what the CPU has, capped by two environment
//! variables, decided once per process.
//!
//! ```text
//! CPU features (is_x86_feature_detected) --Isa::detect--> best copy this CPU runs
//!   MMDEGAT_NO_AVX512, MMDEGAT_PORTABLE (read once) --Isa::current--> the copy every kernel uses
//!   (rowgemm's register tiles, kernels::wide's elementwise loops; the manifest records its name)
//! ```
//!
//! Every copy computes the same operations in the same order, so results do not depend on the
//! choice (see [`super::rowgemm`] and [`super::wide`]); the switches exist so that this can be
//! checked on any machine: `MMDEGAT_NO_AVX512=1` takes the AVX2 + FMA copy on an AVX-512 CPU,
//! `MMDEGAT_PORTABLE=1` the portable Rust copy everywhere. A variable counts as set when it is
//! neither empty nor `0`. The backward products that go through `matrixmultiply`
//! ([`super::gemm`]) pick that crate's own kernels, which these switches cannot reach.

use std::ffi::OsStr;
use std::sync::OnceLock;

/// Set (not empty, not `0`) to keep the kernels off AVX-512.
pub const NO_AVX512_VAR: &str = "MMDEGAT_NO_AVX512";
/// Set (not empty, not `0`) to run the portable copy of every kernel (no AVX2, no AVX-512).
pub const PORTABLE_VAR: &str = "MMDEGAT_PORTABLE";

/// A compiled copy of the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Portable Rust (`mul_add` may be a software FMA).
    Portable,
    /// AVX2 with FMA.
    Avx2,
    /// AVX-512F (with FMA).
    Avx512,
}

impl Isa {
    /// The best copy this CPU runs, ignoring the switches.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// The copy the kernels use: [`Isa::detect`] capped by the switches, read on the first call
    /// and kept for the life of the process (a kernel must not change copies halfway through a
    /// run). Never above [`Isa::detect`].
    #[inline]
    pub fn current() -> Isa {
        static CURRENT: OnceLock<Isa> = OnceLock::new();
        *CURRENT.get_or_init(|| {
            let set = |name| switch_is_set(std::env::var_os(name).as_deref());
            capped(Isa::detect(), set(NO_AVX512_VAR), set(PORTABLE_VAR))
        })
    }

    /// The name the manifest records: `avx512`, `avx2` or `portable`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// Whether a switch's value turns it on: present, not empty and not `0`.
fn switch_is_set(value: Option<&OsStr>) -> bool {
    value.is_some_and(|v| !v.is_empty() && v != "0")
}

/// `hardware` lowered as the switches ask.
fn capped(hardware: Isa, no_avx512: bool, portable: bool) -> Isa {
    let ceiling = if portable {
        Isa::Portable
    } else if no_avx512 {
        Isa::Avx2
    } else {
        Isa::Avx512
    };
    hardware.min(ceiling)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_switch_is_on_unless_absent_empty_or_zero() {
        assert!(!switch_is_set(None));
        assert!(!switch_is_set(Some(OsStr::new(""))));
        assert!(!switch_is_set(Some(OsStr::new("0"))));
        assert!(switch_is_set(Some(OsStr::new("1"))));
        assert!(switch_is_set(Some(OsStr::new("yes"))));
    }

    #[test]
    fn the_switches_only_lower_the_copy() {
        assert_eq!(capped(Isa::Avx512, false, false), Isa::Avx512);
        assert_eq!(capped(Isa::Avx512, true, false), Isa::Avx2);
        assert_eq!(capped(Isa::Avx512, false, true), Isa::Portable);
        assert_eq!(capped(Isa::Avx512, true, true), Isa::Portable);
        assert_eq!(capped(Isa::Avx2, true, false), Isa::Avx2);
        assert_eq!(capped(Isa::Avx2, false, true), Isa::Portable);
        assert_eq!(capped(Isa::Portable, false, false), Isa::Portable);
        assert!(Isa::current() <= Isa::detect());
    }
}
