"""Figures of sweeps and robustness studies, from their tables (plain mappings and arrays).

The plots know columns, not the sweep machinery: ``curves_plot`` draws metrics
against one varied key (1-D grids), ``heatmap_plot`` one metric over two keys
(2-D grids), ``histograms_plot`` the distribution of metrics over samples;
``bands_plot`` and ``tradeoff_plot`` draw a robustness study's bands and its
ζ trade-off.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["bands_plot", "curves_plot", "heatmap_plot", "histograms_plot", "tradeoff_plot"]


def _ok(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.asarray(columns["status"]) == "ok"


def curves_plot(columns: Mapping[str, np.ndarray], key: str, metrics: Sequence[tuple[str, str]], title: str = ""):
    """Each metric ``(column, unit)`` against ``key``, one panel each; samples that did not finish are marked."""
    x = np.asarray(columns[key], float)
    ok = _ok(columns)
    fig, axes = plt.subplots(len(metrics), 1, sharex=True, figsize=(8, 2.2 * len(metrics) + 0.6),
                             constrained_layout=True, squeeze=False)
    for ax, (name, unit) in zip(axes[:, 0], metrics):
        y = np.asarray(columns[name], float)
        order = np.argsort(x)
        ax.plot(x[order][ok[order]], y[order][ok[order]], "o-", ms=3)
        if (~ok).any():
            for xb in x[~ok]:
                ax.axvline(xb, color="tab:red", alpha=0.3, lw=3)
        ax.set_ylabel(f"{name} [{unit}]" if unit not in ("", "1") else name, fontsize=8)
        ax.grid(True, alpha=0.3)
        if name == "pole_max_real":
            ax.axhline(0.0, color="k", lw=0.8)
    axes[-1, 0].set_xlabel(key)
    axes[0, 0].set_title(title + ("  (red: not ok)" if (~ok).any() else ""))
    return fig


def heatmap_plot(columns: Mapping[str, np.ndarray], keys: tuple[str, str], metric: tuple[str, str], title: str = ""):
    """``metric`` over the grid of two keys (cells of samples that did not finish are left blank)."""
    kx, ky = keys
    x, y = np.asarray(columns[kx], float), np.asarray(columns[ky], float)
    xs, ys = np.unique(x), np.unique(y)
    grid = np.full((len(ys), len(xs)), np.nan)
    values = np.where(_ok(columns), np.asarray(columns[metric[0]], float), np.nan)
    grid[np.searchsorted(ys, y), np.searchsorted(xs, x)] = values
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    mesh = ax.pcolormesh(_edges(xs), _edges(ys), grid, shading="flat",
                         cmap="RdBu_r" if metric[0] == "pole_max_real" else "viridis")
    if metric[0] == "pole_max_real" and np.isfinite(grid).any():
        limit = np.nanmax(np.abs(grid))
        mesh.set_clim(-limit, limit)
        if np.nanmin(grid) < 0 < np.nanmax(grid):
            ax.contour(xs, ys, grid, levels=[0.0], colors="k", linewidths=1.2)
    fig.colorbar(mesh, ax=ax, label=f"{metric[0]} [{metric[1]}]")
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_title(title)
    return fig


def _edges(centres: np.ndarray) -> np.ndarray:
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def histograms_plot(columns: Mapping[str, np.ndarray], metrics: Sequence[tuple[str, str]], title: str = ""):
    """The distribution of each metric over the samples that finished."""
    ok = _ok(columns)
    count = len(metrics)
    cols = min(3, count)
    rows = math.ceil(count / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows + 0.5), constrained_layout=True,
                             squeeze=False)
    for ax, (name, unit) in zip(axes.ravel(), metrics):
        values = np.asarray(columns[name], float)[ok]
        values = values[np.isfinite(values)]
        ax.hist(values, bins=min(40, max(5, int(np.sqrt(values.size)))), color="tab:blue", alpha=0.8)
        ax.set_xlabel(f"{name} [{unit}]" if unit not in ("", "1") else name, fontsize=8)
        ax.grid(True, alpha=0.3)
        if name == "pole_max_real":
            ax.axvline(0.0, color="k", lw=0.8)
    for ax in axes.ravel()[count:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig


def bands_plot(by_zeta: Sequence[Mapping[str, Any]], nominal: Mapping[str, float],
               ranges: Mapping[str, tuple[float, float]], title: str = ""):
    """Per varied quantity (relative to nominal, %), per ζ: the studied range, the stable band (light) and the
    band where the harmonic is removed (dark)."""
    keys = list(ranges)
    zetas = [z for z in by_zeta if "bounds" in z]
    fig, ax = plt.subplots(figsize=(9, 0.9 + 0.45 * len(keys) * max(1, len(zetas))), constrained_layout=True)
    colours = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, max(1, len(zetas))))
    labels, positions = [], []
    row = 0.0
    for key in keys:
        rel = lambda v, key=key: 100.0 * (v / nominal[key] - 1.0) if v is not None else math.nan  # noqa: E731
        lo, hi = ranges[key]
        for colour, entry in zip(colours, zetas):
            b = entry["bounds"][key]
            ax.plot([rel(lo), rel(hi)], [row, row], color="0.8", lw=10, solid_capstyle="butt")
            if b["stable_low"] is not None:
                ax.plot([rel(b["stable_low"]), rel(b["stable_high"])], [row, row], color=colour, alpha=0.35, lw=10,
                        solid_capstyle="butt")
            if b["low"] is not None:
                ax.plot([rel(b["low"]), rel(b["high"])], [row, row], color=colour, lw=10, solid_capstyle="butt")
            labels.append(f"{key}  ζ = {entry['zeta']:g}")
            positions.append(row)
            row += 1
        row += 0.6
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(positions, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("change from nominal [%]  (grey: range studied; light: stable; dark: harmonic removed)")
    ax.grid(True, axis="x", alpha=0.3)
    ax.set_title(title)
    return fig


def tradeoff_plot(by_zeta: Sequence[Mapping[str, Any]], ranges: Mapping[str, tuple[float, float]], title: str = ""):
    """Against ζ: the share of each quantity's range where the harmonic is removed (hollow: the band reaches
    both ends of the range, so the range, not the design, limits it), and the nominal's convergence time t₁₀."""
    entries = sorted((z for z in by_zeta if "bounds" in z), key=lambda z: z["zeta"])
    zeta = [z["zeta"] for z in entries]
    fig, (ax_band, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6), constrained_layout=True)
    for key, (lo, hi) in ranges.items():
        bands = [z["bounds"][key] for z in entries]
        share = [100.0 * (b["high"] - b["low"]) / (hi - lo) if b["low"] is not None else math.nan for b in bands]
        (line,) = ax_band.plot(zeta, share, "-", label=key)
        for x, y, b in zip(zeta, share, bands):
            whole = b["limited_by"] == "range"
            ax_band.plot(x, y, "o", color=line.get_color(), mfc="white" if whole else line.get_color())
    ax_band.set_ylabel("share of the range where removed [%]")
    ax_band.legend(fontsize=7)
    ax_band.grid(True, alpha=0.3)
    ax_t.plot(zeta, [z["nominal"]["t10_s"] or math.nan for z in entries], "o-", color="tab:red")
    ax_t.set_ylabel("t10 at nominal [s]")
    ax_t.set_xlabel("filter damping ζ")
    ax_t.grid(True, alpha=0.3)
    ax_band.set_title(title)
    return fig
