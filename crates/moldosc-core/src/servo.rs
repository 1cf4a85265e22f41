//! The nonlinear hydraulic servo of SPEC §3: a critically underlapped four-way
//! valve with turbulent orifices, two compressible chambers, the piston and an
//! optional second-order spool.
//!
//! Sign convention of this project: positive spool displacement connects the
//! supply to chamber A and B to the tank, and extends the piston (`x_p`
//! increases). This module only evaluates the right-hand sides and the static
//! equilibrium; coupling to the beam and integration live elsewhere.

use crate::error::{Error, Result};
pub use crate::params::ServoParams;

/// `sign(Δ)·√|Δ|`, replaced inside `|Δ| < band` by the odd cubic that matches
/// its value and slope at `±band`, so the flow is C¹ with a finite Jacobian.
pub fn signed_sqrt(delta: f64, band: f64) -> f64 {
    if delta.abs() >= band {
        delta.signum() * delta.abs().sqrt()
    } else {
        let z = delta / band;
        band.sqrt() * z * (1.25 - 0.25 * z * z)
    }
}

/// Flows through the valve: `(q_A into A, q_B out of B)` \[m³/s\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValveFlows {
    pub into_a: f64,
    pub out_of_b: f64,
}

/// Static operating point of the servo holding a force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoEquilibrium {
    /// Spool position at which both chambers are at rest \[m\].
    pub spool: f64,
    pub pressure_a: f64,
    pub pressure_b: f64,
}

/// The servo's physics, evaluated pointwise.
#[derive(Debug, Clone)]
pub struct Servo {
    p: ServoParams,
}

impl Servo {
    pub fn new(params: ServoParams) -> Result<Self> {
        params.validate()?;
        Ok(Self { p: params })
    }

    pub fn params(&self) -> &ServoParams {
        &self.p
    }

    /// Valve flows at spool position `x_s` and chamber pressures.
    pub fn flows(&self, spool: f64, pressure_a: f64, pressure_b: f64) -> ValveFlows {
        let p = &self.p;
        let open_supply = (p.underlap + spool).max(0.0);
        let open_tank = (p.underlap - spool).max(0.0);
        let root = |dp: f64| signed_sqrt(dp, p.laminar_band);
        ValveFlows {
            into_a: p.orifice_coefficient
                * (open_supply * root(p.supply_pressure - pressure_a)
                    - open_tank * root(pressure_a - p.tank_pressure)),
            out_of_b: p.orifice_coefficient
                * (open_supply * root(pressure_b - p.tank_pressure)
                    - open_tank * root(p.supply_pressure - pressure_b)),
        }
    }

    /// Oil volumes of chambers A and B at piston position `x_p` \[m³\].
    pub fn chamber_volumes(&self, piston: f64) -> (f64, f64) {
        let p = &self.p;
        (
            p.dead_volume_a + p.piston_area * (p.half_stroke + piston),
            p.dead_volume_b + p.piston_area * (p.half_stroke - piston),
        )
    }

    /// `(Ṗ_A, Ṗ_B)` from the flows and the piston velocity \[Pa/s\].
    ///
    /// A pressure at a bound of `[P_t, P_s]` does not move further out: the
    /// oil cavitates below the tank pressure and the relief opens above the
    /// supply pressure.
    pub fn pressure_rates(
        &self,
        piston: f64,
        piston_velocity: f64,
        pressures: (f64, f64),
        flows: ValveFlows,
    ) -> (f64, f64) {
        let p = &self.p;
        let (va, vb) = self.chamber_volumes(piston);
        let rate_a = p.bulk_modulus / va * (flows.into_a - p.piston_area * piston_velocity);
        let rate_b = p.bulk_modulus / vb * (-flows.out_of_b + p.piston_area * piston_velocity);
        (self.limit(pressures.0, rate_a), self.limit(pressures.1, rate_b))
    }

    fn limit(&self, pressure: f64, rate: f64) -> f64 {
        if (pressure <= self.p.tank_pressure && rate < 0.0) || (pressure >= self.p.supply_pressure && rate > 0.0) {
            0.0
        } else {
            rate
        }
    }

    /// Clamps a pressure into `[P_t, P_s]` (after a step).
    pub fn clamp_pressure(&self, pressure: f64) -> f64 {
        pressure.clamp(self.p.tank_pressure, self.p.supply_pressure)
    }

    /// Net hydraulic force on the piston, `a (P_A − P_B)` \[N\].
    pub fn hydraulic_force(&self, pressure_a: f64, pressure_b: f64) -> f64 {
        self.p.piston_area * (pressure_a - pressure_b)
    }

    /// Spool acceleration for command `u` \[m\]; at a travel limit the spool
    /// cannot accelerate further out (it sits on the stop).
    pub fn spool_acceleration(&self, spool: f64, spool_velocity: f64, command: f64) -> f64 {
        let p = &self.p;
        let w = p.spool_frequency;
        let acc = w * w * (command - spool) - 2.0 * p.spool_damping * w * spool_velocity;
        if (spool >= p.spool_limit && acc > 0.0) || (spool <= -p.spool_limit && acc < 0.0) {
            0.0
        } else {
            acc
        }
    }

    /// The operating point that holds `force` \[N\] (`a (P_A − P_B) = force`)
    /// at rest. With the piston still both flows vanish, so
    /// `P_A = (r² P_s + P_t)/(1 + r²)`, `P_B = (P_s + r² P_t)/(1 + r²)` with
    /// `r = (d + x_s)/(d − x_s)`, which gives `x_s` in closed form.
    pub fn equilibrium(&self, force: f64) -> Result<ServoEquilibrium> {
        let p = &self.p;
        let span = p.supply_pressure - p.tank_pressure;
        let delta = force / (p.piston_area * span);
        // Written so that a NaN force fails too.
        if !(delta.abs() < 1.0) {
            return Err(Error::argument(
                "held force",
                format!("{force} N"),
                "below a (P_s − P_t) in magnitude (the servo cannot hold more)",
            ));
        }
        let r = ((1.0 + delta) / (1.0 - delta)).sqrt();
        let r2 = r * r;
        Ok(ServoEquilibrium {
            spool: p.underlap * (r - 1.0) / (r + 1.0),
            pressure_a: (r2 * p.supply_pressure + p.tank_pressure) / (1.0 + r2),
            pressure_b: (p.supply_pressure + r2 * p.tank_pressure) / (1.0 + r2),
        })
    }
}
