//! One FMU instance: its FMI state machine, parameters, input and the core
//! simulation it steps. No C types here (see `api.rs`).

use moldosc_core::simulation::{Reference, Simulation, Snapshot, SAMPLE_SNAP};

use crate::config::{ControllerKind, FmuConfig};
use crate::error::FmuError;
use crate::refused;
use crate::variables::{variables, Causality, Role, Variable, OUTPUTS};

/// The longest communication step one `fmi2DoStep` takes \[s of simulated time\]. A master's call must come
/// back: the plant costs about 2 ms of computation per simulated second on the testbed (more for a finer
/// beam), so `fmi2DoStep(0, 1e9)` would run for weeks. One hour of plant time is far beyond any control
/// period, and ~7 s of work on the testbed; a longer span is refused: split it into steps. Stated in
/// modelDescription.xml (the description and a vendor annotation) and the README.
pub const MAX_STEP_S: f64 = 3600.0;

/// The FMI 2.0 co-simulation states an instance moves through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Instantiated,
    Initialization,
    StepComplete,
    Terminated,
    /// A step failed (the simulation diverged): only reset or free are allowed.
    Failed,
}

/// A saved instance state (`fmi2GetFMUstate`): in any phase before
/// termination, so also the parameters and input set before initialization
/// (as the Reference-FMUs allow), and the simulation once there is one.
#[derive(Debug, Clone)]
pub struct SavedState {
    spec: moldosc_core::SimulationSpec,
    initial_piston: f64,
    input: f64,
    input_set: bool,
    /// `F_ext` as last set \[N\] (0 without the input).
    external_force: f64,
    phase: Phase,
    /// The simulation's state and the last command, from fmi2ExitInitializationMode on.
    running: Option<(Snapshot, f64)>,
}

pub struct Instance {
    pub config: FmuConfig,
    nominal: FmuConfig,
    variables: Vec<Variable>,
    pub phase: Phase,
    start_time: f64,
    /// The stop time of fmi2SetupExperiment, if defined: no step may go beyond it (FMI 2.0 §4.2.2).
    stop_time: Option<f64>,
    input: f64,
    /// Whether the importer set the input (without a controller, an input never set is the
    /// holding command of the parameters as they are at fmi2ExitInitializationMode).
    input_set: bool,
    /// `F_ext` \[N\]: the start value of the spec until the simulation is built, then the plant's.
    external_force: f64,
    initial_piston: f64,
    sim: Option<Simulation>,
    /// Outputs at the current communication point.
    outputs: [f64; OUTPUTS.len()],
    /// Outputs of the equilibrium the parameters set so far give, read in Initialization Mode
    /// (they are InitialUnknowns); dropped when a parameter or the input changes.
    provisional: Option<[f64; OUTPUTS.len()]>,
}

impl Instance {
    pub fn new(config: FmuConfig) -> Self {
        let variables = variables(&config);
        let input = variables.iter().find(|v| v.role == Role::Input).and_then(|v| v.start).unwrap_or(0.0);
        let external_force = config.spec.plant.external_force.unwrap_or(0.0);
        Self {
            nominal: config.clone(),
            config,
            variables,
            phase: Phase::Instantiated,
            start_time: 0.0,
            stop_time: None,
            input,
            input_set: false,
            external_force,
            initial_piston: 0.0,
            sim: None,
            outputs: [0.0; OUTPUTS.len()],
            provisional: None,
        }
    }

    /// Back to the freshly instantiated state with the start values.
    pub fn reset(&mut self) {
        *self = Self::new(self.nominal.clone());
    }

