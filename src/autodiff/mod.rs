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
//! - [`kernels`]: all the speed code, and the only code that looks at the instruction set: the
//!   elementwise loops (also compiled for AVX-512 and picked at run time), the engine's own row
//!   kernel for the forward products, the strided GEMM for the backward ones, the convolution's
//!   and the edge attention's fast paths.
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
pub mod gradcheck;
pub mod kernels;
pub mod ops;
pub mod pool;
pub mod profile;
pub mod scalar;
pub mod tape;

pub use error::{AutodiffError, Result};
pub use gradcheck::{GradCheck, GradReport};
pub use ops::custom::CustomBackward;
pub use scalar::Real;
pub use tape::{Indices, Tape, Tensor, Var};
