//! The shape of one period of the oscillation (SPEC §7, non-sinusoidal
//! oscillation): the reference is `offset + amplitude · w(θ)` with the
//! oscillation phase `θ = 2π ∫ f dt`, so every shape keeps its form under
//! frequency scheduling.
//!
//! Every shape is normalised the same way: zero mean over a period and a
//! peak-to-peak of 2, so `amplitude` is half the stroke whatever the shape.
//! Every shape is continuous in position and in velocity.
//!
//! Shapes are those of the *piston* reference. The pivoted beam is a lever,
//! `x_m ≈ −x_p`: the skewed waveform's modification ratio `α` is defined on
//! the mold, the casters' convention (the mold rises for `T(1+α)/2` and falls
//! for `T(1−α)/2`, so `α > 0` shortens the downstroke and the negative strip);
//! the piston therefore rises for `T(1−α)/2`. See `docs/waveforms.md`.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use num_complex::Complex64;

use crate::error::{Error, Result};

/// Most samples a table waveform may have (one period): what a 1 MiB
/// configuration file holds at full precision.
pub const MAX_TABLE_SAMPLES: usize = 20_000;
/// Highest order a harmonic waveform may name.
pub const MAX_HARMONIC_ORDER: u32 = 1000;
/// Samples per period of the discrete Fourier transform that gives the
/// harmonics of a table shape: a cubic spline's coefficients fall as `k⁻⁴`,
/// so the aliasing error at this size is below 1e-12 of the stroke.
const FOURIER_SAMPLES: usize = 4096;
/// Harmonics of a table shape computed once, when it is made (a reference
/// changed while running asks for them again: the cache keeps that cheap).
const CACHED_ORDERS: usize = 64;
/// The fundamental must carry at least this share of the largest harmonic:
/// a shape of period `T/k` is an oscillation at `k f`, not at `f`.
pub const MIN_FUNDAMENTAL_SHARE: f64 = 0.1;
/// Control samples the fast half-stroke of a skewed waveform must span at
/// least (at the highest scheduled frequency): fewer and the sampled
/// reference no longer has the shape it names.
pub const SAMPLES_PER_FAST_STROKE: f64 = 10.0;

/// A table's wrap (its last sample back to its first) may step, and bend, at most this many times the most
/// its interior does: a table of 1.5 periods jumps (or kinks) there, one period of a smooth shape does not.
pub const WRAP_FACTOR: f64 = 3.0;

/// Largest |α| of a skewed waveform: the fast half-stroke lasts `T(1−|α|)/2`.
pub const MAX_SKEW: f64 = 0.95;

/// One term `amplitude · sin(order · θ + phase)` of a harmonic waveform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarmonicTerm {
    pub order: u32,
    /// Relative amplitude (the sum is scaled to the stroke) \[-\].
    pub amplitude: f64,
    /// \[rad\]
    pub phase: f64,
}

/// One period sampled uniformly in phase, interpolated by a periodic cubic spline.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicSpline {
    values: Vec<f64>,
    /// Second derivatives at the knots (per unit phase²).
    curvatures: Vec<f64>,
}

impl PeriodicSpline {
    fn new(values: Vec<f64>) -> Self {
        let n = values.len();
        let h = TAU / n as f64;
        let rhs: Vec<f64> =
            (0..n).map(|i| 6.0 * (values[(i + 1) % n] - 2.0 * values[i] + values[(i + n - 1) % n]) / (h * h)).collect();
        // M_{i-1} + 4 M_i + M_{i+1} = rhs_i, cyclic: strictly diagonally dominant, so Gauss-Seidel halves the
        // error at least every sweep; 80 sweeps reach rounding from any start.
        let mut m = vec![0.0; n];
        for _ in 0..80 {
            let mut change = 0.0f64;
            for i in 0..n {
                let next = (rhs[i] - m[(i + n - 1) % n] - m[(i + 1) % n]) / 4.0;
                change = change.max((next - m[i]).abs());
                m[i] = next;
            }
            if change <= 1e-16 * rhs.iter().fold(1e-300f64, |a, v| a.max(v.abs())) {
                break;
            }
        }
        Self { values, curvatures: m }
    }

