//! Time integrators for the plant's ordinary differential equations.
//!
//! An integrator advances an [`OdeSystem`] by one step of a given size; the
//! simulation driver decides the step (here a fixed substep of the control
//! period, bounded by the system's stability limit). Each integrator declares
//! its order of accuracy, which the tests check against exact solutions.

mod etd2;
mod rk4;
pub mod step;

pub use etd2::{Etd2, Semilinear};
pub use rk4::Rk4;
pub use step::{FixedStep, StepController, StepDecision, StepLimits};

use crate::error::{Error, Result};

/// A first-order system `ẋ = f(t, x)`.
pub trait OdeSystem {
    /// Length of the state vector.
    fn len(&self) -> usize;

    /// Writes `f(t, x)` into `out`; fails when `x` leaves the model's domain.
    fn rhs(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()>;

    /// True when the state vector is empty.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One-step method with a declared order. The step it is given comes from a
/// [`StepController`], which [`Integrator::step_limits`] informs.
pub trait Integrator {
    /// The user-facing name (`moldosc simulate --integrator NAME`).
    fn name(&self) -> &'static str;

    /// Global order of accuracy `p`: the error of a fixed-step run is `O(h^p)`.
    fn order(&self) -> u32;

    /// The largest `|λ h|` on the imaginary axis for which the method is stable,
    /// used to bound the step by the fastest mode of the system.
    fn imaginary_stability_limit(&self) -> f64;

    /// What bounds this method's step on a system whose eigenvalues satisfy
    /// `|λ| ≤ rate_bound` \[1/s\] (by default its stability limit).
    fn step_limits(&self, rate_bound: f64) -> StepLimits {
        StepLimits {
            stability: Some((self.imaginary_stability_limit(), rate_bound)),
            accuracy: None,
        }
    }

    /// Advances `x` from `t` to `t + h` in place.
    fn step(&mut self, system: &dyn OdeSystem, t: f64, h: f64, x: &mut [f64]) -> Result<()>;

    /// A copy behind a new box (simulations are cloned, e.g. to run on another thread).
    fn clone_boxed(&self) -> Box<dyn Integrator + Send + Sync>;
}

/// The general integrators (any [`OdeSystem`]), by name. The simulation
/// also offers `modal-etd2`, which needs the reduced plant's structure.
pub const INTEGRATORS: [&str; 1] = ["rk4"];

/// The integrator named `name`, sized for systems of length `len`.
pub fn by_name(name: &str, len: usize) -> Result<Box<dyn Integrator + Send + Sync>> {
    match name {
        "rk4" => Ok(Box::new(Rk4::new(len))),
        _ => Err(Error::argument("integrator", name, "one of: rk4")),
    }
}
