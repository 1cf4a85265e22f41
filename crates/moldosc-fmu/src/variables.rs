//! The one table of the FMU's variables: names, value references, causality,
//! variability, units and descriptions. `modelDescription.xml` is generated
//! from it and the `fmi2Get/SetReal` plumbing dispatches on it.

use moldosc_core::{BeamParams, ServoParams};

use crate::config::{ControllerKind, FmuConfig};

/// `(name, unit, description)` of each beam parameter, in [`beam_field`] order.
pub const BEAM_PARAMETERS: [(&str, &str, &str); 13] = [
    ("beam.youngs_modulus", "Pa", "Young's modulus E"),
    ("beam.shear_modulus", "Pa", "shear modulus G"),
    ("beam.density", "kg/m3", "density rho"),
    ("beam.area", "m2", "effective cross-section a_b"),
    ("beam.second_moment", "m4", "second moment of area I (before inertia_factor)"),
    ("beam.inertia_factor", "1", "factor k on I, in EI and rho I"),
    ("beam.shear_coefficient", "1", "Timoshenko shear coefficient k'"),
    ("beam.half_length", "m", "half length l (pivot to either end)"),
    ("beam.mold_mass", "kg", "mold mass M"),
    ("beam.damping_transverse", "kg/(m.s)", "distributed transverse damping gamma_y"),
    ("beam.damping_rotational", "kg.m/s", "distributed rotational damping gamma_psi"),
    ("beam.mold_damping", "N.s/m", "mold viscous damping gamma_m"),
    ("beam.gravity", "m/s2", "gravitational acceleration g"),
];

/// `(name, unit, description)` of each servo parameter, in [`servo_field`] order.
pub const SERVO_PARAMETERS: [(&str, &str, &str); 15] = [
    ("servo.underlap", "m", "valve underlap d of each metering edge"),
    ("servo.piston_area", "m2", "piston area a (both sides)"),
    ("servo.supply_pressure", "Pa", "supply pressure P_s"),
    ("servo.tank_pressure", "Pa", "tank pressure P_t"),
    ("servo.orifice_coefficient", "m2/(s.Pa0.5)", "orifice coefficient c (with area gradient)"),
    ("servo.bulk_modulus", "Pa", "oil bulk modulus beta"),
    ("servo.dead_volume_a", "m3", "dead volume V_A of chamber A"),
    ("servo.dead_volume_b", "m3", "dead volume V_B of chamber B"),
    ("servo.half_stroke", "m", "half stroke L of the piston"),
    ("servo.piston_mass", "kg", "piston and rod mass m"),
    ("servo.piston_friction", "N.s/m", "piston viscous friction b"),
    ("servo.spool_frequency", "rad/s", "spool natural frequency omega_s"),
    ("servo.spool_damping", "1", "spool damping ratio zeta_s"),
    ("servo.spool_limit", "m", "spool travel limit x_s,max"),
    ("servo.laminar_band", "Pa", "half width of the laminar band of the orifice law"),
];

pub fn beam_field(p: &mut BeamParams, i: usize) -> &mut f64 {
    match i {
        0 => &mut p.youngs_modulus,
        1 => &mut p.shear_modulus,
        2 => &mut p.density,
        3 => &mut p.area,
        4 => &mut p.second_moment,
        5 => &mut p.inertia_factor,
        6 => &mut p.shear_coefficient,
        7 => &mut p.half_length,
        8 => &mut p.mold_mass,
        9 => &mut p.damping_transverse,
        10 => &mut p.damping_rotational,
        11 => &mut p.mold_damping,
        12 => &mut p.gravity,
        _ => unreachable!("beam parameter {i}"),
    }
}

pub fn servo_field(p: &mut ServoParams, i: usize) -> &mut f64 {
    match i {
        0 => &mut p.underlap,
        1 => &mut p.piston_area,
        2 => &mut p.supply_pressure,
        3 => &mut p.tank_pressure,
        4 => &mut p.orifice_coefficient,
        5 => &mut p.bulk_modulus,
        6 => &mut p.dead_volume_a,
        7 => &mut p.dead_volume_b,
        8 => &mut p.half_stroke,
        9 => &mut p.piston_mass,
        10 => &mut p.piston_friction,
        11 => &mut p.spool_frequency,
        12 => &mut p.spool_damping,
        13 => &mut p.spool_limit,
        14 => &mut p.laminar_band,
        _ => unreachable!("servo parameter {i}"),
    }
}

