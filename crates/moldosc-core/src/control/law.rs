//! The control-law door: what a feedback law implements to drive the valve.
//!
//! A law is a design-time value ([`FeedbackLaw`]) that realises itself in
//! discrete time at a sample period ([`DiscreteLaw`], zero-order hold on the
//! command) and, where it has one, in continuous time ([`ContinuousLaw`],
//! its states integrated with the plant's). The simulation only talks to
//! these traits; which laws exist, by name, is the table in
//! [`super::registry`]. See `docs/extending-laws.md` for the path to add one.

use std::fmt::Debug;

use nalgebra::DMatrix;
use num_complex::Complex64;

use crate::error::{Error, Result};
use crate::reference::Reference;

/// What a law reads at a sample (or at an integration stage, continuous).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// \[s\]
    pub time: f64,
    /// Piston reference `r` \[m\].
    pub reference: f64,
    /// Piston position `x_p` \[m\].
    pub piston: f64,
    /// Mold position `x_m` \[m\], present when the law asks for it
    /// ([`FeedbackLaw::uses_mold`]); computing it costs a reduced-plant output.
    pub mold: Option<f64>,
    /// Every filter frequency over its nominal value (frequency scheduling).
    pub frequency_scale: f64,
    /// The reference waveform's phase `θ` \[rad\] (None for a held reference):
    /// `r = P_0 + Σ Re(P_k e^{ikθ})` with the phasors a law receives in
    /// [`DiscreteLaw::set_reference`].
    pub phase: Option<f64>,
}

impl Measured {
    /// The tracking error `e = r − x_p` \[m\].
    pub fn error(&self) -> f64 {
        self.reference - self.piston
    }
}

/// What a law commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Spool command `u` \[m\].
    pub spool: f64,
    /// What the law's internal model adds to the error, `q = u/K − e` \[m\]
    /// (0 for a law without one); recorded as the `filter_output` channel.
    pub filter_output: f64,
}

/// `(A, B, C, D)` of a linear discrete law: `x⁺ = A x + B e`, `u = C·x + D e`.
pub type LawStateSpace = (DMatrix<f64>, Vec<f64>, Vec<f64>, f64);

/// A feedback law as designed, before it is realised at a sample period.
pub trait FeedbackLaw: Debug + Send + Sync {
    /// The registry name of its kind (`p`, `imc`, …).
    fn kind(&self) -> &'static str;
    /// Whether [`Measured::mold`] must be filled.
    fn uses_mold(&self) -> bool {
        false
    }
    /// The law in discrete time at sample period `period` \[s\].
    fn discretize(&self, period: f64) -> Result<Box<dyn DiscreteLaw>>;
    /// The law in continuous time, if it has a continuous form.
    fn continuous(&self) -> Result<Box<dyn ContinuousLaw>> {
        Err(Error::argument("timing", "continuous", "discrete for this control law"))
    }
    fn clone_boxed(&self) -> Box<dyn FeedbackLaw>;
}

impl Clone for Box<dyn FeedbackLaw> {
    fn clone(&self) -> Self {
        self.clone_boxed()
    }
}

/// A law realised in discrete time.
pub trait DiscreteLaw: Debug + Send + Sync {
    /// The command for the sample `m`; advances the law's state.
    fn update(&mut self, m: &Measured) -> Command;
    /// The rest state for a constant error `e`.
    fn settle(&mut self, error: f64);
    /// `C(1)`: spool per metre of a constant error at rest (the start at the
    /// static equilibrium puts the piston where the law holds the load).
    fn dc_gain(&self) -> f64;
    fn state(&self) -> Vec<f64>;
    fn state_len(&self) -> usize;
    /// Restores [`Self::state`] (its length is checked by the caller).
    fn set_state(&mut self, state: &[f64]);
    /// Retunes every frequency the law follows by `scale` (states kept).
    fn set_frequency_scale(&mut self, _scale: f64) -> Result<()> {
        Ok(())
    }
    /// The reference the law will follow from now on: a law that needs the
    /// reference's harmonics (a waveform tracker) takes them from here.
    /// Called when the simulation is built and whenever its reference changes.
    fn set_reference(&mut self, _reference: &Reference) -> Result<()> {
        Ok(())
    }
    /// The frequency scales `(lowest, highest)` the law was designed for
    /// (None: any); a reference outside is refused when it is set.
    fn frequency_scales(&self) -> Option<(f64, f64)> {
        None
    }
    /// Changes a named parameter while running (e.g. `imc_zeta`).
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<()> {
        Err(Error::Unsupported {
            what: format!("setting `{name}` = {value} while running"),
            context: "this control law",
        })
    }
    /// `C(z) = u/e` for a linear law.
    fn response(&self, _z: Complex64) -> Option<Complex64> {
        None
    }
    /// State-space form for a linear law.
    fn state_space(&self) -> Option<LawStateSpace> {
        None
    }
    fn clone_boxed(&self) -> Box<dyn DiscreteLaw>;
}

impl Clone for Box<dyn DiscreteLaw> {
    fn clone(&self) -> Self {
        self.clone_boxed()
    }
}

/// A law realised in continuous time; its states are integrated with the plant.
pub trait ContinuousLaw: Debug + Send + Sync {
    fn state_len(&self) -> usize;
    /// The command at law state `x`.
    fn output(&self, x: &[f64], m: &Measured) -> Command;
    /// Writes `ẋ` into `out`.
    fn derivatives(&self, x: &[f64], m: &Measured, out: &mut [f64]);
    /// The rest state for a constant error `e`.
    fn settle(&self, error: f64, x: &mut [f64]);
    fn dc_gain(&self) -> f64;
    fn clone_boxed(&self) -> Box<dyn ContinuousLaw>;
}

impl Clone for Box<dyn ContinuousLaw> {
    fn clone(&self) -> Self {
        self.clone_boxed()
    }
}
