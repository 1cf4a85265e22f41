//! The run specification: everything a simulation needs, as one value.
//!
//! A [`SimulationSpec`] is the plant (beam parameters, scheme and size, servo),
//! the controller (registry kind, timing, rate, gain, filters), the reference
//! (amplitude, offset, frequency schedule, probe), the solver and the start.
//! It builds a [`Simulation`] and round-trips through one text form, JSON,
//! which every caller reads through this module: the Python bindings, the FMU
//! (its `resources/` file; the GUID is [`SimulationSpec::digest`]), the
//! real-time server and a result file, which stores the spec it ran so that
//! it re-runs bit for bit (numbers are written and read back exactly).
//!
//! The spec is the *prepared* run: the mold mass already matched, the filter
//! phases already designed. Preparation (design) lives above the core.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::beam::{self, FdScheme};
use crate::control::registry::{law_kind, EXTERNAL};
use crate::error::{Error, Result};
use crate::forces::EndStops;
use crate::friction::MoldFriction;
use crate::params::{BeamParams, ServoParams};
use crate::plant::Plant;
use crate::reference::{FrequencySchedule, Oscillation, Probe, Reference};
use crate::servo::Servo;
use crate::simulation::{Control, Options, Simulation, Start};
use crate::waveform::{HarmonicTerm, Waveform, MAX_HARMONIC_ORDER};

/// Most explicit substeps per control period that a friction's slope may
/// demand (see [`SimulationSpec::validate`]).
pub const MAX_FRICTION_SUBSTEPS: f64 = 1000.0;

/// Version of the text form written by [`SimulationSpec::to_json`].
pub const SPEC_FORMAT: u32 = 1;

/// A complete run (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// [`SPEC_FORMAT`] of the text it was read from.
    pub format: u32,
    /// Where the plant came from (a preset's name, a file), for people.
    pub name: String,
    pub plant: PlantSpec,
    pub controller: ControllerSpec,
    pub reference: ReferenceSpec,
    pub solver: SolverSpec,
    pub start: StartSpec,
    /// Simulated seconds of a batch run; `None` for a stepped one (FMU, real time).
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// Beam, servo and how the beam is discretized.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    pub beam: BeamParams,
    /// Beam scheme by name (see [`FdScheme::ALL`]).
    pub scheme: String,
    /// Cells (or polynomial degree, `spectral`) per half beam.
    pub n: usize,
    pub servo: ServoParams,
    /// Second-order spool (false: the spool follows the command at once).
    pub spool_dynamics: bool,
    /// The cylinder's end stops (None: the run ends where the piston reaches the chamber ends).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_stops: Option<EndStopSpec>,
    /// Friction between mold and strand (see [`crate::friction`]; None: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<MoldFriction>,
    /// An external force input on the mold, `F_ext` \[N, up positive\], and
    /// its value at the start (the static equilibrium carries it); set
    /// between steps with [`Simulation::set_external_force`] (the FMU's
    /// input). None: no such input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external_force: Option<f64>,
}

/// The end stops' contact (see [`crate::forces::EndStops`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndStopSpec {
    /// Where the piston meets a stop, `±position_m` \[m\], inside the half stroke.
    pub position_m: f64,
    /// Contact stiffness \[N/m\].
    pub stiffness_n_per_m: f64,
    /// Contact damping \[N·s/m\].
    pub damping_n_s_per_m: f64,
}

/// When the law acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Sampled at `rate_hz`, zero-order hold on the command.
    Discrete,
    /// In continuous time, integrated with the plant; outputs at `rate_hz`.
    Continuous,
}

/// The controller: a registry kind and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Registry name (see [`crate::control::LAWS`]); `none` for an external command.
    pub kind: String,
    pub timing: Timing,
    /// Sample rate \[Hz\] (continuous timing: output rate; `none`: step rate).
    pub rate_hz: f64,
    /// Proportional gain `K` \[m of spool per m of error\].
    #[serde(default)]
    pub gain: Option<f64>,
    /// Internal-model filters, in cascade order.
    #[serde(default)]
    pub filters: Vec<FilterSpec>,
    /// Filters stay on their harmonics when the reference frequency changes.
    #[serde(default = "yes")]
    pub follow_reference: bool,
    /// The mold-referenced tracking law's model (its kind only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<TrackingSpec>,
}

