//! The modal reduction and its exponential integrator.

use moldosc_core::beam::{self, FdScheme};
use moldosc_core::control::{ControlLaw, ImcFilter};
use moldosc_core::integrate::{Etd2, Integrator, OdeSystem, Rk4, Semilinear};
use moldosc_core::reduced::{lowest_modes, Entries, ReducedPlant};
use moldosc_core::simulation::{Control, Options, Reference, Simulation, MODAL_ETD2};
use moldosc_core::{Plant, Servo};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::f64::consts::TAU;

mod common;
use common::{nucor, spec_servo};

fn plant(n: usize) -> Plant {
    let beam = beam::finite_difference(nucor(), n, FdScheme::Staggered).unwrap();
    Plant::new(beam, Servo::new(spec_servo()).unwrap(), true)
}

#[test]
fn subspace_iteration_finds_the_lowest_modes_and_the_static_correction() {
    // A chain of springs and masses with one end free: a rigid mode and known elastic ones.
    let n = 60;
    let mass: Vec<f64> = (0..n).map(|i| 1.0 + 0.01 * i as f64).collect();
    let mut k = Entries::new();
    for i in 0..n - 1 {
        let s = 1e6 * (1.0 + 0.1 * (i % 3) as f64);
        *k.entry((i, i)).or_insert(0.0) += s;
        *k.entry((i + 1, i + 1)).or_insert(0.0) += s;
        *k.entry((i, i + 1)).or_insert(0.0) -= s;
        *k.entry((i + 1, i)).or_insert(0.0) -= s;
    }
    let dense = DMatrix::from_fn(n, n, |i, j| k.get(&(i, j)).copied().unwrap_or(0.0) / (mass[i] * mass[j]).sqrt());
    let mut exact: Vec<(f64, Vec<f64>)> = {
        let e = SymmetricEigen::new(dense);
        (0..n)
            .map(|c| (e.eigenvalues[c], (0..n).map(|i| e.eigenvectors[(i, c)] / mass[i].sqrt()).collect()))
            .collect()
    };
    exact.sort_by(|a, b| a.0.total_cmp(&b.0));
    let cutoff = 0.6 * exact[10].0.sqrt() + 0.4 * exact[11].0.sqrt();
    let shift = 0.05 * exact[1].0;
    let basis = lowest_modes(&mass, &k, cutoff, 0, shift).unwrap();
    assert_eq!(basis.omega2.len(), 11);
    for (c, (w2, _)) in exact.iter().take(11).enumerate() {
        assert!((basis.omega2[c] - w2).abs() <= 1e-9 * exact[10].0, "{c}: {} vs {w2}", basis.omega2[c]);
    }
    // Static correction at the loaded end: Σ over the dropped modes of φ φ_0 / ω².
    let want: f64 = exact[11..].iter().map(|(w2, v)| v[0] * v[0] / w2).sum();
    assert!((basis.flexibility[0] / want - 1.0).abs() < 1e-4, "{} vs {want}", basis.flexibility[0]);
}

#[test]
fn the_reduction_keeps_the_equilibrium_and_refuses_a_non_symmetric_model() {
    let reduced = ReducedPlant::new(plant(35), 2000.0).unwrap();
    // With the piston free (no oil) the mechanics have the rigid rotation about
    // the pivot and elastic modes at 151, 774 and 1075 Hz below 2 kHz.
    assert_eq!(reduced.modes(), 4);
    let f: Vec<f64> = reduced.frequencies().iter().map(|w| w / TAU).collect();
    assert!(f[0] < 1e-3 && (f[1] - 150.6).abs() < 0.5, "{f:?}");
    let (rest, command) = reduced.rest();
    let mut rate = vec![0.0; rest.len()];
    reduced.rhs(rest, command, &mut rate).unwrap();
    assert!(rate.iter().take(2 * reduced.modes()).all(|v| v.abs() < 1e-6), "{rate:?}");
    let collocated = beam::finite_difference(nucor(), 35, FdScheme::Collocated).unwrap();
    let err = ReducedPlant::new(Plant::new(collocated, Servo::new(spec_servo()).unwrap(), true), 2000.0).unwrap_err();
    assert!(err.to_string().contains("symmetric stiffness"), "{err}");
}

