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

    /// A simulation stopped because the piston reached the end of its stroke
    /// (`position` is the piston position the failing step reached \[m\], `time` when \[s\]).
    #[error(
        "simulation stopped at t = {time:.6} s: the piston reached the end of its stroke \
         (half stroke {half_stroke} m; the step reached x_p = {position:.6} m); \
         the loop is unstable or the reference leaves the stroke"
    )]
    OutOfStroke { time: f64, position: f64, half_stroke: f64 },

    /// A plant was evaluated with the piston at `position` \[m\], outside
    /// its stroke `(−half_stroke, half_stroke)`, where the chamber model ends.
    /// (Raised by the plant, which has no clock; a simulation reports it as
    /// [`Error::OutOfStroke`].)
    #[error("argument `piston position` = {position} m is not allowed: must be inside the stroke (−L, L)")]
    PistonOutsideStroke { position: f64, half_stroke: f64 },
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
