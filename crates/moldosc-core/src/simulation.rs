//! Closed-loop simulation: plant, controller and integrator, advanced one
//! sample period at a time.
//!
//! The stepping API is what a co-simulation master or a real-time loop needs:
//! [`Simulation::step`] reads the plant, applies the control law (or the
//! externally set command) and advances one period; the whole state can be
//! saved ([`Simulation::snapshot`]) and restored ([`Simulation::restore`]).
//! With a discrete controller the command is held (zero-order hold) over the
//! period, which the integrator divides into equal substeps no longer than its
//! stability limit for the plant's fastest mode.

use crate::control::{Command, ContinuousLaw, DiscreteLaw, FeedbackLaw, Measured};
use crate::error::{Error, Result};
use crate::integrate::{self, Etd2, FixedStep, Integrator, OdeSystem, StepController, StepLimits};
use crate::linalg::central_differences;
use crate::plant::{Plant, PlantOutputs};
use crate::reduced::{ModalStepper, ReducedPlant};
pub use crate::reference::{FrequencySchedule, Oscillation, Probe, Reference};

/// User-facing name of the reduced-plant exponential integrator.
pub const MODAL_ETD2: &str = "modal-etd2";

/// Longest step of `modal-etd2` \[s\]: one 2 kHz control period, the step its
/// accuracy was measured at (0.2 µm on the testbed); slower control rates
/// are divided into steps no longer than this.
pub const MODAL_STEP: f64 = 5e-4;

/// What bounds the regular step of `modal-etd2`: its accuracy step
/// [`MODAL_STEP`] (the exponential step is exact on the linear part for any
/// step; where a stiff force element acts, [`ModalStepper`] refines it).
pub fn modal_step_limits() -> StepLimits {
    StepLimits {
        stability: None,
        accuracy: Some(MODAL_STEP),
    }
}

/// Every integrator a simulation accepts, by name.
pub const INTEGRATOR_NAMES: [&str; 2] = ["rk4", MODAL_ETD2];

/// Where the command comes from and how time is sampled.
#[derive(Debug, Clone)]
pub enum Control {
    /// The law in discrete time at `rate_hz`, zero-order hold on the command.
    Discrete { law: Box<dyn FeedbackLaw>, rate_hz: f64 },
    /// The law in continuous time; outputs are sampled at `output_rate_hz`.
    Continuous { law: Box<dyn FeedbackLaw>, output_rate_hz: f64 },
    /// No controller: the caller sets the spool command between steps of
    /// `1/rate_hz` (co-simulation, an external production controller).
    External { rate_hz: f64 },
}

/// The initial state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// The closed loop's static equilibrium at `r(0)`: beam sagging under
    /// gravity, chambers holding the weight, controller at rest.
    Equilibrium,
    /// Beam at its static sag with the piston at rest at `x_p = 0`, the spool
    /// centred and the chambers at the given pressures \[Pa\] (the sources' start).
    Pressures { pressure_a: f64, pressure_b: f64 },
}

/// Options of a simulation besides the plant and the control.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub start: Start,
    /// Integrator name (see [`integrate::INTEGRATORS`]).
    pub integrator: String,
    /// Upper bound on the integration substep \[s\]; `None` uses the
    /// integrator's stability limit for this plant (`rk4`) or [`MODAL_STEP`]
    /// (`modal-etd2`).
    pub max_step: Option<f64>,
    /// Modes of the mechanics kept by `modal-etd2`: those below this frequency \[Hz\].
    pub modal_cutoff_hz: f64,
    /// Keep every filter on its harmonic of the reference, `ω_i(t) = ω_i(0)
    /// f_r(t)/f_r(0)`, when the reference frequency changes (SPEC §5.4).
    pub filters_follow_reference: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            start: Start::Equilibrium,
            integrator: "rk4".to_string(),
            max_step: None,
            modal_cutoff_hz: 2_000.0,
            filters_follow_reference: true,
        }
    }
}

/// What one sample records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time: f64,
    pub reference: f64,
    pub plant: PlantOutputs,
    /// Spool command `u` \[m\].
    pub command: f64,
    /// What the internal-model filters add to the error, `q = u/K − e` \[m\].
    pub filter_output: f64,
}

