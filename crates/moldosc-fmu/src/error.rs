//! Errors of the FMU crate; `api.rs` logs them through the importer's logger.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum FmuError {
    /// The core refused (parameters, spec, a diverging step).
    #[error(transparent)]
    Core(#[from] moldosc_core::Error),
    /// The resources' spec does not describe an FMU this binary can run.
    #[error("FMU configuration: {0}")]
    Config(String),
    /// A call not allowed in the instance's current state.
    #[error("{call} is not allowed in state {state}")]
    State { call: &'static str, state: String },
    /// An argument of a call (value reference, time, value).
    #[error("{0}")]
    Argument(String),
}

impl From<String> for FmuError {
    fn from(message: String) -> Self {
        FmuError::Argument(message)
    }
}

impl From<&str> for FmuError {
    fn from(message: &str) -> Self {
        FmuError::Argument(message.to_string())
    }
}

/// `FmuError::Argument(format!(…))`.
#[macro_export]
macro_rules! refused {
    ($($arg:tt)*) => {
        $crate::error::FmuError::Argument(format!($($arg)*))
    };
}
