//! What an exported FMU is: a run specification of the core (plant,
//! controller, rate, solver), read from `resources/moldosc-spec.json`.
//!
//! The same text generates `modelDescription.xml`, and its digest is the GUID,
//! so the description and the binary's behaviour cannot drift apart. The
//! FMU replaces the spec's reference by its input (held over each step) and
//! always starts at the static equilibrium.

use moldosc_core::control::registry::{law_kind, TRACKING};
use moldosc_core::simulation::Simulation;
use moldosc_core::spec::{ReferenceSpec, StartSpec, Timing};
use moldosc_core::SimulationSpec;

use crate::error::FmuError;

/// The file in `resources/` that holds the spec.
pub const SPEC_RESOURCE: &str = "moldosc-spec.json";

/// Where the spool command comes from (which input the FMU has).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Input `u`: the importer's controller drives the valve.
    None,
    /// Input `r`: the FMU runs `u = K (r − x_p)`.
    P,
    /// Input `r`: P + internal-model filters.
    Imc,
}

/// An FMU's structure and parameter start values.
#[derive(Debug, Clone, PartialEq)]
pub struct FmuConfig {
    pub spec: SimulationSpec,
    pub controller: ControllerKind,
}

impl FmuConfig {
    /// Reads and checks the spec's JSON text.
    pub fn parse(text: &str) -> Result<Self, FmuError> {
        let spec = SimulationSpec::from_json(text)?;
        Self::new(spec)
    }

    pub fn new(spec: SimulationSpec) -> Result<Self, FmuError> {
        let kind = law_kind(&spec.controller.kind)?;
        let controller = match (kind.build.is_some(), kind.has_filters) {
            (false, _) => ControllerKind::None,
            (true, false) => ControllerKind::P,
            (true, true) => ControllerKind::Imc,
        };
        if spec.controller.kind == TRACKING {
            return Err(FmuError::Config(format!(
                "controller.kind: {TRACKING} follows the phase of the spec's waveform, which the FMU's input r \
                 (a free reference signal) does not carry; export the FMU with controller p or imc (r is then the \
                 waveform sampled by the importer) or none (input u)"
            )));
        }
        if spec.controller.timing != Timing::Discrete {
            return Err(FmuError::Config("controller.timing: the FMU runs its controller in discrete time".into()));
        }
        if controller != ControllerKind::None && spec.controller.gain.is_none() {
            return Err(FmuError::Config("controller.gain: missing".into()));
        }
        Ok(Self { spec, controller })
    }

    /// The text [`Self::parse`] reads back.
    pub fn to_text(&self) -> String {
        self.spec.to_json()
    }

    pub fn guid(&self) -> String {
        self.spec.digest()
    }

    /// Controller sample rate \[Hz\] (also the internal clock with `none`).
    pub fn rate_hz(&self) -> f64 {
        self.spec.controller.rate_hz
    }

    pub fn gain(&self) -> f64 {
        self.spec.controller.gain.unwrap_or(f64::NAN)
    }

    /// The simulation an FMU of this config starts: at the static equilibrium that holds `value`
    /// (the piston position without a controller, the reference with one), its input held.
    pub fn initial_simulation(&self, value: f64) -> moldosc_core::Result<Simulation> {
        let mut spec = self.spec.clone();
        spec.reference = ReferenceSpec::Held { value };
        spec.start = StartSpec::Equilibrium;
        spec.controller.follow_reference = false;
        spec.duration_s = None;
        spec.build()
    }

    /// The input's start value: without a controller the spool command that holds the piston at
    /// rest at the initial position 0 (an importer that leaves `u` alone sees no creep), else the
    /// reference 0. NaN if the parameters make no plant (instantiation reports that).
    pub fn input_start(&self) -> f64 {
        match self.controller {
            ControllerKind::None => self.initial_simulation(0.0).map_or(f64::NAN, |sim| sim.command()),
            _ => 0.0,
        }
    }

    /// The filters' common width `ζ` (the first filter's; all are set together).
    pub fn imc_zeta(&self) -> f64 {
        self.spec.controller.filters.first().map_or(f64::NAN, |f| f.zeta)
    }
}
