//! Beam models: the analytical continuous model (SPEC §2.1) and the
//! finite-difference models (SPEC §2.2), which share one second-order form
//!
//! ```text
//! M q̈ + C q̇ + K q = b_p x_p + b_g g,      x_m = q[mold],   F_b = c_F·q + d_F x_p
//! ```
//!
//! with diagonal `M`, `C` and unknowns ordered by position along the beam, so
//! that the dynamic stiffness is a narrow band matrix.

pub mod analytic;
mod assembly;
mod discrete;
mod fd_collocated;
mod fd_staggered;
pub mod spectral;

pub use analytic::{AnalyticBeam, BeamResponse};
pub use discrete::{DiscreteBeam, Dof, DofField, Side, StateSpace, StaticResponse};

use crate::error::{Error, Result};
use crate::params::BeamParams;

/// The finite-difference schemes a user can choose by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FdScheme {
    /// `fd`: staggered shear strain, derived from the discrete strain energy;
    /// symmetric positive definite stiffness, hence stable for every `n`.
    Staggered,
    /// `fd-collocated`: collocated central differences with one-sided
    /// second-order stencils at the ends and at the pivot (the construction of
    /// the sources' testbed); non-symmetric near the boundaries.
    Collocated,
    /// `spectral`: one spectral element of degree `n` per half beam (GLL
    /// points and quadrature); symmetric, diagonal mass, exponential convergence.
    Spectral,
}

impl FdScheme {
    /// Every scheme with its user-facing name.
    pub const ALL: [(FdScheme, &'static str); 3] = [
        (FdScheme::Staggered, "fd"),
        (FdScheme::Collocated, "fd-collocated"),
        (FdScheme::Spectral, "spectral"),
    ];

    /// Whether its stiffness is symmetric, so that the modal reduction
    /// (`modal-etd2`) applies; `fd-collocated`'s one-sided stencils are not.
    pub fn has_modal_reduction(self) -> bool {
        !matches!(self, FdScheme::Collocated)
    }

    /// One line for people.
    pub fn description(self) -> &'static str {
        match self {
            FdScheme::Staggered => "finite differences from the discrete strain energy (stable for every n, O(dx^2))",
            FdScheme::Collocated => "the sources' collocated finite differences (one-sided stencils; unstable for many n)",
            FdScheme::Spectral => "one spectral element of degree n per half beam (exponential convergence)",
        }
    }

    /// The user-facing name.
    pub fn name(self) -> &'static str {
        Self::ALL.iter().find(|(s, _)| *s == self).unwrap().1
    }

    /// Parses a user-facing name.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == name)
            .map(|(s, _)| *s)
            .ok_or_else(|| Error::argument("model", name, "one of: fd, fd-collocated, spectral"))
    }
}

/// Smallest number of cells per half beam the stencils need.
pub const MIN_CELLS: usize = 4;
/// Largest number of cells per half beam accepted.
pub const MAX_CELLS: usize = 20_000;

/// Builds the finite-difference beam with `n` cells per half beam.
pub fn finite_difference(params: BeamParams, n: usize, scheme: FdScheme) -> Result<DiscreteBeam> {
    params.validate()?;
    if !(MIN_CELLS..=MAX_CELLS).contains(&n) {
        return Err(Error::argument("n", n, "an integer from 4 to 20000 (cells per half beam)"));
    }
    if scheme == FdScheme::Spectral && n > spectral::MAX_DEGREE {
        return Err(Error::argument("n", n, "at most 96 for the spectral model (polynomial degree per half beam)"));
    }
    Ok(match scheme {
        FdScheme::Staggered => fd_staggered::build(params, n),
        FdScheme::Collocated => fd_collocated::build(params, n),
        FdScheme::Spectral => spectral::build(params, n),
    })
}
