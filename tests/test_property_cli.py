"""Generated configurations and CLI values thrown at every command's
validation (Hypothesis): whatever comes in, the command answers (exit 0),
says no (1) or refuses in one line (2); never a traceback, never a file
left behind that it did not announce."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moldosc.cli import main
from moldosc.config import load_preset, parameter_table

pytestmark = pytest.mark.fuzz

# capsys is read (and so emptied) after every generated input, and each input gets its own folder.
_per_input = settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

KEYS = [key for key, *_ in parameter_table(load_preset("nucor-testbed"))]

#: Numbers a careless user types: signs, zeros, extremes, non-numbers, units right and wrong.
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1e-300, 1e300, 4.6, 9.2, 2000, 35]),
).map(lambda v: repr(v) if not isinstance(v, float) or math.isfinite(v) else {"nan": "nan", "inf": "inf",
                                                                               "-inf": "-inf"}[repr(v)])
_texts = st.one_of(
    _numbers,
    st.sampled_from(['"200 GPa"', '"40 Hz"', '"1.2 m/min"', '"3 rad"', '"abc"', "true", "[]", "[9.2, 9.2]",
                     '"modal-etd2"', '"rk4"', '"euler"', "{}", '""']),
    st.text(min_size=0, max_size=12),
)
_overrides = st.lists(st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS + ["beam.nope", "nope.x"]), _texts),
                      max_size=3)


def _run(argv: list[str], capsys, folder: Path) -> None:
    before = set(os.listdir(folder))
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse refuses before main's own handling
        code = stop.code
    captured = capsys.readouterr()
    assert code in (0, 1, 2), (argv, code, captured.err)
    assert "Traceback" not in captured.err, (argv, captured.err)
    if code == 2:
        lines = captured.err.strip().splitlines()
        assert 1 <= len(lines) <= 2, (argv, captured.err)
    left = set(os.listdir(folder)) - before
    # Only what the command was asked to write, and only when it succeeded.
    assert all(not name.startswith(".") for name in left), (argv, left)
    if code != 0:
        assert not left, (argv, left)
    for name in left:
        (folder / name).unlink()


@_per_input
@given(overrides=_overrides)
def test_show_takes_any_override(overrides, capsys, tmp_path_factory):
    folder = tmp_path_factory.mktemp("show")
    _run(["show", "nucor-testbed", *[a for o in overrides for a in ("--set", o)]], capsys, folder)


@_per_input
@given(fmin=_numbers, fmax=_numbers, points=_numbers, overrides=_overrides)
def test_freqresp_takes_any_range(fmin, fmax, points, overrides, capsys, tmp_path_factory):
    folder = tmp_path_factory.mktemp("freqresp")
    argv = ["freqresp", "nucor-testbed", "--fmin", fmin, "--fmax", fmax, "--points", points]
    _run(argv + [a for o in overrides for a in ("--set", o)], capsys, folder)


@_per_input
@given(duration=_numbers, amplitude=_numbers, frequency=_numbers, rate=_numbers, gain=_numbers,
       filters=st.lists(_numbers, max_size=3), overrides=_overrides)
def test_simulate_write_spec_takes_any_value(duration, amplitude, frequency, rate, gain, filters, overrides, capsys,
                                             tmp_path_factory):
    folder = tmp_path_factory.mktemp("simulate")
    argv = ["simulate", "nucor-testbed", "--duration", duration, "--ref-amplitude", amplitude, "--ref-frequency",
            frequency, "--rate", rate, "--gain", gain, "--write-spec", str(folder / "spec.json")]
    if filters:
        argv += ["--imc-frequencies", ",".join(filters)]
    _run(argv + [a for o in overrides for a in ("--set", o)], capsys, folder)


@_per_input
@given(frequency=_numbers, probe=_numbers, overrides=_overrides)
def test_condition_takes_any_value(frequency, probe, overrides, capsys, tmp_path_factory):
    folder = tmp_path_factory.mktemp("condition")
    argv = ["condition", "nucor-testbed", "--frequency", frequency, "--probe-amplitude", probe, "--no-simulate"]
    _run(argv + [a for o in overrides for a in ("--set", o)], capsys, folder)
