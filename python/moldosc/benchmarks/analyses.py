"""`moldosc bench --analyses`: wall time of the analyses, each beside the same computation the old way.

The old way is dense LAPACK on the ``8n × 8n`` state matrix for every eigen-analysis (the lowest modes
too), each one computed afresh. Every measurement runs in a fresh process (no analysis kept from another),
so a row's two times are comparable and its memory its own; the eigen-analyses also report how far the
largest real part of the new analysis lies from dense LAPACK's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import tempfile
import time
from collections.abc import Iterator
from typing import Any

from moldosc.benchmarks.runner import in_fresh_process
from moldosc.config import load_preset
from moldosc.progress import ProgressReport, silent

__all__ = ["AnalysisRow", "analysis_table", "run_analyses"]

#: The sources' discretization table (SPEC §2.2).
TABLE_CELLS = (20, 35, 48, 56, 100, 300, 600)
#: Up to 300: below about 150 the default analysis is the dense one, and the row would compare it with itself.
QUICK_CELLS = (20, 35, 100, 300)


@dataclasses.dataclass(frozen=True)
class AnalysisRow:
    """One analysis: its wall time now and the old way's [s], their ratio, and (eigen-analyses) the
    relative difference of the largest real part from dense LAPACK's."""

    analysis: str
    detail: str
    wall_s: float
    dense_wall_s: float | None
    max_real_eig_rel_diff: float | None = None
    note: str = ""

    @property
    def speedup(self) -> float | None:
        return None if self.dense_wall_s is None else self.dense_wall_s / self.wall_s

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "speedup": self.speedup}


#: The module (the package's ``moldosc.analysis.modes`` is the function): the old way patches it.
_MODES: Any = importlib.import_module("moldosc.analysis.modes")


@contextlib.contextmanager
def _the_old_way() -> Iterator[None]:
    """Every eigen-analysis dense and computed afresh, as before the structured analysis (in a child)."""
    modes = _MODES

    def dense_lowest(config, n, scheme, below_hz, at_least):
        found = modes.modes(modes.FdBeam(config, n, scheme), "dense").modes
        return tuple(m for i, m in enumerate(found) if m.frequency_hz < below_hz or i < at_least)

    saved = modes._method, modes._lowest_modes, modes.KEPT_ANALYSES
    modes._method = lambda size, method: "dense"
    modes._lowest_modes = dense_lowest
    modes.KEPT_ANALYSES = 0
    try:
        yield
    finally:
        modes._method, modes._lowest_modes, modes.KEPT_ANALYSES = saved


def _job(task: dict) -> dict:
    """Child process: one analysis, new or old, timed; the largest real part where it has one."""
    from moldosc.analysis import freqresp
    from moldosc.beam import FdBeam

    modes = _MODES
    plant = load_preset(task["preset"])
    with _the_old_way() if task["old"] else contextlib.nullcontext():
        start = time.perf_counter()
        max_re = None
        if task["job"] == "reproduce":
            from moldosc.reports import case_report

            with tempfile.TemporaryDirectory() as out:
                case_report(plant, out)
        elif task["job"] == "discretization":
            beam = FdBeam(plant.beam, task["n"], "fd")
            max_re = modes.modes(beam).max_real_eig
            freqresp.resonance(beam)
        elif task["job"] == "modes":
            beam = FdBeam(plant.beam, task["n"], "fd")
            if task.get("lowest"):
                modes.lowest_modes(beam, 0.0, at_least=task["lowest"])
            else:
                max_re = modes.modes(beam).max_real_eig
        elif task["job"] == "condition":
            from moldosc.checks import loop_condition

            loop_condition(plant, task["frequency"], "p", simulate=True)
        wall = time.perf_counter() - start
    return {"wall": wall, "max_re": max_re}


def run_analyses(quick: bool = False, progress: ProgressReport = silent) -> list[AnalysisRow]:
    """Measure every analysis both ways (``quick``: the testbed only, the table at n = 20, 35, 100, 300)."""
    cases = ("nucor-testbed",) if quick else ("nucor-testbed", "nucor-caster", "severstal")
    cells = QUICK_CELLS if quick else TABLE_CELLS
    plan: list[tuple[str, str, dict, bool]] = []  # (analysis, detail, task, with the old way)
    plan += [("reproduce", case, {"job": "reproduce", "preset": case}, True) for case in cases]
    plan += [("discretization", f"fd n = {n}", {"job": "discretization", "preset": "nucor-testbed", "n": n}, True)
             for n in cells]
    top = cells[-1]
    plan.append(("modes --lowest 10", f"fd n = {top}",
                 {"job": "modes", "preset": "nucor-testbed", "n": top, "lowest": 10}, True))
    if not quick:
        plan.append(("modes", "fd n = 2000", {"job": "modes", "preset": "nucor-testbed", "n": 2000}, False))
    plan.append(("condition", "9.2 Hz, P loop, probed", {"job": "condition", "preset": "nucor-testbed",
                                                        "frequency": 9.2}, True))
    rows = []
    for i, (analysis, detail, task, with_old) in enumerate(plan):
        progress(i / len(plan), f"{analysis} {detail}")
        new = in_fresh_process(_job, {**task, "old": False})
        old = in_fresh_process(_job, {**task, "old": True}) if with_old else None
        diff = None
        if old is not None and new["max_re"] is not None:
            diff = abs(new["max_re"] - old["max_re"]) / abs(old["max_re"])
        note = "" if with_old else "dense: 16000² state matrix, 6 GB and hours"
        rows.append(AnalysisRow(analysis, detail, new["wall"], None if old is None else old["wall"], diff, note))
    progress(1.0, "done")
    return rows


def analysis_table(rows: list[AnalysisRow]) -> str:
    """The rows as a text table."""
    lines = [f"{'analysis':20s} {'detail':22s} {'wall [s]':>9s} {'dense [s]':>10s} {'× faster':>9s} "
             f"{'|Δ max Re λ|/|·|':>17s}  note"]
    for r in rows:
        dense = f"{r.dense_wall_s:10.3f}" if r.dense_wall_s is not None else f"{'-':>10s}"
        speedup = f"{r.speedup:9.2f}" if r.speedup is not None else f"{'-':>9s}"
        diff = f"{r.max_real_eig_rel_diff:17.2e}" if r.max_real_eig_rel_diff is not None else f"{'-':>17s}"
        lines.append(f"{r.analysis:20s} {r.detail:22s} {r.wall_s:9.3f} {dense} {speedup} {diff}  {r.note}")
    lines.append("dense: every eigen-analysis by LAPACK on the 8n × 8n state matrix, none kept between calls "
                 "(the way before); each time is one fresh process's")
    return "\n".join(lines)
