"""Figures of simulated (or measured) oscillations: positions, mold velocity
with its negative strip periods, and spectra before and after a filter."""

from __future__ import annotations

import numpy as np

from moldosc.analysis.casting import CastingMetrics
from moldosc.analysis.harmonics import Spectrum
from moldosc.plotting.beam import plt

__all__ = ["mold_velocity_plot", "positions_plot", "scheduling_plot", "spectra_plot"]


def _last_periods(t: np.ndarray, frequency_hz: float, periods: float) -> np.ndarray:
    return t >= t[-1] - periods / frequency_hz


def _legends_above_data(axes) -> None:
    """Room above the curves (the panels share y) for one-row legends that hide no data."""
    lo, hi = axes[0].get_ylim()
    axes[0].set_ylim(lo, hi + 0.3 * (hi - lo))
    for ax in axes:
        ax.legend(fontsize=8, loc="upper center", ncols=3, framealpha=0.9)


def positions_plot(runs: list[tuple[str, dict[str, np.ndarray]]], frequency_hz: float, periods: float = 3):
    """Reference, piston and mold position over the last ``periods`` periods,
    one panel per run. The mold is drawn as ``−x_m`` (the lever reverses it)."""
    fig, axes = plt.subplots(len(runs), 1, sharex=True, sharey=True, figsize=(9, 2.8 * len(runs) + 0.6),
                             constrained_layout=True, squeeze=False)
    for ax, (label, s) in zip(axes[:, 0], runs):
        sel = _last_periods(s["time"], frequency_hz, periods)
        t = s["time"][sel]
        ax.plot(t, 1e3 * s["reference"][sel], color="0.6", lw=1.0, ls="--", label="reference r")
        ax.plot(t, 1e3 * s["piston"][sel], label="piston x_p")
        mold = s["mold"][sel]
        ax.plot(t, -1e3 * (mold - mold.mean()), label="mold −(x_m − mean), sign flipped")
        ax.set_title(label, fontsize=10)
        ax.set_ylabel("position [mm]")
        ax.grid(True, alpha=0.3)
    _legends_above_data(axes[:, 0])
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def mold_velocity_plot(runs: list[tuple[str, dict[str, np.ndarray], CastingMetrics]], frequency_hz: float,
                       periods: float = 3):
    """Mold velocity against the strand; shaded: negative strip (the mold moves
    down faster than the strand), with each cycle's ``t_N``."""
    fig, axes = plt.subplots(len(runs), 1, sharex=True, sharey=True, figsize=(9, 2.8 * len(runs) + 0.6),
                             constrained_layout=True, squeeze=False)
    for ax, (label, s, metrics) in zip(axes[:, 0], runs):
        sel = _last_periods(s["time"], frequency_hz, periods)
        t, v = s["time"][sel], s["mold_velocity"][sel]
        ax.plot(t, 1e3 * v, color="C1", label="mold velocity v_m (up +)")
        vc = metrics.casting_speed
        ax.axhline(-1e3 * vc, color="k", lw=1.0, ls="--", label=f"strand −v_c ({vc * 60:g} m/min)")
        first = True
        for a, b in metrics.negative_strip_intervals:
            if b < t[0]:
                continue
            ax.axvspan(a, b, color="C0", alpha=0.15, lw=0, label="negative strip" if first else None)
            first = False
        t_n = metrics.negative_strip_times
        ax.set_title(f"{label}: t_N = {1e3 * t_n.mean():.1f} ms "
                     f"(spread {1e3 * (t_n.max() - t_n.min()):.2f} ms over {t_n.size} cycles, "
                     f"max {metrics.intervals_per_cycle.max()} strip interval(s) per cycle)", fontsize=9)
        ax.set_ylabel("velocity [mm/s]")
        ax.grid(True, alpha=0.3)
    _legends_above_data(axes[:, 0])
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def spectra_plot(panels: list[tuple[str, list[tuple[str, Spectrum]]]], title: str = "", log: bool = True,
                 marks_hz: tuple[float, ...] = ()):
    """Amplitude spectra, one panel per signal, one line per run."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4), constrained_layout=True,
                             squeeze=False)
    for ax, (name, lines) in zip(axes[0], panels):
        for label, sp in lines:
            amp = 1e3 * sp.amplitude
            if log:
                ax.semilogy(sp.frequency_hz, np.maximum(amp, 1e-7), label=label)
            else:
                ax.plot(sp.frequency_hz, amp, label=label)
        for f in marks_hz:
            ax.axvline(f, color="0.5", lw=0.8, ls=":")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("amplitude [mm]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        lo, hi = lines[0][1].frequency_hz[[0, -1]]
        ax.set_xlim(lo, hi)
        if log:
            ax.set_ylim(bottom=1e-5)
    if title:
        fig.suptitle(title)
    return fig


def scheduling_plot(studies):
    """Per schedule: the reference frequency, and the mold velocity THD of
    each controller over time (sliding windows of 4 periods)."""
    fig, axes = plt.subplots(2, len(studies), figsize=(5.6 * len(studies), 6), sharex="col",
                             constrained_layout=True, squeeze=False)
    for col, study in enumerate(studies):
        top, bottom = axes[0, col], axes[1, col]
        for run in (study.plain, study.filtered):
            bottom.semilogy(run.velocity.time, 100 * run.velocity.thd, label=run.label)
        top.plot(study.filtered.velocity.time, study.filtered.velocity.frequency_hz, color="k")
        top.set_title(study.name, fontsize=10)
        top.set_ylabel("reference frequency [Hz]")
        bottom.set_ylabel("mold velocity THD [%]")
        bottom.set_xlabel("time [s]")
        for ax in (top, bottom):
            ax.grid(True, which="both", alpha=0.3)
        bottom.legend(fontsize=8)
    return fig
