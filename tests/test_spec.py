"""The run specification: one text form read by the core, written by
`--write-spec`, stored in every result file, re-run bit for bit; the core's
tables agree with the configuration models."""

import json
import pickle
import socket

import h5py
import numpy as np
import pytest

from moldosc import _core
from moldosc.cli import main
from moldosc.config import BeamConfig, ServoConfig, field_unit, load_preset
from moldosc.engine import RunSpec, build_spec, read_spec
from moldosc.errors import ConfigError
from moldosc.prepare import prepare
from moldosc.simulate import simulate, simulate_spec
from moldosc.tables import CHANNEL_UNITS, CONTROLLER_KINDS, SCHEMES
from moldosc.units import to_si

QUICK = ["--duration", "2.6", "--n", "20"]


def _signals(path):
    with h5py.File(path) as f:
        return {name: f[f"signals/{name}"][()] for name in f["signals"]}


def _bit_identical(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k].view(np.uint64), b[k].view(np.uint64)) for k in a)


def test_write_spec_then_spec_reruns_bit_for_bit(tmp_path, capsys):
    spec, direct, rerun, again = (tmp_path / n for n in ("run.json", "direct.h5", "rerun.h5", "again.h5"))
    flags = ["nucor-caster", "--controller", "imc", *QUICK]
    assert main(["simulate", *flags, "--write-spec", str(spec)]) == 0
    assert not direct.exists()
    assert main(["simulate", *flags, "--out", str(direct)]) == 0
    assert main(["simulate", "--spec", str(spec), "--out", str(rerun)]) == 0
    # A result file carries its spec: it re-runs too.
    assert main(["simulate", "--spec", str(rerun), "--out", str(again)]) == 0
    capsys.readouterr()
    first = _signals(direct)
    assert _bit_identical(first, _signals(rerun)) and _bit_identical(first, _signals(again))
    written = json.loads(spec.read_text())
    filters = written["spec"]["controller"]["filters"]
    # The spec is prepared: mass matched, both filters designed with their phases.
    assert [f["frequency_hz"] for f in filters] == [8.7, 13.05] and all(f["phase_deg"] != 0 for f in filters)
    assert written["spec"]["plant"]["beam"]["mold_mass"] != load_preset("nucor-caster").beam.mold_mass
    assert written["spec"]["duration_s"] == 2.6


def test_a_spec_is_small_picklable_and_machine_independent():
    spec = prepare(load_preset("nucor-testbed"), controller="p", duration=2.0).spec
    back = pickle.loads(pickle.dumps(spec))
    assert back == spec and back.digest == spec.digest
    assert len(spec.to_json()) < 16_000
    assert "/" not in json.dumps(spec.data["plant"])  # no paths, nothing of this machine
    a, b = simulate_spec(spec).signals, simulate_spec(back).signals
    assert _bit_identical(a, b)


def test_simulate_and_its_spec_agree():
    plant = load_preset("nucor-testbed").with_section("discretization", n=20)
    result = simulate(plant, 1.0)
    assert _bit_identical(result.signals, simulate_spec(result.spec).signals)


