//! Step-size controllers, kept apart from the integrators (as in diffrax:
//! a solver and a step-size controller).
//!
//! An integrator says what bounds its step ([`StepLimits`]: a stability
//! limit on the imaginary axis against the system's fastest rate, and/or the
//! longest step its accuracy was established at); a controller turns that
//! into the steps taken. [`FixedStep`] divides each control period into
//! equal substeps. An adaptive controller would also implement
//! [`StepController::decide`], judging each step by an error estimate.

use crate::error::{Error, Result};

/// What bounds the step of one integrator on one system.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepLimits {
    /// `(|λh| limit, rate bound)`: the integrator is stable for `|λ| h`
    /// below the limit on the imaginary axis, and the system's eigenvalues
    /// satisfy `|λ| ≤` rate bound \[1/s\]. `None` for a method that is stable
    /// for every step (an exponential integrator).
    pub stability: Option<(f64, f64)>,
    /// Longest step at which the method's accuracy is known to suffice \[s\].
    pub accuracy: Option<f64>,
}

/// What a controller decides after a step (for adaptive controllers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepDecision {
    /// Keep the step; try `next` \[s\] for the following one.
    Accept { next: f64 },
    /// Redo the step with `retry` \[s\].
    Reject { retry: f64 },
}

/// Chooses the integration steps.
pub trait StepController {
    /// The user-facing name.
    fn name(&self) -> &'static str;

    /// Equal substeps into which one control period `period` \[s\] is divided
    /// (the regular grid; a fixed-step controller uses nothing else, an
    /// adaptive one takes it as its first guess).
    fn substeps(&self, period: f64, limits: &StepLimits) -> usize;

    /// Whether [`Self::decide`] is to be asked after every step.
    fn is_adaptive(&self) -> bool {
        false
    }

    /// After a step of `h` \[s\] with the local error estimate `error`
    /// (relative to the tolerance: ≤ 1 is acceptable; `None` when the
    /// integrator gives none): accept or retry. A fixed step accepts.
    fn decide(&mut self, h: f64, error: Option<f64>) -> StepDecision {
        let _ = error;
        StepDecision::Accept { next: h }
    }

    /// A copy behind a new box (simulations are cloned).
    fn clone_boxed(&self) -> Box<dyn StepController + Send + Sync>;
}

/// Equal substeps per period, no longer than the safety factor times the
/// stability limit, the accuracy limit and an optional user maximum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedStep {
    /// Fraction of the stability limit used (0.9).
    pub safety: f64,
    /// Upper bound on the substep \[s\].
    pub max_step: Option<f64>,
}

impl FixedStep {
    /// Fraction of the stability limit a fixed step uses.
    pub const SAFETY: f64 = 0.9;

    /// Fails unless `max_step`, if given, is finite and positive.
    pub fn new(max_step: Option<f64>) -> Result<Self> {
        if let Some(max_step) = max_step {
            if !(max_step.is_finite() && max_step > 0.0) {
                return Err(Error::argument("max step", format!("{max_step} s"), "finite and > 0"));
            }
        }
        Ok(Self {
            safety: Self::SAFETY,
            max_step,
        })
    }

    /// The longest substep allowed by `limits` \[s\] (infinite when nothing bounds it).
    pub fn longest(&self, limits: &StepLimits) -> f64 {
        let mut h = f64::INFINITY;
        if let Some((limit, rate)) = limits.stability {
            h = self.safety * limit / rate;
        }
        if let Some(accuracy) = limits.accuracy {
            h = h.min(accuracy);
        }
        if let Some(max_step) = self.max_step {
            h = h.min(max_step);
        }
        h
    }
}

impl StepController for FixedStep {
    fn name(&self) -> &'static str {
        "fixed"
    }

    fn substeps(&self, period: f64, limits: &StepLimits) -> usize {
        (period / self.longest(limits)).ceil().max(1.0) as usize
    }

    fn clone_boxed(&self) -> Box<dyn StepController + Send + Sync> {
        Box::new(*self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_steps_divide_the_period_by_the_tightest_bound() {
        let rk4 = StepLimits {
            stability: Some((2.0 * std::f64::consts::SQRT_2, 1e6)),
            accuracy: None,
        };
        let free = FixedStep::new(None).unwrap();
        // 0.9 · 2√2 / 10⁶ = 2.5456 µs: 500 µs take 197 substeps.
        assert_eq!(free.longest(&rk4), 0.9 * (2.0 * std::f64::consts::SQRT_2) / 1e6);
        assert_eq!(free.substeps(5e-4, &rk4), 197);
        // A user maximum below the stability step wins (501: 5e-4 / 1e-6 rounds just above 500).
        assert_eq!(FixedStep::new(Some(1e-6)).unwrap().substeps(5e-4, &rk4), (5e-4f64 / 1e-6).ceil() as usize);
        // An exponential integrator: only its accuracy step and the maximum bound it.
        let etd = StepLimits {
            stability: None,
            accuracy: Some(5e-4),
        };
        assert_eq!(free.substeps(5e-4, &etd), 1);
        assert_eq!(free.substeps(2e-3, &etd), 4);
        assert_eq!(FixedStep::new(Some(1e-4)).unwrap().substeps(5e-4, &etd), 5);
        assert_eq!(FixedStep::new(Some(1.0)).unwrap().substeps(5e-4, &etd), 1);
        // Nothing bounds it: one step per period; and the fixed step accepts every step.
        let mut unbounded = FixedStep::new(None).unwrap();
        assert_eq!(unbounded.substeps(0.1, &StepLimits::default()), 1);
        assert!(!unbounded.is_adaptive());
        assert_eq!(unbounded.decide(1e-3, Some(7.0)), StepDecision::Accept { next: 1e-3 });
        for bad in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            assert!(FixedStep::new(Some(bad)).unwrap_err().to_string().contains("max step"));
        }
    }
}
