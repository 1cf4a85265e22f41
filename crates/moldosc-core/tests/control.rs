//! The internal-model filters of the modified topology, their rotation-form
//! realisation (retuning, steady state, state space) and the scheduled
//! reference.

use std::f64::consts::{PI, TAU};

use moldosc_core::control::{ContinuousController, ControlLaw, DiscreteController, ImcFilter};
use moldosc_core::simulation::FrequencySchedule;
use num_complex::Complex64;

#[test]
fn modified_filter_keeps_the_exact_notch_and_matches_the_warped_continuous_one() {
    for (hz, rate, phase) in [(9.2, 2000.0, -1.19), (13.05, 1000.0, 0.7), (27.6, 2000.0, -1.82), (4.35, 500.0, PI)] {
        let filter = ImcFilter::with_phase(TAU * hz, 0.1, phase).unwrap();
        let r = filter.discrete(1.0 / rate).unwrap();
        let z = Complex64::from_polar(1.0, TAU * hz / rate);
        assert!((r.filter_response(z) - 1.0).norm() < 1e-9, "{hz} Hz");
        // Tustin pre-warped at ω: z = e^{jνT} corresponds to s = j c tan(νT/2).
        let c = filter.frequency / (0.5 * filter.frequency / rate).tan();
        for nu in [0.37 * hz, 1.9 * hz, 0.0] {
            let z = Complex64::from_polar(1.0, TAU * nu / rate);
            let s = Complex64::new(0.0, c * (0.5 * TAU * nu / rate).tan());
            let (d, a) = (r.response(z), filter.resonator_response(s));
            assert!((d - a).norm() < 1e-11 * (1.0 + a.norm()), "{hz} Hz at {nu} Hz: {d} vs {a}");
        }
    }
}

#[test]
fn rotated_residue_points_opposite_the_phase() {
    // Near s = jω, R_φ ≈ ζω e^{−jφ}/(s − jω): the residue the design rotates.
    let (w, zeta, phase) = (TAU * 9.2, 0.1, -1.2);
    let f = ImcFilter::with_phase(w, zeta, phase).unwrap();
    let eps = 1e-6 * w;
    let s = Complex64::new(0.0, w) + eps;
    let residue = f.resonator_response(s) * eps;
    let expected = Complex64::from_polar(zeta * w, -phase);
    assert!((residue - expected).norm() < 1e-5 * expected.norm(), "{residue} vs {expected}");
}

#[test]
fn retuning_keeps_the_learnt_sinusoid() {
    let rate = 2000.0;
    let law = ControlLaw::new(1.0, vec![ImcFilter::new(TAU * 9.2, 0.1).unwrap()]).unwrap();
    let mut c = DiscreteController::new(&law, 1.0 / rate).unwrap();
    for k in 0..4000 {
        c.update((TAU * 9.2 * k as f64 / rate).sin());
    }
    let amplitude = |state: Vec<f64>| state[0].hypot(state[1]);
    let before = amplitude(c.state());
    c.set_frequency_scale(1.05).unwrap();
    assert_eq!(amplitude(c.state()), before);
    // Free-running (zero error) it keeps turning at the new frequency with the same amplitude.
    let mut last = 0.0;
    for _ in 0..2000 {
        last = c.update(0.0).1;
    }
    let after = amplitude(c.state());
    assert!((after - before).abs() < 1e-12 * before, "{before} → {after}");
    assert!(last.abs() <= before * (1.0 + 1e-12));
    assert!((c.resonators()[0].frequency() - 1.05 * TAU * 9.2).abs() < 1e-12);
}

