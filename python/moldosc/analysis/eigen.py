"""Eigenvalues of a discretized beam from its second-order form, without the dense state matrix.

A beam model is ``M q̈ + C q̇ + K q = 0`` with ``M`` and ``C`` diagonal and ``K`` banded (position
order), so ``Q(σ) = σ²M + σC + K`` factorizes in O(N) and the shift-and-invert operator of the
``2N`` state matrix ``A = [[0, I], [−M⁻¹K, −M⁻¹C]]`` costs one banded solve of size ``N``:

    (A − σI)⁻¹ [a; b] = [x; a + σx],   Q(σ) x = −(M b + (C + σM) a).

Two uses:

* :func:`sliced_eigenvalues`: every eigenvalue, in slices along the imaginary axis. Each slice
  asks Arnoldi for the ``k`` eigenvalues nearest a shift ``σ = iy``; all eigenvalues closer than
  the farthest of them are then known, and the slice keeps those whose imaginary part lies in
  its own interval ``[lo, hi)``. The intervals are disjoint and chosen so that each one's part of
  a strip around the axis lies in its slice's disk; the count of what was kept must come to
  ``2N`` (a real eigenvalue once, a complex pair twice), which certifies that none was missed.
* The lowest modes (settling times, seeds, ``modes --lowest``): the first slices of the same walk
  (:func:`slices`), as far up as the modes asked for. Each eigenvalue is found near its own shift:
  Arnoldi about zero alone would see the upper ones through the condition of ``K`` (1e-7 off at
  30 kHz).

Why not fewer: the rightmost eigenvalues of ``fd`` are its transverse grid modes, about half the
spectrum, whose real parts differ in the sixth digit, so the largest real part needs all of them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.linalg import lapack

from moldosc.beam import FdBeam
from moldosc.errors import MoldoscError
from moldosc.progress import ProgressReport, silent

__all__ = ["EigenSearchIncomplete", "SecondOrderPencil", "Slice", "sliced_eigenvalues", "slices", "split_real"]

#: Eigenvalues asked of Arnoldi per slice; its basis holds twice as many. Measured on the 2-core
#: development machine (fd n = 300 / 600): 10 took 1.85 / 5.9 s, 16 1.6 / 5.3 s, 25 1.7 / 5.4 s, 40 2.2 s,
#: 60 3.8 / 10 s: fewer make more slices, each with the fixed cost of its factorization and restarts;
#: more make the orthogonalization (``∝ N k²`` a slice) dominate.
SLICE_EIGENVALUES = 16

#: Half the height of the rectangle ``|Re λ| < r/4`` inside a slice's disk of radius ``r``: a slice accounts for
#: every eigenvalue within ``r/4`` of the imaginary axis over ``±0.968 r`` around its shift (the beams' real
#: parts are below 1 % of ``r``; one farther out is left uncounted and the count says so).
STRIP_HALF_HEIGHT = math.sqrt(1 - 0.25**2)

#: An imaginary part below this fraction of ``|λ|`` does not make a mode oscillate (the dense
#: analysis uses the same floor).
REAL_FLOOR = 1e-9


class EigenSearchIncomplete(MoldoscError):
    """The sliced search did not account for every eigenvalue (some lie far from the imaginary axis)."""


@dataclasses.dataclass(frozen=True)
class SecondOrderPencil:
    """``M q̈ + C q̇ + K q = 0``: diagonal mass [kg or kg·m²] and damping, banded stiffness (CSR)."""

    mass: np.ndarray
    damping: np.ndarray
    stiffness: sp.csr_matrix

    @classmethod
    def of(cls, beam: FdBeam) -> SecondOrderPencil:
        """The pencil of a discretized beam (piston end held)."""
        form = beam.second_order()
        return cls(np.asarray(form["mass"]), np.asarray(form["damping"]), sp.csr_matrix(form["stiffness"]))

    @property
    def size(self) -> int:
        """Unknowns ``N``; the state, and the number of eigenvalues, is ``2N``."""
        return len(self.mass)

    def state_norm1(self) -> float:
        """``‖A‖₁`` of the state matrix (largest column sum), without forming it."""
        stiffness = abs(self.stiffness.tocsc()).multiply(1.0 / self.mass[:, None]).sum(axis=0)
        return float(max(np.max(stiffness), np.max(1.0 + np.abs(self.damping / self.mass))))

    def bandwidths(self) -> tuple[int, int]:
        """Lower and upper bandwidth of ``K`` (its unknowns are in position order)."""
        coo = self.stiffness.tocoo()
        offset = coo.col.astype(np.int64) - coo.row
        return int(max(0, -offset.min(initial=0))), int(max(0, offset.max(initial=0)))

    def state_matrix(self) -> np.ndarray:
        """The dense state matrix ``[[0, I], [−M⁻¹K, −M⁻¹C]]`` (for small models)."""
        n = self.size
        top = np.hstack([np.zeros((n, n)), np.eye(n)])
        bottom = np.hstack([-self.stiffness.toarray() / self.mass[:, None], -np.diag(self.damping / self.mass)])
        return np.vstack([top, bottom])

    def inverse_about(self, sigma: complex) -> sla.LinearOperator:
        """``(A − σI)⁻¹`` as an operator on states ``[q; q̇]`` (one banded LU of ``Q(σ)``)."""
        n = self.size
        lower, upper = self.bandwidths()
        coo = self.stiffness.tocoo()
        # LAPACK band storage with room for the pivoting's fill: row lower + upper + i − j holds Q[i, j].
        band = np.zeros((2 * lower + upper + 1, n), dtype=complex)
        np.add.at(band, (lower + upper + coo.row - coo.col, coo.col), coo.data)
        band[lower + upper] += sigma * self.damping + sigma**2 * self.mass
        lu, pivots, info = lapack.zgbtrf(band, lower, upper, overwrite_ab=True)
        if info != 0:
            raise MoldoscError(f"the shift σ = {sigma:.6g} 1/s is an eigenvalue of the beam (singular Q(σ))")
        near = self.damping + sigma * self.mass

        def apply(v: np.ndarray) -> np.ndarray:
            a, b = v[:n], v[n:]
            x, _ = lapack.zgbtrs(lu, lower, upper, self.mass * b + near * a, pivots)
            x = -x
            return np.concatenate([x, a + sigma * x])

        return sla.LinearOperator((2 * n, 2 * n), matvec=apply, dtype=complex)


def _nearest(pencil: SecondOrderPencil, sigma: complex, count: int) -> np.ndarray:
    """The ``count`` eigenvalues nearest ``sigma`` (all of them when ``count`` reaches the state)."""
    size = 2 * pencil.size
    if count >= size - 2:
        # Arnoldi needs a basis larger than what it finds (ncv > k + 1, ncv ≤ size): a state this small is
        # solved whole.
        lam = np.linalg.eigvals(pencil.state_matrix())
        return lam[np.argsort(np.abs(lam - sigma))][:count]
    # A fixed start vector: the same model gives the same digits on every run.
    start = np.random.default_rng(size).standard_normal(size).astype(complex)
    try:
        theta = sla.eigs(pencil.inverse_about(sigma), k=count, which="LM", tol=0.0, v0=start,
                         ncv=min(size - 1, 2 * count + 1), return_eigenvectors=False)
    except sla.ArpackError as error:  # ArpackNoConvergence is one
        raise EigenSearchIncomplete(f"Arnoldi did not converge at the shift σ = {sigma:.6g} 1/s ({error}); "
                                    "use the dense analysis (--dense)") from None
    return sigma + 1.0 / theta


def split_real(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real eigenvalues and the complex ones with a positive imaginary part."""
    floor = REAL_FLOOR * np.maximum(np.abs(lam), 1.0)
    return lam[np.abs(lam.imag) <= floor].real, lam[lam.imag > floor]


