//! The real-time loop (`moldosc serve`): a simulation stepped in wall-clock
//! time on its own native thread, so Python (the OPC UA server, the CLI)
//! never holds it up.

use moldosc_rt::{RealtimeError, RealtimeOptions, Runner, Status};
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::simulation::{snapshot_from_dict, snapshot_to_dict, PySimulation};

fn err(e: RealtimeError) -> PyErr {
    match e {
        // What the system refused of what the user asked for (`--realtime`, `--cpu`): a parameter error.
        RealtimeError::Scheduling(text) => crate::errors::ParameterError::new_err(text),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

#[pyclass(name = "Realtime", module = "moldosc._core")]
pub struct PyRealtime {
    runner: Runner,
}

fn status_dict<'py>(py: Python<'py>, s: &Status) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("running", s.running)?;
    d.set_item("steps", s.steps)?;
    d.set_item("late_steps", s.late_steps)?;
    d.set_item("steps_without_command", s.steps_without_command)?;
    d.set_item("lateness_worst_s", s.lateness.worst())?;
    d.set_item("lateness_p999_s", s.lateness.quantile(0.999))?;
    d.set_item("lateness_median_s", s.lateness.quantile(0.5))?;
    d.set_item("watchdog_tripped", s.watchdog_tripped)?;
    d.set_item("watchdog_trips", s.watchdog_trips)?;
    d.set_item("stalls", s.stalls)?;
    d.set_item("stalled_s", s.stalled_s)?;
    d.set_item("sim_time_s", s.sim_time)?;
    d.set_item("error", s.error.clone())?;
    d.set_item("scheduling", s.scheduling.clone())?;
    d.set_item("longest_silence_steps", s.longest_silence_steps)?;
    d.set_item("silences", s.silences.to_vec())?;
    d.set_item("on_end_stop", s.on_end_stop)?;
    d.set_item("end_stop_steps", s.end_stop_steps)?;
    let p = &s.packets;
    let packets = PyDict::new(py);
    for (k, v) in [
        ("received", p.received),
        ("applied", p.applied),
        ("truncated", p.truncated),
        ("malformed", p.malformed),
        ("out_of_range", p.out_of_range),
        ("duplicate", p.duplicate),
        ("stale", p.stale),
        ("unauthenticated", p.unauthenticated),
        ("not_allowed", p.not_allowed),
        ("hellos", p.hellos),
        ("hellos_dropped", p.hellos_dropped),
        ("sent", p.sent),
        ("send_errors", p.send_errors),
    ] {
        packets.set_item(k, v)?;
    }
    d.set_item("packets", packets)?;
    Ok(d)
}

