"""SIGTERM and SIGHUP stop a command as Ctrl-C does (moldosc.cli.main):
`serve` stops its session and writes its recording whole; a command killed
while writing leaves neither a half-written result nor a temporary."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import pytest

from moldosc.cli import main, stop_signals

QUICK = ["simulate", "nucor-testbed", "--duration", "2.5", "--n", "20", "--no-match-resonance"]


def _serve_until_signalled(tmp_path, signum):
    record = tmp_path / "served.h5"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "serve", "nucor-testbed", "--controller", "p",
                             "--record", str(record), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        lines = []
        deadline = time.monotonic() + 60
        # Two status lines (on standard error: with --json standard output is the final status alone): the
        # loop has run for over a second.
        while sum(line.startswith("  t =") for line in lines) < 2 and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
        assert sum(line.startswith("  t =") for line in lines) == 2, (lines, proc.stdout.read())
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    return proc.returncode, out, "".join(lines) + err, record


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_ends_serve_with_its_recording_written_whole(tmp_path, signum):
    code, out, err, record = _serve_until_signalled(tmp_path, signum)
    assert code == 0 and "Traceback" not in err, err
    assert f"recording written to {record}" in err
    status = json.loads(out)
    with h5py.File(record) as f:
        t = f["signals/time"][()]
        assert json.loads(f.attrs["status"])["steps"] == status["steps"] == t.size > 1000
        assert f["signals/piston"].size == t.size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["served.h5"], "no temporary left beside it"


def _signalled_while_writing(signum):
    """A CSV writer that sends ``signum`` to this process halfway through
    (the HDF5 file's temporary is written by then): the handler fires inside it."""

    def to_csv(result, path):
        path.write_text("time,piston\n0,0\n")
        os.kill(os.getpid(), signum)
        # Python runs the handler at the next bytecode: nothing after this line is reached.
        time.sleep(5)
        path.write_text("never")

    return to_csv


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)], ids=["SIGTERM", "SIGHUP"])
def test_a_stop_signal_while_writing_leaves_no_result_and_no_temporary(tmp_path, capsys, monkeypatch, signum, code):
    from moldosc.engine import RunResult

    monkeypatch.setattr(RunResult, "to_csv", _signalled_while_writing(signum))
    start = time.monotonic()
    assert main([*QUICK, "--out", str(tmp_path / "run.h5"), "--csv", str(tmp_path / "run.csv")]) == code
    assert time.monotonic() - start < 60 and capsys.readouterr().err == f"moldosc simulate: stopped by {signum.name}\n"
    assert not list(tmp_path.iterdir()), "neither output, no temporary"
    assert signal.getsignal(signum) is signal.SIG_DFL, "the default action is back after main"


def test_an_ignored_signal_stays_ignored(monkeypatch):
    # nohup: SIGHUP is ignored on purpose; moldosc must not turn it back into a stop.
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stop_signals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_a_stop_signal_ends_a_long_run_within_a_piece_of_it(tmp_path):
    """The core runs without the interpreter; the engine hands it pieces of ~0.25 s, so SIGTERM does not
    wait for the whole run (before: 12–14 s for a 20 s rk4 run)."""
    run = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "simulate", "nucor-testbed", "--integrator", "rk4",
                            "--n", "300", "--no-match-resonance", "--duration", "20", "--out", str(tmp_path / "r.h5")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)
    sent = time.monotonic()
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 143 and "stopped by SIGTERM" in err, err
    assert time.monotonic() - sent < 3.0
    assert not list(tmp_path.iterdir())


def test_a_stop_signal_ends_a_long_dense_eigen_analysis_at_once():
    """`modes --n 500` spends ~20 s in one LAPACK call (a 4000 × 4000 state matrix); it runs in a worker
    thread, so SIGTERM is taken by the main thread at once instead of after the call."""
    run = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "modes", "nucor-testbed", "--n", "500"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)
    sent = time.monotonic()
    run.send_signal(signal.SIGTERM)
    out, err = run.communicate(timeout=120)
    # Before the work, the estimate of it (about 20 s on the development machine); after the stop, nothing more.
    *before, last = err.splitlines()
    assert run.returncode == 143 and last == "moldosc modes: stopped by SIGTERM", err
    assert all(line.startswith("moldosc: the dense eigen-analysis of") for line in before), err
    assert time.monotonic() - sent < 2.0 and "natural" not in out


def test_a_stop_swallowed_by_a_finalizer_still_stops_the_command_before_its_outputs(tmp_path, capsys, monkeypatch):
    """A handler's exception raised inside a finalizer or weakref callback (h5py's objects have many) is
    printed as 'Exception ignored' and lost: the command then wrote its outputs and exited 0 in ~60 % of a
    tester's SIGTERMs during an HDF5 write. The signal is recorded too, and the output writers raise it
    again before they commit anything."""
    import gc
    import weakref

    from moldosc.engine import RunResult

    real = RunResult.to_csv

    def signalled_inside_a_finalizer(result, path):
        class Holder:
            pass

        holder = Holder()
        weakref.finalize(holder, lambda: os.kill(os.getpid(), signal.SIGTERM) or time.sleep(0.2))
        del holder
        gc.collect()
        real(result, path)  # goes on as if nothing happened: the exception died in the finalizer

    monkeypatch.setattr(RunResult, "to_csv", signalled_inside_a_finalizer)
    assert main([*QUICK, "--out", str(tmp_path / "run.h5"), "--csv", str(tmp_path / "run.csv")]) == 143
    err = capsys.readouterr().err
    assert err == "moldosc simulate: stopped by SIGTERM\n", err
    assert not list(tmp_path.iterdir()), "neither output, no temporary"
