//! The lowest modes of the mechanics, `K φ = ω² M φ` with `M` diagonal and
//! `K` symmetric, banded and positive semi-definite (the rigid rotation about
//! the pivot has `ω = 0`), by subspace iteration.
//!
//! Each sweep solves `(K + σM) Z = M X` with one banded Cholesky factor
//! (`σ > 0` makes it definite despite the rigid mode), then a Rayleigh–Ritz
//! step on `span Z`. A Ritz pair converges at the rate `(ω_i² + σ)/(ω_b² + σ)`
//! per sweep, `b` the block size; the block grows until it holds every mode
//! below the cut-off plus guard vectors. The cost is linear in the number of
//! unknowns, which keeps the set-up of a fine beam well under a second.

use nalgebra::{DMatrix, SymmetricEigen};
use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::linalg::BandedCholesky;

/// Mass-normalised modes below a cut-off and the static correction of the rest.
#[derive(Debug, Clone)]
pub struct ModalBasis {
    /// `ω_k²` of the kept modes, ascending \[1/s²\].
    pub omega2: Vec<f64>,
    /// The kept modes, one column each, `Φᵀ M Φ = I`.
    pub modes: DMatrix<f64>,
    /// `Σ_dropped φ_k φ_k[p] / ω_k²`: the dropped modes' static response to a
    /// unit force at unknown `p` \[m/N\].
    pub flexibility: Vec<f64>,
}

/// Guard vectors beyond the last mode below the cut-off.
const GUARD: usize = 6;
/// Relative change of every kept Ritz value between sweeps at convergence.
const TOLERANCE: f64 = 1e-13;
const MAX_SWEEPS: usize = 200;

/// Makes the columns of `z` orthonormal in the `M` inner product (modified
/// Gram–Schmidt, twice for accuracy).
fn m_orthonormalize(z: &mut DMatrix<f64>, mass: &[f64]) -> Result<()> {
    let (n, b) = z.shape();
    for _ in 0..2 {
        for c in 0..b {
            for p in 0..c {
                let dot: f64 = (0..n).map(|i| mass[i] * z[(i, p)] * z[(i, c)]).sum();
                for i in 0..n {
                    z[(i, c)] -= dot * z[(i, p)];
                }
            }
            let norm = (0..n).map(|i| mass[i] * z[(i, c)] * z[(i, c)]).sum::<f64>().sqrt();
            if !(norm > 0.0 && norm.is_finite()) {
                return Err(Error::Singular { context: "subspace iteration (the block lost rank)", at: format!("column {c}") });
            }
            for i in 0..n {
                z[(i, c)] /= norm;
            }
        }
    }
    Ok(())
}

/// Symmetric sparse stiffness by entries `(i, j) → K_ij`.
pub type Entries = BTreeMap<(usize, usize), f64>;

fn matvec(k: &Entries, x: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    for (&(i, j), &v) in k {
        out[i] += v * x[j];
    }
}

/// Modes of `(K, M)` with `ω < cutoff` \[rad/s\]; the static correction is
/// for a force at unknown `loaded`. `shift` is `σ` \[1/s²\].
pub fn lowest_modes(mass: &[f64], k: &Entries, cutoff: f64, loaded: usize, shift: f64) -> Result<ModalBasis> {
    lowest_modes_loaded(mass, k, cutoff, loaded, &[], shift).map(|(basis, _)| basis)
}

