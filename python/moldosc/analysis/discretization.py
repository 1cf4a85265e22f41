"""Stability, resonance and cost of the discretized beam against ``n`` (SPEC §2.2).

The sources' tables: for each number of cells per half beam, the largest real
part of the eigenvalues (stable or not), the damped natural frequency of the
mold mode and the resonance (peak of ``|H|``), each divided by the analytical
value, and the time to build and analyse the model.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import TextIO

from moldosc.analysis.freqresp import resonance
from moldosc.analysis.modes import analytic_pole, check_modes_fit, modes
from moldosc.beam import AnalyticBeam, FdBeam
from moldosc.config import PlantConfig
from moldosc.errors import ConfigError
from moldosc.io import write_csv
from moldosc.progress import ProgressReport, silent, within

__all__ = ["CSV_COLUMNS", "DiscretizationRow", "DiscretizationStudy", "discretization_study"]

#: The fields of a :class:`DiscretizationRow`, which are its CSV columns and its JSON keys alike (units in
#: the names; the ratios ``normalized_*`` are to the analytical value, the gain is ``|x_m/x_p|``, time is
#: wall time).
CSV_COLUMNS = ("n", "max_real_eig_per_s", "stable", "verdict", "resolution_per_s", "damped_natural_hz",
               "normalized_damped_natural", "resonance_hz", "resonance_gain", "normalized_resonance", "time_s")


@dataclasses.dataclass(frozen=True)
class DiscretizationRow:
    """One discretization ``n`` of the study (frequencies in Hz, ``time_s`` wall time); the field names
    are the CSV's columns and the JSON's keys."""

    n: int
    max_real_eig_per_s: float
    #: Shown stable; ``verdict`` is ``stable``, ``unstable`` or ``unresolved`` (within ``resolution_per_s``
    #: [1/s] of zero, :class:`~moldosc.analysis.modes.ModalAnalysis`).
    stable: bool
    verdict: str
    resolution_per_s: float
    damped_natural_hz: float
    normalized_damped_natural: float
    resonance_hz: float
    resonance_gain: float
    normalized_resonance: float
    time_s: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class DiscretizationStudy:
    """Rows per ``n`` for one scheme, with the analytical reference values."""

    plant: str
    model: str
    rows: list[DiscretizationRow]
    analytic_resonance_hz: float
    analytic_resonance_gain: float
    analytic_damped_natural_hz: float

    @property
    def unstable_n(self) -> list[int]:
        return [r.n for r in self.rows if r.verdict == "unstable"]

    @property
    def unresolved_n(self) -> list[int]:
        return [r.n for r in self.rows if r.verdict == "unresolved"]

    def to_dict(self) -> dict:
        return {
            "plant": self.plant,
            "model": self.model,
            "rows": [r.to_dict() for r in self.rows],
            "analytic_resonance_hz": self.analytic_resonance_hz,
            "analytic_resonance_gain": self.analytic_resonance_gain,
            "analytic_damped_natural_hz": self.analytic_damped_natural_hz,
            "unstable_n": self.unstable_n,
            "unresolved_n": self.unresolved_n,
        }

    def to_csv_rows(self) -> list[list]:
        """The header (:data:`CSV_COLUMNS`), then one row per ``n``; the analytical reference values are
        in :meth:`to_dict`."""
        return [list(CSV_COLUMNS), *([getattr(r, field) for field in CSV_COLUMNS] for r in self.rows)]

    def to_csv(self, target: str | os.PathLike | TextIO) -> None:
        """Write :meth:`to_csv_rows` to a path (atomically) or an open text stream."""
        write_csv(target, self.to_csv_rows())


def discretization_study(plant: PlantConfig, ns: list[int], model: str = "fd", method: str = "auto",
                         progress: ProgressReport = silent) -> DiscretizationStudy:
    """Run the study of SPEC §2.2 for the cell counts ``ns``.

    The damped natural frequency is that of the eigenvalue nearest the
    resonance; the analytical one is the pole of the continuous ``H(s)``
    found from the first discretization's eigenvalue. ``method`` is the
    eigen-analysis's (:func:`~moldosc.analysis.modes.modes`); ``progress``
    hears of each ``n`` as it starts, weighted by its expected cost.
    """
    if not ns:
        raise ConfigError("cells: give at least one number of cells, e.g. 20, 35, 100", key="cells")
    if model == "analytic":
        raise ConfigError("model = 'analytic': the discretization study needs a finite-difference model")
    check_modes_fit(FdBeam(plant.beam, max(ns), model), ns, method)
    analytic = AnalyticBeam(plant.beam)
    ref = resonance(analytic)
    rows = []
    pole: complex | None = None
    # The eigen-analysis dominates; its cost grows with the state (dense: cubed, sliced: squared).
    weights = [max(n, 10) ** 2 for n in ns]
    for i, n in enumerate(ns):
        done, share = sum(weights[:i]) / sum(weights), weights[i] / sum(weights)
        progress(done, f"{model} n = {n}")
        start = time.perf_counter()
        beam = FdBeam(plant.beam, n, model)
        analysis = modes(beam, method, within(progress, done, done + share, f"{model} n = {n}: "))
        peak = resonance(beam)
        mode = analysis.nearest(peak.frequency_hz)
        seconds = time.perf_counter() - start
        if pole is None or (analysis.stable and n == max(ns)):
            pole = mode.eigenvalue
        rows.append(
            DiscretizationRow(
                n=n,
                max_real_eig_per_s=analysis.max_real_eig,
                stable=analysis.stable,
                verdict=analysis.verdict,
                resolution_per_s=analysis.resolution,
                damped_natural_hz=mode.damped_frequency_hz,
                normalized_damped_natural=float("nan"),
                resonance_hz=peak.frequency_hz,
                resonance_gain=peak.gain,
                normalized_resonance=peak.frequency_hz / ref.frequency_hz,
                time_s=seconds,
            )
        )
    progress(1.0, f"{model} done")
    assert pole is not None  # ns is not empty
    exact_pole = analytic_pole(analytic, pole)
    damped = exact_pole.imag / (2 * math.pi)
    rows = [dataclasses.replace(r, normalized_damped_natural=r.damped_natural_hz / damped) for r in rows]
    return DiscretizationStudy(plant.name, model, rows, ref.frequency_hz, ref.gain, damped)