    fn segment(&self, theta: f64) -> (usize, f64, f64) {
        let n = self.values.len();
        let h = TAU / n as f64;
        let u = theta.rem_euclid(TAU) / h;
        let i = (u.floor() as usize).min(n - 1);
        (i, u - i as f64, h)
    }

    /// `(s, ds/dθ)` at phase `theta`.
    fn eval(&self, theta: f64) -> (f64, f64) {
        let n = self.values.len();
        let (i, t, h) = self.segment(theta);
        let (y0, y1) = (self.values[i], self.values[(i + 1) % n]);
        let (m0, m1) = (self.curvatures[i], self.curvatures[(i + 1) % n]);
        let s = 1.0 - t;
        let value = s * y0 + t * y1 + h * h / 6.0 * ((s * s * s - s) * m0 + (t * t * t - t) * m1);
        let slope = (y1 - y0) / h + h / 6.0 * (-(3.0 * s * s - 1.0) * m0 + (3.0 * t * t - 1.0) * m1);
        (value, slope)
    }

    /// `(min, max)` of the spline: each cubic piece's ends and stationary points.
    fn extent(&self) -> (f64, f64) {
        let n = self.values.len();
        let h = TAU / n as f64;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..n {
            let (y0, y1) = (self.values[i], self.values[(i + 1) % n]);
            let (m0, m1) = (self.curvatures[i], self.curvatures[(i + 1) % n]);
            lo = lo.min(y0);
            hi = hi.max(y0);
            // ds/dt = (y1 − y0) + h²/6 (−(3(1−t)² − 1) m0 + (3t² − 1) m1) = a t² + b t + c
            let q = h * h / 6.0;
            let (a, b, c) = (3.0 * q * (m1 - m0), 6.0 * q * m0, (y1 - y0) + q * (-2.0 * m0 - m1));
            let mut roots = Vec::with_capacity(2);
            if a.abs() > 1e-300 {
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    roots.push((-b + disc.sqrt()) / (2.0 * a));
                    roots.push((-b - disc.sqrt()) / (2.0 * a));
                }
            } else if b.abs() > 1e-300 {
                roots.push(-c / b);
            }
            for t in roots.into_iter().filter(|t| (0.0..=1.0).contains(t)) {
                let (v, _) = self.eval((i as f64 + t) * h);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        (lo, hi)
    }

    pub fn samples(&self) -> &[f64] {
        &self.values
    }
}

/// The shape of one period (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub enum Waveform {
    /// `sin θ`.
    Sinusoidal,
    /// Piecewise sinusoidal with the modification ratio `alpha` (defined on the mold).
    Skewed { alpha: f64 },
    /// `scale · Σ a_k sin(kθ + φ_k)`.
    Harmonics { terms: Vec<HarmonicTerm>, scale: f64 },
    /// `scale · (s(θ) − mean)` of a periodic spline `s` (and its harmonics up to [`CACHED_ORDERS`]).
    Table { spline: PeriodicSpline, mean: f64, scale: f64, harmonics: Vec<Complex64> },
}

/// A shape's parameter out of its range, named by its key in the run specification.
/// Refuses a table that is not one period: the step or the bend where it wraps (last sample → first) more than
/// [`WRAP_FACTOR`] times the largest inside it.
fn check_wrap(samples: &[f64]) -> Result<()> {
    let n = samples.len();
    let at = |i: usize| samples[i % n];
    let step = |i: usize| at(i + 1) - at(i);
    let bend = |i: usize| at(i + 1) - 2.0 * at(i) + at(i + n - 1);
    let inner_step = (0..n - 1).fold(0.0f64, |a, i| a.max(step(i).abs()));
    let inner_bend = (1..n - 1).fold(0.0f64, |a, i| a.max(bend(i).abs()));
    let (wrap_step, wrap_bend) = (step(n - 1), bend(0).abs().max(bend(n - 1).abs()));
    let one_period = "one period (the last sample one step before the first again): a step or bend where it wraps at \
                      most 3 × the largest between neighbours inside";
    if wrap_step.abs() > WRAP_FACTOR * inner_step {
        return Err(refuse(
            "samples",
            format!(
                "a table that jumps by {:.4} where it wraps (last {:.4} to first {:.4}; at most {:.4} between \
                 neighbours inside)",
                wrap_step.abs(),
                at(n - 1),
                at(0),
                inner_step
            ),
            one_period,
        ));
    }
    if wrap_bend > WRAP_FACTOR * inner_bend {
        return Err(refuse(
            "samples",
            format!(
                "a table that kinks where it wraps (second difference {wrap_bend:.4} there, at most {inner_bend:.4} \
                 inside: its slope at the end is not its slope at the start)"
            ),
            one_period,
        ));
    }
    Ok(())
}

