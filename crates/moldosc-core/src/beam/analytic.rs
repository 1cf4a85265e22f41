//! Exact frequency response of the continuous pivoted Timoshenko beam (SPEC §2.1).
//!
//! For `x_p = e^{st}` each half beam has solutions `y = e^{rx}`, `ψ = φ(r) y` with
//! four roots `r` per beam. The eight coefficients follow from the eight boundary
//! and interface conditions. To keep the 8×8 system well conditioned from
//! sub-hertz to kilohertz, each root pair `±r` is represented either by
//! `cosh(rξ)`, `sinh(rξ)/r` (when `|Re r| l ≤ 1`: bounded and free of the 1/r
//! blow-up at low frequency) or by exponentials that decay into the interval
//! from the end they are anchored at (when `|Re r| l > 1`: no overflow).

use nalgebra::{SMatrix, SVector};
use num_complex::Complex64;

use crate::error::{Error, Result};
use crate::params::BeamParams;

type C = Complex64;

/// Response of the beam to a unit piston-end motion at one complex frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamResponse {
    /// Mold motion per piston motion, `H(s) = y_R(l) / x_p` \[-\].
    pub mold: C,
    /// Shear force of the beam on the piston per piston motion, `F_b / x_p` \[N/m\].
    pub piston_force: C,
}

/// Value, slope, angle and angle slope of one basis function at a point.
#[derive(Debug, Clone, Copy)]
struct Shape {
    y: C,
    dy: C,
    psi: C,
    dpsi: C,
}

/// One root pair `±r` of the characteristic equation, with `ρ = r²`.
#[derive(Debug, Clone, Copy)]
struct RootPair {
    rho: C,
    r: C,
    /// `g = ρ + α / (k'G a_b)`, so that `ψ = (g / r) y` for `y = e^{rx}`.
    g: C,
}

/// The analytical (continuous) beam model.
#[derive(Debug, Clone)]
pub struct AnalyticBeam {
    params: BeamParams,
}

impl AnalyticBeam {
    /// Builds the model after validating the parameters.
    pub fn new(params: BeamParams) -> Result<Self> {
        params.validate()?;
        Ok(Self { params })
    }

    /// The parameters the model was built with.
    pub fn params(&self) -> &BeamParams {
        &self.params
    }

    fn root_pairs(&self, s: C) -> [RootPair; 2] {
        let p = &self.params;
        let kga = p.shear_stiffness();
        let ei = p.bending_stiffness();
        let alpha = -(p.mass_per_length() * s * s + p.damping_transverse * s);
        let beta = -(p.rotary_inertia() * s * s + p.damping_rotational * s);
        // k'Ga·EI ρ² + (k'Ga β + α EI) ρ + α (β − k'Ga) = 0, solved without cancellation.
        let a2 = C::new(kga * ei, 0.0);
        let a1 = kga * beta + alpha * ei;
        let a0 = alpha * (beta - kga);
        let mut sq = (a1 * a1 - 4.0 * a2 * a0).sqrt();
        if (a1.conj() * sq).re < 0.0 {
            sq = -sq;
        }
        let q = -0.5 * (a1 + sq);
        let rho1 = q / a2;
        let rho2 = if q.norm() > 0.0 { a0 / q } else { C::new(0.0, 0.0) };
        [rho1, rho2].map(|rho| {
            let mut r = rho.sqrt();
            if r.re < 0.0 {
                r = -r;
            }
            RootPair {
                rho,
                r,
                g: rho + alpha / kga,
            }
        })
    }

    /// The four basis functions of one half beam on `[lo, hi]`, evaluated at `x`.
    fn basis(pairs: &[RootPair; 2], lo: f64, hi: f64, x: f64) -> [Shape; 4] {
        let len = hi - lo;
        let mid = 0.5 * (lo + hi);
        let mut out = [Shape {
            y: C::new(0.0, 0.0),
            dy: C::new(0.0, 0.0),
            psi: C::new(0.0, 0.0),
            dpsi: C::new(0.0, 0.0),
        }; 4];
        for (k, pair) in pairs.iter().enumerate() {
            let RootPair { rho, r, g } = *pair;
            if r.re.abs() * len <= 1.0 {
                let xi = x - mid;
                let (ch, sh_over_r) = cosh_and_sinh_over_r(r, xi);
                // y = cosh(rξ): ψ = g sinh(rξ)/r
                out[2 * k] = Shape {
                    y: ch,
                    dy: rho * sh_over_r,
                    psi: g * sh_over_r,
                    dpsi: g * ch,
                };
                // y = sinh(rξ)/r: ψ = (g/ρ) cosh(rξ)
                let g_over_rho = if rho.norm() > 0.0 { g / rho } else { C::new(1.0, 0.0) };
                out[2 * k + 1] = Shape {
                    y: sh_over_r,
                    dy: ch,
                    psi: g_over_rho * ch,
                    dpsi: g * sh_over_r,
                };
            } else {
                let phi = g / r;
                let grow = (r * (x - hi)).exp();
                let decay = (-r * (x - lo)).exp();
                out[2 * k] = Shape {
                    y: grow,
                    dy: r * grow,
                    psi: phi * grow,
                    dpsi: g * grow,
                };
                out[2 * k + 1] = Shape {
                    y: decay,
                    dy: -r * decay,
                    psi: -phi * decay,
                    dpsi: g * decay,
                };
            }
        }
        out
    }