fn run(n: usize, integrator: &str, max_step: Option<f64>, cutoff: f64, seconds: f64) -> Vec<(f64, f64)> {
    let law = ControlLaw::new(0.6, vec![ImcFilter::new(TAU * 9.2, 0.1).unwrap()]).unwrap();
    let control = Control::Discrete { law: law.into(), rate_hz: 2000.0 };
    let reference = Reference::sinusoid(3e-3, 4.6, 0.0).unwrap();
    let options = Options {
        integrator: integrator.to_string(),
        max_step,
        modal_cutoff_hz: cutoff,
        ..Options::default()
    };
    let mut sim = Simulation::new(plant(n), control, reference, &options).unwrap();
    let mut out = Vec::new();
    sim.run((seconds * 2000.0) as usize, |s| out.push((s.plant.piston, s.plant.mold))).unwrap();
    out
}

fn max_difference(a: &[(f64, f64)], b: &[(f64, f64)]) -> (f64, f64) {
    a.iter().zip(b).fold((0.0f64, 0.0f64), |(p, m), (x, y)| (p.max((x.0 - y.0).abs()), m.max((x.1 - y.1).abs())))
}

/// A stiff oscillator driven by smooth non-linear terms: `A` has rates from
/// 1 to 10⁴ /s, `N` acts on two of the four rows and does not depend on the
/// stiff component (ETD2 keeps its order when `N` is smooth along the solution;
/// the plant's remainder, the orifices' departure from their linearisation,
/// is of that kind).
struct StiffTest {
    a: DMatrix<f64>,
    c: Vec<f64>,
}

impl StiffTest {
    fn new() -> Self {
        let w = TAU * 3.0;
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(4, 4, &[
            0.0, 1.0, 0.0, 0.0,
            -w * w, -0.2 * w, 50.0, 0.0,
            0.0, 0.0, -1e4, 0.0,
            3.0, 0.0, 0.0, -1.0,
        ]);
        Self { a, c: vec![0.0, 1.0, 0.0, 0.0] }
    }

    fn nonlinear(y: &[f64], u: f64) -> [f64; 2] {
        [1e4 * (0.2 * y[0].sin() + u * y[3]), (y[1] * y[3]).cos() - 0.5 * y[3] * y[3]]
    }
}

impl Semilinear for StiffTest {
    fn linear(&self) -> &DMatrix<f64> {
        &self.a
    }
    fn constant(&self) -> &[f64] {
        &self.c
    }
    fn varying(&self) -> std::ops::Range<usize> {
        2..4
    }
    fn remainder(&self, y: &[f64], u: f64, out: &mut [f64]) -> moldosc_core::Result<()> {
        out.copy_from_slice(&Self::nonlinear(y, u));
        Ok(())
    }
}

impl OdeSystem for StiffTest {
    fn len(&self) -> usize {
        4
    }
    fn rhs(&self, _t: f64, y: &[f64], out: &mut [f64]) -> moldosc_core::Result<()> {
        let ay = &self.a * DVector::from_column_slice(y);
        let n = Self::nonlinear(y, 0.3);
        for i in 0..4 {
            out[i] = ay[i] + self.c[i] + if i >= 2 { n[i - 2] } else { 0.0 };
        }
        Ok(())
    }
}

#[test]
fn etd2_converges_at_its_declared_order() {
    let system = StiffTest::new();
    let y0 = [0.1, 0.0, 0.0, 0.5];
    let end = 1.0;
    // Reference: RK4 far inside its stability limit (h·10⁴ = 0.025), sampled every 2.5 ms.
    let fine = 400_000;
    let mut rk4 = Rk4::new(4);
    let mut y = y0;
    let mut reference = vec![y0];
    for k in 0..fine {
        rk4.step(&system, k as f64 * end / fine as f64, end / fine as f64, &mut y).unwrap();
        if (k + 1) % 1000 == 0 {
            reference.push(y);
        }
    }
    let errors: Vec<f64> = [50usize, 100, 200, 400]
        .iter()
        .map(|&steps| {
            // Steps of 20 ms down to 2.5 ms: 200 down to 25 times the stiffest time constant.
            let mut etd = Etd2::new(&system, end / steps as f64);
            let mut y = y0;
            let mut worst = 0.0f64;
            for k in 0..steps {
                etd.step(&system, &mut y, 0.3).unwrap();
                let r = &reference[(k + 1) * (400 / steps)];
                worst = (0..4).map(|i| (y[i] - r[i]).abs()).fold(worst, f64::max);
            }
            worst
        })
        .collect();
    for pair in errors.windows(2) {
        let slope = (pair[0] / pair[1]).log2();
        assert!((slope - Etd2::ORDER as f64).abs() < 0.2, "slope {slope}, errors {errors:?}");
    }
}

