//! Integrators, controllers and the closed-loop simulation.

use moldosc_core::beam::{self, FdScheme};
use moldosc_core::control::{ControlLaw, DiscreteController, ImcFilter};
use moldosc_core::integrate::{self, OdeSystem};
use moldosc_core::simulation::{Control, Options, Reference, Simulation, Start};
use moldosc_core::{Error, Plant, Result, Servo};
use num_complex::Complex64;
use std::f64::consts::TAU;

mod common;
use common::{nucor, spec_servo};

/// `ẍ + 2ζω ẋ + ω² x = 0`, which has a closed-form solution.
struct Oscillator {
    w: f64,
    zeta: f64,
}

impl OdeSystem for Oscillator {
    fn len(&self) -> usize {
        2
    }
    fn rhs(&self, _t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        out[0] = x[1];
        out[1] = -self.w * self.w * x[0] - 2.0 * self.zeta * self.w * x[1];
        Ok(())
    }
}

impl Oscillator {
    /// Position at `t` from `x(0) = 1, ẋ(0) = 0`.
    fn exact(&self, t: f64) -> f64 {
        let wd = self.w * (1.0 - self.zeta * self.zeta).sqrt();
        let s = self.zeta * self.w;
        (-s * t).exp() * ((wd * t).cos() + s / wd * (wd * t).sin())
    }
}

#[test]
fn every_integrator_converges_at_its_declared_order() {
    let system = Oscillator { w: TAU, zeta: 0.05 };
    for name in integrate::INTEGRATORS {
        let mut method = integrate::by_name(name, 2).unwrap();
        let end = 2.0;
        let errors: Vec<f64> = [100usize, 200, 400, 800]
            .iter()
            .map(|&steps| {
                let h = end / steps as f64;
                let mut x = [1.0, 0.0];
                let mut worst = 0.0f64;
                for k in 0..steps {
                    method.step(&system, k as f64 * h, h, &mut x).unwrap();
                    worst = worst.max((x[0] - system.exact((k + 1) as f64 * h)).abs());
                }
                worst
            })
            .collect();
        for pair in errors.windows(2) {
            let slope = (pair[0] / pair[1]).log2();
            assert!((slope - method.order() as f64).abs() < 0.15, "{name}: slope {slope}, errors {errors:?}");
        }
    }
}

#[test]
fn discrete_filter_is_exactly_one_at_its_frequency() {
    for (hz, rate) in [(9.2, 2000.0), (13.05, 1000.0), (4.35, 500.0), (200.0, 2000.0)] {
        let filter = ImcFilter::new(TAU * hz, 0.1).unwrap();
        let resonator = filter.discrete(1.0 / rate).unwrap();
        let z = Complex64::from_polar(1.0, TAU * hz / rate);
        let fd = resonator.filter_response(z);
        assert!((fd - 1.0).norm() < 1e-9, "{hz} Hz at {rate} Hz: F_d = {fd}");
        // Away from ω the pre-warped map matches F(s) at the warped frequency.
        let f_other = 0.37 * hz;
        let z = Complex64::from_polar(1.0, TAU * f_other / rate);
        let c = filter.frequency / (0.5 * filter.frequency / rate).tan();
        let warped = Complex64::new(0.0, 2.0 * c * (0.5 * TAU * f_other / rate).tan() / 2.0);
        let expected = filter.filter_response(warped);
        assert!((resonator.filter_response(z) - expected).norm() < 1e-12);
    }
}

#[test]
fn discrete_controller_rejects_a_sinusoidal_error_by_infinite_gain() {
    // Driven at ω the resonator output grows linearly: the internal model.
    let rate = 2000.0;
    let law = ControlLaw::new(1.0, vec![ImcFilter::new(TAU * 9.2, 0.1).unwrap()]).unwrap();
    let mut c = DiscreteController::new(&law, 1.0 / rate).unwrap();
    let mut peak = [0.0f64; 2];
    for k in 0..4000 {
        let e = (TAU * 9.2 * k as f64 / rate).sin();
        let (u, _) = c.update(e);
        peak[usize::from(k >= 2000)] = peak[usize::from(k >= 2000)].max(u.abs());
    }
    assert!(peak[1] > 1.8 * peak[0], "{peak:?}");
}

#[test]
fn bad_controller_settings_are_refused_with_the_field_named() {
    let err = ControlLaw::new(-0.6, vec![]).unwrap_err().to_string();
    assert!(err.contains("gain") && err.contains("-0.6"), "{err}");
    let err = ImcFilter::new(TAU * 9.2, 0.0).unwrap_err().to_string();
    assert!(err.contains("imc zeta"), "{err}");
    let err = ImcFilter::new(TAU * 1500.0, 0.1).unwrap().discrete(1.0 / 2000.0).unwrap_err().to_string();
    assert!(err.contains("Nyquist"), "{err}");
}

