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

use super::assembly::{Assembly, Slot, Unknowns};
use super::discrete::{DiscreteBeam, DofField, Side};
use super::FdScheme;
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

pub(super) fn build(params: BeamParams, p: usize) -> DiscreteBeam {
    let l = params.half_length;
    let jac = 0.5 * l; // dx/dξ
    let (ei, kga) = (params.bending_stiffness(), params.shear_stiffness());
    let (m_b, rho_i) = (params.mass_per_length(), params.rotary_inertia());
    let (xi, w, d) = gll(p);

    let mut unknowns = Unknowns::default();
    // Node by node along the beam keeps the dynamic stiffness banded.
    let mut left_y = vec![Slot::Fixed; p + 1];
    let mut left_psi = vec![Slot::Fixed; p + 1];
    left_y[0] = Slot::Piston;
    for a in 0..p {
        let x = -l + (xi[a] + 1.0) * jac;
        if a > 0 {
            left_y[a] = unknowns.push(Side::Left, DofField::Displacement, x);
        }
        left_psi[a] = unknowns.push(Side::Left, DofField::Angle, x);
    }
    let pivot = unknowns.push(Side::Pivot, DofField::Angle, 0.0);
    left_psi[p] = pivot;
    let mut right_y = vec![Slot::Fixed; p + 1];
    let mut right_psi = vec![pivot; p + 1];
    for a in 1..=p {
        let x = (xi[a] + 1.0) * jac;
        right_y[a] = unknowns.push(Side::Right, DofField::Displacement, x);
        right_psi[a] = unknowns.push(Side::Right, DofField::Angle, x);
    }
    let mut beam = Assembly::new(unknowns);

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
        beam.add_stiffness(&slots, |r, c| local[r][c]);
        for a in 0..=p {
            beam.add_lumped(ys[a], jac * w[a], m_b, params.damping_transverse);
            beam.add_lumped(psis[a], jac * w[a], rho_i, params.damping_rotational);
        }
    }
    beam.finish(params, FdScheme::Spectral, p, right_y[p])
}
