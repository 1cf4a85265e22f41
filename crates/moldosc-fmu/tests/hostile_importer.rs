//! What an importer that breaks FMI 2.0's rules gets: fmi2Error (or a null instance), never a crash, a
//! run of days, or a step past the stop time. The `fmi2*` functions are called as a C importer would,
//! on an instance made from a resources folder written here (no logger: the messages are checked on
//! `Instance`, below, and through FMPy's logger in `tests/test_fmu_hostile.py`).

use std::ffi::{c_void, CString};
use std::ptr::{null, null_mut};

use moldosc_plant::api::*;
use moldosc_plant::instance::{Instance, MAX_STEP_S};
use moldosc_plant::variables::variables;
use moldosc_plant::{model_description, FmuConfig, RANGES_RESOURCE, SPEC_RESOURCE};

const SPEC: &str = include_str!("data/nucor-testbed-imc.json");
/// Two of the configuration's ranges (moldosc.fmu passes them all at export).
const RANGES: &str = r#"{"beam.area": {"min": 1e-8, "max": 10.0},
                         "controller.imc_zeta": {"min": 0.0, "max": 1.0, "min_exclusive": true}}"#;

fn config() -> FmuConfig {
    FmuConfig::parse(SPEC).unwrap().with_ranges(RANGES).unwrap()
}

fn vr(config: &FmuConfig, name: &str) -> u32 {
    variables(config).iter().find(|v| v.name == name).expect(name).value_reference
}

/// Instantiates from a resources folder of the fixture, removed again (the FMU reads it at instantiation only).
unsafe fn instantiate(test: &str, guid: Option<&str>) -> *mut c_void {
    let dir = std::env::temp_dir().join(format!("moldosc-fmu-hostile-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(SPEC_RESOURCE), SPEC).unwrap();
    std::fs::write(dir.join(RANGES_RESOURCE), RANGES).unwrap();
    let (name, location) = (CString::new(test).unwrap(), CString::new(format!("file://{}", dir.display())).unwrap());
    let guid = guid.map(|g| CString::new(g).unwrap());
    let c = fmi2Instantiate(name.as_ptr(), 1, guid.as_ref().map_or(null(), |g| g.as_ptr()), location.as_ptr(), null(), 0, 0);
    std::fs::remove_dir_all(&dir).unwrap();
    c
}

/// An instance in step mode at t = 0, its experiment ending at `stop` if given.
unsafe fn running(test: &str, stop: Option<f64>) -> *mut c_void {
    let c = instantiate(test, Some(&config().guid()));
    assert!(!c.is_null());
    assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, c_int(stop.is_some()), stop.unwrap_or(0.0)), OK);
    assert_eq!(fmi2EnterInitializationMode(c), OK);
    assert_eq!(fmi2ExitInitializationMode(c), OK);
    c
}

fn c_int(b: bool) -> std::ffi::c_int {
    std::ffi::c_int::from(b)
}

#[test]
fn a_null_guid_is_refused_at_instantiation() {
    // Before: a null GUID skipped the check, so any description could drive this binary.
    unsafe {
        assert!(instantiate("null-guid", None).is_null());
        assert!(instantiate("wrong-guid", Some("{00000000-0000-0000-0000-000000000000}")).is_null());
        let c = instantiate("right-guid", Some(&config().guid()));
        assert!(!c.is_null());
        fmi2FreeInstance(c);
    }
}