/// What the mold-tracking law knows of the beam (see [`crate::control::tracking`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSpec {
    /// `Ĥ(0)`, mold per piston displacement at rest \[-\].
    pub lever: f64,
    /// For each order `k = 1 … K`: `[scale, Re Ĥ, Im Ĥ]` points of the model's
    /// beam response `x_m/x_p` at `k` times the reference frequency times the scale.
    pub response: Vec<Vec<(f64, f64, f64)>>,
    /// `μ` \[1/s\]: rate of the correction learnt from the measured mold position (None: model only).
    #[serde(default)]
    pub adaptation_rate_per_s: Option<f64>,
    /// `λ` \[1/s\]: rate of the estimate of the beam's response from the measured positions.
    #[serde(default)]
    pub estimation_rate_per_s: Option<f64>,
}

fn yes() -> bool {
    true
}

/// One internal-model filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterSpec {
    /// \[Hz\]
    pub frequency_hz: f64,
    /// Width `ζ` \[-\].
    pub zeta: f64,
    /// Compensation phase `φ` \[deg\] (0: the sources' filter).
    pub phase_deg: f64,
}

/// The piston reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `offset + amplitude · sin(2π ∫ f dt)` (+ a probe).
    Oscillation {
        /// \[m\]
        amplitude: f64,
        /// \[m\]
        offset: f64,
        /// `[t s, f Hz]` breakpoints, piecewise linear; one point for a constant frequency.
        frequency_schedule: Vec<(f64, f64)>,
        #[serde(default)]
        probe: Option<ProbeSpec>,
        /// The shape of a period (left out: the sinusoid, so older specs read and digest the same).
        #[serde(default, skip_serializing_if = "WaveformSpec::is_sinusoidal")]
        waveform: WaveformSpec,
    },
    /// A constant value \[m\], changed by the caller between steps.
    Held { value: f64 },
}

/// The shape of one period of the oscillation (see [`crate::waveform`]).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum WaveformSpec {
    #[default]
    Sinusoidal,
    /// Piecewise sinusoidal; the mold rises for `T(1+α)/2`, falls for `T(1−α)/2`.
    Skewed { alpha: f64 },
    /// `Σ a_k sin(kθ + φ_k)`, scaled to the stroke.
    Harmonics { terms: Vec<HarmonicSpec> },
    /// One period sampled uniformly in phase (periodic cubic spline), scaled to the stroke.
    Table { samples: Vec<f64> },
}

/// One term of a harmonic waveform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HarmonicSpec {
    /// Read as any whole number so that a wrong one is refused by its key, not by the reader.
    pub order: i64,
    /// Relative amplitude \[-\].
    pub amplitude: f64,
    /// \[deg\]
    pub phase_deg: f64,
}

impl WaveformSpec {
    pub fn is_sinusoidal(&self) -> bool {
        matches!(self, WaveformSpec::Sinusoidal)
    }

    /// The waveform; errors name the key under `reference.waveform`.
    pub fn build(&self) -> Result<Waveform> {
        match self {
            WaveformSpec::Sinusoidal => Ok(Waveform::Sinusoidal),
            WaveformSpec::Skewed { alpha } => Waveform::skewed(*alpha),
            WaveformSpec::Harmonics { terms } => Waveform::harmonics(
                terms
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        let order = u32::try_from(t.order)
                            .ok()
                            .filter(|k| (1..=MAX_HARMONIC_ORDER).contains(k))
                            .ok_or_else(|| spec_error(&format!("reference.waveform.terms[{i}].order"),
                                format!("{}: must be a whole number in 1..={MAX_HARMONIC_ORDER}", t.order)))?;
                        Ok(HarmonicTerm { order, amplitude: t.amplitude, phase: t.phase_deg.to_radians() })
                    })
                    .collect::<Result<Vec<_>>>()?,
            ),
            WaveformSpec::Table { samples } => Waveform::table(samples.clone()),
        }
    }
}

/// `amplitude · cos(2π f t + phase)` added to the reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// \[m\]
    pub amplitude: f64,
    /// \[Hz\]
    pub frequency_hz: f64,
    /// \[deg\]
    pub phase_deg: f64,
}

/// Integrator and its step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// By name (see [`crate::simulation::INTEGRATOR_NAMES`]).
    pub integrator: String,
    /// Upper bound on the substep \[s\]; `None`: the integrator's own choice.
    #[serde(default)]
    pub max_step: Option<f64>,
    /// `modal-etd2` keeps the mechanical modes below this frequency \[Hz\].
    pub modal_cutoff_hz: f64,
}

