"""Modes of a discretized beam (piston end held) and poles of the analytic one."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import TextIO

import numpy as np

from moldosc.analysis.freqresp import refine_peak
from moldosc.beam import AnalyticBeam, FdBeam
from moldosc.errors import MoldoscError
from moldosc.io import write_csv
from moldosc.limits import announce_long_work, check_memory, interruptible

__all__ = ["AnalyticMode", "ModalAnalysis", "Mode", "analytic_modes", "analytic_pole", "check_modes_fit", "modes"]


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


def check_modes_fit(beam: FdBeam, cells: Sequence[int] = ()) -> None:
    """Refuse, before any work, a dense eigen-analysis of ``beam`` larger than the memory there is; with
    ``cells`` (those of the same model's analyses to follow, ``beam``'s the largest), announce the time of
    them all (the state grows in proportion to the cells)."""
    size = beam.state_space().A.shape[0]
    _check_dense(size, beam.label)
    if cells:
        more = [round(size * n / beam.n) for n in cells]
        announce_long_work(EIG_SECONDS_PER_CUBE * sum(m**3 for m in more),
                           f"{len(more)} dense eigen-analyses (the largest {size} × {size})",
                           "fewer or smaller n take less")


#: Seconds per (state size)³ of NumPy's dense ``eigvals`` of a beam's state matrix, measured on the 2-core
#: development machine (fd n = 300, 2400 × 2400: 4.3 s; n = 200: 1.5 s), for the announcement of long work.
EIG_SECONDS_PER_CUBE = 3.1e-10


def _check_dense(size: int, label: str) -> None:
    what = f"the dense eigen-analysis of {label} ({size} × {size} state matrix)"
    # The matrix, LAPACK's Hessenberg copy and its workspace.
    check_memory(3 * 8.0 * size**2, what, "use fewer cells (--n)", key="cells")
    announce_long_work(EIG_SECONDS_PER_CUBE * size**3, what, "fewer cells (--n) take (n₁/n₂)³ less")


def modes(beam: FdBeam) -> ModalAnalysis:
    """All eigenvalues of the discretized beam with the piston end held.

    Dense LAPACK eigenvalues of the ``8n × 8n`` state matrix: O(n³), a few
    seconds at n = 100 and minutes at n = 600 on two cores.
    """
    sparse = beam.state_space().A
    _check_dense(sparse.shape[0], beam.label)
    resolution = float(np.finfo(float).eps * abs(sparse).sum(axis=0).max())
    a = sparse.toarray()
    # NumPy's LAPACK releases the GIL (SciPy's does not), so a stop signal
    # reaches the main thread while the O(n³) work runs.
    lam = interruptible(lambda: np.linalg.eigvals(a))
    # An imaginary part the solver cannot resolve does not make a mode oscillate.
    floor = np.maximum(1e-9 * np.maximum(np.abs(lam), 1.0), resolution)
    oscillatory = lam[lam.imag > floor]
    real = np.sort(lam[np.abs(lam.imag) <= floor].real)
    found = sorted((Mode.from_eigenvalue(z) for z in oscillatory), key=lambda m: m.frequency_hz)
    return ModalAnalysis(beam.label, found, real, float(lam.real.max()), resolution)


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
    seeds = modes(FdBeam(beam.config, seed_cells, "fd")).modes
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
