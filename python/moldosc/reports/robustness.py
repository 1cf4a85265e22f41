"""The robustness study as a table (the command's output) and as a report with its figures."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from moldosc.analysis.summary import FOLLOWS_WELL
from moldosc.plotting.beam import save_figure
from moldosc.plotting.sweep import bands_plot, tradeoff_plot
from moldosc.reports.markdown import Report, table
from moldosc.sweeps.robustness import RobustnessResult

__all__ = ["robustness_report", "robustness_rows", "robustness_table"]

HEADER = ["ζ", "quantity", "nominal", "low", "high", "f_res low [Hz]", "f_res high [Hz]", "stable low", "stable high",
          "limited by"]


def _relative(value: float | None, nominal: float) -> str:
    if value is None:
        return "-"
    return f"{value:.4g} ({100 * (value / nominal - 1):+.1f} %)" if nominal else f"{value:.4g}"


def _hz(value: float | None) -> str:
    return f"{value:.3f}" if value is not None and math.isfinite(value) else "-"


def robustness_rows(result: RobustnessResult) -> list[list[str]]:
    """One row per ζ and quantity (a refused ζ: one row with the reason)."""
    rows = []
    for entry in result.by_zeta:
        if "refused" in entry:
            rows.append([f"{entry['zeta']:g}", "(design refused)", "", "", "", "", "", "", "", entry["refused"]])
            continue
        for key, b in entry["bounds"].items():
            n = result.nominal[key]
            rows.append([f"{entry['zeta']:g}", key, f"{n:.4g}", _relative(b["low"], n), _relative(b["high"], n),
                         _hz(b["resonance_hz_low"]), _hz(b["resonance_hz_high"]), _relative(b["stable_low"], n),
                         _relative(b["stable_high"], n), _limits(b)])
    return rows


def _limits(bound: dict[str, Any]) -> str:
    """Each side's cause with what was found there ("saturates" where the spool saturates at the bound)."""
    parts = []
    for side in ("low", "high"):
        cause = bound.get(f"{side}_limited_by")
        saturates = " (the spool saturates at the bound; the motion repeats)" if (
            bound.get(f"{side}_saturated") and cause != "saturated and not periodic") else ""
        following = bound.get(f"{side}_piston_following")
        if following is not None and following < FOLLOWS_WELL:
            saturates += f" (the piston makes {100 * following:.3g} % of the stroke asked at the bound)"
        if cause == "range":
            if saturates:
                parts.append(f"{side}: range{saturates}")
            continue
        parts.append(f"{side}: {cause}{saturates}: {bound.get(f'{side}_limit')}")
    return "; ".join(parts) or "range"


def _zeta_rows(result: RobustnessResult) -> list[list[str]]:
    rows = []
    for entry in result.by_zeta:
        if "refused" in entry:
            continue
        w = entry["worst_case"] or {}
        t10 = entry["nominal"]["t10_s"]
        rows.append([f"{entry['zeta']:g}", f"{entry['nominal']['pole_real']:+.3f}", f"{t10:.3g}" if t10 else "-",
                     f"{100 * entry['fraction_unstable']:.1f} %", f"{100 * entry['fraction_saturated']:.1f} %",
                     f"{100 * entry['fraction_not_removed']:.1f} %",
                     f"{_growth(w)} at {_changes(w.get('changes', {}), result)}"
                     f" (f_res {_hz(w.get('resonance_hz'))} Hz)"])
    return rows


def _growth(entry: dict[str, Any]) -> str:
    growth = entry.get("growth_real")
    if growth is None:
        # No linearisation describes a saturating loop (a confirming run's entry); other loops left their orbit.
        return "saturated" if entry.get("orbit") == "saturated" else "off orbit"
    return f"{growth:+.3g}"


def _changes(changes: dict[str, float], result: RobustnessResult) -> str:
    return ", ".join(f"{k.split('.')[-1]} {100 * (v / result.nominal[k] - 1):+.1f} %" for k, v in changes.items())


