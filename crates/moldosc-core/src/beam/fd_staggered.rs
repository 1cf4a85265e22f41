//! `fd`: the energy-consistent finite-difference beam.
//!
//! Nodes `x_i` carry `y_i` and `ψ_i`; the bending strain `(ψ_{i+1} − ψ_i)/Δx`
//! and the shear strain `(y_{i+1} − y_i)/Δx − (ψ_i + ψ_{i+1})/2` live at cell
//! midpoints. Differentiating the discrete strain energy gives, at interior
//! nodes, the central differences of SPEC §2.2 (with `ψ_i` in the shear term
//! replaced by its three-point average, an O(Δx²) change). Because the
//! stiffness comes from an energy it is symmetric and positive definite with
//! the pivot and piston end held, so with positive masses and dampings every
//! eigenvalue has a negative real part, for every `n`. The natural boundary
//! conditions (`ψ' = 0` at the ends, moment continuity at the pivot, the mold's
//! force balance) come out of the energy without one-sided stencils.

use super::discrete::{DiscreteBeam, Dof, DofField, Side};
use super::FdScheme;
use crate::linalg::Triplets;
use crate::params::BeamParams;

/// What a node value is in terms of the unknowns.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Unknown(usize),
    Piston,
    Fixed,
}

pub(super) fn build(params: BeamParams, n: usize) -> DiscreteBeam {
    let l = params.half_length;
    let h = l / n as f64;
    let (ei, kga) = (params.bending_stiffness(), params.shear_stiffness());
    let (m_b, rho_i) = (params.mass_per_length(), params.rotary_inertia());

    let mut dofs = Vec::with_capacity(4 * n);
    let mut push = |side, field, x| {
        dofs.push(Dof { side, field, x });
        Slot::Unknown(dofs.len() - 1)
    };
    // Position order keeps the dynamic stiffness banded.
    let mut left_y = vec![Slot::Piston; n + 1];
    let mut left_psi = vec![Slot::Fixed; n + 1];
    left_psi[0] = push(Side::Left, DofField::Angle, -l);
    for i in 1..n {
        let x = -l + i as f64 * h;
        left_y[i] = push(Side::Left, DofField::Displacement, x);
        left_psi[i] = push(Side::Left, DofField::Angle, x);
    }
    left_y[n] = Slot::Fixed;
    let pivot = push(Side::Pivot, DofField::Angle, 0.0);
    left_psi[n] = pivot;
    let mut right_y = vec![Slot::Fixed; n + 1];
    let mut right_psi = vec![pivot; n + 1];
    for j in 1..=n {
        let x = j as f64 * h;
        right_y[j] = push(Side::Right, DofField::Displacement, x);
        right_psi[j] = push(Side::Right, DofField::Angle, x);
    }
    let count = dofs.len();

    let mut stiffness = Triplets::new(count, count);
    let mut mass = vec![0.0; count];
    let mut damping = vec![0.0; count];
    let mut load_piston = vec![0.0; count];
    let mut load_gravity = vec![0.0; count];
    let mut piston_end_mass = 0.0;

    // Shear strain per cell: γ = g · [y_a, ψ_a, y_b, ψ_b].
    let shear_row = [-1.0 / h, -0.5, 1.0 / h, -0.5];
    let bend_row = [0.0, -1.0 / h, 0.0, 1.0 / h];
    for (ys, psis) in [(&left_y, &left_psi), (&right_y, &right_psi)] {
        for i in 0..n {
            let slots = [ys[i], psis[i], ys[i + 1], psis[i + 1]];
            for r in 0..4 {
                for c in 0..4 {
                    let k = h * (kga * shear_row[r] * shear_row[c] + ei * bend_row[r] * bend_row[c]);
                    match (slots[r], slots[c]) {
                        (Slot::Unknown(a), Slot::Unknown(b)) => stiffness.add(a, b, k),
                        (Slot::Unknown(a), Slot::Piston) => load_piston[a] -= k,
                        _ => {}
                    }
                }
            }
            // Lumped half-cell mass, damping and weight at each end of the cell.
            for (slot, per_length_mass, per_length_damping) in [
                (ys[i], m_b, params.damping_transverse),
                (ys[i + 1], m_b, params.damping_transverse),
                (psis[i], rho_i, params.damping_rotational),
                (psis[i + 1], rho_i, params.damping_rotational),
            ] {
                match slot {
                    Slot::Unknown(a) => {
                        mass[a] += 0.5 * h * per_length_mass;
                        damping[a] += 0.5 * h * per_length_damping;
                        if dofs[a].field == DofField::Displacement {
                            load_gravity[a] -= 0.5 * h * per_length_mass;
                        }
                    }
                    Slot::Piston => piston_end_mass += 0.5 * h * per_length_mass,
                    Slot::Fixed => {}
                }
            }
        }
    }
    let Slot::Unknown(mold_dof) = right_y[n] else {
        unreachable!("the mold end is an unknown")
    };
    mass[mold_dof] += params.mold_mass;
    damping[mold_dof] += params.mold_damping;
    load_gravity[mold_dof] -= params.mold_mass;

    // F_b = shear force of the first cell: k'Ga [(y_1 − x_p)/Δx − (ψ_0 + ψ_1)/2].
    let mut force_output = Vec::new();
    for (slot, coef) in [(left_y[1], kga / h), (left_psi[0], -0.5 * kga), (left_psi[1], -0.5 * kga)] {
        if let Slot::Unknown(a) = slot {
            force_output.push((a, coef));
        }
    }
    DiscreteBeam {
        params,
        scheme: FdScheme::Staggered,
        n,
        dofs,
        mass,
        damping,
        stiffness,
        load_piston,
        load_gravity,
        mold_dof,
        force_output,
        force_feedthrough: -kga / h,
        piston_end_mass,
    }
}