/// Parameters not yet read (every field NaN, so a missing one cannot pass validation).
pub fn unset_beam() -> BeamParams {
    let nan = f64::NAN;
    BeamParams {
        youngs_modulus: nan,
        shear_modulus: nan,
        density: nan,
        area: nan,
        second_moment: nan,
        inertia_factor: nan,
        shear_coefficient: nan,
        half_length: nan,
        mold_mass: nan,
        damping_transverse: nan,
        damping_rotational: nan,
        mold_damping: nan,
        gravity: nan,
    }
}

pub fn unset_servo() -> ServoParams {
    let nan = f64::NAN;
    ServoParams {
        underlap: nan,
        piston_area: nan,
        supply_pressure: nan,
        tank_pressure: nan,
        orifice_coefficient: nan,
        bulk_modulus: nan,
        dead_volume_a: nan,
        dead_volume_b: nan,
        half_stroke: nan,
        piston_mass: nan,
        piston_friction: nan,
        spool_frequency: nan,
        spool_damping: nan,
        spool_limit: nan,
        laminar_band: nan,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Independent,
    Input,
    Output,
    Parameter,
}

/// What a value reference stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Time,
    /// The input (`u` or `r`).
    Input,
    /// Plant output `k` of [`OUTPUTS`].
    Output(usize),
    Beam(usize),
    Servo(usize),
    Gain,
    ImcZeta,
    /// Piston position the valve-driven FMU starts at rest at.
    InitialPiston,
}

/// One FMU variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub value_reference: u32,
    pub causality: Causality,
    pub unit: &'static str,
    pub description: String,
    pub start: Option<f64>,
    pub role: Role,
}

/// `(name, unit, description)` of the outputs.
pub const OUTPUTS: [(&str, &str, &str); 8] = [
    ("x_p", "m", "piston position (up positive, 0 at mid stroke)"),
    ("x_m", "m", "mold position"),
    ("v_m", "m/s", "mold velocity"),
    ("P_A", "Pa", "pressure in chamber A"),
    ("P_B", "Pa", "pressure in chamber B"),
    ("x_s", "m", "spool position"),
    ("F_b", "N", "force of the beam on the piston"),
    ("u_applied", "m", "spool command applied over the last step"),
];

/// Value references: time 0, input 1, outputs from 10, parameters from 100.
const OUTPUT_VR: u32 = 10;
const PARAMETER_VR: u32 = 100;

/// Every variable of an FMU of `config`, in model-description order.
pub fn variables(config: &FmuConfig) -> Vec<Variable> {
    let mut out = vec![Variable {
        name: "time".into(),
        value_reference: 0,
        causality: Causality::Independent,
        unit: "s",
        description: "simulation time".into(),
        start: None,
        role: Role::Time,
    }];
    let (name, description) = match config.controller {
        ControllerKind::None => ("u", "spool command (the valve's input), held over each communication step"),
        _ => ("r", "piston position reference, sampled by the internal controller"),
    };
    out.push(Variable {
        name: name.into(),
        value_reference: 1,
        causality: Causality::Input,
        unit: "m",
        description: description.into(),
        start: Some(0.0),
        role: Role::Input,
    });
    for (k, (name, unit, description)) in OUTPUTS.iter().enumerate() {
        out.push(Variable {
            name: (*name).into(),
            value_reference: OUTPUT_VR + k as u32,
            causality: Causality::Output,
            unit,
            description: (*description).into(),
            start: None,
            role: Role::Output(k),
        });
    }
    let mut vr = PARAMETER_VR;
    let mut parameter = |out: &mut Vec<Variable>, name: &str, unit: &'static str, description: &str, start, role| {
        out.push(Variable {
            name: name.into(),
            value_reference: vr,
            causality: Causality::Parameter,
            unit,
            description: description.into(),
            start: Some(start),
            role,
        });
        vr += 1;
    };
    let (mut beam, mut servo) = (config.beam, config.servo);
    for (i, (name, unit, description)) in BEAM_PARAMETERS.iter().enumerate() {
        parameter(&mut out, name, unit, description, *beam_field(&mut beam, i), Role::Beam(i));
    }
    for (i, (name, unit, description)) in SERVO_PARAMETERS.iter().enumerate() {
        parameter(&mut out, name, unit, description, *servo_field(&mut servo, i), Role::Servo(i));
    }
    if config.controller == ControllerKind::None {
        parameter(
            &mut out,
            "initial_piston_position",
            "m",
            "piston position of the static equilibrium the FMU starts at (any position can be held)",
            0.0,
            Role::InitialPiston,
        );
    }
    if config.controller != ControllerKind::None {
        parameter(&mut out, "controller.gain", "1", "proportional gain K (m of spool per m of error)", config.gain, Role::Gain);
    }
    if config.controller == ControllerKind::Imc {
        parameter(&mut out, "controller.imc_zeta", "1", "filter damping zeta (notch width)", config.imc_zeta, Role::ImcZeta);
    }
    out
}