#[test]
fn a_freed_instance_is_no_instance() {
    // Before: the second free aborted the process (glibc "double free"), and a step after the free
    // read freed memory and answered fmi2OK.
    unsafe {
        let c = running("freed", None);
        assert_eq!(fmi2DoStep(c, 0.0, 5e-4, 1), OK);
        fmi2FreeInstance(c);
        fmi2FreeInstance(c);
        assert_eq!(fmi2DoStep(c, 5e-4, 5e-4, 1), ERROR);
        let (vr, mut value) = (10u32, 0.0);
        assert_eq!(fmi2GetReal(c, &vr, 1, &mut value), ERROR);
        assert_eq!(fmi2Terminate(c), ERROR);
        assert_eq!(fmi2Reset(c), ERROR);
        // A pointer that was never an instance.
        let garbage = 0x5eed_0000usize as *mut c_void;
        assert_eq!(fmi2DoStep(garbage, 0.0, 5e-4, 1), ERROR);
        fmi2FreeInstance(garbage);
    }
}

#[test]
fn a_pointer_that_is_no_live_state_is_an_error() {
    // Before: fmi2SetFMUstate read a garbage pointer as a state (a segfault) and fmi2FreeFMUstate freed it.
    unsafe {
        let c = running("states", None);
        let garbage = 0xdead_bee0usize as *mut c_void;
        assert_eq!(fmi2SetFMUstate(c, garbage), ERROR);
        let mut size = 0usize;
        assert_eq!(fmi2SerializedFMUstateSize(c, garbage, &mut size), ERROR);
        let mut bytes = [0 as std::ffi::c_char; 8];
        assert_eq!(fmi2SerializeFMUstate(c, garbage, bytes.as_mut_ptr(), 8), ERROR);
        let mut slot = garbage;
        assert_eq!(fmi2GetFMUstate(c, &mut slot), ERROR, "a non-null *state must be one of ours");
        assert_eq!(fmi2FreeFMUstate(c, &mut slot), ERROR);
        assert_eq!(slot, garbage, "a refused pointer is left as it was");
        // A real state works, and is no state once freed.
        let mut state = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut state), OK);
        assert_eq!(fmi2GetFMUstate(c, &mut state), OK, "overwriting our own state is allowed");
        assert_eq!(fmi2SetFMUstate(c, state), OK);
        let freed = state;
        assert_eq!(fmi2FreeFMUstate(c, &mut state), OK);
        assert!(state.is_null());
        assert_eq!(fmi2SetFMUstate(c, freed), ERROR);
        let mut again = freed;
        assert_eq!(fmi2FreeFMUstate(c, &mut again), ERROR, "a state freed twice");
        // The states an importer leaves are freed with their instance (and are no states after it).
        let mut left = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut left), OK);
        let other = running("states-other", None);
        assert_eq!(fmi2SetFMUstate(other, left), OK, "a live state of the same FMU serves another instance");
        fmi2FreeInstance(c);
        assert_eq!(fmi2SetFMUstate(other, left), ERROR);
        fmi2FreeInstance(other);
    }
}

#[test]
fn no_step_goes_past_the_stop_time() {
    // Before: the stop time was checked at fmi2SetupExperiment but not kept, and doStep(0, 0.02) was fmi2OK.
    unsafe {
        let c = running("stop", Some(0.01));
        assert_eq!(fmi2DoStep(c, 0.0, 0.02, 1), ERROR);
        // The instance goes on: the master's `t += h` reaches the stop time, rounding and all.
        let mut t = 0.0;
        for _ in 0..20 {
            assert_eq!(fmi2DoStep(c, t, 5e-4, 1), OK, "t = {t}");
            t += 5e-4;
        }
        assert!(t != 0.01, "the accumulated time is off the stop time by rounding ({t:e})");
        assert_eq!(fmi2DoStep(c, t, 5e-4, 1), ERROR);
        fmi2FreeInstance(c);
    }
    let mut fmu = Instance::new(config());
    fmu.setup(0.0, Some(0.01)).unwrap();
    fmu.enter_initialization().unwrap();
    fmu.exit_initialization().unwrap();
    let message = fmu.do_step(0.0, 0.02).unwrap_err().to_string();
    assert!(message.contains("ends at 0.02 s, past the stop time 0.01 s"), "{message}");
}