@dataclasses.dataclass(frozen=True)
class Slice:
    """What one slice accounts for: the real eigenvalues (first slice only) and the upper ones with
    imaginary parts in ``[lo, hi)``; every eigenvalue there within the strip is among them."""

    real: np.ndarray
    upper: np.ndarray
    lo: float
    hi: float


def slices(pencil: SecondOrderPencil, per_slice: int = SLICE_EIGENVALUES) -> Iterator[Slice]:
    """The slices up the imaginary axis, the lowest first, until the last reaches past the spectrum
    (see the module docs); a consumer may stop early (the lowest modes need the first few)."""
    total = 2 * pencil.size
    bound = pencil.state_norm1()
    counted, lo, centre = 0, 0.0, 0.0
    while counted < total and centre <= 2.0 * bound:
        lam = _nearest(pencil, 1j * centre, per_slice)
        radius = float(np.max(np.abs(lam - 1j * centre)))
        # Every eigenvalue nearer the shift than the farthest one found is among those found; the strip
        # |Re λ| < radius/4 is covered over imaginary parts within `half` of the shift.
        trusted = lam[np.abs(lam - 1j * centre) < radius * (1 - 1e-9)]
        half = STRIP_HALF_HEIGHT * radius
        if centre - half > lo * (1 + 1e-12):
            centre = lo + 0.5 * half  # the slices are denser here: step back so that nothing is skipped
            continue
        real, upper = split_real(trusted) if lo == 0.0 else (np.empty(0), trusted[trusted.imag > 0])
        upper = upper[upper.imag >= lo]
        if len(lam) >= total - 2 or counted + len(real) + 2 * len(upper) >= total or centre + half >= bound:
            hi = math.inf
        else:
            hi = _gap(np.sort(upper.imag), centre + 0.7 * half, centre + half)
        upper = upper[upper.imag < hi]
        counted += len(real) + 2 * len(upper)
        yield Slice(real, upper, lo, hi)
        if hi == math.inf:
            return
        lo, centre = hi, hi + 0.8 * half


