"""`moldosc diagnose` on recordings the simulator wrote, made to look measured:
noise, offsets, a non-integer number of periods, missing samples."""

import json

import numpy as np
import pytest
import scipy.io

from moldosc.analysis.diagnosis import diagnose_signals
from moldosc.analysis.harmonics import harmonic_analysis
from moldosc.cli import main
from moldosc.cli.diagnose import DIAGNOSIS_FILES


@pytest.fixture(scope="module")
def measured(testbed_case):
    """The P run's last 8.3 s (38.2 periods) with 2 µm noise, offsets and 1 % of samples lost."""
    s = testbed_case.plain.result.signals
    rng = np.random.default_rng(7)
    keep = s["time"] >= s["time"][-1] - 8.3
    t = s["time"][keep]
    piston = s["piston"][keep] + 4.2e-3 + 2e-6 * rng.standard_normal(t.size)
    mold = s["mold"][keep] - 1.7e-3 + 2e-6 * rng.standard_normal(t.size)
    for x in (piston, mold):
        x[rng.random(t.size) < 0.01] = np.nan
    # What the plant really did over the same whole periods, from the clean signals.
    truth = {name: harmonic_analysis(s["time"], s[name], 4.6, periods=38) for name in ("piston", "mold")}
    return {"t": t, "piston": piston, "mold": mold, "reference": s["reference"][keep], "truth": truth,
            "mold_clean": s["mold"][keep]}


def _check_against_truth(result: dict, truth) -> None:
    assert result["fundamental_hz"] == pytest.approx(4.6, abs=2e-4)
    for name in ("piston", "mold"):
        got = {h["order"]: h["amplitude_m"] for h in result[name]}
        for order, tol in ((1, 1e-3), (2, 0.03)):
            assert got[order] == pytest.approx(truth[name].amplitude(order), rel=tol), (name, order)
    ratio = result["amplification"][1]["ratio"]
    assert ratio == pytest.approx(truth["mold"].amplitude(2) / truth["piston"].amplitude(2), rel=0.04)
    assert result["resonance_excited"] and result["resonant_orders"] == [2]
    assert [round(f, 2) for f in result["recommended_filter_hz"][:1]] == [9.2]


def test_csv_with_noise_offsets_gaps_and_a_partial_period(measured, tmp_path, capsys):
    path = tmp_path / "plant.csv"
    with open(path, "w") as f:
        f.write("time [s],piston [mm],mold [mm],reference [m]\n")
        for row in zip(measured["t"], 1e3 * measured["piston"], 1e3 * measured["mold"], measured["reference"]):
            f.write(",".join("" if np.isnan(v) else repr(float(v)) for v in row) + "\n")
    assert main(["diagnose", str(path), "--json", "--out", str(tmp_path / "fig")]) == 0
    result = json.loads(capsys.readouterr().out)
    _check_against_truth(result, measured["truth"])
    assert result["missing_fraction"] == pytest.approx(0.02, abs=0.005)
    # Velocity THD of the mold from the harmonics: the distortion the P loop leaves.
    assert result["velocity_thd"]["mold"] > 0.4
    t_data = complex(*result["T_data_fundamental"])
    assert abs(t_data - complex(0.9811, -0.2334)) < 0.01
    assert (tmp_path / "fig" / "spectra.png").stat().st_size > 0 and (tmp_path / "fig" / "diagnosis.json").exists()
    assert {p.name for p in (tmp_path / "fig").iterdir()} == set(DIAGNOSIS_FILES)


