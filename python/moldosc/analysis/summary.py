"""The summary of a simulated (or measured) oscillation: harmonics of piston
and mold, distortion, amplification, pressures, casting metrics, settling."""

from __future__ import annotations

import dataclasses

import numpy as np

from moldosc.analysis.casting import CastingMetrics, casting_metrics
from moldosc.analysis.harmonics import (
    DEFAULT_ORDERS,
    NYQUIST_FRACTION,
    HarmonicAnalysis,
    harmonic_analysis,
    resolvable_orders,
)
from moldosc.analysis.waveform import WaveformError, intended_casting, waveform_error
from moldosc.beam import lever_ratio
from moldosc.config import WaveformConfig
from moldosc.errors import ConfigError

__all__ = ["Intent", "OscillationSummary", "SignalSummary", "SETTLED_RTOL", "check_summarizable", "summarize",
           "summarize_run"]

#: Smallest reference amplitude a run resolves, relative to the half stroke: below, the motion is at the
#: level of the rounding errors of the positions (~1e-16 of the stroke per step, accumulated over a run).
RESOLVABLE = 1e-9

#: Share of the reference amplitude the piston's fundamental must reach for the run to count as the driven
#: oscillation (a loop that cannot move the piston, e.g. a closed valve, leaves a motion orders of magnitude
#: smaller, whose ratios and distortion describe numerical residue, not the oscillator).
FOLLOWS_AT_LEAST = 1e-3

#: Below this share of the reference, the summary says the piston does not follow it (saturation, a slow loop).
FOLLOWS_WELL = 0.5
#: A spool at this share of its travel limit is at the limit (the valve saturates).
SPOOL_AT_LIMIT = 0.999

#: `settled` means every harmonic amplitude of piston and mold changed by less
#: than this fraction of the signal's fundamental between the last two windows.
SETTLED_RTOL = 0.01


@dataclasses.dataclass(frozen=True)
class SignalSummary:
    """Position harmonics and velocity distortion of one body (piston or mold)."""

    position: HarmonicAnalysis
    velocity: HarmonicAnalysis

    def to_dict(self, oscillating: bool = True) -> dict:
        return {
            "harmonics": [h.to_dict("m") for h in self.position.harmonics],
            "mean_m": self.position.mean,
            "thd_position": self.position.thd if oscillating else None,
            "thd_velocity": self.velocity.thd if oscillating else None,
        }


@dataclasses.dataclass(frozen=True)
class OscillationSummary:
    """What `moldosc simulate --json` prints, as a data object.

    Attributes
    ----------
    piston, mold : SignalSummary
        Over the last ``periods`` whole periods.
    previous_piston, previous_mold : HarmonicAnalysis
        The same over the ``periods`` before, for the settling check.
    pressures_mean_pa : dict
        Mean chamber pressures ``{"A": …, "B": …}`` over the window.
    casting : CastingMetrics
        Strip times from the mold velocity.
    """

    fundamental_hz: float
    periods: int
    piston: SignalSummary
    mold: SignalSummary
    previous_piston: HarmonicAnalysis | None
    previous_mold: HarmonicAnalysis | None
    pressures_mean_pa: dict[str, float]
    casting: CastingMetrics
    above_nyquist: tuple[int, ...] = ()
    #: The reference amplitude [m] (None: not known) and the smallest amplitude [m] a run resolves.
    reference_amplitude: float | None = None
    resolution: float = 0.0
    #: Seconds the piston rested on an end stop over the whole run, and within the window (None: no stops).
    end_stop_s: tuple[float, float] | None = None
    #: Seconds the spool sat at its travel limit over the whole run, and within the window (None: not known).
    spool_limit_s: tuple[float, float] | None = None
    #: The intended waveform's name, its casting metrics and the mold's error against it (None: no reference).
    waveform_kind: str | None = None
    intended: CastingMetrics | None = None
    waveform_error: WaveformError | None = None

    @property
    def following(self) -> float | None:
        """The piston's fundamental amplitude over the reference amplitude (None without a reference)."""
        if not self.reference_amplitude:
            return None
        return self.piston.position.amplitude(1) / self.reference_amplitude

    @property
    def stillness(self) -> str | None:
        """Why the record is not the driven oscillation, or None when it is."""
        if self.reference_amplitude is not None and self.reference_amplitude <= self.resolution:
            return (f"the reference amplitude {self.reference_amplitude:g} m is below what a run resolves "
                    f"({self.resolution:.3g} m, {RESOLVABLE:g} of the half stroke)")
        piston = self.piston.position.amplitude(1)
        if piston <= self.resolution:
            return f"the piston's fundamental {piston:.3g} m is below what a run resolves ({self.resolution:.3g} m)"
        following = self.following
        if following is not None and following < FOLLOWS_AT_LEAST:
            return (f"the piston's fundamental is {piston:.3g} m against a reference of {self.reference_amplitude:g} "
                    f"m ({following:.3g} of it): the loop does not follow the reference")
        return None

    @property
    def oscillating(self) -> bool:
        return self.stillness is None

    @property
    def distortion_defined(self) -> bool:
        """THD needs an oscillation and at least the 2nd harmonic resolved by the record."""
        return self.oscillating and 2 not in self.above_nyquist

    def amplification(self) -> list[dict]:
        """Mold/piston amplitude ratio at each harmonic: None where the run does not oscillate or the piston's
        harmonic is below what a run resolves (a quotient of numerical residue)."""
        out = []
        for hp, hm in zip(self.piston.position.harmonics, self.mold.position.harmonics):
            defined = self.oscillating and hp.amplitude > max(self.resolution, 0.0) and hp.amplitude > 0
            out.append({"order": hp.order, "ratio": hm.amplitude / hp.amplitude if defined else None})
        return out

    def largest_change(self) -> float | None:
        """Largest change of a harmonic amplitude between the two windows,
        relative to the signal's fundamental (None without a previous window)."""
        if self.previous_piston is None or self.previous_mold is None:
            return None
        worst = 0.0
        for now, before in ((self.piston.position, self.previous_piston), (self.mold.position, self.previous_mold)):
            scale = max(now.amplitude(1), 1e-300)
            for a, b in zip(now.harmonics, before.harmonics):
                worst = max(worst, abs(a.amplitude - b.amplitude) / scale)
        return worst

    @property
    def settled(self) -> bool:
        change = self.largest_change()
        return change is not None and change < SETTLED_RTOL

    def to_dict(self) -> dict:
        return {
            "fundamental_hz": self.fundamental_hz,
            "window_periods": self.periods,
            "window_s": list(self.piston.position.window_s),
            "oscillating": self.oscillating,
            "no_oscillation": self.stillness,
            "piston_follows": self.following,
            "orders_above_nyquist": list(self.above_nyquist),
            "piston": self.piston.to_dict(self.distortion_defined),
            "mold": self.mold.to_dict(self.distortion_defined),
            "amplification": self.amplification(),
            "pressures_mean_pa": self.pressures_mean_pa,
            "casting": self.casting.to_dict(),
            "settled": self.settled,
            "settling_change": self.largest_change(),
            "end_stop_s": None if self.end_stop_s is None else {"run": self.end_stop_s[0],
                                                                "window": self.end_stop_s[1]},
            "spool_limit_s": None if self.spool_limit_s is None else {"run": self.spool_limit_s[0],
                                                                      "window": self.spool_limit_s[1]},
            "waveform": None if self.intended is None or self.waveform_error is None else {
                "kind": self.waveform_kind, "intended_casting": self.intended.to_dict(),
                "mold_error": self.waveform_error.to_dict() if self.oscillating else None},
        }


