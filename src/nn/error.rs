//! Typed errors of the network layer: engine errors passed through, malformed batches, and
//! checkpoint problems that name the file or the parameter concerned.

use crate::autodiff::AutodiffError;

/// An error raised while building, running, optimising or (de)serialising a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// An autodiff op rejected its inputs.
    #[error(transparent)]
    Autodiff(#[from] AutodiffError),
    /// An observation batch whose parts do not fit together.
    #[error("invalid batch: {0}")]
    Batch(String),
    /// A model setting outside its domain, named as in a training config (`model.graph_heads`).
    #[error("invalid model setting `{field}`: {reason}")]
    Config {
        /// The offending field.
        field: String,
        /// Why it is invalid, with the allowed range.
        reason: String,
    },
    /// Two parameters were registered under one name.
    #[error("parameter {0:?} is registered twice")]
    DuplicateParam(String),
    /// Gradients or optimizer state that do not match the parameter store.
    #[error("parameter {name:?}: {reason}")]
    Param {
        /// The parameter concerned.
        name: String,
        /// What does not match.
        reason: String,
    },
    /// A checkpoint written for another kind of model or other hyper-parameters.
    #[error("checkpoint is for {found}, the model is {expected}: first differing parameter {param:?}")]
    WrongModel {
        /// The model being loaded into.
        expected: String,
        /// The model the checkpoint was saved from.
        found: String,
        /// The first parameter whose name or shape differs.
        param: String,
    },
    /// A checkpoint parameter whose shape or length differs from the model's.
    #[error("checkpoint parameter {name:?} has shape {found:?}, the model expects {expected:?}")]
    Shape {
        /// The parameter concerned.
        name: String,
        /// The model's shape.
        expected: Vec<usize>,
        /// The checkpoint's shape.
        found: Vec<usize>,
    },
    /// A checkpoint file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint that is not valid JSON of the expected form.
    #[error("{}malformed checkpoint: {message}", path.as_ref().map(|p| format!("{p}: ")).unwrap_or_default())]
    Json {
        /// The file concerned, when the checkpoint was read from one; a caller that parsed the
        /// text itself names the file around this error.
        path: Option<String>,
        /// The parser's message, with the path of the value to blame.
        message: String,
    },
}

/// Shorthand for results of the network layer.
pub type Result<T> = std::result::Result<T, NnError>;

impl NnError {
    /// A [`NnError::Config`] for `field`.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        NnError::Config { field: field.into(), reason: reason.into() }
    }
}

/// Checks that the size `value` of `field` lies in `1..=max`.
pub(crate) fn in_range(field: &str, value: usize, max: usize) -> Result<()> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(NnError::config(field, format!("must lie in 1..={max} (got {value})")))
    }
}