    pub fn setup(&mut self, start_time: f64, stop_time: Option<f64>) -> Result<(), FmuError> {
        if self.phase != Phase::Instantiated {
            return Err(refused!("fmi2SetupExperiment is allowed only after instantiation, not in {:?}", self.phase));
        }
        // The sample clock snaps a communication time within SAMPLE_SNAP of a period onto the sample: a start
        // time so large that a double cannot resolve that (its spacing there is |t| ε) would drift instead.
        let period = 1.0 / self.config.spec.controller.rate_hz;
        let latest = SAMPLE_SNAP * period / f64::EPSILON;
        if !(start_time.is_finite() && start_time.abs() <= latest) {
            return Err(refused!(
                "start time {start_time:e} s: must be finite and within ±{latest:.4e} s (beyond, a double cannot \
                 resolve the {period:e} s sample period to {SAMPLE_SNAP:e} of itself)"
            ));
        }
        if let Some(stop) = stop_time {
            if !(stop.is_finite() && stop >= start_time) {
                return Err(refused!("stop time {stop} s: must be finite and not before the start time {start_time} s"));
            }
            if stop > start_time && self.config.spec.plant.friction.is_some() {
                // The core's rule for a run of known length, as `simulate` applies it: a friction event the
                // experiment never reaches is refused, not dropped without a word.
                let mut run = self.config.spec.clone();
                run.duration_s = Some(stop - start_time);
                run.validate().map_err(|e| refused!("stop time {stop} s (a run of {} s): {e}", stop - start_time))?;
            }
        }
        self.start_time = start_time;
        self.stop_time = stop_time;
        Ok(())
    }

    fn variable(&self, vr: u32) -> Result<&Variable, FmuError> {
        self.variables
            .iter()
            .find(|v| v.value_reference == vr)
            .ok_or_else(|| refused!("unknown value reference {vr} (this FMU has {} real variables)", self.variables.len()))
    }

    pub fn time(&self) -> f64 {
        self.start_time + self.sim.as_ref().map_or(0.0, |s| s.time())
    }

