"""The `moldosc` command: outputs in the documented shapes, errors without tracebacks."""

import json
import subprocess
import sys

import pytest

from moldosc.cli import main
from moldosc.reports import beam_report


def run_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("preset", ["nucor-testbed", "severstal", "nucor-caster"])
def test_every_command_on_every_preset(capsys, preset):
    fr = run_json(capsys, "freqresp", preset, "--json", "--points", "300")
    assert set(fr) >= {"frequency_hz", "magnitude", "phase_deg", "peaks"}
    assert len(fr["frequency_hz"]) == len(fr["magnitude"]) == len(fr["phase_deg"]) == 300
    target = {"nucor-testbed": 9.02, "severstal": 5.5, "nucor-caster": 12.5}[preset]
    assert min(abs(p["frequency_hz"] - target) for p in fr["peaks"]) < 0.01

    m = run_json(capsys, "modes", preset, "--n", "12", "--json")
    freqs = [x["frequency_hz"] for x in m["modes"]]
    assert freqs == sorted(freqs) and all(x["damping_ratio"] > 0 for x in m["modes"])

    d = run_json(capsys, "discretization", preset, "--n", "8,16", "--json")
    assert [r["n"] for r in d["rows"]] == [8, 16]
    assert set(d["rows"][0]) >= {"n", "max_real_eig_per_s", "stable", "resolution_per_s", "damped_natural_hz",
                                 "resonance_hz", "normalized_resonance", "time_s"}
    assert not {"max_real_eig", "resolution", "seconds"} & set(d["rows"][0])
    assert d["analytic_resonance_hz"] == pytest.approx(target, abs=0.01)

    t = run_json(capsys, "tune", preset, "--param", "mold_mass", "--target-resonance", "8", "--json")
    assert set(t) >= {"param", "value", "achieved"} and t["achieved"] == pytest.approx(8.0)

    assert main(["show", preset]) == 0
    assert "beam.mold_mass" in capsys.readouterr().out


def test_freqresp_fd_and_plot(capsys, tmp_path):
    out = tmp_path / "h.png"
    fr = run_json(capsys, "freqresp", "nucor-testbed", "--model", "fd", "--n", "35", "--fmin", "5",
                  "--fmax", "15", "--points", "200", "--json", "--plot", str(out))
    assert out.stat().st_size > 10_000
    assert len(fr["peaks"]) == 1 and fr["peaks"][0]["gain"] == pytest.approx(40.0, rel=1e-2)


def test_config_file_and_set(capsys, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('base = "nucor-testbed"\nname = "heavier"\ndescription = "test"\n[beam]\nmold_mass = 3000\n')
    fr = run_json(capsys, "freqresp", "--config", str(f), "--set", "beam.mold_damping=0", "--json", "--points", "400")
    top = max(fr["peaks"], key=lambda p: p["gain"])
    assert top["frequency_hz"] < 9.0 and top["gain"] > 1000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["freqresp", "nucor-testbed", "--set", "beam.mold_mass=-5"], "beam.mold_mass = -5"),
        (["freqresp", "nope"], "unknown preset 'nope'"),
        (["freqresp"], "give a preset name"),
        (["freqresp", "nucor-testbed", "--fmin", "10", "--fmax", "5"], "fmax = 5.0"),
        (["tune", "nucor-testbed", "--param", "mold_damping", "--target-resonance", "30"], "cannot be reached"),
        (["modes", "nucor-testbed", "--set", "beam.youngs_modulus='1 m'"], "expected Pa"),
    ],
)
def test_errors_exit_2_with_a_message(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv",
    [
        ["freqresp", "nucor-testbed", "--n", "3"],
        ["discretization", "nucor-testbed", "--n", "20,x"],
        ["tune", "nucor-testbed", "--param", "length", "--target-resonance", "9"],
        ["freqresp", "nucor-testbed", "--fmax", "-1"],
    ],
)
def test_bad_arguments_exit_2_without_traceback(argv):
    proc = subprocess.run([sys.executable, "-m", "moldosc.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "error" in proc.stderr


def test_beam_report(tmp_path, testbed):
    report = beam_report(testbed, tmp_path, cells=(20, 35))
    text = report.markdown.read_text()
    for fig in ("freqresp.png", "freqresp_zoom.png", "discretization.png"):
        assert (tmp_path / fig).stat().st_size > 10_000 and fig in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["analytic_resonance"]["gain"] == pytest.approx(40.0, rel=1e-6)
    fd_rows, colloc_rows, spectral_rows = summary["discretization"]
    assert all(r["stable"] for r in fd_rows["rows"])
    assert colloc_rows["unstable_n"] == [20, 35]
    # Exponential convergence of the spectral element: degree 8 beats fd with 35 cells by 1e5.
    errors = {r["n"]: abs(r["normalized_resonance"] - 1) for r in spectral_rows["rows"]}
    fd35 = abs(fd_rows["rows"][1]["normalized_resonance"] - 1)
    assert errors[8] < 1e-5 * fd35 and errors[4] > 10 * errors[6]
    assert not list(tmp_path.glob(".*")), "no temporary files left behind"


def test_a_closed_standard_output_is_an_error_not_a_silent_success():
    """`moldosc show PRESET >&-` exited 0 having written nothing anywhere."""
    import shlex
    import subprocess
    import sys

    command = f"exec 1>&-; {shlex.quote(sys.executable)} -m moldosc.cli show nucor-testbed"
    run = subprocess.run(["bash", "-c", command], capture_output=False, stderr=subprocess.PIPE, text=True, timeout=60)
    assert run.returncode == 2 and "standard output is closed" in run.stderr, run.stderr
