"""Figures of a diagnosis of measured data: mold/piston amplification per
harmonic and the differentiated velocities."""

from __future__ import annotations

from moldosc.analysis.diagnosis import RESONANCE_FACTOR, Diagnosis
from moldosc.plotting.beam import plt

__all__ = ["diagnosis_plot"]


def diagnosis_plot(d: Diagnosis, periods: float = 3):
    """Left: |X_m/X_p| per harmonic, resonant ones highlighted. Right: the
    Savitzky–Golay velocities over the last ``periods`` periods."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    orders = [k for k, _, _ in d.amplification]
    ratios = [r for _, _, r in d.amplification]
    colors = ["C3" if k in d.resonant_orders else "C0" for k in orders]
    ax.bar([f"{k}\n{f:.2f} Hz" for k, f, _ in d.amplification], ratios, color=colors)
    ax.axhline(RESONANCE_FACTOR * ratios[0], color="0.4", ls="--", lw=1,
               label=f"{RESONANCE_FACTOR:g} × the fundamental's ratio")
    ax.set_yscale("log")
    ax.set_ylabel("mold / piston amplitude")
    ax.set_title(f"Amplification per harmonic (f₀ = {d.fundamental_hz:.4f} Hz; red: resonance excited)", fontsize=10)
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
    thd = ", ".join(f"{k} {100 * v:.2f} %" for k, v in d.velocity_thd.items())
    bx.set_title(f"Velocity over the last {periods:g} periods (THD: {thd})", fontsize=10)
    bx.legend(fontsize=8)
    bx.grid(True, alpha=0.3)
    return fig
