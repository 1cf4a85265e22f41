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
//! 3. where the mold position is measured, estimates the beam's actual
//!    response at each intended order, `H̃_k`, from the piston's and the
//!    mold's phasors at that order, `X̄_k` and `M̄_k`, and moves a correction
//!    phasor `c_k` towards the piston phasor that response asks for,
//!    `ċ_k = μ (H(0) P_k / H̃_k − ρ_k P_k − c_k)`, so model error leaves no
//!    residual. The phasors are what the law asks for less the low-passed
//!    (rate `λ`) demodulated errors, `X̄_k = ρ_k P_k + c_k − ⟨2e^{−ikθ} e_p⟩`
//!    and `M̄_k = H(0) P_k − ⟨2e^{−ikθ} e_m⟩` (`e_p` the piston's error from
//!    its corrected reference, `e_m` the mold's from the intended motion):
//!    demodulating the small errors, not the positions, keeps the 3 mm
//!    fundamental from leaking into the 10 µm the piston makes at the
//!    testbed's resonant 2nd harmonic. The estimate is the response relative
//!    to the model, `κ_k = H̃_k/Ĥ_k`, so under a frequency schedule the
//!    model's change carries over at once (with the model exact `κ` stays 1
//!    and the correction 0), updated by a normalised least-mean-squares step,
//!    `κ += λT (M̄ − κφ) φ* / (|φ|² + ε²)` with the regressor `φ = Ĥ X̄` and
//!    `ε` a tenth of `|H(0) P_k|`: it starts at the model (bumpless), and
//!    where the piston's phasor vanishes it stands still instead of dividing
//!    by it (the plain ratio `M̄/X̄` has a fixed point at `X̄ = M̄ = 0`, where a
//!    simulation of the testbed with its mold 5 % heavier than modelled
//!    settled, the 2nd harmonic missing from the mold). With the estimate
//!    right the update converges at the rate `μ` whatever the model's phase
//!    error; a gradient step on the mold error would converge at
//!    `μ Re(H/Ĥ)`, 0.05 μ on the testbed with its mold 10 % lighter.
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

/// Orders whose intended content is below this share of the largest are left
/// to the model: while the loop settles their demodulated phasors are mostly
/// the others' leakage (the estimate's regressor would be noise), and the
/// residual their model error leaves is this share of the model's relative
/// error.
pub const LEARNT_SHARE: f64 = 0.01;

/// The estimate's regularisation `ε` as a share of the intended mold phasor
/// at the order, `|H(0) P_k|`.
pub const ESTIMATE_FLOOR: f64 = 0.1;

/// Saved state values per tracked order: `c`, the two demodulated errors and
/// the response estimate (complex each), and whether the order is learnt.
const STATES_PER_ORDER: usize = 9;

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
    /// Rates `(μ, λ)` \[1/s\] of the correction and of the response estimate
    /// from the measured mold position (None: the model alone).
    pub adaptation: Option<(f64, f64)>,
}

