//! Mapping of core errors onto Python exceptions.

use moldosc_core::Error;
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

create_exception!(
    _core,
    ParameterError,
    PyValueError,
    "A parameter or argument outside the range the model is defined for."
);
create_exception!(
    _core,
    SingularSystemError,
    PyRuntimeError,
    "A linear system of the model is singular at the requested point."
);

create_exception!(
    _core,
    SimulationDiverged,
    PyRuntimeError,
    "A simulation left the model's domain or blew up; the message names the time."
);

/// Converts a core error into the matching Python exception.
pub fn to_py(err: Error) -> PyErr {
    match err {
        Error::Parameter { .. }
        | Error::Argument { .. }
        | Error::PistonOutsideStroke { .. }
        | Error::Unsupported { .. }
        | Error::Spec { .. } => {
            ParameterError::new_err(err.to_string())
        }
        Error::Singular { .. } => SingularSystemError::new_err(err.to_string()),
        Error::Diverged { .. } | Error::OutOfStroke { .. } => SimulationDiverged::new_err(err.to_string()),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ParameterError", m.py().get_type::<ParameterError>())?;
    m.add("SingularSystemError", m.py().get_type::<SingularSystemError>())?;
    m.add("SimulationDiverged", m.py().get_type::<SimulationDiverged>())?;
    Ok(())
}