fn refuse(what: &str, value: impl std::fmt::Display, allowed: &str) -> Error {
    Error::Spec { key: format!("reference.waveform.{what}"), message: format!("{value}: must be {allowed}") }
}

impl Waveform {
    pub fn skewed(alpha: f64) -> Result<Self> {
        if !(alpha.abs() <= MAX_SKEW) {
            return Err(refuse("alpha", alpha, "within [-0.95, 0.95] (|α| → 1 makes one half-stroke instantaneous)"));
        }
        Ok(Waveform::Skewed { alpha })
    }

    pub fn harmonics(terms: Vec<HarmonicTerm>) -> Result<Self> {
        if terms.is_empty() {
            return Err(refuse("terms", "[]", "at least one (order, amplitude, phase) term"));
        }
        for (i, t) in terms.iter().enumerate() {
            if !(1..=MAX_HARMONIC_ORDER).contains(&t.order) {
                return Err(refuse(&format!("terms[{i}].order"), t.order, "a whole number in 1..=1000"));
            }
            if !(t.amplitude.is_finite() && t.amplitude >= 0.0) {
                return Err(refuse(&format!("terms[{i}].amplitude"), t.amplitude, "finite and >= 0"));
            }
            if !t.phase.is_finite() {
                return Err(refuse(&format!("terms[{i}].phase"), t.phase, "finite"));
            }
            if let Some(j) = terms[..i].iter().position(|u| u.order == t.order) {
                return Err(refuse(&format!("terms[{i}].order"), t.order, &format!("not the order of terms[{j}] again")));
            }
        }
        // Amplitudes relative to the largest first: a sum near the float limit (or below its smallest normal)
        // keeps its shape.
        let largest = terms.iter().fold(0.0f64, |a, t| a.max(t.amplitude));
        if largest == 0.0 {
            return Err(refuse("terms", "all amplitudes 0", "at least one amplitude > 0"));
        }
        let terms = terms.into_iter().map(|t| HarmonicTerm { amplitude: t.amplitude / largest, ..t }).collect();
        let raw = Waveform::Harmonics { terms, scale: 1.0 };
        let top = raw.highest_order();
        // Extremes of a trigonometric polynomial of degree `top`: on a grid 32 points per shortest period,
        // refined by Newton steps on the slope.
        let grid = (32 * top as usize).max(1024);
        let (lo, hi) = extremes(&raw, grid);
        let span = hi - lo;
        if !(span > 1e-12) {
            return Err(refuse("terms", "all amplitudes 0", "at least one amplitude > 0"));
        }
        let Waveform::Harmonics { terms, .. } = raw else { unreachable!() };
        let shape = Waveform::Harmonics { terms, scale: 2.0 / span };
        shape.check_fundamental()?;
        Ok(shape)
    }

    pub fn table(samples: Vec<f64>) -> Result<Self> {
        if !(4..=MAX_TABLE_SAMPLES).contains(&samples.len()) {
            return Err(refuse("samples", format!("{} values", samples.len()), "4 to 20000 values over one period"));
        }
        if let Some(i) = samples.iter().position(|v| !v.is_finite()) {
            return Err(refuse(&format!("samples[{i}]"), samples[i], "finite"));
        }
        // Scaled to at most 1 first: the spline's arithmetic stays far from overflow whatever the units.
        let size = samples.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if size == 0.0 {
            return Err(refuse("samples", "a constant", "values that vary over the period"));
        }
        check_wrap(&samples)?;
        let spline = PeriodicSpline::new(samples.iter().map(|v| v / size).collect());
        let (lo, hi) = spline.extent();
        if !(hi - lo > 1e-9) {
            return Err(refuse("samples", "a constant", "values that vary over the period"));
        }
        // The mean of a periodic cubic spline on a uniform grid is the samples' mean (its curvatures sum to 0).
        let mean = spline.values.iter().sum::<f64>() / spline.values.len() as f64;
        let mut table = Waveform::Table { spline, mean, scale: 2.0 / (hi - lo), harmonics: Vec::new() };
        let harmonics = table.dft(CACHED_ORDERS);
        if let Waveform::Table { harmonics: cache, .. } = &mut table {
            *cache = harmonics;
        }
        table.check_fundamental()?;
        Ok(table)
    }

