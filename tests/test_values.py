"""Issue 13's value classes: limits derived from the computation, checked up
front; values that would give a silently wrong result refused or marked."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from moldosc import _core, limits
from moldosc.analysis.harmonics import harmonic_analysis, resolvable_orders
from moldosc.analysis.summary import summarize
from moldosc.beam import AnalyticBeam, FdBeam, shear_cutoff_hz
from moldosc.cli import main
from moldosc.config import load_plant, load_preset
from moldosc.engine import build_spec
from moldosc.errors import ConfigError, ParameterError
from moldosc.units import to_si


def _spec() -> dict:
    return json.loads(build_spec(load_preset("nucor-testbed"), duration_s=3.0).text)


def _error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("value, unit, expected", [
    ("40 Hz", "rad/s", 80 * math.pi), ("1 kHz", "rad/s", 2000 * math.pi), ("251.32741228718345 rad/s", "Hz", 40.0),
    ("600 rpm", "Hz", 10.0), ("600 rpm", "rad/s", 20 * math.pi), ("90 deg/s", "Hz", 0.25),
    ("2 turn/s", "rad/s", 4 * math.pi), ("4.6 Hz", "Hz", 4.6), ("3 1/s", "1/s", 3.0),
])
def test_cycles_and_radians_convert(value, unit, expected):
    assert to_si(value, unit) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("value", ["3 1/s", "3 s^-1", "3 s**-1", "3 1/min"])
@pytest.mark.parametrize("unit", ["Hz", "rad/s"])
def test_a_bare_reciprocal_time_is_refused_for_a_frequency(value, unit):
    """1/s was taken in the key's unit: 1 Hz for reference_frequency, 1 rad/s (0.16 Hz) for spool_frequency."""
    with pytest.raises(ValueError) as err:
        to_si(value, unit)
    assert str(err.value) == (f"{value!r} does not say cycles or radians (a bare 1/s is 1 Hz or 1 rad/s); expected "
                              f"{unit}: write the frequency in Hz or rad/s")


@pytest.mark.parametrize("key", ["servo.spool_frequency", "operation.reference_frequency"])
def test_a_frequency_key_given_in_1_per_s_names_the_key(capsys, key):
    err = _error(capsys, ["show", "nucor-testbed", "--set", f"{key}='40 1/s'"])
    assert f"{key} = '40 1/s': '40 1/s' does not say cycles or radians" in err, err
    assert "write the frequency in Hz or rad/s" in err


@pytest.mark.parametrize("value, token", [("4_6", "4_6"), ("[9.2, 1_3.8]", "1_3.8"), ("0x10", "0x10"),
                                          ("4.6e1_0", "4.6e1_0")])
def test_a_set_number_is_plain_digits_as_on_every_flag(capsys, value, token):
    """TOML reads 4_6 as 46 and 0x10 as 16: on the command line these are slips, refused as flags refuse them."""
    err = _error(capsys, ["show", "nucor-testbed", "--set", f"operation.imc_frequencies={value}"
                          if value.startswith("[") else f"operation.reference_frequency={value}"])
    assert "--set: override 'operation." in err and f"{token!r} is not a number as --set takes it" in err, err
    assert "no underscores or 0x/0o/0b prefixes" in err


def test_a_toml_file_keeps_toml_numbers(tmp_path):
    """In a file the syntax is TOML's: 4_600 is 4600 there (a quoted string keeps its underscore)."""
    f = tmp_path / "mine.toml"
    f.write_text('base = "nucor-testbed"\nname = "mold_1_2"\n[beam]\nmold_mass = 2_300\n')
    plant = load_plant(config_file=f)
    assert plant.beam.mold_mass == 2300.0 and plant.name == "mold_1_2"
    assert load_plant("nucor-testbed", overrides=['name="a_1_2"']).name == "a_1_2"


def test_an_angle_where_none_belongs_is_refused():
    with pytest.raises(ValueError, match="angle"):
        to_si("3 rad", "1")


def test_a_frequency_key_in_rad_per_s_takes_hertz_as_cycles():
    plant = load_plant("nucor-testbed", None, ['servo.spool_frequency="40.58 Hz"',
                                                'operation.reference_frequency="28.9 rad/s"'])
    assert plant.servo.spool_frequency == pytest.approx(2 * math.pi * 40.58)
    assert plant.operation.reference_frequency == pytest.approx(28.9 / (2 * math.pi))


@pytest.mark.parametrize("override, message", [
    ("beam.mold_mass=1e300", "beam.mold_mass = 1e+300: outside 0.001 … 1e+07 kg"),
    ("beam.mold_mass=-1", "beam.mold_mass = -1: outside"),
    ("servo.supply_pressure='3000 GPa'", "(it is 3e+12 Pa)"),
    ("operation.casting_speed='200 m/s'", "outside 1e-05 … 1 m/s"),
    ("beam.gravity=1e4", "outside 0 … 100 m/s^2"),
])
def test_absurd_physical_values_are_refused_with_the_range(capsys, override, message):
    assert message in _error(capsys, ["show", "nucor-testbed", "--set", override])


