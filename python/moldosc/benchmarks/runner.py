"""`moldosc bench`: speed and accuracy of the integrators on the reproduce case.

Every configuration runs in a fresh process (so its peak memory is its own)
on the nucor-testbed case with the filter, the mold mass matched per ``n``.
Errors are the largest ``|Δx_m|`` and ``|Δx_p|`` over the run against a
tight reference: ``rk4`` on the full model at n = 35 (itself checked against
SciPy's Radau to ~1e-11 m by the tests) and, where ``rk4`` would take hours
(its step shrinks with the cell size), ``modal-etd2`` with a 50 kHz cut-off
and a 16× finer step; the table also reports how close that reference is to
``rk4`` at n = 35.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import resource
import statistics
import time

import numpy as np

from moldosc.config import PlantConfig, load_preset
from moldosc.engine import simulation_of
from moldosc.errors import ConfigError
from moldosc.prepare import match_resonance
from moldosc.progress import ProgressReport, silent

__all__ = ["BenchRow", "BenchResult", "run_bench"]

DEFAULT = "modal-etd2"
#: Degree of the spectral beam row (its resonance is within 1e-12 of the analytic one).
SPECTRAL_DEGREE = 12
FINE_CUTOFF_HZ = 50_000.0
FINE_DIVISIONS = 16


@dataclasses.dataclass(frozen=True)
class BenchRow:
    solver: str
    n: int
    simulated_s: float
    wall_s: float
    realtime_factor: float
    max_err_xm_m: float | None
    max_err_xp_m: float | None
    peak_mem_mb: float
    setup_s: float
    note: str = ""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class BenchResult:
    rows: list[BenchRow]
    worst_step_us: float
    p999_step_us: float
    step_count: int
    reference_check: dict
    #: ``"PEER at rtol R: why"`` for each peer run that failed (the table shows the tolerance that did not).
    peer_failures: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows], "worst_step_us": self.worst_step_us,
                "p999_step_us": self.p999_step_us, "step_count": self.step_count,
                "reference_check": self.reference_check, "peer_failures": list(self.peer_failures)}


def case(n: int, model: str = "fd") -> PlantConfig:
    """The reproduce case (filter on) at ``n`` cells of ``model``, mold mass matched."""
    plant = load_preset("nucor-testbed").with_section("discretization", n=n, model=model)
    plant = plant.with_section("operation", controller="imc")
    return match_resonance(plant)[0]


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _own(task: dict) -> dict:
    """Child process: one moldosc integrator configuration."""
    plant = case(task["n"], task.get("model", "fd")).with_section("operation", integrator=task["integrator"],
                                         modal_cutoff=task.get("cutoff", 2000.0))
    steps = task["steps"]
    walls, setups, data = [], [], None
    for _ in range(task["repeat"]):
        start = time.perf_counter()
        sim = simulation_of(plant, max_step=task.get("max_step"))
        setups.append(time.perf_counter() - start)
        start = time.perf_counter()
        data = sim.run(steps)
        walls.append(time.perf_counter() - start)
    channels = sim.channels()
    assert data is not None  # repeat >= 1
    return {"wall": statistics.median(walls), "setup": statistics.median(setups), "mem": _peak_mb(),
            "piston": data[channels.index("piston")], "mold": data[channels.index("mold")]}


def _peer(task: dict) -> dict:
    """Child process: one peer at one tolerance."""
    from moldosc.benchmarks.peers import run_peer

    plant = case(task["n"])
    x0 = simulation_of(plant.with_section("operation", integrator="rk4")).state.copy()
    start = time.perf_counter()
    out = run_peer(task["peer"], plant, x0, task["steps"], task["rtol"])
    return {"wall": time.perf_counter() - start, "setup": 0.0, "mem": _peak_mb(), **out}


def in_fresh_process(func, task: dict) -> dict:
    """``func(task)`` in a freshly spawned process: its peak memory its own, nothing kept from another run."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(func, (task,))


def _errors(run: dict, reference: dict) -> tuple[float, float]:
    k = min(run["mold"].size, reference["mold"].size)
    return (float(np.abs(run["mold"][:k] - reference["mold"][:k]).max()),
            float(np.abs(run["piston"][:k] - reference["piston"][:k]).max()))