def _signal(t, x, v, f0, periods, end, orders) -> SignalSummary:
    return SignalSummary(
        harmonic_analysis(t, x, f0, periods=periods, end=end, orders=orders),
        harmonic_analysis(t, v, f0, periods=periods, end=end, orders=orders),
    )


#: The signals :func:`summarize` needs (a run's result holds them all).
SUMMARY_SIGNALS = ("time", "piston", "piston_velocity", "mold", "mold_velocity")


def summarize(
    signals: dict[str, np.ndarray],
    fundamental_hz: float,
    casting_speed: float,
    *,
    periods: int = 10,
    reference_amplitude: float | None = None,
    resolution: float = 0.0,
    intent: Intent | None = None,
    spool_limit: float | None = None,
) -> OscillationSummary:
    """Summarise the last ``periods`` whole periods of a record.

    ``signals`` needs ``time``, ``piston``, ``piston_velocity``, ``mold``,
    ``mold_velocity`` and, optionally, ``pressure_a``/``pressure_b``. When the
    record holds ``2 × periods`` periods, the window before is analysed too
    and ``settled`` compares the two. Harmonics at or above the record's
    Nyquist frequency are not analysed (``above_nyquist`` lists them). With a
    ``reference_amplitude`` not above ``resolution`` [m] nothing is driven, and a piston whose
    fundamental is not above it, or below :data:`FOLLOWS_AT_LEAST` of the reference, does not follow:
    distortion and ratios, quotients of numerical residue, are then left undefined (``oscillating`` is
    False, ``stillness`` says why). With an ``intent`` (and ``signals["reference"]``), the intended
    motion's casting metrics and the mold's waveform error are added. With a ``spool_limit`` [m] (and
    ``signals["spool"]``), the seconds the spool sat at it (``spool_limit_s``).
    """
    missing = [name for name in SUMMARY_SIGNALS if name not in signals]
    if missing:
        raise ConfigError(f"summarize(): signals has no {', '.join(missing)}: a summary needs "
                          f"{', '.join(SUMMARY_SIGNALS)}", key="signals")
    t = signals["time"]
    uneven = [name for name in (*SUMMARY_SIGNALS, "pressure_a", "pressure_b", "reference")
              if name in signals and np.shape(signals[name]) != np.shape(t)]
    if uneven:
        raise ConfigError(f"summarize(): signals: {uneven[0]} has shape {np.shape(signals[uneven[0]])}, time "
                          f"{np.shape(t)}: every signal has a value at each time", key="signals")
    dt = float(np.median(np.diff(t)))
    end = float(t[-1]) + dt
    orders = resolvable_orders(t, fundamental_hz)
    if 1 not in orders:
        raise ConfigError(_unresolvable(fundamental_hz, 1 / dt))
    piston = _signal(t, signals["piston"], signals["piston_velocity"], fundamental_hz, periods, end, orders)
    mold = _signal(t, signals["mold"], signals["mold_velocity"], fundamental_hz, periods, end, orders)
    previous = end - periods / fundamental_hz
    has_previous = previous - periods / fundamental_hz >= float(t[0]) - 0.5 * dt
    prev_p = prev_m = None
    if has_previous:
        prev_p = harmonic_analysis(t, signals["piston"], fundamental_hz, periods=periods, end=previous, orders=orders)
        prev_m = harmonic_analysis(t, signals["mold"], fundamental_hz, periods=periods, end=previous, orders=orders)
    window = t >= end - periods / fundamental_hz - 0.5 * dt
    pressures = {
        side: float(np.nanmean(signals[key][window]))
        for side, key in (("A", "pressure_a"), ("B", "pressure_b"))
        if key in signals
    }
    casting = casting_metrics(t, signals["mold_velocity"], fundamental_hz, casting_speed, periods=periods)
    above = tuple(k for k in DEFAULT_ORDERS if k not in orders)
    intended = error = None
    if intent is not None and reference_amplitude:
        intended = intended_casting(intent.waveform, reference_amplitude, intent.lever, fundamental_hz, casting_speed,
                                    periods)
        error = waveform_error(t, signals["mold"], signals["reference"], fundamental_hz, intent.lever,
                               2 * reference_amplitude * abs(intent.lever), periods=periods, end=end, orders=orders)
    at_limit = None
    if spool_limit is not None and "spool" in signals:
        # What limits the stroke the piston makes, where it does not make the one asked: the valve's travel.
        at_limit = _seconds_on(t, np.abs(signals["spool"]) >= SPOOL_AT_LIMIT * spool_limit, piston.position.window_s)
    return OscillationSummary(fundamental_hz, periods, piston, mold, prev_p, prev_m, pressures, casting, above,
                              reference_amplitude, resolution, spool_limit_s=at_limit,
                              waveform_kind=intent.waveform.kind if intent else None, intended=intended,
                              waveform_error=error)