@pytest.mark.parametrize("preset", ["nucor-testbed", "nucor-caster", "severstal"])
def test_every_preset_lies_inside_the_ranges(preset):
    load_preset(preset)  # validation is the assertion; a range narrower than a real plant fails here


def test_duplicate_filter_frequencies_are_refused_in_the_config_and_in_a_spec(capsys):
    assert "9.2 Hz is also another filter" in _error(capsys, ["simulate", "nucor-testbed", "--controller", "imc",
                                                               "--set", "operation.imc_frequencies=[9.2, 9.2]",
                                                               "--write-spec", "x.json"])
    with pytest.raises(SystemExit):  # the flag's own list refuses it first
        main(["simulate", "nucor-testbed", "--imc-frequencies", "9.2,9.2", "--write-spec", "x.json"])
    assert "9.2 given twice" in capsys.readouterr().err
    assert "reference frequency (imc_fundamental)" in _error(
        capsys, ["simulate", "nucor-testbed", "--imc-frequencies", "4.6", "--imc-fundamental"])
    data = _spec()
    data["controller"]["kind"] = "imc"
    data["controller"]["filters"] = [{"frequency_hz": 9.2, "zeta": 0.1, "phase_deg": 0.0}] * 2
    with pytest.raises(ParameterError, match=r"filters\[1\].frequency_hz.*filters\[0\] is at the same frequency"):
        _core.Simulation(json.dumps(data))


def test_a_reference_beyond_the_stroke_is_refused_before_the_run(capsys):
    assert "must be below servo.half_stroke = 0.015 m" in _error(capsys, ["simulate", "nucor-testbed",
                                                                         "--ref-amplitude", "0.02"])
    data = _spec()
    data["reference"]["offset"] = 0.013
    with pytest.raises(ParameterError, match="half stroke"):
        _core.Simulation(json.dumps(data))


def test_a_dense_eigen_analysis_beyond_memory_is_refused_before_any_work(capsys, monkeypatch):
    monkeypatch.setattr(limits, "available_memory", lambda: 10**8)
    called = []
    import moldosc.analysis.discretization as study

    monkeypatch.setattr(study, "modes", lambda beam, method: called.append(beam) or pytest.fail("modes ran"))
    # n = 300: 2400 × 2400 needs 0.14 GB > 0.1 GB; n = 20 would fit but must not run first.
    err = _error(capsys, ["discretization", "nucor-testbed", "--n", "20,300", "--dense"])
    assert "--n: the dense eigen-analysis of fd n=300 (2400 × 2400 state matrix) needs 0.138 GB" in err
    assert not called


def test_a_step_too_short_for_the_period_and_a_run_too_long_are_refused_by_the_core():
    data = _spec()
    data["solver"]["max_step"] = 1e-12
    with pytest.raises(ParameterError, match=r"solver.max_step`: 1e-12 s gives 500000000 substeps .* at most 1000000"):
        _core.Simulation(json.dumps(data))
    data["solver"]["max_step"] = None
    data["solver"]["integrator"] = "rk4"
    data["duration_s"] = 1e7
    with pytest.raises(ParameterError, match=r"duration_s`: .* hours of computation"):
        _core.Simulation(json.dumps(data))


def test_freqresp_stops_at_the_beam_theorys_shear_cutoff(capsys):
    beam = load_preset("nucor-testbed").beam
    cutoff = shear_cutoff_hz(beam)
    # ω_c = √(k'GA/ρkI): where the shear wave's wavelength is 2π radii of gyration √(kI/A).
    radius = math.sqrt(beam.inertia_factor * beam.second_moment / beam.area)
    shear_speed = math.sqrt(beam.shear_coefficient * beam.shear_modulus / beam.density)
    assert 2 * math.pi * cutoff == pytest.approx(shear_speed / radius, rel=1e-12)
    assert "above 5843.9 Hz, the cut-off" in _error(capsys, ["freqresp", "nucor-testbed", "--fmax", "1e12"])
    with pytest.raises(SystemExit):
        main(["freqresp", "nucor-testbed", "--points", "100000000"])
    assert "--points: 100000000: must be a whole number from 3 to 1000000" in capsys.readouterr().err
    assert main(["freqresp", "nucor-testbed", "--fmax", "5800", "--points", "200"]) == 0


def test_harmonics_above_the_records_nyquist_are_not_measured():
    fs, f0 = 20.0, 4.6
    t = np.arange(0, 40 / f0, 1 / fs)
    x = 3e-3 * np.cos(2 * np.pi * f0 * t) + 1e-3 * np.cos(2 * np.pi * 3 * f0 * t)
    assert resolvable_orders(t, f0) == (1,)  # 2 × 4.6 Hz lies above 80 % of the 10 Hz Nyquist
    with pytest.raises(ConfigError, match=r"harmonic 3 of 4.6 Hz \(13.8 Hz\) is at or above .* Nyquist .* 10 Hz"):
        harmonic_analysis(t, x, f0, orders=(1, 2, 3))
    # Sampled at 20 Hz, 13.8 Hz reads as 20 − 13.8 = 6.2 Hz: a line the record holds, at no harmonic.
    h = harmonic_analysis(t, x, f0, orders=(1, 2))
    assert h.residual_rms > 0.5e-3 / math.sqrt(2)


