//! Typed physical parameters, one struct per subsystem, SI units throughout.
//!
//! The values themselves live in the presets (TOML) of the Python package; the
//! structs here only carry and validate them, so there is no second copy of a
//! default anywhere.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One row of a table of quantities (a parameter, a recorded channel): its
/// name, SI unit (ASCII, FMI style) and meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamField {
    pub name: &'static str,
    pub unit: &'static str,
    pub description: &'static str,
}

const fn field(name: &'static str, unit: &'static str, description: &'static str) -> ParamField {
    ParamField { name, unit, description }
}

/// Checks that every `(field, value)` satisfies `ok`, naming the first that does not.
fn check_fields(fields: &[(&'static str, f64)], ok: fn(f64) -> bool, allowed: &'static str) -> Result<()> {
    match fields.iter().find(|(_, v)| !ok(*v)) {
        Some(&(field, value)) => Err(Error::Parameter { field, value, allowed }),
        None => Ok(()),
    }
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

fn non_negative(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

/// Parameters of the pivoted primary beam and the mold it carries (SPEC §2).
///
/// The beam is two identical Timoshenko beams of length `half_length` joined at
/// the pivot; the piston drives the left end, the mold sits on the right end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamParams {
    /// Young's modulus `E` \[Pa\].
    pub youngs_modulus: f64,
    /// Shear modulus `G` \[Pa\].
    pub shear_modulus: f64,
    /// Density `ρ` \[kg/m³\].
    pub density: f64,
    /// Effective cross-section area `a_b` \[m²\].
    pub area: f64,
    /// Second moment of area `I` before scaling by `inertia_factor` \[m⁴\].
    pub second_moment: f64,
    /// Dimensionless factor `k` on `I` (both in `EI` and in `ρI`), the knob the
    /// sources tune to move the resonance of another caster \[-\].
    pub inertia_factor: f64,
    /// Timoshenko shear coefficient `k'` \[-\].
    pub shear_coefficient: f64,
    /// Half length `l` of the beam (pivot to either end) \[m\].
    pub half_length: f64,
    /// Mold (table) mass `M` on the right end \[kg\].
    pub mold_mass: f64,
    /// Distributed transverse damping `γ_y` \[kg/(m·s)\].
    pub damping_transverse: f64,
    /// Distributed rotational damping `γ_ψ` \[kg·m/s\].
    pub damping_rotational: f64,
    /// Viscous damping `γ_m` of the mold \[N·s/m\].
    pub mold_damping: f64,
    /// Gravitational acceleration `g` \[m/s²\].
    pub gravity: f64,
}

impl BeamParams {
    /// Checks every field against the range the model is defined for.
    pub fn validate(&self) -> Result<()> {
        check_fields(
            &[
                ("youngs_modulus", self.youngs_modulus),
                ("shear_modulus", self.shear_modulus),
                ("density", self.density),
                ("area", self.area),
                ("second_moment", self.second_moment),
                ("inertia_factor", self.inertia_factor),
                ("shear_coefficient", self.shear_coefficient),
                ("half_length", self.half_length),
                ("mold_mass", self.mold_mass),
            ],
            positive,
            "finite and > 0",
        )?;
        check_fields(
            &[
                ("damping_transverse", self.damping_transverse),
                ("damping_rotational", self.damping_rotational),
                ("mold_damping", self.mold_damping),
                ("gravity", self.gravity),
            ],
            non_negative,
            "finite and >= 0",
        )
    }

    /// Mass per unit length `m_b = ρ a_b` \[kg/m\].
    pub fn mass_per_length(&self) -> f64 {
        self.density * self.area
    }

    /// Effective second moment `k I` \[m⁴\].
    pub fn effective_second_moment(&self) -> f64 {
        self.inertia_factor * self.second_moment
    }

    /// Rotary inertia per unit length `ρI = m_b (kI) / a_b` \[kg·m\].
    pub fn rotary_inertia(&self) -> f64 {
        self.density * self.effective_second_moment()
    }

    /// Bending stiffness `E (kI)` \[N·m²\].
    pub fn bending_stiffness(&self) -> f64 {
        self.youngs_modulus * self.effective_second_moment()
    }

    /// Shear stiffness `k' G a_b` \[N\].
    pub fn shear_stiffness(&self) -> f64 {
        self.shear_coefficient * self.shear_modulus * self.area
    }
}

/// Parameters of the valve, cylinder and spool (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoParams {
    /// Underlap `d` of each metering edge \[m\].
    pub underlap: f64,
    /// Piston area `a`, equal on both sides \[m²\].
    pub piston_area: f64,
    /// Supply pressure `P_s` \[Pa\].
    pub supply_pressure: f64,
    /// Tank pressure `P_t` \[Pa\].
    pub tank_pressure: f64,
    /// Orifice coefficient `c` (discharge coefficient × area gradient × √(2/ρ)) \[m²/(s·√Pa)\].
    pub orifice_coefficient: f64,
    /// Bulk modulus `β` of the oil \[Pa\].
    pub bulk_modulus: f64,
    /// Dead volume `V_A` of chamber A at `x_p = −L` \[m³\].
    pub dead_volume_a: f64,
    /// Dead volume `V_B` of chamber B at `x_p = +L` \[m³\].
    pub dead_volume_b: f64,
    /// Half stroke `L`: the piston moves in `(−L, L)` \[m\].
    pub half_stroke: f64,
    /// Piston (and rod) mass `m` \[kg\].
    pub piston_mass: f64,
    /// Viscous friction `b` of the piston \[N·s/m\].
    pub piston_friction: f64,
    /// Spool natural frequency `ω_s` \[rad/s\].
    pub spool_frequency: f64,
    /// Spool damping ratio `ζ_s` \[-\].
    pub spool_damping: f64,
    /// Spool travel limit `x_s,max` \[m\].
    pub spool_limit: f64,
    /// Half width of the laminar band of the signed square root \[Pa\]: below
    /// it the orifice law is a smooth odd cubic with finite slope.
    pub laminar_band: f64,
}

impl ServoParams {
    /// Checks every field against the range the model is defined for.
    pub fn validate(&self) -> Result<()> {
        check_fields(
            &[
                ("underlap", self.underlap),
                ("piston_area", self.piston_area),
                ("supply_pressure", self.supply_pressure),
                ("orifice_coefficient", self.orifice_coefficient),
                ("bulk_modulus", self.bulk_modulus),
                ("dead_volume_a", self.dead_volume_a),
                ("dead_volume_b", self.dead_volume_b),
                ("half_stroke", self.half_stroke),
                ("piston_mass", self.piston_mass),
                ("spool_frequency", self.spool_frequency),
                ("spool_damping", self.spool_damping),
                ("spool_limit", self.spool_limit),
                ("laminar_band", self.laminar_band),
            ],
            positive,
            "finite and > 0",
        )?;
        check_fields(
            &[("tank_pressure", self.tank_pressure), ("piston_friction", self.piston_friction)],
            non_negative,
            "finite and >= 0",
        )?;
        if self.tank_pressure >= self.supply_pressure {
            return Err(Error::Parameter {
                field: "tank_pressure",
                value: self.tank_pressure,
                allowed: "below supply_pressure",
            });
        }
        if self.laminar_band >= 0.5 * (self.supply_pressure - self.tank_pressure) {
            return Err(Error::Parameter {
                field: "laminar_band",
                value: self.laminar_band,
                allowed: "well below (supply_pressure − tank_pressure)/2",
            });
        }
        Ok(())
    }
}

impl BeamParams {
    /// The table of the fields, in declaration order (the one copy the FMU,
    /// the bindings and Python's checks read).
    pub const FIELDS: [ParamField; 13] = [
        field("youngs_modulus", "Pa", "Young's modulus E"),
        field("shear_modulus", "Pa", "shear modulus G"),
        field("density", "kg/m3", "density rho"),
        field("area", "m2", "effective cross-section a_b"),
        field("second_moment", "m4", "second moment of area I (before inertia_factor)"),
        field("inertia_factor", "1", "factor k on I, in EI and rho I"),
        field("shear_coefficient", "1", "Timoshenko shear coefficient k'"),
        field("half_length", "m", "half length l (pivot to either end)"),
        field("mold_mass", "kg", "mold mass M"),
        field("damping_transverse", "kg/(m.s)", "distributed transverse damping gamma_y"),
        field("damping_rotational", "kg.m/s", "distributed rotational damping gamma_psi"),
        field("mold_damping", "N.s/m", "mold viscous damping gamma_m"),
        field("gravity", "m/s2", "gravitational acceleration g"),
    ];

    /// Field `i` of [`Self::FIELDS`].
    pub fn field_mut(&mut self, i: usize) -> Option<&mut f64> {
        Some(match i {
            0 => &mut self.youngs_modulus,
            1 => &mut self.shear_modulus,
            2 => &mut self.density,
            3 => &mut self.area,
            4 => &mut self.second_moment,
            5 => &mut self.inertia_factor,
            6 => &mut self.shear_coefficient,
            7 => &mut self.half_length,
            8 => &mut self.mold_mass,
            9 => &mut self.damping_transverse,
            10 => &mut self.damping_rotational,
            11 => &mut self.mold_damping,
            12 => &mut self.gravity,
            _ => return None,
        })
    }

    /// Value of field `i` of [`Self::FIELDS`].
    pub fn field(&self, i: usize) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(i).map(|v| *v)
    }
}

impl ServoParams {
    /// The table of the fields, in declaration order.
    pub const FIELDS: [ParamField; 15] = [
        field("underlap", "m", "valve underlap d of each metering edge"),
        field("piston_area", "m2", "piston area a (both sides)"),
        field("supply_pressure", "Pa", "supply pressure P_s"),
        field("tank_pressure", "Pa", "tank pressure P_t"),
        field("orifice_coefficient", "m2/(s.Pa0.5)", "orifice coefficient c (with area gradient)"),
        field("bulk_modulus", "Pa", "oil bulk modulus beta"),
        field("dead_volume_a", "m3", "dead volume V_A of chamber A"),
        field("dead_volume_b", "m3", "dead volume V_B of chamber B"),
        field("half_stroke", "m", "half stroke L of the piston"),
        field("piston_mass", "kg", "piston and rod mass m"),
        field("piston_friction", "N.s/m", "piston viscous friction b"),
        field("spool_frequency", "rad/s", "spool natural frequency omega_s"),
        field("spool_damping", "1", "spool damping ratio zeta_s"),
        field("spool_limit", "m", "spool travel limit x_s,max"),
        field("laminar_band", "Pa", "half width of the laminar band of the orifice law"),
    ];

    /// Field `i` of [`Self::FIELDS`].
    pub fn field_mut(&mut self, i: usize) -> Option<&mut f64> {
        Some(match i {
            0 => &mut self.underlap,
            1 => &mut self.piston_area,
            2 => &mut self.supply_pressure,
            3 => &mut self.tank_pressure,
            4 => &mut self.orifice_coefficient,
            5 => &mut self.bulk_modulus,
            6 => &mut self.dead_volume_a,
            7 => &mut self.dead_volume_b,
            8 => &mut self.half_stroke,
            9 => &mut self.piston_mass,
            10 => &mut self.piston_friction,
            11 => &mut self.spool_frequency,
            12 => &mut self.spool_damping,
            13 => &mut self.spool_limit,
            14 => &mut self.laminar_band,
            _ => return None,
        })
    }

    /// Value of field `i` of [`Self::FIELDS`].
    pub fn field(&self, i: usize) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(i).map(|v| *v)
    }
}
