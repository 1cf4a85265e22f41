"""Progress of long work: drawn on a terminal, silent with --json, in a pipe and in the computations' results."""

import os
import pty
import subprocess
import sys

from moldosc import load_preset
from moldosc.analysis.discretization import discretization_study
from moldosc.progress import within


def _on_a_terminal(*argv: str) -> tuple[str, str]:
    """Standard error (a pseudo-terminal) and standard output (a pipe) of the command."""
    main, child = pty.openpty()
    run = subprocess.run([sys.executable, "-m", "moldosc.cli", *argv], stdout=subprocess.PIPE, stderr=child,
                         timeout=120, check=False)
    os.close(child)
    chunks = []
    while True:
        try:
            data = os.read(main, 65536)
        except OSError:  # the terminal's other end is closed
            break
        if not data:
            break
        chunks.append(data)
    os.close(main)
    return b"".join(chunks).decode(errors="replace"), run.stdout.decode()


def test_a_study_reports_each_n_in_order_of_its_cost():
    heard: list[tuple[float, str]] = []
    discretization_study(load_preset("nucor-testbed"), [10, 20], "fd", progress=lambda f, w: heard.append((f, w)))
    fractions = [f for f, _ in heard]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    assert [w for _, w in heard][:2] == ["fd n = 10", "fd n = 20"]
    # n = 20 costs about four times n = 10: it starts a fifth of the way in.
    assert fractions[1] == 0.2


def test_a_stage_maps_its_share_into_the_whole():
    heard = []
    within(lambda f, w: heard.append((f, w)), 0.5, 0.75, "beam: ")(0.5, "fd n = 35")
    assert heard == [(0.625, "beam: fd n = 35")]


def test_the_bar_is_drawn_on_a_terminal_and_never_into_json_or_a_pipe():
    # n = 200 takes about a second: long enough for the bar to be drawn while it runs.
    err, out = _on_a_terminal("discretization", "nucor-testbed", "--n", "8,200")
    assert "discretization: fd n = 200" in err and "\x1b[" in err
    assert "\x1b" not in out and "stable" in out
    err, out = _on_a_terminal("discretization", "nucor-testbed", "--n", "8,10", "--json")
    assert err == "" and out.lstrip().startswith("{")
    piped = subprocess.run([sys.executable, "-m", "moldosc.cli", "discretization", "nucor-testbed", "--n", "8,10"],
                           capture_output=True, timeout=120, check=False)
    assert piped.stderr == b""
