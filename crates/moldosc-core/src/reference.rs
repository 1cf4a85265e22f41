//! The position reference `r(t)`: the caster's sinusoid, whose frequency may
//! change with time (SPEC §5.4), optionally with a small probing sinusoid
//! on top (to measure the closed-loop response `T(jω)`, SPEC §5.2).

use std::f64::consts::TAU;

use num_complex::Complex64;

use crate::error::{Error, Result};
pub use crate::waveform::Waveform;

/// Reference frequency as a function of time: piecewise linear between
/// breakpoints, constant before the first and after the last.
///
/// The sinusoid's phase is the integral of the frequency, so it stays
/// continuous whatever the schedule (no jump of `r` when `f` changes).
#[derive(Debug, Clone, PartialEq)]
pub struct FrequencySchedule {
    /// `(t [s], f [Hz])`, times increasing.
    breakpoints: Vec<(f64, f64)>,
    /// Phase `2π ∫₀^{t_k} f dt` at each breakpoint \[rad\].
    phases: Vec<f64>,
}

impl FrequencySchedule {
    /// A constant frequency \[Hz\].
    pub fn constant(frequency_hz: f64) -> Result<Self> {
        Self::new(vec![(0.0, frequency_hz)])
    }

    /// Piecewise-linear frequency through `breakpoints` `(t [s], f [Hz])`.
    /// A step is two breakpoints at the same time.
    pub fn new(breakpoints: Vec<(f64, f64)>) -> Result<Self> {
        if breakpoints.is_empty() {
            return Err(Error::argument("frequency schedule", "[]", "at least one (time, frequency) point"));
        }
        for (i, &(t, f)) in breakpoints.iter().enumerate() {
            if !(t.is_finite() && t >= 0.0 && f.is_finite() && f > 0.0) {
                return Err(Error::argument(
                    "frequency schedule",
                    format!("point {i} = ({t} s, {f} Hz)"),
                    "times finite and >= 0, frequencies finite and > 0",
                ));
            }
            if i > 0 && t < breakpoints[i - 1].0 {
                return Err(Error::argument(
                    "frequency schedule",
                    format!("point {i} at {t} s after point {} at {} s", i - 1, breakpoints[i - 1].0),
                    "times in increasing order",
                ));
            }
        }
        let (t0, f0) = breakpoints[0];
        let mut phases = vec![TAU * f0 * t0];
        for w in breakpoints.windows(2) {
            let ((ta, fa), (tb, fb)) = (w[0], w[1]);
            phases.push(phases[phases.len() - 1] + TAU * 0.5 * (fa + fb) * (tb - ta));
        }
        Ok(Self { breakpoints, phases })
    }

    /// From `t` on, the constant frequency `frequency_hz` (a step at `t`),
    /// phase-continuous with this schedule. What lies before `t` is dropped:
    /// however often the frequency is changed, the schedule is one point
    /// (a served plant's operator changing it 20 000 times must not make each
    /// step slower).
    pub fn stepped_at(&self, t: f64, frequency_hz: f64) -> Result<Self> {
        if !(t.is_finite() && t >= 0.0 && frequency_hz.is_finite() && frequency_hz > 0.0) {
            return Err(Error::argument("frequency step", format!("{frequency_hz} Hz at {t} s"), "finite, > 0"));
        }
        Ok(Self { breakpoints: vec![(t, frequency_hz)], phases: vec![self.phase(t)] })
    }

    pub fn breakpoints(&self) -> &[(f64, f64)] {
        &self.breakpoints
    }

    pub fn is_constant(&self) -> bool {
        self.breakpoints.iter().all(|&(_, f)| f == self.breakpoints[0].1)
    }

    /// Index of the last breakpoint at or before `t` (None before the first).
    fn segment(&self, t: f64) -> Option<usize> {
        self.breakpoints.partition_point(|&(tk, _)| tk <= t).checked_sub(1)
    }

    /// `f(t)` \[Hz\].
    pub fn frequency_hz(&self, t: f64) -> f64 {
        match self.segment(t) {
            None => self.breakpoints[0].1,
            Some(k) if k + 1 == self.breakpoints.len() => self.breakpoints[k].1,
            Some(k) => {
                let ((ta, fa), (tb, fb)) = (self.breakpoints[k], self.breakpoints[k + 1]);
                fa + (fb - fa) * (t - ta) / (tb - ta)
            }
        }
    }

    /// `θ(t) = 2π ∫₀ᵗ f dt` \[rad\].
    pub fn phase(&self, t: f64) -> f64 {
        match self.segment(t) {
            // Before the first point the first frequency holds (phases[0] = 2π f₀ t₀ for a schedule
            // from `new`, where t₀ is 0 for every schedule the configurations write).
            None if self.breakpoints[0].0 == 0.0 => TAU * self.breakpoints[0].1 * t,
            None => self.phases[0] + TAU * self.breakpoints[0].1 * (t - self.breakpoints[0].0),
            Some(k) => {
                let (tk, fk) = self.breakpoints[k];
                let dt = t - tk;
                let slope = match self.breakpoints.get(k + 1) {
                    Some(&(tb, fb)) if tb > tk => (fb - fk) / (tb - tk),
                    _ => 0.0,
                };
                self.phases[k] + TAU * (fk * dt + 0.5 * slope * dt * dt)
            }
        }
    }
}

/// A small sinusoid added to the reference: `amplitude · cos(2π f t + phase)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    /// \[m\]
    pub amplitude: f64,
    /// \[Hz\]
    pub frequency_hz: f64,
    /// \[rad\]
    pub phase: f64,
}

