//! Mold–strand friction: a force element at the mold (see [`crate::forces`]).
//!
//! **Sign convention.** Positions are the model's, up positive. The strand
//! moves down at the casting speed `v_c > 0`, so its velocity is `−v_c` and
//! the mold moves relative to it at `v_rel = ẋ_m − (−v_c) = ẋ_m + v_c`:
//! `v_rel < 0` is the negative strip (the mold moves down faster than the
//! strand). Friction opposes the relative motion, `F = −f(v_rel)` on the
//! mold: it pulls the mold down while it rises or moves down slower than the
//! strand, and pushes it up during the negative strip.
//!
//! **Model.** Two parts:
//! * lubricated (a liquid flux film sheared between mold and shell, Newtonian):
//!   `f_l = c v_rel` with `c = η A / d` (flux viscosity `η`, contact area `A`,
//!   film thickness `d`);
//! * solid (Coulomb, regularised so the step has a derivative):
//!   `f_s = F_s s(t) tanh(v_rel / v_ε)`, where `s(t)` scales the solid part over
//!   time ([`FrictionEvent`]: a step, a ramp, a sticking episode).
//!
//! [`Combination::Sum`] adds them (the liquid and the solid regions of the
//! mold wall side by side); [`Combination::Lesser`] takes the lesser of the
//! two as the film shears where it is weakest (liquid and solid layers in
//! series), smoothly: `f = F_s s tanh(c v_rel / (F_s s))`, which is `c v_rel`
//! at small speeds and saturates at `F_s s`.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::forces::{ForceElement, ForceKind, Site};
use crate::params::ParamField;

/// The friction law's numbers (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionParams {
    /// Casting speed `v_c` \[m/s\]: the strand moves down at it (0: no strand, an empty-mold calibration).
    pub casting_speed: f64,
    /// Flux viscosity `η` \[Pa·s\].
    pub flux_viscosity: f64,
    /// Liquid film thickness `d` \[m\].
    pub film_thickness: f64,
    /// Lubricated contact area `A` \[m²\].
    pub contact_area: f64,
    /// Solid (Coulomb) friction force `F_s` \[N\] before any event.
    pub solid_force: f64,
    /// Regularisation speed `v_ε` of the Coulomb part \[m/s\]: `tanh(v_rel/v_ε)` replaces `sign(v_rel)`.
    pub regularization_speed: f64,
}

impl FrictionParams {
    /// The table of the fields, in declaration order (the FMU's parameters).
    pub const FIELDS: [ParamField; 6] = [
        ParamField { name: "casting_speed", unit: "m/s", description: "casting speed v_c (strand moves down)" },
        ParamField { name: "flux_viscosity", unit: "Pa.s", description: "flux viscosity eta" },
        ParamField { name: "film_thickness", unit: "m", description: "liquid flux film thickness d" },
        ParamField { name: "contact_area", unit: "m2", description: "lubricated contact area A" },
        ParamField { name: "solid_force", unit: "N", description: "solid (Coulomb) friction force F_s" },
        ParamField { name: "regularization_speed", unit: "m/s", description: "Coulomb regularisation speed v_eps" },
    ];

    /// Field `i` of [`Self::FIELDS`].
    pub fn field_mut(&mut self, i: usize) -> Option<&mut f64> {
        Some(match i {
            0 => &mut self.casting_speed,
            1 => &mut self.flux_viscosity,
            2 => &mut self.film_thickness,
            3 => &mut self.contact_area,
            4 => &mut self.solid_force,
            5 => &mut self.regularization_speed,
            _ => return None,
        })
    }

    /// Value of field `i` of [`Self::FIELDS`].
    pub fn field(&self, i: usize) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(i).map(|v| *v)
    }

    /// The lubricated part's coefficient `c = η A / d` \[N·s/m\].
    pub fn viscous_coefficient(&self) -> f64 {
        self.flux_viscosity * self.contact_area / self.film_thickness
    }
}

/// How the lubricated and the solid parts combine (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Combination {
    /// `f = c v_rel + F_s s tanh(v_rel/v_ε)`.
    #[default]
    Sum,
    /// `f = F_s s tanh(c v_rel / (F_s s))`.
    Lesser,
}