    /// Refuses a shape whose fundamental is below [`MIN_FUNDAMENTAL_SHARE`] of its largest harmonic.
    fn check_fundamental(&self) -> Result<()> {
        let p = self.harmonics_up_to(CACHED_ORDERS);
        let largest = p[1..].iter().fold(0.0f64, |a, z| a.max(z.norm()));
        let (k, _) = p.iter().enumerate().skip(1).fold((1, 0.0), |best, (k, z)| if z.norm() > best.1 { (k, z.norm()) } else { best });
        if p[1].norm() < MIN_FUNDAMENTAL_SHARE * largest {
            let what = if matches!(self, Waveform::Table { .. }) { "samples" } else { "terms" };
            return Err(refuse(
                what,
                format!("a shape whose fundamental is {:.3} of its largest harmonic (order {k})", p[1].norm() / largest),
                "a fundamental of at least 0.1 of it: a shape of period T/k is an oscillation at k times the \
                 frequency; give that frequency",
            ));
        }
        Ok(())
    }
    /// The sampled reference must carry its shape at `top_hz`, sampled at
    /// `rate_hz`: every harmonic of a harmonic shape below the Nyquist
    /// frequency, a skewed shape's fast half-stroke over
    /// [`SAMPLES_PER_FAST_STROKE`] samples.
    pub fn check_sampling(&self, top_hz: f64, rate_hz: f64) -> Result<()> {
        let nyquist = 0.5 * rate_hz;
        match self {
            Waveform::Harmonics { terms, .. } => {
                for (i, t) in terms.iter().enumerate() {
                    let f = f64::from(t.order) * top_hz;
                    if t.amplitude > 0.0 && f >= nyquist {
                        return Err(refuse(
                            &format!("terms[{i}].order"),
                            t.order,
                            &format!("an order whose frequency at the reference's {top_hz} Hz ({f} Hz) is below the \
                                      Nyquist frequency {nyquist} Hz of controller.rate_hz"),
                        ));
                    }
                }
            }
            Waveform::Skewed { alpha } => {
                let fast = (1.0 - alpha.abs()) / (2.0 * top_hz);
                if fast * rate_hz < SAMPLES_PER_FAST_STROKE {
                    return Err(refuse(
                        "alpha",
                        alpha,
                        &format!(
                            "such that the fast half-stroke spans at least {SAMPLES_PER_FAST_STROKE} control samples \
                             (it lasts {fast:.4} s at {top_hz} Hz, {:.1} samples; a smaller |alpha|, a lower frequency \
                             or a higher controller.rate_hz)",
                            fast * rate_hz
                        ),
                    ));
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// The registry name of the shape.
    pub fn kind(&self) -> &'static str {
        match self {
            Waveform::Sinusoidal => "sinusoidal",
            Waveform::Skewed { .. } => "skewed",
            Waveform::Harmonics { .. } => "harmonics",
            Waveform::Table { .. } => "table",
        }
    }

    /// `(w, dw/dθ)` at phase `theta`.
    pub fn eval(&self, theta: f64) -> (f64, f64) {
        match self {
            Waveform::Sinusoidal => (theta.sin(), theta.cos()),
            Waveform::Skewed { alpha } => {
                // The piston rises over a phase π(1−α) centred on θ = 0 and falls over π(1+α).
                let (rise, fall) = (1.0 - alpha, 1.0 + alpha);
                let top = FRAC_PI_2 * rise;
                let phi = (theta + top).rem_euclid(TAU) - top;
                if phi < top {
                    ((phi / rise).sin(), (phi / rise).cos() / rise)
                } else {
                    let u = (phi - top) / fall;
                    (u.cos(), -u.sin() / fall)
                }
            }
            Waveform::Harmonics { terms, scale } => {
                let (mut v, mut d) = (0.0, 0.0);
                for t in terms {
                    let k = f64::from(t.order);
                    let (s, c) = (k * theta + t.phase).sin_cos();
                    v += t.amplitude * s;
                    d += t.amplitude * k * c;
                }
                (scale * v, scale * d)
            }
            Waveform::Table { spline, mean, scale, .. } => {
                let (v, d) = spline.eval(theta);
                (scale * (v - mean), scale * d)
            }
        }
    }

    pub fn value(&self, theta: f64) -> f64 {
        self.eval(theta).0
    }

    /// The phase of the piston's top dead centre in `[0, 2π)` (where `w` is largest).
    pub fn top_phase(&self) -> f64 {
        match self {
            Waveform::Sinusoidal => FRAC_PI_2,
            Waveform::Skewed { alpha } => FRAC_PI_2 * (1.0 - alpha),
            _ => {
                let n = FOURIER_SAMPLES;
                (0..n).map(|i| TAU * i as f64 / n as f64).fold((0.0, f64::NEG_INFINITY), |best, th| {
                    let v = self.value(th);
                    if v > best.1 {
                        (th, v)
                    } else {
                        best
                    }
                }).0
            }
        }
    }

    /// `(min w, max w)`; their difference is 2.
    pub fn extent(&self) -> (f64, f64) {
        match self {
            Waveform::Sinusoidal | Waveform::Skewed { .. } => (-1.0, 1.0),
            Waveform::Harmonics { terms, .. } => {
                let top = terms.iter().map(|t| t.order).max().unwrap_or(1);
                extremes(self, (32 * top as usize).max(1024))
            }
            Waveform::Table { spline, mean, scale, .. } => {
                let (lo, hi) = spline.extent();
                (scale * (lo - mean), scale * (hi - mean))
            }
        }
    }

    /// The highest harmonic with content (`usize::MAX`-like for shapes with every harmonic: 0 means "all").
    fn highest_order(&self) -> u32 {
        match self {
            Waveform::Sinusoidal => 1,
            Waveform::Harmonics { terms, .. } => terms.iter().filter(|t| t.amplitude > 0.0).map(|t| t.order).max().unwrap_or(1),
            _ => 0,
        }
    }

    /// The highest harmonic of a shape with finitely many (None: the skewed and
    /// table shapes have all of them).
    pub fn last_harmonic(&self) -> Option<u32> {
        match self.highest_order() {
            0 => None,
            k => Some(k),
        }
    }

    /// `P_0 … P_orders` by a discrete Fourier transform of [`FOURIER_SAMPLES`] values.
    fn dft(&self, orders: usize) -> Vec<Complex64> {
        let n = FOURIER_SAMPLES;
        let values: Vec<f64> = (0..n).map(|i| self.value(TAU * i as f64 / n as f64)).collect();
        let mut out = vec![Complex64::new(0.0, 0.0); orders + 1];
        for (k, p) in out.iter_mut().enumerate().skip(1) {
            let sum: Complex64 = values
                .iter()
                .enumerate()
                .map(|(i, v)| v * Complex64::from_polar(1.0, -TAU * ((k * i) % n) as f64 / n as f64))
                .sum();
            *p = sum * (2.0 / n as f64);
        }
        out
    }

    /// Phasors `P_k`, `k = 0 … orders`, with `w(θ) ≈ Σ Re(P_k e^{ikθ})`
    /// (`P_0 = 0`: zero mean). Exact for the sinusoidal, skewed and harmonic
    /// shapes (closed forms), a DFT for a table.
    pub fn harmonics_up_to(&self, orders: usize) -> Vec<Complex64> {
        let mut out = vec![Complex64::new(0.0, 0.0); orders + 1];
        match self {
            Waveform::Sinusoidal => {
                if orders >= 1 {
                    out[1] = Complex64::new(0.0, -1.0);
                }
            }
            Waveform::Harmonics { terms, scale } => {
                // a sin(kθ + φ) = Re(a e^{jφ} (−j) e^{jkθ})
                for t in terms.iter().filter(|t| (t.order as usize) <= orders) {
                    out[t.order as usize] += Complex64::from_polar(scale * t.amplitude, t.phase - FRAC_PI_2);
                }
            }
            Waveform::Skewed { alpha } => {
                for (k, p) in out.iter_mut().enumerate().skip(1) {
                    *p = Complex64::new(0.0, -skewed_sine_coefficient(*alpha, k as f64));
                }
            }
            Waveform::Table { harmonics, .. } if orders < harmonics.len() => out.copy_from_slice(&harmonics[..=orders]),
            Waveform::Table { .. } => out = self.dft(orders),
        }
        out
    }
}

/// `b_k` of the skewed piston shape, `w = Σ b_k sin kθ` (it is odd): with
/// `a = 1/(1−α)`, `c = 1/(1+α)` (the rising and falling halves' phase rates),
/// `b_k = k sinc(π(a−k)/2a) / (a(a+k)) − (−1)^k k sinc(π(k−c)/2c) / (c(k+c))`,
/// the two halves integrated in closed form (docs/waveforms.md); `α = 0` gives
/// `b_1 = 1` and nothing else.
fn skewed_sine_coefficient(alpha: f64, k: f64) -> f64 {
    let sinc = |x: f64| if x.abs() < 1e-8 { 1.0 - x * x / 6.0 } else { x.sin() / x };
    let (a, c) = (1.0 / (1.0 - alpha), 1.0 / (1.0 + alpha));
    let sign = if (k as i64) % 2 == 0 { 1.0 } else { -1.0 };
    k * sinc(PI * (a - k) / (2.0 * a)) / (a * (a + k)) - sign * k * sinc(PI * (k - c) / (2.0 * c)) / (c * (k + c))
}

/// `(min, max)` of a trigonometric polynomial: a grid, then Newton on the slope at the best points.
fn extremes(w: &Waveform, grid: usize) -> (f64, f64) {
    let at = |i: usize| TAU * i as f64 / grid as f64;
    let (mut imin, mut imax) = (0, 0);
    let values: Vec<f64> = (0..grid).map(|i| w.value(at(i))).collect();
    for (i, v) in values.iter().enumerate() {
        if *v < values[imin] {
            imin = i;
        }
        if *v > values[imax] {
            imax = i;
        }
    }
    let polish = |mut th: f64| {
        let h = 1e-5;
        for _ in 0..20 {
            let (_, d) = w.eval(th);
            let curvature = (w.eval(th + h).1 - w.eval(th - h).1) / (2.0 * h);
            if curvature == 0.0 {
                break;
            }
            let step = (d / curvature).clamp(-PI / grid as f64, PI / grid as f64);
            th -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        w.value(th)
    };
    (polish(at(imin)).min(values[imin]), polish(at(imax)).max(values[imax]))
}

#[cfg(test)]
mod shapes {
    use super::*;

    #[test]
    fn every_shape_has_zero_mean_and_a_peak_to_peak_of_two() {
        let shapes = [
            Waveform::Sinusoidal,
            Waveform::skewed(0.24).unwrap(),
            Waveform::skewed(-0.4).unwrap(),
            Waveform::harmonics(vec![
                HarmonicTerm { order: 1, amplitude: 1.0, phase: 0.0 },
                HarmonicTerm { order: 3, amplitude: 0.2, phase: 0.7 },
            ])
            .unwrap(),
            Waveform::table((0..50).map(|i| (TAU * i as f64 / 50.0).sin().powi(3) + 0.3).collect()).unwrap(),
        ];
        for w in &shapes {
            let n = 20_000;
            let values: Vec<f64> = (0..n).map(|i| w.value(TAU * i as f64 / n as f64)).collect();
            let mean = values.iter().sum::<f64>() / n as f64;
            let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
            assert!(mean.abs() < 1e-6, "{}: mean {mean}", w.kind());
            assert!((hi - lo - 2.0).abs() < 1e-6, "{}: peak to peak {}", w.kind(), hi - lo);
            let (elo, ehi) = w.extent();
            assert!((elo - lo).abs() < 1e-6 && (ehi - hi).abs() < 1e-6, "{}: extent", w.kind());
            // Continuous in position and velocity: no jump between neighbouring phases.
            for i in 0..n {
                let (a, b) = (TAU * i as f64 / n as f64, TAU * (i + 1) as f64 / n as f64);
                let ((va, da), (vb, db)) = (w.eval(a), w.eval(b));
                assert!((vb - va).abs() < 1e-3 && (db - da).abs() < 2e-2, "{} jumps at θ = {a}", w.kind());
            }
        }
    }
}
