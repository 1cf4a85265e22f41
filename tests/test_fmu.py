"""The plant as an FMI 2.0 co-simulation FMU, checked with FMPy (a client
nobody here wrote): validation, simulation against `moldosc simulate`, FMU
state round trips, a closed loop driven from Python, and FMI-style errors."""

from ctypes import byref

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from moldosc.cli import main  # noqa: E402
from moldosc.config import load_preset  # noqa: E402
from moldosc.simulate import simulate  # noqa: E402

DT = 5e-4


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu")
    paths = {}
    for preset in ("nucor-testbed", "nucor-caster", "severstal"):
        for controller in ("none", "p", "imc"):
            path = out / f"{preset}-{controller}.fmu"
            assert main(["fmu", "export", preset, "--controller", controller, "--out", str(path)]) == 0
            paths[preset, controller] = path
    return paths


def test_every_export_validates_without_problems(exported):
    for (preset, controller), path in exported.items():
        assert validate_fmu(str(path)) == [], (preset, controller)
    md = read_model_description(str(exported["nucor-testbed", "p"]))
    names = {v.name: v for v in md.modelVariables}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canHandleVariableCommunicationStepSize
    assert {"r", "x_p", "x_m", "v_m", "P_A", "P_B", "x_s"} <= set(names) and "u" not in names
    assert names["beam.mold_mass"].causality == "parameter" and names["beam.mold_mass"].unit == "kg"
    assert float(names["beam.mold_mass"].start) == pytest.approx(2162.9957, rel=1e-6)  # matched to 9.2 Hz
    assert "u" in {v.name for v in read_model_description(str(exported["nucor-testbed", "none"])).modelVariables}


def _reference_input(t):
    return np.array(list(zip(t, 3e-3 * np.sin(2 * np.pi * 4.6 * t))), dtype=[("time", float), ("r", float)])


@pytest.mark.parametrize("controller", ["p", "imc"])
def test_simulation_through_the_fmu_matches_moldosc_simulate(exported, controller):
    t = np.arange(0, 2.0 + DT / 2, DT)
    res = simulate_fmu(str(exported["nucor-testbed", controller]), stop_time=2.0, step_size=DT, output_interval=DT,
                       input=_reference_input(t), output=["x_p", "x_m", "v_m", "P_A"])
    ref = simulate(load_preset("nucor-testbed").with_section("operation", controller=controller), 2.0).signals
    n = len(ref["time"])
    assert np.allclose(res["time"][:n], ref["time"])
    for fmu_name, name, tol in (("x_p", "piston", 1e-12), ("x_m", "mold", 1e-12), ("v_m", "mold_velocity", 1e-10),
                                ("P_A", "pressure_a", 1e-3)):
        assert np.max(np.abs(res[fmu_name][:n] - ref[name])) < tol, fmu_name


def _slave(path, tmp_path, log=None):
    unzipped = extract(str(path), str(tmp_path / path.stem))
    md = read_model_description(unzipped)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="test")
    callbacks = None
    if log is not None:
        from fmpy.logging import addLoggerProxy

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, cat, msg: log.append((status, msg.decode())))
        addLoggerProxy(byref(callbacks))
    slave.instantiate(callbacks=callbacks)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    return slave, vrs, unzipped


def _start(slave):
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()


def test_fmu_state_round_trips_and_serializes(exported, tmp_path):
    slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path)
    _start(slave)
    t = 0.0
    for _ in range(400):
        slave.setReal([vr["r"]], [3e-3 * np.sin(2 * np.pi * 4.6 * t)])
        slave.doStep(t, DT)
        t += DT
    saved = slave.getFMUstate()
    blob = slave.serializeFMUstate(saved)

    def run_on(t0):
        out, tt = [], t0
        for _ in range(200):
            slave.setReal([vr["r"]], [3e-3 * np.sin(2 * np.pi * 4.6 * tt)])
            slave.doStep(tt, DT)
            tt += DT
            out.append(slave.getReal([vr["x_p"], vr["x_m"]]))
        return np.array(out)

    first = run_on(t)
    slave.setFMUstate(saved)
    assert slave.getReal([vr["time"]])[0] == pytest.approx(t)
    np.testing.assert_array_equal(run_on(t), first)
    restored = slave.deSerializeFMUstate(blob)
    slave.setFMUstate(restored)
    np.testing.assert_array_equal(run_on(t), first)
    slave.freeFMUstate(saved)
    slave.freeFMUstate(restored)
    slave.terminate()
    slave.freeInstance()


