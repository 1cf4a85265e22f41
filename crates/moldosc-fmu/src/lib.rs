//! The moldosc plant as a native FMI 2.0 co-simulation FMU.
//!
//! `api` holds the `fmi2*` C functions (interface plumbing only), `instance`
//! the FMI state machine around a core [`moldosc_core::simulation::Simulation`],
//! `variables` the one table of variables, `registry` the live instances and states, `description` the
//! `modelDescription.xml` generated from it, `config` what an exported FMU is.

pub mod api;
pub mod config;
pub mod description;
pub mod error;
pub mod instance;
pub mod registry;
pub mod variables;

pub use config::{ControllerKind, FmuConfig, Range, RANGES_RESOURCE, SPEC_RESOURCE};
pub use error::FmuError;
pub use description::{model_description, MODEL_IDENTIFIER};