#[test]
fn steady_state_passes_the_dc_gain_and_state_space_matches_the_response() {
    let rate = 2000.0;
    let filters = vec![
        ImcFilter::with_phase(TAU * 8.7, 0.1, -0.44).unwrap(),
        ImcFilter::with_phase(TAU * 13.05, 0.1, -0.86).unwrap(),
        ImcFilter::new(TAU * 4.35, 0.1).unwrap(),
    ];
    let law = ControlLaw::new(0.6, filters).unwrap();
    let mut c = DiscreteController::new(&law, 1.0 / rate).unwrap();
    // The discrete and continuous laws pass DC alike: Π (1 + 2ζ sin φ_i).
    let expected = 0.6 * (1.0 + 0.2 * (-0.44f64).sin()) * (1.0 + 0.2 * (-0.86f64).sin());
    assert!((c.dc_gain() - expected).abs() < 1e-12 && (law.dc_gain() - expected).abs() < 1e-12);
    c.settle(2e-3);
    for _ in 0..100 {
        let (u, _) = c.update(2e-3);
        assert!((u - expected * 2e-3).abs() < 1e-15, "{u}");
    }
    let (a, b, cc, d) = c.state_space();
    for nu in [1.0, 8.0, 20.0, 300.0] {
        let z = Complex64::from_polar(1.0, TAU * nu / rate);
        let n = a.nrows();
        let m = nalgebra::DMatrix::<Complex64>::from_fn(n, n, |i, j| {
            let eye = if i == j { z } else { Complex64::new(0.0, 0.0) };
            eye - a[(i, j)]
        });
        let rhs = nalgebra::DVector::<Complex64>::from_iterator(n, b.iter().map(|&v| Complex64::new(v, 0.0)));
        let x = m.lu().solve(&rhs).unwrap();
        let ss: Complex64 = d + cc.iter().zip(x.iter()).map(|(ci, xi)| *ci * xi).sum::<Complex64>();
        let direct = c.response(z);
        assert!((ss - direct).norm() < 1e-9 * direct.norm(), "{nu} Hz: {ss} vs {direct}");
    }
}

#[test]
fn continuous_law_rests_at_its_settled_state() {
    let law = ControlLaw::new(0.6, vec![
        ImcFilter::with_phase(TAU * 8.7, 0.1, -0.44).unwrap(),
        ImcFilter::new(TAU * 4.35, 0.1).unwrap(),
    ])
    .unwrap();
    let c = ContinuousController::new(law.clone());
    let mut x = vec![0.0; c.state_len()];
    c.settle(1e-3, &mut x);
    let mut dx = vec![1.0; x.len()];
    c.derivatives(&x, 1e-3, 1.0, &mut dx);
    assert!(dx.iter().all(|v| v.abs() < 1e-15), "{dx:?}");
    let (u, _) = c.output(&x, 1e-3);
    assert!((u - law.dc_gain() * 1e-3).abs() < 1e-16);
}

#[test]
fn schedule_phase_is_continuous_and_integrates_the_frequency() {
    let s = FrequencySchedule::new(vec![(0.0, 4.6), (2.0, 4.6), (2.0, 4.65), (5.0, 5.0)]).unwrap();
    assert_eq!(s.frequency_hz(1.0), 4.6);
    assert_eq!(s.frequency_hz(2.0), 4.65);
    assert!((s.frequency_hz(3.5) - 4.825).abs() < 1e-12);
    assert_eq!(s.frequency_hz(9.0), 5.0);
    // θ(t) = 2π ∫ f: closed form at a few points.
    let closed = |t: f64| {
        if t <= 2.0 {
            TAU * 4.6 * t
        } else if t <= 5.0 {
            TAU * (9.2 + 4.65 * (t - 2.0) + 0.5 * (0.35 / 3.0) * (t - 2.0).powi(2))
        } else {
            TAU * (9.2 + 4.65 * 3.0 + 0.5 * 0.35 * 3.0 + 5.0 * (t - 5.0))
        }
    };
    for t in [0.3, 1.999999, 2.0, 2.000001, 3.7, 5.0, 7.5] {
        assert!((s.phase(t) - closed(t)).abs() < 1e-9, "t = {t}: {} vs {}", s.phase(t), closed(t));
    }
    let err = FrequencySchedule::new(vec![(1.0, 4.6), (0.5, 4.7)]).unwrap_err().to_string();
    assert!(err.contains("increasing"), "{err}");
    let err = FrequencySchedule::new(vec![(0.0, -4.6)]).unwrap_err().to_string();
    assert!(err.contains("frequencies finite and > 0"), "{err}");
}
