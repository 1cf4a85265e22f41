//! Jacobians by central differences, for linearisations and reference integrators.

use nalgebra::DMatrix;

use crate::error::Result;

/// `∂f/∂x` at `x` for `f: ℝⁿ → ℝ^rows` (writing into its second argument),
/// column `j` with the step `1e-7 · max(|x_j|, floor)`: relative to the value,
/// but never below `1e-7 · floor` where the value is near zero.
pub fn central_differences(
    x: &[f64],
    rows: usize,
    floor: f64,
    mut f: impl FnMut(&[f64], &mut [f64]) -> Result<()>,
) -> Result<DMatrix<f64>> {
    let mut jac = DMatrix::zeros(rows, x.len());
    let (mut plus, mut minus) = (vec![0.0; rows], vec![0.0; rows]);
    let mut probe = x.to_vec();
    for j in 0..x.len() {
        let h = 1e-7 * x[j].abs().max(floor);
        probe[j] = x[j] + h;
        f(&probe, &mut plus)?;
        probe[j] = x[j] - h;
        f(&probe, &mut minus)?;
        probe[j] = x[j];
        for i in 0..rows {
            jac[(i, j)] = (plus[i] - minus[i]) / (2.0 * h);
        }
    }
    Ok(jac)
}
