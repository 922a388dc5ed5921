//! The op families. Each file holds the forward (a method on [`Tape`](super::Tape)), the
//! backward, and the derivative in its docs, side by side.

pub mod binary;
pub mod conv;
pub mod edge_attention;
pub mod index;
pub mod matmul;
pub mod norm;
pub mod reduce;
pub mod segment;
pub mod shape;
pub mod softmax;
pub mod unary;
