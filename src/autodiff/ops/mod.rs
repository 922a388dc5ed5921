//! The op families, one file each. Every op is one unit in its file, as in micrograd or
//! teenygrad: the forward (a method on [`Tape`](super::Tape)), a small struct recording the op's
//! inputs and whatever its backward saved, and that struct's implementation of the tape's
//! `Backward` trait: `name` (for the profiler), `inputs`, `backward` (which accumulates `+=`
//! into the inputs' gradients) and, for an op that saved pool buffers, `recycle`. The derivative
//! is written in each file's docs. The tape never names an op: it stores the struct boxed on the
//! op's output node and calls its `backward` in its reverse loop (see [`super::tape`]).
//!
//! Adding an op takes three pieces, two of them in one file:
//! 1. In its family's file (or a new one listed below), a struct with the op's inputs and saved
//!    data, and `impl<T: Real> Backward<T>` for it: `name`, `inputs`, `backward`, and `recycle`
//!    if it saves a buffer drawn from the pool.
//! 2. In the same file, its forward as a method on `Tape`: compute the output from the inputs'
//!    values, then `self.push(output, &inputs, TheStruct { .. })`. `push` keeps the struct only
//!    on a recording tape where an input wants a gradient, so an inference tape records nothing.
//! 3. Its gradient check in [`super::checks`]: a named case in `suite` and the method's name in
//!    `OPS` (a test fails if an op has no check).
//!
//! An elementwise function needs less: its unit (a type implementing
//! [`unary::UnaryOp`] or [`binary::BinaryOp`], with its name, definition and fast forms), a
//! one-line tape method calling `unary` or `binary`, and its gradient check; the recorded op, the
//! loops and the broadcasting are shared.

pub mod binary;
pub mod conv;
pub mod custom;
pub mod edge_attention;
pub mod index;
pub mod matmul;
pub mod norm;
pub mod reduce;
pub mod segment;
pub mod shape;
pub mod softmax;
pub mod unary;

/// The error a reference function gives for an argument of the wrong shape (an output gradient
/// `g`, or conv's bias): the shape it must have, `out`, against `g`'s.
pub(crate) fn check_output_grad(op: &'static str, out: &[usize], g: &[usize]) -> crate::autodiff::error::Result<()> {
    if out == g {
        return Ok(());
    }
    Err(crate::autodiff::error::AutodiffError::Shape {
        op,
        lhs: out.to_vec(),
        rhs: g.to_vec(),
        reason: "wrong shape for this argument (an output gradient must have the output's shape)".into(),
    })
}