/// A change of the solid part over time; `change` is relative to `F_s`
/// (+0.3: 30 % more). The scale `s(t)` is 1 plus every event's share.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum FrictionEvent {
    /// From `time_s` on.
    Step { time_s: f64, change: f64 },
    /// Linearly from `start_s` to `end_s`, held after.
    Ramp { start_s: f64, end_s: f64, change: f64 },
    /// From `start_s` to `end_s` only (the shell sticking to the mold wall, then tearing free).
    Sticking { start_s: f64, end_s: f64, change: f64 },
}

impl FrictionEvent {
    /// This event's share of the scale at `t` \[s\].
    fn share(&self, t: f64) -> f64 {
        match *self {
            FrictionEvent::Step { time_s, change } => if t >= time_s { change } else { 0.0 },
            FrictionEvent::Ramp { start_s, end_s, change } => change * ((t - start_s) / (end_s - start_s)).clamp(0.0, 1.0),
            FrictionEvent::Sticking { start_s, end_s, change } => {
                if t >= start_s && t < end_s { change } else { 0.0 }
            }
        }
    }

    /// When the event begins \[s\], with the name of that field.
    pub fn start(&self) -> (&'static str, f64) {
        match *self {
            FrictionEvent::Step { time_s, .. } => ("time_s", time_s),
            FrictionEvent::Ramp { start_s, .. } | FrictionEvent::Sticking { start_s, .. } => ("start_s", start_s),
        }
    }

    /// Times where the scale can change slope or jump.
    fn breakpoints(&self) -> [f64; 2] {
        match *self {
            FrictionEvent::Step { time_s, .. } => [time_s, time_s],
            FrictionEvent::Ramp { start_s, end_s, .. } | FrictionEvent::Sticking { start_s, end_s, .. } => [start_s, end_s],
        }
    }
}

/// The friction element: law, combination and events.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoldFriction {
    pub params: FrictionParams,
    #[serde(default)]
    pub combination: Combination,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<FrictionEvent>,
}

/// Events a friction model may hold (each is checked at every evaluation).
pub const MAX_FRICTION_EVENTS: usize = 100;

