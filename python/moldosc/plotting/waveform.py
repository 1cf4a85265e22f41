"""Figures of non-sinusoidal oscillation: intended against actual mold motion
over a period with the negative strip, the error's harmonics, the error
cycle by cycle through a frequency schedule, and the waveforms themselves."""

from __future__ import annotations

import numpy as np

from moldosc.analysis.casting import CastingMetrics
from moldosc.analysis.waveform import CycleErrors, WaveformError
from moldosc.plotting.beam import plt

__all__ = ["cycle_error_plot", "error_harmonics_plot", "mold_period_plot", "waveform_shapes_plot"]


def _shade_strip(ax, t: np.ndarray, v: np.ndarray, casting_speed: float, color: str, label: str | None) -> None:
    """Shade where ``−v > v_c`` (the mold moves down faster than the strand)."""
    ax.fill_between(t, 1e3 * v, -1e3 * casting_speed, where=-v > casting_speed, color=color, alpha=0.2, lw=0,
                    label=label)


def mold_period_plot(runs: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                     CastingMetrics]], casting_speed: float):
    """Per run (rows): the mold's position (mean removed) and velocity over a period (columns) against
    the intended motion; the actual negative strip shaded, the intended one hatched.

    ``runs``: ``(label, t [s], x_m [m], v_m [m/s], intended x [m], intended v [m/s], casting metrics)``.
    """
    fig, axes = plt.subplots(len(runs), 2, figsize=(11, 2.6 * len(runs) + 0.8), sharex=True,
                             constrained_layout=True, squeeze=False)
    for row, (label, t, mold, velocity, x_int, v_int, metrics) in enumerate(runs):
        ms = 1e3 * (t - t[0])
        pos, vel = axes[row, 0], axes[row, 1]
        pos.plot(ms, 1e3 * x_int, color="k", ls="--", lw=1.2, label="intended H(0)(r − r̄)")
        pos.plot(ms, 1e3 * (mold - mold.mean()), color="C1", label="mold (up +; position: mean removed)")
        pos.set_ylabel("position [mm]")
        vel.plot(ms, 1e3 * v_int, color="k", ls="--", lw=1.2, label="intended H(0)(r − r̄)")
        vel.plot(ms, 1e3 * velocity, color="C1", label="mold (up +; position: mean removed)")
        vel.axhline(-1e3 * casting_speed, color="0.3", lw=0.8, ls=":", label=f"−v_c ({60 * casting_speed:g} m/min)")
        _shade_strip(vel, ms, velocity, casting_speed, "C1", "negative strip")
        vel.fill_between(ms, 1e3 * v_int, -1e3 * casting_speed, where=-v_int > casting_speed,
                         facecolor="none", edgecolor="k", hatch="///", lw=0, label="intended negative strip")
        vel.set_ylabel("velocity [mm/s]")
        pos.set_title(label, fontsize=10, loc="left")
        vel.set_title(f"t_N = {1e3 * metrics.negative_strip_time:.2f} ms", fontsize=10, loc="right")
        for ax in (pos, vel):
            ax.grid(True, alpha=0.3)
    # One legend under the panels: inside, it hides the data of some run.
    handles, labels = [], []
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time within the period [ms]")
    return fig


def error_harmonics_plot(rows: list[tuple[str, WaveformError]]):
    """The mold waveform error's amplitude at each harmonic, one group of bars per order."""
    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    orders = [h.order for h in rows[0][1].harmonics.harmonics]
    width = 0.8 / len(rows)
    for i, (label, err) in enumerate(rows):
        amps = [1e3 * max(h.amplitude, 1e-9) for h in err.harmonics.harmonics]
        ax.bar(np.array(orders) + (i - 0.5 * (len(rows) - 1)) * width, amps, width, label=label)
    ax.set_yscale("log")
    ax.set_xticks(orders)
    ax.set_xlabel("order of the reference frequency")
    ax.set_ylabel("error amplitude [mm]")
    ax.set_title("Mold waveform error x_m − x̄_m − H(0)(r − r̄), harmonics over the last 10 periods", fontsize=10)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def cycle_error_plot(errors: CycleErrors, label: str, schedule: list[tuple[float, float]]):
    """The per-cycle RMS and largest waveform error through a schedule, the frequency above."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, constrained_layout=True,
                                      height_ratios=(1, 2))
    top.plot(errors.time, errors.frequency_hz, color="k")
    top.set_ylabel("frequency [Hz]")
    bottom.semilogy(errors.time, 100 * errors.rms, label="RMS per cycle")
    bottom.semilogy(errors.time, 100 * errors.peak, label="largest per cycle")
    bottom.axhline(0.5, color="C3", lw=0.8, ls=":", label="0.5 % of the stroke")
    for t_s, _ in schedule[1:]:
        for ax in (top, bottom):
            ax.axvline(t_s, color="0.5", lw=0.8, ls="--")
    bottom.set_ylabel("mold waveform error [% of stroke]")
    bottom.set_xlabel("time [s]")
    top.set_title(label, fontsize=10)
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    bottom.legend(fontsize=8)
    return fig


def waveform_shapes_plot(shapes: list[tuple[str, np.ndarray, np.ndarray]], frequency_hz: float,
                         casting_speed: float):
    """Mold position and velocity over one period of each shape, the negative strip shaded.

    ``shapes``: ``(label, x [m], v [m/s])`` sampled uniformly over one period.
    """
    fig, (pos, vel) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, constrained_layout=True)
    for i, (label, x, v) in enumerate(shapes):
        phase = np.linspace(0.0, 1.0, x.size, endpoint=False)
        pos.plot(phase, 1e3 * x, color=f"C{i}", label=label)
        vel.plot(phase, 1e3 * v, color=f"C{i}", label=label)
        _shade_strip(vel, phase, v, casting_speed, f"C{i}", None)
    vel.axhline(-1e3 * casting_speed, color="k", lw=0.8, ls=":", label=f"strand −v_c ({60 * casting_speed:g} m/min)")
    pos.set_ylabel("mold position [mm]")
    vel.set_ylabel("mold velocity [mm/s]")
    vel.set_xlabel(f"phase [periods of {frequency_hz:g} Hz]")
    pos.set_title("Intended mold motion (shaded: negative strip, the mold faster down than the strand)",
                  fontsize=10)
    for ax in (pos, vel):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return fig
