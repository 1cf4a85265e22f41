//! One FMU instance: its FMI state machine, parameters, input and the core
//! simulation it steps. No C types here (see `api.rs`).

use std::f64::consts::TAU;

use moldosc_core::beam::{self, FdScheme};
use moldosc_core::control::{ControlLaw, ImcFilter};
use moldosc_core::simulation::{Control, Options, Reference, Simulation, Snapshot, Start};
use moldosc_core::{Plant, Servo};

use crate::config::{ControllerKind, FmuConfig};
use crate::variables::{beam_field, servo_field, variables, Causality, Role, Variable};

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

/// A saved instance state (`fmi2GetFMUstate`).
#[derive(Debug, Clone)]
pub struct SavedState {
    snapshot: Snapshot,
    input: f64,
    last_command: f64,
}

pub struct Instance {
    pub config: FmuConfig,
    nominal: FmuConfig,
    variables: Vec<Variable>,
    pub phase: Phase,
    start_time: f64,
    input: f64,
    initial_piston: f64,
    sim: Option<Simulation>,
    /// Outputs at the current communication point.
    outputs: [f64; 8],
}

impl Instance {
    pub fn new(config: FmuConfig) -> Self {
        let variables = variables(&config);
        Self {
            nominal: config.clone(),
            config,
            variables,
            phase: Phase::Instantiated,
            start_time: 0.0,
            input: 0.0,
            initial_piston: 0.0,
            sim: None,
            outputs: [0.0; 8],
        }
    }

    /// Back to the freshly instantiated state with the start values.
    pub fn reset(&mut self) {
        *self = Self::new(self.nominal.clone());
    }

    pub fn setup(&mut self, start_time: f64) -> Result<(), String> {
        if self.phase != Phase::Instantiated {
            return Err(format!("fmi2SetupExperiment is allowed only after instantiation, not in {:?}", self.phase));
        }
        if !start_time.is_finite() {
            return Err(format!("start time {start_time}: must be finite"));
        }
        self.start_time = start_time;
        Ok(())
    }

    fn variable(&self, vr: u32) -> Result<&Variable, String> {
        self.variables
            .iter()
            .find(|v| v.value_reference == vr)
            .ok_or_else(|| format!("unknown value reference {vr} (this FMU has {} real variables)", self.variables.len()))
    }

    pub fn time(&self) -> f64 {
        self.start_time + self.sim.as_ref().map_or(0.0, |s| s.time())
    }

