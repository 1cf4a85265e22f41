"""Modes of a discretized beam (piston end held) and poles of the analytic one."""

from __future__ import annotations

import collections
import dataclasses
import functools
import os
from collections.abc import Sequence
from typing import TextIO

import numpy as np

from moldosc.analysis.eigen import (
    REAL_FLOOR,
    EigenSearchIncomplete,
    SecondOrderPencil,
    sliced_eigenvalues,
    slices,
)
from moldosc.analysis.freqresp import refine_peak
from moldosc.beam import AnalyticBeam, FdBeam
from moldosc.config import BeamConfig
from moldosc.errors import ConfigError, MoldoscError
from moldosc.io import write_csv
from moldosc.limits import announce_long_work, check_memory, interruptible, work_log
from moldosc.progress import ProgressReport, silent

__all__ = ["AnalyticMode", "ModalAnalysis", "Mode", "analytic_modes", "analytic_pole", "check_modes_fit",
           "lowest_modes", "modes"]


@dataclasses.dataclass(frozen=True)
class Mode:
    """One complex-conjugate eigenvalue pair ``λ = −ζω_n ± jω_d``.

    Attributes
    ----------
    frequency_hz : float
        Undamped natural frequency ``|λ|/2π`` [Hz].
    damped_frequency_hz : float
        ``Im λ / 2π`` [Hz].
    damping_ratio : float
        ``−Re λ / |λ|`` [-].
    eigenvalue : complex
        ``λ`` with positive imaginary part [rad/s].
    """

    frequency_hz: float
    damped_frequency_hz: float
    damping_ratio: float
    eigenvalue: complex

    @classmethod
    def from_eigenvalue(cls, lam: complex) -> Mode:
        lam = complex(lam.real, abs(lam.imag))
        wn = abs(lam)
        return cls(wn / (2 * np.pi), lam.imag / (2 * np.pi), -lam.real / wn, lam)

    def to_dict(self) -> dict:
        return {
            "frequency_hz": self.frequency_hz,
            "damped_frequency_hz": self.damped_frequency_hz,
            "damping_ratio": self.damping_ratio,
        }


@dataclasses.dataclass(frozen=True)
class ModalAnalysis:
    """Eigen-analysis of a discretized beam.

    Attributes
    ----------
    model : str
        Label of the model.
    modes : list of Mode
        Oscillatory modes, ascending in frequency.
    real_eigenvalues : ndarray
        Non-oscillatory eigenvalues [1/s] (none for the shipped plants).
    max_real_eig : float
        Largest real part of all eigenvalues [1/s].
    resolution : float
        What the dense eigen-solver can tell apart from zero [1/s]: its
        backward error, machine ε times the state matrix's norm ‖A‖₁. A very
        stiff model (a rotational damping of 1e12 kg·m/s spreads the spectrum
        to 7e12 1/s) computes its slowest eigenvalues only to within it.
    """

    model: str
    modes: list[Mode]
    real_eigenvalues: np.ndarray
    max_real_eig: float
    resolution: float = 0.0

    @property
    def verdict(self) -> str:
        """``stable`` or ``unstable`` when the largest real part lies beyond :attr:`resolution` on
        that side of zero, else ``unresolved``."""
        if self.max_real_eig < -self.resolution:
            return "stable"
        return "unstable" if self.max_real_eig > self.resolution else "unresolved"

    @property
    def stable(self) -> bool:
        """Shown stable: every eigenvalue's real part is negative by more than the resolution."""
        return self.verdict == "stable"

    def nearest(self, frequency_hz: float) -> Mode:
        """The mode whose damped frequency is closest to ``frequency_hz``."""
        return min(self.modes, key=lambda m: abs(m.damped_frequency_hz - frequency_hz))

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "max_real_eig": self.max_real_eig,
            "resolution": self.resolution,
            "verdict": self.verdict,
            "stable": self.stable,
            "modes": [m.to_dict() for m in self.modes],
            "real_eigenvalues": self.real_eigenvalues.tolist(),
        }

    def to_csv_rows(self) -> list[list]:
        """The header ``frequency_hz,damped_frequency_hz,damping_ratio``, then one row per oscillatory
        mode, ascending (the real eigenvalues and ``max_real_eig`` are in :meth:`to_dict`)."""
        return [["frequency_hz", "damped_frequency_hz", "damping_ratio"],
                *([float(m.frequency_hz), float(m.damped_frequency_hz), float(m.damping_ratio)] for m in self.modes)]

    def to_csv(self, target: str | os.PathLike | TextIO) -> None:
        """Write :meth:`to_csv_rows` to a path (atomically) or an open text stream."""
        write_csv(target, self.to_csv_rows())