/// A saved simulation state (see [`Simulation::snapshot`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub time: f64,
    pub command: f64,
    pub filter_output: f64,
    /// Plant state, then continuous controller states.
    pub state: Vec<f64>,
    /// Discrete controller states.
    pub controller: Vec<f64>,
    /// Control updates made so far.
    pub samples: u64,
}

#[derive(Debug, Clone)]
enum Law {
    Discrete(Box<dyn DiscreteLaw>),
    Continuous(Box<dyn ContinuousLaw>),
    External,
}

/// The plant with a held command over one substep.
struct HeldCommand<'a> {
    plant: &'a Plant,
    command: f64,
}

impl OdeSystem for HeldCommand<'_> {
    fn len(&self) -> usize {
        self.plant.state_len()
    }
    fn rhs(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        self.plant.rhs_at(t, x, self.command, out)
    }
}

/// Plant and continuous controller as one system.
struct ClosedLoop<'a> {
    plant: &'a Plant,
    controller: &'a dyn ContinuousLaw,
    reference: &'a Reference,
    /// Reference frequency the filters are tuned to at scale 1 \[Hz\], if they follow it.
    followed: Option<f64>,
    uses_mold: bool,
}

impl OdeSystem for ClosedLoop<'_> {
    fn len(&self) -> usize {
        self.plant.state_len() + self.controller.state_len()
    }
    fn rhs(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        let n = self.plant.state_len();
        let measured = Measured {
            time: t,
            reference: self.reference.value(t),
            piston: self.plant.piston(x),
            mold: self.uses_mold.then(|| self.plant.outputs(&x[..n], 0.0).mold),
            frequency_scale: frequency_scale(self.reference, self.followed, t),
            phase: self.reference.waveform_phase(t),
        };
        let u = self.controller.output(&x[n..], &measured).spool;
        self.plant.rhs_at(t, &x[..n], u, &mut out[..n])?;
        self.controller.derivatives(&x[n..], &measured, &mut out[n..]);
        Ok(())
    }
}

/// How the plant's state is advanced.
enum Stepper {
    /// A general integrator on the full state.
    Full(Box<dyn Integrator + Send + Sync>),
    /// ETD2 on the modal reduction.
    Reduced(Box<ModalStepper>),
}

impl Clone for Stepper {
    fn clone(&self) -> Self {
        match self {
            Stepper::Full(i) => Stepper::Full(i.clone_boxed()),
            Stepper::Reduced(r) => Stepper::Reduced(r.clone()),
        }
    }
}

/// Where a stiff force element acts, the modal step divides each substep
/// into `refinement` more ([`ModalStepper`]): bounded as any substeps are.
fn check_refinement(substeps: usize, refinement: usize, period: f64, plant: &Plant) -> Result<()> {
    let refined = substeps.saturating_mul(refinement);
    if refinement == 1 || refined <= MAX_SUBSTEPS {
        return Ok(());
    }
    let names: Vec<&str> = plant.force_elements().map(|f| f.name()).collect();
    Err(Error::Spec {
        key: "plant.end_stops".to_string(),
        message: format!(
            "{}: {refined} substeps per {period:e} s period where they act, at most {MAX_SUBSTEPS}: too stiff or \
             too damped for the modal step; a softer or less damped contact",
            names.join(", ")
        ),
    })
}

/// Substeps a control period may take. A step ends in rounding well before a
/// million substeps per period (the state moves by ~1e-16 of itself per step),
/// and the run would take a second of computation per simulated period.
pub const MAX_SUBSTEPS: usize = 1_000_000;

fn check_substeps(substeps: usize, period: f64, options: &Options) -> Result<()> {
    if substeps <= MAX_SUBSTEPS {
        return Ok(());
    }
    let message = format!(
        "{substeps} substeps per {period:e} s control period: at most {MAX_SUBSTEPS} (a step of at least {:e} s)",
        period / MAX_SUBSTEPS as f64
    );
    let key = match options.max_step {
        Some(h) if (period / h).ceil() as usize == substeps => "solver.max_step",
        // The integrator's stability limit asks for them: the model is too stiff for it.
        _ => "solver.integrator",
    };
    Err(Error::Spec {
        key: key.to_string(),
        message: if key == "solver.integrator" {
            format!("{}: {message}; the model is too stiff for it: fewer cells or modal-etd2", options.integrator)
        } else {
            format!("{:e} s gives {message}", options.max_step.unwrap_or(f64::NAN))
        },
    })
}