    /// Response to a unit piston motion at the complex frequency `s` \[rad/s\].
    ///
    /// `s = jω` gives the frequency response; complex `s` is used to locate poles.
    pub fn response(&self, s: C) -> Result<BeamResponse> {
        if !(s.re.is_finite() && s.im.is_finite()) || s.norm() == 0.0 {
            return Err(Error::argument(
                "s",
                s,
                "finite and non-zero (use the static solution at s = 0)",
            ));
        }
        let p = &self.params;
        let l = p.half_length;
        let kga = p.shear_stiffness();
        let pairs = self.root_pairs(s);
        let left = |x| Self::basis(&pairs, -l, 0.0, x);
        let right = |x| Self::basis(&pairs, 0.0, l, x);

        let mut m = SMatrix::<C, 8, 8>::zeros();
        let mut rhs = SVector::<C, 8>::zeros();
        let (l_end, l_piv, r_piv, r_end) = (left(-l), left(0.0), right(0.0), right(l));
        let mold_impedance = p.mold_mass * s * s + p.mold_damping * s;
        for k in 0..4 {
            m[(0, k)] = l_end[k].y; // y_L(−l) = x_p
            m[(1, k)] = l_end[k].dpsi; // ψ_L'(−l) = 0
            m[(2, k)] = l_piv[k].y; // y_L(0) = 0
            m[(3, 4 + k)] = r_piv[k].y; // y_R(0) = 0
            m[(4, k)] = l_piv[k].psi; // ψ_L(0) = ψ_R(0)
            m[(4, 4 + k)] = -r_piv[k].psi;
            m[(5, k)] = l_piv[k].dpsi; // ψ_L'(0) = ψ_R'(0)
            m[(5, 4 + k)] = -r_piv[k].dpsi;
            m[(6, 4 + k)] = r_end[k].dpsi; // ψ_R'(l) = 0
            // M ÿ + γ_m ẏ + k'Ga (y' − ψ) = 0 at x = l
            m[(7, 4 + k)] = mold_impedance * r_end[k].y + kga * (r_end[k].dy - r_end[k].psi);
        }
        rhs[0] = C::new(1.0, 0.0);
        // Rows carry different units (m, 1/m, N/m): equilibrate before pivoting.
        for i in 0..8 {
            let scale = (0..8).map(|j| m[(i, j)].norm()).fold(0.0, f64::max);
            if scale > 0.0 {
                for j in 0..8 {
                    m[(i, j)] /= scale;
                }
                rhs[i] /= scale;
            }
        }
        let coef = m.lu().solve(&rhs).ok_or_else(|| Error::Singular {
            context: "analytic beam boundary system",
            at: format!("s = {s}"),
        })?;
        let mold = (0..4).map(|k| coef[4 + k] * r_end[k].y).sum();
        let piston_force = (0..4)
            .map(|k| coef[k] * kga * (l_end[k].dy - l_end[k].psi))
            .sum();
        Ok(BeamResponse { mold, piston_force })
    }

    /// Static mold displacement and piston force under gravity with the piston
    /// end held at `x_p = 0`, from the closed-form (statically determinate)
    /// Timoshenko solution by the unit-load method: returns `(x_m [m], F_b [N])`.
    ///
    /// With a piston displacement `x_p` the beam turns rigidly about the pivot
    /// (no strain), so the full static solution is `x_m = −x_p + sag`.
    pub fn static_gravity_response(&self) -> (f64, f64) {
        let p = &self.params;
        let l = p.half_length;
        let tip = p.mold_mass * p.gravity;
        let w = p.mass_per_length() * p.gravity;
        let bending = 2.0 * (tip * l.powi(3) / 3.0 + w * l.powi(4) / 8.0) / p.bending_stiffness();
        let shear = 2.0 * (tip * l + w * l * l / 2.0) / p.shear_stiffness();
        // Moments about the pivot: the piston holds the mold's weight; the two
        // halves' own weights cancel.
        (-(bending + shear), tip)
    }
}

/// `cosh(rξ)` and `sinh(rξ)/r`, the latter without cancellation for small `rξ`.
fn cosh_and_sinh_over_r(r: C, xi: f64) -> (C, C) {
    let z = r * xi;
    let ch = z.cosh();
    let sh_over_r = if z.norm() < 1e-3 {
        let z2 = z * z;
        xi * (1.0 + z2 / 6.0 * (1.0 + z2 / 20.0 * (1.0 + z2 / 42.0)))
    } else {
        z.sinh() / r
    };
    (ch, sh_over_r)
}
