//! The coupled plant (SPEC §4): static equilibrium and right-hand side.

use moldosc_core::beam::{self, FdScheme};
use moldosc_core::{Plant, Servo};

mod common;
use common::{nucor, spec_servo};

fn plant(spool_dynamics: bool) -> Plant {
    let beam = beam::finite_difference(nucor(), 35, FdScheme::Staggered).unwrap();
    Plant::new(beam, Servo::new(spec_servo()).unwrap(), spool_dynamics)
}

#[test]
fn equilibrium_is_a_rest_point() {
    for dynamics in [true, false] {
        let plant = plant(dynamics);
        let (state, command) = plant.equilibrium(1e-3).unwrap();
        let mut rate = vec![0.0; plant.state_len()];
        plant.rhs(&state, command, &mut rate).unwrap();
        let nq = plant.beam_dofs();
        // Accelerations relative to g, pressure rates relative to 1 MPa/s.
        let worst_acc = rate[nq..2 * nq + 2].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(worst_acc < 1e-6 * 9.81, "acceleration {worst_acc}");
        let h = 2 * nq;
        assert!(rate[h + 2].abs() < 1.0 && rate[h + 3].abs() < 1.0, "{:?}", &rate[h..]);
    }
}

#[test]
fn chamber_pressures_carry_the_held_weight() {
    let plant = plant(true);
    let (state, command) = plant.equilibrium(0.0).unwrap();
    let out = plant.outputs(&state, command);
    let p = nucor();
    // The beam pushes the piston up with about the mold's weight (SPEC §4), so
    // the rod side must pull: a (P_A − P_B) = (m + m_end) g − F_b < 0.
    let moving = spec_servo().piston_mass + plant.beam().piston_end_mass();
    let net = plant.servo().hydraulic_force(out.pressure_a, out.pressure_b);
    assert!((net - (moving * p.gravity - out.beam_force)).abs() < 1e-6 * net.abs());
    assert!((out.beam_force / (p.mold_mass * p.gravity) - 1.0).abs() < 1e-3);
    assert!(out.pressure_b > out.pressure_a);
    // The mold hangs at the beam's static sag.
    let sag = plant.beam().static_response(0.0, p.gravity).unwrap().mold;
    assert_eq!(out.mold, sag);
}

#[test]
fn piston_outside_the_stroke_is_an_error() {
    let plant = plant(true);
    let (mut state, command) = plant.equilibrium(0.0).unwrap();
    state[2 * plant.beam_dofs()] = 0.02;
    let mut rate = vec![0.0; plant.state_len()];
    let err = plant.rhs(&state, command, &mut rate).unwrap_err().to_string();
    assert!(err.contains("piston position"), "{err}");
}
