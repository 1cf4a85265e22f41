//! Force elements through the public door: a smooth Coulomb-like friction on
//! the mold (nonlinear) and an extra damper at the mold (linear).

use std::sync::Arc;

use moldosc_core::beam::{self, FdScheme};
use moldosc_core::control::ControlLaw;
use moldosc_core::forces::SpringDamper;
use moldosc_core::simulation::{Control, Options, Reference, Simulation, MODAL_ETD2};
use moldosc_core::{BeamParams, ForceElement, ForceKind, Plant, Servo, Site};

mod common;
use common::{nucor, spec_servo};

/// Friction, smoothed: `F = −F₀ tanh(v / v₀)` at `site`.
#[derive(Debug)]
struct SmoothFriction {
    site: Site,
    /// Sliding force \[N\].
    f0: f64,
    /// Velocity of the smoothing \[m/s\].
    v0: f64,
}

impl ForceElement for SmoothFriction {
    fn name(&self) -> &str {
        "smooth friction"
    }
    fn site(&self) -> Site {
        self.site
    }
    fn kind(&self) -> ForceKind {
        ForceKind::Nonlinear {
            stiffness_bound: 0.0,
            damping_bound: self.f0 / self.v0,
        }
    }
    fn force(&self, _time: f64, _position: f64, velocity: f64) -> f64 {
        -self.f0 * (velocity / self.v0).tanh()
    }
}

fn plant(params: BeamParams, forces: Vec<Arc<dyn ForceElement>>) -> Plant {
    let beam = beam::finite_difference(params, 20, FdScheme::Staggered).unwrap();
    let mut plant = Plant::new(beam, Servo::new(spec_servo()).unwrap(), true);
    for f in forces {
        plant = plant.with_force(f).unwrap();
    }
    plant
}

/// Mold positions of 1 s of the testbed's P loop (K = 0.6, 2 kHz, 3 mm at 4.6 Hz).
fn run(plant: Plant, integrator: &str) -> Vec<f64> {
    let control = Control::Discrete {
        law: ControlLaw::proportional(0.6).unwrap().into(),
        rate_hz: 2000.0,
    };
    let options = Options {
        integrator: integrator.to_string(),
        ..Options::default()
    };
    let reference = Reference::sinusoid(3e-3, 4.6, 0.0).unwrap();
    let mut sim = Simulation::new(plant, control, reference, &options).unwrap();
    let mut mold = Vec::new();
    sim.run(2000, |s| mold.push(s.plant.mold)).unwrap();
    mold
}

fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn a_nonlinear_friction_on_the_mold_is_stepped_by_modal_etd2_as_by_rk4() {
    // 2 kN of mold–strand friction, smoothed over 1 cm/s (the mold moves at up to 87 mm/s).
    let friction = || -> Vec<Arc<dyn ForceElement>> {
        vec![Arc::new(SmoothFriction { site: Site::Mold, f0: 2000.0, v0: 0.01 })]
    };
    let full = run(plant(nucor(), friction()), "rk4");
    let modal = run(plant(nucor(), friction()), MODAL_ETD2);
    let free = run(plant(nucor(), vec![]), "rk4");
    let with = max_difference(&full, &modal);
    let effect = max_difference(&full, &free);
    eprintln!("friction at the mold: modal-etd2 vs rk4 {with:.3e} m; effect {effect:.3e} m");
    // Measured: 6.1e-7 m (7.0e-7 m for the same loop without the force); effect 1.5e-3 m.
    assert!(with < 2e-6, "modal-etd2 vs rk4: {with} m");
    assert!(effect > 500.0 * 2e-6, "the friction changes the mold motion by {effect} m only");
    // At the piston (seal friction), where the dropped modes' static correction acts.
    let seal = || -> Vec<Arc<dyn ForceElement>> {
        vec![Arc::new(SmoothFriction { site: Site::Piston, f0: 300.0, v0: 0.005 })]
    };
    let full = run(plant(nucor(), seal()), "rk4");
    let modal = run(plant(nucor(), seal()), MODAL_ETD2);
    let with = max_difference(&full, &modal);
    let effect = max_difference(&full, &free);
    eprintln!("friction at the piston: modal-etd2 vs rk4 {with:.3e} m; effect {effect:.3e} m");
    // Measured: 6.6e-7 m; effect 7.2e-6 m (the P loop holds the piston stiffly).
    assert!(with < 2e-6, "modal-etd2 vs rk4: {with} m");
    assert!(effect > 3e-6, "the seal friction changes the mold motion by {effect} m only");
}

#[test]
fn a_linear_damper_at_the_mold_is_the_mold_damping() {
    let extra = 2000.0;
    let damper = || -> Vec<Arc<dyn ForceElement>> {
        vec![Arc::new(SpringDamper { site: Site::Mold, stiffness: 0.0, damping: extra })]
    };
    let mut damped = nucor();
    damped.mold_damping += extra;
    for integrator in ["rk4", MODAL_ETD2] {
        let by_force = run(plant(nucor(), damper()), integrator);
        let by_param = run(plant(damped, vec![]), integrator);
        let undamped = run(plant(nucor(), vec![]), integrator);
        let (same, effect) = (max_difference(&by_force, &by_param), max_difference(&by_force, &undamped));
        eprintln!("damper, {integrator}: force element vs mold damping {same:.3e} m, effect {effect:.3e} m");
        // Measured: rk4 5e-17 m (round-off: the damper is added after the
        // beam's own damping), modal-etd2 0 (folded into the same damping); effect 3.6e-4 m.
        assert!(same < 1e-14, "{integrator}: {same} m");
        assert!(effect > 1e-4, "{integrator}: {effect} m");
    }
}