def _record(amplitude: float, fs: float = 2000.0, f0: float = 4.6) -> dict[str, np.ndarray]:
    t = np.arange(0, 25 / f0, 1 / fs)
    x = amplitude * np.cos(2 * np.pi * f0 * t) + 1e-9 * np.cos(2 * np.pi * 2 * f0 * t)
    v = np.gradient(x, t)
    return {"time": t, "piston": x, "piston_velocity": v, "mold": 1.3 * x, "mold_velocity": 1.3 * v}


def test_a_zero_reference_has_no_distortion_or_ratios():
    still = summarize(_record(0.0), 4.6, 0.02, reference_amplitude=0.0).to_dict()
    assert still["oscillating"] is False and still["mold"]["thd_position"] is None
    assert all(a["ratio"] is None for a in still["amplification"])
    moving = summarize(_record(3e-3), 4.6, 0.02, reference_amplitude=3e-3).to_dict()
    assert moving["amplification"][0]["ratio"] == pytest.approx(1.3, rel=1e-9)
    assert moving["oscillating"] and moving["no_oscillation"] is None
    assert moving["piston_follows"] == pytest.approx(1.0, rel=1e-9)
    # The 2nd harmonic (1e-9 m) is below a resolution of 1e-8 m: its ratio is residue's, not the beam's.
    coarse = summarize(_record(3e-3), 4.6, 0.02, reference_amplitude=3e-3, resolution=1e-8).to_dict()
    assert coarse["amplification"][0]["ratio"] is not None and coarse["amplification"][1]["ratio"] is None


def test_a_piston_that_does_not_follow_the_reference_has_no_ratios_or_distortion(capsys):
    """What the piston does decides, not what the reference asks: a valve that barely opens moves the piston
    1e-8 of the 3 mm reference, and the summary said `oscillating: true` with a 32x ratio and a THD."""
    lame = summarize(_record(1e-6), 4.6, 0.02, reference_amplitude=3e-3).to_dict()
    assert lame["oscillating"] is False and lame["mold"]["thd_velocity"] is None
    assert "against a reference of 0.003 m" in lame["no_oscillation"] and "does not follow" in lame["no_oscillation"]
    assert all(a["ratio"] is None for a in lame["amplification"])
    assert main(["simulate", "nucor-testbed", "--no-match-resonance", "--set", "servo.orifice_coefficient=1e-12",
                 "--duration", "3"]) == 0
    out = capsys.readouterr().out
    assert "no oscillation: the piston's fundamental is" in out and "the loop does not follow" in out
    assert "THD -" in out and " 23.2" not in out


def test_the_summary_window_is_checked_before_the_run(capsys):
    assert "the summary analyses the last 11 whole periods of 4.6 Hz, 2.391 s" in _error(
        capsys, ["simulate", "nucor-testbed", "--duration", "0.0001"])


