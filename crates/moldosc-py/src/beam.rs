//! Beam models: parameters, analytic response, finite-difference models.

use moldosc_core::beam::{self, AnalyticBeam, BeamResponse, DiscreteBeam, DofField, FdScheme, Side};
use moldosc_core::linalg::Triplets;
use moldosc_core::BeamParams;
use num_complex::Complex64;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::to_py;

/// `(x_m/x_p, F_b/x_p)` as two complex NumPy arrays.
pub(crate) type ResponseArrays<'py> = (Bound<'py, PyArray1<Complex64>>, Bound<'py, PyArray1<Complex64>>);

/// Physical parameters of the beam and mold, SI units (see the core's docs).
#[pyclass(name = "BeamParams", module = "moldosc._core", frozen)]
#[derive(Clone)]
pub struct PyBeamParams {
    pub(crate) inner: BeamParams,
}

#[pymethods]
impl PyBeamParams {
    /// Every field of the core's table (`beam_fields()`) by keyword, SI units.
    #[new]
    #[pyo3(signature = (**fields))]
    fn new(fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let inner: BeamParams = crate::tables::from_kwargs("BeamParams", fields)?;
        inner.validate().map_err(to_py)?;
        Ok(Self { inner })
    }

    /// Derived quantities: m_b [kg/m], ρI [kg·m], EI [N·m²], k'Ga [N].
    fn derived<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("mass_per_length", self.inner.mass_per_length())?;
        d.set_item("rotary_inertia", self.inner.rotary_inertia())?;
        d.set_item("bending_stiffness", self.inner.bending_stiffness())?;
        d.set_item("shear_stiffness", self.inner.shear_stiffness())?;
        Ok(d)
    }
}

fn responses<'py, F>(
    py: Python<'py>,
    s: PyReadonlyArray1<'py, Complex64>,
    f: F,
) -> PyResult<ResponseArrays<'py>>
where
    F: Fn(Complex64) -> moldosc_core::Result<BeamResponse> + Sync,
{
    let s: Vec<Complex64> = s.as_slice()?.to_vec();
    let out = py
        .detach(|| s.iter().map(|&z| f(z)).collect::<moldosc_core::Result<Vec<_>>>())
        .map_err(to_py)?;
    let mold: Vec<Complex64> = out.iter().map(|r| r.mold).collect();
    let force: Vec<Complex64> = out.iter().map(|r| r.piston_force).collect();
    Ok((mold.into_pyarray(py), force.into_pyarray(py)))
}

/// Analytic response at complex frequencies `s` [rad/s]: (x_m/x_p, F_b/x_p [N/m]).
#[pyfunction]
fn analytic_response<'py>(
    py: Python<'py>,
    params: &PyBeamParams,
    s: PyReadonlyArray1<'py, Complex64>,
) -> PyResult<ResponseArrays<'py>> {
    let model = AnalyticBeam::new(params.inner).map_err(to_py)?;
    responses(py, s, |z| model.response(z))
}

/// Closed-form static gravity response with the piston held: (x_m [m], F_b [N]).
#[pyfunction]
fn analytic_static_gravity(params: &PyBeamParams) -> PyResult<(f64, f64)> {
    let model = AnalyticBeam::new(params.inner).map_err(to_py)?;
    Ok(model.static_gravity_response())
}

/// Names of the finite-difference schemes.
#[pyfunction]
fn fd_schemes() -> Vec<&'static str> {
    FdScheme::ALL.iter().map(|(_, n)| *n).collect()
}

fn triplets_to_py<'py>(py: Python<'py>, t: &Triplets) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let rows: Vec<i64> = t.entries.iter().map(|e| e.0 as i64).collect();
    let cols: Vec<i64> = t.entries.iter().map(|e| e.1 as i64).collect();
    let vals: Vec<f64> = t.entries.iter().map(|e| e.2).collect();
    d.set_item("rows", rows.into_pyarray(py))?;
    d.set_item("cols", cols.into_pyarray(py))?;
    d.set_item("values", vals.into_pyarray(py))?;
    d.set_item("shape", (t.rows, t.cols))?;
    Ok(d)
}

