"""The report of a sweep: what was varied, what happened to the samples, plots of the metrics."""

from __future__ import annotations

import json
from pathlib import Path

from moldosc.plotting.beam import save_figure
from moldosc.plotting.sweep import curves_plot, heatmap_plot, histograms_plot
from moldosc.reports.markdown import Report, table
from moldosc.sweeps.evaluate import METRICS
from moldosc.sweeps.sweep import SweepResult

__all__ = ["sweep_report"]

#: Metric columns a figure shows (the pole lists are a table's, not a plot's).
PLOTTED = ("pole_max_real", "resonance_hz", "mold_h2_m", "piston_h2_m", "mold_velocity_thd", "negative_strip_s")


def _plotted(result: SweepResult) -> list[tuple[str, str]]:
    available = {name: unit for m in result.spec.metrics for name, unit in METRICS[m][0]}
    return [(name, available[name]) for name in PLOTTED if name in available]


def sweep_report(result: SweepResult, out: str | Path) -> Report:
    """Write ``report.md``, ``summary.json`` and the figures of ``result`` into ``out``."""
    out = Path(out)
    frame = result.frame()
    columns = {name: frame[name].to_numpy() for name in frame.columns if name not in ("poles_real", "poles_imag")}
    space = result.spec.space
    metrics = _plotted(result)
    figures = []
    title = f"{result.spec.preset}: sweep of {', '.join(space.keys)}"
    if metrics and space.is_grid and len(space.keys) == 1:
        save_figure(curves_plot(columns, space.keys[0], metrics, title), out / "curves.png")
        figures.append(("curves.png", "Metrics against the swept key"))
    elif metrics and space.is_grid and len(space.keys) == 2:
        metric = metrics[0]
        save_figure(heatmap_plot(columns, (space.keys[0], space.keys[1]), metric, title), out / "heatmap.png")
        figures.append(("heatmap.png", f"{metric[0]} over the grid" + (" (black: the stability boundary)"
                                                                       if metric[0] == "pole_max_real" else "")))
    if metrics and (not space.is_grid or len(space.keys) > 2):
        save_figure(histograms_plot(columns, metrics, title), out / "histograms.png")
        figures.append(("histograms.png", "Distributions over the samples"))
    summary = result.to_dict()
    rows = [[s, str(n)] for s, n in result.counts.items()]
    failures = [(int(i), str(e)) for i, s, e in zip(columns["sample"], columns["status"], columns["error"])
                if s != "ok"][:20]
    text = [f"# Sweep of {result.spec.preset}", "",
            f"{len(result.table)} samples of {', '.join(space.keys)} "
            f"({'grid' if space.is_grid else f'{space.samples} {space.method} samples, seed {space.seed}'}), "
            f"controller {result.spec.controller}, filters designed "
            f"{'at nominal' if result.spec.design == 'nominal' else 'per sample'}, "
            f"{result.spec.duration_s:.3g} s per run. Table: `{result.path}`.", "",
            table(["status", "samples"], rows), ""]
    for name, caption in figures:
        text += [f"![{caption}]({name})", "", f"*{caption}.*", ""]
    if failures:
        text += ["## Samples that did not finish (first 20)", "",
                 table(["sample", "why"], [[str(i), e.replace("|", "/")] for i, e in failures]), ""]
    markdown = out / "report.md"
    markdown.write_text("\n".join(text))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return Report(out, markdown, summary)
