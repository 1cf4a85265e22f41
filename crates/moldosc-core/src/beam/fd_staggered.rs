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

use super::assembly::{Assembly, Slot, Unknowns};
use super::discrete::{DiscreteBeam, DofField, Side};
use super::FdScheme;
use crate::params::BeamParams;

pub(super) fn build(params: BeamParams, n: usize) -> DiscreteBeam {
    let l = params.half_length;
    let h = l / n as f64;
    let (ei, kga) = (params.bending_stiffness(), params.shear_stiffness());
    let (m_b, rho_i) = (params.mass_per_length(), params.rotary_inertia());

    let mut unknowns = Unknowns::default();
    // Position order keeps the dynamic stiffness banded.
    let mut left_y = vec![Slot::Piston; n + 1];
    let mut left_psi = vec![Slot::Fixed; n + 1];
    left_psi[0] = unknowns.push(Side::Left, DofField::Angle, -l);
    for i in 1..n {
        let x = -l + i as f64 * h;
        left_y[i] = unknowns.push(Side::Left, DofField::Displacement, x);
        left_psi[i] = unknowns.push(Side::Left, DofField::Angle, x);
    }
    left_y[n] = Slot::Fixed;
    let pivot = unknowns.push(Side::Pivot, DofField::Angle, 0.0);
    left_psi[n] = pivot;
    let mut right_y = vec![Slot::Fixed; n + 1];
    let mut right_psi = vec![pivot; n + 1];
    for j in 1..=n {
        let x = j as f64 * h;
        right_y[j] = unknowns.push(Side::Right, DofField::Displacement, x);
        right_psi[j] = unknowns.push(Side::Right, DofField::Angle, x);
    }
    let mut beam = Assembly::new(unknowns);

    // Shear strain per cell: γ = g · [y_a, ψ_a, y_b, ψ_b]. The piston's row of
    // the first cell makes F_b its shear force, k'Ga [(y_1 − x_p)/Δx − (ψ_0 + ψ_1)/2].
    let shear_row = [-1.0 / h, -0.5, 1.0 / h, -0.5];
    let bend_row = [0.0, -1.0 / h, 0.0, 1.0 / h];
    for (ys, psis) in [(&left_y, &left_psi), (&right_y, &right_psi)] {
        for i in 0..n {
            let slots = [ys[i], psis[i], ys[i + 1], psis[i + 1]];
            beam.add_stiffness(&slots, |r, c| h * (kga * shear_row[r] * shear_row[c] + ei * bend_row[r] * bend_row[c]));
            // Lumped half-cell mass, damping and weight at each end of the cell.
            for (slot, per_length_mass, per_length_damping) in [
                (ys[i], m_b, params.damping_transverse),
                (ys[i + 1], m_b, params.damping_transverse),
                (psis[i], rho_i, params.damping_rotational),
                (psis[i + 1], rho_i, params.damping_rotational),
            ] {
                beam.add_lumped(slot, 0.5 * h, per_length_mass, per_length_damping);
            }
        }
    }
    beam.finish(params, FdScheme::Staggered, n, right_y[n])
}
