"""CSV outputs (--csv FILE.csv | -): what they hold agrees with --json, '-' is
standard output and nothing else goes there, refusals are one line."""

import csv
import errno
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from moldosc.cli import main

QUICK_SIM = ["simulate", "nucor-testbed", "--duration", "2.5", "--n", "20", "--no-match-resonance"]

#: Every command with a CSV output, quick.
COMMANDS = {
    "freqresp": ["freqresp", "nucor-testbed", "--points", "300"],
    "modes": ["modes", "nucor-testbed", "--n", "12"],
    "discretization": ["discretization", "nucor-testbed", "--n", "8,16"],
    "simulate": QUICK_SIM,
}

HEADERS = {
    "freqresp": ["frequency_hz", "magnitude", "phase_deg"],
    "modes": ["frequency_hz", "damped_frequency_hz", "damping_ratio"],
    "discretization": ["n", "max_real_eig_per_s", "stable", "verdict", "resolution_per_s", "damped_natural_hz",
                       "normalized_damped_natural", "resonance_hz", "resonance_gain", "normalized_resonance",
                       "time_s"],
}


def _rows(text):
    rows = list(csv.reader(io.StringIO(text)))
    assert rows and all(len(r) == len(rows[0]) for r in rows), "a rectangular table"
    return rows[0], rows[1:]


def _number(cell):
    if cell in ("true", "false"):
        return cell == "true"
    return cell if cell in ("stable", "unstable", "unresolved") else float(cell)


def _columns(text):
    header, body = _rows(text)
    return {name: [_number(r[i]) for r in body] for i, name in enumerate(header)}


