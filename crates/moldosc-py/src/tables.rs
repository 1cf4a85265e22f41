//! The core's tables (channels, parameters, schemes, controllers,
//! integrators) and the run specification's text form, for Python to read
//! instead of keeping copies.

use moldosc_core::beam::FdScheme;
use moldosc_core::channels::CHANNELS;
use moldosc_core::control::LAWS;
use moldosc_core::params::ParamField;
use moldosc_core::reference::FrequencySchedule;
use moldosc_core::{BeamParams, ServoParams, SimulationSpec};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::to_py;

type Row = (&'static str, &'static str, &'static str);

fn rows(fields: &[ParamField]) -> Vec<Row> {
    fields.iter().map(|f| (f.name, f.unit, f.description)).collect()
}

/// `(name, unit, description)` of every recorded channel, in recording order.
#[pyfunction]
fn channel_table() -> Vec<Row> {
    CHANNELS.iter().map(|c| (c.name, c.unit, c.description)).collect()
}

/// `(name, unit, description)` of every beam parameter.
#[pyfunction]
fn beam_fields() -> Vec<Row> {
    rows(&BeamParams::FIELDS)
}

/// `(name, unit, description)` of every servo parameter.
#[pyfunction]
fn servo_fields() -> Vec<Row> {
    rows(&ServoParams::FIELDS)
}

/// `(name, has modal reduction, description)` of every beam scheme.
#[pyfunction]
fn beam_schemes() -> Vec<(&'static str, bool, &'static str)> {
    FdScheme::ALL.iter().map(|(s, name)| (*name, s.has_modal_reduction(), s.description())).collect()
}

/// `(name, has filters, runs in continuous time, is external, description)` of every controller kind.
#[pyfunction]
fn controller_kinds() -> Vec<(&'static str, bool, bool, bool, &'static str)> {
    LAWS.iter().map(|k| (k.name, k.has_filters, k.continuous, k.build.is_none(), k.description)).collect()
}

/// The spec's normalised JSON text (read, its numbers checked, written
/// back): the form every result file and FMU stores.
#[pyfunction]
fn normalize_spec(spec: &str) -> PyResult<String> {
    let spec = SimulationSpec::from_json(spec).map_err(to_py)?;
    spec.validate().map_err(to_py)?;
    Ok(spec.to_json())
}

/// The spec's digest (the FMU's GUID).
#[pyfunction]
fn spec_digest(spec: &str) -> PyResult<String> {
    Ok(SimulationSpec::from_json(spec).map_err(to_py)?.digest())
}

/// `(f [Hz], phase [rad])` arrays.
type FrequencyPhase<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// `(f [Hz], phase [rad])` of the piecewise-linear frequency schedule
/// through `points` `[(t s, f Hz), …]` at times `t` (the reference's own).
#[pyfunction]
fn frequency_schedule<'py>(
    py: Python<'py>,
    points: Vec<(f64, f64)>,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<FrequencyPhase<'py>> {
    let schedule = FrequencySchedule::new(points).map_err(to_py)?;
    let t = t.as_slice()?;
    let f: Vec<f64> = t.iter().map(|&v| schedule.frequency_hz(v)).collect();
    let phase: Vec<f64> = t.iter().map(|&v| schedule.phase(v)).collect();
    Ok((f.into_pyarray(py), phase.into_pyarray(py)))
}

/// A parameter struct from keyword arguments, by the core's field names
/// (serde refuses unknown and missing ones, naming them).
pub(crate) fn from_kwargs<T: serde::de::DeserializeOwned>(what: &str, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<T> {
    let mut map = serde_json::Map::new();
    for (key, value) in kwargs.into_iter().flat_map(|k| k.iter()) {
        let key: String = key.extract()?;
        let number = value.extract::<f64>().ok().and_then(serde_json::Number::from_f64).ok_or_else(|| {
            crate::errors::ParameterError::new_err(format!(
                "parameter `{key}` = {value} is not allowed: must be a finite number"
            ))
        })?;
        map.insert(key, serde_json::Value::Number(number));
    }
    serde_json::from_value(serde_json::Value::Object(map))
        .map_err(|e| crate::errors::ParameterError::new_err(format!("{what}: {e}")))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(channel_table, m)?)?;
    m.add_function(wrap_pyfunction!(beam_fields, m)?)?;
    m.add_function(wrap_pyfunction!(servo_fields, m)?)?;
    m.add_function(wrap_pyfunction!(beam_schemes, m)?)?;
    m.add_function(wrap_pyfunction!(controller_kinds, m)?)?;
    m.add_function(wrap_pyfunction!(normalize_spec, m)?)?;
    m.add_function(wrap_pyfunction!(spec_digest, m)?)?;
    m.add_function(wrap_pyfunction!(frequency_schedule, m)?)
}