def check_modes_fit(beam: FdBeam, cells: Sequence[int] = (), method: str = "auto") -> None:
    """Refuse, before any work, an eigen-analysis of ``beam`` larger than the memory there is; with
    ``cells`` (those of the same model's analyses to follow, ``beam``'s the largest), announce the time of
    them all (the state grows in proportion to the cells)."""
    size = _state_size(beam)
    chosen = _method(size, method)
    if chosen == "dense":
        check_memory(DENSE_BYTES_PER_SIZE2 * size**2, f"the dense eigen-analysis of {beam.label} ({size} × {size} "
                     "state matrix)", "use fewer cells (--n) or leave --dense out", key="cells")
    if cells:
        more = [round(size * n / beam.n) for n in cells]
        announce_long_work(sum(_seconds(m, _method(m, method)) for m in more),
                           f"{len(more)} {chosen} eigen-analyses (the largest {size} × {size})",
                           "fewer or smaller n take less")


#: Seconds per (state size)³ of NumPy's dense ``eigvals`` of a beam's state matrix, measured on the 2-core
#: development machine (fd n = 300, 2400 × 2400: 4.3 s; n = 200: 1.5 s).
EIG_SECONDS_PER_CUBE = 3.1e-10
#: Seconds of the sliced analysis (:func:`~moldosc.analysis.eigen.sliced_eigenvalues`): per (state size)²
#: and per state value, fitted to fd n = 100, 300, 600 (state 800, 2400, 4800: 0.33, 1.6, 5.3 s) on the
#: same machine.
SLICED_SECONDS_PER_SIZE2 = 2.2e-7
SLICED_SECONDS_PER_SIZE = 2.5e-4
#: Bytes per (state size)² of the dense analysis: the matrix, LAPACK's Hessenberg copy and its workspace.
DENSE_BYTES_PER_SIZE2 = 3 * 8.0

#: ``method`` of :func:`modes`: the faster of the two by the measured costs, or one of them.
METHODS = ("auto", "dense", "sliced")


def _state_size(beam: FdBeam) -> int:
    """Values of the state ``[q, q̇]``: twice the unknowns (no state matrix built to learn it)."""
    return 2 * len(beam.dof_positions)


def _seconds(size: int, method: str) -> float:
    if method == "dense":
        return EIG_SECONDS_PER_CUBE * size**3
    return SLICED_SECONDS_PER_SIZE2 * size**2 + SLICED_SECONDS_PER_SIZE * size


def _method(size: int, method: str) -> str:
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: must be one of {', '.join(METHODS)}", key="method")
    if method != "auto":
        return method
    return "dense" if _seconds(size, "dense") <= _seconds(size, "sliced") else "sliced"