def test_reproduce_runs_the_case_it_names(capsys, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text('base = "severstal"\n', encoding="utf-8")
    assert "starts from base = 'severstal', not from the preset 'nucor-testbed'" in _error(
        capsys, ["reproduce", "nucor-testbed", "--config", str(other), "--out", str(tmp_path / "r")])
    assert not (tmp_path / "r").exists()


def test_a_probe_below_the_rounding_floor_is_refused_before_any_work(capsys):
    assert "must be at least 1.5e-11 m (1e-09 of the half stroke)" in _error(
        capsys, ["condition", "nucor-testbed", "--frequency", "9.2", "--probe-amplitude", "1e-17"])
    # Too large: out of the linear range the model's T describes (a 10 mm probe on the 3 mm reference).
    assert "probe amplitude 0.01 m: at most 0.0003 m (0.1 of the reference amplitude)" in _error(
        capsys, ["condition", "nucor-testbed", "--frequency", "9.2", "--probe-amplitude", "0.01"])


def test_bench_needs_a_run_per_configuration(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--repeat", "0"])
    assert exit_.value.code == 2 and "--repeat: 0: must be a whole number from 1 to 50" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--repeat", "1000000000"])
    assert exit_.value.code == 2 and "--repeat: 1000000000: must be a whole number from 1 to 50" in (
        capsys.readouterr().err)


def test_analytic_and_fd_models_agree_below_the_cutoff():
    # The limit is the theory's, not a model's: both models are defined up to it.
    beam = load_preset("nucor-testbed").beam
    s = np.array([2j * np.pi * 9.0])
    h_a, _ = AnalyticBeam(beam).response(s)
    h_f, _ = FdBeam(beam, 100).response(s)
    assert abs(h_f[0] / h_a[0] - 1) < 0.05


def test_a_spec_that_is_not_a_regular_file_is_refused_without_reading(capsys, tmp_path):
    fifo = tmp_path / "spec.json"
    os.mkfifo(fifo)
    assert "cannot read: a special file" in _error(capsys, ["simulate", "--spec", str(fifo)])


def test_condition_frequencies_the_loop_and_the_probe_cannot_resolve_are_refused(capsys):
    assert "indistinguishable from 0 Hz" in _error(capsys, ["condition", "nucor-testbed", "--frequency", "5e-324",
                                                            "--no-simulate"])
    assert "at least 0.46 Hz" in _error(capsys, ["condition", "nucor-testbed", "--frequency", "0.1"])


def test_a_recording_the_disk_cannot_hold_is_refused_before_the_session(capsys, monkeypatch, tmp_path):
    """The recording streams to disk (a second of samples in memory), so only the disk bounds it."""
    from moldosc.serve import server

    monkeypatch.setattr(limits, "available_memory", lambda: 10**6)
    server.check_recording(tmp_path / "r.h5", 1000.0, 10.0)  # 0.8 MB of samples, 1 MB of memory: fine

    class Full:
        f_bavail, f_frsize = 10, 4096

    monkeypatch.setattr(limits.os, "statvfs", lambda folder: Full())
    with pytest.raises(ConfigError, match=r"the file of a recording of 10 s .* needs up to 0.8 MB, more than the "
                                          r"0.041 MB free"):
        server.check_recording(tmp_path / "r.h5", 1000.0, 10.0)
    assert not list(tmp_path.iterdir())


def test_simulate_result_files_the_disk_cannot_hold_are_refused_before_the_run(capsys, monkeypatch, tmp_path):
    """The HDF5 and CSV files of a run are sized from its samples before it runs; on one file system their
    sizes add up (before, a full disk was found after the run, its work lost)."""
    import importlib

    simulate = importlib.import_module("moldosc.simulate")  # the package's `simulate` is a function

    class Room:
        f_frsize = 4096
        f_bavail = 0

    def statvfs(folder):
        return Room()

    monkeypatch.setattr(limits.os, "statvfs", statvfs)
    argv = ["simulate", "nucor-testbed", "--no-match-resonance", "--duration", "3"]
    # 3 s at 2 kHz, 15 signals: 0.63 MB of HDF5 (7 bytes a value) and 2.25 MB of CSV.
    Room.f_bavail = 250  # 1.02 MB free
    assert main([*argv, "--out", str(tmp_path / "r.h5")]) == 0
    (tmp_path / "r.h5").unlink()
    monkeypatch.setattr(simulate, "simulate_prepared", lambda *a: pytest.fail("the run started"))
    message = _error(capsys, [*argv, "--out", str(tmp_path / "r.h5"), "--csv", str(tmp_path / "r.csv")])
    assert "--out: --out and --csv of 3 s at 2000 Hz needs up to 2.88 MB, more than the 1.02 MB free" in message
    assert not list(tmp_path.iterdir())


def test_a_diagnosis_the_memory_cannot_hold_is_refused_with_its_estimate(capsys, monkeypatch, tmp_path):
    """The analysis's memory follows from the record's samples and the orders (measured model in
    `diagnosis.ANALYSIS_BYTES_PER_SAMPLE*`); before, it was never checked and ended in a MemoryError."""
    t = np.arange(20000) / 2000.0
    x = 1e-3 * np.sin(2 * np.pi * 4.6 * t)
    path = tmp_path / "rec.csv"
    np.savetxt(path, np.column_stack([t, x, 1.2 * x]), delimiter=",", header="time [s],piston [m],mold [m]",
               comments="", fmt="%.7f")
    # Reading the text takes at most 25 × its size (~15 MB); the analysis at 20 orders 27.4 MB.
    monkeypatch.setattr(limits, "available_memory", lambda: 20e6)
    assert ("diagnosing 20000 samples with orders 1…20 needs 0.0274 GB, more than the 0.02 GB of memory available"
            in _error(capsys, ["diagnose", str(path), "--orders", "20"]))
    monkeypatch.setattr(limits, "available_memory", lambda: 30e6)
    assert main(["diagnose", str(path), "--orders", "20", "--json"]) == 0


def test_running_out_of_memory_anyway_is_one_line(capsys, monkeypatch):
    from moldosc.cli import model

    def exhausted(args):
        raise MemoryError

    monkeypatch.setattr(model, "cmd_show", exhausted)
    assert "moldosc show: error: ran out of memory" in _error(capsys, ["show", "nucor-testbed"])


def test_an_address_space_limit_counts_as_the_memory_there_is(monkeypatch):
    monkeypatch.setattr(limits.resource, "getrlimit", lambda which: (10**9, limits.resource.RLIM_INFINITY))
    room = limits.available_memory()
    assert room is not None and room < 10**9


@pytest.mark.parametrize("text", ["2pi Hz", "4.6e Hz", "2 pi Hz"])
def test_a_constant_in_a_unit_string_is_refused(capsys, text):
    # pint multiplied the number by π ('2pi Hz' was 6.283 Hz) or by the elementary charge ('4.6e Hz').
    assert "is a constant, not a unit" in _error(capsys, ["show", "nucor-testbed", "--set",
                                                          f'operation.reference_frequency="{text}"'])


@pytest.mark.parametrize("text", ["9**9**9**9 kg", "2**10000 kg", "1 kg; 2", "3000 kg, 1", "2e3 kg == 1", "kg"])
def test_a_quantity_is_a_number_and_a_unit_and_nothing_pint_would_evaluate(capsys, text):
    # Before: a hang (pint evaluated the power), an OverflowError, or a silent 2 kg.
    assert "as a quantity" in _error(capsys, ["show", "nucor-testbed", "--set", f'beam.mold_mass="{text}"'])


def test_frequency_lists_take_units_too():
    plant = load_plant("nucor-testbed", None, ['operation.imc_frequencies=["57.805 rad/s"]'])
    assert plant.operation.imc_frequencies[0] == pytest.approx(57.805 / (2 * math.pi))


def test_a_spec_nested_beyond_any_spec_is_one_line(capsys, tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 5000 + "]" * 5000, encoding="utf-8")
    assert "nested deeper than any spec is" in _error(capsys, ["simulate", "--spec", str(deep)])


def test_a_full_standard_output_is_one_line(tmp_path):
    import subprocess
    import sys

    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "moldosc.cli", "show", "nucor-testbed"], stdout=full,
                              stderr=subprocess.PIPE, text=True)
    assert proc.returncode == 2
    assert proc.stderr == "moldosc show: error: cannot write standard output: No space left on device\n"


