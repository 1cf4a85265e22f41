//! The internal-model filter of SPEC §5.2–5.4 for one frequency.
//!
//! `F(s) = 2ζω s / (s² + 2ζω s + ω²)` is wired as `q = F·(e + q)`, so the loop
//! sees `e + q = e / (1 − F) = G(s) e` with
//!
//! ```text
//! G(s) = (s² + 2ζω s + ω²) / (s² + ω²) = 1 + R(s),   R(s) = 2ζω s / (s² + ω²).
//! ```
//!
//! `R` is an undamped resonator: poles at `±jω` inside the loop give zero
//! error at `ω`. Closing it around a loop whose closed-loop response is `T`
//! gives `1 + T R = 0`; near `s = jω`, `R ≈ ζω/(s − jω)`, so the new pole sits
//! at `jω − ζω T(jω)`: stable iff `Re T(jω) > 0` (the technical condition).
//!
//! The modified topology (SPEC §5.3) rotates the resonator's residue by the
//! compensation phase `φ`:
//!
//! ```text
//! R_φ(s) = 2ζω (s cos φ + ω sin φ) / (s² + ω²),   residue at jω: ζω e^{−jφ},
//! ```
//!
//! which moves the pole to `jω − ζω e^{−jφ} T(jω)`; with `φ = arg T(jω)` the
//! shift is `−ζω |T(jω)|`, straight into the left half plane whatever the
//! phase of `T`. `φ = 0` is the sources' filter. The poles of `G` stay at
//! `±jω`, so the error at `ω` is still zero.
//!
//! In discrete time the resonator is the pre-warped Tustin image of `R_φ`,
//! which sends `s = jω` to `z = e^{jωT}` exactly, realised in rotation form:
//! two states that turn by `ωT` each sample. The states are the phasor of
//! the sinusoid the filter has learnt, so changing `ω` (frequency scheduling)
//! keeps that sinusoid's amplitude and phase: no bump.

use num_complex::Complex64;

use crate::error::{Error, Result};

/// One internal-model filter: the frequency it removes, its width and the
/// compensation phase of the modified topology.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImcFilter {
    /// Frequency `ω` to reject \[rad/s\].
    pub frequency: f64,
    /// Filter damping `ζ` \[-\]: the notch width; the sources use 0.1.
    pub zeta: f64,
    /// Compensation phase `φ` \[rad\]: 0 for the sources' filter, `arg T(jω)`
    /// for the modified topology.
    pub phase: f64,
}

impl ImcFilter {
    /// The sources' filter (`φ = 0`).
    pub fn new(frequency: f64, zeta: f64) -> Result<Self> {
        Self::with_phase(frequency, zeta, 0.0)
    }

    /// A filter of the modified topology with compensation phase `phase` \[rad\].
    pub fn with_phase(frequency: f64, zeta: f64, phase: f64) -> Result<Self> {
        if !(frequency.is_finite() && frequency > 0.0) {
            return Err(Error::argument("imc frequency", format!("{frequency} rad/s"), "finite and > 0"));
        }
        if !(zeta.is_finite() && zeta > 0.0 && zeta <= 1.0) {
            return Err(Error::argument("imc zeta", zeta, "in (0, 1]"));
        }
        if !(phase.is_finite() && phase.abs() <= std::f64::consts::PI) {
            return Err(Error::argument("imc phase", format!("{phase} rad"), "within [−π, π]"));
        }
        Ok(Self { frequency, zeta, phase })
    }

    /// `R_φ(s)` as numerator and denominator (the denominator is 0 at `±jω`).
    fn fraction(&self, s: Complex64) -> (Complex64, Complex64) {
        let w = self.frequency;
        (2.0 * self.zeta * w * (s * self.phase.cos() + w * self.phase.sin()), s * s + w * w)
    }

    /// `R_φ(s)`, the resonator the filter adds to the error.
    pub fn resonator_response(&self, s: Complex64) -> Complex64 {
        let (num, den) = self.fraction(s);
        num / den
    }

    /// `F(s) = R/(1 + R)` of the continuous filter.
    pub fn filter_response(&self, s: Complex64) -> Complex64 {
        let (num, den) = self.fraction(s);
        num / (den + num)
    }

    /// `G(s) = 1/(1 − F(s)) = 1 + R(s)`, the factor the filter puts in the loop.
    pub fn loop_factor(&self, s: Complex64) -> Complex64 {
        1.0 + self.resonator_response(s)
    }

    /// The discrete resonator for sample period `period` \[s\].
    pub fn discrete(&self, period: f64) -> Result<DiscreteResonator> {
        let mut r = DiscreteResonator {
            zeta: self.zeta,
            phase: self.phase,
            period,
            frequency: 0.0,
            rotation: [0.0; 2],
            input: [0.0; 2],
            feedthrough: 0.0,
            state: [0.0; 2],
        };
        r.retune(self.frequency)?;
        Ok(r)
    }
}