def test_a_p_controller_outside_the_fmu_reproduces_the_internal_one(exported, tmp_path):
    slave, vr, _ = _slave(exported["nucor-testbed", "none"], tmp_path)
    gain = 0.6
    # Start where the internal loop rests: u_hold = K (r(0) − x_p), with u_hold the
    # spool position that holds the weight (the FMU's command at rest).
    _start(slave)
    holding = slave.getReal([vr["u_applied"]])[0]
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["initial_piston_position"]], [-holding / gain])
    slave.exitInitializationMode()
    x_p, t, trace = slave.getReal([vr["x_p"]])[0], 0.0, []
    for _ in range(4000):
        u = gain * (3e-3 * np.sin(2 * np.pi * 4.6 * t) - x_p)
        trace.append(x_p)
        slave.setReal([vr["u"]], [u])
        slave.doStep(t, DT)
        t += DT
        x_p = slave.getReal([vr["x_p"]])[0]
    slave.terminate()
    slave.freeInstance()
    ref = simulate(load_preset("nucor-testbed").with_section("operation", controller="p"), 2.0).signals
    assert np.max(np.abs(np.array(trace) - ref["piston"][:4000])) < 1e-12


def test_parameters_are_tunable_before_initialization_only(exported, tmp_path):
    log = []
    slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path, log)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["controller.gain"]], [0.3])
    slave.exitInitializationMode()
    t = 0.0
    xs = []
    for _ in range(4000):
        slave.setReal([vr["r"]], [3e-3 * np.sin(2 * np.pi * 4.6 * t)])
        slave.doStep(t, DT)
        t += DT
        xs.append(slave.getReal([vr["x_p"]])[0])
    ref = simulate(load_preset("nucor-testbed").with_section("operation", controller="p", gain=0.3), 2.0).signals
    assert np.max(np.abs(np.array(xs)[:-1] - ref["piston"][1:])) < 1e-12  # xs[k] is at (k + 1)·dt
    with pytest.raises(FMICallException):
        slave.setReal([vr["beam.mold_mass"]], [2300.0])
    assert any(status == 3 and "fixed parameter" in msg for status, msg in log)
    slave.terminate()
    slave.freeInstance()


def test_bad_calls_and_non_finite_inputs_are_errors_not_crashes(exported, tmp_path):
    log = []
    slave, vr, _ = _slave(exported["nucor-testbed", "none"], tmp_path, log)
    with pytest.raises(FMICallException):
        slave.doStep(0.0, DT)  # before initialization
    _start(slave)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(FMICallException):
            slave.setReal([vr["u"]], [bad])
    with pytest.raises(FMICallException):
        slave.doStep(1.0, DT)  # not the FMU's current time
    with pytest.raises(FMICallException):
        slave.getReal([9999])
    slave.doStep(0.0, DT)  # still usable after the refused calls
    messages = " | ".join(msg for _, msg in log)
    assert "fmi2DoStep is not allowed in state Instantiated" in messages
    assert "u = NaN rejected: must be finite" in messages and "unknown value reference 9999" in messages
    slave.freeInstance()