impl MoldFriction {
    /// Checks the numbers, naming the key under `prefix` (e.g. `plant.friction`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = &self.params;
        // A number too long to read in full (1e308 has 309 digits) is written with its exponent.
        let shown = |value: f64| {
            let plain = format!("{value}");
            if plain.len() > 16 { format!("{value:e}") } else { plain }
        };
        let refuse = |field: &str, value: f64, allowed: &str| Error::Spec {
            key: format!("{prefix}.{field}"),
            message: format!("{}: must be {allowed}", shown(value)),
        };
        for (i, field) in FrictionParams::FIELDS.iter().enumerate() {
            let value = p.field(i).expect("a field");
            let positive = matches!(field.name, "film_thickness" | "regularization_speed");
            let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
            if !ok {
                let allowed = if positive { "a finite number > 0" } else { "a finite number >= 0" };
                return Err(refuse(&format!("params.{}", field.name), value, &format!("{allowed} of {}", field.unit)));
            }
        }
        if !p.viscous_coefficient().is_finite() {
            return Err(refuse("params.film_thickness", p.film_thickness,
                "thick enough that eta A / d is a finite number of N.s/m"));
        }
        if self.events.len() > MAX_FRICTION_EVENTS {
            return Err(Error::Spec {
                key: format!("{prefix}.events"),
                message: format!("{} events: at most {MAX_FRICTION_EVENTS}", self.events.len()),
            });
        }
        for (i, e) in self.events.iter().enumerate() {
            let key = |field: &str| format!("events[{i}].{field}");
            let (times, change) = match *e {
                FrictionEvent::Step { time_s, change } => (vec![("time_s", time_s)], change),
                FrictionEvent::Ramp { start_s, end_s, change } | FrictionEvent::Sticking { start_s, end_s, change } => {
                    if !(end_s > start_s) {
                        return Err(refuse(&key("end_s"), end_s, &format!("after start_s = {} s", shown(start_s))));
                    }
                    (vec![("start_s", start_s), ("end_s", end_s)], change)
                }
            };
            for (field, t) in times {
                if !(t.is_finite() && t >= 0.0) {
                    return Err(refuse(&key(field), t, "a finite time of s >= 0"));
                }
            }
            if !(change.is_finite() && change >= -1.0) {
                return Err(refuse(&key("change"), change, "a finite relative change >= -1 (-1 removes the solid part)"));
            }
        }
        // The scale is piecewise linear between breakpoints: its least value is at one of them (or just
        // after a step), so checking there (and at t = 0) bounds it everywhere.
        let least = self.scale_extremes().0;
        if least < 0.0 {
            return Err(Error::Spec {
                key: format!("{prefix}.events"),
                message: format!("together the events scale the solid friction to {least:.3} of solid_force at \
                                  some time: it must stay >= 0 (friction never drives the mold)"),
            });
        }
        Ok(())
    }

    /// The solid part's scale `s(t)`.
    pub fn scale(&self, t: f64) -> f64 {
        1.0 + self.events.iter().map(|e| e.share(t)).sum::<f64>()
    }

    /// The least and the largest `s(t)` over all `t ≥ 0`.
    pub fn scale_extremes(&self) -> (f64, f64) {
        let mut times = vec![0.0];
        for e in &self.events {
            for b in e.breakpoints() {
                times.push(b);
                // Just before a jump (a step's or a sticking episode's end) the scale differs from at it.
                times.push((b - 1e-9 * b.abs().max(1.0)).max(0.0));
            }
        }
        times.iter().map(|&t| self.scale(t)).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| (lo.min(s), hi.max(s)))
    }

    /// The speed of the mold against the strand, `v_rel = ẋ_m + v_c` \[m/s\].
    pub fn relative_velocity(&self, mold_velocity: f64) -> f64 {
        mold_velocity + self.params.casting_speed
    }

    /// `f(v_rel)` at `t` (the force on the mold is `−f`) \[N\].
    pub fn magnitude(&self, t: f64, relative_velocity: f64) -> f64 {
        let p = &self.params;
        let solid = p.solid_force * self.scale(t);
        let c = p.viscous_coefficient();
        match self.combination {
            Combination::Sum => c * relative_velocity + solid * (relative_velocity / p.regularization_speed).tanh(),
            Combination::Lesser if solid > 0.0 => solid * (c * relative_velocity / solid).tanh(),
            Combination::Lesser => 0.0,
        }
    }
}

impl ForceElement for MoldFriction {
    fn name(&self) -> &str {
        "mold friction"
    }
    fn site(&self) -> Site {
        Site::Mold
    }
    fn kind(&self) -> ForceKind {
        let p = &self.params;
        let c = p.viscous_coefficient();
        let damping_bound = match self.combination {
            Combination::Sum => c + p.solid_force * self.scale_extremes().1 / p.regularization_speed,
            Combination::Lesser => c,
        };
        ForceKind::Nonlinear { stiffness_bound: 0.0, damping_bound }
    }
    fn force(&self, time: f64, _position: f64, velocity: f64) -> f64 {
        -self.magnitude(time, self.relative_velocity(velocity))
    }
    fn stiffness(&self, _time: f64, _position: f64, _velocity: f64) -> f64 {
        0.0
    }
}

/// A force at the mold set from outside between steps (the FMU's input
/// `F_ext`) \[N\]: held until set again. Clones of the plant share it.
#[derive(Debug, Default)]
pub struct ExternalForce {
    bits: AtomicU64,
}

impl ExternalForce {
    pub fn set(&self, force: f64) {
        self.bits.store(force.to_bits(), Ordering::Relaxed);
    }
    pub fn get(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::Relaxed))
    }
}