/// Ends of [`Simulation::advance_to`] within this fraction of a sample period of a sample time are
/// snapped onto it (0.5 ns at 2 kHz: far above any rounding of a communication time, far below
/// anything physical).
pub const SAMPLE_SNAP: f64 = 1e-6;

/// Plant + controller + integrator.
#[derive(Clone)]
pub struct Simulation {
    plant: Plant,
    law: Law,
    reference: Reference,
    stepper: Stepper,
    period: f64,
    substeps: usize,
    time: f64,
    state: Vec<f64>,
    command: f64,
    filter_output: f64,
    /// Reference frequency the filters are tuned to at scale 1 \[Hz\], if they follow it.
    followed: Option<f64>,
    /// Whether the law reads the mold position.
    uses_mold: bool,
    /// Control updates made so far: the next is due at `samples · period`.
    samples: u64,
    /// `N` on the reduced plant's varying rows at the start of a period
    /// (evaluated with the outputs, reused by the first substep).
    known_start: Vec<f64>,
}

/// Filter frequencies over their nominal values at `t`.
fn frequency_scale(reference: &Reference, followed: Option<f64>, t: f64) -> f64 {
    match (followed, reference.frequency_hz(t)) {
        (Some(f0), Some(f)) => f / f0,
        _ => 1.0,
    }
}

impl Simulation {
    pub fn new(plant: Plant, control: Control, reference: Reference, options: &Options) -> Result<Self> {
        reference.validate()?;
        let uses_mold = match &control {
            Control::Discrete { law, .. } | Control::Continuous { law, .. } => law.uses_mold(),
            Control::External { .. } => false,
        };
        let (law, rate) = match &control {
            Control::Discrete { law, rate_hz } => {
                check_rate("control rate", *rate_hz)?;
                (Law::Discrete(law.discretize(1.0 / rate_hz)?), *rate_hz)
            }
            Control::Continuous { law, output_rate_hz } => {
                check_rate("output rate", *output_rate_hz)?;
                (Law::Continuous(law.continuous()?), *output_rate_hz)
            }
            Control::External { rate_hz } => {
                check_rate("step rate", *rate_hz)?;
                (Law::External, *rate_hz)
            }
        };
        let period = 1.0 / rate;
        let controller_states = match &law {
            Law::Continuous(c) => c.state_len(),
            _ => 0,
        };
        let controller = FixedStep::new(options.max_step)?;
        let mut known_start = Vec::new();
        let (stepper, len, substeps) = if options.integrator == MODAL_ETD2 {
            // A continuous law is integrated with the plant's full state, which the modal step does not carry.
            if matches!(law, Law::Continuous(_)) {
                return Err(Error::argument(
                    "integrator",
                    MODAL_ETD2,
                    "used with discrete or external control (continuous timing needs rk4)",
                ));
            }
            let reduced = ReducedPlant::new(plant.clone(), options.modal_cutoff_hz)?;
            let substeps = controller.substeps(period, &modal_step_limits());
            let len = reduced.state_len();
            known_start = vec![0.0; integrate::Semilinear::varying(&reduced).len()];
            let stepper = ModalStepper::new(reduced, period / substeps as f64, &controller);
            (Stepper::Reduced(Box::new(stepper)), len, substeps)
        } else {
            let len = plant.state_len() + controller_states;
            let integrator = integrate::by_name(&options.integrator, len)?;
            let substeps = controller.substeps(period, &integrator.step_limits(plant.rate_bound()));
            (Stepper::Full(integrator), len, substeps)
        };
        check_substeps(substeps, period, options)?;
        if let Stepper::Reduced(r) = &stepper {
            check_refinement(substeps, r.refinement(), period, &plant)?;
        }
        let mut sim = Self {
            plant,
            law,
            reference,
            stepper,
            period,
            substeps,
            time: 0.0,
            state: vec![0.0; len],
            command: 0.0,
            filter_output: 0.0,
            followed: None,
            uses_mold,
            samples: 0,
            known_start,
        };
        if options.filters_follow_reference {
            sim.followed = sim.reference.frequency_hz(0.0);
        }
        if let Law::Discrete(c) = &mut sim.law {
            c.set_reference(&sim.reference)?;
        }
        sim.initialize(options.start)?;
        Ok(sim)
    }