#[pymethods]
impl PyRealtime {
    /// Steps a copy of `simulation` at its own control rate. `external`: the
    /// command comes from clients (UDP packets, `write_command`), and after
    /// `watchdog_s` of silence the valve goes to the holding command.
    /// `key`: 32 bytes; then only authenticated (version 3, bound to the run's nonce) packets are read; without
    /// one, version 1 (unauthenticated: the Python layer allows that on loopback behind an insecure flag only). `allow`: the only source
    /// addresses read (empty: any).
    #[new]
    /// `realtime_priority`: SCHED_FIFO at that priority for the loop's thread, `cpu` its CPU, the memory locked.
    #[pyo3(signature = (simulation, *, external, watchdog_s, udp=None, record=false, record_limit=50_000_000, live=0, key=None, allow=Vec::new(), realtime_priority=None, cpu=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        simulation: &PySimulation,
        external: bool,
        watchdog_s: f64,
        udp: Option<String>,
        record: bool,
        record_limit: usize,
        live: usize,
        key: Option<Vec<u8>>,
        allow: Vec<String>,
        realtime_priority: Option<i32>,
        cpu: Option<usize>,
    ) -> PyResult<Self> {
        let sim = simulation.inner.clone();
        let udp = match udp {
            Some(text) => Some(text.parse().map_err(|_| PyValueError::new_err(format!("udp = {text:?}: expected HOST:PORT, e.g. 127.0.0.1:5005")))?),
            None => None,
        };
        let key: Option<moldosc_rt::packet::Key> = match key {
            Some(bytes) => Some(bytes.as_slice().try_into().map_err(|_| {
                PyValueError::new_err(format!("key: {} bytes; the UDP key is 32 bytes", bytes.len()))
            })?),
            None => None,
        };
        let allow = allow
            .iter()
            .map(|a| a.parse().map_err(|_| PyValueError::new_err(format!("allow: {a:?} is not an IP address"))))
            .collect::<PyResult<Vec<std::net::IpAddr>>>()?;
        let options = RealtimeOptions {
            rate_hz: 1.0 / sim.period(),
            external,
            watchdog_s,
            safe_command: sim.command(),
            command_limit: sim.plant().servo().params().spool_limit,
            udp,
            key,
            allow,
            scheduling: realtime_priority.map(|priority| moldosc_rt::scheduling::Scheduling { priority, cpu }),
            record,
            record_limit,
            live,
            end_stops: simulation.spec.plant.end_stops.map(|s| s.position_m),
        };
        Ok(Self {
            runner: Runner::spawn(sim, options).map_err(err)?,
        })
    }

    /// `HOST:PORT` the UDP fast path listens on (None without it).
    /// Channel names of `take_recording`'s rows (the core's channel names).
    #[staticmethod]
    fn recorded_channels() -> Vec<&'static str> {
        moldosc_rt::runner::RECORDED_CHANNELS.to_vec()
    }

    #[getter]
    fn udp_address(&self) -> Option<String> {
        self.runner.udp_address().map(|a| a.to_string())
    }

    fn start(&self) -> PyResult<()> {
        self.runner.run(true).map_err(err)
    }

    fn pause(&self) -> PyResult<()> {
        self.runner.run(false).map_err(err)
    }

    /// Back to the static equilibrium the loop started from.
    fn reset(&self) -> PyResult<()> {
        self.runner.reset().map_err(err)
    }

    /// Stops the loop for good and joins its thread.
    fn stop(&mut self, py: Python<'_>) {
        let runner = &mut self.runner;
        py.detach(|| runner.shutdown());
    }

    /// Internal controller: the reference's stroke amplitude [m] and frequency [Hz], phase-continuously.
    fn set_oscillation(&self, amplitude: f64, frequency_hz: f64) -> PyResult<()> {
        self.runner.set_oscillation(amplitude, frequency_hz).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Internal controller, skewed waveform: its modification ratio α, from the piston's next top dead centre.
    fn set_waveform_alpha(&self, alpha: f64) -> PyResult<()> {
        self.runner.set_waveform_alpha(alpha).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Internal P + filters: the filters' width ζ from the next step.
    fn set_filter_zeta(&self, zeta: f64) -> PyResult<()> {
        self.runner.set_filter_zeta(zeta).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn write_command(&self, command: f64) -> PyResult<()> {
        self.runner.write_command(command).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        status_dict(py, &self.runner.status())
    }

    /// The latest outputs (after the last step), or None before the first.
    fn outputs<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(s) = self.runner.latest() else { return Ok(None) };
        let d = PyDict::new(py);
        let p = &s.plant;
        for (k, v) in [
            ("time", s.time),
            ("reference", s.reference),
            ("piston", p.piston),
            ("mold", p.mold),
            ("mold_velocity", p.mold_velocity),
            ("pressure_a", p.pressure_a),
            ("pressure_b", p.pressure_b),
            ("spool", p.spool),
            ("command", s.command),
            ("mold_force", p.mold_force),
        ] {
            d.set_item(k, v)?;
        }
        Ok(Some(d))
    }

    fn save<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        snapshot_to_dict(py, self.runner.save().map_err(err)?)
    }

    fn restore(&self, snapshot: &Bound<'_, PyDict>) -> PyResult<()> {
        self.runner.restore(snapshot_from_dict(snapshot)?).map_err(err)
    }

    /// Recorded samples as a (channels, n) array in `recorded_channels()` order (emptied).
    fn take_recording<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        rows_array(py, self.runner.take_recording())
    }

    /// The live tap's samples since the last take as a (channels, n) array, and how many it dropped since
    /// (the reader fell more than `live` samples behind).
    fn take_live<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, u64)> {
        let (rows, dropped) = self.runner.take_live();
        Ok((rows_array(py, rows)?, dropped))
    }
}

fn rows_array(py: Python<'_>, rows: Vec<moldosc_rt::runner::Row>) -> PyResult<Bound<'_, PyAny>> {
    let n = rows.len();
    let flat: Vec<f64> = rows.into_iter().flatten().collect();
    flat.into_pyarray(py).reshape([n, moldosc_rt::runner::RECORDED_CHANNELS.len()])?.call_method0("transpose")
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRealtime>()
}