def run_bench(quick: bool = False, repeat: int = 3, progress: ProgressReport = silent) -> BenchResult:
    """Measure every configuration (see the module docs); ``progress`` hears of each as it starts."""
    if repeat < 1:
        raise ConfigError(f"repeat = {repeat}: a median needs at least one run per configuration", key="repeat")
    rate = 2000.0
    seconds = 2.0 if quick else 10.0
    steps = round(seconds * rate)
    peer_seconds = 0.05 if quick else 0.25
    peer_steps = round(peer_seconds * rate)
    cells = (35, 100) if quick else (35, 100, 300, 600)
    rows: list[BenchRow] = []
    from moldosc.benchmarks.peers import PEERS

    tolerances = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
    # Runs in the order below; a peer that meets the target early skips its tighter tolerances.
    total = 1 + 2 * len(cells) + 1 + len(PEERS) * len(tolerances) + 1
    started = 0

    def starting(what: str) -> None:
        nonlocal started
        progress(started / total, what)
        started += 1

    starting(f"reference: rk4 at n = 35, {seconds:g} s")
    rk4 = in_fresh_process(_own, {"n": 35, "integrator": "rk4", "steps": steps, "repeat": 1})
    references = {35: rk4}
    fine_check = None
    for n in cells:
        starting(f"reference: modal-etd2 (cut-off {FINE_CUTOFF_HZ:g} Hz, h = T/{FINE_DIVISIONS}) at n = {n}")
        fine = in_fresh_process(_own, {"n": n, "integrator": DEFAULT, "steps": steps, "repeat": 1,
                                "cutoff": FINE_CUTOFF_HZ, "max_step": 1.0 / rate / FINE_DIVISIONS})
        if n == 35:
            xm, xp = _errors(fine, rk4)
            fine_check = {"n": 35, "max_diff_xm_m": xm, "max_diff_xp_m": xp}
        else:
            references[n] = fine
    rows.append(BenchRow("rk4", 35, seconds, rk4["wall"], seconds / rk4["wall"], 0.0, 0.0, rk4["mem"],
                         rk4["setup"], "the reference itself"))
    for n in cells:
        starting(f"{DEFAULT} at n = {n}")
        run = in_fresh_process(_own, {"n": n, "integrator": DEFAULT, "steps": steps, "repeat": repeat})
        xm, xp = _errors(run, references[n])
        rows.append(BenchRow(DEFAULT, n, seconds, run["wall"], seconds / run["wall"], xm, xp, run["mem"],
                             run["setup"], "cut-off 2 kHz with static correction, one step per period"))
        if n == 35:
            head = {k: run[k][:peer_steps] for k in ("mold", "piston")}
            # The peers must reach moldosc's own error over their (shorter) horizon.
            target = max(_errors(head, rk4))
    starting(f"{DEFAULT} on the spectral beam (degree {SPECTRAL_DEGREE})")
    spectral = {"n": SPECTRAL_DEGREE, "model": "spectral", "integrator": DEFAULT, "steps": steps}
    fine = in_fresh_process(_own, {**spectral, "repeat": 1, "cutoff": FINE_CUTOFF_HZ,
                                   "max_step": 1.0 / rate / FINE_DIVISIONS})
    run = in_fresh_process(_own, {**spectral, "repeat": repeat})
    xm, xp = _errors(run, fine)
    rows.append(BenchRow(DEFAULT, SPECTRAL_DEGREE, seconds, run["wall"], seconds / run["wall"], xm, xp, run["mem"],
                         run["setup"], "spectral beam (n = degree), same integrator settings"))
    failures: list[str] = []
    for peer in PEERS:
        chosen = None
        for rtol in tolerances:
            starting(f"{peer} at n = 35, rtol {rtol:g}, {peer_seconds:g} s")
            try:
                run = in_fresh_process(_peer, {"n": 35, "peer": peer, "steps": peer_steps, "rtol": rtol})
            except Exception as exc:  # a peer that fails at a tolerance is reported, not fatal
                failures.append(f"{peer} at rtol {rtol:g}: {exc}")
                continue
            xm, xp = _errors(run, rk4)
            chosen = (rtol, run, xm, xp)
            if max(xm, xp) <= max(target, 1e-9):
                break
        if chosen is None:
            continue
        rtol, run, xm, xp = chosen
        rows.append(BenchRow(peer, 35, peer_seconds, run["wall"], peer_seconds / run["wall"], xm, xp, run["mem"],
                             0.0, f"rtol {rtol:g}, restarted every control period (ZOH)"))
    starting(f"worst control step: {DEFAULT} at n = 35 over {seconds:g} s")
    sim = simulation_of(case(35).with_section("operation", integrator=DEFAULT))
    times = sim.step_times(steps) / 1e3
    return BenchResult(rows, float(times.max()), float(np.percentile(times, 99.9)), int(times.size),
                       fine_check or {}, tuple(failures))
