//! `spectral`: a spectral-element beam, one element of degree `p` per half beam.
//!
//! `y` and `ψ` are Lagrange polynomials through the Gauss–Lobatto–Legendre
//! (GLL) points of each half; the stiffness and mass come from the beam's
//! strain and kinetic energy, integrated by the same GLL rule. That rule makes
//! the mass (and damping) diagonal while the stiffness stays symmetric, so the
//! model has the structure of `fd` (every eigenvalue in the left half plane,
//! usable by `modal-etd2`) but converges exponentially in `p` instead of as
//! `Δx²`: the error of the resonance falls by orders of magnitude per few
//! degrees until it reaches rounding (docs/beam.md, `moldosc discretization
//! --model spectral`). The natural conditions (`ψ' = 0` at the ends, moment
//! continuity at the pivot, the mold's force balance) come from the energy;
//! `y = x_p` at the piston, `y = 0` and one shared `ψ` at the pivot are imposed.

use super::discrete::{DiscreteBeam, Dof, DofField, Side};
use super::FdScheme;
use crate::linalg::Triplets;
use crate::params::BeamParams;

/// Highest polynomial degree accepted (GLL points stay accurate well beyond).
pub const MAX_DEGREE: usize = 96;

/// `(P_p(x), P_p'(x))` of the Legendre polynomial of degree `p`.
fn legendre(p: usize, x: f64) -> (f64, f64) {
    let (mut prev, mut cur) = (1.0, x);
    for k in 2..=p {
        let next = ((2 * k - 1) as f64 * x * cur - (k - 1) as f64 * prev) / k as f64;
        prev = cur;
        cur = next;
    }
    let derivative = if (1.0 - x * x).abs() < 1e-300 { 0.0 } else { p as f64 * (prev - x * cur) / (1.0 - x * x) };
    (cur, derivative)
}

/// GLL points (ascending), weights and the differentiation matrix `D_ij = ℓ_j'(ξ_i)`.
pub fn gll(p: usize) -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
    let mut x = vec![0.0; p + 1];
    x[0] = -1.0;
    x[p] = 1.0;
    for (i, point) in x.iter_mut().enumerate().take(p).skip(1) {
        // Interior points are the roots of P_p'; start from Chebyshev–Gauss–Lobatto points.
        let mut z = -(std::f64::consts::PI * i as f64 / p as f64).cos();
        for _ in 0..100 {
            // Newton on (1 − z²) P_p'(z) / p = P_{p−1}(z) − z P_p(z).
            let (pp, dpp) = legendre(p, z);
            let (pm, dpm) = legendre(p - 1, z);
            let step = (pm - z * pp) / (dpm - pp - z * dpp);
            z -= step;
            if step.abs() < 1e-16 {
                break;
            }
        }
        *point = z;
    }
    let values: Vec<f64> = x.iter().map(|&z| legendre(p, z).0).collect();
    let n = (p * (p + 1)) as f64;
    let w: Vec<f64> = values.iter().map(|v| 2.0 / (n * v * v)).collect();
    let mut d = vec![vec![0.0; p + 1]; p + 1];
    for i in 0..=p {
        for j in 0..=p {
            d[i][j] = if i != j {
                values[i] / (values[j] * (x[i] - x[j]))
            } else if i == 0 {
                -n / 4.0
            } else if i == p {
                n / 4.0
            } else {
                0.0
            };
        }
    }
    (x, w, d)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    Unknown(usize),
    Piston,
    Fixed,
}