def test_freqresp_csv_is_its_json(capsys, tmp_path):
    out = tmp_path / "fr.csv"
    assert main([*COMMANDS["freqresp"], "--json", "--csv", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    text = out.read_text()
    header, _ = _rows(text)
    assert header == HEADERS["freqresp"]
    cols = _columns(text)
    # Every digit: the numbers read back are the JSON's, bit for bit.
    for key in HEADERS["freqresp"]:
        assert cols[key] == data[key] and len(cols[key]) == 300, key
    # The resonance is in the table where the (refined) peak says: |x_m/x_p| ≈ 40 near 9.02 Hz.
    i = int(np.argmax(cols["magnitude"]))
    (peak,) = data["peaks"]
    assert cols["frequency_hz"][i] == pytest.approx(peak["frequency_hz"], rel=0.01)
    assert peak["gain"] * 0.95 < cols["magnitude"][i] <= peak["gain"]


def test_modes_csv_is_its_json(capsys, tmp_path):
    out = tmp_path / "m.csv"
    assert main([*COMMANDS["modes"], "--json", "--csv", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    text = out.read_text()
    assert _rows(text)[0] == HEADERS["modes"]
    cols = _columns(text)
    assert len(cols["frequency_hz"]) == len(data["modes"]) == 48
    for key in HEADERS["modes"]:
        assert cols[key] == [m[key] for m in data["modes"]], key


def test_discretization_csv_is_its_json(capsys, tmp_path):
    out = tmp_path / "d.csv"
    assert main([*COMMANDS["discretization"], "--json", "--csv", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    text = out.read_text()
    assert _rows(text)[0] == HEADERS["discretization"]
    cols = _columns(text)
    # One schema: the CSV's columns are the JSON rows' keys, in the same order.
    assert [list(r) for r in data["rows"]] == [HEADERS["discretization"]] * len(data["rows"])
    for column in HEADERS["discretization"]:
        assert cols[column] == [r[column] for r in data["rows"]], column
    assert cols["n"] == [8, 16] and cols["stable"] == [True, True]


def test_an_unstable_model_still_writes_its_table_and_exits_1(capsys):
    assert main(["modes", "nucor-testbed", "--model", "fd-collocated", "--n", "20", "--csv", "-"]) == 1
    captured = capsys.readouterr()
    cols = _columns(captured.out)
    assert captured.err == "" and len(cols["damping_ratio"]) > 10
    # fd-collocated at n = 20 is unstable: some mode has negative damping.
    assert min(cols["damping_ratio"]) < 0


def test_simulate_csv_is_what_its_json_summarises(capsys, tmp_path):
    from moldosc.analysis.summary import Intent, summarize
    from moldosc.beam import lever_ratio
    from moldosc.config import load_preset

    out = tmp_path / "run.csv"
    assert main([*QUICK_SIM, "--json", "--csv", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    header, _ = _rows(out.read_text())
    assert header[:3] == ["time [s]", "reference [m]", "piston [m]"]
    cols = _columns(out.read_text())
    signals = {name.split(" [")[0]: np.array(values) for name, values in cols.items()}
    assert signals["time"].size == 5000
    plant = load_preset("nucor-testbed").with_section("discretization", n=20)  # as QUICK_SIM runs it
    op = plant.operation
    again = summarize(signals, op.reference_frequency, op.casting_speed, reference_amplitude=op.reference_amplitude,
                      intent=Intent(op.waveform, lever_ratio(plant)), spool_limit=plant.servo.spool_limit)
    # The same signals, every digit: the summary of the CSV is the JSON summary.
    assert json.loads(json.dumps(again.to_dict())) == data


@pytest.mark.parametrize("command", list(COMMANDS))
def test_csv_to_standard_output_is_the_file_and_nothing_else(capsys, tmp_path, command):
    argv = COMMANDS[command]
    out = tmp_path / "t.csv"
    assert main([*argv, "--csv", str(out)]) == 0
    to_file = capsys.readouterr()
    assert main([*argv, "--csv", "-"]) == 0
    piped = capsys.readouterr()
    assert piped.err == "", "no message at all"
    if command == "discretization":
        # The wall time differs from run to run; everything else is the same.
        strip = lambda text: [r[:-1] for r in _rows(text)[1]]  # noqa: E731
        assert strip(piped.out) == strip(out.read_text()) and _rows(piped.out)[0] == HEADERS[command]
    else:
        assert piped.out == out.read_text()
    # The file run prints the human summary (not the table); the piped run prints nothing but the table.
    assert "Hz" in to_file.out and ",".join(_rows(piped.out)[0]) not in to_file.out
    assert not list(tmp_path.glob(".*")), "no temporaries"


def test_simulate_csv_to_standard_output_sends_its_messages_to_stderr(capsys, tmp_path):
    h5 = tmp_path / "run.h5"
    assert main([*QUICK_SIM, "--csv", "-", "--out", str(h5)]) == 0
    captured = capsys.readouterr()
    header, body = _rows(captured.out)
    assert header[0] == "time [s]" and len(body) == 5000
    assert captured.err == f"  signals written to {h5}\n" and h5.stat().st_size > 10_000


@pytest.mark.parametrize("command", list(COMMANDS))
def test_csv_to_standard_output_with_json_is_refused(capsys, tmp_path, command):
    extra = ["--plot", str(tmp_path / "p.png")] if command in ("freqresp", "discretization") else []
    assert main([*COMMANDS[command], "--csv", "-", "--json", *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert "--csv - and --json would both write to standard output" in captured.err
    assert not list(tmp_path.iterdir()), "refused before any work"


@pytest.mark.parametrize("argv, flag", [(["freqresp", "nucor-testbed"], "--plot"), (QUICK_SIM, "--out"),
                                        (QUICK_SIM, "--write-spec")])
def test_only_an_output_that_says_so_takes_standard_output(capsys, argv, flag):
    assert main([*argv, flag, "-"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "file name ends in" in captured.err and captured.err.count("\n") == 1


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_csv_path_in_a_read_only_folder_is_one_line_and_leaves_nothing(capsys, tmp_path, monkeypatch, command):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    if os.geteuid() == 0:  # root writes anywhere: what another user meets is played here
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if os.fspath(p) == str(locked)
                            and mode & os.W_OK else real(p, mode, **kw))
    try:
        assert main([*COMMANDS[command], "--csv", str(locked / "t.csv")]) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1 and "Traceback" not in captured.err
        assert "--csv" in captured.err and "is not a writable directory" in captured.err
        assert not list(locked.iterdir())
    finally:
        locked.chmod(0o755)


def test_a_csv_that_cannot_be_written_is_one_line_and_leaves_nothing(capsys, tmp_path, monkeypatch):
    import tempfile

    def refused(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), kwargs.get("dir"))

    monkeypatch.setattr(tempfile, "mkstemp", refused)
    assert main([*COMMANDS["freqresp"], "--csv", str(tmp_path / "fr.csv")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and "Permission denied" in captured.err
    assert not list(tmp_path.iterdir())


def test_a_file_that_fails_leaves_nothing_on_standard_output(capsys, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    def full(self, path, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(Figure, "savefig", full)
    assert main([*COMMANDS["freqresp"], "--csv", "-", "--plot", str(tmp_path / "fr.png")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert f"cannot write {tmp_path / 'fr.png'}: No space left on device" in captured.err
    assert not list(tmp_path.iterdir())


def _moldosc(argv, buffered):
    """The command in a process of its own; ``buffered``: standard output block-buffered, as it is for a
    user (unless $PYTHONUNBUFFERED is set, as it may be here: then each write goes out at once)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    if not buffered:
        env["PYTHONUNBUFFERED"] = "1"
    return subprocess.Popen([sys.executable, "-m", "moldosc.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.parametrize("buffered", [True, False], ids=["buffered", "unbuffered"])
def test_a_reader_that_stops_early_ends_the_command_quietly(buffered):
    # `| head -1`: 10000 points are ~600 kB, far more than a pipe holds: the writer meets the closed pipe.
    proc = _moldosc(["freqresp", "nucor-testbed", "--points", "10000", "--csv", "-"], buffered)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 0 and err == "", err
    assert first == "frequency_hz,magnitude,phase_deg\n"


@pytest.mark.parametrize("argv", [["modes", "nucor-testbed", "--n", "8", "--csv", "-"],
                                  ["discretization", "nucor-testbed", "--n", "8", "--csv", "-"],
                                  ["freqresp", "nucor-testbed", "--points", "50", "--json"]])
@pytest.mark.parametrize("buffered", [True, False], ids=["buffered", "unbuffered"])
def test_a_reader_that_reads_nothing_ends_the_command_quietly(argv, buffered):
    # `| true`: a small output (still in the buffer when the command ends, if buffered) meets a pipe closed
    # from the start.
    proc = _moldosc(argv, buffered)
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 0 and err == "", err


def test_printed_figures_carry_their_units(capsys):
    assert main([*COMMANDS["freqresp"]]) == 0
    out = capsys.readouterr().out
    assert "|x_m/x_p|" in out and " Hz  gain " in out
    assert main(["discretization", "nucor-testbed", "--n", "8"]) == 0
    out = capsys.readouterr().out
    assert "max Re λ [1/s]" in out and "resonance [Hz]" in out and "time [s]" in out
    assert main(["modes", "nucor-testbed", "--n", "8"]) == 0
    assert "1/s" in capsys.readouterr().out
    assert main(["tune", "nucor-testbed", "--param", "mold_mass", "--target-resonance", "8"]) == 0
    assert "kg gives resonance 8 Hz (target 8 Hz)" in capsys.readouterr().out
    assert main(["tune", "nucor-testbed", "--param", "mold_damping", "--target-peak-gain", "40"]) == 0
    assert "N·s/m gives peak gain |x_m/x_p| 40" in capsys.readouterr().out


def test_the_longest_name_the_check_allows_is_written(capsys, tmp_path):
    # One output is written through one temporary (not a temporary inside another): a name with just the
    # room for it is written, not refused after the work.
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    out = tmp_path / ("x" * (name_max - 10 - len(".csv")) + ".csv")
    assert main([*COMMANDS["freqresp"], "--csv", str(out)]) == 0
    capsys.readouterr()
    assert _rows(out.read_text())[0] == HEADERS["freqresp"]
    assert [p.name for p in tmp_path.iterdir()] == [out.name]