def test_bad_spec_files_get_one_clear_line(tmp_path, capsys):
    good = json.loads(prepare(load_preset("nucor-testbed"), controller="p", duration=1.0).spec.to_json())
    cases = {
        "not json": ("{", "not JSON"),
        "bare spec": (json.dumps(good["spec"]), "expected {\"spec\""),
        "unknown key": (json.dumps(good | {"spec": good["spec"] | {"colour": 1}}), "colour"),
        "bad kind": (json.dumps(good | {"spec": good["spec"] | {"controller": good["spec"]["controller"]
                                                                 | {"kind": "pid"}}}),
                     "controller.kind"),
        "bad value": (json.dumps(good | {"spec": good["spec"] | {"duration_s": -1.0}}), "duration_s"),
        "negative amplitude": (json.dumps(good | {"spec": good["spec"] | {"reference": good["spec"]["reference"]
                                                                          | {"amplitude": -3e-3}}}),
                               "reference.amplitude"),
        "origin elsewhere": (json.dumps(good | {"origin": good["origin"] | {"operation": good["origin"]["operation"]
                                                                            | {"reference_frequency": 10.0}}}),
                             "disagrees with it at reference.frequency_schedule"),
        "beside": (json.dumps(good | {"extra": 1}), "unknown key 'extra'"),
        "twice": (json.dumps(good).replace('"n": 35', '"n": 35, "n": 20000'), "key 'n' given twice"),
        "nan": (json.dumps(good).replace('"duration_s": 1.0', '"duration_s": NaN'), "NaN is not a number"),
        # Python reads 1e400 as inf; the core's parser then said "expected value".
        "beyond a double": (json.dumps(good).replace('"duration_s": 1.0', '"duration_s": 1e400'),
                            "the number 1e400 at line 1 column "),
        "integer beyond a double": (json.dumps(good).replace('"duration_s": 1.0', '"duration_s": -1' + "0" * 400),
                                    "is out of the range of a double"),
        "origin's law": (json.dumps(good | {"origin": good["origin"] | {"operation": good["origin"]["operation"]
                                                                         | {"controller": "imc"}}}),
                         "controller.kind is 'p'"),
        "schedule past Nyquist": (json.dumps(good | {"spec": good["spec"] | {"reference": good["spec"]["reference"]
                                                                             | {"frequency_schedule": [[0, 4.6],
                                                                                                       [1, 5e3]]}}}),
                                  "Nyquist"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(text)
        assert main(["simulate", "--spec", str(path)]) == 2, name
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1, (name, err)
    assert main(["simulate", "--spec", ""]) == 2
    assert "--spec: spec = '': give a file name" in capsys.readouterr().err
    assert main(["simulate", "nucor-testbed", "--spec", str(tmp_path / "x.json")]) == 2
    assert "as written" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="no run specification"):
        with h5py.File(tmp_path / "empty.h5", "w"):
            pass
        read_spec(tmp_path / "empty.h5")


def test_a_served_run_re_runs_offline_from_its_recording(tmp_path, capsys):
    record, rerun = tmp_path / "served.h5", tmp_path / "rerun.h5"
    argv = ["serve", "nucor-testbed", "--controller", "p", "--duration", "0.3", "--set", "discretization.n=20"]
    assert main([*argv, "--record", str(record)]) == 0
    capsys.readouterr()
    # A stepped run has no duration of its own: the offline re-run is given one.
    assert main(["simulate", "--spec", str(record)]) == 2
    assert "--duration" in capsys.readouterr().err
    assert main(["simulate", "--spec", str(record), "--duration", "2.5", "--out", str(rerun)]) == 0
    capsys.readouterr()
    with h5py.File(record) as f, h5py.File(rerun) as g:
        served, offline = json.loads(f.attrs["spec"])["spec"], json.loads(g.attrs["spec"])["spec"]
        assert served["controller"] == offline["controller"] and served["controller"]["rate_hz"] == 1000.0
        assert served["plant"] == offline["plant"] and offline["duration_s"] == 2.5
        assert g["signals/time"].size == 2500
    # An external-command session has no law to re-run offline (it needs an interface: a free UDP port).
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        udp = f"127.0.0.1:{probe.getsockname()[1]}"
    assert main(["serve", "nucor-testbed", "--duration", "0.2", "--set", "discretization.n=20", "--udp", udp,
                 "--udp-insecure-no-auth", "--record", str(record)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", str(record), "--duration", "3"]) == 2
    assert "comes from outside" in capsys.readouterr().err


def test_the_core_reads_the_spec_python_writes():
    spec = build_spec(load_preset("severstal"), controller="imc", probe=(1e-5, 5.5, -90.0), duration_s=1.0)
    data = spec.data
    assert data["reference"]["probe"] == {"amplitude": 1e-5, "frequency_hz": 5.5, "phase_deg": -90.0}
    assert data["controller"]["kind"] == "imc" and data["controller"]["filters"][0]["zeta"] == 0.1
    assert RunSpec.from_text(spec.text).text == spec.text  # normalised: a fixed point
    sim = _core.Simulation(spec.text)
    assert json.loads(sim.spec) == data and sim.duration_s == 1.0


def test_the_core_tables_match_the_configuration_models():
    for model, rows in ((BeamConfig, _core.beam_fields()), (ServoConfig, _core.servo_fields())):
        fields = {name: f for name, f in model.model_fields.items()
                  if name not in ("spool_dynamics", "initial_pressure")}
        assert [r[0] for r in rows] == list(fields), model.__name__
        for name, unit, _ in rows:
            ours = field_unit(fields[name])
            # The same unit, whatever the spelling: one of it in the other's unit is 1.
            fmi = unit.replace("Pa0.5", "Pa^0.5").replace("m.", "m*").replace("s.", "s*").replace("N.", "N*")
            fmi = fmi.replace("m2", "m^2").replace("m3", "m^3").replace("m4", "m^4")
            fmi = fmi.replace("s2", "s^2")
            quantity = "1" if unit == "1" else f"1 {fmi}"
            assert to_si(quantity, "1" if ours == "-" else ours) == pytest.approx(1.0), (name, unit, ours)
    assert list(CHANNEL_UNITS)[:3] == ["time", "reference", "piston"] and CHANNEL_UNITS["pressure_a"] == "Pa"
    assert list(CHANNEL_UNITS) == list(_core.Simulation.channels())
    assert SCHEMES == {"fd": True, "fd-collocated": False, "spectral": True}
    assert set(CONTROLLER_KINDS) == {"none", "p", "imc", "mold-tracking"} and CONTROLLER_KINDS["none"][2]
    # The tracking law has filters (the design designs them), runs in discrete time only, and is a law.
    assert CONTROLLER_KINDS["mold-tracking"] == (True, False, False)


def test_the_frequency_schedule_is_the_core_s():
    from moldosc.analysis.sliding import reference_phase

    points = [(0.0, 4.35), (2.0, 4.35), (2.0, 4.4), (5.0, 5.0)]
    t = np.linspace(0, 6, 6001)
    phase = reference_phase(t, points, 4.35)
    # θ' = 2π f: the phase's slope is the scheduled frequency, and at the end the integral in closed form.
    caster = load_preset("nucor-caster").with_section("operation", frequency_schedule=[list(p) for p in points])
    operation = caster.operation
    assert np.allclose(np.gradient(phase, t)[1:-1] / (2 * np.pi),
                       [operation.scheduled_frequency(x) for x in t[1:-1]], atol=0.03)
    exact = 2 * np.pi * (4.35 * 2 + (4.4 + 5.0) / 2 * 3 + 5.0 * 1)
    assert phase[-1] == pytest.approx(exact, rel=1e-13)


def test_prepare_with_a_design_runs_that_design():
    from moldosc.design import design_filters

    plant = load_preset("nucor-testbed").with_section("discretization", n=20)
    matched = prepare(plant, controller="p", batch=False).plant
    design = design_filters(matched.with_section("operation", controller="imc"))
    prepared = prepare(matched, matched=True, design=design, duration=1.0)
    filters = prepared.spec.data["controller"]["filters"]
    assert prepared.spec.data["controller"]["kind"] == "imc" and [f["frequency_hz"] for f in filters] == [9.2]
    assert prepared.design is design and prepared.plant == design.plant


def test_what_cannot_run_is_refused_before_anything_is_written(tmp_path, capsys):
    spec = tmp_path / "never.json"
    for flags, message in ((["--timing", "continuous"], "the modal step does not carry"),
                           (["--model", "fd-collocated"], "symmetric stiffness"),
                           # A recording beyond any memory: refused up front, not an allocation abort.
                           (["--duration", "1e9", "--no-match-resonance"], "memory")):
        assert main(["simulate", "nucor-testbed", "--n", "20", *flags, "--write-spec", str(spec)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and not spec.exists(), err
    assert main(["simulate", "nucor-testbed", "--n", "20", "--no-match-resonance", "--rate", "1e7",
                 "--duration", "1000"]) == 2
    assert "--duration" in capsys.readouterr().err


def test_a_number_beyond_a_double_is_named_with_its_position(tmp_path):
    good = prepare(load_preset("nucor-testbed"), controller="p", duration=1.0).spec.to_json()
    assert '  "duration_s": 1.0' in good
    path = tmp_path / "big.json"
    path.write_text(good.replace('"duration_s": 1.0', '"duration_s": 1e400'))
    before = good[: good.index('"duration_s"')]
    line, column = before.count("\n") + 1, len(before) - before.rfind("\n") + len('"duration_s": ')
    with pytest.raises(ConfigError) as err:
        read_spec(path)
    assert f"the number 1e400 at line {line} column {column} (char " in str(err.value)
    assert "out of the range of a double (magnitude at most 1.798e+308)" in str(err.value)


def test_a_result_file_s_spec_attribute_is_capped_as_a_spec_file_is(tmp_path):
    from moldosc.io import TEXT_INPUT_BYTES

    good = prepare(load_preset("nucor-testbed"), controller="p", duration=1.0).spec.to_json()
    padded = good[:-2] + " " * (TEXT_INPUT_BYTES + 1 - len(good)) + good[-2:]
    for name, value in (("variable", padded), ("fixed", np.bytes_(padded.encode()))):
        path = tmp_path / f"{name}.h5"
        with h5py.File(path, "w", libver="latest") as f:  # dense attribute storage holds more than 64 KiB
            f.attrs["spec"] = value
        with pytest.raises(ConfigError) as err:
            read_spec(path)
        assert f"its spec attribute holds {TEXT_INPUT_BYTES + 1} bytes" in str(err.value), name
        assert f"at most {TEXT_INPUT_BYTES} (1 MiB)" in str(err.value), name
    path = tmp_path / "fits.h5"
    with h5py.File(path, "w", libver="latest") as f:
        f.attrs["spec"] = good
    assert read_spec(path).data["duration_s"] == 1.0


def test_a_spec_file_with_a_byte_order_mark_reads_as_one_without(tmp_path):
    """TOML and CSV files accept an editor's byte-order mark; a spec JSON file was refused for one."""
    from moldosc.engine import read_spec

    plain = tmp_path / "plain.json"
    assert main(["simulate", "nucor-testbed", "--duration", "3", "--write-spec", str(plain)]) == 0
    marked = tmp_path / "marked.json"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert read_spec(marked).digest == read_spec(plain).digest


def test_a_written_design_runs_on_a_changed_plant_with_its_filters_as_written(tmp_path, capsys):
    # The filter designed at the testbed's nominal mold, run on a mold of 5500 kg (a design there is refused by
    # simulate: the averaged Jacobian of the saturating orbit has a growing pole): the run removes the harmonic.
    spec_file, result_file = tmp_path / "run.json", tmp_path / "varied.h5"
    assert main(["simulate", "nucor-testbed", "--controller", "imc", "--write-spec", str(spec_file)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", str(spec_file), "--set", "beam.mold_mass=5500", "--duration", "12",
                 "--out", str(result_file), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    written, varied = read_spec(spec_file), read_spec(result_file)
    assert varied.data["plant"]["beam"]["mold_mass"] == 5500.0
    assert written.data["plant"]["beam"]["mold_mass"] == pytest.approx(2163.0, abs=0.5)
    assert varied.data["controller"] == written.data["controller"]  # the filters kept as written
    assert {k: v for k, v in varied.data.items() if k not in ("plant", "duration_s")} == \
        {k: v for k, v in written.data.items() if k not in ("plant", "duration_s")}
    order_2 = next(h for h in summary["mold"]["harmonics"] if h["order"] == 2)
    assert order_2["amplitude_m"] < 1e-6  # against 0.74 mm under P control at this mass
    # The same change of the plant from the configuration gives the same plant section: one rule.
    config = written.config().model_dump(mode="json")
    config["beam"]["mold_mass"] = 5500.0
    from moldosc.config import validate_plant

    assert build_spec(validate_plant(config, "test")).data["plant"] == varied.data["plant"]


@pytest.mark.parametrize("flags, expected", [
    (["--set", "operation.imc_zeta=0.3"], "only the plant's sections may change"),
    (["--set", "operation.reference_frequency=5"], "only the plant's sections may change"),
    (["--set", "beam.mold_mass=-3"], "beam.mold_mass = -3"),
    (["--set", "beam.mold_mass=5500", "--set", "beam.mold_mass=6000"], "set twice"),
    (["--gain", "2"], "give no preset"),
])
def test_a_written_spec_refuses_changes_of_its_design(tmp_path, capsys, flags, expected):
    spec_file = tmp_path / "run.json"
    assert main(["simulate", "nucor-testbed", "--controller", "imc", "--n", "20", "--write-spec",
                 str(spec_file)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", str(spec_file), *flags]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_plant_change_that_changes_the_law_as_written_is_refused(tmp_path, capsys):
    # The mold-tracking law holds a model of the beam's response: a changed mold changes the law the spec writes.
    spec_file = tmp_path / "run.json"
    assert main(["simulate", "nucor-testbed-nonsinusoidal", "--n", "20", "--write-spec", str(spec_file)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", str(spec_file), "--set", "beam.mold_mass=2500"]) == 2
    err = capsys.readouterr().err
    assert "would change controller" in err and "beam.mold_mass" in err