    fn initialize(&mut self, start: Start) -> Result<()> {
        let n = self.plant.state_len();
        let r0 = self.reference.value(0.0);
        let (plant_state, command) = match start {
            Start::Equilibrium => {
                let (_, holding) = self.plant.equilibrium(0.0)?;
                let piston = match &self.law {
                    Law::Discrete(_) | Law::Continuous(_) => r0 - holding / self.dc_gain(),
                    Law::External => r0,
                };
                self.plant.equilibrium(piston)?
            }
            Start::Pressures { pressure_a, pressure_b } => {
                let (mut state, _) = self.plant.equilibrium(0.0)?;
                let servo = self.plant.servo();
                for (name, p) in [("initial pressure_a", pressure_a), ("initial pressure_b", pressure_b)] {
                    let (lo, hi) = (servo.params().tank_pressure, servo.params().supply_pressure);
                    if !(p >= lo && p <= hi) {
                        return Err(Error::argument(name, format!("{p} Pa"), "within [tank_pressure, supply_pressure]"));
                    }
                }
                self.plant.set_hydraulics(&mut state, pressure_a, pressure_b, 0.0);
                (state, 0.0)
            }
        };
        match &self.stepper {
            Stepper::Full(_) => self.state[..n].copy_from_slice(&plant_state),
            Stepper::Reduced(r) => self.state = r.plant().reduce(&plant_state),
        }
        let error = r0 - self.plant.piston(&plant_state);
        match &mut self.law {
            Law::Discrete(c) => c.settle(error),
            Law::Continuous(c) => c.settle(error, &mut self.state[n..]),
            Law::External => {}
        }
        self.command = command;
        self.filter_output = 0.0;
        Ok(())
    }