#[test]
fn one_step_is_bounded() {
    // Before: doStep(0, 1e9) ran for weeks (2 ms of computation per simulated second).
    let started = std::time::Instant::now();
    unsafe {
        let c = running("huge", None);
        assert_eq!(fmi2DoStep(c, 0.0, 1e9, 1), ERROR);
        assert_eq!(fmi2DoStep(c, 0.0, MAX_STEP_S * (1.0 + 1e-12), 1), ERROR);
        assert_eq!(fmi2DoStep(c, 0.0, 5e-4, 1), OK, "the instance goes on");
        fmi2FreeInstance(c);
    }
    assert!(started.elapsed().as_secs_f64() < 5.0);
    let mut fmu = Instance::new(config());
    fmu.setup(0.0, None).unwrap();
    fmu.enter_initialization().unwrap();
    fmu.exit_initialization().unwrap();
    let message = fmu.do_step(0.0, 1e9).unwrap_err().to_string();
    assert!(message.contains("communication step 1e9 s: one fmi2DoStep spans at most 3600 s"), "{message}");
    let xml = model_description(&config());
    assert!(xml.contains("one fmi2DoStep spans at most 3600 s"));
    assert!(xml.contains("<Limits maxCommunicationStepSize=\"3600.0\" unit=\"s\"/>"));
}

#[test]
fn parameters_carry_and_keep_the_configurations_ranges() {
    // Before: the description had no min/max and fmi2SetReal took beam.area = 1000 m².
    let config = config();
    let xml = model_description(&config);
    let area = xml.split("name=\"beam.area\"").nth(1).unwrap().split("</ScalarVariable>").next().unwrap();
    assert!(area.contains("min=\"1e-8\" max=\"10.0\""), "{area}");
    let mut fmu = Instance::new(config.clone());
    let (area, zeta) = (vr(&config, "beam.area"), vr(&config, "controller.imc_zeta"));
    let before = fmu.get_real(area).unwrap();
    let message = fmu.set_real(area, 1000.0).unwrap_err().to_string();
    assert_eq!(message, format!("beam.area = 1000 m2 rejected: must be within 1e-8 … 10 m2 (the configuration's range); \
                                 it keeps {before}"));
    assert_eq!(fmu.get_real(area).unwrap(), before);
    fmu.set_real(area, 10.0).unwrap();
    let message = fmu.set_real(zeta, 0.0).unwrap_err().to_string();
    assert!(message.contains("must be within > 0 and <= 1"), "{message}");
    fmu.set_real(zeta, 1.0).unwrap();
    // A range for no parameter, or one its start value is outside of, is a broken export.
    let bad = FmuConfig::parse(SPEC).unwrap().with_ranges(r#"{"beam.colour": {"min": 0, "max": 1}}"#);
    assert!(bad.unwrap_err().to_string().contains("\"beam.colour\" is not a parameter of this FMU"));
    let bad = FmuConfig::parse(SPEC).unwrap().with_ranges(r#"{"beam.area": {"min": 100, "max": 1000}}"#);
    assert!(bad.unwrap_err().to_string().contains("outside the range"));
}

#[test]
fn a_restored_state_keeps_the_ranges() {
    // A state carries values, not rules: one with a value outside this FMU's range is refused.
    let config = config();
    let mut other = FmuConfig::parse(SPEC).unwrap();
    let area = vr(&config, "beam.area");
    let mut unranged = Instance::new(other.clone());
    unranged.set_real(area, 1000.0).unwrap();
    let saved = unranged.save().unwrap();
    let mut fmu = Instance::new(config);
    let message = fmu.restore(&saved).unwrap_err().to_string();
    assert!(message.contains("the state's beam.area = 1000 m2 is outside"), "{message}");
    // and one within it restores, the ranges still in force after it.
    other.spec.plant.beam.area *= 2.0;
    let saved = Instance::new(other).save().unwrap();
    fmu.restore(&saved).unwrap();
    assert!(fmu.set_real(area, 1000.0).is_err());
}
