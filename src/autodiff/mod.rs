//! A small reverse-mode automatic differentiation engine over `ndarray`.
//!
//! ```text
//! Tape::new() --param/constant--> Var ids --ops (tape methods)--> loss Var
//!      backward(loss): reverse loop over the tape, each op's backward accumulates (+=)
//!      grad(param) -> d loss / d param
//! ```
//!
//! - [`tape`]: the tape (a `Vec` of nodes with integer ids), [`Var`], the backward loop and the
//!   inference mode.
//! - [`pool`]: the buffers a tape recycles between steps (an allocation cache only).
//! - [`ops`]: every op, one unit per op: its forward, its backward and its name side by side.
//! - [`profile`]: an op-level profiler (time per op and input shapes, forward and backward).
//! - [`rowgemm`]: the engine's own matrix kernel for the forward products (each output element an
//!   in-order FMA chain, so a row's bits never depend on how many rows the product has).
//! - [`kernels`]: the elementwise loops, also compiled for AVX-512 and picked at run time.
//! - [`isa`]: which instruction-set copy of those kernels runs (the CPU's best, or lower when
//!   `MMDEGAT_NO_AVX512` or `MMDEGAT_PORTABLE` is set), decided once per process.
//! - [`gemm`]: the general strided matrix product (over `matrixmultiply`) for the backward products
//!   the row kernel does not take.
//! - [`gradcheck`]: the finite-difference checker every op is tested with, and [`checks`]: the
//!   suite of named op checks run by the tests and by `mmdegat gradcheck`.
//!
//! The engine is generic over [`Real`] (`f32` for training, `f64` for gradient checks): one
//! implementation, checked in the precision it is verified in, trained in the precision that
//! is fast.
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2], vec![1.0, 2.0]).unwrap());
//! let y = t.mul(x, x).unwrap(); // x^2, x used twice: both uses contribute
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[2.0, 4.0]);
//! ```

pub mod checks;
pub mod error;
pub mod gemm;
pub mod gradcheck;
pub mod isa;
pub mod kernels;
pub mod ops;
pub mod pool;
pub mod profile;
pub mod rowgemm;
pub mod scalar;
pub mod tape;

pub use error::{AutodiffError, Result};
pub use gradcheck::{GradCheck, GradReport};
pub use ops::custom::CustomBackward;
pub use scalar::Real;
pub use tape::{Indices, Tape, Tensor, Var};