def test_a_valve_held_open_leaves_the_piston_on_its_end_stop(exported, tmp_path):
    """Any command with a non-zero mean failed the step once the piston reached its stroke (0.65 s at full
    opening). The FMU has the preset's end stops (end_stops.model = "auto"): the piston rests on the stop and
    comes back off it; an FMU exported with end_stops.model = "error" keeps the offline studies' error."""
    testbed = load_preset("nucor-testbed")
    slave, vr, _ = _slave(exported["nucor-testbed", "none"], tmp_path)
    _start(slave)
    t = 0.0

    def hold(u, seconds):
        nonlocal t
        slave.setReal([vr["u"]], [u])
        for _ in range(round(seconds / DT)):
            slave.doStep(t, DT)
            t += DT
        return slave.getReal([vr["x_p"]])[0]

    on_stop = hold(1e-3, 2.0)
    assert testbed.end_stops.position < on_stop < testbed.servo.half_stroke
    assert hold(-0.3e-3, 0.2) < testbed.end_stops.position - 1e-3
    slave.terminate()
    slave.freeInstance()
    strict = tmp_path / "strict.fmu"
    assert main(["fmu", "export", "nucor-testbed", "--controller", "none", "--set", "end_stops.model=error",
                 "--out", str(strict)]) == 0
    log = []
    slave, vr, _ = _slave(strict, tmp_path, log)
    _start(slave)
    t = 0.0
    with pytest.raises(FMICallException):
        hold(1e-3, 2.0)
    assert "end of its stroke" in " | ".join(msg for _, msg in log)
    slave.freeInstance()


def test_inputs_and_experiment_times_outside_what_the_plant_can_do_are_refused(exported, tmp_path):
    """`u` beyond the spool's travel (`r` beyond the stroke) is fmi2Error and the input keeps its value; a start
    time too large for a double to resolve the 0.5 ms sample clock (1e300 s), or a stop time before the start,
    is refused at fmi2SetupExperiment."""
    log = []
    slave, vr, _ = _slave(exported["nucor-testbed", "none"], tmp_path / "times", log)
    for start, stop in ((1e300, None), (1e7, None), (5.0, 1.0)):
        with pytest.raises(FMICallException):
            slave.setupExperiment(startTime=start, stopTime=stop)
    messages = " | ".join(msg for _, msg in log)
    assert "start time 1e300 s: must be finite and within ±2.2518e6 s" in messages
    assert "stop time 1 s: must be finite and not before the start time 5 s" in messages
    slave.setupExperiment(startTime=1e6)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    held = slave.getReal([vr["u"]])[0]
    with pytest.raises(FMICallException):
        slave.setReal([vr["u"]], [0.5])
    assert slave.getReal([vr["u"]])[0] == held
    assert "u = 0.5 m rejected: beyond the spool's travel" in " | ".join(msg for _, msg in log)
    slave.doStep(1e6, DT)  # a million seconds in, the clock still takes its steps
    slave.doStep(1e6 + DT, DT)
    slave.freeInstance()
    log.clear()
    slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path / "reference", log)
    _start(slave)
    with pytest.raises(FMICallException):
        slave.setReal([vr["r"]], [0.02])
    assert "r = 0.02 m rejected: beyond the piston's half stroke" in " | ".join(msg for _, msg in log)
    slave.freeInstance()


def test_variable_communication_steps_keep_the_controller_clock(exported, tmp_path):
    """Steps of 0.3/0.7 ms against 0.5 ms, a held 1 mm reference: the internal
    2 kHz controller samples on its own grid either way."""
    results = []
    for steps in ([DT], [3e-4, 7e-4]):
        slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path / str(len(steps)))
        _start(slave)
        slave.setReal([vr["r"]], [1e-3])
        t, k = 0.0, 0
        while t < 0.2 - 1e-12:
            h = steps[k % len(steps)]
            slave.doStep(t, h)
            t += h
            k += 1
        results.append(slave.getReal([vr["x_p"], vr["x_m"]]))
        slave.terminate()
        slave.freeInstance()
    assert np.max(np.abs(np.subtract(*results))) < 1e-7