    pub fn get_real(&mut self, vr: u32) -> Result<f64, FmuError> {
        let role = self.variable(vr)?.role;
        if let (Role::Output(k), None) = (role, &self.sim) {
            if self.phase != Phase::Initialization {
                return Err(refused!("outputs are available from fmi2EnterInitializationMode on (state now {:?})",
                                    self.phase));
            }
            return Ok(self.provisional_outputs()?[k]);
        }
        let plant = &self.config.spec.plant;
        Ok(match role {
            Role::Time => self.time(),
            Role::Input => self.input,
            Role::ExternalForce => self.external_force,
            Role::Output(k) => self.outputs[k],
            Role::Beam(i) => plant.beam.field(i).ok_or("beam parameter")?,
            Role::Servo(i) => plant.servo.field(i).ok_or("servo parameter")?,
            Role::Friction(i) => plant.friction.as_ref().and_then(|f| f.params.field(i)).ok_or("friction parameter")?,
            Role::Gain => self.config.gain(),
            Role::ImcZeta => self.config.imc_zeta(),
            Role::InitialPiston => self.initial_piston,
        })
    }

    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), FmuError> {
        let v = self.variable(vr)?.clone();
        if !value.is_finite() {
            return Err(refused!("{} = {value} rejected: must be finite", v.name));
        }
        match v.causality {
            Causality::Input => {
                if matches!(self.phase, Phase::Terminated | Phase::Failed) {
                    return Err(refused!("{} cannot be set in state {:?}", v.name, self.phase));
                }
                if v.role == Role::ExternalForce {
                    // Before the simulation is built the value is the start the equilibrium carries.
                    match self.sim.as_mut() {
                        Some(sim) => sim.set_external_force(value)?,
                        None => self.config.spec.plant.external_force = Some(value),
                    }
                    self.external_force = value;
                    self.provisional = None;
                    return Ok(());
                }
                // What the input can be: the spool's travel for a valve command, the stroke for a reference. A
                // value refused leaves the input as it was (FMI 2.0 §2.1.3: fmi2Error, the instance goes on).
                let servo = &self.config.spec.plant.servo;
                let (limit, what) = match self.config.controller {
                    ControllerKind::None => (servo.spool_limit, "the spool's travel"),
                    _ => (servo.half_stroke, "the piston's half stroke"),
                };
                if value.abs() > limit {
                    return Err(refused!("{} = {value} m rejected: beyond {what} ±{limit} m; the input keeps {} m",
                                        v.name, self.input));
                }
                self.input = value;
                self.input_set = true;
                self.provisional = None;
                Ok(())
            }
            Causality::Parameter => {
                if !matches!(self.phase, Phase::Instantiated | Phase::Initialization) {
                    return Err(refused!(
                        "{} is a fixed parameter: set it before fmi2ExitInitializationMode (state now {:?})",
                        v.name, self.phase
                    ));
                }
                if let Some(range) = v.range.filter(|r| !r.contains(value)) {
                    return Err(refused!(
                        "{} = {value} {} rejected: must be within {} {} (the configuration's range); it keeps {}",
                        v.name, v.unit, range.allowed(), v.unit, self.get_real(vr)?
                    ));
                }
                let spec = &mut self.config.spec;
                match v.role {
                    Role::Beam(i) => *spec.plant.beam.field_mut(i).ok_or("beam parameter")? = value,
                    Role::Servo(i) => *spec.plant.servo.field_mut(i).ok_or("servo parameter")? = value,
                    Role::Friction(i) => {
                        let friction = spec.plant.friction.as_mut().ok_or("friction parameter")?;
                        *friction.params.field_mut(i).ok_or("friction parameter")? = value;
                    }
                    Role::Gain => spec.controller.gain = Some(value),
                    Role::ImcZeta => spec.controller.filters.iter_mut().for_each(|f| f.zeta = value),
                    Role::InitialPiston => self.initial_piston = value,
                    _ => unreachable!("parameter role"),
                }
                self.provisional = None;
                Ok(())
            }
            Causality::Independent | Causality::Output => Err(refused!("{} is an {:?}: it cannot be set", v.name, v.causality)),
        }
    }

    pub fn enter_initialization(&mut self) -> Result<(), FmuError> {
        if self.phase != Phase::Instantiated {
            return Err(refused!("fmi2EnterInitializationMode is not allowed in state {:?}", self.phase));
        }
        self.phase = Phase::Initialization;
        Ok(())
    }

    /// Builds the plant and the loop from the parameters as set, starting
    /// at the static equilibrium for the current input.
    pub fn exit_initialization(&mut self) -> Result<(), FmuError> {
        if self.phase != Phase::Initialization {
            return Err(refused!("fmi2ExitInitializationMode is not allowed in state {:?}", self.phase));
        }
        let sim = self.build()?;
        if self.config.controller == ControllerKind::None && !self.input_set {
            self.input = sim.command();
        }
        self.sim = Some(sim);
        self.refresh_outputs()?;
        self.provisional = None;
        self.phase = Phase::StepComplete;
        Ok(())
    }

    fn build(&self) -> Result<Simulation, FmuError> {
        // Without a controller the equilibrium holds the piston where asked; with one, at the input r.
        let value = if self.config.controller == ControllerKind::None { self.initial_piston } else { self.input };
        self.config.initial_simulation(value).map_err(|e| format!("the parameters do not make a plant: {e}").into())
    }

    fn provisional_outputs(&mut self) -> Result<[f64; OUTPUTS.len()], FmuError> {
        if let Some(outputs) = self.provisional {
            return Ok(outputs);
        }
        let outputs = outputs_of(&self.build()?)?;
        self.provisional = Some(outputs);
        Ok(outputs)
    }

    fn refresh_outputs(&mut self) -> Result<(), FmuError> {
        self.outputs = outputs_of(self.sim.as_ref().ok_or("no simulation")?)?;
        Ok(())
    }

    /// `fmi2DoStep`: advance from `t` by `h`, the input held.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), FmuError> {
        if self.phase != Phase::StepComplete {
            return Err(refused!("fmi2DoStep is not allowed in state {:?}", self.phase));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(refused!("communication step {h} s: must be finite and > 0"));
        }
        if h > MAX_STEP_S {
            return Err(refused!(
                "communication step {h:e} s: one fmi2DoStep spans at most {MAX_STEP_S} s of simulated time (so that \
                 the call returns: ~2 ms of computation per simulated second); split it into several steps"
            ));
        }
        let now = self.time();
        if !(t.is_finite() && (t - now).abs() <= 1e-9 * now.abs().max(1.0)) {
            return Err(refused!("fmi2DoStep at t = {t} s but the FMU is at {now} s"));
        }
        if let Some(stop) = self.stop_time {
            // A master's `t += h` may overshoot its stop time by rounding: a millionth of the step (and a few
            // units in the last place of the stop time) is that, not a step past it.
            let slack = (1e-6 * h).max(4.0 * f64::EPSILON * stop.abs());
            if t + h > stop + slack {
                return Err(refused!(
                    "fmi2DoStep from t = {t} s by {h} s ends at {} s, past the stop time {stop} s set by \
                     fmi2SetupExperiment (stopTimeDefined): FMI 2.0 allows no step beyond it",
                    t + h
                ));
            }
        }
        let controller = self.config.controller;
        let input = self.input;
        let sim = self.sim.as_mut().ok_or("no simulation")?;
        // From the FMU's own clock, not the master's `t` (equal to within rounding, checked above).
        let end = sim.time() + h;
        let result = match controller {
            ControllerKind::None => sim.set_command(input),
            _ => sim.set_reference(Reference::Held(input)),
        }
        .and_then(|_| sim.advance_to(end));
        if let Err(e) = result {
            self.phase = Phase::Failed;
            return Err(refused!("step from t = {t} s by {h} s failed: {e}"));
        }
        self.refresh_outputs()
    }

    pub fn terminate(&mut self) -> Result<(), FmuError> {
        if !matches!(self.phase, Phase::StepComplete | Phase::Failed | Phase::Initialization) {
            return Err(refused!("fmi2Terminate is not allowed in state {:?}", self.phase));
        }
        self.phase = Phase::Terminated;
        Ok(())
    }

    pub fn save(&self) -> Result<SavedState, FmuError> {
        if self.phase == Phase::Terminated {
            return Err(refused!("fmi2GetFMUstate is not allowed in state {:?}", self.phase));
        }
        Ok(SavedState {
            spec: self.config.spec.clone(),
            initial_piston: self.initial_piston,
            input: self.input,
            input_set: self.input_set,
            external_force: self.external_force,
            phase: if self.phase == Phase::Failed { Phase::StepComplete } else { self.phase },
            running: self.sim.as_ref().map(|sim| (sim.snapshot(), self.outputs[7])),
        })
    }

    /// `fmi2SetFMUstate`: the instance as it was when `saved` was taken, in
    /// any phase before termination (a state saved before initialization
    /// takes the instance back there; one saved after it builds the
    /// simulation of its parameters if this instance has none yet).
    pub fn restore(&mut self, saved: &SavedState) -> Result<(), FmuError> {
        if self.phase == Phase::Terminated {
            return Err(refused!("fmi2SetFMUstate is not allowed in state {:?}", self.phase));
        }
        let mut config = FmuConfig::new(saved.spec.clone())?;
        if config.controller != self.config.controller {
            return Err("fmi2SetFMUstate: the state belongs to an FMU with another controller".into());
        }
        // The ranges are this FMU's (a state carries values, not rules), and hold for a state's values too: a
        // serialized state is bytes from anywhere.
        config.ranges = self.config.ranges.clone();
        for v in variables(&config) {
            if let (Some(range), Some(value)) = (v.range, v.start) {
                if !range.contains(value) {
                    return Err(refused!("fmi2SetFMUstate: the state's {} = {value} {} is outside {} {}",
                                        v.name, v.unit, range.allowed(), v.unit));
                }
            }
        }
        // A running simulation is kept only for a state of the same parameters (another instance's state
        // may carry others): else it is built from the state's.
        let same_plant = self.config.spec == saved.spec;
        let (phase, sim_before) = (self.phase, self.sim.take());
        self.config = config;
        self.initial_piston = saved.initial_piston;
        self.input = saved.input;
        self.input_set = saved.input_set;
        self.external_force = saved.external_force;
        self.provisional = None;
        let Some((snapshot, last_command)) = &saved.running else {
            self.phase = saved.phase;
            return Ok(());
        };
        let mut sim = match sim_before {
            Some(sim) if same_plant => sim,
            _ => self.build().inspect_err(|_| self.phase = phase)?,
        };
        if let Err(e) = sim.restore(snapshot).and_then(|()| match saved.spec.plant.external_force {
            Some(_) => sim.set_external_force(saved.external_force),
            None => Ok(()),
        }) {
            // The instance stays in its phase: with a simulation where it ran one, without before.
            self.phase = phase;
            self.sim = matches!(phase, Phase::StepComplete | Phase::Failed).then_some(sim);
            return Err(e.into());
        }
        self.sim = Some(sim);
        self.phase = Phase::StepComplete;
        self.refresh_outputs()?;
        self.outputs[7] = *last_command;
        Ok(())
    }
}

