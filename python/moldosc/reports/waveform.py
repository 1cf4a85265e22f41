"""The reproduce report of a non-sinusoidal case: the intended waveform, every
controller's mold against it (waveform error, strip times, velocities), the
mold-tracking law's design, its model put wrong and its frequency scheduled."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.analysis.casting import CastingMetrics, skewed_negative_strip_time
from moldosc.analysis.harmonics import spectrum, whole_period_window
from moldosc.analysis.waveform import intended_casting, intended_mold
from moldosc.config import PlantConfig, WaveformConfig
from moldosc.io import write_json, write_text
from moldosc.plotting import (
    cycle_error_plot,
    error_harmonics_plot,
    mold_period_plot,
    save_figure,
    spectra_plot,
    waveform_shapes_plot,
)
from moldosc.progress import ProgressReport, silent
from moldosc.reports.markdown import Report, table
from moldosc.waveform_case import MODEL_ERROR, WaveformCase, WaveformRun, largest_cycle_error, run_waveform_case

__all__ = ["waveform_report"]

#: Whole periods of the spectra in the figures.
SPECTRUM_PERIODS = 20

#: The targets of SPEC §7's issue for the mold-referenced law.
TARGET_RMS = 0.005
TARGET_T_N = 0.01


def _pct(x: float) -> str:
    return f"{100 * x:.3f}"


def _metric_cells(c: CastingMetrics, intended: CastingMetrics) -> list[str]:
    t_n = c.negative_strip_time
    return [f"{1e3 * t_n:.2f} ({100 * (t_n / intended.negative_strip_time - 1):+.2f} %)",
            f"{1e3 * c.positive_strip_time:.2f}", f"{c.negative_strip_ratio:.4f}",
            f"{1e3 * c.negative_strip_distance:.3f}", f"{1e3 * c.peak_up_velocity:.1f}",
            f"{1e3 * c.peak_down_velocity:.1f}", f"{c.intervals_per_cycle.max()}"]


def _rows(runs: list[WaveformRun], intended: CastingMetrics) -> list[list[str]]:
    rows = [["intended", "0", "0", *_metric_cells(intended, intended), "—", "—"]]
    for r in runs:
        if r.summary is None or r.summary.waveform_error is None:
            rows.append([r.label, "—", "—", *["—"] * 7, f"no result: {r.stopped}", "—"])
            continue
        s, w = r.summary, r.summary.waveform_error
        mold2 = s.mold.position.amplitude(2) if len(s.mold.position.harmonics) > 1 else math.nan
        rows.append([r.label, _pct(w.rms), _pct(w.peak), *_metric_cells(s.casting, intended), f"{1e3 * mold2:.3f}",
                     "yes" if s.settled else "NO"])
    return rows


HEADER = ["controller", "mold waveform error RMS [% of stroke]", "max [% of stroke]", "t_N [ms] (vs intended)",
          "t_P [ms]", "negative strip ratio", "negative-strip distance [mm]", "peak up [mm/s]", "peak down [mm/s]",
          "strip intervals per cycle", "mold 2nd harmonic [mm]", "settled"]


def _period(run: WaveformRun, case: WaveformCase) -> tuple:
    """The last whole period of a run and the intended motion on the same samples."""
    assert run.result is not None and run.summary is not None
    op = case.matched.operation
    s, f0 = run.result.signals, op.reference_frequency
    # The last whole period that starts at the intended bottom dead centre: up-stroke, then the down-stroke
    # with its negative strip whole.
    two = whole_period_window(s["time"], f0, 2, None)
    _, v_two = intended_mold(op.waveform, op.reference_amplitude, case.lever, f0, s["time"][two])
    first = np.flatnonzero(two)[int(np.argmax((v_two[:-1] < 0) & (v_two[1:] >= 0))) + 1]
    sel = slice(first, first + round(1.0 / (f0 * float(s["time"][1] - s["time"][0]))))
    t = s["time"][sel]
    x_int, v_int = intended_mold(op.waveform, op.reference_amplitude, case.lever, f0, t)
    return (run.label, t, s["mold"][sel], s["mold_velocity"][sel], x_int - x_int.mean(), v_int,
            run.summary.casting)


def _design_rows(run: WaveformRun) -> list[list[str]]:
    if run.design is None:
        return []
    return [[f"{st.frequency_hz:g}", f"{st.check.best.real:.4f} {st.check.best.imag:+.4f}j", f"{st.phase_deg:.1f}",
             f"{st.pole_max.real:+.3f} {st.pole_max.imag:+.2f}j"] for st in run.design.stages]


def waveform_report(plant: PlantConfig, out_dir: str | Path, case: WaveformCase | None = None,
                    progress: ProgressReport = silent) -> Report:
    """Run the non-sinusoidal case of ``plant`` (or report ``case``) and write the report."""
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if case is None:
        progress(0.0, "designs and runs of every controller")
        case = run_waveform_case(plant)
    progress(0.7, "figures")
    op = case.matched.operation
    f0, vc, amp = op.reference_frequency, op.casting_speed, op.reference_amplitude
    stroke = 2 * amp * abs(case.lever)
    intended = intended_casting(op.waveform, amp, case.lever, f0, vc)
    tracking = case.tracking

    shown = [r for r in case.runs if r.result is not None and r.key in ("p", "imc", "mold_tracking")]
    save_figure(mold_period_plot([_period(r, case) for r in shown], vc), out / "mold_period.png")
    errors = [(r.label, r.summary.waveform_error) for r in case.runs + case.model_error
              if r.summary is not None and r.summary.waveform_error is not None]
    save_figure(error_harmonics_plot(errors), out / "error_harmonics.png")
    panels = []
    for sig in ("piston", "mold"):
        lines = []
        for r in shown:
            assert r.result is not None
            t = r.result.signals["time"]
            lines.append((r.label, spectrum(t, r.result.signals[sig], f0, periods=SPECTRUM_PERIODS,
                                            fmax_hz=8.5 * f0, points_per_bin=1)))
        panels.append((f"{sig} position", lines))
    marks = tuple(k * f0 for k in range(1, op.tracking_orders + 1))
    save_figure(spectra_plot(panels, f"Amplitude spectra, last {SPECTRUM_PERIODS} periods (Hann window); dotted: "
                             f"the orders 1–{op.tracking_orders} the law tracks", marks_hz=marks),
                out / "spectra.png")
    period = np.arange(2000) / (2000 * f0)
    shapes = []
    sinusoid = WaveformConfig()
    for label, waveform in (("sinusoid", sinusoid), (f"{op.waveform.kind} (this case)", op.waveform)):
        x, v = intended_mold(waveform, amp, case.lever, f0, period)
        shapes.append((label, x, v))
    save_figure(waveform_shapes_plot(shapes, f0, vc), out / "waveforms.png")
    if case.schedule_errors is not None:
        save_figure(cycle_error_plot(case.schedule_errors, case.scheduled.label, case.schedule),
                    out / "scheduling.png")

    harmonics = np.abs(_core.waveform_harmonics(json.dumps(op.waveform.to_spec()), 8))[1:]
    md = [f"# moldosc — {plant.name}: non-sinusoidal oscillation, the mold follows the intended waveform", "",
          plant.description, "", "## The case", ""]
    alpha = op.waveform.alpha if op.waveform.kind == "skewed" else None
    shape = op.waveform.kind if alpha is None else (
        f"skewed, modification ratio α = {alpha:g} (the mold rises for T(1+α)/2 = {1e3 * (1 + alpha) / (2 * f0):.1f} "
        f"ms and falls for T(1−α)/2 = {1e3 * (1 - alpha) / (2 * f0):.1f} ms)")
    closed = "" if alpha is None else (f" (closed form `(1−α)/(πf)·arccos(v_c(1−α)/(πsf))` = "
                                       f"{1e3 * skewed_negative_strip_time(stroke, f0, vc, alpha):.3f} ms)")
    md += [
        f"- Reference `r = {1e3 * amp:g} mm · w(2π·{f0:g} Hz·t)`, waveform {shape}; casting speed "
        f"{60 * vc:g} m/min.",
        f"- The intended mold motion is the lever's image of the reference, `H(0)(r − r̄)` with `H(0)` = "
        f"{case.lever:.6f} from the beam model: a mold stroke of {1e3 * stroke:.3f} mm.",
        "- The waveform's harmonics, |P_k| over the largest: "
        + ", ".join(f"{k}: {h / harmonics.max():.4f}" for k, h in enumerate(harmonics, start=1)) + ".",
        f"- Intended negative strip time {1e3 * intended.negative_strip_time:.3f} ms{closed}; a sinusoid of the "
        f"same stroke has {1e3 * intended_casting(sinusoid, amp, case.lever, f0, vc).negative_strip_time:.3f} ms.",
        f"- Beam `{case.matched.discretization.model}` n = {case.matched.discretization.n}"
        + (f", mold mass matched to {case.matching.value:.4f} kg ({case.matching.achieved:.6f} Hz)."
           if case.matching else "."),
        f"- Mold-referenced tracking: internal models at the orders 1 … {op.tracking_orders} (ζ = {op.imc_zeta:g}, "
        f"{op.imc_topology} topology), the piston reference corrected through the beam model's response at each "
        "order, and, with the mold measured, the correction learnt "
        + (f"at μ = {op.tracking_adaptation_rate:g} 1/s from a response estimate at λ = "
           f"{op.tracking_estimation_rate:g} 1/s" if op.tracking_adaptation_rate is not None
           else "(not here: operation.tracking_adaptation_rate = false, the mold is not measured)")
        + " (docs/waveforms.md).",
        f"- Each run: {_simulated(case):.2f} s simulated from the static equilibrium; metrics over the last 10 "
        "whole periods; `settled`: the harmonics changed by less than 1 % between the last two 10-period windows.",
        "",
        "## The controllers side by side", "",
        table(HEADER, _rows(case.runs, intended)), "",
    ]
    md += _verdict(case, intended)
    md += ["", "![mold over a period](mold_period.png)", "", "![error harmonics](error_harmonics.png)", "",
           "![spectra](spectra.png)", "",
           "## The mold-tracking law's model put wrong", "",
           f"Both mold-referenced laws designed on the model, run on the plant with its mold mass × {MODEL_ERROR:g}:",
           "",
           table(HEADER, _rows(case.model_error, intended)), ""]
    md += _scheduling_section(case)
    md += ["## Design of the mold-tracking law", ""]
    if tracking.design is not None:
        md += [table(["filter [Hz]", "T of its loop", "phase φ [°]",
                      "least damped exact pole with the filters so far (largest Re) [1/s]"],
                     _design_rows(tracking)), ""]
        md += ["Exact closed-loop poles of the whole loop, the learning from the mold included "
               "(linearised about the converged orbit): "
               + "; ".join(f"{f:.4g} Hz: least damped {p.real:+.3f} {p.imag:+.2f}j 1/s" for f, p in
                           tracking.design.tracking_poles) + ".", ""]
    md += ["## The waveforms", "", "![waveforms](waveforms.png)", "", "## Runs", ""]
    for r in case.runs + [case.scheduled]:
        if r.result is not None:
            r.result.spec.write(out / f"spec-{r.key}.json")
    md += ["Each run's specification is `spec-KEY.json` beside this report: `moldosc simulate --spec FILE` re-runs "
           "it bit for bit. The model-error runs are those of `spec-mold_tracking_model.json` and "
           f"`spec-mold_tracking.json` with `plant.beam.mold_mass` × {MODEL_ERROR:g} (their law keeps the model's "
           "beam response, so their configuration is no longer the plant's).", "",
           f"Written by `moldosc reproduce {plant.name}` in {time.perf_counter() - started:.1f} s."]
    summary = {
        "case": plant.name,
        "lever": case.lever,
        "intended_casting": intended.to_dict(),
        "runs": {r.key: r.to_dict() for r in case.runs + case.model_error + [case.scheduled]},
        "schedule": case.schedule,
        "schedule_largest_cycle_rms": (largest_cycle_error(case.schedule_errors, case.schedule[1][0])
                                       if case.schedule_errors is not None else None),
    }
    write_json(out / "summary.json", summary)
    return Report(out, write_text(out / "report.md", "\n".join(md) + "\n"), summary)


def _simulated(case: WaveformCase) -> float:
    """Seconds each run simulated (the runs that ran share the duration)."""
    return next((r.result.duration_s for r in case.runs if r.result is not None), math.nan)


def _verdict(case: WaveformCase, intended: CastingMetrics) -> list[str]:
    by_key = {r.key: r for r in case.runs}
    lines = []
    track, p = case.tracking, by_key["p"]
    if track.summary is None or track.summary.waveform_error is None:
        lines.append(f"- {track.label}: the targets are not assessed: {track.stopped}")
    else:
        w, t_n = track.summary.waveform_error, track.summary.casting.negative_strip_time
        off = t_n / intended.negative_strip_time - 1
        lines.append(f"- {track.label}: waveform error {_pct(w.rms)} % of the stroke RMS "
                     f"(target ≤ {100 * TARGET_RMS:g} %: {'met' if w.rms <= TARGET_RMS else 'missed'}), t_N "
                     f"{100 * off:+.2f} % from intended (target within {100 * TARGET_T_N:g} %: "
                     f"{'met' if abs(off) <= TARGET_T_N else 'missed'}).")
        if p.summary is not None and p.summary.waveform_error is not None:
            lines.append(f"- Against P control: {_pct(p.summary.waveform_error.rms)} % RMS, "
                         f"{p.summary.waveform_error.rms / max(w.rms, 1e-300):.0f}× the mold-referenced error.")
    for key, why in (("imc", "its internal models sit on the error r − x_p, so at their frequencies the piston "
                             "follows the waveform's intended harmonics exactly, which the beam then amplifies"),
                     ("piston_tracking", "the piston follows every intended order exactly, and the beam amplifies "
                                         "the orders near its resonance")):
        r = by_key[key]
        if r.summary is None:
            lines.append(f"- {r.label}: {r.stopped}")
        else:
            lines.append(f"- {r.label}: {why} (mold 2nd harmonic {1e3 * r.summary.mold.position.amplitude(2):.3f} "
                         f"mm against the intended {1e3 * abs(case.lever) * intended_harmonic(case, 2):.3f} mm).")
    return lines


def intended_harmonic(case: WaveformCase, order: int) -> float:
    """``|P_k|`` of the reference [m]."""
    op = case.matched.operation
    return float(abs(_core.waveform_harmonics(json.dumps(op.waveform.to_spec()), order)[order])
                 * op.reference_amplitude)


def _scheduling_section(case: WaveformCase) -> list[str]:
    if case.schedule_errors is None:
        return ["## Frequency scheduling", "", f"No result: {case.scheduled.stopped}", ""]
    hold = case.schedule[1][0]
    worst = largest_cycle_error(case.schedule_errors, hold)
    return ["## Frequency scheduling", "",
            f"{case.scheduled.label}, from t = {hold:.1f} s (schedule "
            + ", ".join(f"({t:.2f} s, {f:.4g} Hz)" for t, f in case.schedule) + "): the largest per-cycle RMS "
            f"waveform error from the start of the ramp on is {_pct(worst)} % of the stroke; internal models, "
            "correction and estimate follow the reference's phase, and the beam model's response is tabulated over "
            "the schedule's frequencies.", "", "![scheduling](scheduling.png)", ""]
