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
//!
//! Frequency scheduling (SPEC §5.4): both can scale every filter frequency by
//! a common factor (the reference frequency over its initial value), so each
//! filter stays on its harmonic `ω_i = n_i ω_r(t)`; the filters' states are
//! phasors, so the change is bumpless.

pub mod imc;
pub mod law;
pub mod registry;
pub mod tracking;

use nalgebra::DMatrix;
use num_complex::Complex64;

pub use imc::{DiscreteResonator, ImcFilter};
pub use law::{Command, ContinuousLaw, DiscreteLaw, FeedbackLaw, LawStateSpace, Measured};
pub use registry::{LawKind, EXTERNAL, LAWS};
pub use tracking::{ResponseTable, TrackingLaw};

use crate::error::{Error, Result};

/// The feedback law `u = K · Π G_i(s) · (r − x_p)`: the P controller
/// (no filters, registry kind `p`) and the internal-model filter loop
/// (`imc`), one implementation of [`FeedbackLaw`] for both.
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

    /// `C(0)`: spool per metre of a constant error (`K` unless a filter of
    /// the modified topology passes DC).
    pub fn dc_gain(&self) -> f64 {
        self.response(Complex64::new(0.0, 0.0)).re
    }
}

/// The law in discrete time: sampled error, held command.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteController {
    gain: f64,
    resonators: Vec<DiscreteResonator>,
    /// Filter frequencies at scale 1 \[rad/s\].
    nominal: Vec<f64>,
    scale: f64,
}

impl DiscreteController {
    pub fn new(law: &ControlLaw, period: f64) -> Result<Self> {
        let resonators = law.filters.iter().map(|f| f.discrete(period)).collect::<Result<_>>()?;
        Ok(Self {
            gain: law.gain,
            resonators,
            nominal: law.filters.iter().map(|f| f.frequency).collect(),
            scale: 1.0,
        })
    }

    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// `C(1)`: spool per metre of a constant error.
    pub fn dc_gain(&self) -> f64 {
        self.resonators.iter().fold(self.gain, |c, r| c * (1.0 + r.dc_gain()))
    }

    /// `C(z)` of the discrete law.
    pub fn response(&self, z: Complex64) -> Complex64 {
        self.resonators.iter().fold(Complex64::new(self.gain, 0.0), |c, r| c * r.loop_factor(z))
    }

    /// State-space form `(A, B, C, D)` of the law, `x⁺ = A x + B e`,
    /// `u = C·x + D e`, on the states of [`Self::state`] (two per filter).
    pub fn state_space(&self) -> LawStateSpace {
        let n = self.state_len();
        let mut a = DMatrix::zeros(n, n);
        let mut b = vec![0.0; n];
        // The signal entering section i is `v_i = Σ_j g_j x_j + h e` (h, g
        // accumulated over the sections before): each passes `v (1 + D) + x₀`.
        let mut g = vec![0.0; n];
        let mut h = 1.0;
        for (i, r) in self.resonators.iter().enumerate() {
            let (rot, input, feedthrough) = r.coefficients();
            let (k0, k1) = (2 * i, 2 * i + 1);
            a[(k0, k0)] += rot[0];
            a[(k0, k1)] -= rot[1];
            a[(k1, k0)] += rot[1];
            a[(k1, k1)] += rot[0];
            for j in 0..n {
                a[(k0, j)] += input[0] * g[j];
                a[(k1, j)] += input[1] * g[j];
            }
            b[k0] = input[0] * h;
            b[k1] = input[1] * h;
            for gj in g.iter_mut() {
                *gj *= 1.0 + feedthrough;
            }
            g[k0] += 1.0;
            h *= 1.0 + feedthrough;
        }
        (a, b, g.iter().map(|v| self.gain * v).collect(), self.gain * h)
    }

    /// Gives every filter the width `zeta` (states kept).
    pub fn set_zeta(&mut self, zeta: f64) -> Result<()> {
        self.resonators.iter_mut().try_for_each(|r| r.set_zeta(zeta))
    }

    /// Puts every filter at `scale` times its nominal frequency (frequency
    /// scheduling); the states are kept.
    pub fn set_frequency_scale(&mut self, scale: f64) -> Result<()> {
        if scale == self.scale {
            return Ok(());
        }
        for (r, &w) in self.resonators.iter_mut().zip(&self.nominal) {
            r.retune(w * scale)?;
        }
        self.scale = scale;
        Ok(())
    }

    /// `(u, q)` for the error sample `e`, where `q = u/K − e` is what the
    /// filters add to the error.
    pub fn update(&mut self, error: f64) -> (f64, f64) {
        let filtered = self.resonators.iter_mut().fold(error, |v, r| v + r.update(v));
        (self.gain * filtered, filtered - error)
    }

