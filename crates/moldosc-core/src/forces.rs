//! Force elements on the mechanics: forces on one mechanical unknown (the
//! piston, the mold or a beam node) besides the servo's and the beam's own,
//! such as the friction between mold and strand.
//!
//! A force element says where it acts ([`Site`]), whether it is linear
//! ([`ForceKind::Linear`]: a spring and damper `F = −k s − c ṡ`, folded into
//! the mechanics' stiffness and damping) or nonlinear
//! ([`ForceKind::Nonlinear`]: evaluated at every stage from the time and
//! the position and velocity of its site), and its value
//! ([`ForceElement::force`]). The plant holds a list of them
//! ([`crate::Plant::with_force`]); the full model adds them to its right-hand
//! side, the modal reduction folds the linear ones into the model it takes
//! the modes of and projects the nonlinear ones on the kept modes with the
//! static correction of the dropped ones (see `docs/extending-forces.md`).

use std::fmt::Debug;

/// The mechanical unknown a force acts on (and whose position and velocity it sees).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Site {
    /// The piston, `x_p` \[m\] (positive: extending).
    Piston,
    /// The mold, `x_m = y_R(l)` \[m\].
    Mold,
    /// Beam unknown `i` (see [`crate::beam::DiscreteBeam::dofs`]): a
    /// displacement \[m\] (force \[N\]) or an angle \[rad\] (moment \[N·m\]).
    Beam(usize),
}

/// How a force depends on the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ForceKind {
    /// `F = −stiffness · s − damping · ṡ` with `s` the site's value
    /// \[N/m, N·s/m\]; [`ForceElement::force`] must agree with it.
    Linear { stiffness: f64, damping: f64 },
    /// Any `F(t, s, ṡ)`, with bounds on `|∂F/∂s|` and `|∂F/∂ṡ|` over the
    /// operating range \[N/m, N·s/m\] (they bound an explicit integrator's
    /// step; 0 when negligible against the mechanics).
    Nonlinear { stiffness_bound: f64, damping_bound: f64 },
}

/// A force on one mechanical unknown. Implement this (one file) to add one.
pub trait ForceElement: Debug + Send + Sync {
    /// A short name for messages.
    fn name(&self) -> &str;
    /// Where it acts.
    fn site(&self) -> Site;
    /// Linear or not (constant over the element's life).
    fn kind(&self) -> ForceKind;
    /// The force \[N\] along the site's coordinate at `time` \[s\], with the
    /// site at `position` moving at `velocity` \[m, m/s\].
    fn force(&self, time: f64, position: f64, velocity: f64) -> f64;
}

/// A linear spring and damper to ground at a site: `F = −k s − c ṡ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringDamper {
    pub site: Site,
    /// `k` \[N/m\].
    pub stiffness: f64,
    /// `c` \[N·s/m\].
    pub damping: f64,
}

impl ForceElement for SpringDamper {
    fn name(&self) -> &str {
        "spring-damper"
    }
    fn site(&self) -> Site {
        self.site
    }
    fn kind(&self) -> ForceKind {
        ForceKind::Linear {
            stiffness: self.stiffness,
            damping: self.damping,
        }
    }
    fn force(&self, _time: f64, position: f64, velocity: f64) -> f64 {
        -self.stiffness * position - self.damping * velocity
    }
}
