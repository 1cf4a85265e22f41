//! Errors of the core. Every variant names what went wrong and where, so the
//! bindings can turn it into a message a plant engineer can act on.

use thiserror::Error;

/// Result type of the core.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything the core can refuse or fail at.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A physical parameter is outside the range the model is defined for.
    #[error("parameter `{field}` = {value} is not allowed: must be {allowed}")]
    Parameter {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },

    /// An argument of a model call (frequency, discretization, state) is invalid.
    #[error("argument `{name}` = {value} is not allowed: must be {allowed}")]
    Argument {
        name: &'static str,
        value: String,
        allowed: &'static str,
    },

    /// A linear system that has to be solved is singular at the given point.
    #[error("singular system in {context} (at {at})")]
    Singular { context: &'static str, at: String },

    /// Something the model supports in general but not in this combination.
    #[error("{what} is not supported by {context}")]
    Unsupported { what: String, context: &'static str },

    /// A run specification that cannot be read or does not describe a run;
    /// `key` is the dotted path of the offending entry.
    #[error("run specification: `{key}`: {message}")]
    Spec { key: String, message: String },

    /// A simulation left the model's domain or blew up; `time` is when.
    #[error("simulation stopped at t = {time:.6} s: {cause}")]
    Diverged { time: f64, cause: String },
}

impl Error {
    pub(crate) fn argument(name: &'static str, value: impl ToString, allowed: &'static str) -> Self {
        Error::Argument {
            name,
            value: value.to_string(),
            allowed,
        }
    }
}