def test_options_that_would_do_nothing_or_set_a_key_twice_are_refused(capsys):
    assert "--imc-zeta with --controller p" in _error(capsys, ["simulate", "nucor-testbed", "--controller", "p",
                                                              "--imc-zeta", "0.2"])
    assert "--probe-amplitude with --no-simulate" in _error(capsys, ["condition", "nucor-testbed", "--frequency", "9.2",
                                                                    "--probe-amplitude", "1e-5", "--no-simulate"])
    assert "operation.control_rate is set twice" in _error(capsys, ["simulate", "nucor-testbed", "--rate", "3000",
                                                                    "--set", "operation.control_rate=5000"])


def test_an_output_reached_through_a_link_to_an_input_is_that_input(capsys, tmp_path):
    spec = tmp_path / "victim.json"
    assert main(["simulate", "nucor-testbed", "--write-spec", str(spec)]) == 0
    capsys.readouterr()
    (tmp_path / "soft.json").symlink_to(spec)
    os.link(spec, tmp_path / "hard.json")
    before = spec.read_bytes()
    for link in ("soft.json", "hard.json"):
        assert "is the input --spec too" in _error(capsys, ["simulate", "--spec", str(tmp_path / link),
                                                            "--write-spec", str(spec)])
    assert spec.read_bytes() == before


def test_a_reference_below_what_a_run_resolves_has_no_distortion_or_ratios():
    still = summarize(_record(1e-300), 4.6, 0.02, reference_amplitude=1e-300, resolution=1.5e-11).to_dict()
    assert still["oscillating"] is False and still["mold"]["thd_velocity"] is None


def test_a_recording_rate_beyond_any_oscillators_is_refused(capsys, tmp_path):
    rec = tmp_path / "norate.csv"
    rec.write_text("piston,mold\n" + "".join(f"{math.sin(i / 10):.6f},{math.sin(i / 10):.6f}\n" for i in range(400)))
    assert "--rate: sample_rate = 1e+300 Hz: must be from 1 to 1e+07 Hz" in _error(
        capsys, ["diagnose", str(rec), "--rate", "1e300"])


def test_a_beam_the_modal_step_cannot_reduce_is_refused_before_the_matching(capsys):
    # Before: 257 s of resonance matching, then "subspace iteration did not converge".
    assert "at most 1500 cells per half beam" in _error(capsys, ["simulate", "nucor-testbed", "--n", "20000"])
    data = _spec()
    data["plant"]["n"] = 3000
    with pytest.raises(ParameterError, match=r"plant.n`: 3000: modal-etd2"):
        _core.Simulation(json.dumps(data))


def test_freqresp_starts_where_the_beam_stops_being_static(capsys):
    # Before: 641 "peaks" of a flat |H| at 1e-300 Hz, gains of 1e102 from rounding in the closed forms.
    assert "--fmin: fmin = 1e-300 Hz: must be at least 0.001 Hz" in _error(capsys, ["freqresp", "nucor-testbed",
                                                                                   "--fmin", "1e-300"])


