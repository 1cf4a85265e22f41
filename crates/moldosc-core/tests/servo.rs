//! The hydraulic servo against closed forms: orifice law, static equilibrium,
//! and the oil's mass (volume) balance.

use moldosc_core::servo::{signed_sqrt, Servo, ValveFlows};

mod common;
use common::spec_servo;

#[test]
fn regularised_root_is_odd_continuous_and_smooth() {
    let band = 1e4;
    for &x in &[0.0, 1.0, 5e3, 9.99e3, 2e4, 1e7] {
        assert_eq!(signed_sqrt(-x, band), -signed_sqrt(x, band));
    }
    let h = 1e-3;
    let edge = band * (1.0 - 1e-12);
    assert!((signed_sqrt(edge, band) / band.sqrt() - 1.0).abs() < 1e-9);
    let slope_in = (signed_sqrt(band - h, band) - signed_sqrt(band - 2.0 * h, band)) / h;
    let slope_out = (signed_sqrt(band + 2.0 * h, band) - signed_sqrt(band + h, band)) / h;
    assert!((slope_in / slope_out - 1.0).abs() < 1e-4, "{slope_in} vs {slope_out}");
    assert!((signed_sqrt(4e6, band) - 2e3).abs() < 1e-12);
}

#[test]
fn positive_spool_fills_a_and_drains_b() {
    let servo = Servo::new(spec_servo()).unwrap();
    let f = servo.flows(1e-4, 10e6, 10e6);
    assert!(f.into_a > 0.0 && f.out_of_b > 0.0);
    // Both orifices of a side see the same opening law: fully open on one
    // edge, closed on the other, the flow is c x √ΔP.
    let p = servo.params();
    let expected = p.orifice_coefficient * (p.underlap + 1e-4) * (p.supply_pressure - 10e6).sqrt();
    assert!((f.into_a / expected - 1.0).abs() < 1e-12);
}

#[test]
fn equilibrium_holds_the_force_with_no_flow() {
    let servo = Servo::new(spec_servo()).unwrap();
    // The mold's weight through the unit lever less the piston's own weight.
    let force = 2.0 * 9.81 - 2250.0 * 9.81;
    let eq = servo.equilibrium(force).unwrap();
    assert!((servo.hydraulic_force(eq.pressure_a, eq.pressure_b) / force - 1.0).abs() < 1e-12);
    let f = servo.flows(eq.spool, eq.pressure_a, eq.pressure_b);
    let scale = servo.params().orifice_coefficient * servo.params().underlap * 1e3;
    assert!(f.into_a.abs() < 1e-9 * scale && f.out_of_b.abs() < 1e-9 * scale, "{f:?}");
    assert!(eq.spool < 0.0 && eq.spool.abs() < servo.params().underlap);
    assert!(servo.equilibrium(1e9).is_err());
}

#[test]
fn chambers_conserve_oil_with_the_valve_closed() {
    // No valve flow: β dV/V = −dP in each chamber, so along any piston motion
    // P(x) = P0 − β ln(V(x)/V0). Integrate the rates with RK4 and compare.
    let servo = Servo::new(spec_servo()).unwrap();
    let none = ValveFlows { into_a: 0.0, out_of_b: 0.0 };
    // 10 µm of stroke changes the volumes by ~0.04 %, the pressures by ~0.6 MPa.
    let v = |t: f64| 2e-4 * (20.0 * t).cos(); // piston velocity [m/s]
    let x = |t: f64| 2e-4 / 20.0 * (20.0 * t).sin();
    let (mut pa, mut pb) = (10e6, 10e6);
    let dt = 1e-5;
    let mut t = 0.0;
    let rates = |t: f64, pa: f64, pb: f64| servo.pressure_rates(x(t), v(t), (pa, pb), none);
    while t < 0.05 {
        let k1 = rates(t, pa, pb);
        let k2 = rates(t + dt / 2.0, pa + dt / 2.0 * k1.0, pb + dt / 2.0 * k1.1);
        let k3 = rates(t + dt / 2.0, pa + dt / 2.0 * k2.0, pb + dt / 2.0 * k2.1);
        let k4 = rates(t + dt, pa + dt * k3.0, pb + dt * k3.1);
        pa += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        pb += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        t += dt;
    }
    let (va0, vb0) = servo.chamber_volumes(0.0);
    let (va, vb) = servo.chamber_volumes(x(t));
    let beta = servo.params().bulk_modulus;
    let (ea, eb) = (10e6 - beta * (va / va0).ln(), 10e6 - beta * (vb / vb0).ln());
    assert!((pa - 10e6).abs() > 1e5, "the test must move the pressures");
    assert!((pa - ea).abs() < 1e-3 && (pb - eb).abs() < 1e-3, "{pa} vs {ea}, {pb} vs {eb}");
}

#[test]
fn pressures_and_spool_respect_their_limits() {
    let servo = Servo::new(spec_servo()).unwrap();
    let p = *servo.params();
    let none = ValveFlows { into_a: 0.0, out_of_b: 0.0 };
    // Piston extending fast: A expands (would drop below tank), B compresses.
    let (ra, rb) = servo.pressure_rates(0.0, 1.0, (p.tank_pressure, p.supply_pressure), none);
    assert_eq!((ra, rb), (0.0, 0.0));
    assert_eq!(servo.spool_acceleration(p.spool_limit, 0.0, 1.0), 0.0);
    assert!(servo.spool_acceleration(p.spool_limit, 0.0, 0.0) < 0.0);
}

#[test]
fn bad_servo_parameters_are_named() {
    let mut p = spec_servo();
    p.tank_pressure = 30e6;
    let err = Servo::new(p).unwrap_err().to_string();
    assert!(err.contains("tank_pressure"), "{err}");
    let mut p = spec_servo();
    p.bulk_modulus = 0.0;
    assert!(Servo::new(p).unwrap_err().to_string().contains("bulk_modulus"));
}
