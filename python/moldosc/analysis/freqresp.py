"""Frequency response ``H(jω) = x_m/x_p`` of a beam model and its peaks."""

from __future__ import annotations

import dataclasses
import os
from typing import TextIO

import numpy as np

from moldosc.beam import BeamModel, shear_cutoff_hz
from moldosc.errors import ConfigError
from moldosc.io import write_csv

__all__ = ["FrequencyResponse", "Peak", "frequency_response", "refine_peak", "resonance"]

#: Lowest frequency of a response: the bottom of the oscillation frequencies the configuration takes.
MIN_FREQUENCY_HZ = 1e-3

#: How far, relative, a grid point must stand above both neighbours to be taken for a peak.
PEAK_FLOOR = 1e-9

#: Relative frequency tolerance of refined peaks (the spec asks for 1e-4).
PEAK_RTOL = 1e-7


@dataclasses.dataclass(frozen=True)
class Peak:
    """A local maximum of ``|H|``: frequency [Hz] and gain [-]."""

    frequency_hz: float
    gain: float

    def to_dict(self) -> dict:
        return {"frequency_hz": self.frequency_hz, "gain": self.gain}


@dataclasses.dataclass(frozen=True)
class FrequencyResponse:
    """Mold-to-piston frequency response of one model on a frequency grid.

    Attributes
    ----------
    model : str
        Label of the model (``analytic``, ``fd n=35`` …).
    frequency_hz : ndarray
        Grid [Hz].
    response : ndarray of complex
        ``x_m / x_p`` on the grid.
    peaks : list of Peak
        Every local maximum of ``|H|`` in the range, refined.
    """

    model: str
    frequency_hz: np.ndarray
    response: np.ndarray
    peaks: list[Peak]

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.response)))

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "frequency_hz": self.frequency_hz.tolist(),
            "magnitude": self.magnitude.tolist(),
            "phase_deg": self.phase_deg.tolist(),
            "peaks": [p.to_dict() for p in self.peaks],
        }

    def to_csv_rows(self) -> list[list]:
        """The header ``frequency_hz,magnitude,phase_deg`` (magnitude: ``|x_m/x_p|``), then one row per
        grid point; the peaks are in :meth:`to_dict`."""
        columns = np.column_stack([self.frequency_hz, self.magnitude, self.phase_deg])
        return [["frequency_hz", "magnitude", "phase_deg"], *columns.tolist()]

    def to_csv(self, target: str | os.PathLike | TextIO) -> None:
        """Write :meth:`to_csv_rows` to a path (atomically) or an open text stream."""
        write_csv(target, self.to_csv_rows())


def _gain(model: BeamModel, f_hz: float) -> float:
    h, _ = model.response(np.array([2j * np.pi * f_hz]))
    return float(abs(h[0]))


def refine_peak(model: BeamModel, f_lo: float, f_hi: float) -> Peak:
    """Maximise ``|H|`` on ``[f_lo, f_hi]`` (a bracket of one local maximum)."""
    from scipy.optimize import minimize_scalar  # 0.4 s to import: only where it is used

    res = minimize_scalar(
        lambda f: -_gain(model, f),
        bounds=(f_lo, f_hi),
        method="bounded",
        options={"xatol": PEAK_RTOL * f_hi, "maxiter": 500},
    )
    return Peak(float(res.x), float(-res.fun))


#: Grid points beyond which a response shows nothing more: peaks are refined between grid points anyway.
MAX_POINTS = 1_000_000

#: Fewest grid points: a peak is a point above both neighbours.
MIN_POINTS = 3


def _grid(model: BeamModel, fmin: float, fmax: float, points: int) -> np.ndarray:
    if not (np.isfinite(fmin) and fmin >= MIN_FREQUENCY_HZ):
        raise ConfigError(f"fmin = {fmin:g} Hz: must be at least {MIN_FREQUENCY_HZ:g} Hz; below, the beam is static "
                          "(|H| equals its lever value to 1e-8) and the closed forms lose their digits to rounding",
                          key="fmin")
    if not (np.isfinite(fmax) and fmax > fmin):
        raise ConfigError(f"fmax = {fmax}: must be a frequency above fmin = {fmin} Hz")
    cutoff = shear_cutoff_hz(model.config)
    if fmax > cutoff:
        raise ConfigError(f"fmax = {fmax:g} Hz: above {cutoff:.5g} Hz, the cut-off of the beam's shear spectrum, where "
                          "the Timoshenko model no longer describes the structure (its peaks there are artefacts)",
                          key="fmax")
    if not MIN_POINTS <= points <= MAX_POINTS:
        raise ConfigError(f"points = {points}: must be from {MIN_POINTS} to {MAX_POINTS} (peaks are refined between "
                          "grid points; a denser grid shows nothing more)", key="points")
    return np.geomspace(fmin, fmax, points)


def frequency_response(
    model: BeamModel, fmin: float = 0.5, fmax: float = 50.0, points: int = 2000
) -> FrequencyResponse:
    """``H(jω)`` on a log grid from ``fmin`` to ``fmax`` [Hz] with its peaks.

    Every interior local maximum of ``|H|`` on the grid is refined to
    :data:`PEAK_RTOL` relative frequency. Peaks narrower than the grid spacing
    can be missed: use more points for lightly damped high modes (their
    half-power width is ``2ζf``).
    """
    f = _grid(model, fmin, fmax, points)
    h, _ = model.response(2j * np.pi * f)
    mag = np.abs(h)
    peaks = []
    # A peak stands above its neighbours by more than rounding: a flat |H| (far below the first mode,
    # --fmin 1e-300) has local maxima of one ulp that are no resonance.
    stands = mag[1:-1] > np.maximum(mag[:-2], mag[2:]) * (1 + PEAK_FLOOR)
    for i in np.flatnonzero((mag[1:-1] >= mag[:-2]) & (mag[1:-1] > mag[2:]) & stands) + 1:
        peaks.append(refine_peak(model, f[i - 1], f[i + 1]))
    # The grid's largest value at an end may still sit beside a maximum inside the range, between the end
    # point and its neighbour (--fmin 9.02 --fmax 9.03 --points 3 straddles the 9.020058 Hz peak).
    for end, inner in ((0, 1), (len(f) - 1, len(f) - 2)):
        if mag[end] > mag[inner]:
            peak = refine_peak(model, *sorted((f[end], f[inner])))
            if peak.gain > mag[end] * (1 + PEAK_FLOOR) and abs(peak.frequency_hz - f[end]) > PEAK_RTOL * f[end]:
                peaks.append(peak)
    peaks.sort(key=lambda p: p.frequency_hz)
    return FrequencyResponse(model.label, f, h, peaks)


def resonance(model: BeamModel, fmin: float = 0.5, fmax: float = 60.0, points: int = 600) -> Peak:
    """The dominant resonance: the highest peak of ``|H|`` in ``[fmin, fmax]`` Hz."""
    f = _grid(model, fmin, fmax, points)
    mag = np.abs(model.response(2j * np.pi * f)[0])
    i = int(np.argmax(mag))
    if i in (0, len(f) - 1):
        raise ConfigError(
            f"no resonance inside {fmin}–{fmax} Hz for {model.label}: |H| is largest at {f[i]:.4g} Hz"
        )
    return refine_peak(model, f[i - 1], f[i + 1])