def test_a_column_declared_as_a_position_is_not_read_as_an_acceleration(capsys, tmp_path):
    rec = tmp_path / "mm.csv"
    rec.write_text("time,piston [mm],mold [mm]\n" + "".join(
        f"{i / 1000},{3 * math.sin(i / 34.6):.6f},{4 * math.sin(i / 34.6):.6f}\n" for i in range(4000)))
    assert "declares its unit 'mm', not an acceleration" in _error(
        capsys, ["diagnose", str(rec), "--mold-acceleration", "mold"])


def test_a_plant_the_servo_cannot_hold_is_told_in_the_plants_words(capsys):
    """The static load must stay below a (P_s − P_t) (SPEC §3: at rest both flows vanish and the pressure
    difference carries the weight); the message names the load, the servo's limit and what to change."""
    quick = ["--no-match-resonance", "--duration", "3"]
    err = _error(capsys, ["simulate", "nucor-testbed", "--set", "beam.mold_mass=1e6", *quick])
    servo = load_preset("nucor-testbed").servo
    most = servo.piston_area * (servo.supply_pressure - servo.tank_pressure)
    assert (f"more than the servo can hold, servo.piston_area × (servo.supply_pressure − servo.tank_pressure) = "
            f"{most:.0f} N") in err
    assert "held force" not in err and "argument `" not in err
    # The core says the same of a spec (its Plant::equilibrium is the rule the configuration applies).
    spec = _spec()
    spec["plant"]["beam"]["mold_mass"] = 1e6
    with pytest.raises(ParameterError, match=f"more than the servo can hold, piston_area × \\(supply_pressure − "
                                             f"tank_pressure\\) = {most:.0f} N"):
        _core.Simulation(json.dumps(spec))
    err = _error(capsys, ["simulate", "nucor-testbed", "--start", "pressures", "--set",
                          "servo.initial_pressure=1e9", *quick])
    assert "servo.initial_pressure = 1e+09 Pa: a chamber's pressure lies between servo.tank_pressure" in err
    spec = _spec()
    spec["start"] = {"kind": "pressures", "pressure_a": 1e9, "pressure_b": 1e6}
    with pytest.raises(ParameterError, match=r"`start.pressure_a`: 1000000000 Pa: a chamber's pressure lies between"):
        _core.Simulation(json.dumps(spec))


@pytest.mark.parametrize("where, value, words", [
    (("plant", "beam", "mold_mass"), "heavy", 'invalid type: string "heavy", expected a number'),
    (("plant", "n"), -3, "invalid value: integer `-3`, expected a whole number ≥ 0"),
    (("start",), "none", 'invalid type: string "none", expected an object with a `kind`'),
])
def test_a_spec_of_the_wrong_type_is_told_without_rust_type_names(where, value, words):
    spec = _spec()
    inner = spec
    for key in where[:-1]:
        inner = inner[key]
    inner[where[-1]] = value
    with pytest.raises(ParameterError) as refused:
        _core.Simulation(json.dumps(spec))
    text = str(refused.value)
    assert f"`{'.'.join(where)}`: {words}" in text
    assert not any(rust in text for rust in ("f64", "usize", "enum", "Spec"))


def test_a_failed_resonance_matching_names_its_key_not_the_tunings_arguments(capsys):
    err = _error(capsys, ["simulate", "nucor-testbed", "--match-resonance", "1e300", "--duration", "3"])
    assert err.startswith("moldosc simulate: error: --match-resonance: operation.match_resonance: target resonance "
                          "= 1e+300 Hz: must be below 5843.9 Hz")
    assert "fmax" not in err
    err = _error(capsys, ["tune", "nucor-testbed", "--param", "mold_mass", "--target-resonance", "1e6"])
    assert "--target-resonance / --target-peak-gain: target resonance = 1e+06 Hz: must be below" in err


def test_a_stability_verdict_needs_the_eigen_solvers_resolution(capsys):
    """A rotational damping of 1e12 kg·m/s spreads the spectrum to ~7e12 1/s: the slowest eigenvalues come out
    of LAPACK only to within ε‖A‖₁ ≈ 1.6e-3 1/s, and one lands at +2.7e-5 1/s. The model is dissipative
    (M > 0, C ≥ 0, K > 0 with the piston held), so 'UNSTABLE' was wrong; the verdict is 'not resolved'."""
    from moldosc.analysis.modes import modes

    stiff = FdBeam(load_plant("nucor-testbed", overrides=["beam.damping_rotational=1e12"]).beam, 20, "fd")
    result = modes(stiff)
    assert abs(result.max_real_eig) < result.resolution and result.verdict == "unresolved" and not result.stable
    assert all(m.damped_frequency_hz > 1.0 for m in result.modes), "no 0 Hz 'modes' made of rounding"
    plain = modes(FdBeam(load_preset("nucor-testbed").beam, 20, "fd"))
    assert plain.verdict == "stable" and plain.max_real_eig < -100 * plain.resolution
    collocated = modes(FdBeam(load_preset("nucor-testbed").beam, 20, "fd-collocated"))
    assert collocated.verdict == "unstable" and collocated.max_real_eig > 100 * collocated.resolution
    assert main(["modes", "nucor-testbed", "--n", "20", "--set", "beam.damping_rotational=1e12"]) == 1
    assert "(NOT RESOLVED: within the eigen-solver's resolution ±0.0016 1/s of 0)" in capsys.readouterr().out


