//! The internal-model filter of SPEC §5.2 for one frequency.
//!
//! `F(s) = 2ζω s / (s² + 2ζω s + ω²)` is wired as `q = F·(e + q)`, so the loop
//! sees `e + q = e / (1 − F) = G(s) e` with
//!
//! ```text
//! G(s) = (s² + 2ζω s + ω²) / (s² + ω²) = 1 + R(s),   R(s) = 2ζω s / (s² + ω²).
//! ```
//!
//! `R` is an undamped resonator: poles at `±jω` inside the loop give zero
//! error at `ω`. In discrete time the resonator is mapped by the Tustin
//! transform pre-warped at `ω`, which sends `s = jω` to `z = e^{jωT}` exactly,
//! so the discrete poles sit on the unit circle at `ωT` and `F_d(e^{jωT}) = 1`.

use num_complex::Complex64;

use crate::error::{Error, Result};

/// One internal-model filter: the frequency it removes and its width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImcFilter {
    /// Frequency `ω` to reject \[rad/s\].
    pub frequency: f64,
    /// Filter damping `ζ` \[-\]: the notch width; the sources use 0.1.
    pub zeta: f64,
}

impl ImcFilter {
    pub fn new(frequency: f64, zeta: f64) -> Result<Self> {
        if !(frequency.is_finite() && frequency > 0.0) {
            return Err(Error::argument("imc frequency", format!("{frequency} rad/s"), "finite and > 0"));
        }
        if !(zeta.is_finite() && zeta > 0.0 && zeta <= 1.0) {
            return Err(Error::argument("imc zeta", zeta, "in (0, 1]"));
        }
        Ok(Self { frequency, zeta })
    }

    /// `F(s)` of the continuous filter.
    pub fn filter_response(&self, s: Complex64) -> Complex64 {
        let w = self.frequency;
        let two_zw = 2.0 * self.zeta * w;
        two_zw * s / (s * s + two_zw * s + w * w)
    }

    /// `G(s) = 1/(1 − F(s))`, the factor the filter puts in the loop.
    pub fn loop_factor(&self, s: Complex64) -> Complex64 {
        let w = self.frequency;
        1.0 + 2.0 * self.zeta * w * s / (s * s + w * w)
    }

    /// The pre-warped Tustin resonator for sample period `period` \[s\].
    pub fn discrete(&self, period: f64) -> Result<DiscreteResonator> {
        let nyquist = std::f64::consts::PI / period;
        if !(self.frequency < nyquist) {
            return Err(Error::argument(
                "imc frequency",
                format!("{} Hz at a sample rate of {} Hz", self.frequency / std::f64::consts::TAU, 1.0 / period),
                "below the Nyquist frequency (half the sample rate)",
            ));
        }
        let w = self.frequency;
        let c = w / (0.5 * w * period).tan();
        let d0 = c * c + w * w;
        Ok(DiscreteResonator {
            gain: 2.0 * self.zeta * w * c / d0,
            a1: 2.0 * (w * w - c * c) / d0,
            s1: 0.0,
            s2: 0.0,
        })
    }
}

/// `R_d(z) = g (1 − z⁻²) / (1 + a₁ z⁻¹ + z⁻²)` in transposed direct form II.
///
/// The `z⁻²` coefficient of the denominator is exactly 1, so the poles stay on
/// the unit circle in floating point and the notch stays exact.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteResonator {
    gain: f64,
    a1: f64,
    s1: f64,
    s2: f64,
}

impl DiscreteResonator {
    /// Output for input `v`, advancing the state by one sample.
    pub fn update(&mut self, v: f64) -> f64 {
        let q = self.gain * v + self.s1;
        self.s1 = self.s2 - self.a1 * q;
        self.s2 = -self.gain * v - q;
        q
    }

    /// Sets the state to the rest point for a constant input `v` (output 0).
    pub fn settle(&mut self, v: f64) {
        self.s1 = -self.gain * v;
        self.s2 = -self.gain * v;
    }

    /// `F_d(z) = R_d/(1 + R_d)`: the discrete counterpart of `F(s)`.
    pub fn filter_response(&self, z: Complex64) -> Complex64 {
        let zi = 1.0 / z;
        let num = self.gain * (1.0 - zi * zi);
        let den = 1.0 + self.a1 * zi + zi * zi;
        num / (den + num)
    }

    pub fn state(&self) -> [f64; 2] {
        [self.s1, self.s2]
    }

    pub fn set_state(&mut self, state: [f64; 2]) {
        [self.s1, self.s2] = state;
    }
}
