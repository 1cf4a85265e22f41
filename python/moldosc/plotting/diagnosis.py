"""Figures of a diagnosis of measured data: mold/piston amplification per
harmonic, the differentiated velocities and where the start-up transient ends."""

from __future__ import annotations

import math

import numpy as np

from moldosc.analysis.diagnosis import RESONANCE_FACTOR, Diagnosis
from moldosc.analysis.steady import WINDOW_PERIODS
from moldosc.plotting.beam import plt

__all__ = ["diagnosis_plot"]


def diagnosis_plot(d: Diagnosis, periods: float = 3):
    """Left: |X_m/X_p| per harmonic, resonant ones highlighted, those below the
    noise threshold grey. Middle: the Savitzky–Golay velocities over the last
    ``periods`` periods. Right: the mold's harmonic amplitudes in sliding
    windows, with the part analysed (the transient shaded)."""
    fig, (ax, bx, cx) = plt.subplots(1, 3, figsize=(16, 4), constrained_layout=True)
    orders = [k for k, _, _ in d.amplification]
    ratios = [r if np.isfinite(r) else 0.0 for _, _, r in d.amplification]
    colors = ["C3" if k in d.resonant_orders else
              ("C0" if d.significant("piston", k) and d.significant("mold", k) else "0.75") for k in orders]
    ax.bar([f"{k}\n{f:.2f} Hz" for k, f, _ in d.amplification], ratios, color=colors)
    ax.axhline(RESONANCE_FACTOR * ratios[0], color="0.4", ls="--", lw=1,
               label=f"{RESONANCE_FACTOR:g} × the fundamental's ratio")
    ax.set_yscale("log")
    ax.set_ylabel("mold / piston amplitude")
    ax.set_title(f"Amplification per harmonic (f₀ = {d.fundamental_hz:.4f} Hz)\nred: resonance excited, grey: "
                 "below the noise threshold", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    t = d.signals["time"]
    sel = t >= t[-1] - periods / d.fundamental_hz
    for name in ("piston", "mold"):
        v = d.signals.get(f"{name}_velocity")
        if v is not None:
            bx.plot(t[sel], 1e3 * v[sel], label=f"{name} velocity (Savitzky–Golay)")
    bx.set_xlabel("time [s]")
    bx.set_ylabel("velocity [mm/s]")
    thd = ", ".join(f"{k} {100 * v:.2f} %" if math.isfinite(v) else f"{k} —" for k, v in d.velocity_thd.items())
    bx.set_title(f"Velocity over the last {periods:g} periods\n(THD: {thd})", fontsize=9)
    bx.legend(fontsize=8)
    bx.grid(True, alpha=0.3)
    s = d.settling
    if s is not None and s.window_start_s.size:
        centre = s.window_start_s + 0.5 * WINDOW_PERIODS / d.fundamental_hz
        for k in range(min(3, s.amplitude["mold"].shape[1])):
            cx.semilogy(centre, 1e3 * s.amplitude["mold"][:, k], label=f"mold, order {k + 1}")
    cx.axvspan(d.record_s[0], d.span_s[0], color="0.85", label="left out" if d.span_s[0] > d.record_s[0] else None)
    cx.axvline(d.span_s[0], color="k", lw=0.8)
    cx.set_xlim(d.record_s)
    cx.set_xlabel("time [s] (window centres)")
    cx.set_ylabel("amplitude [mm]" + (" (from the acceleration)" if d.mold_from == "acceleration" else ""))
    how = {"given": "given by --start/--end", "settled": f"the first {d.transient_s:.2f} s are the start-up "
           "transient", "whole": "the whole recording"}[d.span_from]
    cx.set_title(f"Harmonics in sliding windows; analysed {d.span_s[0]:.2f}–{d.span_s[1]:.2f} s:\n{how}", fontsize=9)
    if cx.get_legend_handles_labels()[0]:
        cx.legend(fontsize=8)
    cx.grid(True, which="both", alpha=0.3)
    return fig