    pub fn get_real(&self, vr: u32) -> Result<f64, String> {
        let role = self.variable(vr)?.role;
        let (mut beam, mut servo) = (self.config.beam, self.config.servo);
        Ok(match role {
            Role::Time => self.time(),
            Role::Input => self.input,
            Role::Output(k) => {
                if self.sim.is_none() {
                    return Err("outputs are available after fmi2ExitInitializationMode".into());
                }
                self.outputs[k]
            }
            Role::Beam(i) => *beam_field(&mut beam, i),
            Role::Servo(i) => *servo_field(&mut servo, i),
            Role::Gain => self.config.gain,
            Role::ImcZeta => self.config.imc_zeta,
            Role::InitialPiston => self.initial_piston,
        })
    }

    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        let v = self.variable(vr)?.clone();
        if !value.is_finite() {
            return Err(format!("{} = {value} rejected: must be finite", v.name));
        }
        match v.causality {
            Causality::Input => {
                if matches!(self.phase, Phase::Terminated | Phase::Failed) {
                    return Err(format!("{} cannot be set in state {:?}", v.name, self.phase));
                }
                self.input = value;
                Ok(())
            }
            Causality::Parameter => {
                if !matches!(self.phase, Phase::Instantiated | Phase::Initialization) {
                    return Err(format!(
                        "{} is a fixed parameter: set it before fmi2ExitInitializationMode (state now {:?})",
                        v.name, self.phase
                    ));
                }
                match v.role {
                    Role::Beam(i) => *beam_field(&mut self.config.beam, i) = value,
                    Role::Servo(i) => *servo_field(&mut self.config.servo, i) = value,
                    Role::Gain => self.config.gain = value,
                    Role::ImcZeta => self.config.imc_zeta = value,
                    Role::InitialPiston => self.initial_piston = value,
                    _ => unreachable!("parameter role"),
                }
                Ok(())
            }
            Causality::Independent | Causality::Output => Err(format!("{} is an {:?}: it cannot be set", v.name, v.causality)),
        }
    }

    pub fn enter_initialization(&mut self) -> Result<(), String> {
        if self.phase != Phase::Instantiated {
            return Err(format!("fmi2EnterInitializationMode is not allowed in state {:?}", self.phase));
        }
        self.phase = Phase::Initialization;
        Ok(())
    }

    /// Builds the plant and the loop from the parameters as set, starting
    /// at the static equilibrium for the current input.
    pub fn exit_initialization(&mut self) -> Result<(), String> {
        if self.phase != Phase::Initialization {
            return Err(format!("fmi2ExitInitializationMode is not allowed in state {:?}", self.phase));
        }
        let sim = self.build().map_err(|e| format!("the parameters do not make a plant: {e}"))?;
        self.sim = Some(sim);
        self.refresh_outputs()?;
        self.phase = Phase::StepComplete;
        Ok(())
    }

    fn build(&self) -> moldosc_core::Result<Simulation> {
        let c = &self.config;
        let scheme = FdScheme::from_name(&c.model)?;
        let beam = beam::finite_difference(c.beam, c.n, scheme)?;
        let plant = Plant::new(beam, Servo::new(c.servo)?, c.spool_dynamics);
        let filters = match c.controller {
            ControllerKind::Imc => c
                .imc_frequencies_hz
                .iter()
                .zip(&c.imc_phases_deg)
                .map(|(&f, &p)| ImcFilter::with_phase(TAU * f, c.imc_zeta, p.to_radians()))
                .collect::<moldosc_core::Result<Vec<_>>>()?,
            _ => Vec::new(),
        };
        let control = match c.controller {
            ControllerKind::None => Control::External { rate_hz: c.rate_hz },
            _ => Control::Discrete {
                law: ControlLaw::new(c.gain, filters)?,
                rate_hz: c.rate_hz,
            },
        };
        // Without a controller the equilibrium holds the piston where asked; with one, at the input r.
        let reference = Reference::Held(if c.controller == ControllerKind::None { self.initial_piston } else { self.input });
        let options = Options {
            start: Start::Equilibrium,
            integrator: c.integrator.clone(),
            max_step: None,
            modal_cutoff_hz: c.modal_cutoff_hz,
            filters_follow_reference: false,
        };
        Simulation::new(plant, control, reference, &options)
    }

    fn refresh_outputs(&mut self) -> Result<(), String> {
        let sim = self.sim.as_ref().ok_or("no simulation")?;
        let o = sim.outputs().map_err(|e| e.to_string())?;
        self.outputs = [o.piston, o.mold, o.mold_velocity, o.pressure_a, o.pressure_b, o.spool, o.beam_force, sim.command()];
        Ok(())
    }

    /// `fmi2DoStep`: advance from `t` by `h`, the input held.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        if self.phase != Phase::StepComplete {
            return Err(format!("fmi2DoStep is not allowed in state {:?}", self.phase));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("communication step {h} s: must be finite and > 0"));
        }
        let now = self.time();
        if !(t.is_finite() && (t - now).abs() <= 1e-9 * now.abs().max(1.0)) {
            return Err(format!("fmi2DoStep at t = {t} s but the FMU is at {now} s"));
        }
        let controller = self.config.controller;
        let input = self.input;
        let start = self.start_time;
        let sim = self.sim.as_mut().ok_or("no simulation")?;
        let result = match controller {
            ControllerKind::None => sim.set_command(input),
            _ => sim.set_reference(Reference::Held(input)),
        }
        .and_then(|_| sim.advance_to(t + h - start));
        if let Err(e) = result {
            self.phase = Phase::Failed;
            return Err(format!("step from t = {t} s by {h} s failed: {e}"));
        }
        self.refresh_outputs()
    }

    pub fn terminate(&mut self) -> Result<(), String> {
        if !matches!(self.phase, Phase::StepComplete | Phase::Failed | Phase::Initialization) {
            return Err(format!("fmi2Terminate is not allowed in state {:?}", self.phase));
        }
        self.phase = Phase::Terminated;
        Ok(())
    }

    pub fn save(&self) -> Result<SavedState, String> {
        let sim = self.sim.as_ref().ok_or("the FMU state can be saved after fmi2ExitInitializationMode")?;
        Ok(SavedState {
            snapshot: sim.snapshot(),
            input: self.input,
            last_command: self.outputs[7],
        })
    }

    pub fn restore(&mut self, saved: &SavedState) -> Result<(), String> {
        if !matches!(self.phase, Phase::StepComplete | Phase::Failed) {
            return Err(format!("fmi2SetFMUstate is not allowed in state {:?}", self.phase));
        }
        let sim = self.sim.as_mut().ok_or("no simulation")?;
        sim.restore(&saved.snapshot).map_err(|e| e.to_string())?;
        self.input = saved.input;
        self.phase = Phase::StepComplete;
        self.refresh_outputs()?;
        self.outputs[7] = saved.last_command;
        Ok(())
    }
}

impl SavedState {
    /// Little-endian bytes: time, command, filter output, samples, input,
    /// last command, then the lengths and values of state and controller.
    pub fn to_bytes(&self) -> Vec<u8> {
        let s = &self.snapshot;
        let mut out = Vec::new();
        for v in [s.time, s.command, s.filter_output, self.input, self.last_command] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&s.samples.to_le_bytes());
        for part in [&s.state, &s.controller] {
            out.extend_from_slice(&(part.len() as u64).to_le_bytes());
            for v in part.iter() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let mut words = bytes.chunks_exact(8).map(|c| <[u8; 8]>::try_from(c).expect("8 bytes"));
        if bytes.len() % 8 != 0 {
            return Err(format!("serialized state of {} bytes: not a whole number of values", bytes.len()));
        }
        let mut f = || words.next().map(f64::from_le_bytes).ok_or("serialized state too short".to_string());
        let (time, command, filter_output, input, last_command) = (f()?, f()?, f()?, f()?, f()?);
        let samples = f()?.to_bits();
        let mut vector = || -> Result<Vec<f64>, String> {
            let len = f()?.to_bits() as usize;
            if len > bytes.len() / 8 {
                return Err("serialized state: corrupt length".into());
            }
            (0..len).map(|_| f()).collect()
        };
        let state = vector()?;
        let controller = vector()?;
        Ok(Self {
            snapshot: Snapshot {
                time,
                command,
                filter_output,
                state,
                controller,
                samples,
            },
            input,
            last_command,
        })
    }
}
