//! Typed errors of the autodiff engine. Every shape problem is caught before ndarray sees it and
//! reported with the op's name and both shapes, instead of a panic deep inside ndarray.

/// An error raised while recording or differentiating a computation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AutodiffError {
    /// Two operands have shapes the op cannot combine.
    #[error("{op}: incompatible shapes {lhs:?} and {rhs:?}: {reason}")]
    Shape {
        /// The op that was called.
        op: &'static str,
        /// Shape of the first operand.
        lhs: Vec<usize>,
        /// Shape of the second operand (or the requested shape).
        rhs: Vec<usize>,
        /// What rule was broken.
        reason: String,
    },
    /// An axis beyond the tensor's rank.
    #[error("{op}: axis {axis} out of range for a tensor of shape {shape:?}")]
    Axis {
        /// The op that was called.
        op: &'static str,
        /// The offending axis.
        axis: usize,
        /// The tensor's shape.
        shape: Vec<usize>,
    },
    /// An index (gather/scatter/segment id) outside its bound.
    #[error("{op}: index {index} at position {position} is out of range (bound {bound})")]
    Index {
        /// The op that was called.
        op: &'static str,
        /// The offending index value.
        index: usize,
        /// Where in the index vector it sits.
        position: usize,
        /// The exclusive upper bound.
        bound: usize,
    },
    /// An argument outside its domain (zero stride, empty concat, ...).
    #[error("{op}: {reason}")]
    Invalid {
        /// The op that was called.
        op: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// `backward` was called on a tape in inference mode, or on a value that is not a scalar.
    #[error("backward: {0}")]
    Backward(String),
}

/// Shorthand for results of the engine.
pub type Result<T> = std::result::Result<T, AutodiffError>;
