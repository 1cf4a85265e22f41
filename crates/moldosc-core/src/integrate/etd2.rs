//! Second-order exponential time differencing (ETD2RK of Cox and Matthews)
//! for the reduced plant `Ẏ = A Y + N(Y, u)`.
//!
//! The stiff, linear part is propagated exactly by `e^{hA}`; the non-linear
//! remainder, which is small and slow, by its value at the step start and a
//! correction from a predicted end point:
//!
//! ```text
//! a       = e^{hA} Y_n + h φ₁(hA) N(Y_n)
//! Y_{n+1} = a + h φ₂(hA) (N(a) − N(Y_n)),     φ₁(z) = (e^z − 1)/z,  φ₂(z) = (e^z − 1 − z)/z².
//! ```
//!
//! Here `N = c + N_v` with `c` constant and `N_v` non-zero in a few rows only
//! ([`Semilinear`]), so a step costs one dense product with `e^{hA}` and a
//! few column updates. The matrix functions come from one exponential of an augmented matrix
//! (`exp [[hA, I, 0], [0, 0, I], [0, 0, 0]]` holds `e^{hA}`, `φ₁`, `φ₂` in
//! its first block row), once per step size.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use crate::error::Result;

/// A system `Ẏ = A Y + c + N(Y, u)` whose non-linear part `N` is non-zero
/// only in one block of rows.
pub trait Semilinear {
    /// The linear part `A`.
    fn linear(&self) -> &DMatrix<f64>;
    /// The constant part `c`.
    fn constant(&self) -> &[f64];
    /// The rows where `N` is non-zero.
    fn varying(&self) -> Range<usize>;
    /// Writes `N(Y, u)` on those rows into `out`.
    fn remainder(&self, y: &[f64], command: f64, out: &mut [f64]) -> Result<()>;
    /// Writes `N(t, Y, u)` on those rows into `out`, for systems whose
    /// non-linear part depends on time (by default it does not).
    fn remainder_at(&self, t: f64, y: &[f64], command: f64, out: &mut [f64]) -> Result<()> {
        let _ = t;
        self.remainder(y, command, out)
    }
}

/// The ETD2RK stepper of one reduced plant and one step size.
///
/// Matrices are stored by columns in flat vectors: a step allocates nothing,
/// and its products are sums of scaled columns, which vectorise (row-wise dot
/// products would be chains of dependent additions).
#[derive(Debug, Clone)]
pub struct Etd2 {
    step: f64,
    size: usize,
    /// `e^{hA}`, column after column.
    propagator: Vec<f64>,
    /// `h φ₁(hA) c`.
    constant_input: Vec<f64>,
    /// Columns of `h φ₁(hA)` and `h φ₂(hA)` for the varying rows of `N`,
    /// one after the other.
    phi1: Vec<f64>,
    phi2: Vec<f64>,
    predicted: Vec<f64>,
    start: Vec<f64>,
    end: Vec<f64>,
}

impl Etd2 {
    /// Global order of accuracy.
    pub const ORDER: u32 = 2;

    pub fn new(system: &impl Semilinear, step: f64) -> Self {
        let a = system.linear();
        let s = a.nrows();
        let mut augmented = DMatrix::zeros(3 * s, 3 * s);
        augmented.view_mut((0, 0), (s, s)).copy_from(&(a * step));
        for i in 0..s {
            augmented[(i, s + i)] = 1.0;
            augmented[(s + i, 2 * s + i)] = 1.0;
        }
        let exp = augmented.exp();
        let varying = system.varying();
        let width = varying.len();
        let by_columns = |c0: usize, rows: usize, cols: usize, scale: f64| -> Vec<f64> {
            (0..cols).flat_map(|j| (0..rows).map(move |i| (i, j))).map(|(i, j)| scale * exp[(i, c0 + j)]).collect()
        };
        let phi1_full = exp.view((0, s), (s, s)) * step;
        let constant_input = (&phi1_full * DVector::from_column_slice(system.constant())).as_slice().to_vec();
        Self {
            step,
            size: s,
            propagator: by_columns(0, s, s, 1.0),
            constant_input,
            phi1: by_columns(s + varying.start, s, width, step),
            phi2: by_columns(2 * s + varying.start, s, width, step),
            predicted: vec![0.0; s],
            start: vec![0.0; width],
            end: vec![0.0; width],
        }
    }

    pub fn step_size(&self) -> f64 {
        self.step
    }

    /// The predicted end point `a` of the last step (where `N` was evaluated besides its start).
    pub fn predicted(&self) -> &[f64] {
        &self.predicted
    }

    /// Advances `y` by one step with the input `command` held (a system
    /// whose `N` does not depend on time; otherwise [`Self::step_at`]).
    pub fn step(&mut self, system: &impl Semilinear, y: &mut [f64], command: f64) -> Result<()> {
        self.step_at(system, 0.0, y, command)
    }

    /// Advances `y` from `t` to `t + h` \[s\] with the input `command` held.
    pub fn step_at(&mut self, system: &impl Semilinear, t: f64, y: &mut [f64], command: f64) -> Result<()> {
        let mut start = std::mem::take(&mut self.start);
        let evaluated = system.remainder_at(t, y, command, &mut start);
        self.start = start;
        evaluated?;
        self.advance(system, t, y, command)
    }

    /// As [`Self::step`], with `N(Y_n, u)` on the varying rows already known
    /// (a caller that evaluated the plant at `Y_n` anyway saves one evaluation).
    pub fn step_from(&mut self, system: &impl Semilinear, y: &mut [f64], command: f64, start: &[f64]) -> Result<()> {
        self.step_from_at(system, 0.0, y, command, start)
    }

    /// As [`Self::step_at`], with `N(t, Y_n, u)` already known.
    pub fn step_from_at(
        &mut self,
        system: &impl Semilinear,
        t: f64,
        y: &mut [f64],
        command: f64,
        start: &[f64],
    ) -> Result<()> {
        self.start.copy_from_slice(start);
        self.advance(system, t, y, command)
    }

    fn advance(&mut self, system: &impl Semilinear, t: f64, y: &mut [f64], command: f64) -> Result<()> {
        let s = self.size;
        self.predicted.copy_from_slice(&self.constant_input);
        for (column, &weight) in self.propagator.chunks_exact(s).zip(y.iter()) {
            axpy(&mut self.predicted, column, weight);
        }
        for (column, &weight) in self.phi1.chunks_exact(s).zip(&self.start) {
            axpy(&mut self.predicted, column, weight);
        }
        system.remainder_at(t + self.step, &self.predicted, command, &mut self.end)?;
        y.copy_from_slice(&self.predicted);
        for (k, column) in self.phi2.chunks_exact(s).enumerate() {
            axpy(y, column, self.end[k] - self.start[k]);
        }
        Ok(())
    }
}

/// `y += a · x`.
fn axpy(y: &mut [f64], x: &[f64], a: f64) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}