/// A finite-difference beam with `n` cells per half beam.
#[pyclass(name = "FdBeam", module = "moldosc._core", frozen)]
pub struct PyFdBeam {
    inner: DiscreteBeam,
}

#[pymethods]
impl PyFdBeam {
    #[new]
    fn new(params: &PyBeamParams, n: usize, scheme: &str) -> PyResult<Self> {
        let scheme = FdScheme::from_name(scheme).map_err(to_py)?;
        let inner = beam::finite_difference(params.inner, n, scheme).map_err(to_py)?;
        Ok(Self { inner })
    }

    #[getter]
    fn cells(&self) -> usize {
        self.inner.cells()
    }
    #[getter]
    fn scheme(&self) -> &'static str {
        self.inner.scheme().name()
    }
    #[getter]
    fn mold_dof(&self) -> usize {
        self.inner.mold_dof()
    }
    #[getter]
    fn piston_end_mass(&self) -> f64 {
        self.inner.piston_end_mass()
    }
    /// Position of each unknown along the beam, −l (piston) … +l (mold) [m].
    #[getter]
    fn dof_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let x: Vec<f64> = self.inner.dofs().iter().map(|d| d.x).collect();
        x.into_pyarray(py)
    }
    /// Field of each unknown: "y" (displacement, m) or "psi" (angle, rad).
    #[getter]
    fn dof_fields(&self) -> Vec<&'static str> {
        self.inner
            .dofs()
            .iter()
            .map(|d| match d.field {
                DofField::Displacement => "y",
                DofField::Angle => "psi",
            })
            .collect()
    }
    /// Side of each unknown: "left", "pivot" or "right".
    #[getter]
    fn dof_sides(&self) -> Vec<&'static str> {
        self.inner
            .dofs()
            .iter()
            .map(|d| match d.side {
                Side::Left => "left",
                Side::Pivot => "pivot",
                Side::Right => "right",
            })
            .collect()
    }

    /// Response at complex frequencies `s` [rad/s]: (x_m/x_p, F_b/x_p [N/m]).
    fn response<'py>(
        &self,
        py: Python<'py>,
        s: PyReadonlyArray1<'py, Complex64>,
    ) -> PyResult<ResponseArrays<'py>> {
        responses(py, s, |z| self.inner.response(z))
    }

    /// Static solution for a held piston position [m] and gravity [m/s²]:
    /// (unknowns, x_m [m], F_b [N]).
    fn static_response<'py>(
        &self,
        py: Python<'py>,
        x_p: f64,
        gravity: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, f64)> {
        let r = self.inner.static_response(x_p, gravity).map_err(to_py)?;
        Ok((r.q.into_pyarray(py), r.mold, r.piston_force))
    }

    /// Second-order form: mass, damping (diagonals), stiffness (triplets), loads.
    fn second_order<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("mass", self.inner.mass().to_vec().into_pyarray(py))?;
        d.set_item("damping", self.inner.damping().to_vec().into_pyarray(py))?;
        d.set_item("stiffness", triplets_to_py(py, self.inner.stiffness())?)?;
        d.set_item("load_piston", self.inner.load_piston().to_vec().into_pyarray(py))?;
        d.set_item("load_gravity", self.inner.load_gravity().to_vec().into_pyarray(py))?;
        Ok(d)
    }

    /// State space: dict of A, B, C, D as triplets; inputs [x_p, g],
    /// outputs [x_m, v_m, F_b], state [q, q̇].
    fn state_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let ss = py.detach(|| self.inner.state_space());
        let d = PyDict::new(py);
        d.set_item("A", triplets_to_py(py, &ss.a)?)?;
        d.set_item("B", triplets_to_py(py, &ss.b)?)?;
        d.set_item("C", triplets_to_py(py, &ss.c)?)?;
        d.set_item("D", triplets_to_py(py, &ss.d)?)?;
        Ok(d)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBeamParams>()?;
    m.add_class::<PyFdBeam>()?;
    m.add_function(wrap_pyfunction!(analytic_response, m)?)?;
    m.add_function(wrap_pyfunction!(analytic_static_gravity, m)?)?;
    m.add_function(wrap_pyfunction!(fd_schemes, m)?)?;
    Ok(())
}