def modes(beam: FdBeam, method: str = "auto", progress: ProgressReport = silent) -> ModalAnalysis:
    """All eigenvalues of the discretized beam with the piston end held.

    ``method = "dense"``: LAPACK on the ``8n × 8n`` state matrix, O(n³) (4 s at n = 300 on two cores);
    ``"sliced"``: the second-order form in slices along the imaginary axis
    (:func:`~moldosc.analysis.eigen.sliced_eigenvalues`), O(n²) (1.6 s at n = 300, 5 s at n = 600), its
    largest real part within 1e-8 relative of dense LAPACK (``tests/test_eigen.py``); ``"auto"``: the
    faster of the two for the size (dense up to about n = 150). Repeated analyses of one model are
    computed once (the result is immutable). ``progress`` hears how much of the spectrum is found.
    """
    chosen = _method(_state_size(beam), method)
    try:
        return _kept_analysis(beam, chosen, progress)
    except EigenSearchIncomplete as why:
        if method != "auto":
            raise
        work_log.info("%s: %s; the dense analysis takes over", beam.label, why.args[0].split(";")[0])
        return _kept_analysis(beam, "dense", progress)


#: Analyses already made in this process, by model and method, the oldest forgotten first.
_ANALYSES: collections.OrderedDict[tuple, ModalAnalysis] = collections.OrderedDict()
KEPT_ANALYSES = 32


def _kept_analysis(beam: FdBeam, method: str, progress: ProgressReport) -> ModalAnalysis:
    key = (beam.config, beam.n, beam.name, method)
    found = _ANALYSES.get(key)
    if found is None:
        found = _ANALYSES[key] = _analysis(beam, method, progress)
    _ANALYSES.move_to_end(key)
    while len(_ANALYSES) > KEPT_ANALYSES:
        _ANALYSES.popitem(last=False)
    return found


def _analysis(beam: FdBeam, method: str, progress: ProgressReport) -> ModalAnalysis:
    sparse = beam.state_space().A
    size = sparse.shape[0]
    what = f"the {method} eigen-analysis of {beam.label} ({size} × {size} state matrix)"
    announce_long_work(_seconds(size, method), what, "fewer cells (--n) take less")
    resolution = float(np.finfo(float).eps * abs(sparse).sum(axis=0).max())
    if method == "dense":
        check_memory(DENSE_BYTES_PER_SIZE2 * size**2, what, "use fewer cells (--n) or leave --dense out", key="cells")
        a = sparse.toarray()
        # NumPy's LAPACK releases the GIL (SciPy's does not), so a stop signal
        # reaches the main thread while the O(n³) work runs.
        lam = interruptible(lambda: np.linalg.eigvals(a))
    else:
        lam = sliced_eigenvalues(SecondOrderPencil.of(beam), progress=progress)
    # An imaginary part the solver cannot resolve does not make a mode oscillate: the dense solver's backward
    # error is ε‖A‖₁ for every eigenvalue, the slices find each one near its own shift, to its own size.
    floor = REAL_FLOOR * np.maximum(np.abs(lam), 1.0)
    if method == "dense":
        floor = np.maximum(floor, resolution)
    oscillatory = lam[lam.imag > floor]
    real = np.sort(lam[np.abs(lam.imag) <= floor].real)
    found = sorted((Mode.from_eigenvalue(z) for z in oscillatory), key=lambda m: m.frequency_hz)
    return ModalAnalysis(beam.label, found, real, float(lam.real.max()), resolution)


def lowest_modes(beam: FdBeam, below_hz: float, at_least: int = 0) -> list[Mode]:
    """Every oscillatory mode whose natural frequency is below ``below_hz`` and at least the lowest
    ``at_least`` (fewer only if the beam has fewer), ascending, from the first slices of the sliced
    analysis (:func:`~moldosc.analysis.eigen.slices`; no full spectrum). A mode farther from the imaginary
    axis than a quarter of its slice's radius (a damping ratio of a few per cent at the top of a fine
    model's spectrum) is not among them; :func:`modes` counts every eigenvalue."""
    try:
        return list(_lowest_modes(beam.config, beam.n, beam.name, float(below_hz), at_least))
    except EigenSearchIncomplete:
        # Slices that do not converge (a spectrum far from the imaginary axis): every eigenvalue instead,
        # dense where that fits.
        found = modes(beam).modes
        return [m for i, m in enumerate(found) if m.frequency_hz < below_hz or i < at_least]