/// The initial state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum StartSpec {
    Equilibrium,
    Pressures { pressure_a: f64, pressure_b: f64 },
}

/// Cells per half beam of an fd model that modal-etd2 reduces (its subspace iteration's reach).
pub const MODAL_MAX_CELLS: usize = 1500;

/// Computation a batch run may take, in state values advanced by one substep:
/// about 12 hours at [`SECONDS_PER_VALUE`].
const MAX_RUN_WORK: f64 = 3.3e12;

/// Cost of advancing one state value by one substep, measured with rk4 on fd
/// n = 600 (4800 values, 64 µs a substep on one core of the 2-core CI machine).
pub const SECONDS_PER_VALUE: f64 = 1.3e-8;

/// Filters whose frequencies differ by less than this fraction are one filter twice.
const DISTINCT_FILTERS: f64 = 1e-9;

/// serde's message in the words of the spec's reader: its Rust type names
/// (`f64`, `usize`, `internally tagged enum StartSpec`) mean nothing to them.
fn plain_words(message: &str) -> String {
    let mut text = message
        .replace("expected f64", "expected a number")
        .replace("expected usize", "expected a whole number ≥ 0")
        .replace("expected u32", "expected a whole number ≥ 0");
    if let Some(at) = text.find("expected internally tagged enum ") {
        let rest = &text[at + "expected internally tagged enum ".len()..];
        let end = rest.find(' ').unwrap_or(rest.len());
        text = format!("{}expected an object with a `kind`{}", &text[..at], &rest[end..]);
    }
    text
}

fn spec_error(key: &str, message: impl ToString) -> Error {
    Error::Spec {
        key: key.to_string(),
        message: message.to_string(),
    }
}

/// The sampled reference must carry its shape (see [`Waveform::check_sampling`]).
pub fn check_waveform_sampling(waveform: &WaveformSpec, top_hz: f64, rate_hz: f64) -> Result<()> {
    waveform.build()?.check_sampling(top_hz, rate_hz)
}