def _seconds_on(t: np.ndarray, on: np.ndarray, window_s: tuple[float, float]) -> tuple[float, float]:
    """Seconds ``on`` holds over the whole record and within ``window_s``."""
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    window = (t >= window_s[0]) & (t <= window_s[1])
    return dt * int(on.sum()), dt * int((on & window).sum())


@dataclasses.dataclass(frozen=True)
class Intent:
    """What the mold is meant to do: the reference's waveform through the beam's lever ``H(0)``."""

    waveform: WaveformConfig
    lever: float


def _unresolvable(fundamental_hz: float, rate_hz: float) -> str:
    return (f"the record's sample rate {rate_hz:g} Hz cannot show {fundamental_hz:g} Hz: the fundamental must lie "
            f"below {100 * NYQUIST_FRACTION:g} % of the Nyquist frequency, a rate above "
            f"{fundamental_hz / (0.5 * NYQUIST_FRACTION):g} Hz")


def check_summarizable(duration_s: float, plant, *, periods: int = 10) -> None:
    """Refuse, before the run, a run :func:`summarize_run` could not analyse.

    The summary needs ``periods`` whole periods (and one for the casting
    metrics) of the frequency the run ends at, and that frequency resolved by
    the record (sampled at the control rate).
    """
    f_end = plant.operation.scheduled_frequency(duration_s)
    if f_end >= NYQUIST_FRACTION * 0.5 * plant.operation.control_rate:
        raise ConfigError(_unresolvable(f_end, plant.operation.control_rate), key="rate_hz")
    # The casting metrics take one cycle more than the window: a strip starts in the cycle before.
    needed = (periods + 1) / f_end
    if duration_s < needed:
        raise ConfigError(f"duration = {duration_s:g} s: the summary analyses the last {periods + 1} whole periods of "
                          f"{f_end:g} Hz, {needed:.4g} s; give at least that (leave --duration out for one that "
                          "also lets the beam settle)", key="duration")


def summarize_run(result, *, periods: int = 10) -> OscillationSummary:
    """:func:`summarize` of a run's result, at the frequency its summary
    windows see: the reference's at the end of the run (a frequency
    schedule's final one), with the configuration's casting speed."""
    op = result.config.operation
    summary = summarize(result.signals, op.scheduled_frequency(result.duration_s), op.casting_speed,
                        periods=periods, reference_amplitude=op.reference_amplitude,
                        resolution=RESOLVABLE * result.config.servo.half_stroke,
                        intent=Intent(op.waveform, lever_ratio(result.config)),
                        spool_limit=result.spec.data["plant"]["servo"]["spool_limit"])
    stops = result.spec.data["plant"].get("end_stops")
    if stops is None:
        return summary
    on = np.abs(result.signals["piston"]) >= stops["position_m"]
    return dataclasses.replace(summary, end_stop_s=_seconds_on(result.signals["time"], on,
                                                               summary.piston.position.window_s))
