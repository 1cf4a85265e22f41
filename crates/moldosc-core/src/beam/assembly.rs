//! Assembly shared by the energy-based beams (`fd`, `spectral`): element
//! stiffness blocks and lumped masses are added slot by slot, where a slot is
//! an unknown, the prescribed piston end or a fixed (zero) value.

use super::discrete::{DiscreteBeam, Dof, DofField, Side};
use super::FdScheme;
use crate::linalg::Triplets;
use crate::params::BeamParams;

/// What a nodal value is in terms of the unknowns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Slot {
    Unknown(usize),
    Piston,
    Fixed,
}

/// The unknowns, in the order they are created.
#[derive(Debug, Default)]
pub(super) struct Unknowns(Vec<Dof>);

impl Unknowns {
    /// A new unknown at `x` \[m\].
    pub(super) fn push(&mut self, side: Side, field: DofField, x: f64) -> Slot {
        self.0.push(Dof { side, field, x });
        Slot::Unknown(self.0.len() - 1)
    }
}

/// The second-order form being assembled.
pub(super) struct Assembly {
    dofs: Vec<Dof>,
    stiffness: Triplets,
    mass: Vec<f64>,
    damping: Vec<f64>,
    load_piston: Vec<f64>,
    load_gravity: Vec<f64>,
    force_output: Vec<f64>,
    force_feedthrough: f64,
    piston_end_mass: f64,
}

impl Assembly {
    pub(super) fn new(unknowns: Unknowns) -> Self {
        let n = unknowns.0.len();
        Self {
            dofs: unknowns.0,
            stiffness: Triplets::new(n, n),
            mass: vec![0.0; n],
            damping: vec![0.0; n],
            load_piston: vec![0.0; n],
            load_gravity: vec![0.0; n],
            force_output: vec![0.0; n],
            force_feedthrough: 0.0,
            piston_end_mass: 0.0,
        }
    }

    /// Adds the element stiffness `k(r, c)` over `slots`. Couplings to the
    /// piston become loads, and the beam's force on the piston is minus its
    /// elastic force on the piston's node.
    pub(super) fn add_stiffness(&mut self, slots: &[Slot], k: impl Fn(usize, usize) -> f64) {
        for (r, &row) in slots.iter().enumerate() {
            for (c, &col) in slots.iter().enumerate() {
                let v = k(r, c);
                match (row, col) {
                    (Slot::Unknown(a), Slot::Unknown(b)) => self.stiffness.add(a, b, v),
                    (Slot::Unknown(a), Slot::Piston) => self.load_piston[a] -= v,
                    (Slot::Piston, Slot::Unknown(b)) => self.force_output[b] -= v,
                    (Slot::Piston, Slot::Piston) => self.force_feedthrough -= v,
                    _ => {}
                }
            }
        }
    }

    /// Lumps `length` \[m\] of beam at `slot`: its mass and damping per unit
    /// length, and the weight of transverse mass. The piston's node keeps its
    /// mass apart, for the piston to carry.
    pub(super) fn add_lumped(&mut self, slot: Slot, length: f64, per_length_mass: f64, per_length_damping: f64) {
        match slot {
            Slot::Unknown(a) => {
                self.mass[a] += length * per_length_mass;
                self.damping[a] += length * per_length_damping;
                if self.dofs[a].field == DofField::Displacement {
                    self.load_gravity[a] -= length * per_length_mass;
                }
            }
            Slot::Piston => self.piston_end_mass += length * per_length_mass,
            Slot::Fixed => {}
        }
    }

    /// Adds the mold at `mold` and returns the finished beam.
    pub(super) fn finish(mut self, params: BeamParams, scheme: FdScheme, n: usize, mold: Slot) -> DiscreteBeam {
        let Slot::Unknown(mold_dof) = mold else {
            unreachable!("the mold end is an unknown")
        };
        self.mass[mold_dof] += params.mold_mass;
        self.damping[mold_dof] += params.mold_damping;
        self.load_gravity[mold_dof] -= params.mold_mass;
        DiscreteBeam {
            params,
            scheme,
            n,
            dofs: self.dofs,
            mass: self.mass,
            damping: self.damping,
            stiffness: self.stiffness,
            load_piston: self.load_piston,
            load_gravity: self.load_gravity,
            mold_dof,
            force_output: self.force_output.into_iter().enumerate().filter(|&(_, c)| c != 0.0).collect(),
            force_feedthrough: self.force_feedthrough,
            piston_end_mass: self.piston_end_mass,
        }
    }
}
