//! Coordinate-format sparse matrices, the exchange format of the models.

/// A sparse matrix as `(row, column, value)` entries; duplicates add up.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Triplets {
    pub rows: usize,
    pub cols: usize,
    pub entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    pub fn new(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            entries: Vec::new(),
        }
    }

    /// Adds `value` at `(row, col)`; zero values are skipped.
    pub fn add(&mut self, row: usize, col: usize, value: f64) {
        debug_assert!(row < self.rows && col < self.cols);
        if value != 0.0 {
            self.entries.push((row, col, value));
        }
    }

    /// Lower and upper bandwidth `(kl, ku)` of the pattern.
    pub fn bandwidths(&self) -> (usize, usize) {
        self.entries.iter().fold((0, 0), |(kl, ku), &(i, j, _)| {
            if i > j {
                (kl.max(i - j), ku)
            } else {
                (kl, ku.max(j - i))
            }
        })
    }

    /// `y = A x`.
    pub fn mul_vec(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; self.rows];
        for &(i, j, v) in &self.entries {
            y[i] += v * x[j];
        }
        y
    }

    /// Dense row-major copy, for small matrices and tests.
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; self.cols]; self.rows];
        for &(i, j, v) in &self.entries {
            d[i][j] += v;
        }
        d
    }
}

/// Compressed sparse rows, duplicates merged: the layout of hot loops.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Csr {
    pub rows: usize,
    pub cols: usize,
    /// `row_start[i]..row_start[i + 1]` indexes row `i` in `cols_of` and `values`.
    pub row_start: Vec<usize>,
    pub cols_of: Vec<usize>,
    pub values: Vec<f64>,
}

impl Csr {
    /// Converts `t`, scaling row `i` by `row_scale[i]`.
    pub fn from_triplets_scaled(t: &Triplets, row_scale: &[f64]) -> Self {
        let mut entries = t.entries.clone();
        entries.sort_by_key(|&(i, j, _)| (i, j));
        let mut out = Csr {
            rows: t.rows,
            cols: t.cols,
            row_start: vec![0; t.rows + 1],
            cols_of: Vec::with_capacity(entries.len()),
            values: Vec::with_capacity(entries.len()),
        };
        let mut last = None;
        for (i, j, v) in entries {
            if last == Some((i, j)) {
                *out.values.last_mut().expect("an entry was pushed") += v * row_scale[i];
            } else {
                out.cols_of.push(j);
                out.values.push(v * row_scale[i]);
                out.row_start[i + 1] = out.values.len();
                last = Some((i, j));
            }
        }
        for i in 0..t.rows {
            out.row_start[i + 1] = out.row_start[i + 1].max(out.row_start[i]);
        }
        out
    }

    /// `Σ_j A_ij x_j` for row `i`.
    #[inline]
    pub fn row_dot(&self, i: usize, x: &[f64]) -> f64 {
        let range = self.row_start[i]..self.row_start[i + 1];
        self.cols_of[range.clone()].iter().zip(&self.values[range]).map(|(&j, v)| v * x[j]).sum()
    }
}