impl SimulationSpec {
    /// Reads the JSON text form; errors name the offending key.
    pub fn from_json(text: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let key = if path == "." { "(top level)".to_string() } else { path };
            spec_error(&key, plain_words(&e.into_inner().to_string()))
        })?;
        if spec.format != SPEC_FORMAT {
            return Err(spec_error("format", format!("{} is not a format this version reads ({SPEC_FORMAT})", spec.format)));
        }
        Ok(spec)
    }

    /// The JSON text form (pretty, keys in a fixed order).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a spec always serializes")
    }

    /// `{8-4-4-4-12}` hex digest (128-bit FNV-1a) of [`Self::to_json`]: the
    /// FMU's GUID, and a short name for a run.
    pub fn digest(&self) -> String {
        let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
        for b in self.to_json().bytes() {
            h ^= u128::from(b);
            h = h.wrapping_mul(0x0000000001000000000000000000013B);
        }
        let hex = format!("{h:032x}");
        format!("{{{}-{}-{}-{}-{}}}", &hex[0..8], &hex[8..12], &hex[12..16], &hex[16..20], &hex[20..32])
    }

    /// The coupled plant.
    pub fn build_plant(&self) -> Result<Plant> {
        let p = &self.plant;
        let scheme = FdScheme::from_name(&p.scheme)?;
        let beam = beam::finite_difference(p.beam, p.n, scheme)?;
        let mut plant = Plant::new(beam, Servo::new(p.servo)?, p.spool_dynamics);
        if let Some(s) = p.end_stops {
            plant = plant.with_force(Arc::new(EndStops {
                position: s.position_m,
                stiffness: s.stiffness_n_per_m,
                damping: s.damping_n_s_per_m,
            }))?;
        }
        if let Some(friction) = &p.friction {
            friction.validate("plant.friction")?;
            plant = plant.with_force(Arc::new(friction.clone()))?;
        }
        if let Some(force) = p.external_force {
            plant = plant.with_external_force()?;
            plant.set_external_force(force).map_err(|_| spec_error("plant.external_force", format!("{force}: must be a finite force of N")))?;
        }
        Ok(plant)
    }

    /// Where the command comes from, through the law registry.
    pub fn build_control(&self) -> Result<Control> {
        let c = &self.controller;
        let kind = law_kind(&c.kind)?;
        let rate_hz = c.rate_hz;
        let Some(build) = kind.build else {
            if c.timing != Timing::Discrete {
                return Err(spec_error("controller.timing", "continuous: an external command is sampled (use discrete)"));
            }
            return Ok(Control::External { rate_hz });
        };
        let law = build(c)?;
        Ok(match c.timing {
            Timing::Discrete => Control::Discrete { law, rate_hz },
            Timing::Continuous if kind.continuous => Control::Continuous {
                law,
                output_rate_hz: rate_hz,
            },
            Timing::Continuous => {
                return Err(spec_error("controller.timing", format!("continuous: the {} law is discrete only", c.kind)))
            }
        })
    }

    pub fn build_reference(&self) -> Result<Reference> {
        Ok(match &self.reference {
            ReferenceSpec::Oscillation {
                amplitude,
                offset,
                frequency_schedule,
                probe,
                waveform,
            } => Reference::Oscillation(Oscillation {
                amplitude: *amplitude,
                offset: *offset,
                frequency: FrequencySchedule::new(frequency_schedule.clone())?,
                probe: probe.map(|p| Probe {
                    amplitude: p.amplitude,
                    frequency_hz: p.frequency_hz,
                    phase: p.phase_deg.to_radians(),
                }),
                waveform: waveform.build()?,
                phase_shift: 0.0,
            }),
            ReferenceSpec::Held { value } => Reference::Held(*value),
        })
    }

    pub fn options(&self) -> Options {
        Options {
            start: match self.start {
                StartSpec::Equilibrium => Start::Equilibrium,
                StartSpec::Pressures { pressure_a, pressure_b } => Start::Pressures { pressure_a, pressure_b },
            },
            integrator: self.solver.integrator.clone(),
            max_step: self.solver.max_step,
            modal_cutoff_hz: self.solver.modal_cutoff_hz,
            filters_follow_reference: self.controller.follow_reference,
        }
    }

    /// Checks every number of the spec against the range the run is
    /// defined for, naming the key; the parameter structs check their own
    /// fields when the plant is built.
    pub fn validate(&self) -> Result<()> {
        let positive = |key: &str, v: f64, unit: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(spec_error(key, format!("{v}: must be a finite number of {unit} > 0")))
            }
        };
        let finite = |key: &str, v: f64, unit: &str| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(spec_error(key, format!("{v}: must be a finite number of {unit}")))
            }
        };
        if let Some(d) = self.duration_s {
            positive("duration_s", d, "seconds")?;
        }
        let c = &self.controller;
        positive("controller.rate_hz", c.rate_hz, "Hz")?;
        if let Some(k) = c.gain {
            positive("controller.gain", k, "m of spool per m of error")?;
        }
        let nyquist = 0.5 * c.rate_hz;
        let half_stroke = self.plant.servo.half_stroke;
        if let Some(stops) = &self.plant.end_stops {
            let servo = &self.plant.servo;
            if !(stops.position_m > 0.0 && stops.position_m < half_stroke) {
                return Err(spec_error("plant.end_stops.position_m", format!(
                    "{} m: must lie inside the half stroke plant.servo.half_stroke = {half_stroke} m",
                    stops.position_m)));
            }
            positive("plant.end_stops.stiffness_n_per_m", stops.stiffness_n_per_m, "N/m")?;
            if !(stops.damping_n_s_per_m.is_finite() && stops.damping_n_s_per_m >= 0.0) {
                return Err(spec_error("plant.end_stops.damping_n_s_per_m", format!(
                    "{}: must be a finite number of N·s/m ≥ 0", stops.damping_n_s_per_m)));
            }
            // The most the servo can push (the full pressure difference on the piston), with the weight it
            // holds at rest: pressed onto a stop by both, the piston must stay short of the chamber ends, where
            // the model ends. The weight is bounded by the servo's own limit (the plant refuses a heavier one).
            let force = 2.0 * servo.piston_area * (servo.supply_pressure - servo.tank_pressure).abs();
            let depth = force / stops.stiffness_n_per_m;
            if stops.position_m + depth >= half_stroke {
                return Err(spec_error("plant.end_stops.stiffness_n_per_m", format!(
                    "{} N/m: the servo's largest force {force:.0} N presses the piston {depth:.3e} m into a stop at \
                     {} m, beyond the half stroke {half_stroke} m; a stiffer stop or one further in",
                    stops.stiffness_n_per_m, stops.position_m)));
            }
        }
        if let Some(friction) = &self.plant.friction {
            friction.validate("plant.friction")?;
            self.check_friction_slope(friction)?;
            if let Some(end) = self.duration_s {
                // An event the run never reaches would be dropped without a word (a preset's step at 20 s in a
                // 12 s run): the user asked for it, so the run must hold it.
                if let Some((i, (field, t))) =
                    friction.events.iter().map(|e| e.start()).enumerate().find(|(_, (_, t))| *t >= end)
                {
                    return Err(spec_error(&format!("plant.friction.events[{i}].{field}"), format!(
                        "{t} s: at or after the end of the run (duration {end} s), so the event never happens; run \
                         longer than {t} s, or move the event inside the run")));
                }
            }
        }
        if let Some(force) = self.plant.external_force {
            finite("plant.external_force", force, "N")?;
        }
        for (i, f) in c.filters.iter().enumerate() {
            let key = |field: &str| format!("controller.filters[{i}].{field}");
            positive(&key("frequency_hz"), f.frequency_hz, "Hz")?;
            if f.frequency_hz >= nyquist {
                return Err(spec_error(
                    &key("frequency_hz"),
                    format!("{} Hz: must be below the Nyquist frequency {nyquist} Hz of controller.rate_hz", f.frequency_hz),
                ));
            }
            // Two internal models at one frequency make the loop's design singular (T has a double pole there).
            if let Some(j) = c.filters[..i]
                .iter()
                .position(|g| (g.frequency_hz - f.frequency_hz).abs() <= DISTINCT_FILTERS * f.frequency_hz)
            {
                return Err(spec_error(
                    &key("frequency_hz"),
                    format!("{} Hz: controller.filters[{j}] is at the same frequency; give each filter its own", f.frequency_hz),
                ));
            }
            if !(f.zeta > 0.0 && f.zeta <= 1.0) {
                return Err(spec_error(&key("zeta"), format!("{}: must be in (0, 1]", f.zeta)));
            }
            if !(f.phase_deg.abs() <= 180.0) {
                return Err(spec_error(&key("phase_deg"), format!("{} deg: must be within [-180, 180]", f.phase_deg)));
            }
        }
        if let ReferenceSpec::Oscillation {
            amplitude,
            offset,
            frequency_schedule,
            probe,
            waveform,
        } = &self.reference
        {
            let shape = waveform.build()?;
            if !(amplitude.is_finite() && *amplitude >= 0.0) {
                return Err(spec_error("reference.amplitude", format!("{amplitude} m: must be finite and >= 0")));
            }
            finite("reference.offset", *offset, "m")?;
            for (i, &(t, f)) in frequency_schedule.iter().enumerate() {
                if !(t.is_finite() && t >= 0.0) {
                    return Err(spec_error(&format!("reference.frequency_schedule[{i}]"), format!("t = {t} s: must be finite and >= 0")));
                }
                positive(&format!("reference.frequency_schedule[{i}]"), f, "Hz")?;
            }
            // Filters that follow the reference move by its frequency over its initial one.
            if let (Some(&(_, first)), Some(top)) = (
                frequency_schedule.first(),
                frequency_schedule.iter().map(|&(_, f)| f).reduce(f64::max),
            ) {
                if top >= nyquist {
                    return Err(spec_error(
                        "reference.frequency_schedule",
                        format!("reaches {top} Hz: must stay below the Nyquist frequency {nyquist} Hz"),
                    ));
                }
                shape.check_sampling(top, c.rate_hz)?;
                let scale = if c.follow_reference { top / first } else { 1.0 };
                for (i, f) in c.filters.iter().enumerate() {
                    if f.frequency_hz * scale >= nyquist {
                        return Err(spec_error(
                            &format!("controller.filters[{i}].frequency_hz"),
                            format!(
                                "{} Hz follows the reference up to {} Hz: must stay below the Nyquist frequency {nyquist} Hz",
                                f.frequency_hz,
                                f.frequency_hz * scale
                            ),
                        ));
                    }
                }
            }
            if let Some(p) = probe {
                finite("reference.probe.amplitude", p.amplitude, "m")?;
                positive("reference.probe.frequency_hz", p.frequency_hz, "Hz")?;
                finite("reference.probe.phase_deg", p.phase_deg, "degrees")?;
            }
            let probe = probe.map_or(0.0, |p| p.amplitude.abs());
            let (low, high) = shape.extent();
            let reach = offset.abs() + amplitude * low.abs().max(high) + probe;
            if reach >= half_stroke {
                return Err(spec_error(
                    "reference.amplitude",
                    format!(
                        "{amplitude} m (offset {offset} m, probe {probe} m) asks the piston to reach {reach} m: must stay \
                         inside the half stroke plant.servo.half_stroke = {half_stroke} m"
                    ),
                ));
            }
        } else if let ReferenceSpec::Held { value } = &self.reference {
            finite("reference.value", *value, "m")?;
            if value.abs() >= half_stroke {
                return Err(spec_error(
                    "reference.value",
                    format!("{value} m: must be inside the half stroke plant.servo.half_stroke = {half_stroke} m"),
                ));
            }
        }
        if let Some(t) = &c.tracking {
            self.validate_tracking(t)?;
        }
        if !crate::simulation::INTEGRATOR_NAMES.contains(&self.solver.integrator.as_str()) {
            return Err(spec_error(
                "solver.integrator",
                format!("{:?}: must be one of {}", self.solver.integrator, crate::simulation::INTEGRATOR_NAMES.join(", ")),
            ));
        }
        if let Some(h) = self.solver.max_step {
            positive("solver.max_step", h, "seconds")?;
        }
        if self.solver.integrator == crate::simulation::MODAL_ETD2
            && self.plant.scheme.starts_with("fd")
            && self.plant.n > MODAL_MAX_CELLS
        {
            return Err(spec_error(
                "plant.n",
                format!(
                    "{}: modal-etd2 finds the beam's modes by a subspace iteration that converges up to \
                     {MODAL_MAX_CELLS} cells per half beam (measured: 1800 converge on the shipped plants, 2000 \
                     do not); use fewer cells",
                    self.plant.n
                ),
            ));
        }
        positive("solver.modal_cutoff_hz", self.solver.modal_cutoff_hz, "Hz")?;
        if let StartSpec::Pressures { pressure_a, pressure_b } = self.start {
            let servo = &self.plant.servo;
            let (tank, supply) = (servo.tank_pressure, servo.supply_pressure);
            for (key, p) in [("start.pressure_a", pressure_a), ("start.pressure_b", pressure_b)] {
                if !(p >= tank && p <= supply) {
                    return Err(spec_error(
                        key,
                        format!(
                            "{p} Pa: a chamber's pressure lies between the tank and the supply pressure, \
                             plant.servo.tank_pressure = {tank} Pa and plant.servo.supply_pressure = {supply} Pa"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The tracking law follows the reference's orders `1 … K`: its filters
    /// sit there, it follows the reference's frequency, and its beam response
    /// covers every frequency scale the schedule reaches.
    /// The friction's steepest slope `∂f/∂v` is explicit in both integrators
    /// (`modal-etd2` refines its steps by it, `rk4` takes its stability step
    /// from it): on the mold it is a rate `slope / M`, and a rate that needs
    /// more than [`MAX_FRICTION_SUBSTEPS`] substeps per control period would
    /// run for hours. Refused up front, with the way out.
    fn check_friction_slope(&self, friction: &MoldFriction) -> Result<()> {
        use crate::forces::{ForceElement, ForceKind};
        let ForceKind::Nonlinear { damping_bound, .. } = friction.kind() else { return Ok(()) };
        let rate = damping_bound / self.plant.beam.mold_mass;
        let substeps = rate / self.controller.rate_hz;
        if substeps > MAX_FRICTION_SUBSTEPS {
            return Err(spec_error("plant.friction.params.regularization_speed", format!(
                "{:e} m/s: the friction's slope {damping_bound:.3e} N·s/m (solid_force / regularization_speed + eta A \
                 / d) on the {:.0} kg mold is a rate of {rate:.3e} 1/s, {substeps:.3e} explicit substeps per control \
                 period (at most {MAX_FRICTION_SUBSTEPS}); a larger regularization_speed, or a smaller solid_force \
                 or viscous coefficient eta A / d",
                friction.params.regularization_speed, self.plant.beam.mold_mass)));
        }
        Ok(())
    }

    fn validate_tracking(&self, t: &TrackingSpec) -> Result<()> {
        let c = &self.controller;
        let ReferenceSpec::Oscillation { frequency_schedule, .. } = &self.reference else {
            return Err(spec_error("reference.kind", "held: the mold-tracking law follows an oscillation's waveform"));
        };
        if !c.follow_reference {
            return Err(spec_error("controller.follow_reference", "false: the mold-tracking law's internal models sit on \
                                   the reference's harmonics and must follow its frequency"));
        }
        let orders = t.response.len();
        let f0 = frequency_schedule.first().map_or(f64::NAN, |p| p.1);
        let mut found = vec![false; orders + 1];
        for (i, f) in c.filters.iter().enumerate() {
            let k = (f.frequency_hz / f0).round();
            if !(k >= 1.0 && k <= orders as f64 && (f.frequency_hz - k * f0).abs() <= DISTINCT_FILTERS * f.frequency_hz) {
                return Err(spec_error(
                    &format!("controller.filters[{i}].frequency_hz"),
                    format!("{} Hz: the mold-tracking law's filters sit at the orders 1..{orders} of the reference's \
                             {f0} Hz", f.frequency_hz),
                ));
            }
            found[k as usize] = true;
        }
        if let Some(k) = (1..=orders).find(|&k| !found[k]) {
            return Err(spec_error("controller.filters", format!("no filter at order {k} ({} Hz): the mold-tracking \
                                   law needs one at every order it tracks", k as f64 * f0)));
        }
        if !(t.lever.is_finite() && t.lever != 0.0) {
            return Err(spec_error("controller.tracking.lever", format!("{}: must be finite and not 0", t.lever)));
        }
        for (key, rate) in [("adaptation_rate_per_s", t.adaptation_rate_per_s), ("estimation_rate_per_s", t.estimation_rate_per_s)] {
            if let Some(v) = rate {
                // Both are rates of slow phasor dynamics: below the sample rate by far, or the step overshoots.
                if !(v.is_finite() && v > 0.0 && v * 20.0 <= c.rate_hz) {
                    return Err(spec_error(&format!("controller.tracking.{key}"), format!(
                        "{v} 1/s: must be finite, > 0 and at most controller.rate_hz / 20 = {} 1/s", c.rate_hz / 20.0)));
                }
            }
        }
        let scales: Vec<f64> = frequency_schedule.iter().map(|p| p.1 / f0).collect();
        let (lo, hi) = scales.iter().fold((1.0f64, 1.0f64), |(a, b), &s| (a.min(s), b.max(s)));
        for (i, points) in t.response.iter().enumerate() {
            let key = format!("controller.tracking.response[{i}]");
            let table = crate::control::ResponseTable::new(
                points.iter().map(|&(s, re, im)| (s, num_complex::Complex64::new(re, im))).collect(),
            )
            .map_err(|e| spec_error(&key, e))?;
            let (a, b) = table.span();
            if !(a <= lo * (1.0 + 1e-12) && b >= hi * (1.0 - 1e-12)) {
                return Err(spec_error(&key, format!("covers frequency scales {a}..{b}: the schedule reaches {lo}..{hi} \
                                                     of the first frequency")));
            }
        }
        Ok(())
    }

    /// The simulation, at its initial state.
    pub fn build(&self) -> Result<Simulation> {
        self.validate()?;
        let sim = Simulation::new(self.build_plant()?, self.build_control()?, self.build_reference()?, &self.options())?;
        if let Some(duration) = self.duration_s {
            let periods = duration * self.controller.rate_hz;
            let total = periods * sim.substeps() as f64;
            let work = total * sim.state().len() as f64;
            if work > MAX_RUN_WORK {
                return Err(spec_error(
                    "duration_s",
                    format!(
                        "{duration} s takes {periods:.3e} control periods of {} substeps on {} state values: about {:.0} \
                         hours of computation (~{SECONDS_PER_VALUE:e} s per value and substep), more than the {:.0} hours a batch \
                         run may take; shorten the run, or lower the rate or the cells",
                        sim.substeps(),
                        sim.state().len(),
                        work * SECONDS_PER_VALUE / 3600.0,
                        MAX_RUN_WORK * SECONDS_PER_VALUE / 3600.0,
                    ),
                ));
            }
        }
        Ok(sim)
    }

    /// Whether the command comes from outside.
    pub fn is_external(&self) -> bool {
        self.controller.kind == EXTERNAL
    }
}