    fn dc_gain(&self) -> f64 {
        match &self.law {
            Law::Discrete(c) => c.dc_gain(),
            Law::Continuous(c) => c.dc_gain(),
            Law::External => 1.0,
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    /// The sample (control) period \[s\].
    pub fn period(&self) -> f64 {
        self.period
    }
    /// Integration substeps per period.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
    /// User-facing name of the integrator.
    pub fn integrator_name(&self) -> &'static str {
        match &self.stepper {
            Stepper::Full(i) => i.name(),
            Stepper::Reduced(_) => MODAL_ETD2,
        }
    }

    /// Declared order of the integrator.
    pub fn integrator_order(&self) -> u32 {
        match &self.stepper {
            Stepper::Full(i) => i.order(),
            Stepper::Reduced(_) => Etd2::ORDER,
        }
    }

    /// The modal reduction, for `modal-etd2`.
    pub fn reduced_plant(&self) -> Option<&ReducedPlant> {
        match &self.stepper {
            Stepper::Reduced(r) => Some(r.plant()),
            Stepper::Full(_) => None,
        }
    }

    /// Piston position \[m\] in the current state.
    fn piston_now(&self) -> f64 {
        match &self.stepper {
            Stepper::Full(_) => self.plant.piston(&self.state),
            Stepper::Reduced(r) => r.plant().piston_at(self.time, &self.state),
        }
    }

    pub fn state(&self) -> &[f64] {
        &self.state
    }
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The discrete law, if the law runs in discrete time.
    pub fn discrete_law(&self) -> Option<&dyn DiscreteLaw> {
        match &self.law {
            Law::Discrete(c) => Some(c.as_ref()),
            _ => None,
        }
    }

    /// Replaces the reference from the next step on.
    pub fn set_reference(&mut self, reference: Reference) -> Result<()> {
        reference.validate()?;
        if let (Law::Discrete(c), Some(f0), Reference::Oscillation(o)) = (&self.law, self.followed, &reference) {
            if let Some((lo, hi)) = c.frequency_scales() {
                let tol = 1e-12 * hi;
                if let Some(&(_, f)) =
                    o.frequency.breakpoints().iter().find(|&&(_, f)| !(f / f0 >= lo - tol && f / f0 <= hi + tol))
                {
                    return Err(Error::Spec {
                        key: "reference.frequency_schedule".into(),
                        message: format!(
                            "{f} Hz: the control law was designed for {} … {} Hz (its beam response is tabulated \
                             there); the reference is unchanged",
                            lo * f0,
                            hi * f0
                        ),
                    });
                }
            }
        }
        if let Law::Discrete(c) = &mut self.law {
            c.set_reference(&reference)?;
        }
        self.reference = reference;
        Ok(())
    }

    /// Changes the width `ζ` of every filter of a discrete law, from the next step.
    pub fn set_filter_zeta(&mut self, zeta: f64) -> Result<()> {
        self.set_law_parameter("imc_zeta", zeta)
    }

    /// Changes a named parameter of a discrete law while running, from the next step.
    pub fn set_law_parameter(&mut self, name: &str, value: f64) -> Result<()> {
        match &mut self.law {
            Law::Discrete(c) => c.set_parameter(name, value),
            _ => Err(Error::Unsupported {
                what: format!("changing `{name}` while running"),
                context: "a continuous or external controller",
            }),
        }
    }

    /// Sets the spool command \[m\] of an [`Control::External`] simulation.
    /// Sets the external force on the mold `F_ext` \[N\] for the steps that
    /// follow (see [`Plant::set_external_force`]).
    pub fn set_external_force(&mut self, force: f64) -> Result<()> {
        self.plant.set_external_force(force)
    }

    pub fn set_command(&mut self, command: f64) -> Result<()> {
        if !matches!(self.law, Law::External) {
            return Err(Error::argument("command", command, "set only without an internal controller"));
        }
        if !command.is_finite() {
            return Err(Error::argument("command", command, "finite"));
        }
        self.command = command;
        Ok(())
    }

    /// Applies the control law at the current time, records the sample and
    /// advances the state by one period.
    pub fn step(&mut self) -> Result<Sample> {
        let n = self.plant.state_len();
        let reference = self.update_law()?;
        let (outputs, start) = match &self.stepper {
            Stepper::Reduced(r) => {
                let outputs = r
                    .plant()
                    .outputs_and_remainder_at(self.time, &self.state, self.command, &mut self.known_start)
                    .map_err(|cause| self.diverged(cause))?;
                (outputs, true)
            }
            Stepper::Full(_) => (self.plant.outputs_at(self.time, &self.state[..n], self.command), false),
        };
        let sample = Sample {
            time: self.time,
            reference,
            plant: outputs,
            command: self.command,
            filter_output: self.filter_output,
        };
        let start_time = self.time;
        self.integrate(self.period, start).map_err(|cause| self.diverged(cause))?;
        // On the sample grid, time is k·period exactly (as advance_to keeps it).
        let k = (start_time / self.period).round();
        self.time = if (start_time - k * self.period).abs() <= 1e-9 * self.period {
            (k + 1.0) * self.period
        } else {
            start_time + self.period
        };
        self.samples = (self.time / self.period).round() as u64;
        Ok(sample)
    }

    /// Applies the control law at the current time; returns the reference.
    fn update_law(&mut self) -> Result<f64> {
        let n = self.plant.state_len();
        if matches!(self.law, Law::External) {
            return Ok(self.reference.value(self.time));
        }
        let measured = Measured {
            time: self.time,
            reference: self.reference.value(self.time),
            piston: self.piston_now(),
            mold: if self.uses_mold { Some(self.outputs()?.mold) } else { None },
            frequency_scale: frequency_scale(&self.reference, self.followed, self.time),
            phase: self.reference.waveform_phase(self.time),
        };
        let command = match &mut self.law {
            Law::Discrete(c) => {
                c.set_frequency_scale(measured.frequency_scale).map_err(|cause| Error::Diverged {
                    time: self.time,
                    cause: format!("the filters cannot follow the reference: {cause}"),
                })?;
                c.update(&measured)
            }
            Law::Continuous(c) => c.output(&self.state[n..], &measured),
            Law::External => unreachable!("handled above"),
        };
        Command {
            spool: self.command,
            filter_output: self.filter_output,
        } = command;
        Ok(measured.reference)
    }

    /// Advances to `end` \[s\] (a co-simulation communication point, which
    /// need not fall on a sample): the control law is applied at every
    /// sample time `k · period` on the way and its command held in between;
    /// an external command is held over the whole span.
    pub fn advance_to(&mut self, end: f64) -> Result<()> {
        let tol = 1e-9 * self.period;
        // An end this close to a sample time is that sample time: how a caller forms its times (an FMI
        // master's `t += h` drifts ~1e-10 s over 10⁶ steps) must not decide whether the sample there is
        // taken before or after the caller's next input. Both sides then compute it as `k · period`.
        let k = (end / self.period).round();
        let end = if (end - k * self.period).abs() <= SAMPLE_SNAP * self.period { k * self.period } else { end };
        if !(end.is_finite() && end >= self.time - tol) {
            return Err(Error::argument(
                "end time",
                format!("{end} s (now {} s)", self.time),
                "finite and not before the current time",
            ));
        }
        while self.time < end - tol {
            let due = self.samples as f64 * self.period;
            if self.time >= due - tol {
                self.update_law()?;
                self.samples += 1;
            }
            let stop = (self.samples as f64 * self.period).min(end);
            if stop - self.time > tol {
                self.integrate(stop - self.time, false).map_err(|cause| self.diverged(cause))?;
            }
            self.time = stop;
        }
        Ok(())
    }

    /// The plant's outputs at the current state and command.
    pub fn outputs(&self) -> Result<PlantOutputs> {
        match &self.stepper {
            Stepper::Reduced(r) => {
                r.plant().outputs_at(self.time, &self.state, self.command).map_err(|cause| self.diverged(cause))
            }
            Stepper::Full(_) => Ok(self.plant.outputs_at(self.time, &self.state[..self.plant.state_len()], self.command)),
        }
    }

    /// The spool command \[m\] applied now.
    pub fn command(&self) -> f64 {
        self.command
    }

    /// Integrates `span` \[s\] with the command held, in equal substeps no
    /// longer than the regular one. `known_start`: whether `self.known_start`
    /// holds the reduced plant's remainder at the current state (checked
    /// inside the stroke; the first substep then skips one evaluation).
    fn integrate(&mut self, span: f64, known_start: bool) -> Result<()> {
        let regular = self.period / self.substeps as f64;
        let (substeps, h) = if (span - self.period).abs() <= 1e-9 * self.period {
            (self.substeps, regular)
        } else {
            let substeps = (span / regular * (1.0 - 1e-12)).ceil().max(1.0) as usize;
            (substeps, span / substeps as f64)
        };
        let n = self.plant.state_len();
        let start = self.time;
        for k in 0..substeps {
            let t = start + k as f64 * h;
            match (&mut self.stepper, &self.law) {
                (Stepper::Reduced(r), _) => {
                    let start = (known_start && k == 0).then_some(self.known_start.as_slice());
                    r.step(t, h, &mut self.state, self.command, start)?;
                }
                (Stepper::Full(integrator), Law::Continuous(c)) => {
                    let system = ClosedLoop {
                        plant: &self.plant,
                        controller: c.as_ref(),
                        reference: &self.reference,
                        followed: self.followed,
                        uses_mold: self.uses_mold,
                    };
                    integrator.step(&system, t, h, &mut self.state)?;
                    self.plant.project(&mut self.state[..n]);
                }
                (Stepper::Full(integrator), _) => {
                    let system = HeldCommand {
                        plant: &self.plant,
                        command: self.command,
                    };
                    integrator.step(&system, t, h, &mut self.state[..n])?;
                    self.plant.project(&mut self.state[..n]);
                }
            }
            self.time = t + h;
            if let Some(i) = self.state.iter().position(|v| !v.is_finite()) {
                return Err(Error::argument(
                    "state",
                    format!("component {i} = {}", self.state[i]),
                    "finite (the integration blew up: is the loop unstable?)",
                ));
            }
        }
        self.time = start + span;
        Ok(())
    }

    fn diverged(&self, cause: Error) -> Error {
        let half_stroke = self.plant.servo().params().half_stroke;
        // The state is the one before the failing step; the position the step reached is the plant's refusal's.
        let (at_stroke, position) = match &cause {
            Error::PistonOutsideStroke { position, .. } => (true, *position),
            _ => (false, self.piston_now()),
        };
        if at_stroke || !(position.abs() < half_stroke) {
            Error::OutOfStroke {
                time: self.time,
                position,
                half_stroke,
            }
        } else {
            Error::Diverged {
                time: self.time,
                cause: cause.to_string(),
            }
        }
    }

    /// Advances `steps` periods, handing every sample to `record`.
    pub fn run(&mut self, steps: usize, mut record: impl FnMut(&Sample)) -> Result<()> {
        for _ in 0..steps {
            let sample = self.step()?;
            record(&sample);
        }
        Ok(())
    }

    /// The complete state, to be restored later with [`Self::restore`].
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            time: self.time,
            command: self.command,
            filter_output: self.filter_output,
            state: self.state.clone(),
            controller: match &self.law {
                Law::Discrete(c) => c.state(),
                _ => Vec::new(),
            },
            samples: self.samples,
        }
    }

    pub fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        let controller_len = match &self.law {
            Law::Discrete(c) => c.state_len(),
            _ => 0,
        };
        if snapshot.state.len() != self.state.len() || snapshot.controller.len() != controller_len {
            return Err(Error::argument(
                "snapshot",
                format!("{} state and {} controller values", snapshot.state.len(), snapshot.controller.len()),
                "taken from a simulation of the same plant and controller",
            ));
        }
        if !(snapshot.time.is_finite() && snapshot.state.iter().chain(&snapshot.controller).all(|v| v.is_finite())) {
            return Err(Error::argument("snapshot", "non-finite values", "finite"));
        }
        self.time = snapshot.time;
        self.samples = snapshot.samples;
        self.command = snapshot.command;
        self.filter_output = snapshot.filter_output;
        self.state.copy_from_slice(&snapshot.state);
        if let Law::Discrete(c) = &mut self.law {
            c.set_state(&snapshot.controller);
        }
        Ok(())
    }

    /// Right-hand side of the system integrated over a period at time `t`:
    /// the closed loop for a continuous controller, the reduced plant for
    /// `modal-etd2`, otherwise the plant with the current held command.
    /// Exposed for reference integrators.
    pub fn rhs(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        if x.len() != self.state.len() || out.len() != self.state.len() {
            return Err(Error::argument("state length", x.len(), "the simulation's state length"));
        }
        match (&self.stepper, &self.law) {
            (Stepper::Reduced(r), _) => r.plant().rhs_at(t, x, self.command, out),
            (Stepper::Full(_), Law::Continuous(c)) => ClosedLoop {
                plant: &self.plant,
                controller: c.as_ref(),
                reference: &self.reference,
                followed: self.followed,
                uses_mold: self.uses_mold,
            }
            .rhs(t, x, out),
            (Stepper::Full(_), _) => self.plant.rhs_at(t, x, self.command, out),
        }
    }

    /// Dense Jacobian of [`Self::rhs`] by central differences, row-major.
    pub fn jacobian(&self, t: f64, x: &[f64]) -> Result<Vec<f64>> {
        let len = self.state.len();
        let jac = central_differences(x, len, 1e-3, |probe, out| self.rhs(t, probe, out))?;
        Ok(jac.transpose().as_slice().to_vec())
    }
}

fn check_rate(name: &'static str, rate: f64) -> Result<()> {
    if rate.is_finite() && rate > 0.0 {
        Ok(())
    } else {
        Err(Error::argument(name, format!("{rate} Hz"), "finite and > 0"))
    }
}
