"""Mold friction (issue 18): the force on the plant, the observer against
its own linear model and against the nonlinear testbed with a caster's
sensor noise, detection of a change, and the friction command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from moldosc.cli import main
from moldosc.config import load_preset
from moldosc.engine import run
from moldosc.errors import ConfigError
from moldosc.friction.metrics import friction_cycles
from moldosc.friction.observer import Measurements, _kalman, estimate_friction, observer_model
from moldosc.friction_case import WARM_UP_PERIODS, analyse, observer_spec
from moldosc.prepare import prepare

PRESET = "nucor-testbed-friction"
#: The simulations start at rest with the oscillation: the analyses leave the plant's start-up out (as the case).
WARM_UP = WARM_UP_PERIODS / 4.6


@pytest.fixture(scope="module")
def plant():
    return load_preset(PRESET)


@pytest.fixture(scope="module")
def model_spec(plant):
    return observer_spec(plant)


def _with_step_at(plant, time_s):
    events = [{"kind": "step", "time": time_s, "change": 0.3}] if time_s is not None else []
    return plant.with_section("friction", events=events)


@pytest.fixture(scope="module")
def stepped(plant):
    """12 s of the testbed with its friction, the solid part 30 % up at 8 s."""
    p = _with_step_at(plant, 8.0)
    return p, run(prepare(p, duration=12.0).spec).signals


def _noisy(signals, sensors, seed):
    rng = np.random.default_rng(seed)

    def read(x, sigma):
        return x + rng.normal(0.0, sigma, x.size)

    return Measurements(time=signals["time"], piston=read(signals["piston"], sensors.position_noise),
                        pressure_a=read(signals["pressure_a"], sensors.pressure_noise_pa),
                        pressure_b=read(signals["pressure_b"], sensors.pressure_noise_pa),
                        mold=read(signals["mold"], sensors.mold_position_noise))


def test_the_observer_recovers_a_known_input_of_a_linear_plant_exactly(plant, model_spec):
    # The plant: the observer's own discrete linear model (mechanics + friction states), driven by a piston force
    # and a friction of a constant and two harmonics; noise-free sensors (a vanishing noise in the weights).
    sensors = plant.sensors.model_copy(update={"pressure_noise": 1e-12, "position_noise": 1e-12,
                                               "mold_position_noise": 1e-12})
    step, f0 = 5e-4, 4.6
    model = observer_model(model_spec, sensors, step=step, frequency_hz=f0, mold_sensor="position", harmonics=3,
                           force_scale=5000.0)
    n, samples = model.transition.shape[0], 8000
    m = (n - 7) // 2
    x = np.zeros(n)
    x[2 * m] = -0.4  # kN: a constant friction
    x[2 * m + 1], x[2 * m + 2] = 2.5, -1.0  # the fundamental's phasor
    x[2 * m + 5] = 0.7  # the third harmonic's
    t = np.arange(samples) * step
    u = 2000.0 * np.sin(2 * np.pi * f0 * t)
    y = np.empty((samples, len(model.outputs)))
    truth = np.empty(samples)
    for k in range(samples):
        truth[k] = model.friction_row @ x
        y[k] = model.output @ x + model.piston_feedthrough * u[k]
        x = model.transition @ x + model.piston_input * u[k]
    filtered, smoothed, _, _, _ = _kalman(model, y, u)
    late = t > 1.0
    scale = np.ptp(truth)
    assert scale > 5000.0
    assert np.max(np.abs(filtered[late] @ model.friction_row - truth[late])) < 1e-6 * scale
    assert np.max(np.abs(smoothed[late] @ model.friction_row - truth[late])) < 1e-6 * scale


@pytest.mark.parametrize(("sensor", "bound"), [("position", 0.05), ("none", 0.10)])
def test_the_estimate_on_the_noisy_nonlinear_testbed_is_within_the_bound(stepped, model_spec, sensor, bound):
    # Pressures 0.05 % of full scale and positions 1 µm of noise: the RMS error of the (smoothed) estimate is at
    # most 5 % of the friction's peak to peak with a mold sensor and 10 % from the pressures and piston alone.
    plant, signals = stepped
    data = _noisy(signals, plant.sensors, seed=7)
    a = analyse(plant, model_spec, data, sensor, warm_up_s=WARM_UP)
    estimate, start = a.estimate, a.start_s
    assert a.warnings == () and estimate.consistent
    keep = data.time >= start
    truth = signals["mold_force"]
    pp = np.ptp(truth[keep])
    error = np.sqrt(np.mean((estimate.smoothed[keep] - truth[keep]) ** 2)) / pp
    assert error <= bound, f"{100 * error:.2f} % of {pp:.0f} N"
    # More sensors, a better estimate: the bound is not met by accident.
    assert error > 0.002


def test_a_30_percent_step_is_detected_within_two_cycles_and_a_steady_minute_raises_no_alarm(stepped, model_spec):
    plant, signals = stepped
    period = 1 / plant.operation.reference_frequency
    for sensor, seed in (("position", 1), ("none", 2)):
        cycles = analyse(plant, model_spec, _noisy(signals, plant.sensors, seed), sensor, warm_up_s=WARM_UP).cycles
        assert len(cycles.changes) == 1, cycles.changes
        change = cycles.changes[0]
        assert change.direction == 1 and 0.15 < change.relative < 0.45
        assert 8.0 < change.detected_s <= 8.0 + 2 * period + 5e-4, change  # cycle ends on the 2 kHz grid
    quiet_plant = _with_step_at(plant, None)
    quiet = run(prepare(quiet_plant, duration=60.0).spec).signals
    for sensor, seed in (("position", 3), ("none", 4)):
        cycles = analyse(plant, model_spec, _noisy(quiet, plant.sensors, seed), sensor, warm_up_s=WARM_UP).cycles
        assert cycles.changes == [], cycles.changes


def test_the_energy_friction_takes_per_cycle_is_its_work_along_the_recorded_motion(stepped):
    # ∫ f(v_rel) v_rel dt per cycle (metrics, from the force and the velocity channel) against −∮ F dx_m − v_c ∮ F dt
    # from the force and the position channel (trapezoids): the force acts along the mold's coordinate and
    # always takes energy out.
    plant, signals = stepped
    t, force, x, v = (signals[k] for k in ("time", "mold_force", "mold", "mold_velocity"))
    vc = plant.operation.casting_speed
    cycles = friction_cycles(t, force, v, frequency_hz=plant.operation.reference_frequency, casting_speed=vc,
                             start_s=2.0)
    per = 1 / plant.operation.reference_frequency / (t[1] - t[0])
    first = int(np.searchsorted(t, 2.0))
    for i, energy in enumerate(cycles.dissipated):
        a, b = first + int(round(i * per)), first + int(round((i + 1) * per))
        f = force[a:b + 1]
        work = -np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x[a:b + 1])) - vc * np.trapezoid(f, t[a:b + 1])
        assert energy > 0
        assert work == pytest.approx(energy, rel=5e-3)
    # The solid part's energy is at least F_s times the distance slid against the strand (tanh ≤ 1 aside).
    f_s = plant.friction.solid_force
    slid = np.sum(np.abs(v[first:first + int(per)] + vc)) * (t[1] - t[0])
    assert cycles.dissipated[0] > 0.8 * f_s * slid


def test_the_modal_integrator_and_rk4_agree_with_friction(plant):
    # The preset's step at 20 s is beyond this 1 s run (refused as such): the friction without it.
    steady = plant.with_section("friction", events=[])
    specs = {name: prepare(steady.with_section("operation", integrator=name), duration=1.0).spec
             for name in ("modal-etd2", "rk4")}
    a, b = (run(s).signals for s in specs.values())
    late = a["time"] > 0.5
    swing = np.ptp(a["mold_force"][late])
    assert np.max(np.abs(a["mold_force"][late] - b["mold_force"][late])) < 0.01 * swing
    assert np.max(np.abs(a["mold"][late] - b["mold"][late])) < 2e-6


def test_bad_friction_settings_name_the_key(plant):
    for changes, words in (({"film_thickness": 0.0}, "friction.film_thickness"),
                           ({"regularization_speed": 1e-9}, "friction.regularization_speed"),
                           ({"events": [{"kind": "step", "start": 1.0, "change": 0.3}]}, "time: missing"),
                           ({"events": [{"kind": "ramp", "start": 5.0, "end": 4.0, "change": 0.3}]}, "after start"),
                           ({"events": [{"kind": "step", "time": 1.0, "change": -0.7},
                                        {"kind": "step", "time": 2.0, "change": -0.7}]}, "must stay >= 0")):
        with pytest.raises(ConfigError) as err:
            p = plant.with_section("friction", **changes)
            prepare(p, duration=1.0)
        assert words in str(err.value), str(err.value)


def test_the_friction_command_reads_a_simulate_recording_and_writes_its_figures(tmp_path, capsys):
    rec = tmp_path / "run.h5"
    assert main(["simulate", PRESET, "--duration", "8", "--set", "friction.events=[]", "--out", str(rec)]) == 0
    capsys.readouterr()
    out = tmp_path / "fr"
    assert main(["friction", str(rec), "--preset", PRESET, "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    result = json.loads((out / "friction.json").read_text())
    assert printed == result
    assert result["mold_sensor"] == "position" and result["changes"] == []
    assert result["accuracy"]["smoothed_rms_relative"] < 0.05
    assert math.isclose(result["frequency_hz"], 4.6, rel_tol=1e-3)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["friction.png", "friction_cycles.png", "friction_loop.png", "friction.json"])
    assert main(["friction", str(rec), "--preset", PRESET, "--no-mold"]) == 0
    assert "the pressures and the piston (no mold sensor)" in capsys.readouterr().out
    # A recording of another plant than the model says so (its run specification is in the file).
    assert main(["friction", str(rec), "--preset", PRESET, "--set", "beam.mold_mass=2000",
                 "--set", "operation.match_resonance=false"]) == 0
    assert "another plant than the model" in capsys.readouterr().err
    # The same run as a CSV with samples missing (empty cells, rows cut out of the time axis): predicted across.
    table = tmp_path / "run.csv"
    assert main(["simulate", PRESET, "--duration", "8", "--set", "friction.events=[]", "--csv", str(table)]) == 0
    capsys.readouterr()
    lines = table.read_text().splitlines()
    header, body = lines[0].split(","), lines[1:]
    column = header.index(next(h for h in header if h.startswith("pressure_a")))
    for i in range(3000, 13000, 200):  # 50 single empty cells
        cells = body[i].split(",")
        cells[column] = ""
        body[i] = ",".join(cells)
    for i in range(14007, 4500, -1000):  # ten gaps of 2 samples in the time axis, between the empty cells
        del body[i:i + 2]
    table.write_text("\n".join([lines[0], *body]) + "\n")
    assert main(["friction", str(table), "--preset", PRESET, "--json"]) == 0
    gappy = json.loads(capsys.readouterr().out)
    assert gappy["missing_samples"] == 50 + 20
    assert gappy["accuracy"]["smoothed_rms_relative"] < 0.05 and gappy["changes"] == []
    # A longer gap is beyond what the steady filter predicts across.
    del body[5050:5053]
    table.write_text("\n".join([lines[0], *body]) + "\n")
    assert main(["friction", str(table), "--preset", PRESET]) == 2
    assert "3 consecutive samples are missing" in capsys.readouterr().err


def test_the_friction_command_refuses_what_it_cannot_use(tmp_path, capsys):
    rec = tmp_path / "run.csv"
    t = np.arange(4000) / 500  # 8 s at 500 Hz: harmonics of 4.6 Hz up to the 54th
    x = 3e-3 * np.sin(2 * np.pi * 4.6 * t)
    rows = np.column_stack([t, x, 10e6 + 0 * t, 9e6 + 0 * t, x])
    np.savetxt(rec, rows, delimiter=",", header="time,piston,pressure_a [Pa],pressure_b [Pa],mold", comments="")
    cases = [
        (["--preset", "nucor-testbed"], "no [sensors] section"),
        (["--preset", PRESET, "--mold", "mold", "--mold-acceleration", "mold"], "not both"),
        (["--preset", PRESET, "--pressure-a", "nope"], "no column 'nope'"),
        (["--preset", PRESET, "--harmonics", "500"], "from 0 to 200"),
        (["--preset", PRESET, "--harmonics", "60"], "Nyquist"),
        (["--preset", PRESET, "--start", "7.9"], "at least 2 whole cycles"),
    ]
    for extra, words in cases:
        try:
            code = main(["friction", str(rec), *extra])
        except SystemExit as stop:  # argparse's refusal of a flag's value
            code = stop.code
        text = capsys.readouterr()
        assert code == 2, (extra, text)
        assert words in text.err, (extra, text.err)
    bad = tmp_path / "gaps.csv"
    clean = rows.copy()
    rows[::5, 2] = np.nan  # a fifth of chamber A's samples
    np.savetxt(bad, rows, delimiter=",", header="time,piston,pressure_a [Pa],pressure_b [Pa],mold", comments="")
    assert main(["friction", str(bad), "--preset", PRESET]) == 2
    assert "pressure_a: 20.0 % of the samples are missing; the observer predicts across at most 10 %" in (
        capsys.readouterr().err)
    for header, words in (("time,piston,pressure_a [MPa],pressure_b [N],mold", "not a unit of a pressure"),
                          ("time,piston,pressure_a,pressure_b,mold", "is the unit right?")):
        np.savetxt(bad, clean * [1, 1, 1e-6, 1e-6, 1], delimiter=",", header=header, comments="")
        assert main(["friction", str(bad), "--preset", PRESET]) == 2
        assert words in capsys.readouterr().err


def test_measurements_must_be_uniform_and_complete():
    t = np.array([0.0, 1e-3, 2.4e-3, 3e-3, 4e-3, 5e-3])
    z = np.zeros(6)
    with pytest.raises(ConfigError, match="off a uniform grid"):
        Measurements(time=t, piston=z, pressure_a=z, pressure_b=z)
    with pytest.raises(ConfigError, match="missing from the time axis"):
        Measurements(time=np.array([0.0, 1.0, 2.0, 4.0, 5.0]), piston=z[:1].repeat(5), pressure_a=z[:1].repeat(5),
                     pressure_b=z[:1].repeat(5))
    # float32 times (a MAT file's): within the jitter allowance, and the step is the grid's.
    t32 = (np.arange(40000) / 2000).astype(np.float32).astype(float)
    flat = np.zeros(t32.size)
    assert Measurements(time=t32, piston=flat, pressure_a=flat, pressure_b=flat).step == pytest.approx(5e-4)
    with pytest.raises(ConfigError, match="sampled together"):
        Measurements(time=np.arange(6.0), piston=z[:3], pressure_a=z, pressure_b=z)


def test_without_a_mold_signal_the_mold_sensor_is_refused(stepped, model_spec):
    plant, signals = stepped
    data = Measurements(time=signals["time"], piston=signals["piston"], pressure_a=signals["pressure_a"],
                        pressure_b=signals["pressure_b"])
    with pytest.raises(ConfigError, match="no such signal"):
        estimate_friction(model_spec, data, plant.sensors, mold_sensor="acceleration")


@pytest.mark.slow
def test_the_friction_case_reproduces_its_report(tmp_path):
    """The whole case (about 30 s): every sensor set within the issue's bounds with noise, the step found within
    two cycles by each, and the quiet minute without an alarm."""
    out = tmp_path / "case"
    assert main(["reproduce", PRESET, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    period, sample = 1 / 4.6, 1 / 2000
    for row in summary["rows"]:
        # Cycles are cut on the sample grid: their ends fall up to a sample from the exact multiples of 1/f.
        assert row["detection_delay_s"] is not None and row["detection_delay_s"] <= 2 * period + sample, row
        if row["noise"] and not row["model_error"]:
            bound = 0.10 if row["mold_sensor"] == "none" else 0.05
            assert row["accuracy"]["smoothed_rms_relative"] <= bound, row
    assert all(changes == [] for changes in summary["quiet_changes"].values())
    report = (out / "report.md").read_text()
    for name in ("friction.png", "friction_cycles.png", "friction_loop.png"):
        assert (out / name).stat().st_size > 10_000 and f"({name})" in report


def test_the_observer_says_when_it_cannot_be_trusted(plant, model_spec, stepped):
    _, signals = stepped
    data = _noisy(signals, plant.sensors, seed=5)
    swapped = Measurements(time=data.time, piston=data.piston, pressure_a=data.pressure_b, pressure_b=data.pressure_a)
    with pytest.raises(ConfigError, match="are pressure_a and pressure_b swapped"):
        analyse(plant, model_spec, swapped, "none")
    # 3 mm at 8 Hz, near the 9.2 Hz resonance, needs more than the servo has: its chambers reach the supply and
    # tank pressures, the valve saturates, and the filter's innovations say its model no longer holds.
    hard = plant.with_section("operation", reference_frequency=8.0).with_section("friction", events=[])
    hard_signals = run(prepare(hard, duration=10.0).spec).signals
    result = analyse(hard, model_spec, _noisy(hard_signals, plant.sensors, seed=6), "position", warm_up_s=WARM_UP)
    assert any("the valve saturates" in w for w in result.warnings), result.warnings
    assert not result.estimate.consistent and any("innovations" in w for w in result.warnings)
    # Without friction there is nothing to detect: the estimate's noise is no change.
    bare = plant.with_section("friction", solid_force=0.0, flux_viscosity=0.0, events=[])
    bare_signals = run(prepare(bare, duration=20.0).spec).signals
    for sensor, seed in (("position", 8), ("none", 9)):
        quiet = analyse(bare, model_spec, _noisy(bare_signals, plant.sensors, seed), sensor, warm_up_s=WARM_UP)
        assert quiet.cycles.changes == [] and quiet.warnings == ()
        # ... and its error is what the smoother says its uncertainty is.
        error = np.sqrt(np.mean(quiet.estimate.smoothed[bare_signals["time"] > WARM_UP] ** 2))
        assert 0.3 * quiet.estimate.standard_deviation < error < 1.5 * quiet.estimate.standard_deviation, error


@pytest.mark.parametrize("command", [
    ["simulate", PRESET, "--duration", "12"],  # the preset's step at 20 s
    ["simulate", PRESET, "--duration", "3", "--set", "friction.events=[{kind=\"step\", time=1e8, change=0.3}]"],
    ["simulate", PRESET, "--duration", "3", "--set",
     "friction.events=[{kind=\"sticking\", start=3, end=4, change=0.5}]"],
    ["serve", PRESET, "--controller", "p", "--duration", "2"],
])
def test_a_friction_event_the_run_never_reaches_is_refused(command, capsys):
    assert main(command) == 2
    err = capsys.readouterr().err
    assert "at or after the end of the run" in err and "never happens" in err and "events[0]." in err
    assert len(err.strip().splitlines()) == 1


def test_an_event_inside_the_run_is_kept(capsys):
    assert main(["simulate", PRESET, "--duration", "3", "--set",
                 "friction.events=[{kind=\"step\", time=2.9, change=0.3}]", "--json"]) == 0


@pytest.fixture(scope="module")
def recording_csv(tmp_path_factory):
    """8 s of the friction case at 2 kHz as a CSV, its rows as text (header first)."""
    table = tmp_path_factory.mktemp("rec") / "run.csv"
    assert main(["simulate", PRESET, "--duration", "8", "--set", "friction.events=[]", "--csv", str(table)]) == 0
    return table.read_text().splitlines()


def test_a_time_column_in_another_unit_than_its_header_is_refused_by_diagnose_and_friction_alike(
        tmp_path, capsys, recording_csv):
    # Milliseconds under `time [s]`: the 4.6 Hz oscillation would read as 0.0046 Hz (19.2 kN of friction against a
    # true 6.2 kN, exit 0, before). One rule for both commands.
    header, body = recording_csv[0], recording_csv[1:]
    rows = [",".join([repr(1000 * float(line.split(",", 1)[0])), line.split(",", 1)[1]]) for line in body]
    table = tmp_path / "ms.csv"
    table.write_text("\n".join([header, *rows]) + "\n")
    for argv in (["diagnose", str(table)], ["friction", str(table), "--preset", PRESET]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "its oscillation is at 0.004" in err and "Hz with samples 0.5 s apart, outside the 0.05 to 100 Hz" in err
        assert "`time [ms]`" in err and len(err.strip().splitlines()) == 1


def test_a_recording_the_model_cannot_explain_prints_no_per_cycle_friction(tmp_path, capsys, recording_csv):
    # At 100 Hz the observer's model misses the servo's fast dynamics: consistency ≈ 17 (1.2 at 1 kHz, measured),
    # where the per-cycle friction came out 9.9–20 % off with exit 0; and the harmonics were cut without a word.
    table = tmp_path / "slow.csv"
    table.write_text("\n".join([recording_csv[0], *recording_csv[1::20]]) + "\n")
    assert main(["friction", str(table), "--preset", PRESET]) == 1
    captured = capsys.readouterr()
    assert "no friction estimate: the filter's consistency is" in captured.out
    assert "peak-peak" not in captured.out and "cycle at" not in captured.out
    assert "10 harmonics of 4." in captured.err and "not the 20 it takes by default" in captured.err
    assert main(["friction", str(table), "--preset", PRESET, "--json", "--out", str(tmp_path / "fr")]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["trusted"] is False and data["consistency"] > 10
    assert "starts" not in data and "accuracy" not in data and "peak_to_peak_n" not in data
    assert not (tmp_path / "fr").exists()
    # At 1 kHz the same recording is explained, and said to be.
    table.write_text("\n".join([recording_csv[0], *recording_csv[1::2]]) + "\n")
    assert main(["friction", str(table), "--preset", PRESET, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["trusted"] is True and data["consistency"] < 2
