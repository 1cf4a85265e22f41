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
//! The matrix functions come from one exponential of an augmented matrix
//! (`exp [[hA, I, 0], [0, 0, I], [0, 0, 0]]` holds `e^{hA}`, `φ₁`, `φ₂` in
//! its first block row), once per step size.

use nalgebra::{DMatrix, DVector};

use crate::error::Result;
use crate::reduced::ReducedPlant;

/// The ETD2RK stepper of one reduced plant and one step size.
#[derive(Debug, Clone)]
pub struct Etd2 {
    step: f64,
    propagator: DMatrix<f64>,
    /// `h φ₁(hA)` applied to the constant part of `N`.
    constant_input: DVector<f64>,
    /// Columns of `h φ₁(hA)` and `h φ₂(hA)` for the four hydraulic rows of `N`.
    phi1: DMatrix<f64>,
    phi2: DMatrix<f64>,
    predicted: DVector<f64>,
}

impl Etd2 {
    /// Global order of accuracy.
    pub const ORDER: u32 = 2;

    pub fn new(plant: &ReducedPlant, step: f64) -> Self {
        let a = plant.linear();
        let s = a.nrows();
        let mut augmented = DMatrix::zeros(3 * s, 3 * s);
        augmented.view_mut((0, 0), (s, s)).copy_from(&(a * step));
        for i in 0..s {
            augmented[(i, s + i)] = 1.0;
            augmented[(s + i, 2 * s + i)] = 1.0;
        }
        let exp = augmented.exp();
        let propagator = exp.view((0, 0), (s, s)).into_owned();
        let phi1_full = exp.view((0, s), (s, s)) * step;
        let phi2_full = exp.view((0, 2 * s), (s, s)) * step;
        let h = plant.hydraulic_offset();
        let constant_input = &phi1_full * DVector::from_column_slice(plant.constant());
        Self {
            step,
            propagator,
            constant_input,
            phi1: phi1_full.columns(h, 4).into_owned(),
            phi2: phi2_full.columns(h, 4).into_owned(),
            predicted: DVector::zeros(s),
        }
    }

    pub fn step_size(&self) -> f64 {
        self.step
    }

    /// Advances `y` by one step with the spool command `command` held.
    pub fn step(&mut self, plant: &ReducedPlant, y: &mut [f64], command: f64) -> Result<()> {
        let start = plant.hydraulic_remainder(y, command)?;
        let start_v = DVector::from_column_slice(&start);
        self.predicted.gemv(1.0, &self.propagator, &DVector::from_column_slice(y), 0.0);
        self.predicted += &self.constant_input;
        self.predicted.gemv(1.0, &self.phi1, &start_v, 1.0);
        let end = plant.hydraulic_remainder(self.predicted.as_slice(), command)?;
        let change = DVector::from_iterator(4, end.iter().zip(&start).map(|(e, s)| e - s));
        self.predicted.gemv(1.0, &self.phi2, &change, 1.0);
        y.copy_from_slice(self.predicted.as_slice());
        Ok(())
    }
}
