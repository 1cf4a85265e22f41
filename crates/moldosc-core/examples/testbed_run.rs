//! Runs the Nucor testbed case and prints timing and the 9.2 Hz components
//! (a quick look; the Python package does the real analysis).
use moldosc_core::beam::{self, FdScheme};
use moldosc_core::control::{ControlLaw, ImcFilter};
use moldosc_core::simulation::{Control, Options, Reference, Simulation};
use moldosc_core::{BeamParams, Plant, Servo, ServoParams};

fn main() {
    let params = BeamParams {
        youngs_modulus: 200e9, shear_modulus: 77e9, density: 7870.0, area: 0.0088 / 3.0,
        second_moment: 1.7668e-5, inertia_factor: 1.0, shear_coefficient: 0.83, half_length: 0.88,
        mold_mass: 2162.9957, damping_transverse: 10.0, damping_rotational: 10.0,
        mold_damping: 3184.389346091041, gravity: 9.81,
    };
    let servo = ServoParams {
        underlap: 1.27e-6, piston_area: 0.0046, supply_pressure: 20.684e6, tank_pressure: 0.2068e6,
        orifice_coefficient: 3.0e-4, bulk_modulus: 1.5e9, dead_volume_a: 4.713e-5, dead_volume_b: 7.047e-5,
        half_stroke: 0.015, piston_mass: 2.0, piston_friction: 1000.0, spool_frequency: 255.0,
        spool_damping: 0.6, spool_limit: 1e-3, laminar_band: 1e4,
    };
    let imc = std::env::args().any(|a| a == "imc");
    let filters = if imc { vec![ImcFilter::new(std::f64::consts::TAU * 9.2, 0.1).unwrap()] } else { vec![] };
    let plant = Plant::new(beam::finite_difference(params, 35, FdScheme::Staggered).unwrap(), Servo::new(servo).unwrap(), true);
    println!("rate bound {:.4e} 1/s", plant.rate_bound());
    let law = ControlLaw::new(0.6, filters).unwrap();
    let reference = Reference::Sinusoid { amplitude: 3e-3, frequency_hz: 4.6, offset: 0.0 };
    let mut sim = Simulation::new(plant, Control::Discrete { law, rate_hz: 2000.0 }, reference, &Options::default()).unwrap();
    println!("substeps {}", sim.substeps());
    let t0 = std::time::Instant::now();
    let mut xp = vec![]; let mut xm = vec![]; let mut t = vec![];
    sim.run(20000, |s| { t.push(s.time); xp.push(s.plant.piston); xm.push(s.plant.mold); }).unwrap();
    println!("wall {:.2} s", t0.elapsed().as_secs_f64());
    // amplitude at f over the last 46 periods (whole periods of 4.6 Hz => 10 s / ...)
    let n = t.len(); let m = (2000.0 * 10.0 / 4.6) as usize; // 10 periods
    for f in [4.6, 9.2, 13.8] {
        for (name, x) in [("xp", &xp), ("xm", &xm)] {
            let (mut c, mut s) = (0.0, 0.0);
            for k in n - m..n { let w = std::f64::consts::TAU * f * t[k]; c += x[k] * w.cos(); s += x[k] * w.sin(); }
            println!("{name} {f} Hz: {:.5} mm", 2.0 * (c * c + s * s).sqrt() / m as f64 * 1e3);
        }
    }
}