def test_export_errors_are_clear(tmp_path, capsys):
    assert main(["fmu", "export", "nucor-testbed", "--out", str(tmp_path / "x.zip")]) == 2
    assert "ends in .fmu" in capsys.readouterr().err
    assert main(["fmu", "export", "nucor-testbed", "--set", "beam.mold_mass=-1", "--out", str(tmp_path / "x.fmu")]) == 2
    assert "beam.mold_mass = -1" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_the_fmu_reproduces_the_testbed_case(exported, testbed_case):
    """The whole case (default duration) through the P + filter FMU: the same
    signals as the library's run, so the same harmonics."""
    from moldosc.analysis.summary import summarize

    ref = testbed_case.filtered.result.signals
    stop = float(ref["time"][-1])
    t = np.arange(0, stop + DT / 2, DT)
    res = simulate_fmu(str(exported["nucor-testbed", "imc"]), stop_time=stop, step_size=DT, output_interval=DT,
                       input=_reference_input(t), output=["x_p", "x_m", "v_m"])
    n = len(ref["time"])
    for fmu_name, name in (("x_p", "piston"), ("x_m", "mold")):
        assert np.max(np.abs(res[fmu_name][:n] - ref[name])) < 1e-12, fmu_name
    signals = {"time": res["time"][:n], "piston": res["x_p"][:n], "mold": res["x_m"][:n],
               "mold_velocity": res["v_m"][:n], "piston_velocity": np.gradient(res["x_p"][:n], DT)}
    s = summarize(signals, 4.6, testbed_case.plant.operation.casting_speed)
    assert s.mold.position.amplitude(2) == pytest.approx(testbed_case.filtered.summary.mold.position.amplitude(2),
                                                         rel=1e-6)


def test_a_coarser_beam_exports_and_runs(tmp_path):
    path = tmp_path / "coarse.fmu"
    assert main(["fmu", "export", "severstal", "--n", "20", "--out", str(path)]) == 0
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert "fd n = 20" in md.description
    u = np.array([(0.0, 0.0), (1.0, 0.0)], dtype=[("time", float), ("u", float)])
    res = simulate_fmu(str(path), stop_time=0.5, step_size=DT, input=u, output=["x_p", "x_m"])
    # Spool centred (u = 0 instead of the holding command): the piston creeps, slowly.
    assert np.all(np.isfinite(res["x_m"])) and abs(res["x_p"][-1]) < 1e-2


def test_outputs_are_readable_in_initialization_mode(exported, tmp_path):
    """The outputs are InitialUnknowns: an importer may read them between enter and exit of Initialization
    Mode. They are the static equilibrium of the parameters set so far, the values after exit."""
    slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path)
    outputs = [vr[name] for name in ("x_p", "x_m", "P_A", "P_B")]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["r"]], [1e-3])
    first = slave.getReal(outputs)
    slave.setReal([vr["beam.mold_mass"]], [2400.0])
    during = slave.getReal(outputs)
    # The P loop's static error holds the piston a fraction of a micrometre off r.
    assert abs(during[0] - 1e-3) < 1e-6 and during[2] != first[2], "a heavier mold: other pressures"
    slave.exitInitializationMode()
    assert slave.getReal(outputs) == during
    slave.terminate()
    slave.freeInstance()


def test_a_state_saved_before_initialization_takes_its_parameters_back(exported, tmp_path):
    slave, vr, _ = _slave(exported["nucor-testbed", "p"], tmp_path)
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["controller.gain"]], [0.3])
    before = slave.getFMUstate()
    serialized = slave.serializeFMUstate(before)
    slave.setReal([vr["controller.gain"]], [0.9])
    slave.setFMUstate(before)
    assert slave.getReal([vr["controller.gain"]]) == [0.3]
    slave.setReal([vr["controller.gain"]], [0.9])
    slave.setFMUstate(slave.deSerializeFMUstate(serialized))
    assert slave.getReal([vr["controller.gain"]]) == [0.3]
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    t = 0.0
    for _ in range(200):
        slave.setReal([vr["r"]], [3e-3 * np.sin(2 * np.pi * 4.6 * t)])
        slave.doStep(t, DT)
        t += DT
    ref = simulate(load_preset("nucor-testbed").with_section("operation", controller="p", gain=0.3), 0.2).signals
    assert slave.getReal([vr["x_p"]])[0] == pytest.approx(ref["piston"][200], abs=1e-12)
    slave.freeFMUstate(before)
    slave.terminate()
    slave.freeInstance()


