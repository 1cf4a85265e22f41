"""Casting metrics of an oscillation (SPEC §6.8), from the mold velocity.

The strand moves down at the casting speed ``v_c``; the mold's *negative
strip* is when it moves down faster than the strand. Positions here are the
model's (up positive), so the mold moves down when ``v_m < 0`` and the strip
is negative while ``−v_m > v_c``. For a pure sinusoid of stroke ``s`` (peak to
peak) at ``f``: ``t_N = arccos(v_c / (π s f)) / (π f)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from moldosc.analysis.harmonics import check_record
from moldosc.errors import ConfigError

__all__ = ["CastingMetrics", "casting_metrics", "positive_intervals", "sinusoid_negative_strip_time",
           "skewed_negative_strip_time"]


def sinusoid_negative_strip_time(stroke_m: float, frequency_hz: float, casting_speed: float) -> float:
    """``t_N`` [s] of a sinusoidal oscillation of stroke ``s`` (peak to peak)."""
    peak = math.pi * stroke_m * frequency_hz
    if casting_speed >= peak:
        return 0.0
    return math.acos(casting_speed / peak) / (math.pi * frequency_hz)


@dataclasses.dataclass(frozen=True)
class CastingMetrics:
    """Strip times and mark pitch, per cycle and summarised.

    Attributes
    ----------
    casting_speed : float
        ``v_c`` [m/s].
    frequency_hz : float
        Oscillation frequency (cycles are ``1/f`` long).
    negative_strip_times : ndarray
        ``t_N`` of each whole cycle [s].
    intervals_per_cycle : ndarray of int
        Negative strip intervals in each cycle: more than one means a
        distorted velocity split the negative strip.
    negative_strip_intervals : list of (float, float)
        Start and end of every interval found in the analysed cycles [s].
    negative_strip_distances : ndarray
        How far the mold moves down past the strand in each cycle,
        ``∫ (−v_m − v_c) dt`` over its negative strip [m].
    peak_up_velocities, peak_down_velocities : ndarray
        The mold's largest upward and downward speed in each cycle [m/s].
    """

    casting_speed: float
    frequency_hz: float
    negative_strip_times: np.ndarray
    intervals_per_cycle: np.ndarray
    negative_strip_intervals: list[tuple[float, float]]
    negative_strip_distances: np.ndarray
    peak_up_velocities: np.ndarray
    peak_down_velocities: np.ndarray

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    @property
    def negative_strip_time(self) -> float:
        """Mean ``t_N`` over the cycles [s]."""
        return float(self.negative_strip_times.mean())

    @property
    def positive_strip_time(self) -> float:
        """Mean ``t_P = 1/f − t_N`` [s]."""
        return self.period_s - self.negative_strip_time

    @property
    def negative_strip_ratio(self) -> float:
        """``t_N · f``: the fraction of each cycle spent in negative strip."""
        return self.negative_strip_time * self.frequency_hz

    @property
    def negative_strip_distance(self) -> float:
        """Mean negative-strip distance over the cycles [m]."""
        return float(self.negative_strip_distances.mean())

    @property
    def peak_up_velocity(self) -> float:
        """Mean over the cycles of the mold's largest upward speed [m/s]."""
        return float(self.peak_up_velocities.mean())

    @property
    def peak_down_velocity(self) -> float:
        """Mean over the cycles of the mold's largest downward speed [m/s] (positive)."""
        return float(self.peak_down_velocities.mean())

    @property
    def mark_pitch(self) -> float:
        """Oscillation mark pitch ``v_c / f`` [m]."""
        return self.casting_speed / self.frequency_hz

    def to_dict(self) -> dict:
        t_n = self.negative_strip_times
        return {
            "casting_speed_m_s": self.casting_speed,
            "cycles": int(t_n.size),
            "negative_strip_time_s": self.negative_strip_time,
            "negative_strip_time_spread_s": float(t_n.max() - t_n.min()),
            "negative_strip_time_std_s": float(t_n.std()),
            "negative_strip_time_min_s": float(t_n.min()),
            "negative_strip_time_max_s": float(t_n.max()),
            "positive_strip_time_s": self.positive_strip_time,
            "negative_strip_ratio": self.negative_strip_ratio,
            "negative_strip_distance_m": self.negative_strip_distance,
            "peak_up_velocity_m_s": self.peak_up_velocity,
            "peak_down_velocity_m_s": self.peak_down_velocity,
            "mark_pitch_m": self.mark_pitch,
            "max_intervals_per_cycle": int(self.intervals_per_cycle.max()),
            "split_cycles": int((self.intervals_per_cycle > 1).sum()),
        }