def test_hdf5_written_by_simulate_and_mat_without_time(testbed_case, measured, tmp_path, capsys):
    h5 = tmp_path / "run.h5"
    testbed_case.plain.result.to_hdf5(h5)
    assert main(["diagnose", str(h5), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["fundamental_hz"] == pytest.approx(4.6, abs=2e-4) and result["resonant_orders"] == [2]
    mat = tmp_path / "plant.mat"
    scipy.io.savemat(mat, {"xp": measured["piston"], "xm": measured["mold"]})
    assert main(["diagnose", str(mat), "--piston", "xp", "--mold", "xm", "--rate", "2000", "--json"]) == 0
    _check_against_truth(json.loads(capsys.readouterr().out), measured["truth"])


def test_mold_acceleration_gives_the_same_harmonics(measured):
    t = measured["t"]
    dt = t[1] - t[0]
    acceleration = np.gradient(np.gradient(measured["mold_clean"], dt), dt)
    d = diagnose_signals(t, measured["piston"], acceleration, mold_is_acceleration=True)
    truth = measured["truth"]["mold"]
    for order in (1, 2):
        # Central differences shrink a harmonic by sinc²-like factors: 1e-4 at 9.2 Hz, 2 kHz.
        assert d.mold.amplitude(order) == pytest.approx(truth.amplitude(order), rel=2e-3)
    assert d.resonant_orders == [2]


def test_a_loop_without_resonance_excitation_is_reported_clean(testbed_case):
    s = testbed_case.filtered.result.signals
    keep = s["time"] >= s["time"][-1] - 5.0
    d = diagnose_signals(s["time"][keep], s["piston"][keep], s["mold"][keep])
    assert not d.resonance_excited and 9.2 not in [round(f, 1) for f in d.recommended_hz]


@pytest.mark.parametrize("columns, args, message", [
    ({"time": np.arange(0, 0.3, 5e-4)}, [], "periods of"),
    ({"time": np.arange(0, 3, 5e-4), "nan": True}, [], "no usable signal"),
    ({"time": np.arange(0, 3, 5e-4)}, ["--piston", "x_piston"],
     "no column 'x_piston' for the piston position; available"),
    ({}, [], "no time column"),
])
def test_bad_recordings_get_clear_errors(tmp_path, capsys, columns, args, message):
    t = columns.get("time", np.arange(0, 3, 5e-4))
    piston = 3e-3 * np.sin(2 * np.pi * 4.6 * t)
    mold = np.full_like(t, np.nan) if columns.get("nan") else -4e-3 * np.sin(2 * np.pi * 4.6 * t)
    path = tmp_path / "bad.csv"
    header = (["time"] if "time" in columns else []) + ["piston", "mold"]
    data = ([t] if "time" in columns else []) + [piston, mold]
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(header), comments="")
    assert main(["diagnose", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_recording_whose_session_was_reset_is_analysed_over_its_last_run(tmp_path, capsys):
    """A `serve --record` whose session was reset starts its time again at 0: diagnose refused the whole file
    (times must increase), where `view` replays its last run; one rule (recordings.last_run) for both."""
    import h5py

    from moldosc.cli import main

    whole, reset = tmp_path / "run.h5", tmp_path / "reset.h5"
    assert main(["simulate", "nucor-testbed", "--controller", "p", "--out", str(whole)]) == 0
    with h5py.File(whole) as f, h5py.File(reset, "w") as g:
        for k, v in f.attrs.items():
            g.attrs[k] = v
        for name in f["signals"]:
            x = f[f"signals/{name}"][()]
            g.create_dataset(f"signals/{name}", data=np.concatenate([x[:8000], x]))  # 4 s, then the run again
            for k, v in f[f"signals/{name}"].attrs.items():
                g[f"signals/{name}"].attrs[k] = v
    capsys.readouterr()
    assert main(["diagnose", str(whole), "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert main(["diagnose", str(reset), "--json"]) == 0
    captured = capsys.readouterr()
    assert "the session was reset or restored while recording (at sample 8000" in captured.err
    again = json.loads(captured.out)
    assert again["fundamental_hz"] == alone["fundamental_hz"]
    assert [h["amplitude_m"] for h in again["mold"]] == [h["amplitude_m"] for h in alone["mold"]]
    # A restore goes back to a saved state's time, not to the start: its last run is analysed as well.
    restored = tmp_path / "restored.h5"
    with h5py.File(whole) as f, h5py.File(restored, "w") as g:
        for k, v in f.attrs.items():
            g.attrs[k] = v
        for name in f["signals"]:
            x = f[f"signals/{name}"][()]
            g.create_dataset(f"signals/{name}", data=np.concatenate([x[:8000], x[4000:]]))  # 4 s, back to 2 s
            for k, v in f[f"signals/{name}"].attrs.items():
                g[f"signals/{name}"].attrs[k] = v
    assert main(["diagnose", str(restored), "--json"]) == 0
    captured = capsys.readouterr()
    assert "reset or restored while recording (at sample 8000, time 3.9995 s → 2 s)" in captured.err
    assert json.loads(captured.out)["fundamental_hz"] == pytest.approx(alone["fundamental_hz"], rel=1e-6)
