"""Figures of the beam analyses."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from moldosc.analysis.discretization import DiscretizationStudy  # noqa: E402
from moldosc.analysis.freqresp import FrequencyResponse  # noqa: E402
from moldosc.io import atomic_path  # noqa: E402

__all__ = ["discretization_plot", "frequency_response_plot", "save_figure"]


def frequency_response_plot(responses: list[FrequencyResponse], title: str = "", xlim=None):
    """Bode plot (magnitude, phase) of ``x_m/x_p`` for one or more models.

    Peaks are marked with their frequency and gain.
    """
    fig, (ax_mag, ax_ph) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), constrained_layout=True)
    for fr in responses:
        label = fr.model
        if fr.peaks:
            top = max(fr.peaks, key=lambda p: p.gain)
            label += f" (peak {top.frequency_hz:.3f} Hz, {top.gain:.1f})"
        (line,) = ax_mag.loglog(fr.frequency_hz, fr.magnitude, label=label)
        ax_ph.semilogx(fr.frequency_hz, fr.phase_deg, color=line.get_color())
        for p in fr.peaks:
            ax_mag.plot(p.frequency_hz, p.gain, "o", color=line.get_color(), ms=4)
    ax_mag.set_ylabel("|x_m / x_p|")
    ax_ph.set_ylabel("phase [deg] (180°: mold opposite)")
    ax_ph.set_xlabel("frequency [Hz]")
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which="both", alpha=0.3)
    if xlim:
        ax_mag.set_xlim(*xlim)
    ax_mag.legend(fontsize=8)
    ax_mag.set_title(title or "Mold / piston frequency response")
    return fig


def discretization_plot(studies: list[DiscretizationStudy], title: str = ""):
    """Resonance error and largest eigenvalue real part against ``n``."""
    fig, (ax_err, ax_re) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for st in studies:
        n = np.array([r.n for r in st.rows], dtype=float)
        err = np.abs([r.normalized_resonance - 1.0 for r in st.rows])
        (line,) = ax_err.loglog(n, err, "o-", label=st.model)
        stable = np.array([r.stable for r in st.rows])
        if (~stable).any():
            ax_err.loglog(n[~stable], err[~stable], "x", color="red", ms=10, mew=2)
        re = np.array([r.max_real_eig_per_s for r in st.rows])
        ax_re.semilogx(n, re, "o-", color=line.get_color(), label=st.model)
    if studies:
        st = studies[0]
        n = np.array([r.n for r in st.rows], dtype=float)
        err0 = abs(st.rows[0].normalized_resonance - 1.0)
        ax_err.loglog(n, err0 * (n[0] / n) ** 2, "k--", lw=0.8, label="slope −2")
    ax_err.set_xlabel("cells per half beam n")
    ax_err.set_ylabel("|f_res(n) / f_res(analytic) − 1|")
    ax_err.set_title("Resonance error (red x: unstable model)")
    ax_re.axhline(0.0, color="k", lw=0.8)
    ax_re.set_yscale("symlog", linthresh=1e-2)
    ax_re.set_xlabel("cells per half beam n")
    ax_re.set_ylabel("max Re λ [1/s]")
    ax_re.set_title("Largest real part of the eigenvalues")
    for ax in (ax_err, ax_re):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        if studies:
            ticks = [r.n for r in studies[0].rows]
            ax.set_xticks(ticks, [str(t) for t in ticks])
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` atomically (temporary file, then rename)."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
    return Path(path)