impl TrackingLaw {
    pub fn new(inner: ControlLaw, lever: f64, response: Vec<ResponseTable>, adaptation: Option<(f64, f64)>) -> Result<Self> {
        if !(lever.is_finite() && lever != 0.0) {
            return Err(Error::argument("lever", lever, "finite and not 0"));
        }
        if response.is_empty() {
            return Err(Error::argument("tracked orders", 0, "at least 1"));
        }
        if let Some((mu, lambda)) = adaptation {
            if !(mu.is_finite() && mu > 0.0 && lambda.is_finite() && lambda > 0.0) {
                return Err(Error::argument("adaptation rates", format!("({mu}, {lambda})"), "finite and > 0 [1/s]"));
            }
        }
        Ok(Self { inner, lever, response, adaptation })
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
        self.adaptation.is_some()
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
            piston_errors: vec![Complex64::new(0.0, 0.0); k + 1],
            mold_errors: vec![Complex64::new(0.0, 0.0); k + 1],
            responses: vec![Complex64::new(0.0, 0.0); k + 1],
            estimating: vec![false; k + 1],
            turns: vec![Complex64::new(1.0, 0.0); k + 1],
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
    /// The low-passed demodulated errors of the piston (from its corrected
    /// reference) and of the mold (from the intended motion) \[m\].
    piston_errors: Vec<Complex64>,
    mold_errors: Vec<Complex64>,
    /// `κ_k = H̃_k/Ĥ_k`, the estimated beam response over the model's.
    responses: Vec<Complex64>,
    /// Whether order `k` is intended (`P_k ≠ 0`) and its response estimated.
    estimating: Vec<bool>,
    /// `e^{ikθ}` of the current sample.
    turns: Vec<Complex64>,
    /// The mold position with the piston at the reference's offset, from the first sample.
    mold_rest: Option<f64>,
    scale: f64,
}

impl DiscreteTracking {
    /// Fills [`Self::turns`] with `e^{ikθ}` for `k = 0 … K` (a buffer kept: this runs every control step).
    fn turn_to(&mut self, theta: f64) {
        let one = Complex64::from_polar(1.0, theta);
        let mut z = Complex64::new(1.0, 0.0);
        for turn in &mut self.turns {
            *turn = z;
            z *= one;
        }
    }
}

impl DiscreteTracking {
    /// Starts the response estimate at the model (errors 0) for every intended
    /// order not estimated yet.
    fn start_estimates(&mut self) {
        let largest = self.targets[1..].iter().fold(0.0f64, |a, p| a.max(p.norm()));
        for k in 1..self.targets.len() {
            let intended = self.targets[k].norm() > 1e-9 * largest;
            let learnt = self.targets[k].norm() >= LEARNT_SHARE * largest;
            if !(learnt && self.estimating[k]) {
                self.piston_errors[k] = Complex64::new(0.0, 0.0);
                self.mold_errors[k] = Complex64::new(0.0, 0.0);
                self.responses[k] = Complex64::new(1.0, 0.0);
            }
            if !intended {
                self.adapted[k] = Complex64::new(0.0, 0.0);
            }
            self.estimating[k] = learnt;
        }
    }
}

impl DiscreteLaw for DiscreteTracking {
    fn update(&mut self, m: &Measured) -> Command {
        let Some(theta) = m.phase else {
            // A held reference has no waveform: set_reference refuses it, so this is a caller's bypass.
            let (spool, q) = self.inner.update(m.error());
            return Command { spool, filter_output: q };
        };
        self.turn_to(theta);
        let turns = std::mem::take(&mut self.turns);
        let correction: f64 = (1..turns.len())
            .map(|k| (((self.ratios[k] - 1.0) * self.targets[k] + self.adapted[k]) * turns[k]).re)
            .sum();
        let piston_error = m.error() + correction;
        let (spool, q) = self.inner.update(piston_error);
        if let (Some((mu, lambda)), Some(mold)) = (self.design.adaptation, m.mold) {
            let lever = self.design.lever;
            let rest = *self.mold_rest.get_or_insert(mold - lever * (m.piston - self.targets[0].re));
            let intended: f64 = (1..turns.len()).map(|k| (self.targets[k] * turns[k]).re).sum();
            let mold_error = lever * intended - (mold - rest);
            let (beta, step) = (lambda * self.period, mu * self.period);
            for k in (1..turns.len()).filter(|&k| self.estimating[k]) {
                let back = 2.0 * turns[k].conj();
                let (ep, em) = (self.piston_errors[k], self.mold_errors[k]);
                self.piston_errors[k] = ep + beta * (piston_error * back - ep);
                self.mold_errors[k] = em + beta * (mold_error * back - em);
                let asked = self.ratios[k] * self.targets[k];
                let piston = asked + self.adapted[k] - self.piston_errors[k];
                let mold = lever * self.targets[k] - self.mold_errors[k];
                // The estimate is the beam's response over the model's, κ = H/Ĥ, so the model's change with
                // the frequency carries over at once while κ follows: with the model exact, a schedule
                // leaves κ = 1 and the correction 0.
                let regressor = lever / self.ratios[k] * piston;
                let floor = ESTIMATE_FLOOR * (lever * self.targets[k]).norm();
                let kappa = self.responses[k];
                let kappa = kappa
                    + beta * (mold - kappa * regressor) * regressor.conj() / (regressor.norm_sqr() + floor * floor);
                let goal = asked / kappa - asked;
                if goal.re.is_finite() && goal.im.is_finite() {
                    self.responses[k] = kappa;
                    let c = self.adapted[k];
                    self.adapted[k] = c + step * (goal - c);
                }
            }
        }
        self.turns = turns;
        Command { spool, filter_output: q + correction }
    }
    fn settle(&mut self, error: f64) {
        self.inner.settle(error);
        self.adapted.iter_mut().for_each(|c| *c = Complex64::new(0.0, 0.0));
        self.estimating.iter_mut().for_each(|e| *e = false);
        self.start_estimates();
        self.mold_rest = None;
    }
    fn dc_gain(&self) -> f64 {
        self.inner.dc_gain()
    }
    fn state(&self) -> Vec<f64> {
        let mut s = self.inner.state();
        for k in 1..self.targets.len() {
            let (c, x, y, h) = (self.adapted[k], self.piston_errors[k], self.mold_errors[k], self.responses[k]);
            s.extend([c.re, c.im, x.re, x.im, y.re, y.im, h.re, h.im, f64::from(u8::from(self.estimating[k]))]);
        }
        s.push(self.mold_rest.unwrap_or(f64::NAN));
        s
    }
    fn state_len(&self) -> usize {
        self.inner.state_len() + STATES_PER_ORDER * self.design.orders() + 1
    }
    fn set_state(&mut self, state: &[f64]) {
        let n = self.inner.state_len();
        self.inner.set_state(&state[..n]);
        for (k, v) in (1..self.targets.len()).zip(state[n..].chunks_exact(STATES_PER_ORDER)) {
            self.adapted[k] = Complex64::new(v[0], v[1]);
            self.piston_errors[k] = Complex64::new(v[2], v[3]);
            self.mold_errors[k] = Complex64::new(v[4], v[5]);
            self.responses[k] = Complex64::new(v[6], v[7]);
            self.estimating[k] = v[8] != 0.0;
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
        self.start_estimates();
        Ok(())
    }
    fn frequency_scales(&self) -> Option<(f64, f64)> {
        self.design.response.iter().map(ResponseTable::span).reduce(|(a, b), (c, d)| (a.max(c), b.min(d)))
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