#[test]
fn modal_etd2_matches_rk4_on_the_full_model_to_a_micrometre() {
    let full = run(20, "rk4", None, 2000.0, 1.0);
    let modal = run(20, MODAL_ETD2, None, 2000.0, 1.0);
    let (piston, mold) = max_difference(&full, &modal);
    assert!(piston < 1e-6 && mold < 1e-6, "piston {piston} m, mold {mold} m");
}


#[test]
fn the_linearised_plant_integrates_the_spool_and_is_otherwise_stable() {
    let reduced = ReducedPlant::new(plant(35), 2000.0).unwrap();
    let (jac, b, c) = reduced.linearization().unwrap();
    let s = jac.nrows();
    // The command drives only the spool's acceleration, with ω_s².
    let spool_acceleration = s - 1;
    for (i, v) in b.iter().enumerate() {
        if i == spool_acceleration {
            assert!((v / (255.0 * 255.0) - 1.0).abs() < 1e-6, "{v}");
        } else {
            assert!(v.abs() < 1e-6, "row {i}: {v}");
        }
    }
    // x_p is read from the rigid mode (and the static correction's pressure term).
    assert!(c.iter().any(|v| v.abs() > 0.0));
    // A critically lapped valve makes the piston an integrator of the spool:
    // one eigenvalue at ~0, every other one in the left half plane.
    let eig = jac.complex_eigenvalues();
    let scale = eig.iter().map(|z| z.norm()).fold(0.0f64, f64::max);
    let near_zero = eig.iter().filter(|z| z.norm() < 1e-6 * scale).count();
    assert_eq!(near_zero, 1, "{eig:?}");
    assert!(eig.iter().all(|z| z.norm() < 1e-6 * scale || z.re < 0.0), "{eig:?}");
}

/// The testbed loop with the filter on `integrator`.
fn loop_with_filter(integrator: &str) -> Simulation {
    let law = ControlLaw::new(0.6, vec![ImcFilter::new(TAU * 9.2, 0.1).unwrap()]).unwrap();
    let control = Control::Discrete { law: law.into(), rate_hz: 2000.0 };
    let options = Options {
        integrator: integrator.to_string(),
        ..Options::default()
    };
    Simulation::new(plant(20), control, Reference::sinusoid(3e-3, 4.6, 0.0).unwrap(), &options).unwrap()
}

#[test]
fn communication_steps_between_samples_keep_the_sample_clock() {
    for integrator in ["rk4", MODAL_ETD2] {
        // Reference: one control period per call.
        let mut by_period = loop_with_filter(integrator);
        by_period.run(700, |_| {}).unwrap();
        // Whole periods through advance_to: the same arithmetic, bit for bit.
        let mut aligned = loop_with_filter(integrator);
        for k in 1..=350 {
            aligned.advance_to(k as f64 * 1e-3).unwrap();
        }
        assert_eq!(aligned.state(), by_period.state(), "{integrator}");
        // 0.7 ms communication steps: the law still acts at every 0.5 ms sample,
        // only the integration substeps differ (their error, not a clock slip).
        let mut odd = loop_with_filter(integrator);
        for k in 1..=500 {
            odd.advance_to(k as f64 * 7e-4).unwrap();
        }
        assert!((odd.time() - 0.35).abs() < 1e-12);
        // Within each integrator's own accuracy (modal-etd2: 2e-7 m against rk4 over 10 s).
        let tol = if integrator == "rk4" { 1e-9 } else { 1e-7 };
        let (a, b) = (odd.outputs().unwrap(), by_period.outputs().unwrap());
        assert!((a.piston - b.piston).abs() < tol && (a.mold - b.mold).abs() < tol, "{integrator}: {a:?} vs {b:?}");
        // The same sample (t = 0.35 s) set the held command; a clock slip of one
        // sample would change it by ~1 % here.
        let (u_odd, u_ref) = (odd.command(), by_period.command());
        assert!((u_odd - u_ref).abs() < 1e-3 * u_ref.abs(), "{integrator}: {u_odd} vs {u_ref}");
    }
}