/// [`lowest_modes`], and the static corrections for unit forces at each of
/// the unknowns `also` as well (`Σ_dropped φ_k φ_k[j] / ω_k²` for each `j`).
pub fn lowest_modes_loaded(
    mass: &[f64],
    k: &Entries,
    cutoff: f64,
    loaded: usize,
    also: &[usize],
    shift: f64,
) -> Result<(ModalBasis, Vec<Vec<f64>>)> {
    let n = mass.len();
    let bandwidth = k.keys().map(|&(i, j)| i.abs_diff(j)).max().unwrap_or(0);
    let shifted = |i: usize, j: usize| k.get(&(i, j)).copied().unwrap_or(0.0) + if i == j { shift * mass[i] } else { 0.0 };
    let factor = BandedCholesky::new(n, bandwidth, shifted)?;
    let mut block = 8usize.min(n);
    let mut x = DMatrix::from_fn(n, block, |i, c| ((i + 1) as f64 * (c + 1) as f64 * 0.618_034).sin());
    let mut previous: Vec<f64> = Vec::new();
    let cut2 = cutoff * cutoff;
    for _ in 0..MAX_SWEEPS {
        // Z = (K + σM)⁻¹ M X.
        let mut z = DMatrix::zeros(n, block);
        for c in 0..block {
            let mut col: Vec<f64> = (0..n).map(|i| mass[i] * x[(i, c)]).collect();
            factor.solve(&mut col);
            z.column_mut(c).copy_from_slice(&col);
        }
        m_orthonormalize(&mut z, mass)?;
        // Rayleigh–Ritz on span Z (M-orthonormal, so the reduced mass is I).
        let mut kz = DMatrix::zeros(n, block);
        let mut buf = vec![0.0; n];
        for c in 0..block {
            matvec(k, z.column(c).as_slice(), &mut buf);
            kz.column_mut(c).copy_from_slice(&buf);
        }
        let kr = z.transpose() * &kz;
        let reduced = 0.5 * (&kr + kr.transpose());
        let eig = SymmetricEigen::new(reduced);
        let mut order: Vec<usize> = (0..block).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let ritz: Vec<f64> = order.iter().map(|&c| eig.eigenvalues[c]).collect();
        let q = DMatrix::from_fn(block, block, |r, c| eig.eigenvectors[(r, order[c])]);
        x = &z * q;
        let below = ritz.iter().filter(|&&w| w < cut2).count();
        if below + GUARD > block && block < n {
            // Not enough room: grow the block and keep iterating.
            let grown = (2 * block).min(n);
            let mut bigger = DMatrix::from_fn(n, grown, |i, c| ((i + 1) as f64 * (c + 1) as f64 * 0.618_034).sin());
            bigger.columns_mut(0, block).copy_from(&x);
            x = bigger;
            block = grown;
            previous.clear();
            continue;
        }
        let scale = ritz.iter().take(below + 1).fold(1.0f64, |a, w| a.max(w.abs()));
        let converged = previous.len() == ritz.len()
            && (0..(below + 1).min(block)).all(|c| (ritz[c] - previous[c]).abs() <= TOLERANCE * scale.max(ritz[c].abs()));
        previous = ritz;
        if converged {
            let kept = below.max(1);
            let modes = x.columns(0, kept).into_owned();
            let omega2: Vec<f64> = previous[..kept].iter().map(|w| w.max(0.0)).collect();
            let correction = |loaded: usize| {
                // Dropped modes' static response Σ φφ_p/ω² = Σ φφ_p/(ω²+σ) · (1 + σ/(ω²+σ) + …):
                // two terms of that series from G = (K + σM)⁻¹, G e_p and G M G e_p, minus the kept part.
                let mut first = vec![0.0; n];
                first[loaded] = 1.0;
                factor.solve(&mut first);
                let mut second: Vec<f64> = (0..n).map(|i| mass[i] * first[i]).collect();
                factor.solve(&mut second);
                let mut flexibility: Vec<f64> = (0..n).map(|i| first[i] + shift * second[i]).collect();
                for c in 0..kept {
                    let d = omega2[c] + shift;
                    let w = modes[(loaded, c)] * (1.0 / d + shift / (d * d));
                    for (i, f) in flexibility.iter_mut().enumerate() {
                        *f -= modes[(i, c)] * w;
                    }
                }
                flexibility
            };
            let flexibility = correction(loaded);
            let others = also.iter().map(|&j| correction(j)).collect();
            return Ok((ModalBasis { omega2, modes, flexibility }, others));
        }
    }
    Err(Error::Singular {
        context: "subspace iteration did not converge",
        at: format!("{MAX_SWEEPS} sweeps, block size {block}"),
    })
}
