//! Cholesky factorisation of a symmetric positive-definite banded matrix.

use crate::error::{Error, Result};

/// `A = L Lᵀ` for a symmetric matrix with `bandwidth` off-diagonals, stored
/// by rows of `L`: entry `(i, j)`, `i − bandwidth ≤ j ≤ i`, at `i·(b+1) + (j − i + b)`.
#[derive(Debug, Clone)]
pub struct BandedCholesky {
    n: usize,
    bandwidth: usize,
    factor: Vec<f64>,
}

impl BandedCholesky {
    /// Factors the matrix whose lower band `entry(i, j)` returns (`j ≤ i`).
    pub fn new(n: usize, bandwidth: usize, entry: impl Fn(usize, usize) -> f64) -> Result<Self> {
        let w = bandwidth + 1;
        let mut l = vec![0.0; n * w];
        let at = |i: usize, j: usize| i * w + (j + bandwidth - i);
        for i in 0..n {
            let first = i.saturating_sub(bandwidth);
            for j in first..=i {
                let mut sum = entry(i, j);
                for k in first.max(j.saturating_sub(bandwidth))..j {
                    sum -= l[at(i, k)] * l[at(j, k)];
                }
                if i == j {
                    if !(sum > 0.0) {
                        return Err(Error::Singular {
                            context: "banded Cholesky (matrix not positive definite)",
                            at: format!("row {i}"),
                        });
                    }
                    l[at(i, i)] = sum.sqrt();
                } else {
                    l[at(i, j)] = sum / l[at(j, j)];
                }
            }
        }
        Ok(Self { n, bandwidth, factor: l })
    }

    /// Solves `A x = b` in place.
    pub fn solve(&self, b: &mut [f64]) {
        let (n, bw, w) = (self.n, self.bandwidth, self.bandwidth + 1);
        let at = |i: usize, j: usize| i * w + (j + bw - i);
        for i in 0..n {
            let first = i.saturating_sub(bw);
            let sum: f64 = (first..i).map(|k| self.factor[at(i, k)] * b[k]).sum();
            b[i] = (b[i] - sum) / self.factor[at(i, i)];
        }
        for i in (0..n).rev() {
            let last = (i + bw).min(n - 1);
            let sum: f64 = (i + 1..=last).map(|k| self.factor[at(k, i)] * b[k]).sum();
            b[i] = (b[i] - sum) / self.factor[at(i, i)];
        }
    }
}
