//! Mold-referenced tracking of a waveform (SPEC §7, non-sinusoidal oscillation).
//!
//! A skewed waveform *intends* harmonics of the oscillation frequency, and the
//! beam passes the piston's harmonic `k` to the mold multiplied by its response
//! `H(jkω)` (39× on the testbed's 2nd harmonic). Following the reference at
//! the piston therefore does not make the mold follow it. This law:
//!
//! 1. keeps the internal-model filter loop of [`ControlLaw`] with a filter at
//!    every order `k = 1 … K` of the reference frequency, so the *piston*
//!    follows its reference exactly at those orders, whatever the servo's
//!    nonlinearity does there;
//! 2. corrects that piston reference at each order so the *mold* gets the
//!    intended harmonic: the reference's phasor `P_k` is replaced by
//!    `ρ_k P_k` with `ρ_k = H(0)/Ĥ(jkω)`, the model's beam response
//!    (tabulated over the frequency scales a schedule reaches);
//! 3. where the mold position is measured, adapts a phasor `c_k` per order
//!    from the mold's error `e_m = H(0)(r − P_0) − (x_m − x_m,rest)` so model
//!    error leaves no residual: `c_k ← c_k + 2μT (ρ_k/H(0)) e^{−ikθ} e_m`, an
//!    internal model at `kω` in the mold loop whose residue is rotated by the
//!    model's phase (it converges where `Re(H/Ĥ) > 0`, at the rate `μ` where
//!    the model is exact).
//!
//! The corrected piston reference is `r + Σ Re(((ρ_k − 1) P_k + c_k) e^{ikθ})`.
//! An order the waveform lacks (`P_k = 0`) is thereby removed at the mold, as
//! the sources' filters do. The phasors live in the waveform's rotating frame
//! (`θ = 2π∫f`), so a frequency schedule moves them with the reference
//! (bumpless); the ratios follow the table.

use num_complex::Complex64;

use super::law::{Command, DiscreteLaw, FeedbackLaw, Measured};
use super::{ControlLaw, DiscreteController};
use crate::error::{Error, Result};
use crate::reference::Reference;

/// The model's beam response `Ĥ(jkω₀s)` of one order over frequency scales `s`.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseTable {
    scales: Vec<f64>,
    values: Vec<Complex64>,
}

impl ResponseTable {
    /// Points `(s, Ĥ)`, scales increasing; between them the response is
    /// interpolated linearly.
    pub fn new(points: Vec<(f64, Complex64)>) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::argument("response table", "[]", "at least one (scale, response) point"));
        }
        for (i, &(s, h)) in points.iter().enumerate() {
            if !(s.is_finite() && s > 0.0 && h.re.is_finite() && h.im.is_finite() && h.norm() > 0.0) {
                return Err(Error::argument("response table", format!("point {i} = ({s}, {h})"), "scale > 0, response finite and not 0"));
            }
            if i > 0 && !(s > points[i - 1].0) {
                return Err(Error::argument("response table", format!("point {i} at scale {s}"), "scales increasing"));
            }
        }
        let (scales, values) = points.into_iter().unzip();
        Ok(Self { scales, values })
    }

    /// `(lowest, highest)` scale it covers.
    pub fn span(&self) -> (f64, f64) {
        (self.scales[0], self.scales[self.scales.len() - 1])
    }

    /// `Ĥ` at `scale`; refuses a scale outside the table (no extrapolation
    /// across a resonance).
    pub fn at(&self, scale: f64) -> Result<Complex64> {
        let (lo, hi) = self.span();
        let tol = 1e-12 * hi;
        if !(scale >= lo - tol && scale <= hi + tol) {
            return Err(Error::argument(
                "frequency scale",
                format!("{scale}"),
                "inside the scales the tracking law's beam response was tabulated for",
            ));
        }
        let j = self.scales.partition_point(|&s| s <= scale).clamp(1, self.scales.len().max(2) - 1);
        if self.scales.len() == 1 {
            return Ok(self.values[0]);
        }
        let (s0, s1) = (self.scales[j - 1], self.scales[j]);
        let t = ((scale - s0) / (s1 - s0)).clamp(0.0, 1.0);
        Ok(self.values[j - 1] * (1.0 - t) + self.values[j] * t)
    }
}

/// The law as designed (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingLaw {
    /// `K` and the internal models at the orders `1 … K` (any order).
    pub inner: ControlLaw,
    /// `Ĥ(0)`: mold per piston displacement at rest \[-\] (−1 for a lever pivoted in its middle).
    pub lever: f64,
    /// `Ĥ(jkω₀s)` for `k = 1 … K`.
    pub response: Vec<ResponseTable>,
    /// Adaptation rate `μ` \[1/s\] from the measured mold position (None: the model alone).
    pub adaptation_rate: Option<f64>,
}

impl TrackingLaw {
    pub fn new(inner: ControlLaw, lever: f64, response: Vec<ResponseTable>, adaptation_rate: Option<f64>) -> Result<Self> {
        if !(lever.is_finite() && lever != 0.0) {
            return Err(Error::argument("lever", lever, "finite and not 0"));
        }
        if response.is_empty() {
            return Err(Error::argument("tracked orders", 0, "at least 1"));
        }
        if let Some(mu) = adaptation_rate {
            if !(mu.is_finite() && mu > 0.0) {
                return Err(Error::argument("adaptation rate", mu, "finite and > 0 [1/s]"));
            }
        }
        Ok(Self { inner, lever, response, adaptation_rate })
    }

    pub fn orders(&self) -> usize {
        self.response.len()
    }
}

