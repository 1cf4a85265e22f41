"""`moldosc bench --sweep`: what a sweep's samples cost, how the engine scales, how long the robustness study takes.

Rows:

* linearised poles at n = 35 (the testbed's loop with its filter, linearised on its orbit), evaluations per
  second on one core (this process, one BLAS thread), with the beam varied (each sample's modes are found
  again for its settling time) and with the servo varied;
* nonlinear 12 s runs of the testbed case with the summary's metrics, runs per second on one core;
* a 512-sample sweep (the poles) on a LocalCluster of 1 and of 2 workers: wall time and speed-up, and the
  scheduling overhead, the 1-worker sweep's wall time over the same samples computed in this process;
* the robustness study of the issue (nucor-testbed; mold mass ±20 %, mold damping ±50 %, bulk modulus
  −50 % … +20 %, underlap ×0.5 … ×3, reference frequency ±10 %; ζ = 0.05, 0.1, 0.2) on the local cluster.

Every wall time is one measurement (a median of several would take minutes more); the table says so.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from moldosc.config import load_preset
from moldosc.progress import ProgressReport, silent, within

__all__ = ["SweepBenchRow", "run_sweep_bench", "sweep_bench_table"]

ROBUSTNESS_VARY = ("beam.mold_mass=±20%", "beam.mold_damping=±50%", "servo.bulk_modulus=-50%:+20%",
                   "servo.underlap=x0.5:x3", "operation.reference_frequency=±10%")
ROBUSTNESS_ZETAS = (0.05, 0.1, 0.2)


@dataclasses.dataclass(frozen=True)
class SweepBenchRow:
    """One measurement: ``value`` in ``unit``, against ``target`` where the issue sets one."""

    measurement: str
    value: float
    unit: str
    target: str
    detail: str

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _per_second(count: int, work) -> tuple[float, float]:
    start = time.perf_counter()
    work()
    wall = time.perf_counter() - start
    return count / wall, wall


def run_sweep_bench(quick: bool = False, progress: ProgressReport = silent) -> list[SweepBenchRow]:
    """Measure (see the module); ``quick``: fewer samples, and the robustness study with one ζ and 64 samples."""
    from moldosc.sweeps import space_of, sweep
    from moldosc.sweeps.evaluate import evaluate, one_blas_thread
    from moldosc.sweeps.robustness import robustness
    from moldosc.sweeps.sweep import nominal_spec

    plant = load_preset("nucor-testbed")
    rows = []
    count = 16 if quick else 64
    progress(0.0, "linearised poles")
    space = space_of(plant, grids=[f"beam.mold_mass=±20%:{count}"])
    points = space.points()
    poles = nominal_spec(plant, space, metrics=["poles"], controller="imc")
    runs = nominal_spec(plant, space, metrics=["harmonics", "thd", "strip"], controller="imc", duration=12.0)
    servo = space_of(plant, grids=[f"servo.bulk_modulus=-50%:+20%:{count}"])
    servo_poles = nominal_spec(plant, servo, metrics=["poles"], controller="imc")
    with one_blas_thread():
        evaluate(poles, 0, points[0])  # imports and caches warm
        rate, wall = _per_second(count, lambda: [evaluate(poles, i, p) for i, p in enumerate(points)])
        rows.append(SweepBenchRow("linearised poles, n = 35, beam varied", rate, "/s per core", "≥ 200",
                                  f"{count} mold masses ±20 % (each a new beam: its modes for the settling time), "
                                  f"{wall:.2f} s"))
        rate, wall = _per_second(count, lambda: [evaluate(servo_poles, i, p)
                                                 for i, p in enumerate(servo.points())])
        rows.append(SweepBenchRow("linearised poles, n = 35, servo varied", rate, "/s per core", "≥ 200",
                                  f"{count} bulk moduli −50 … +20 %, {wall:.2f} s"))
        progress(0.1, "nonlinear runs")
        rate, wall = _per_second(count, lambda: [evaluate(runs, i, p) for i, p in enumerate(points)])
        rows.append(SweepBenchRow("nonlinear 12 s runs + metrics", rate, "/s per core", "≥ 30",
                                  f"{count} runs, {wall:.2f} s"))
    samples = 128 if quick else 512
    progress(0.2, f"{samples}-sample sweep")
    big = space_of(plant, samples_of=["beam.mold_mass=±20%", "servo.bulk_modulus=-50%:+20%"], samples=samples)
    timed: dict[str, float] = {}
    started: dict[str, float] = {}
    for label, options in (("serial", {"scheduler": "serial"}), ("1 worker", {"workers": 1}),
                           ("2 workers", {"workers": 2})):
        result = sweep(plant, big, metrics=["poles"], controller="imc", **options,
                       progress=within(progress, 0.2 + 0.1 * len(timed), 0.3 + 0.1 * len(timed), f"{label}: "))
        timed[label], started[label] = result.wall_s, result.engine_start_s
        assert len(result.table) == samples
    rows.append(SweepBenchRow(f"{samples}-sample sweep, 2 workers vs 1", timed["1 worker"] / timed["2 workers"],
                              "× faster", "≥ 1.7", f"1 worker {timed['1 worker']:.1f} s, 2 workers "
                              f"{timed['2 workers']:.1f} s (cluster start included: {started['1 worker']:.1f} s, "
                              f"{started['2 workers']:.1f} s)"))
    working = timed["1 worker"] - started["1 worker"]
    rows.append(SweepBenchRow(f"{samples}-sample sweep, scheduling overhead", working / timed["serial"] - 1,
                              "of compute", "< 10 %", f"1 worker {working:.1f} s after its start against the same "
                              f"samples in this process {timed['serial']:.1f} s"))
    progress(0.5, "robustness study")
    zetas = ROBUSTNESS_ZETAS[1:2] if quick else ROBUSTNESS_ZETAS
    start = time.perf_counter()
    study = robustness(plant, ROBUSTNESS_VARY, zetas=zetas, samples=64 if quick else 256,
                       progress=within(progress, 0.5, 1.0, "robustness: "))
    wall = time.perf_counter() - start
    confirmed = [c["confirmed"] for z in study.by_zeta for c in z.get("confirmations", [])]
    checked = (f"{sum(confirmed)} of {len(confirmed)} stability bounds confirmed by simulation" if confirmed
               else "no stability bound inside the ranges to confirm")
    rows.append(SweepBenchRow("robustness study, nucor-testbed", wall, "s", "< 300",
                              f"5 quantities, ζ = {', '.join(f'{z:g}' for z in zetas)}, {study.samples} samples, "
                              f"{checked}"))
    progress(1.0, "done")
    return rows


def sweep_bench_table(rows: list[SweepBenchRow]) -> str:
    width = max(len(r.measurement) for r in rows)
    lines = [f"{'measurement':{width}s} {'value':>10s} {'unit':12s} {'target':>8s}  detail"]
    for r in rows:
        value = f"{100 * r.value:.1f} %" if r.unit == "of compute" else f"{r.value:.3g}"
        unit = "" if r.unit == "of compute" else r.unit
        lines.append(f"{r.measurement:{width}s} {value:>10s} {unit:12s} {r.target:>8s}  {r.detail}")
    lines.append("one measurement each, on this machine as it is (shared and noisy: compare rows of one run)")
    return "\n".join(lines)

