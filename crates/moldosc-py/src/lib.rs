//! PyO3 bindings: the private module `moldosc._core`.
//!
//! Only conversion lives here: parameters in, NumPy arrays out, core errors
//! mapped to Python exceptions. Long computations release the GIL.

mod beam;
mod errors;
mod fmu;
mod realtime;
mod simulation;
mod tables;
mod waveform;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    beam::register(m)?;
    simulation::register(m)?;
    fmu::register(m)?;
    realtime::register(m)?;
    tables::register(m)?;
    waveform::register(m)?;
    Ok(())
}
