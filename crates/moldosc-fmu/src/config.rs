//! What an exported FMU is: a run specification of the core (plant,
//! controller, rate, solver), read from `resources/moldosc-spec.json`.
//!
//! The same text generates `modelDescription.xml`, and its digest is the GUID,
//! so the description and the binary's behaviour cannot drift apart. The
//! FMU replaces the spec's reference by its input (held over each step) and
//! always starts at the static equilibrium.

use std::collections::BTreeMap;

use moldosc_core::control::registry::{law_kind, TRACKING};
use moldosc_core::simulation::Simulation;
use moldosc_core::spec::{ReferenceSpec, StartSpec, Timing};
use moldosc_core::SimulationSpec;

use crate::error::FmuError;

/// The file in `resources/` that holds the spec.
pub const SPEC_RESOURCE: &str = "moldosc-spec.json";

/// The file in `resources/` that holds the parameters' ranges ([`FmuConfig::with_ranges`]).
pub const RANGES_RESOURCE: &str = "moldosc-ranges.json";

/// The values a parameter may be set to: the configuration's rule for the same key (its physical range in
/// the Python configuration models), passed in by `moldosc fmu export` so that there is one rule, not a copy
/// here that could drift from it.
/// FMI's `min`/`max` are inclusive; an exclusive end (`imc_zeta > 0`) is written as the bound and enforced.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub min: f64,
    pub max: f64,
    #[serde(default)]
    pub min_exclusive: bool,
    #[serde(default)]
    pub max_exclusive: bool,
}

impl Range {
    pub fn contains(&self, value: f64) -> bool {
        let above = if self.min_exclusive { value > self.min } else { value >= self.min };
        let below = if self.max_exclusive { value < self.max } else { value <= self.max };
        above && below
    }

    /// `"1e-8 … 10"`, `"> 0 and <= 1"` for an exclusive end.
    pub fn allowed(&self) -> String {
        let (min, max) = (number(self.min), number(self.max));
        if self.min_exclusive || self.max_exclusive {
            let (lo, hi) = (if self.min_exclusive { ">" } else { ">=" }, if self.max_exclusive { "<" } else { "<=" });
            format!("{lo} {min} and {hi} {max}")
        } else {
            format!("{min} … {max}")
        }
    }
}

/// A bound as a person reads it: plain digits in the middle decades, an exponent outside (1e18, not 19 digits).
fn number(v: f64) -> String {
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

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
    /// Parameter name → its range (none: the core's own checks only, at fmi2ExitInitializationMode).
    pub ranges: BTreeMap<String, Range>,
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
        Ok(Self { spec, controller, ranges: BTreeMap::new() })
    }

    /// The config with the parameters' ranges of the JSON object `text` (`{"beam.area": {"min": 1e-8,
    /// "max": 10.0}, …}`): each must name a parameter of this FMU and hold its start value.
    pub fn with_ranges(mut self, text: &str) -> Result<Self, FmuError> {
        let ranges: BTreeMap<String, Range> =
            serde_json::from_str(text).map_err(|e| FmuError::Config(format!("{RANGES_RESOURCE}: {e}")))?;
        let variables = crate::variables::variables(&self);
        for (name, range) in &ranges {
            let Some(v) = variables.iter().find(|v| &v.name == name && v.causality == crate::variables::Causality::Parameter)
            else {
                return Err(FmuError::Config(format!("{RANGES_RESOURCE}: {name:?} is not a parameter of this FMU")));
            };
            if !(range.min.is_finite() && range.max.is_finite() && range.min <= range.max) {
                return Err(FmuError::Config(format!(
                    "{RANGES_RESOURCE}: {name}: min {} and max {} must be finite, min <= max", range.min, range.max
                )));
            }
            if let Some(start) = v.start.filter(|s| !range.contains(*s)) {
                return Err(FmuError::Config(format!(
                    "{RANGES_RESOURCE}: {name}: the start value {start} is outside the range {}", range.allowed()
                )));
            }
        }
        self.ranges = ranges;
        Ok(self)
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
