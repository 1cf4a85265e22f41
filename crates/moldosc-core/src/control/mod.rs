//! Controllers of SPEC §5: the P law and the internal-model filter loop.
//!
//! Both are one linear law from the tracking error `e = r − x_p` to the spool
//! command, `u = K · Π G_i · e`, where each internal-model filter contributes
//! the factor `G_i = 1/(1 − F_i)` ([`ImcFilter`]). With several filters the
//! factors are cascaded (the product form `u = K e / Π(1 − F_i)`), which keeps
//! an exact zero of `1/G` at every filter frequency whatever the others do.
//!
//! The law runs either in discrete time with a zero-order hold
//! ([`DiscreteController`]) or, for analysis, in continuous time
//! ([`ContinuousController`], whose states are integrated with the plant).

pub mod imc;

use num_complex::Complex64;

pub use imc::{DiscreteResonator, ImcFilter};

use crate::error::{Error, Result};

/// The feedback law `u = K · Π G_i(s) · (r − x_p)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlLaw {
    /// Proportional gain `K` \[m of spool per m of piston error\].
    pub gain: f64,
    /// Internal-model filters, empty for the plain P controller.
    pub filters: Vec<ImcFilter>,
}

impl ControlLaw {
    pub fn new(gain: f64, filters: Vec<ImcFilter>) -> Result<Self> {
        if !(gain.is_finite() && gain > 0.0) {
            return Err(Error::argument(
                "gain",
                gain,
                "finite and > 0 (positive spool extends the piston, so K > 0 is negative feedback)",
            ));
        }
        Ok(Self { gain, filters })
    }

    /// The proportional controller `u = K e`.
    pub fn proportional(gain: f64) -> Result<Self> {
        Self::new(gain, Vec::new())
    }

    /// `C(s) = u/e` of the continuous law.
    pub fn response(&self, s: Complex64) -> Complex64 {
        self.filters.iter().fold(Complex64::new(self.gain, 0.0), |c, f| c * f.loop_factor(s))
    }
}

/// The law in discrete time: sampled error, held command.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteController {
    gain: f64,
    resonators: Vec<DiscreteResonator>,
}

impl DiscreteController {
    pub fn new(law: &ControlLaw, period: f64) -> Result<Self> {
        let resonators = law.filters.iter().map(|f| f.discrete(period)).collect::<Result<_>>()?;
        Ok(Self {
            gain: law.gain,
            resonators,
        })
    }

    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// `(u, q)` for the error sample `e`, where `q = u/K − e` is what the
    /// filters add to the error.
    pub fn update(&mut self, error: f64) -> (f64, f64) {
        let filtered = self.resonators.iter_mut().fold(error, |v, r| v + r.update(v));
        (self.gain * filtered, filtered - error)
    }

    /// The rest state for a constant error `e` (every resonator output 0).
    pub fn settle(&mut self, error: f64) {
        for r in &mut self.resonators {
            r.settle(error);
        }
    }

    pub fn resonators(&self) -> &[DiscreteResonator] {
        &self.resonators
    }

    /// Number of state values ([`Self::state`]).
    pub fn state_len(&self) -> usize {
        2 * self.resonators.len()
    }

    pub fn state(&self) -> Vec<f64> {
        self.resonators.iter().flat_map(|r| r.state()).collect()
    }

    pub fn set_state(&mut self, state: &[f64]) {
        for (r, s) in self.resonators.iter_mut().zip(state.chunks_exact(2)) {
            r.set_state([s[0], s[1]]);
        }
    }
}

/// The law in continuous time; its states (two per filter) are integrated
/// together with the plant's.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousController {
    law: ControlLaw,
}

impl ContinuousController {
    pub fn new(law: ControlLaw) -> Self {
        Self { law }
    }

    pub fn law(&self) -> &ControlLaw {
        &self.law
    }

    pub fn state_len(&self) -> usize {
        2 * self.law.filters.len()
    }

    /// `(u, q)` at controller state `x` and error `e`.
    ///
    /// Resonator `i` is `x₁' = x₂, x₂' = −ω² x₁ + v_i, q_i = 2ζω x₂`, driven by
    /// `v_i`, the output of the sections before it.
    pub fn output(&self, x: &[f64], error: f64) -> (f64, f64) {
        let filtered = self
            .law
            .filters
            .iter()
            .zip(x.chunks_exact(2))
            .fold(error, |v, (f, s)| v + 2.0 * f.zeta * f.frequency * s[1]);
        (self.law.gain * filtered, filtered - error)
    }

    /// Writes the controller's state derivative for error `e` into `out`.
    pub fn derivatives(&self, x: &[f64], error: f64, out: &mut [f64]) {
        let mut v = error;
        for ((f, s), d) in self.law.filters.iter().zip(x.chunks_exact(2)).zip(out.chunks_exact_mut(2)) {
            d[0] = s[1];
            d[1] = -f.frequency * f.frequency * s[0] + v;
            v += 2.0 * f.zeta * f.frequency * s[1];
        }
    }

    /// The rest state for a constant error `e`.
    pub fn settle(&self, error: f64, x: &mut [f64]) {
        for (f, s) in self.law.filters.iter().zip(x.chunks_exact_mut(2)) {
            // Each section passes a constant through unchanged, so all see `e`.
            s[0] = error / (f.frequency * f.frequency);
            s[1] = 0.0;
        }
    }
}
