//! One FMU instance: its FMI state machine, parameters, input and the core
//! simulation it steps. No C types here (see `api.rs`).

use moldosc_core::simulation::{Reference, Simulation, Snapshot};
use moldosc_core::spec::{ReferenceSpec, StartSpec};

use crate::config::{ControllerKind, FmuConfig};
use crate::error::FmuError;
use crate::refused;
use crate::variables::{variables, Causality, Role, Variable};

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

    pub fn setup(&mut self, start_time: f64) -> Result<(), FmuError> {
        if self.phase != Phase::Instantiated {
            return Err(refused!("fmi2SetupExperiment is allowed only after instantiation, not in {:?}", self.phase));
        }
        if !start_time.is_finite() {
            return Err(refused!("start time {start_time}: must be finite"));
        }
        self.start_time = start_time;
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

    pub fn get_real(&self, vr: u32) -> Result<f64, FmuError> {
        let role = self.variable(vr)?.role;
        let plant = &self.config.spec.plant;
        Ok(match role {
            Role::Time => self.time(),
            Role::Input => self.input,
            Role::Output(k) => {
                if self.sim.is_none() {
                    return Err("outputs are available after fmi2ExitInitializationMode".into());
                }
                self.outputs[k]
            }
            Role::Beam(i) => plant.beam.field(i).ok_or("beam parameter")?,
            Role::Servo(i) => plant.servo.field(i).ok_or("servo parameter")?,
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
                self.input = value;
                Ok(())
            }
            Causality::Parameter => {
                if !matches!(self.phase, Phase::Instantiated | Phase::Initialization) {
                    return Err(refused!(
                        "{} is a fixed parameter: set it before fmi2ExitInitializationMode (state now {:?})",
                        v.name, self.phase
                    ));
                }
                let spec = &mut self.config.spec;
                match v.role {
                    Role::Beam(i) => *spec.plant.beam.field_mut(i).ok_or("beam parameter")? = value,
                    Role::Servo(i) => *spec.plant.servo.field_mut(i).ok_or("servo parameter")? = value,
                    Role::Gain => spec.controller.gain = Some(value),
                    Role::ImcZeta => spec.controller.filters.iter_mut().for_each(|f| f.zeta = value),
                    Role::InitialPiston => self.initial_piston = value,
                    _ => unreachable!("parameter role"),
                }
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
        let sim = self.build().map_err(|e| format!("the parameters do not make a plant: {e}"))?;
        self.sim = Some(sim);
        self.refresh_outputs()?;
        self.phase = Phase::StepComplete;
        Ok(())
    }

    fn build(&self) -> moldosc_core::Result<Simulation> {
        let mut spec = self.config.spec.clone();
        // Without a controller the equilibrium holds the piston where asked; with one, at the input r.
        let value = if self.config.controller == ControllerKind::None { self.initial_piston } else { self.input };
        spec.reference = ReferenceSpec::Held { value };
        spec.start = StartSpec::Equilibrium;
        spec.controller.follow_reference = false;
        spec.duration_s = None;
        spec.build()
    }

    fn refresh_outputs(&mut self) -> Result<(), FmuError> {
        let sim = self.sim.as_ref().ok_or("no simulation")?;
        let o = sim.outputs()?;
        self.outputs = [o.piston, o.mold, o.mold_velocity, o.pressure_a, o.pressure_b, o.spool, o.beam_force, sim.command()];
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
        let now = self.time();
        if !(t.is_finite() && (t - now).abs() <= 1e-9 * now.abs().max(1.0)) {
            return Err(refused!("fmi2DoStep at t = {t} s but the FMU is at {now} s"));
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
        let sim = self.sim.as_ref().ok_or("the FMU state can be saved after fmi2ExitInitializationMode")?;
        Ok(SavedState {
            snapshot: sim.snapshot(),
            input: self.input,
            last_command: self.outputs[7],
        })
    }

    pub fn restore(&mut self, saved: &SavedState) -> Result<(), FmuError> {
        if !matches!(self.phase, Phase::StepComplete | Phase::Failed) {
            return Err(refused!("fmi2SetFMUstate is not allowed in state {:?}", self.phase));
        }
        let sim = self.sim.as_mut().ok_or("no simulation")?;
        sim.restore(&saved.snapshot)?;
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

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FmuError> {
        let mut words = bytes.chunks_exact(8).map(|c| <[u8; 8]>::try_from(c).expect("8 bytes"));
        if bytes.len() % 8 != 0 {
            return Err(refused!("serialized state of {} bytes: not a whole number of values", bytes.len()));
        }
        let mut f = || words.next().map(f64::from_le_bytes).ok_or(FmuError::from("serialized state too short"));
        let (time, command, filter_output, input, last_command) = (f()?, f()?, f()?, f()?, f()?);
        let samples = f()?.to_bits();
        let mut vector = || -> Result<Vec<f64>, FmuError> {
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
