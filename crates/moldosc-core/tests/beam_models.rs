//! Integration tests of the beam models against closed forms and each other.

use moldosc_core::beam::{self, AnalyticBeam, FdScheme};
use moldosc_core::Error;

mod common;
use common::nucor;
use num_complex::Complex64;

fn jw(f_hz: f64) -> Complex64 {
    Complex64::new(0.0, 2.0 * std::f64::consts::PI * f_hz)
}

#[test]
fn fd_response_converges_to_the_analytic_one_at_second_order() {
    let analytic = AnalyticBeam::new(nucor()).unwrap();
    // Off resonance, where |H| is smooth in the parameters.
    let f = 20.0;
    let exact = analytic.response(jw(f)).unwrap().mold;
    let errors: Vec<f64> = [16usize, 32, 64]
        .iter()
        .map(|&n| {
            let fd = beam::finite_difference(nucor(), n, FdScheme::Staggered).unwrap();
            (fd.response(jw(f)).unwrap().mold - exact).norm() / exact.norm()
        })
        .collect();
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!((3.6..4.4).contains(&ratio), "errors {errors:?}");
    }
}

#[test]
fn static_sag_of_fd_approaches_the_closed_form() {
    let (exact_sag, exact_force) = AnalyticBeam::new(nucor()).unwrap().static_gravity_response();
    let fd = beam::finite_difference(nucor(), 200, FdScheme::Staggered).unwrap();
    let r = fd.static_response(0.0, 9.81).unwrap();
    assert!((r.mold / exact_sag - 1.0).abs() < 1e-5, "{} vs {}", r.mold, exact_sag);
    assert!((r.piston_force / exact_force - 1.0).abs() < 1e-4);
}

#[test]
fn both_schemes_agree_with_the_analytic_model_when_fine() {
    let analytic = AnalyticBeam::new(nucor()).unwrap();
    for (scheme, _) in FdScheme::ALL {
        let n = if scheme == FdScheme::Spectral { 16 } else { 400 };
        let fd = beam::finite_difference(nucor(), n, scheme).unwrap();
        for f in [1.0, 5.0, 30.0] {
            let a = analytic.response(jw(f)).unwrap();
            let d = fd.response(jw(f)).unwrap();
            assert!((d.mold - a.mold).norm() < 1e-3 * a.mold.norm(), "{scheme:?} at {f} Hz");
            assert!((d.piston_force - a.piston_force).norm() < 1e-2 * a.piston_force.norm());
        }
    }
}

#[test]
fn negative_mass_and_nan_damping_are_refused_by_name() {
    let mut p = nucor();
    p.mold_mass = -1.0;
    assert!(p.validate().unwrap_err().to_string().contains("`mold_mass` = -1"));
    let mut p = nucor();
    p.mold_damping = f64::NAN;
    assert!(matches!(
        p.validate(),
        Err(Error::Parameter { field: "mold_damping", .. })
    ));
}

#[test]
fn analytic_low_frequency_is_the_rigid_lever() {
    let beam = AnalyticBeam::new(nucor()).unwrap();
    let h = beam.response(jw(0.01)).unwrap().mold;
    assert!((h + 1.0).norm() < 1e-3, "H = {h}");
}

#[test]
fn analytic_response_is_conjugate_symmetric() {
    // A real system: H(s*) = H(s)*, also off the imaginary axis.
    let beam = AnalyticBeam::new(nucor()).unwrap();
    let s = Complex64::new(-3.0, 40.0);
    let a = beam.response(s).unwrap().mold;
    let b = beam.response(s.conj()).unwrap().mold;
    assert!((a - b.conj()).norm() < 1e-9 * a.norm());
}

#[test]
fn too_few_cells_are_refused_by_name() {
    let err = beam::finite_difference(nucor(), 3, FdScheme::Staggered).unwrap_err();
    assert!(err.to_string().contains("`n` = 3"), "{err}");
}

#[test]
fn spectral_response_converges_exponentially() {
    // Each two degrees gain at least two orders of magnitude until rounding: no power of 1/n does that.
    let analytic = AnalyticBeam::new(nucor()).unwrap();
    for f in [20.0, 700.0] {
        let exact = analytic.response(jw(f)).unwrap().mold;
        let errors: Vec<f64> = [4usize, 6, 8]
            .iter()
            .map(|&p| {
                let model = beam::finite_difference(nucor(), p, FdScheme::Spectral).unwrap();
                (model.response(jw(f)).unwrap().mold - exact).norm() / exact.norm()
            })
            .collect();
        assert!(errors[0] > 100.0 * errors[1] && (errors[1] > 100.0 * errors[2] || errors[2] < 1e-10), "{f} Hz: {errors:?}");
        assert!(errors[2] < 1e-8, "{f} Hz: {errors:?}");
    }
}

#[test]
fn spectral_static_sag_is_the_closed_form() {
    let (exact_sag, exact_force) = AnalyticBeam::new(nucor()).unwrap().static_gravity_response();
    let model = beam::finite_difference(nucor(), 12, FdScheme::Spectral).unwrap();
    let r = model.static_response(0.0, 9.81).unwrap();
    assert!((r.mold / exact_sag - 1.0).abs() < 1e-10, "{} vs {}", r.mold, exact_sag);
    // The end node's lumped mass rides with the piston, so its weight no longer
    // balances the mold about the pivot: the beam pushes that much harder.
    let force = r.piston_force - model.piston_end_mass() * 9.81;
    assert!((force / exact_force - 1.0).abs() < 1e-10, "{force} vs {exact_force}");
}

#[test]
fn spectral_degree_is_bounded() {
    let err = beam::finite_difference(nucor(), 97, FdScheme::Spectral).unwrap_err().to_string();
    assert!(err.contains("at most 96"), "{err}");
}
