//! Typed physical parameters, one struct per subsystem, SI units throughout.
//!
//! The values themselves live in the presets (TOML) of the Python package; the
//! structs here only carry and validate them, so there is no second copy of a
//! default anywhere.

use crate::error::{Error, Result};

/// Parameters of the pivoted primary beam and the mold it carries (SPEC §2).
///
/// The beam is two identical Timoshenko beams of length `half_length` joined at
/// the pivot; the piston drives the left end, the mold sits on the right end.
#[derive(Debug, Clone, Copy, PartialEq)]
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
        let positive = [
            ("youngs_modulus", self.youngs_modulus),
            ("shear_modulus", self.shear_modulus),
            ("density", self.density),
            ("area", self.area),
            ("second_moment", self.second_moment),
            ("inertia_factor", self.inertia_factor),
            ("shear_coefficient", self.shear_coefficient),
            ("half_length", self.half_length),
            ("mold_mass", self.mold_mass),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::Parameter {
                    field,
                    value,
                    allowed: "finite and > 0",
                });
            }
        }
        let non_negative = [
            ("damping_transverse", self.damping_transverse),
            ("damping_rotational", self.damping_rotational),
            ("mold_damping", self.mold_damping),
            ("gravity", self.gravity),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::Parameter {
                    field,
                    value,
                    allowed: "finite and >= 0",
                });
            }
        }
        Ok(())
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