def _confirmation_rows(result: RobustnessResult) -> list[list[str]]:
    rows = []
    for entry in result.by_zeta:
        for c in entry.get("confirmations", []):
            for where in ("inside", "outside"):
                r: dict[str, Any] = c[where] or {}
                value = r.get("changes", {}).get(c["key"])
                rate = r.get("measured_rate")
                measured = {"stops": "the run stops", "unmeasured": "not measured",
                            "flat": f"neither ({rate:+.3g}, too near 0)" if rate is not None else "neither",
                            "decays": f"decays ({rate:+.3g})" if rate is not None else "decays (at rounding)",
                            "grows": f"grows ({rate:+.3g})" if rate is not None else "grows"}[c[f"{where}_measured"]]
                if r.get("saturated"):
                    measured += ", spool saturated"
                ratio = r.get("harmonic_ratio")
                expected = "decays" if where == "inside" else "grows or stops"
                rows.append([f"{entry['zeta']:g}", c["key"], c["side"], str(c.get("mechanism")), where,
                             f"{value:.5g}" if value is not None else "-", _growth(r), expected, measured,
                             f"{ratio:.3g}" if ratio is not None else "-",
                             "yes" if c["confirmed"] else "NO"])
    return rows


def robustness_table(result: RobustnessResult) -> str:
    """The study as text: the bands, the joint answer per ζ, the confirming simulations."""
    lines = [f"robustness of the filter design of {result.preset}: removed = stable and 10x down within "
             f"{result.within_s:.3g} s ({result.samples} joint samples, {result.wall_s:.1f} s on {result.engine})",
             "", table(HEADER, robustness_rows(result)), "",
             table(["ζ", "Re p nominal [1/s]", "t10 nominal [s]", "unstable", "saturates (periodic)", "not removed",
                    "worst growth [1/s]"], _zeta_rows(result)),
             "", "unstable: the motion does not settle (an unstable pole, a saturated run that does not repeat, or the "
                 "stroke left); saturates: the spool reaches its limit every period, judged by the nonlinear run "
                 "(it repeats: not unstable)."]
    confirmations = _confirmation_rows(result)
    if confirmations:
        from moldosc.sweeps.confirm import CONFIRMATION_RULE

        lines += ["", "nonlinear runs just inside and outside each stability bound (Re p: the linearised growth rate; "
                      "measured: the growth rate of the piston's departure from periodic motion, 1/s; ratio: mold "
                      f"harmonic with filters / under P at the end). A bound is {CONFIRMATION_RULE}:",
                  table(["ζ", "quantity", "side", "limited by", "where", "value", "Re p [1/s]", "expected",
                         "measured", "ratio", "confirmed"], confirmations)]
    return "\n".join(lines)


def robustness_report(result: RobustnessResult, out: str | Path) -> Report:
    """``report.md``, ``robustness.json`` and the two figures in ``out``."""
    out = Path(out)
    title = f"{result.preset}: filter design under plant variations"
    save_figure(bands_plot(result.by_zeta, result.nominal, result.ranges, title), out / "bands.png")
    save_figure(tradeoff_plot(result.by_zeta, result.ranges, title), out / "tradeoff.png")
    summary = result.to_dict()
    text = [f"# Robustness of the filter design: {result.preset}", "", robustness_table(result), "",
            "![bands](bands.png)", "", "*Per quantity and ζ: the range studied (grey), the band where the loop is "
            "stable (light) and where the harmonic is removed (dark).*", "", "![trade-off](tradeoff.png)", "",
            "*Against ζ: the share of each quantity's range where the harmonic is removed (hollow: the whole "
            "range), and the nominal's convergence time.*", ""]
    markdown = out / "report.md"
    markdown.write_text("\n".join(text))
    (out / "robustness.json").write_text(json.dumps(summary, indent=2, default=str))
    return Report(out, markdown, summary)
