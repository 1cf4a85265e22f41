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

    /// The force `F` at a site that sits behind a spring of flexibility
    /// `compliance` \[m/N\] (the modal reduction's dropped modes, which
    /// follow `F` quasi-statically): the solution of
    /// `F = force(t, free_position + compliance · F, velocity)`, with
    /// `free_position` where the site would be without this force \[m\].
    ///
    /// By default, Newton's method on that equation with the slope
    /// [`Self::stiffness`]: exact for any element, one extra evaluation for
    /// one that does not depend on position. An element with a closed form
    /// (a piecewise linear contact) overrides it.
    fn force_behind(&self, time: f64, free_position: f64, velocity: f64, compliance: f64) -> f64 {
        let mut value = self.force(time, free_position, velocity);
        if compliance == 0.0 {
            return value;
        }
        for _ in 0..NEWTON_ITERATIONS {
            let position = free_position + compliance * value;
            let at = self.force(time, position, velocity);
            let residual = value - at;
            if residual.abs() <= 1e-12 * value.abs().max(at.abs()) || residual == 0.0 {
                return at;
            }
            let derivative = 1.0 + compliance * self.stiffness(time, position, velocity);
            value = if derivative.is_finite() && derivative.abs() > 1e-12 { value - residual / derivative } else { at };
        }
        value
    }

    /// `−∂F/∂s` at `position` and `velocity` \[N/m\]: how stiff the element
    /// is there (by default a central difference).
    fn stiffness(&self, time: f64, position: f64, velocity: f64) -> f64 {
        let ds = 1e-7 * position.abs().max(1e-6);
        (self.force(time, position - ds, velocity) - self.force(time, position + ds, velocity)) / (2.0 * ds)
    }
}

/// Newton iterations of [`ForceElement::force_behind`]'s default (a smooth
/// force converges in a few; the bound only stops a pathological one).
const NEWTON_ITERATIONS: usize = 20;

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

/// The cylinder's mechanical end stops: a stiff, damped contact that the
/// piston meets at `±position` \[m\] (inside the half stroke, where the
/// chamber model ends), so that a command that drives it there leaves it
/// resting on a stop instead of ending the simulation. In contact, `F =
/// −k δ − c ẋ` with `δ` the depth beyond the stop \[N/m, N·s/m\]; a contact
/// pushes and never pulls (the force is clipped at 0 as the piston leaves).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndStops {
    pub position: f64,
    pub stiffness: f64,
    pub damping: f64,
}

impl EndStops {
    /// How deep the piston is in a stop \[m\] (0 off them; negative at the retracted one).
    pub fn depth(&self, position: f64) -> f64 {
        if position > self.position {
            position - self.position
        } else if position < -self.position {
            position + self.position
        } else {
            0.0
        }
    }
}

impl ForceElement for EndStops {
    fn name(&self) -> &str {
        "end stops"
    }
    fn site(&self) -> Site {
        Site::Piston
    }
    fn kind(&self) -> ForceKind {
        ForceKind::Nonlinear {
            stiffness_bound: self.stiffness,
            damping_bound: self.damping,
        }
    }
    fn force(&self, _time: f64, position: f64, velocity: f64) -> f64 {
        self.push(self.depth(position), velocity)
    }

    /// `k` in contact while it pushes, 0 off the stops or letting go.
    fn stiffness(&self, _time: f64, position: f64, velocity: f64) -> f64 {
        if self.push(self.depth(position), velocity) == 0.0 {
            0.0
        } else {
            self.stiffness
        }
    }

    /// In contact the force is linear in the depth, so behind a compliance
    /// `r` the depth is `δ = (δ_free − r c v) / (1 + r k)` in closed form
    /// (the contact's own compliance shares the load with `r`).
    fn force_behind(&self, _time: f64, free_position: f64, velocity: f64, compliance: f64) -> f64 {
        let free_depth = self.depth(free_position);
        if free_depth == 0.0 {
            return 0.0;
        }
        let depth = (free_depth - compliance * self.damping * velocity) / (1.0 + compliance * self.stiffness);
        if depth * free_depth <= 0.0 {
            // Moving in so fast that the damper alone would push the site back past the stop: the force is
            // discontinuous at the surface (0 off it, −c v on it), and the one consistent value holds the
            // site on the surface.
            return -free_depth / compliance;
        }
        self.push(depth, velocity)
    }
}

impl EndStops {
    /// The contact force at `depth` moving at `velocity`: spring and damper, clipped so it never pulls.
    fn push(&self, depth: f64, velocity: f64) -> f64 {
        if depth == 0.0 {
            return 0.0;
        }
        let push = -self.stiffness * depth - self.damping * velocity;
        if depth > 0.0 {
            push.min(0.0)
        } else {
            push.max(0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_end_stop_pushes_back_in_contact_and_never_pulls() {
        let stops = EndStops { position: 0.01, stiffness: 1e8, damping: 1e5 };
        assert_eq!(stops.force(0.0, 0.0099, 5.0), 0.0);
        assert_eq!(stops.force(0.0, -0.0099, -5.0), 0.0);
        // 0.1 mm deep, at rest: the spring alone; moving in: the damper adds.
        assert!((stops.force(0.0, 0.0101, 0.0) + 1e4).abs() < 1e-6);
        assert!((stops.force(0.0, 0.0101, 0.1) + 2e4).abs() < 1e-6);
        assert!((stops.force(0.0, -0.0101, 0.0) - 1e4).abs() < 1e-6);
        // Leaving fast, the damper would pull: the contact lets go instead.
        assert_eq!(stops.force(0.0, 0.0101, -1.0), 0.0);
        assert_eq!(stops.force(0.0, -0.0101, 1.0), 0.0);
    }
}