fn plant() -> Plant {
    let beam = beam::finite_difference(nucor(), 20, FdScheme::Staggered).unwrap();
    Plant::new(beam, Servo::new(spec_servo()).unwrap(), true)
}

fn testbed_law(filters: bool) -> ControlLaw {
    let f = if filters { vec![ImcFilter::new(TAU * 9.2, 0.1).unwrap()] } else { vec![] };
    ControlLaw::new(0.6, f).unwrap()
}

#[test]
fn closed_loop_equilibrium_stays_at_rest() {
    for filters in [false, true] {
        let control = Control::Discrete {
            law: testbed_law(filters).into(),
            rate_hz: 2000.0,
        };
        let mut sim = Simulation::new(plant(), control, Reference::Held(2e-3), &Options::default()).unwrap();
        let start = sim.state().to_vec();
        sim.run(200, |_| {}).unwrap();
        let h = 2 * sim.plant().beam_dofs();
        // Piston within 1 nm, pressures within 1 Pa after 0.1 s.
        assert!((sim.state()[h] - start[h]).abs() < 1e-9, "{} vs {}", sim.state()[h], start[h]);
        assert!((sim.state()[h + 2] - start[h + 2]).abs() < 1.0);
        assert!((sim.state()[h] - 2e-3).abs() < 1e-6, "P loop holds the piston near r");
    }
}

#[test]
fn start_at_equal_pressures_settles_to_the_static_equilibrium() {
    let control = Control::Discrete {
        law: testbed_law(false).into(),
        rate_hz: 2000.0,
    };
    let options = Options {
        start: Start::Pressures {
            pressure_a: 10.34e6,
            pressure_b: 10.34e6,
        },
        ..Options::default()
    };
    let mut sim = Simulation::new(plant(), control.clone(), Reference::Held(0.0), &options).unwrap();
    sim.run(6000, |_| {}).unwrap();
    let rest = Simulation::new(plant(), control, Reference::Held(0.0), &Options::default()).unwrap();
    let h = 2 * sim.plant().beam_dofs();
    let (got, want) = (sim.state(), rest.state());
    // After 3 s the weight is held: pressures within 0.5 % of the computed rest point.
    for k in [h + 2, h + 3] {
        assert!((got[k] / want[k] - 1.0).abs() < 5e-3, "{} vs {}", got[k], want[k]);
    }
    assert!((got[h] - want[h]).abs() < 1e-6);
}

#[test]
fn snapshot_and_restore_replay_the_same_trajectory() {
    let control = Control::Discrete {
        law: testbed_law(true).into(),
        rate_hz: 2000.0,
    };
    let reference = Reference::sinusoid(3e-3, 4.6, 0.0).unwrap();
    let mut sim = Simulation::new(plant(), control, reference, &Options::default()).unwrap();
    sim.run(100, |_| {}).unwrap();
    let saved = sim.snapshot();
    let mut first = Vec::new();
    sim.run(100, |s| first.push(s.plant.mold)).unwrap();
    sim.restore(&saved).unwrap();
    let mut second = Vec::new();
    sim.run(100, |s| second.push(s.plant.mold)).unwrap();
    assert_eq!(first, second);
}

#[test]
fn an_unstable_loop_stops_with_the_time_and_the_cause() {
    // An absurd gain with a valve that never saturates: the loop is linearly
    // unstable and the piston runs into the end of its stroke.
    let mut servo = spec_servo();
    servo.spool_limit = 0.1;
    let beam = beam::finite_difference(nucor(), 20, FdScheme::Staggered).unwrap();
    let plant = Plant::new(beam, Servo::new(servo).unwrap(), true);
    let control = Control::Discrete {
        law: ControlLaw::proportional(500.0).unwrap().into(),
        rate_hz: 2000.0,
    };
    let reference = Reference::sinusoid(3e-3, 4.6, 0.0).unwrap();
    let mut sim = Simulation::new(plant, control, reference, &Options::default()).unwrap();
    let err = sim.run(4000, |_| {}).unwrap_err();
    eprintln!("{err}");
    match &err {
        Error::Diverged { time, cause } => {
            assert!(*time > 0.0 && *time < 2.0, "{err}");
            assert!(cause.contains("stroke") || cause.contains("finite"), "{err}");
        }
        // The stroke end has its own variant (same message as before).
        Error::OutOfStroke {
            time,
            half_stroke,
            position,
        } => {
            assert!(*time > 0.0 && *time < 2.0, "{err}");
            assert_eq!(*half_stroke, 0.015, "{err}");
            // The position the failing step reached (beyond the stroke), not the one before it.
            assert!(position.abs() >= *half_stroke || position.is_nan(), "{err}");
            assert!(err.to_string().contains("stroke"), "{err}");
        }
        other => panic!("expected a divergence, got {other}"),
    }
    assert!(err.to_string().contains("simulation stopped at t ="));
}