    /// The steady state for a constant error `e`.
    pub fn settle(&mut self, error: f64) {
        let mut v = error;
        for r in &mut self.resonators {
            r.settle(v);
            v *= 1.0 + r.dc_gain();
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
    /// Resonator `i` has the phasor states `(a, b)`,
    /// `a' = −ω b + 2ζω v_i, b' = ω a` (so `a = R v_i`, `b = (ω/s) a`), and
    /// adds `q_i = a cos φ + b sin φ`; `v_i` is the output of the sections
    /// before it.
    pub fn output(&self, x: &[f64], error: f64) -> (f64, f64) {
        let filtered = self
            .law
            .filters
            .iter()
            .zip(x.chunks_exact(2))
            .fold(error, |v, (f, s)| v + s[0] * f.phase.cos() + s[1] * f.phase.sin());
        (self.law.gain * filtered, filtered - error)
    }

    /// Writes the controller's state derivative for error `e` into `out`,
    /// with every filter frequency times `scale`.
    pub fn derivatives(&self, x: &[f64], error: f64, scale: f64, out: &mut [f64]) {
        let mut v = error;
        for ((f, s), d) in self.law.filters.iter().zip(x.chunks_exact(2)).zip(out.chunks_exact_mut(2)) {
            let w = f.frequency * scale;
            d[0] = -w * s[1] + 2.0 * f.zeta * w * v;
            d[1] = w * s[0];
            v += s[0] * f.phase.cos() + s[1] * f.phase.sin();
        }
    }

    /// The rest state for a constant error `e`.
    pub fn settle(&self, error: f64, x: &mut [f64]) {
        let mut v = error;
        for (f, s) in self.law.filters.iter().zip(x.chunks_exact_mut(2)) {
            s[0] = 0.0;
            s[1] = 2.0 * f.zeta * v;
            v += s[1] * f.phase.sin();
        }
    }
}

impl FeedbackLaw for ControlLaw {
    fn kind(&self) -> &'static str {
        if self.filters.is_empty() {
            "p"
        } else {
            "imc"
        }
    }
    fn discretize(&self, period: f64) -> Result<Box<dyn DiscreteLaw>> {
        Ok(Box::new(DiscreteController::new(self, period)?))
    }
    fn continuous(&self) -> Result<Box<dyn ContinuousLaw>> {
        Ok(Box::new(ContinuousController::new(self.clone())))
    }
    fn clone_boxed(&self) -> Box<dyn FeedbackLaw> {
        Box::new(self.clone())
    }
}

impl From<ControlLaw> for Box<dyn FeedbackLaw> {
    fn from(law: ControlLaw) -> Self {
        Box::new(law)
    }
}

impl DiscreteLaw for DiscreteController {
    fn update(&mut self, m: &Measured) -> Command {
        let (spool, filter_output) = DiscreteController::update(self, m.error());
        Command { spool, filter_output }
    }
    fn settle(&mut self, error: f64) {
        DiscreteController::settle(self, error)
    }
    fn dc_gain(&self) -> f64 {
        DiscreteController::dc_gain(self)
    }
    fn state(&self) -> Vec<f64> {
        DiscreteController::state(self)
    }
    fn state_len(&self) -> usize {
        DiscreteController::state_len(self)
    }
    fn set_state(&mut self, state: &[f64]) {
        DiscreteController::set_state(self, state)
    }
    fn set_frequency_scale(&mut self, scale: f64) -> Result<()> {
        DiscreteController::set_frequency_scale(self, scale)
    }
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<()> {
        match name {
            "imc_zeta" if !self.resonators.is_empty() => self.set_zeta(value),
            _ => Err(Error::Unsupported {
                what: format!("setting `{name}` = {value} while running"),
                context: "the P / internal-model law (it has `imc_zeta` when it has filters)",
            }),
        }
    }
    fn response(&self, z: Complex64) -> Option<Complex64> {
        Some(DiscreteController::response(self, z))
    }
    fn state_space(&self) -> Option<LawStateSpace> {
        Some(DiscreteController::state_space(self))
    }
    fn clone_boxed(&self) -> Box<dyn DiscreteLaw> {
        Box::new(self.clone())
    }
}

impl ContinuousLaw for ContinuousController {
    fn state_len(&self) -> usize {
        ContinuousController::state_len(self)
    }
    fn output(&self, x: &[f64], m: &Measured) -> Command {
        let (spool, filter_output) = ContinuousController::output(self, x, m.error());
        Command { spool, filter_output }
    }
    fn derivatives(&self, x: &[f64], m: &Measured, out: &mut [f64]) {
        ContinuousController::derivatives(self, x, m.error(), m.frequency_scale, out)
    }
    fn settle(&self, error: f64, x: &mut [f64]) {
        ContinuousController::settle(self, error, x)
    }
    fn dc_gain(&self) -> f64 {
        self.law.dc_gain()
    }
    fn clone_boxed(&self) -> Box<dyn ContinuousLaw> {
        Box::new(self.clone())
    }
}