/// `R_d(z) = D + C (zI − Rot(ωT))⁻¹ B` with `C = [1, 0]`: the pre-warped
/// Tustin image of `R_φ(s)`.
///
/// `Rot` is an exact rotation, so the poles are `e^{±jωT}` and the notch of
/// `F_d = R_d/(1 + R_d)` at `ω` is exact: `F_d(e^{jωT}) = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteResonator {
    zeta: f64,
    phase: f64,
    period: f64,
    frequency: f64,
    /// `(cos ωT, sin ωT)`.
    rotation: [f64; 2],
    input: [f64; 2],
    feedthrough: f64,
    state: [f64; 2],
}

impl DiscreteResonator {
    /// Moves the resonator to `frequency` \[rad/s\], keeping its state: the
    /// learnt sinusoid goes on with the same amplitude and phase.
    pub fn retune(&mut self, frequency: f64) -> Result<()> {
        let nyquist = std::f64::consts::PI / self.period;
        if !(frequency.is_finite() && frequency > 0.0 && frequency < nyquist) {
            return Err(Error::argument(
                "imc frequency",
                format!("{} Hz at a sample rate of {} Hz", frequency / std::f64::consts::TAU, 1.0 / self.period),
                "above 0 and below the Nyquist frequency (half the sample rate)",
            ));
        }
        let w = frequency;
        let theta = w * self.period;
        let (sin, cos) = theta.sin_cos();
        // Tustin s = c (1 − z⁻¹)/(1 + z⁻¹), pre-warped so that s = jω ↦ e^{jωT}.
        let c = w / (0.5 * theta).tan();
        let k = 2.0 * self.zeta * w / (c * c + w * w);
        let (ps, pc) = self.phase.sin_cos();
        // R_d = (n0 + n1 z⁻¹ + n2 z⁻²) / (1 − 2 cos θ z⁻¹ + z⁻²).
        let n0 = k * (c * pc + w * ps);
        let n1 = 2.0 * k * w * ps;
        let n2 = k * (w * ps - c * pc);
        // Strictly proper part (β1 z⁻¹ + β2 z⁻²)/den, then its rotation-form input.
        let beta1 = n1 + 2.0 * cos * n0;
        let beta2 = n2 - n0;
        self.frequency = w;
        self.rotation = [cos, sin];
        self.feedthrough = n0;
        self.input = [beta1, -(beta2 + cos * beta1) / sin];
        Ok(())
    }

    /// `(cos ωT, sin ωT)`, the input `B` and the feedthrough `D` of the
    /// rotation form.
    pub fn coefficients(&self) -> ([f64; 2], [f64; 2], f64) {
        (self.rotation, self.input, self.feedthrough)
    }

    /// Changes the filter width `ζ`, keeping the frequency and the state.
    pub fn set_zeta(&mut self, zeta: f64) -> Result<()> {
        if !(zeta.is_finite() && zeta > 0.0 && zeta <= 1.0) {
            return Err(Error::argument("imc zeta", zeta, "in (0, 1]"));
        }
        self.zeta = zeta;
        self.retune(self.frequency)
    }

    /// Current frequency \[rad/s\].
    pub fn frequency(&self) -> f64 {
        self.frequency
    }

    /// Output for input `v`, advancing the state by one sample.
    pub fn update(&mut self, v: f64) -> f64 {
        let [x0, x1] = self.state;
        let [cos, sin] = self.rotation;
        self.state = [cos * x0 - sin * x1 + self.input[0] * v, sin * x0 + cos * x1 + self.input[1] * v];
        x0 + self.feedthrough * v
    }

    /// `R_d(1)`: what the resonator passes of a constant input (0 for `φ = 0`).
    pub fn dc_gain(&self) -> f64 {
        self.response(Complex64::new(1.0, 0.0)).re
    }

    /// Sets the state to the steady state for a constant input `v`.
    pub fn settle(&mut self, v: f64) {
        // x = Rot x + B v  ⇒  x = (I − Rot)⁻¹ B v.
        let [cos, sin] = self.rotation;
        let (a, b) = (1.0 - cos, sin);
        let det = a * a + b * b;
        let [b0, b1] = self.input;
        self.state = [(a * b0 - b * b1) * v / det, (b * b0 + a * b1) * v / det];
    }

    /// `R_d(z)` as numerator and denominator (the denominator is 0 at the poles).
    fn fraction(&self, z: Complex64) -> (Complex64, Complex64) {
        let [cos, sin] = self.rotation;
        let den = (z - cos) * (z - cos) + sin * sin;
        (self.feedthrough * den + (z - cos) * self.input[0] - sin * self.input[1], den)
    }

    /// `R_d(z)`.
    pub fn response(&self, z: Complex64) -> Complex64 {
        let (num, den) = self.fraction(z);
        num / den
    }

    /// `F_d(z) = R_d/(1 + R_d)`: the discrete counterpart of `F(s)`.
    pub fn filter_response(&self, z: Complex64) -> Complex64 {
        let (num, den) = self.fraction(z);
        num / (den + num)
    }

    /// `G_d(z) = 1 + R_d(z)`, the factor the filter puts in the loop.
    pub fn loop_factor(&self, z: Complex64) -> Complex64 {
        1.0 + self.response(z)
    }

    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    pub fn set_state(&mut self, state: [f64; 2]) {
        self.state = state;
    }
}
