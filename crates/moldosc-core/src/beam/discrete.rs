//! The second-order form shared by the discretized beams, and what can be
//! computed from it without knowing the scheme: frequency response (banded
//! solve per frequency), static response and the first-order state space.

use num_complex::Complex64;

use super::analytic::BeamResponse;
use super::FdScheme;
use crate::error::{Error, Result};
use crate::linalg::{BandedMatrix, Triplets};
use crate::params::BeamParams;

/// Which half beam an unknown belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Piston side, `x ∈ [−l, 0]`.
    Left,
    /// Pivot node shared by both halves (`x = 0`).
    Pivot,
    /// Mold side, `x ∈ [0, l]`.
    Right,
}

/// Which field an unknown samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DofField {
    /// Transverse displacement `y` \[m\].
    Displacement,
    /// Bending angle `ψ` \[rad\].
    Angle,
}

/// One unknown of a discretized beam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dof {
    pub side: Side,
    pub field: DofField,
    /// Position along the beam, `−l` (piston end) to `+l` (mold end) \[m\].
    pub x: f64,
}

/// First-order model `Ẋ = A X + B u`, `y = C X + D u` with `X = [q, q̇]`,
/// inputs `u = [x_p (m), g (m/s²)]` and outputs `y = [x_m (m), ẋ_m (m/s), F_b (N)]`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: Triplets,
    pub b: Triplets,
    pub c: Triplets,
    pub d: Triplets,
}

/// Static solution of a discretized beam.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticResponse {
    /// All unknowns \[m or rad\].
    pub q: Vec<f64>,
    /// Mold position \[m\].
    pub mold: f64,
    /// Force of the beam on the piston \[N\].
    pub piston_force: f64,
}

/// A finite-difference beam in second-order form.
#[derive(Debug, Clone)]
pub struct DiscreteBeam {
    pub(crate) params: BeamParams,
    pub(crate) scheme: FdScheme,
    pub(crate) n: usize,
    pub(crate) dofs: Vec<Dof>,
    pub(crate) mass: Vec<f64>,
    pub(crate) damping: Vec<f64>,
    pub(crate) stiffness: Triplets,
    pub(crate) load_piston: Vec<f64>,
    pub(crate) load_gravity: Vec<f64>,
    pub(crate) mold_dof: usize,
    pub(crate) force_output: Vec<(usize, f64)>,
    pub(crate) force_feedthrough: f64,
    /// Beam mass carried by the prescribed piston-end node \[kg\]; a coupled
    /// plant adds it to the piston so no mass is lost.
    pub(crate) piston_end_mass: f64,
}