def sliced_eigenvalues(pencil: SecondOrderPencil, per_slice: int = SLICE_EIGENVALUES,
                       progress: ProgressReport = silent) -> np.ndarray:
    """Every eigenvalue of the pencil, conjugate pairs included (``2N`` values), by slices;
    ``progress`` hears the share accounted for after each slice.

    Raises
    ------
    EigenSearchIncomplete
        When the slices reach past the largest possible ``|λ|`` (``‖A‖₁``) without accounting for
        ``2N`` eigenvalues: some lie outside the strip the slices cover.
    """
    total = 2 * pencil.size
    real_found: list[np.ndarray] = []
    upper_found: list[np.ndarray] = []
    counted = 0
    for piece in slices(pencil, per_slice):
        real_found.append(piece.real)
        upper_found.append(piece.upper)
        counted += len(piece.real) + 2 * len(piece.upper)
        progress(counted / total, f"{counted} of {total} eigenvalues")
    if counted != total:
        raise EigenSearchIncomplete(f"the sliced eigen-analysis accounted for {counted} of {total} eigenvalues "
                                    "along the imaginary axis (the others lie far from it); use the dense "
                                    "analysis (--dense)")
    upper_all = np.concatenate(upper_found)
    return np.concatenate([np.concatenate(real_found).astype(complex), upper_all, upper_all.conj()])


def _gap(imag: np.ndarray, start: float, stop: float) -> float:
    """The middle of the widest gap between consecutive ``imag`` within ``[start, stop]``: a slice's
    upper edge there is far from every eigenvalue, so rounding cannot count one twice or not at all."""
    inside = imag[(imag >= start) & (imag <= stop)]
    points = np.concatenate([[start], inside, [stop]])
    widest = int(np.argmax(np.diff(points)))
    return float(0.5 * (points[widest] + points[widest + 1]))