fn outputs_of(sim: &Simulation) -> Result<[f64; OUTPUTS.len()], FmuError> {
    let o = sim.outputs()?;
    Ok([o.piston, o.mold, o.mold_velocity, o.pressure_a, o.pressure_b, o.spool, o.beam_force, sim.command(), o.mold_force])
}

/// Version of [`SavedState::to_bytes`]'s layout (1: the simulation only; 2: with parameters and phase;
/// 3: with `F_ext`).
const STATE_FORMAT: u64 = 3;

impl SavedState {
    /// Little-endian words: the format, the spec's JSON (length, bytes padded
    /// to 8), initial piston, input, `F_ext`, whether the input was set, phase, then whether
    /// a simulation runs and, if so, time, command, filter output, samples,
    /// last command and the lengths and values of state and controller.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        let word = |out: &mut Vec<u8>, w: u64| out.extend_from_slice(&w.to_le_bytes());
        word(&mut out, STATE_FORMAT);
        let spec = self.spec.to_json().into_bytes();
        word(&mut out, spec.len() as u64);
        out.extend_from_slice(&spec);
        out.resize(out.len().div_ceil(8) * 8, 0);
        for v in [self.initial_piston, self.input, self.external_force] {
            word(&mut out, v.to_bits());
        }
        word(&mut out, u64::from(self.input_set));
        word(&mut out, self.phase as u64);
        word(&mut out, u64::from(self.running.is_some()));
        if let Some((s, last_command)) = &self.running {
            for v in [s.time, s.command, s.filter_output, *last_command] {
                word(&mut out, v.to_bits());
            }
            word(&mut out, s.samples);
            for part in [&s.state, &s.controller] {
                word(&mut out, part.len() as u64);
                part.iter().for_each(|v| word(&mut out, v.to_bits()));
            }
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FmuError> {
        if bytes.len() % 8 != 0 {
            return Err(refused!("serialized state of {} bytes: not a whole number of words", bytes.len()));
        }
        let mut at = 0usize;
        let mut word = || -> Result<u64, FmuError> {
            let w = bytes.get(at..at + 8).ok_or("serialized state too short")?;
            at += 8;
            Ok(u64::from_le_bytes(w.try_into().expect("8 bytes")))
        };
        let format = word()?;
        if format != STATE_FORMAT {
            return Err(refused!("serialized state of format {format}: this FMU reads format {STATE_FORMAT}"));
        }
        let len = usize::try_from(word()?).map_err(|_| "serialized state: corrupt length")?;
        let text = bytes.get(at..at.saturating_add(len)).ok_or("serialized state: corrupt length")?;
        let spec = moldosc_core::SimulationSpec::from_json(
            std::str::from_utf8(text).map_err(|_| "serialized state: the spec is not UTF-8")?,
        )?;
        at += len.div_ceil(8) * 8;
        let mut word = || -> Result<u64, FmuError> {
            let w = bytes.get(at..at + 8).ok_or("serialized state too short")?;
            at += 8;
            Ok(u64::from_le_bytes(w.try_into().expect("8 bytes")))
        };
        let (initial_piston, input, external_force) =
            (f64::from_bits(word()?), f64::from_bits(word()?), f64::from_bits(word()?));
        let input_set = word()? != 0;
        let phase = match word()? {
            0 => Phase::Instantiated,
            1 => Phase::Initialization,
            2 => Phase::StepComplete,
            other => return Err(refused!("serialized state: phase {other} is not one a state is saved in")),
        };
        let running = if word()? == 0 {
            None
        } else {
            let mut f = || word().map(f64::from_bits);
            let (time, command, filter_output, last_command) = (f()?, f()?, f()?, f()?);
            let samples = word()?;
            let mut vector = || -> Result<Vec<f64>, FmuError> {
                let n = usize::try_from(word()?).map_err(|_| "serialized state: corrupt length")?;
                if n > bytes.len() / 8 {
                    return Err("serialized state: corrupt length".into());
                }
                (0..n).map(|_| word().map(f64::from_bits)).collect()
            };
            let (state, controller) = (vector()?, vector()?);
            Some((Snapshot { time, command, filter_output, state, controller, samples }, last_command))
        };
        Ok(Self { spec, initial_piston, input, input_set, external_force, phase, running })
    }
}