impl DiscreteBeam {
    pub fn params(&self) -> &BeamParams {
        &self.params
    }
    pub fn scheme(&self) -> FdScheme {
        self.scheme
    }
    /// Cells per half beam.
    pub fn cells(&self) -> usize {
        self.n
    }
    pub fn dofs(&self) -> &[Dof] {
        &self.dofs
    }
    /// Diagonal of the mass matrix \[kg, kg·m or kg/m per scheme\].
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }
    pub fn damping(&self) -> &[f64] {
        &self.damping
    }
    pub fn stiffness(&self) -> &Triplets {
        &self.stiffness
    }
    pub fn load_piston(&self) -> &[f64] {
        &self.load_piston
    }
    pub fn load_gravity(&self) -> &[f64] {
        &self.load_gravity
    }
    pub fn mold_dof(&self) -> usize {
        self.mold_dof
    }
    pub fn piston_end_mass(&self) -> f64 {
        self.piston_end_mass
    }

    fn piston_force(&self, q: &[Complex64], x_p: Complex64) -> Complex64 {
        self.force_output
            .iter()
            .map(|&(k, c)| c * q[k])
            .sum::<Complex64>()
            + self.force_feedthrough * x_p
    }

    /// Solves `(M s² + C s + K) q = rhs` by banded elimination.
    fn solve_dynamic(&self, s: Complex64, rhs: &mut [Complex64]) -> Result<()> {
        self.solve_dynamic_with(s, &[], rhs)
    }

    /// As [`Self::solve_dynamic`] with `extra` `(i, k_ii)` added to the stiffness's diagonal.
    fn solve_dynamic_with(&self, s: Complex64, extra: &[(usize, f64)], rhs: &mut [Complex64]) -> Result<()> {
        let n = self.dofs.len();
        let (kl, ku) = self.stiffness.bandwidths();
        let mut band = BandedMatrix::zeros(n, kl, ku);
        for &(i, j, v) in &self.stiffness.entries {
            band.add(i, j, Complex64::new(v, 0.0));
        }
        for &(i, v) in extra {
            band.add(i, i, Complex64::new(v, 0.0));
        }
        for i in 0..n {
            band.add(i, i, self.mass[i] * s * s + self.damping[i] * s);
        }
        band.solve(rhs).map_err(|_| Error::Singular {
            context: "discretized beam dynamic stiffness",
            at: format!("s = {s}"),
        })
    }

    /// Response to a unit piston motion at the complex frequency `s` \[rad/s\].
    pub fn response(&self, s: Complex64) -> Result<BeamResponse> {
        if !(s.re.is_finite() && s.im.is_finite()) {
            return Err(Error::argument("s", s, "finite"));
        }
        let mut q: Vec<Complex64> = self.load_piston.iter().map(|&v| Complex64::new(v, 0.0)).collect();
        self.solve_dynamic(s, &mut q)?;
        let one = Complex64::new(1.0, 0.0);
        Ok(BeamResponse {
            mold: q[self.mold_dof],
            piston_force: self.piston_force(&q, one),
        })
    }

    /// Static deflection for a held piston position `x_p` \[m\] under gravity `g` \[m/s²\].
    pub fn static_response(&self, x_p: f64, gravity: f64) -> Result<StaticResponse> {
        let mut q: Vec<Complex64> = self
            .load_piston
            .iter()
            .zip(&self.load_gravity)
            .map(|(&p, &g)| Complex64::new(p * x_p + g * gravity, 0.0))
            .collect();
        self.solve_dynamic(Complex64::new(0.0, 0.0), &mut q)?;
        let real: Vec<f64> = q.iter().map(|z| z.re).collect();
        Ok(StaticResponse {
            mold: real[self.mold_dof],
            piston_force: self.piston_force(&q, Complex64::new(x_p, 0.0)).re,
            q: real,
        })
    }

    /// [`Self::static_response`] with springs `(i, k)` to ground added at
    /// unknowns `i` and the loads `load` \[N\] on the unknowns (force elements).
    pub(crate) fn static_response_loaded(
        &self,
        x_p: f64,
        gravity: f64,
        springs: &[(usize, f64)],
        load: &[f64],
    ) -> Result<StaticResponse> {
        let mut q: Vec<Complex64> = (0..self.dofs.len())
            .map(|i| Complex64::new(self.load_piston[i] * x_p + self.load_gravity[i] * gravity + load[i], 0.0))
            .collect();
        self.solve_dynamic_with(Complex64::new(0.0, 0.0), springs, &mut q)?;
        let real: Vec<f64> = q.iter().map(|z| z.re).collect();
        Ok(StaticResponse {
            mold: real[self.mold_dof],
            piston_force: self.piston_force(&q, Complex64::new(x_p, 0.0)).re,
            q: real,
        })
    }

    /// The first-order state-space model (see [`StateSpace`]).
    pub fn state_space(&self) -> StateSpace {
        let n = self.dofs.len();
        let mut a = Triplets::new(2 * n, 2 * n);
        for i in 0..n {
            a.add(i, n + i, 1.0);
            a.add(n + i, n + i, -self.damping[i] / self.mass[i]);
        }
        for &(i, j, v) in &self.stiffness.entries {
            a.add(n + i, j, -v / self.mass[i]);
        }
        let mut b = Triplets::new(2 * n, 2);
        for i in 0..n {
            b.add(n + i, 0, self.load_piston[i] / self.mass[i]);
            b.add(n + i, 1, self.load_gravity[i] / self.mass[i]);
        }
        let mut c = Triplets::new(3, 2 * n);
        c.add(0, self.mold_dof, 1.0);
        c.add(1, n + self.mold_dof, 1.0);
        for &(k, v) in &self.force_output {
            c.add(2, k, v);
        }
        let mut d = Triplets::new(3, 2);
        d.add(2, 0, self.force_feedthrough);
        StateSpace { a, b, c, d }
    }
}
