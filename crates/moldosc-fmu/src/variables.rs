//! The one table of the FMU's variables: names, value references, causality,
//! variability, units and descriptions. `modelDescription.xml` is generated
//! from it and the `fmi2Get/SetReal` plumbing dispatches on it.

use moldosc_core::friction::FrictionParams;
use moldosc_core::{BeamParams, ServoParams};

use crate::config::{ControllerKind, FmuConfig, Range};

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
    /// The external force on the mold, `F_ext` (a spec with `plant.external_force`).
    ExternalForce,
    /// Plant output `k` of [`OUTPUTS`].
    Output(usize),
    Beam(usize),
    Servo(usize),
    /// Field `i` of the friction's parameters (a spec with `plant.friction`).
    Friction(usize),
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
    /// What a parameter may be set to (`min`/`max` in the description, checked by fmi2SetReal).
    pub range: Option<Range>,
    pub role: Role,
}

/// `(name, unit, description)` of the outputs.
pub const OUTPUTS: [(&str, &str, &str); 9] = [
    ("x_p", "m", "piston position (up positive, 0 at mid stroke)"),
    ("x_m", "m", "mold position"),
    ("v_m", "m/s", "mold velocity"),
    ("P_A", "Pa", "pressure in chamber A"),
    ("P_B", "Pa", "pressure in chamber B"),
    ("x_s", "m", "spool position"),
    ("F_b", "N", "force of the beam on the piston"),
    ("u_applied", "m", "spool command applied over the last step"),
    ("F_mold", "N", "force on the mold besides the beam's: friction and F_ext (up positive)"),
];

/// Value references: time 0, input 1 (and F_ext 2), outputs from 10, parameters from 100.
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
        range: None,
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
        start: Some(config.input_start()),
        range: None,
        role: Role::Input,
    });
    if let Some(start) = config.spec.plant.external_force {
        out.push(Variable {
            name: "F_ext".into(),
            value_reference: 2,
            causality: Causality::Input,
            unit: "N",
            description: "external force on the mold (up positive), held over each communication step".into(),
            start: Some(start),
            range: None,
            role: Role::ExternalForce,
        });
    }
    for (k, (name, unit, description)) in OUTPUTS.iter().enumerate() {
        out.push(Variable {
            name: (*name).into(),
            value_reference: OUTPUT_VR + k as u32,
            causality: Causality::Output,
            unit,
            description: (*description).into(),
            start: None,
            range: None,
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
            range: config.ranges.get(name).copied(),
            role,
        });
        vr += 1;
    };
    let plant = &config.spec.plant;
    for (i, p) in BeamParams::FIELDS.iter().enumerate() {
        let value = plant.beam.field(i).expect("a field of the table");
        parameter(&mut out, &format!("beam.{}", p.name), p.unit, p.description, value, Role::Beam(i));
    }
    for (i, p) in ServoParams::FIELDS.iter().enumerate() {
        let value = plant.servo.field(i).expect("a field of the table");
        parameter(&mut out, &format!("servo.{}", p.name), p.unit, p.description, value, Role::Servo(i));
    }
    if let Some(friction) = &plant.friction {
        for (i, p) in FrictionParams::FIELDS.iter().enumerate() {
            let value = friction.params.field(i).expect("a field of the table");
            parameter(&mut out, &format!("friction.{}", p.name), p.unit, p.description, value, Role::Friction(i));
        }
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
        parameter(&mut out, "controller.gain", "1", "proportional gain K (m of spool per m of error)", config.gain(), Role::Gain);
    }
    if config.controller == ControllerKind::Imc {
        parameter(&mut out, "controller.imc_zeta", "1", "filter damping zeta (notch width)", config.imc_zeta(), Role::ImcZeta);
    }
    out
}
