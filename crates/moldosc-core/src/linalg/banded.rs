//! Banded Gaussian elimination with partial pivoting (complex), the solver
//! behind the frequency response of the discretized beam: the dynamic
//! stiffness `M s² + C s + K` of a beam with position-ordered unknowns has a
//! bandwidth of a few entries, so each frequency costs O(n) instead of O(n³).

use num_complex::Complex64;

use crate::error::{Error, Result};

/// A square band matrix with room for the fill-in of row pivoting.
#[derive(Debug, Clone)]
pub struct BandedMatrix {
    n: usize,
    kl: usize,
    ku: usize,
    /// Row `i` holds columns `i − kl ..= i + kl + ku` (offset `j + kl − i`).
    data: Vec<Complex64>,
}

impl BandedMatrix {
    /// A zero matrix of order `n` with lower/upper bandwidths `kl`, `ku`.
    pub fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        Self {
            n,
            kl,
            ku,
            data: vec![Complex64::new(0.0, 0.0); n * Self::width(kl, ku)],
        }
    }

    fn width(kl: usize, ku: usize) -> usize {
        2 * kl + ku + 1
    }

    fn index(&self, i: usize, j: usize) -> usize {
        debug_assert!(j + self.kl >= i && j <= i + self.kl + self.ku);
        i * Self::width(self.kl, self.ku) + (j + self.kl - i)
    }

    /// Adds `value` at `(i, j)`, which must lie inside the declared band.
    pub fn add(&mut self, i: usize, j: usize, value: Complex64) {
        assert!(
            j + self.kl >= i && j <= i + self.ku,
            "entry ({i}, {j}) outside the band"
        );
        let k = self.index(i, j);
        self.data[k] += value;
    }

    /// Solves `A x = b` in place of `b`, consuming the matrix.
    pub fn solve(mut self, b: &mut [Complex64]) -> Result<()> {
        let n = self.n;
        assert_eq!(b.len(), n);
        let reach = self.kl + self.ku;
        for k in 0..n {
            let last_row = (k + self.kl).min(n - 1);
            let last_col = (k + reach).min(n - 1);
            let (mut p, mut best) = (k, 0.0);
            for i in k..=last_row {
                let v = self.data[self.index(i, k)].norm();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if best == 0.0 {
                return Err(Error::Singular {
                    context: "banded solve",
                    at: format!("pivot {k} of {n}"),
                });
            }
            if p != k {
                for j in k..=last_col {
                    let (a, c) = (self.index(k, j), self.index(p, j));
                    self.data.swap(a, c);
                }
                b.swap(k, p);
            }
            let pivot = self.data[self.index(k, k)];
            for i in k + 1..=last_row {
                let factor = self.data[self.index(i, k)] / pivot;
                if factor.norm() == 0.0 {
                    continue;
                }
                for j in k + 1..=last_col {
                    let upper = self.data[self.index(k, j)];
                    let idx = self.index(i, j);
                    self.data[idx] -= factor * upper;
                }
                let bk = b[k];
                b[i] -= factor * bk;
            }
        }
        for k in (0..n).rev() {
            let last_col = (k + reach).min(n - 1);
            let solved: Complex64 = (k + 1..=last_col).map(|j| self.data[self.index(k, j)] * b[j]).sum();
            b[k] = (b[k] - solved) / self.data[self.index(k, k)];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pentadiagonal system whose leading entries force row swaps.
    #[test]
    fn matches_the_dense_solution_with_pivoting() {
        let n = 9;
        let (kl, ku) = (2, 1);
        let entry = |i: usize, j: usize| -> Complex64 {
            let d = (i as f64 - j as f64).abs();
            let base = if i == j { 0.01 } else { 1.0 + 0.3 * d };
            Complex64::new(base + 0.1 * (i * 7 + j * 3) as f64 % 1.3, 0.2 * j as f64 - 0.1 * i as f64)
        };
        let mut band = BandedMatrix::zeros(n, kl, ku);
        let mut dense = nalgebra::DMatrix::<Complex64>::zeros(n, n);
        for i in 0..n {
            for j in i.saturating_sub(kl)..=(i + ku).min(n - 1) {
                band.add(i, j, entry(i, j));
                dense[(i, j)] = entry(i, j);
            }
        }
        let rhs: Vec<Complex64> = (0..n).map(|i| Complex64::new(1.0 + i as f64, -0.5)).collect();
        let mut x = rhs.clone();
        band.solve(&mut x).unwrap();
        let expected = dense.lu().solve(&nalgebra::DVector::from_vec(rhs)).unwrap();
        for i in 0..n {
            assert!((x[i] - expected[i]).norm() < 1e-10 * expected.norm(), "row {i}");
        }
    }
}
