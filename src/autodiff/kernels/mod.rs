//! All of the engine's speed code: what runs an op fast, below the maths of [`super::ops`].
//! `ops` says what each op computes and keeps the plain reference versions; the files here say how
//! it is computed quickly, and are the only place that looks at the instruction set.
//!
//! - [`isa`]: which instruction-set copy of the kernels runs (the CPU's best, or lower when
//!   `MMDEGAT_NO_AVX512` or `MMDEGAT_PORTABLE` is set), decided once per process; [`wide`] and
//!   `wide_fn!` (here) compile a loop for each and run the chosen copy.
//! - [`elementwise`]: the elementwise loops over flat slices (maps with broadcasting, gradient
//!   accumulation), cut into chunks across threads.
//! - [`rowgemm`]: the engine's own matrix kernel for the forward products (each output element an
//!   in-order FMA chain, so a row's bits never depend on how many rows the product has).
//! - [`gemm`]: the general strided matrix product (over `matrixmultiply`) for the backward
//!   products the row kernel does not take, and [`products`], which of the two each of a matrix
//!   product's gradients runs on.
//! - [`conv`]: the convolution's fast path (im2col, the row kernel, the batch split across
//!   threads); [`edge_attention`]: the fused attention's per-node loops and their chunking across
//!   threads.
//!
//! Every loop runs inside [`wide`], which compiles it twice more, for AVX-512 and for AVX2, and
//! picks the copy that [`isa::Isa::current`] names: the crate is built for baseline x86-64
//! (4-lane SSE2), and the same loop over 8 or 16 lanes is what makes a branch-free `exp` or
//! `tanh` cheap. `wide` works by the compiler inlining its closure into the AVX copies, which it
//! does for a short loop but not for a long kernel; such kernels (the edge attention's per-node
//! passes, im2col and col2im, Adam's update) are written with `wide_fn!` instead, whose copies
//! must inline the body.
//!
//! Vector width does not change results: Rust never contracts `a * b + c` into
//! an FMA or reorders float arithmetic, so every copy computes every element with the same
//! operations.

/// Defines `fn name<T: Real>(args) -> ret { body }` with its body compiled three times, for
/// AVX-512, for AVX2 and for baseline x86-64, and runs the copy that
/// [`isa::Isa::current`] names: [`wide`] for kernels too long to inline.
///
/// Why it exists: `wide` hands its closure to two `#[target_feature]` copies and relies on the
/// compiler inlining the closure there. A closure of a hundred lines has three callers (the two
/// copies and the baseline path) and the inliner leaves it out of line, so it is compiled once,
/// for baseline SSE2, and the AVX copies only call it (the edge attention's passes and Adam's
/// update ran so, found by disassembling the release binary). Here the body is an
/// `#[inline(always)]` function that each copy calls, so every copy contains it. The copies
/// compute the same operations in the same order (see the module docs), so the bits do not depend
/// on the copy; `tests/kernel_switches.rs` checks that on a training run.
macro_rules! wide_fn {
    (
        $(#[$attr:meta])*
        $vis:vis fn $name:ident<$t:ident: $bound:ident>($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
    ) => {
        $(#[$attr])*
        $vis fn $name<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            $(#[$attr])*
            fn body<$t: $bound>($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                $(#[$attr])*
                unsafe fn avx512<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                $(#[$attr])*
                unsafe fn avx2<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                use $crate::autodiff::kernels::isa::Isa;
                match Isa::current() {
                    // SAFETY (both): `Isa::current` is never above `Isa::detect`, so the CPU has
                    // the features the copy was compiled for.
                    Isa::Avx512 => return unsafe { avx512($($arg),*) },
                    Isa::Avx2 => return unsafe { avx2($($arg),*) },
                    Isa::Portable => {}
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use wide_fn;

pub mod conv;
pub mod edge_attention;
pub mod elementwise;
pub mod gemm;
pub mod isa;
pub mod products;
pub mod rowgemm;

pub use elementwise::{add_assign, map1, map2, map2_cycle, map2_middle, map2_stretch, map3};

/// Runs `body`, compiled for AVX-512 or AVX2 when [`isa::Isa::current`] allows it (see
/// the module docs).
#[inline(always)]
pub fn wide<R>(body: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn avx512<R>(body: impl FnOnce() -> R) -> R {
            body()
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2<R>(body: impl FnOnce() -> R) -> R {
            body()
        }
        use isa::Isa;
        match Isa::current() {
            // SAFETY (both): `Isa::current` is never above `Isa::detect`, so the CPU has the
            // features the copy was compiled for.
            Isa::Avx512 => return unsafe { avx512(body) },
            Isa::Avx2 => return unsafe { avx2(body) },
            Isa::Portable => {}
        }
    }
    body()
}