def test_the_discretization_study_gives_the_same_three_verdicts_as_modes(capsys):
    """Without rotational damping the fd beam's slowest pair sits at |Re λ| ~ 1e-12 1/s, within the solver's
    resolution: 'stable NO' with the fd-collocated explanation was printed for an fd model (tester)."""
    assert main(["discretization", "nucor-testbed", "--n", "8", "--set", "beam.damping_rotational=0"]) == 1
    out = capsys.readouterr().out
    assert "not resolved for n = 8" in out and "fd-collocated" not in out
    assert main(["discretization", "nucor-testbed", "--n", "8", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["rows"][0]
    assert row["verdict"] == "stable" and row["max_real_eig_per_s"] < -100 * row["resolution_per_s"]


@pytest.mark.parametrize("fmin, fmax, points, expected", [
    (9.02, 9.03, 3, [9.02006]), (9.0, 9.1, 3, [9.02006]), (5.0, 50.0, 3, [9.02006]),
    (9.0201, 9.1, 5, []),  # the range starts past the peak: |H| only falls
])
def test_a_peak_beside_the_end_of_the_grid_is_found(fmin, fmax, points, expected):
    """The analytic testbed's resonance is at 9.020058 Hz (SPEC: 9.02 Hz, gain 40); a grid whose largest value
    falls on an end point still brackets it with that end's neighbour (tester: 'no local maximum')."""
    from moldosc.analysis.freqresp import frequency_response

    beam = AnalyticBeam(load_preset("nucor-testbed").beam)
    found = frequency_response(beam, fmin, fmax, points).peaks
    assert [round(p.frequency_hz, 5) for p in found] == expected
    assert all(p.gain == pytest.approx(40, rel=1e-3) for p in found)


def test_the_nyquist_frequency_of_the_control_rate_is_checked_before_the_design(capsys, monkeypatch):
    """A filter or a reference at or above the control loop's Nyquist frequency is refused in the configuration's
    keys before the filter design (400 harmonics were designed for 40 s, then refused by the core's spec check in
    its own paths)."""
    from moldosc import design

    monkeypatch.setattr(design, "design_filters", lambda *a, **k: pytest.fail("the design started"))
    many = ",".join(f"{4.6 * k:.4f}" for k in range(2, 402))
    assert "imc_frequencies: 400 filters; at most 200" in _error(
        capsys, ["simulate", "nucor-testbed", "--controller", "imc", "--imc-frequencies", many])
    assert ("operation.imc_frequencies: 1002.8 Hz is not below the Nyquist frequency 1000 Hz of "
            "operation.control_rate = 2000 Hz") in _error(capsys, ["simulate", "nucor-testbed", "--controller", "imc",
                                                                   "--imc-frequencies", "9.2,1002.8"])
    assert "999 Hz (it follows the reference up to 1998 Hz) is not below the Nyquist frequency" in _error(
        capsys, ["simulate", "nucor-testbed", "--controller", "imc", "--imc-frequencies", "999",
                 "--set", "operation.frequency_schedule=[[0, 4.6], [5, 9.2]]"])
    assert ("operation.reference_frequency = 4.6 Hz: the reference must stay below the Nyquist frequency 0.5 Hz of "
            "operation.control_rate = 1 Hz") in _error(capsys, ["simulate", "nucor-testbed", "--rate", "1"])


def test_a_discretization_study_announces_the_time_of_all_its_analyses(capsys, monkeypatch):
    """391 values of n: only the largest one's analysis (10 s) was announced; the study took minutes."""
    import importlib

    modes = importlib.import_module("moldosc.analysis.modes")
    monkeypatch.setattr(modes, "EIG_SECONDS_PER_CUBE", 1e-5)  # 17 s for the three, 9 s for the largest
    assert main(["discretization", "nucor-testbed", "--n", "8,10,12", "--dense", "--json"]) in (0, 1)
    err = capsys.readouterr().err
    assert "moldosc: 3 dense eigen-analyses (the largest 96 × 96): about" in err, err


def test_long_work_is_announced_with_its_estimate_before_it_starts(capsys, monkeypatch):
    """Work that fits the machine but takes minutes (a dense eigen-analysis at n = 1500, rk4 at large n) is
    said before it starts, with its estimate and how to shorten it; short work says nothing."""
    import importlib

    modes = importlib.import_module("moldosc.analysis.modes")  # the package's `modes` is the function

    assert main(["modes", "nucor-testbed", "--n", "8", "--json"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(modes, "EIG_SECONDS_PER_CUBE", 1.0)  # as if the machine were 10⁹ times slower
    # n = 9: the analysis at n = 8 is done (and kept), so it would take no time now.
    assert main(["modes", "nucor-testbed", "--n", "9", "--dense", "--json"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("moldosc: the dense eigen-analysis of fd n=9 (72 × 72 state matrix): about 104 h of work")
    assert "Ctrl-C stops it" in err and err.count("\n") == 1


def test_a_run_beyond_the_work_limit_is_refused_before_the_resonance_matching(capsys, monkeypatch):
    """rk4 at n = 20000: the core refuses 156 hours of work in a second, but `simulate` first matched the mold
    mass on that model for minutes (a tester stopped it after 2 min)."""
    import importlib

    prepare = importlib.import_module("moldosc.prepare")  # the package's `prepare` is the function
    monkeypatch.setattr(prepare, "match_resonance", lambda plant: pytest.fail("the matching started"))
    assert "about 156 hours of computation" in _error(capsys, ["simulate", "nucor-testbed", "--duration", "3", "--n",
                                                               "20000", "--integrator", "rk4"])


def test_a_small_closed_loop_response_is_shown_as_it_is_not_as_zero(capsys):
    """At 999 Hz the testbed's loop passes |T| ≈ 3e-5: it was printed "T = 0.0000 … SATISFIED"; it is shown in
    significant digits, with the time constant a filter there would settle with (about a minute: useless)."""
    assert main(["condition", "nucor-testbed", "--frequency", "999", "--no-simulate"]) == 0
    out = capsys.readouterr().out
    assert "|T| = 2.839e-05" in out and "0.0000" not in out
    assert "(it settles with τ = 5" in out


def test_a_modal_cutoff_below_the_analysed_frequencies_is_refused(capsys):
    """A 1 Hz cut-off, below the testbed's first mode, moved the 2nd harmonic by 11 % without a word."""
    from moldosc import config
    from moldosc.analysis.harmonics import DEFAULT_ORDERS

    assert config.ANALYSED_ORDERS == max(DEFAULT_ORDERS)  # the configuration's copy of the summary's orders
    assert "keeps the modes up to operation.modal_cutoff = 1 Hz, which must be at least 2 × that (55.2 Hz)" in (
        _error(capsys, ["show", "nucor-testbed", "--set", "operation.modal_cutoff=1"]))
    assert main(["show", "nucor-testbed", "--set", "operation.modal_cutoff=60"]) == 0
    # A reference that needs more than the cut-off keeps is named as what set the need, with what is allowed.
    error = _error(capsys, ["show", "nucor-testbed", "--set", "operation.reference_frequency=999"])
    assert error.startswith("moldosc show: error: preset nucor-testbed: operation.reference_frequency reaches 999 Hz")
    assert "at most 166.7 Hz with this cut-off" in error
    error = _error(capsys, ["show", "nucor-testbed", "--set", "operation.controller=imc",
                            "--set", "operation.imc_frequencies=[900]", "--set", "operation.modal_cutoff=1000"])
    assert "operation.imc_frequencies has a filter at 900 Hz" in error and "filters at most 500 Hz" in error


def test_the_memory_a_run_needs_counts_its_summary(capsys, monkeypatch):
    """At 1 MHz for 3 s the summary's fits took more memory than the recording (1.20 GB measured against an
    estimate of 0.67 GB): the estimate counts a fit's basis over one summary window."""
    monkeypatch.setattr(limits, "available_memory", lambda: 1.0e9)
    assert ("(3e+06 samples of 15 channels) and its summary needs 1.52 GB, more than the 1 GB" in
            _error(capsys, ["simulate", "nucor-testbed", "--no-match-resonance", "--duration", "3", "--rate", "1e6"]))


def test_a_long_tuning_is_announced(monkeypatch):
    """Matching the mold mass on spectral n = 96 (a dense solve per frequency) ran minutes without a word: the
    tuning announces its estimate (~8000 response points) before it starts."""
    import moldosc.analysis.tuning as tuning

    class Announced(Exception):
        pass

    said = []

    def announce(seconds, what, hint):
        said.append((what, seconds))
        raise Announced

    monkeypatch.setattr(tuning, "announce_long_work", announce)
    with pytest.raises(Announced):
        tuning.tune(load_preset("nucor-testbed"), "mold_mass", target_resonance_hz=9.2, model="spectral", n=96)
    (what, seconds), = said
    assert what == "tuning mold_mass on spectral n=96" and seconds > 60


def test_a_thd_of_the_orders_a_slow_record_resolves_says_it_is_partial(capsys):
    """At 30 Hz the 3rd harmonic and above are not analysed: the THD printed is of order 2 alone and says so."""
    assert main(["simulate", "nucor-testbed", "--no-match-resonance", "--rate", "30", "--duration", "30"]) == 0
    out = capsys.readouterr().out
    assert "harmonics 3 and above (13.8 Hz on)" in out and out.count("THD (order 2 only) position") == 2
