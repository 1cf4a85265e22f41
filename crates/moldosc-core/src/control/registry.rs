//! The control laws by name: the one table the run specification, the FMU,
//! the bindings and Python's configuration read.
//!
//! To add a law: implement [`super::FeedbackLaw`] (and its discrete and, if it
//! has one, continuous realisation) in a module of `control/`, then add one
//! entry here whose `build` reads the parameters it needs from the
//! specification's controller section.

use std::f64::consts::TAU;

use num_complex::Complex64;

use super::{ControlLaw, FeedbackLaw, ImcFilter, ResponseTable, TrackingLaw};
use crate::error::{Error, Result};
use crate::spec::ControllerSpec;

/// The kind of controller that leaves the spool command to the caller
/// (co-simulation, a production controller over UDP or OPC UA).
pub const EXTERNAL: &str = "none";

/// Builds a law from the controller section of a specification.
pub type BuildLaw = fn(&ControllerSpec) -> Result<Box<dyn FeedbackLaw>>;

/// One entry of the registry.
#[derive(Debug, Clone, Copy)]
pub struct LawKind {
    pub name: &'static str,
    pub description: &'static str,
    /// Whether the law has internal-model filters (`controller.filters`).
    pub has_filters: bool,
    /// Whether it runs in continuous time too (`timing = "continuous"`).
    pub continuous: bool,
    /// Builds the law from the controller section (None: external command).
    pub build: Option<BuildLaw>,
}

/// Every controller kind a run can have.
pub const LAWS: [LawKind; 4] = [
    LawKind {
        name: EXTERNAL,
        description: "no controller: the spool command is set from outside each step",
        has_filters: false,
        continuous: false,
        build: None,
    },
    LawKind {
        name: "p",
        description: "proportional control u = K (r - x_p)",
        has_filters: false,
        continuous: true,
        build: Some(build_p),
    },
    LawKind {
        name: "imc",
        description: "P control with internal-model filters u = K e / prod(1 - F_i) (plain or modified topology)",
        has_filters: true,
        continuous: true,
        build: Some(build_imc),
    },
    LawKind {
        name: TRACKING,
        description: "internal models at the reference's orders 1..K with the piston reference corrected through \
                      the beam's response so the mold follows the waveform (adapted from the mold position where \
                      measured)",
        has_filters: true,
        continuous: false,
        build: Some(build_tracking),
    },
];

/// The mold-referenced tracking law's registry name.
pub const TRACKING: &str = "mold-tracking";

/// The registry entry of `name`.
pub fn law_kind(name: &str) -> Result<&'static LawKind> {
    LAWS.iter().find(|k| k.name == name).ok_or_else(|| Error::Spec {
        key: "controller.kind".into(),
        message: format!("{name:?} is not a controller kind; one of: {}", names().join(", ")),
    })
}

/// The names of [`LAWS`].
pub fn names() -> Vec<&'static str> {
    LAWS.iter().map(|k| k.name).collect()
}

fn gain_of(spec: &ControllerSpec) -> Result<f64> {
    spec.gain.ok_or_else(|| Error::Spec {
        key: "controller.gain".into(),
        message: format!("missing: the {} controller needs its gain K", spec.kind),
    })
}

fn build_p(spec: &ControllerSpec) -> Result<Box<dyn FeedbackLaw>> {
    if !spec.filters.is_empty() {
        return Err(Error::Spec {
            key: "controller.filters".into(),
            message: format!("{} filters given: the p controller has none (use kind \"imc\")", spec.filters.len()),
        });
    }
    refuse_tracking(spec)?;
    Ok(Box::new(ControlLaw::proportional(gain_of(spec)?)?))
}

fn refuse_tracking(spec: &ControllerSpec) -> Result<()> {
    match spec.tracking {
        Some(_) => Err(Error::Spec {
            key: "controller.tracking".into(),
            message: format!("given: the {} controller has none (use kind \"{TRACKING}\")", spec.kind),
        }),
        None => Ok(()),
    }
}

fn build_tracking(spec: &ControllerSpec) -> Result<Box<dyn FeedbackLaw>> {
    let Some(t) = &spec.tracking else {
        return Err(Error::Spec {
            key: "controller.tracking".into(),
            message: format!("missing: the {TRACKING} controller needs the beam's response at the orders it tracks"),
        });
    };
    let inner = imc_law(spec)?;
    let response = t
        .response
        .iter()
        .enumerate()
        .map(|(i, points)| {
            ResponseTable::new(points.iter().map(|&(s, re, im)| (s, Complex64::new(re, im))).collect()).map_err(|e| {
                Error::Spec { key: format!("controller.tracking.response[{i}]"), message: e.to_string() }
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let adaptation = match (t.adaptation_rate_per_s, t.estimation_rate_per_s) {
        (Some(mu), Some(lambda)) => Some((mu, lambda)),
        (None, None) => None,
        _ => {
            return Err(Error::Spec {
                key: "controller.tracking".into(),
                message: "adaptation_rate_per_s and estimation_rate_per_s: give both (the mold is measured) or neither".into(),
            })
        }
    };
    let law = TrackingLaw::new(inner, t.lever, response, adaptation)
        .map_err(|e| Error::Spec { key: "controller.tracking".into(), message: e.to_string() })?;
    Ok(Box::new(law))
}

fn build_imc(spec: &ControllerSpec) -> Result<Box<dyn FeedbackLaw>> {
    refuse_tracking(spec)?;
    Ok(Box::new(imc_law(spec)?))
}

fn imc_law(spec: &ControllerSpec) -> Result<ControlLaw> {
    if spec.filters.is_empty() {
        return Err(Error::Spec {
            key: "controller.filters".into(),
            message: "empty: the imc controller needs at least one filter".into(),
        });
    }
    let filters = spec
        .filters
        .iter()
        .map(|f| ImcFilter::with_phase(TAU * f.frequency_hz, f.zeta, f.phase_deg.to_radians()))
        .collect::<Result<Vec<_>>>()?;
    ControlLaw::new(gain_of(spec)?, filters)
}
