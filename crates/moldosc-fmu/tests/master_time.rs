//! An importer's rounding of the communication time must not change the
//! result: the FMU Compliance Checker and OMSimulator form `t += h`, which
//! drifts from the exact `k·h` by rounding; the FMU's sample clock follows
//! its own grid, so both masters get the same outputs, bit for bit.

use moldosc_plant::instance::Instance;
use moldosc_plant::variables::variables;
use moldosc_plant::FmuConfig;

const SPEC: &str = include_str!("data/nucor-testbed-imc.json");

fn reference(k: usize) -> f64 {
    3e-3 * (2.0 * std::f64::consts::PI * 4.6 * k as f64 * 1e-3).sin()
}

/// Runs `steps` steps of 1 ms with the reference of step `k` set before it;
/// `time(k)` is the master's communication time. Returns the mold position after each step.
fn run(steps: usize, mut time: impl FnMut(usize) -> f64) -> Vec<f64> {
    let config = FmuConfig::parse(SPEC).expect("the fixture is a valid spec");
    let vars = variables(&config);
    let vr = |name: &str| vars.iter().find(|v| v.name == name).expect(name).value_reference;
    let (r, x_m) = (vr("r"), vr("x_m"));
    let mut fmu = Instance::new(config);
    fmu.setup(0.0, None).unwrap();
    fmu.enter_initialization().unwrap();
    fmu.exit_initialization().unwrap();
    let mut mold = Vec::with_capacity(steps);
    for k in 0..steps {
        fmu.set_real(r, reference(k)).unwrap();
        fmu.do_step(time(k), 1e-3).unwrap();
        mold.push(fmu.get_real(x_m).unwrap());
    }
    mold
}

#[test]
fn accumulated_and_exact_communication_times_give_the_same_run() {
    // 10⁶ steps of 1 ms (~2 s here): by then `t += h` is off by ~1e-10 s, 200× the old tolerance of
    // 5e-13 s; before the fix the two runs parted at step 6485 (t = 6.5 s).
    same_run(1_000_000);
}

fn same_run(steps: usize) {
    let exact = run(steps, |k| k as f64 * 1e-3);
    let mut t = 0.0;
    let accumulated = run(steps, move |_| {
        let now = t;
        t += 1e-3;
        now
    });
    let drift = {
        let mut t = 0.0f64;
        (0..steps).for_each(|_| t += 1e-3);
        (t - steps as f64 * 1e-3).abs()
    };
    assert!(drift > 5e-13, "the accumulated clock drifts past the old tolerance (drift {drift:e} s)");
    let first = exact.iter().zip(&accumulated).position(|(a, b)| a.to_bits() != b.to_bits());
    assert_eq!(first, None, "first differing step {first:?}");
}
