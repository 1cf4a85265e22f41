"""`moldosc simulate` and `moldosc reproduce`: documented outputs, files, errors."""

import csv
import json

import h5py
import numpy as np
import pytest

from moldosc.cli import main
from moldosc.cli.jobs import REPORT_FILES
from moldosc.reports import case_report

HARMONIC_KEYS = {"order", "frequency_hz", "amplitude_m", "phase_deg"}


def test_simulate_json_summary_and_files(capsys, tmp_path):
    h5, table = tmp_path / "run.h5", tmp_path / "run.csv"
    argv = ["simulate", "nucor-testbed", "--duration", "2.5", "--imc-frequencies", "9.2", "--n", "20",
            "--no-match-resonance", "--json", "--out", str(h5), "--csv", str(table)]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    for body in ("piston", "mold"):
        part = summary[body]
        assert [h["order"] for h in part["harmonics"]] == [1, 2, 3, 4, 5, 6]
        assert all(set(h) == HARMONIC_KEYS for h in part["harmonics"])
        assert {"mean_m", "thd_position", "thd_velocity"} <= set(part)
    assert [a["order"] for a in summary["amplification"]] == [1, 2, 3, 4, 5, 6]
    assert set(summary["pressures_mean_pa"]) == {"A", "B"}
    assert summary["settled"] is False  # 2.5 s is far too short for the beam to settle
    assert summary["piston"]["harmonics"][0]["amplitude_m"] == pytest.approx(3e-3, rel=0.05)
    with h5py.File(h5) as f:
        meta = json.loads(f.attrs["metadata"])
        assert meta["config"]["operation"]["controller"] == "imc"
        assert meta["config"]["discretization"]["n"] == 20
        assert meta["config"]["beam"]["mold_mass"] == 2250.0
        assert f["signals/mold"].attrs["unit"] == "m"
        t = f["signals/time"][:]
        assert t.size == 5000 and json.loads(f.attrs["summary"]) == summary
    with open(table, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["time [s]", "reference [m]", "piston [m]"] and len(rows) == 5001
    assert np.allclose([float(r[0]) for r in rows[1:]], t)
    assert not list(tmp_path.glob(".*")), "no temporary files left behind"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "nucor-testbed", "--duration", "3", "--rate", "12"], "simulation stopped at t ="),
        (["simulate", "nucor-testbed", "--duration", "2", "--set", "operation.imc_zeta=0"], "operation.imc_zeta = 0"),
        (["simulate", "nucor-testbed", "--duration", "2", "--imc-frequencies", "1500"], "Nyquist"),
        (["simulate", "nucor-testbed", "--duration", "0.5"], "the summary analyses the last 11 whole periods"),
        (["simulate", "nucor-testbed", "--set", "servo.spool_limit=-1"], "servo.spool_limit = -1"),
        (["simulate", "nucor-testbed", "--set", "operation.integrator='euler'"], "unknown integrator"),
        (["simulate", "nucor-testbed", "--imc-frequencies", "28"], "Use the modified topology"),
        (["simulate", "nucor-testbed", "--duration", "3", "--timing", "continuous"], "the modal step does not carry"),
    ],
)
def test_simulate_errors_exit_2_with_a_message(capsys, tmp_path, argv, message):
    out = tmp_path / "never.h5"
    assert main([*argv, "--no-match-resonance", "--n", "12", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir()), "no result file, not even half of one"


def test_testbed_report(tmp_path, testbed, testbed_case):
    report = case_report(testbed, tmp_path, cells=(20, 35), case=testbed_case)
    text = report.markdown.read_text()
    # The names `reproduce --out` checks in an existing folder before its work are the ones written.
    assert {p.name for p in tmp_path.iterdir()} <= set(REPORT_FILES)
    for fig in ("positions.png", "mold_velocity.png", "spectra.png", "spectra_zoom.png", "freqresp.png",
                "discretization.png"):
        assert (tmp_path / fig).stat().st_size > 10_000 and f"({fig})" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["p"]["amplification"][1]["ratio"] > 20
    first_harmonic = {k: summary[k]["mold"]["harmonics"][1]["amplitude_m"] for k in ("p", "imc")}
    assert first_harmonic["imc"] < 0.1 * first_harmonic["p"]
    assert summary["matching"]["value"] == pytest.approx(2162.9957, rel=1e-6)
    assert summary["beam"]["analytic_resonance"]["gain"] == pytest.approx(40.0, rel=1e-6)
    assert "Harmonics" in text and "negative strip" in text
    stage = summary["filter_design"]["stages"][0]
    assert stage["frequency_hz"] == 9.2 and stage["satisfied"] and stage["phase_deg"] == 0.0
    assert "technical condition" in text and "Exact tracking" in text
    # Each run's spec is beside the report and re-runs its run bit for bit.
    from moldosc.engine import read_spec
    from moldosc.simulate import simulate_spec

    spec = read_spec(tmp_path / "spec-imc.json")
    assert spec.digest == summary["runs"]["imc"]["spec_digest"]
    rerun = simulate_spec(spec).signals
    original = testbed_case.filtered.result.signals
    assert all(np.array_equal(rerun[k].view(np.uint64), original[k].view(np.uint64)) for k in original)


@pytest.mark.slow
@pytest.mark.parametrize("case, orders, reduction", [("nucor-caster", (2, 3), 100.0), ("severstal", (2,), 4.0)])
def test_caster_reports(tmp_path, capsys, case, orders, reduction):
    assert main(["reproduce", case, "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for k in orders:
        before = summary["p"]["mold"]["harmonics"][k - 1]["amplitude_m"]
        after = summary["imc"]["mold"]["harmonics"][k - 1]["amplitude_m"]
        assert after * reduction < before, (case, k)
    for study in summary["scheduling"]:
        assert study["imc"]["max_velocity_thd"] < study["p"]["max_velocity_thd"]
    for fig in ("positions.png", "spectra_zoom.png", "scheduling.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


def test_an_offline_run_with_its_end_stops_says_how_long_the_piston_rested_on_them(capsys):
    """Stops at ±1 mm under a 3 mm reference: the piston banged them, and the summary blamed "saturation or a
    slow loop" without a word about the stops."""
    argv = ["simulate", "nucor-testbed", "--duration", "3", "--set", "end_stops.model=contact"]
    assert main([*argv, "--set", "end_stops.position=0.001"]) == 0
    out = capsys.readouterr().out
    assert "does not follow the reference (the piston rests on its end stops)" in out
    line = next(x for x in out.splitlines() if "was on an end stop for" in x)
    run = float(line.split("for ")[1].split(" s")[0])
    assert 0.5 < run < 3.0, line
    # The stops where the preset has them: never reached by the 3 mm oscillation; offline (model "auto") none.
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["end_stop_s"] == {"run": 0.0, "window": 0.0}
    assert main(["simulate", "nucor-testbed", "--duration", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["end_stop_s"] is None


def test_a_reference_the_valve_cannot_follow_says_the_valve_limits_the_stroke(capsys):
    """14.9 mm at 4.6 Hz asks 0.43 m/s of the piston, more than the 1 mm spool passes: the piston made 8.88 mm
    with exit 0 and no word (a tester took it for the end stops, which it never reached)."""
    argv = ["simulate", "nucor-testbed", "--set", "end_stops.model=contact",
            "--set", "operation.reference_amplitude=0.0149"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "the spool was at its travel limit" in x)
    assert "the valve limits the piston's speed; the piston's fundamental is 8.8" in line
    assert "of the 14.9 mm asked" in line and "on an end stop" not in out
    assert main([*argv, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    window = data["piston"]["position"]["window_s"] if "position" in data["piston"] else None
    assert data["spool_limit_s"]["window"] > 0.5 * (10 / 4.6), window
    assert data["end_stop_s"] == {"run": 0.0, "window": 0.0}
    # The stops reached at 1 Hz, where the valve keeps up: the stops are named, with the time on them.
    assert main([*argv, "--set", "operation.reference_frequency=1"]) == 0
    out = capsys.readouterr().out
    assert "the stops limit the stroke" in out and "the spool was at its travel limit" not in out
    # The nominal case touches neither.
    assert main(["simulate", "nucor-testbed", "--duration", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["spool_limit_s"] == {"run": 0.0, "window": 0.0}