def positive_intervals(t: np.ndarray, f: np.ndarray) -> list[tuple[float, float]]:
    """Intervals where ``f > 0``, ends interpolated linearly between samples (``±inf`` where one is still
    open at the record's start or end)."""
    inside = f > 0
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    times = [t[i] - f[i] * (t[i + 1] - t[i]) / (f[i + 1] - f[i]) for i in edges]
    starts = [tc for tc, i in zip(times, edges) if not inside[i]]
    ends = [tc for tc, i in zip(times, edges) if inside[i]]
    if inside[0]:
        starts.insert(0, -math.inf)
    if inside[-1]:
        ends.append(math.inf)
    return list(zip(starts, ends))


#: The casting speeds [m/s] an analysis takes: the configuration's range for operation.casting_speed (a test holds
#: them equal; the configuration is a layer above the analyses).
CASTING_SPEED_RANGE = (1e-5, 1.0)


def casting_metrics(
    t: np.ndarray,
    mold_velocity: np.ndarray,
    frequency_hz: float,
    casting_speed: float,
    *,
    periods: int = 10,
) -> CastingMetrics:
    """Strip times over the last ``periods`` whole cycles of ``mold_velocity``.

    Cycles are aligned on the upward peak of the velocity's fundamental, so a
    negative strip period (around the downward peak) lies inside one cycle.
    """
    check_record(t, mold_velocity=mold_velocity)
    low, high = CASTING_SPEED_RANGE
    if not (math.isfinite(casting_speed) and low <= casting_speed <= high):
        raise ConfigError(f"casting_speed = {casting_speed:g} m/s: outside {low:g} … {high:g} m/s, the casting "
                          "speeds of the configuration's operation.casting_speed", key="casting_speed")
    period = 1.0 / frequency_hz
    ok = np.isfinite(mold_velocity)
    t, v = t[ok], mold_velocity[ok]
    span_end = float(t[-1])
    # Fundamental of v over the last `periods` cycles gives the cycle phase.
    sel = t >= span_end - (periods + 1) * period
    if t[sel].size < 8 or span_end - float(t[sel][0]) < (periods + 0.5) * period:
        raise ConfigError(f"the record is shorter than {periods + 1} cycles of {frequency_hz:g} Hz")
    w = 2 * math.pi * frequency_hz
    phasor = np.sum(v[sel] * np.exp(-1j * w * t[sel]))
    t_up = -math.atan2(phasor.imag, phasor.real) / w  # v ∝ cos(w (t − t_up))
    last = t_up + math.floor((span_end - t_up) / period) * period
    bounds = last - period * np.arange(periods, -1, -1)
    intervals = [(a, b) for a, b in positive_intervals(t, -v - casting_speed)
                 if math.isfinite(a) and math.isfinite(b) and a >= bounds[0]]
    times = np.zeros(periods)
    counts = np.zeros(periods, dtype=int)
    kept = []
    for a, b in intervals:
        k = int(math.floor((0.5 * (a + b) - bounds[0]) / period))
        if 0 <= k < periods:
            times[k] += b - a
            counts[k] += 1
            kept.append((a, b))
    # Per cycle: the distance past the strand (the trapezoid of the part beyond v_c; its error at the
    # crossings is second order in the step) and the peak speeds.
    beyond = np.maximum(-v - casting_speed, 0.0)
    distances, ups, downs = np.zeros(periods), np.zeros(periods), np.zeros(periods)
    for k in range(periods):
        inside = (t >= bounds[k]) & (t < bounds[k + 1])
        tk = t[inside]
        distances[k] = float(np.trapezoid(beyond[inside], tk)) if tk.size > 1 else 0.0
        ups[k] = float(v[inside].max())
        downs[k] = float(-v[inside].min())
    return CastingMetrics(casting_speed, frequency_hz, times, counts, kept, distances, ups, downs)


def skewed_negative_strip_time(stroke_m: float, frequency_hz: float, casting_speed: float, alpha: float) -> float:
    """``t_N`` [s] of the skewed waveform of modification ratio ``α`` (the mold falls for ``T(1−α)/2``):
    ``t_N = (1−α)/(π f) · arccos(v_c (1−α)/(π s f))``; ``α = 0`` is the sinusoid's."""
    peak = math.pi * stroke_m * frequency_hz / (1.0 - alpha)
    if casting_speed >= peak:
        return 0.0
    return (1.0 - alpha) * math.acos(casting_speed / peak) / (math.pi * frequency_hz)