@functools.lru_cache(maxsize=64)
def _lowest_modes(config: BeamConfig, n: int, scheme: str, below_hz: float, at_least: int) -> tuple[Mode, ...]:
    found: list[Mode] = []
    reach_hz = 0.0
    for piece in slices(SecondOrderPencil.of(FdBeam(config, n, scheme))):
        found += [Mode.from_eigenvalue(z) for z in piece.upper]
        # Every mode with a natural frequency below the slice's top is found: its damped one is lower still.
        reach_hz = piece.hi / (2 * np.pi)
        if reach_hz > below_hz and sum(m.frequency_hz < reach_hz for m in found) >= at_least:
            break
    inside = sorted((m for m in found if m.frequency_hz < reach_hz), key=lambda m: m.frequency_hz)
    return tuple(m for i, m in enumerate(inside) if m.frequency_hz < below_hz or i < at_least)


def analytic_pole(beam: AnalyticBeam, guess: complex, tol: float = 1e-12, max_iter: int = 60) -> complex:
    """A pole of the analytic ``H(s)`` near ``guess`` [rad/s], by secant on ``1/H``.

    ``1/H`` is analytic near a simple pole of ``H``, so the secant iteration
    converges superlinearly from a guess inside the pole's basin (a mode of a
    discretized model is a good guess).
    """

    def g(s: complex) -> complex:
        h, _ = beam.response(np.array([s]))
        return 1.0 / complex(h[0])

    s0, s1 = complex(guess), complex(guess) * (1 + 1e-6) + 1e-6j
    g0, g1 = g(s0), g(s1)
    for _ in range(max_iter):
        if g1 == g0:
            break
        s2 = s1 - g1 * (s1 - s0) / (g1 - g0)
        if abs(s2 - s1) <= tol * abs(s2):
            return s2
        s0, g0, s1, g1 = s1, g1, s2, g(s2)
    raise MoldoscError(f"analytic pole search from s = {guess:.6g} did not converge")


@dataclasses.dataclass(frozen=True)
class AnalyticMode:
    """A mode of the continuous beam: its pole and the peak of ``|H|`` it causes.

    ``peak_frequency_hz``/``peak_gain`` are ``None`` where ``|H|`` has no local
    maximum near the pole (a mode the mold hardly takes part in).
    """

    mode: Mode
    peak_frequency_hz: float | None
    peak_gain: float | None

    def to_dict(self) -> dict:
        return {**self.mode.to_dict(), "peak_frequency_hz": self.peak_frequency_hz, "peak_gain": self.peak_gain}


def analytic_modes(beam: AnalyticBeam, fmax_hz: float, seed_cells: int = 100) -> list[AnalyticMode]:
    """Every mode of the continuous beam below ``fmax_hz`` with its ``|H|`` peak.

    A grid of ``|H|`` can step over peaks whose half-power width ``2ζf`` is
    below its spacing; poles cannot be missed that way. Each mode of an
    ``fd`` model with ``seed_cells`` cells seeds :func:`analytic_pole`, and
    the peak is refined in a bracket of a few half-power widths around it.
    """
    seeds = lowest_modes(FdBeam(beam.config, seed_cells, "fd"), 2 * fmax_hz)
    found: list[AnalyticMode] = []
    for seed in seeds:
        if seed.damped_frequency_hz > 1.1 * fmax_hz:
            break
        pole = analytic_pole(beam, seed.eigenvalue)
        mode = Mode.from_eigenvalue(pole)
        if mode.damped_frequency_hz > fmax_hz or any(abs(m.mode.eigenvalue - pole) < 1e-6 * abs(pole) for m in found):
            continue
        half = max(5.0 * mode.damping_ratio, 1e-4) * mode.damped_frequency_hz
        lo, hi = mode.damped_frequency_hz - half, mode.damped_frequency_hz + half
        peak = refine_peak(beam, lo, hi)
        interior = lo + 1e-3 * half < peak.frequency_hz < hi - 1e-3 * half
        found.append(AnalyticMode(mode, peak.frequency_hz if interior else None, peak.gain if interior else None))
    return found