impl ForceElement for ExternalForce {
    fn name(&self) -> &str {
        "external force"
    }
    fn site(&self) -> Site {
        Site::Mold
    }
    fn kind(&self) -> ForceKind {
        ForceKind::Nonlinear { stiffness_bound: 0.0, damping_bound: 0.0 }
    }
    fn force(&self, _time: f64, _position: f64, _velocity: f64) -> f64 {
        self.get()
    }
    fn stiffness(&self, _time: f64, _position: f64, _velocity: f64) -> f64 {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(combination: Combination) -> MoldFriction {
        MoldFriction {
            params: FrictionParams {
                casting_speed: 0.02,
                flux_viscosity: 0.2,
                film_thickness: 1e-4,
                contact_area: 0.5,
                solid_force: 3000.0,
                regularization_speed: 1e-3,
            },
            combination,
            events: vec![],
        }
    }

    #[test]
    fn friction_opposes_the_motion_relative_to_the_strand() {
        let f = model(Combination::Sum);
        // At rest the strand moving down drags the mold down.
        assert!(f.force(0.0, 0.0, 0.0) < 0.0);
        // Moving down exactly with the strand: no friction.
        assert_eq!(f.force(0.0, 0.0, -0.02), 0.0);
        // Negative strip (down faster than the strand): pushes up, c v + F_s tanh.
        let v_rel = -0.05 + 0.02;
        let expected = 1000.0 * 0.03 + 3000.0 * (0.03f64 / 1e-3).tanh();
        assert!((f.force(0.0, 0.0, -0.05) - expected).abs() < 1e-9);
        assert!(v_rel < 0.0);
    }

    #[test]
    fn the_lesser_combination_is_viscous_when_slow_and_saturates_at_the_solid_force() {
        let f = model(Combination::Lesser);
        let slow = f.magnitude(0.0, 1e-4);
        assert!((slow - 1000.0 * 1e-4).abs() < 1e-6 * slow.abs().max(1.0) + 1e-9);
        assert!((f.magnitude(0.0, 100.0) - 3000.0).abs() < 1e-9);
    }

    #[test]
    fn events_scale_the_solid_part() {
        let mut f = model(Combination::Sum);
        f.events = vec![
            FrictionEvent::Step { time_s: 20.0, change: 0.3 },
            FrictionEvent::Ramp { start_s: 30.0, end_s: 40.0, change: -0.2 },
            FrictionEvent::Sticking { start_s: 50.0, end_s: 51.0, change: 2.0 },
        ];
        for (t, s) in [(0.0, 1.0), (19.999, 1.0), (20.0, 1.3), (35.0, 1.2), (45.0, 1.1), (50.5, 3.1), (51.0, 1.1)] {
            assert!((f.scale(t) - s).abs() < 1e-12, "t {t}: {} against {s}", f.scale(t));
        }
        assert_eq!(f.scale_extremes(), (1.0, 3.1));
        f.validate("plant.friction").unwrap();
        f.events.push(FrictionEvent::Sticking { start_s: 60.0, end_s: 61.0, change: -1.2 });
        let e = f.validate("plant.friction").unwrap_err().to_string();
        assert!(e.contains("plant.friction.events[3].change"), "{e}");
        f.events[3] = FrictionEvent::Step { time_s: 60.0, change: -0.5 };
        f.events.push(FrictionEvent::Step { time_s: 70.0, change: -0.7 });
        let e = f.validate("plant.friction").unwrap_err().to_string();
        assert!(e.contains("-0.100"), "{e}");
    }

    #[test]
    fn bad_numbers_are_refused_by_name() {
        let mut f = model(Combination::Sum);
        f.params.film_thickness = 0.0;
        let e = f.validate("plant.friction").unwrap_err().to_string();
        assert!(e.contains("plant.friction.params.film_thickness") && e.contains("> 0"), "{e}");
        let mut f = model(Combination::Sum);
        f.params.solid_force = f64::NAN;
        assert!(f.validate("plant.friction").unwrap_err().to_string().contains("solid_force"));
        let mut f = model(Combination::Sum);
        f.events = vec![FrictionEvent::Ramp { start_s: 5.0, end_s: 5.0, change: 0.1 }];
        assert!(f.validate("plant.friction").unwrap_err().to_string().contains("events[0].end_s"));
    }
}
