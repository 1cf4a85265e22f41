"""`moldosc bench --analyses`: its old way is dense LAPACK throughout, its table says what it measured."""

import importlib

import numpy as np

from moldosc import load_preset
from moldosc.beam import FdBeam
from moldosc.benchmarks.analyses import AnalysisRow, _the_old_way, analysis_table
from moldosc.cli import main


def test_the_old_way_takes_every_eigen_analysis_dense_and_afresh(monkeypatch):
    modes = importlib.import_module("moldosc.analysis.modes")
    calls = []
    dense = np.linalg.eigvals
    monkeypatch.setattr(np.linalg, "eigvals", lambda a: calls.append(a.shape) or dense(a))
    beam = FdBeam(load_preset("nucor-testbed").beam, 160, "fd")  # auto takes the sliced analysis here
    with _the_old_way():
        first = modes.modes(beam)
        again = modes.modes(beam)
        modes.lowest_modes(FdBeam(load_preset("nucor-testbed").beam, 12, "fd"), 100.0)
    assert calls == [(1280, 1280), (1280, 1280), (96, 96)]
    assert first is not again
    calls.clear()
    modes.modes(FdBeam(load_preset("nucor-testbed").beam, 200, "fd"))  # restored: sliced, no dense call
    assert calls == []


def test_the_table_shows_both_ways_and_their_ratio():
    text = analysis_table([AnalysisRow("discretization", "fd n = 300", 1.5, 4.5, 1e-9),
                           AnalysisRow("modes", "fd n = 2000", 60.0, None, None, "dense: 6 GB")])
    lines = text.splitlines()
    assert lines[1].split()[:7] == ["discretization", "fd", "n", "=", "300", "1.500", "4.500"]
    assert "3.00" in lines[1] and "1.00e-09" in lines[1]
    assert lines[2].split()[5:7] == ["60.000", "-"] and lines[2].endswith("dense: 6 GB")


def test_the_analyses_table_refuses_the_other_tables_options(capsys):
    assert main(["bench", "--analyses", "--fmu"]) == 2
    assert "--analyses with --fmu" in capsys.readouterr().err
