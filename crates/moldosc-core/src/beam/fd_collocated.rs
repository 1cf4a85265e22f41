//! `fd-collocated`: collocated central differences, as the sources' testbed.
//!
//! Every interior node carries `y_i`, `ψ_i` and the equations of SPEC §2 with
//! second-order central differences. The conditions at the ends and at the
//! pivot are imposed with second-order one-sided stencils that eliminate the
//! boundary values: `ψ_0 = (4ψ_1 − ψ_2)/3` (`ψ' = 0`), the pivot angle from
//! equal one-sided slopes on both sides, and the mold's force balance with a
//! one-sided `y'`. The eliminations make the stiffness non-symmetric near the
//! boundaries; nothing guarantees the eigenvalues stay in the left half plane,
//! which is why the discretization study checks them for each `n`.

use super::discrete::{DiscreteBeam, Dof, DofField, Side};
use super::FdScheme;
use crate::linalg::Triplets;
use crate::params::BeamParams;

/// A node value as a linear combination of unknowns and the piston motion.
#[derive(Debug, Clone, Default)]
struct Combination {
    terms: Vec<(usize, f64)>,
    piston: f64,
}

impl Combination {
    fn unknown(k: usize) -> Self {
        Self {
            terms: vec![(k, 1.0)],
            piston: 0.0,
        }
    }
    fn piston() -> Self {
        Self {
            terms: vec![],
            piston: 1.0,
        }
    }
    fn zero() -> Self {
        Self::default()
    }
    fn sum(parts: &[(f64, &Combination)]) -> Self {
        let mut out = Self::zero();
        for &(w, c) in parts {
            out.terms.extend(c.terms.iter().map(|&(k, v)| (k, w * v)));
            out.piston += w * c.piston;
        }
        out
    }
}

/// Accumulates rows of `M q̈ + C q̇ + K q = b_p x_p + b_g g`.
struct Assembly {
    stiffness: Triplets,
    load_piston: Vec<f64>,
}

impl Assembly {
    /// Adds `coef · value` to the right-hand side of equation `row`.
    fn rhs(&mut self, row: usize, coef: f64, value: &Combination) {
        for &(k, v) in &value.terms {
            self.stiffness.add(row, k, -coef * v);
        }
        self.load_piston[row] += coef * value.piston;
    }
}

pub(super) fn build(params: BeamParams, n: usize) -> DiscreteBeam {
    let l = params.half_length;
    let h = l / n as f64;
    let (ei, kga) = (params.bending_stiffness(), params.shear_stiffness());
    let (m_b, rho_i) = (params.mass_per_length(), params.rotary_inertia());

    let mut dofs = Vec::new();
    let mut push = |side, field, x| {
        dofs.push(Dof { side, field, x });
        Combination::unknown(dofs.len() - 1)
    };
    let mut left_y = vec![Combination::zero(); n + 1];
    let mut left_psi = vec![Combination::zero(); n + 1];
    for i in 1..n {
        let x = -l + i as f64 * h;
        left_y[i] = push(Side::Left, DofField::Displacement, x);
        left_psi[i] = push(Side::Left, DofField::Angle, x);
    }
    let mut right_y = vec![Combination::zero(); n + 1];
    let mut right_psi = vec![Combination::zero(); n + 1];
    for j in 1..n {
        let x = j as f64 * h;
        right_y[j] = push(Side::Right, DofField::Displacement, x);
        right_psi[j] = push(Side::Right, DofField::Angle, x);
    }
    right_y[n] = push(Side::Right, DofField::Displacement, l);
    let mold_dof = dofs.len() - 1;
    let count = dofs.len();

    left_y[0] = Combination::piston();
    left_psi[0] = Combination::sum(&[(4.0 / 3.0, &left_psi[1]), (-1.0 / 3.0, &left_psi[2])]);
    let pivot = Combination::sum(&[
        (4.0 / 6.0, &left_psi[n - 1]),
        (-1.0 / 6.0, &left_psi[n - 2]),
        (4.0 / 6.0, &right_psi[1]),
        (-1.0 / 6.0, &right_psi[2]),
    ]);
    left_psi[n] = pivot.clone();
    right_psi[0] = pivot;
    right_psi[n] = Combination::sum(&[(4.0 / 3.0, &right_psi[n - 1]), (-1.0 / 3.0, &right_psi[n - 2])]);

    let mut asm = Assembly {
        stiffness: Triplets::new(count, count),
        load_piston: vec![0.0; count],
    };
    let mut mass = vec![0.0; count];
    let mut damping = vec![0.0; count];
    let mut load_gravity = vec![0.0; count];
    for (ys, psis) in [(&left_y, &left_psi), (&right_y, &right_psi)] {
        for i in 1..n {
            let (ry, rp) = (ys[i].terms[0].0, psis[i].terms[0].0);
            // m_b ÿ + γ_y ẏ = k'Ga (y'' − ψ') − m_b g
            mass[ry] = m_b;
            damping[ry] = params.damping_transverse;
            load_gravity[ry] = -m_b;
            asm.rhs(ry, kga / (h * h), &ys[i + 1]);
            asm.rhs(ry, -2.0 * kga / (h * h), &ys[i]);
            asm.rhs(ry, kga / (h * h), &ys[i - 1]);
            asm.rhs(ry, -kga / (2.0 * h), &psis[i + 1]);
            asm.rhs(ry, kga / (2.0 * h), &psis[i - 1]);
            // ρI ψ̈ + γ_ψ ψ̇ = EI ψ'' + k'Ga (y' − ψ)
            mass[rp] = rho_i;
            damping[rp] = params.damping_rotational;
            asm.rhs(rp, ei / (h * h), &psis[i + 1]);
            asm.rhs(rp, -2.0 * ei / (h * h), &psis[i]);
            asm.rhs(rp, ei / (h * h), &psis[i - 1]);
            asm.rhs(rp, kga / (2.0 * h), &ys[i + 1]);
            asm.rhs(rp, -kga / (2.0 * h), &ys[i - 1]);
            asm.rhs(rp, -kga, &psis[i]);
        }
    }
    // M ÿ + γ_m ẏ = −M g − k'Ga (y' − ψ) at x = l, one-sided y'.
    mass[mold_dof] = params.mold_mass;
    damping[mold_dof] = params.mold_damping;
    load_gravity[mold_dof] = -params.mold_mass;
    asm.rhs(mold_dof, -kga * 3.0 / (2.0 * h), &right_y[n]);
    asm.rhs(mold_dof, kga * 4.0 / (2.0 * h), &right_y[n - 1]);
    asm.rhs(mold_dof, -kga / (2.0 * h), &right_y[n - 2]);
    asm.rhs(mold_dof, kga, &right_psi[n]);

    // F_b = k'Ga (y' − ψ) at x = −l, one-sided y'.
    let shear_at_piston = Combination::sum(&[
        (-3.0 * kga / (2.0 * h), &left_y[0]),
        (4.0 * kga / (2.0 * h), &left_y[1]),
        (-kga / (2.0 * h), &left_y[2]),
        (-kga, &left_psi[0]),
    ]);
    DiscreteBeam {
        params,
        scheme: FdScheme::Collocated,
        n,
        dofs,
        mass,
        damping,
        stiffness: asm.stiffness,
        load_piston: asm.load_piston,
        load_gravity,
        mold_dof,
        force_output: shear_at_piston.terms,
        force_feedthrough: shear_at_piston.piston,
        // Collocated equations are per unit length; the end node has no mass.
        piston_end_mass: 0.0,
    }
}
