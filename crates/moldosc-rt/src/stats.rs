//! Lateness of the real-time steps: a log-spaced histogram, so percentiles
//! of millions of steps cost a fixed 1 kB.

/// Bins per decade, and the decades covered: 0.1 µs to 10 s.
const PER_DECADE: usize = 20;
const LOWEST: f64 = 1e-7;
const DECADES: usize = 8;
const BINS: usize = PER_DECADE * DECADES + 2;

#[derive(Debug, Clone, PartialEq)]
pub struct LatenessHistogram {
    counts: Vec<u64>,
    total: u64,
    worst: f64,
    sum: f64,
}

impl Default for LatenessHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; BINS],
            total: 0,
            worst: 0.0,
            sum: 0.0,
        }
    }
}

impl LatenessHistogram {
    fn bin(x: f64) -> usize {
        if x < LOWEST {
            0
        } else {
            (1 + ((x / LOWEST).log10() * PER_DECADE as f64) as usize).min(BINS - 1)
        }
    }

    /// Upper edge of bin `i` \[s\].
    fn edge(i: usize) -> f64 {
        LOWEST * 10f64.powf(i as f64 / PER_DECADE as f64)
    }

    /// Records one lateness \[s\] (≥ 0).
    pub fn add(&mut self, x: f64) {
        self.counts[Self::bin(x)] += 1;
        self.total += 1;
        self.worst = self.worst.max(x);
        self.sum += x;
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    pub fn worst(&self) -> f64 {
        self.worst
    }

    pub fn mean(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.sum / self.total as f64
        }
    }

    /// The `q`-quantile (0…1), as the upper edge of its bin (≤ 12 % high), capped at the worst.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let target = (q.clamp(0.0, 1.0) * self.total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= target {
                return Self::edge(i).min(self.worst);
            }
        }
        self.worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_bracket_the_data() {
        let mut h = LatenessHistogram::default();
        for i in 0..1000 {
            h.add(1e-5 * (1.0 + i as f64 / 1000.0));
        }
        h.add(3e-3);
        assert_eq!(h.count(), 1001);
        assert_eq!(h.worst(), 3e-3);
        let median = h.quantile(0.5);
        assert!((1.5e-5..=1.5e-5 * 1.13).contains(&median), "{median}");
        assert_eq!(h.quantile(1.0), 3e-3);
        assert!(h.quantile(0.999) <= 2.0e-5 * 1.13);
    }
}