/// The caster's oscillation: `offset + amplitude · w(θ(t) + phase_shift)` (+ a probe),
/// `w` the [`Waveform`] (`sin` for the sources' sinusoid).
#[derive(Debug, Clone, PartialEq)]
pub struct Oscillation {
    /// Stroke amplitude (half of peak to peak) \[m\].
    pub amplitude: f64,
    /// \[m\]
    pub offset: f64,
    pub frequency: FrequencySchedule,
    pub probe: Option<Probe>,
    pub waveform: Waveform,
    /// Added to the scheduled phase \[rad\] (0 but after a change of shape
    /// at a dead centre, which keeps the position and the velocity continuous).
    pub phase_shift: f64,
}

impl Oscillation {
    /// The waveform's phase `θ(t) + phase_shift` \[rad\].
    pub fn waveform_phase(&self, t: f64) -> f64 {
        self.frequency.phase(t) + self.phase_shift
    }

    /// This oscillation with the shape `waveform`, to be applied at the
    /// piston's top dead centre: the shift puts the new shape's own top at the
    /// same time, so position and velocity stay continuous there.
    pub fn reshaped_at_top(&self, waveform: Waveform) -> Self {
        let shift = self.phase_shift + waveform.top_phase() - self.waveform.top_phase();
        Self { waveform, phase_shift: shift, ..self.clone() }
    }
}

/// The position reference `r(t)` \[m\].
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    Oscillation(Oscillation),
    /// A value set by the caller between steps.
    Held(f64),
}

impl Reference {
    /// `offset + amplitude · sin(2π f t)` at a constant frequency.
    pub fn sinusoid(amplitude: f64, frequency_hz: f64, offset: f64) -> Result<Self> {
        Ok(Reference::Oscillation(Oscillation {
            amplitude,
            offset,
            frequency: FrequencySchedule::constant(frequency_hz)?,
            probe: None,
            waveform: Waveform::Sinusoidal,
            phase_shift: 0.0,
        }))
    }

    pub fn value(&self, t: f64) -> f64 {
        match self {
            Reference::Oscillation(o) => {
                let probe = o
                    .probe
                    .map_or(0.0, |p| p.amplitude * (TAU * p.frequency_hz * t + p.phase).cos());
                o.offset + o.amplitude * o.waveform.value(o.waveform_phase(t)) + probe
            }
            Reference::Held(r) => *r,
        }
    }

    /// Oscillation frequency at `t` \[Hz\] (None for a held reference).
    pub fn frequency_hz(&self, t: f64) -> Option<f64> {
        match self {
            Reference::Oscillation(o) => Some(o.frequency.frequency_hz(t)),
            Reference::Held(_) => None,
        }
    }

    /// The waveform's phase at `t` \[rad\] (None for a held reference).
    pub fn waveform_phase(&self, t: f64) -> Option<f64> {
        match self {
            Reference::Oscillation(o) => Some(o.waveform_phase(t)),
            Reference::Held(_) => None,
        }
    }

    /// The intended reference as a series in the waveform's phase:
    /// `r ≈ P_0 + Σ_{k=1}^{orders} Re(P_k e^{ikθ})` \[m\], `P_0` the offset
    /// (the probe is not part of it). None for a held reference.
    pub fn harmonics(&self, orders: usize) -> Option<Vec<Complex64>> {
        match self {
            Reference::Oscillation(o) => {
                let mut p: Vec<Complex64> = o.waveform.harmonics_up_to(orders).into_iter().map(|c| c * o.amplitude).collect();
                p[0] = Complex64::new(o.offset, 0.0);
                Some(p)
            }
            Reference::Held(_) => None,
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let ok = match self {
            Reference::Oscillation(o) => {
                o.amplitude.is_finite()
                    && o.amplitude >= 0.0
                    && o.phase_shift.is_finite()
                    && o.offset.is_finite()
                    && o.probe.is_none_or(|p| {
                        p.amplitude.is_finite() && p.frequency_hz.is_finite() && p.frequency_hz > 0.0 && p.phase.is_finite()
                    })
            }
            Reference::Held(r) => r.is_finite(),
        };
        if ok {
            Ok(())
        } else {
            Err(Error::argument("reference", format!("{self:?}"), "finite, amplitude >= 0, frequencies > 0"))
        }
    }
}

#[cfg(test)]
mod stepped_schedules {
    use super::*;

    #[test]
    fn a_stepped_schedule_is_one_point_and_continues_the_phase() {
        // 10⁵ changes, each at a later time: the schedule stays one point, and its phase is the
        // integral of the frequency over the whole history (the sum of the constant pieces).
        let mut schedule = FrequencySchedule::constant(4.6).unwrap();
        let mut expected = 0.0;
        let (mut t, mut f) = (0.0, 4.6);
        for k in 0..100_000 {
            let next = t + 1e-3;
            expected += TAU * f * (next - t);
            t = next;
            f = 4.0 + (k % 7) as f64 * 0.1;
            let before = schedule.phase(t);
            schedule = schedule.stepped_at(t, f).unwrap();
            assert_eq!(schedule.phase(t), before, "continuous at the step");
            assert_eq!(schedule.breakpoints().len(), 1);
        }
        assert!((schedule.phase(t) - expected).abs() < 1e-9 * expected, "{} vs {expected}", schedule.phase(t));
        assert!((schedule.phase(t + 0.5) - schedule.phase(t) - TAU * f * 0.5).abs() < 1e-9);
        assert!(schedule.stepped_at(t, f64::NAN).is_err());
    }
}