impl FeedbackLaw for TrackingLaw {
    fn kind(&self) -> &'static str {
        "mold-tracking"
    }
    fn uses_mold(&self) -> bool {
        self.adaptation_rate.is_some()
    }
    fn discretize(&self, period: f64) -> Result<Box<dyn DiscreteLaw>> {
        let k = self.orders();
        let mut law = DiscreteTracking {
            inner: DiscreteController::new(&self.inner, period)?,
            design: self.clone(),
            period,
            targets: vec![Complex64::new(0.0, 0.0); k + 1],
            ratios: vec![Complex64::new(1.0, 0.0); k + 1],
            adapted: vec![Complex64::new(0.0, 0.0); k + 1],
            mold_rest: None,
            scale: f64::NAN,
        };
        law.set_frequency_scale(1.0)?;
        Ok(Box::new(law))
    }
    fn clone_boxed(&self) -> Box<dyn FeedbackLaw> {
        Box::new(self.clone())
    }
}

/// The law at a sample period. Index 0 of the phasor vectors is unused but
/// for `targets[0]`, the reference's offset.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTracking {
    inner: DiscreteController,
    design: TrackingLaw,
    period: f64,
    /// `P_k` of the reference \[m\].
    targets: Vec<Complex64>,
    /// `ρ_k = H(0)/Ĥ(jkω)` at the current scale.
    ratios: Vec<Complex64>,
    /// `c_k` \[m\].
    adapted: Vec<Complex64>,
    /// The mold position with the piston at the reference's offset, from the first sample.
    mold_rest: Option<f64>,
    scale: f64,
}

impl DiscreteTracking {
    /// `e^{ikθ}` for `k = 0 … K`.
    fn turns(&self, theta: f64) -> Vec<Complex64> {
        let one = Complex64::from_polar(1.0, theta);
        let mut out = Vec::with_capacity(self.targets.len());
        let mut z = Complex64::new(1.0, 0.0);
        for _ in 0..self.targets.len() {
            out.push(z);
            z *= one;
        }
        out
    }
}

impl DiscreteLaw for DiscreteTracking {
    fn update(&mut self, m: &Measured) -> Command {
        let Some(theta) = m.phase else {
            // A held reference has no waveform: set_reference refuses it, so this is a caller's bypass.
            let (spool, q) = self.inner.update(m.error());
            return Command { spool, filter_output: q };
        };
        let turns = self.turns(theta);
        let correction: f64 = (1..turns.len())
            .map(|k| (((self.ratios[k] - 1.0) * self.targets[k] + self.adapted[k]) * turns[k]).re)
            .sum();
        let (spool, q) = self.inner.update(m.error() + correction);
        if let (Some(mu), Some(mold)) = (self.design.adaptation_rate, m.mold) {
            let lever = self.design.lever;
            let rest = *self.mold_rest.get_or_insert(mold - lever * (m.piston - self.targets[0].re));
            let intended: f64 = (1..turns.len()).map(|k| (self.targets[k] * turns[k]).re).sum();
            let error = lever * intended - (mold - rest);
            let gain = 2.0 * mu * self.period / lever * error;
            for k in 1..turns.len() {
                self.adapted[k] += gain * self.ratios[k] * turns[k].conj();
            }
        }
        Command { spool, filter_output: q + correction }
    }
    fn settle(&mut self, error: f64) {
        self.inner.settle(error);
        self.adapted.iter_mut().for_each(|c| *c = Complex64::new(0.0, 0.0));
        self.mold_rest = None;
    }
    fn dc_gain(&self) -> f64 {
        self.inner.dc_gain()
    }
    fn state(&self) -> Vec<f64> {
        let mut s = self.inner.state();
        s.extend(self.adapted[1..].iter().flat_map(|c| [c.re, c.im]));
        s.push(self.mold_rest.unwrap_or(f64::NAN));
        s
    }
    fn state_len(&self) -> usize {
        self.inner.state_len() + 2 * self.design.orders() + 1
    }
    fn set_state(&mut self, state: &[f64]) {
        let n = self.inner.state_len();
        self.inner.set_state(&state[..n]);
        for (c, pair) in self.adapted[1..].iter_mut().zip(state[n..].chunks_exact(2)) {
            *c = Complex64::new(pair[0], pair[1]);
        }
        let rest = state[state.len() - 1];
        self.mold_rest = rest.is_finite().then_some(rest);
    }
    fn set_frequency_scale(&mut self, scale: f64) -> Result<()> {
        if scale == self.scale {
            return Ok(());
        }
        let mut ratios = vec![Complex64::new(1.0, 0.0)];
        for table in &self.design.response {
            ratios.push(self.design.lever / table.at(scale)?);
        }
        self.inner.set_frequency_scale(scale)?;
        self.ratios = ratios;
        self.scale = scale;
        Ok(())
    }
    fn set_reference(&mut self, reference: &Reference) -> Result<()> {
        self.targets = reference.harmonics(self.design.orders()).ok_or(Error::Unsupported {
            what: "a held reference".into(),
            context: "the mold-tracking law (it follows an oscillation's waveform)",
        })?;
        Ok(())
    }
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<()> {
        match name {
            "imc_zeta" => self.inner.set_zeta(value),
            _ => Err(Error::Unsupported {
                what: format!("setting `{name}` = {value} while running"),
                context: "the mold-tracking law (it has `imc_zeta`)",
            }),
        }
    }
    fn clone_boxed(&self) -> Box<dyn DiscreteLaw> {
        Box::new(self.clone())
    }
}