def test_the_valve_input_starts_at_the_holding_command(exported, tmp_path):
    """Without a controller, `u` starts (in the model description and the instance) at the spool command that
    holds the piston at rest: an importer that leaves it sees the piston stay, not creep."""
    unzipped = extract(str(exported["nucor-testbed", "none"]), str(tmp_path / "md"))
    start = float(next(v.start for v in read_model_description(unzipped).modelVariables if v.name == "u"))
    slave, vr, _ = _slave(exported["nucor-testbed", "none"], tmp_path)
    assert slave.getReal([vr["u"]]) == [start] and start != 0.0
    _start(slave)
    assert slave.getReal([vr["u"]]) == [start]
    t = 0.0
    for _ in range(2000):
        slave.doStep(t, DT)
        t += DT
    assert abs(slave.getReal([vr["x_p"]])[0]) < 1e-9, "1 s with u left alone: the piston is where it started"
    slave.terminate()
    slave.freeInstance()


def test_the_binary_needs_no_glibc_newer_than_2_17(exported, tmp_path):
    """The FMU's library is linked against the glibc 2.17 baseline (zig, `scripts/setup.sh`): before, it needed
    2.35 and did not load on Debian 11, Ubuntu 20.04 or RHEL 8/9. Every versioned glibc symbol it imports
    (objdump -T) is at most GLIBC_2.17."""
    import re
    import shutil
    import subprocess
    import zipfile

    if shutil.which("objdump") is None:
        pytest.skip("objdump (binutils) is needed to read the library's symbol versions")
    with zipfile.ZipFile(exported["nucor-testbed", "none"]) as fmu:
        library = tmp_path / "moldosc_plant.so"
        library.write_bytes(fmu.read("binaries/linux64/moldosc_plant.so"))
    table = subprocess.run(["objdump", "-T", str(library)], capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(p) for p in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", table)}
    assert versions and max(versions) <= (2, 17), sorted(versions)
    assert "fmi2DoStep" in table


def test_a_skewed_waveform_exports_with_r_its_input_and_mold_tracking_is_refused(tmp_path, capsys):
    """The FMU's input stays r: a P FMU of the non-sinusoidal case, driven by the skewed reference sampled by
    the importer, runs as `moldosc simulate` runs it with the waveform inside; the mold-tracking law, which
    follows the spec's waveform phase, is refused at export with the reason."""
    import json

    from moldosc import _core

    path = tmp_path / "skewed-p.fmu"
    assert main(["fmu", "export", "nucor-testbed-nonsinusoidal", "--controller", "p", "--out", str(path)]) == 0
    assert validate_fmu(str(path)) == []
    plant = load_preset("nucor-testbed-nonsinusoidal").with_section("operation", controller="p")
    ref = simulate(plant, 1.0).signals
    t = np.arange(0, 1.0 + DT / 2, DT)
    op = plant.operation
    w, _ = _core.waveform_values(json.dumps(op.waveform.to_spec()), 2 * np.pi * op.reference_frequency * t)
    r = np.array(list(zip(t, op.reference_amplitude * w)), dtype=[("time", float), ("r", float)])
    res = simulate_fmu(str(path), stop_time=1.0, step_size=DT, output_interval=DT, input=r, output=["x_p", "x_m"])
    n = len(ref["time"])
    assert np.max(np.abs(res["x_m"][:n] - ref["mold"])) < 1e-9
    refused = tmp_path / "tracking.fmu"
    assert main(["fmu", "export", "nucor-testbed-nonsinusoidal", "--controller", "mold-tracking",
                 "--out", str(refused)]) == 2
    err = capsys.readouterr().err
    assert "follows the phase of the spec's waveform" in err and err.count("\n") == 1
    assert not refused.exists()


def test_friction_rides_in_the_fmu_with_its_parameters_and_an_external_force_input(tmp_path):
    path = tmp_path / "friction.fmu"
    assert main(["fmu", "export", "nucor-testbed-friction", "--controller", "p", "--external-force",
                 "--out", str(path)]) == 0
    assert not validate_fmu(str(path))
    friction = load_preset("nucor-testbed-friction").friction
    vc = load_preset("nucor-testbed-friction").operation.casting_speed
    c = friction.viscous_coefficient

    def law(v_m, solid):
        v_rel = v_m + vc
        return -(c * v_rel + solid * np.tanh(v_rel / friction.regularization_speed))

    log = []
    slave, vr, _ = _slave(path, tmp_path, log)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["friction.solid_force"]], [2000.0])
    slave.setReal([vr["F_ext"]], [-500.0])  # the start the equilibrium carries
    slave.exitInitializationMode()
    f_mold, v_m = slave.getReal([vr["F_mold"], vr["v_m"]])
    assert abs(v_m) < 1e-9  # at rest: the equilibrium holds the drag and F_ext
    # The modal model evaluates the friction at the kept modes' velocity; the output v_m adds the dropped
    # modes' quasi-static rate (docs/extending-forces.md): they differ by millionths.
    assert f_mold == pytest.approx(law(v_m, 2000.0) - 500.0, rel=1e-6)
    t, worst = 0.0, 0.0
    for k in range(2000):
        slave.setReal([vr["r"]], [3e-3 * np.sin(2 * np.pi * 4.6 * t)])
        if k == 1000:
            slave.setReal([vr["F_ext"]], [1500.0])
        slave.doStep(t, DT)
        t += DT
        f_mold, v_m, f_ext = slave.getReal([vr["F_mold"], vr["v_m"], vr["F_ext"]])
        worst = max(worst, abs(f_mold - law(v_m, 2000.0) - f_ext))
    assert worst < 1e-4 * 2000.0, worst
    assert f_ext == 1500.0
    # The state carries F_ext: restored, the steps that follow repeat.
    saved = slave.getFMUstate()
    slave.setReal([vr["F_ext"]], [0.0])
    slave.setFMUstate(saved)
    assert slave.getReal([vr["F_ext"]])[0] == 1500.0
    with pytest.raises(FMICallException):
        slave.setReal([vr["F_ext"]], [float("nan")])
    slave.freeFMUstate(saved)
    slave.terminate()
    slave.freeInstance()
    # A friction parameter outside the configuration's range is refused where it is set, with its key.
    log = []
    slave, vr, _ = _slave(path, tmp_path, log)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        slave.setReal([vr["friction.film_thickness"]], [0.0])
    assert any("friction.film_thickness = 0 m rejected" in msg for _, msg in log), log
    slave.freeInstance()


def test_an_experiment_that_ends_before_a_friction_event_is_refused_as_simulate_refuses_it(tmp_path):
    # The preset's step of the solid friction at 20 s: a 12 s experiment never reaches it (dropped without a word
    # before); the core's rule for a run of known length, the one `simulate --duration 12` applies.
    path = tmp_path / "friction.fmu"
    assert main(["fmu", "export", "nucor-testbed-friction", "--controller", "p", "--out", str(path)]) == 0
    log = []
    slave, _, _ = _slave(path, tmp_path, log)
    with pytest.raises(FMICallException):
        slave.setupExperiment(startTime=0.0, stopTime=12.0)
    assert any("events[0].time_s" in msg and "never happens" in msg for _, msg in log), log
    slave.freeInstance()
    slave, _, _ = _slave(path, tmp_path / "again", [])
    slave.setupExperiment(startTime=0.0, stopTime=25.0)  # it reaches the step: accepted
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.terminate()
    slave.freeInstance()