pub(super) fn build(params: BeamParams, p: usize) -> DiscreteBeam {
    let l = params.half_length;
    let jac = 0.5 * l; // dx/dξ
    let (ei, kga) = (params.bending_stiffness(), params.shear_stiffness());
    let (m_b, rho_i) = (params.mass_per_length(), params.rotary_inertia());
    let (xi, w, d) = gll(p);

    let mut dofs = Vec::with_capacity(4 * p);
    let mut push = |side, field, x| {
        dofs.push(Dof { side, field, x });
        Slot::Unknown(dofs.len() - 1)
    };
    // Node by node along the beam keeps the dynamic stiffness banded.
    let mut left_y = vec![Slot::Fixed; p + 1];
    let mut left_psi = vec![Slot::Fixed; p + 1];
    left_y[0] = Slot::Piston;
    for a in 0..p {
        let x = -l + (xi[a] + 1.0) * jac;
        if a > 0 {
            left_y[a] = push(Side::Left, DofField::Displacement, x);
        }
        left_psi[a] = push(Side::Left, DofField::Angle, x);
    }
    let pivot = push(Side::Pivot, DofField::Angle, 0.0);
    left_psi[p] = pivot;
    let mut right_y = vec![Slot::Fixed; p + 1];
    let mut right_psi = vec![pivot; p + 1];
    for a in 1..=p {
        let x = (xi[a] + 1.0) * jac;
        right_y[a] = push(Side::Right, DofField::Displacement, x);
        right_psi[a] = push(Side::Right, DofField::Angle, x);
    }
    let count = dofs.len();

    let mut stiffness = Triplets::new(count, count);
    let mut mass = vec![0.0; count];
    let mut damping = vec![0.0; count];
    let mut load_piston = vec![0.0; count];
    let mut load_gravity = vec![0.0; count];
    let mut force_output = vec![0.0; count];
    let mut force_feedthrough = 0.0;
    let mut piston_end_mass = 0.0;

    for (ys, psis) in [(&left_y, &left_psi), (&right_y, &right_psi)] {
        // Local unknowns [y_0..y_p, ψ_0..ψ_p]; per GLL point q the shear strain
        // y' − ψ and the curvature ψ' are rows over them.
        let slots: Vec<Slot> = ys.iter().chain(psis.iter()).copied().collect();
        let mut local = vec![vec![0.0; 2 * p + 2]; 2 * p + 2];
        for q in 0..=p {
            let mut shear = vec![0.0; 2 * p + 2];
            let mut bend = vec![0.0; 2 * p + 2];
            for a in 0..=p {
                shear[a] = d[q][a] / jac;
                bend[p + 1 + a] = d[q][a] / jac;
            }
            shear[p + 1 + q] -= 1.0;
            for r in 0..2 * p + 2 {
                for c in 0..2 * p + 2 {
                    local[r][c] += jac * w[q] * (kga * shear[r] * shear[c] + ei * bend[r] * bend[c]);
                }
            }
        }
        for r in 0..2 * p + 2 {
            for c in 0..2 * p + 2 {
                let k = local[r][c];
                match (slots[r], slots[c]) {
                    (Slot::Unknown(a), Slot::Unknown(b)) => stiffness.add(a, b, k),
                    (Slot::Unknown(a), Slot::Piston) => load_piston[a] -= k,
                    // The beam's force on the piston is minus its elastic force on the end node.
                    (Slot::Piston, Slot::Unknown(b)) => force_output[b] -= k,
                    (Slot::Piston, Slot::Piston) => force_feedthrough -= k,
                    _ => {}
                }
            }
        }
        for a in 0..=p {
            for (slot, per_length_mass, per_length_damping) in [
                (ys[a], m_b, params.damping_transverse),
                (psis[a], rho_i, params.damping_rotational),
            ] {
                let weight = jac * w[a];
                match slot {
                    Slot::Unknown(i) => {
                        mass[i] += weight * per_length_mass;
                        damping[i] += weight * per_length_damping;
                        if dofs[i].field == DofField::Displacement {
                            load_gravity[i] -= weight * per_length_mass;
                        }
                    }
                    Slot::Piston => piston_end_mass += weight * per_length_mass,
                    Slot::Fixed => {}
                }
            }
        }
    }
    let Slot::Unknown(mold_dof) = right_y[p] else {
        unreachable!("the mold end is an unknown")
    };
    mass[mold_dof] += params.mold_mass;
    damping[mold_dof] += params.mold_damping;
    load_gravity[mold_dof] -= params.mold_mass;
    let force_output = force_output.into_iter().enumerate().filter(|&(_, c)| c != 0.0).collect();
    DiscreteBeam {
        params,
        scheme: FdScheme::Spectral,
        n: p,
        dofs,
        mass,
        damping,
        stiffness,
        load_piston,
        load_gravity,
        mold_dof,
        force_output,
        force_feedthrough,
        piston_end_mass,
    }
}
