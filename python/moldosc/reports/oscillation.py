"""The reproduce report of an oscillation case: the plant under P control and
under P + internal-model filter, what a plant engineer looks at (positions,
mold velocity against the strand, spectra), then the beam analyses."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from moldosc.analysis.harmonics import spectrum
from moldosc.analysis.summary import OscillationSummary
from moldosc.case import FilterCase, run_filter_case
from moldosc.config import PlantConfig
from moldosc.io import write_json, write_text
from moldosc.plotting import mold_velocity_plot, positions_plot, save_figure, spectra_plot
from moldosc.reports.beam import REPORT_CELLS, beam_sections
from moldosc.reports.markdown import Report, table
from moldosc.simulate import SimulationResult

__all__ = ["case_report"]

#: Whole periods of the spectra in the figures (finer than the summary's 10).
SPECTRUM_PERIODS = 20


def _mm(metres: float) -> str:
    return f"{1e3 * metres:.4g}"


def _harmonic_rows(p: OscillationSummary, f: OscillationSummary) -> list[list[str]]:
    rows = []
    pairs = zip(p.piston.position.harmonics, p.mold.position.harmonics,
                f.piston.position.harmonics, f.mold.position.harmonics)
    for hp, hm, fp, fm in pairs:
        rows.append([
            str(hp.order), f"{hp.frequency_hz:.2f}",
            _mm(hp.amplitude), _mm(hm.amplitude), f"{hm.amplitude / hp.amplitude:.2f}",
            _mm(fp.amplitude), _mm(fm.amplitude),
            f"{hp.amplitude / fp.amplitude:.3g}", f"{hm.amplitude / fm.amplitude:.3g}",
        ])
    return rows


def _metric_rows(p: OscillationSummary, f: OscillationSummary) -> list[list[str]]:
    a, b = p.casting.to_dict(), f.casting.to_dict()
    ms = [("negative strip time t_N [ms] (mean)", "negative_strip_time_s"),
          ("t_N spread, max − min over cycles [ms]", "negative_strip_time_spread_s"),
          ("t_N standard deviation [ms]", "negative_strip_time_std_s"),
          ("positive strip time t_P [ms]", "positive_strip_time_s")]
    rows = [[name, f"{1e3 * a[k]:.3f}", f"{1e3 * b[k]:.3f}"] for name, k in ms]
    rows.append(["negative strip ratio t_N·f", f"{a['negative_strip_ratio']:.4f}", f"{b['negative_strip_ratio']:.4f}"])
    rows.append(["mark pitch v_c/f [mm]", f"{1e3 * a['mark_pitch_m']:.4f}", f"{1e3 * b['mark_pitch_m']:.4f}"])
    rows.append(["cycles with a split negative strip", f"{a['split_cycles']} of {a['cycles']}",
                 f"{b['split_cycles']} of {b['cycles']}"])
    for name, s in (("THD of mold position [%]", "thd_position"), ("THD of mold velocity [%]", "thd_velocity")):
        rows.append([name, f"{100 * getattr(p.mold.position if s == 'thd_position' else p.mold.velocity, 'thd'):.3f}",
                     f"{100 * getattr(f.mold.position if s == 'thd_position' else f.mold.velocity, 'thd'):.3f}"])
    return rows


def _run_rows(runs: list[tuple[str, SimulationResult]]) -> list[list[str]]:
    return [[label, f"{r.duration_s:.3f}", f"{r.wall_s:.3g}", f"{r.duration_s / r.wall_s:.4g}",
             f"{r.integrator} (order {r.integrator_order})", str(r.substeps)] for label, r in runs]


def case_report(plant: PlantConfig, out_dir: str | Path, cells: tuple[int, ...] = REPORT_CELLS,
                case: FilterCase | None = None) -> Report:
    """Simulate ``plant`` with and without its filters and write the report.

    The filter settings, reference and rate come from ``plant.operation``;
    the mold mass is matched first if ``operation.match_resonance`` is set.
    Pass ``case`` to report runs already made by :func:`run_filter_case`.
    """
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    op = plant.operation
    if case is None:
        case = run_filter_case(plant)
    matched, matching, plain, filtered = case.matched, case.matching, case.plain, case.filtered
    s_p, s_f, tracking = case.plain_summary, case.filtered_summary, case.tracking
    f0, vc = op.reference_frequency, op.casting_speed
    label_p, label_f = "P control", "P + internal-model filter"
    runs = [(label_p, plain), (label_f, filtered)]

    save_figure(positions_plot([(label_p, plain.signals), (label_f, filtered.signals)], f0), out / "positions.png")
    save_figure(mold_velocity_plot([(label_p, plain.signals, s_p.casting), (label_f, filtered.signals, s_f.casting)],
                                   f0), out / "mold_velocity.png")
    fmax = 8.5 * f0
    focus = op.imc_frequencies[0]
    zoom = (float(round(focus - 1.0)), float(round(focus + 1.0)))
    zoom_grid = np.linspace(*zoom, 801)
    spectra = {}
    for label, r in runs:
        for sig in ("piston", "mold"):
            t, x = r.signals["time"], r.signals[sig]
            spectra[label, sig] = (spectrum(t, x, f0, periods=SPECTRUM_PERIODS, fmax_hz=fmax, points_per_bin=1),
                                   spectrum(t, x, f0, periods=SPECTRUM_PERIODS, frequency_hz=zoom_grid))
    marks = tuple(op.imc_frequencies)
    panels = [(f"{sig} position", [(label, spectra[label, sig][0]) for label, _ in runs]) for sig in ("piston", "mold")]
    save_figure(spectra_plot(panels, f"Amplitude spectra, last {SPECTRUM_PERIODS} periods (Hann window)",
                             marks_hz=marks), out / "spectra.png")
    panels = [(f"{sig} position, zoom", [(label, spectra[label, sig][1]) for label, _ in runs]) for sig in ("piston", "mold")]
    save_figure(spectra_plot(panels, f"Zoom {zoom[0]:g}–{zoom[1]:g} Hz", log=False, marks_hz=marks),
                out / "spectra_zoom.png")

    beam_md, beam_summary = beam_sections(plant, out, cells)

    h = focus / f0
    order = round(h) if abs(h - round(h)) < 1e-6 else None
    md = [f"# moldosc — {plant.name}: resonance excitation and the internal-model filter", "", plant.description, ""]
    md += ["## The case", ""]
    freqs = ", ".join(f"{f:g}" for f in op.imc_frequencies)
    md += [
        f"- Reference `r = {1e3 * op.reference_amplitude:g} mm · sin(2π·{f0:g} Hz·t)`, P gain K = {op.gain:g}, "
        f"controller sampled at {op.control_rate:g} Hz with a zero-order hold ({op.timing}).",
        f"- Filter: ζ = {op.imc_zeta:g}, ω = 2π·{freqs} Hz (pre-warped Tustin resonator: exact notch at ω).",
        f"- Beam `{matched.discretization.model}` n = {matched.discretization.n}; "
        + (f"mold mass matched to **{matching.value:.4f} kg** so the model resonates at {matching.achieved:.6f} Hz "
           f"(target {matching.target:g} Hz, the sources' procedure)." if matching else "mold mass as in the preset."),
        f"- Start at the computed static equilibrium; {plain.duration_s:.2f} s simulated (6 time constants of "
        "the slowest excited beam mode + 20 periods); the summary is over the last 10 whole periods.",
        f"- Positions are the model's (up positive). The lever reverses the motion, so plots draw the mold as `−x_m`.",
        "",
    ]
    md += ["## What the simulation shows", ""]
    if order is not None:
        hp, hm = s_p.piston.position.harmonic(order), s_p.mold.position.harmonic(order)
        fp, fm = s_f.piston.position.harmonic(order), s_f.mold.position.harmonic(order)
        md += [
            f"- Under P control the piston's {hp.frequency_hz:g} Hz component is **{_mm(hp.amplitude)} mm** "
            f"({100 * hp.amplitude / s_p.piston.position.amplitude(1):.2f} % of its stroke amplitude, invisible in a "
            f"time plot) and the mold's is **{_mm(hm.amplitude)} mm**: amplified "
            f"**{hm.amplitude / hp.amplitude:.1f}×** by the beam's resonance.",
            f"- With the filter the piston's component drops to {_mm(fp.amplitude)} mm "
            f"({hp.amplitude / fp.amplitude:.3g}× less) and the mold's to {_mm(fm.amplitude)} mm "
            f"({hm.amplitude / fm.amplitude:.3g}× less); what is left at the mold is the free decay of the "
            "beam mode the start excited.",
        ]
    t = tracking.to_dict()
    md += [
        f"- Tracking at {f0:g} Hz: the filter changes the piston's fundamental by {100 * t['amplitude_change']:+.2f} % "
        f"in amplitude and {t['phase_shift_deg']:+.2f}° in phase; the linear prediction from the P loop's measured "
        f"`T(j·2π·{f0:g})` = {tracking.t_p.real:.4f} {tracking.t_p.imag:+.4f}j and the filter's `1/(1 − F_d)` gives "
        f"{100 * t['amplitude_change_predicted']:+.2f} % and {t['phase_shift_predicted_deg']:+.2f}°.",
        f"- Mold velocity THD: {100 * s_p.mold.velocity.thd:.2f} % → {100 * s_f.mold.velocity.thd:.2f} %; negative "
        f"strip time {1e3 * s_p.casting.negative_strip_time:.2f} ms → {1e3 * s_f.casting.negative_strip_time:.2f} ms "
        f"at v_c = {60 * vc:g} m/min.",
        f"- Settled (harmonics changed < 1 % between the last two 10-period windows): P {'yes' if s_p.settled else 'no'}, "
        f"filter {'yes' if s_f.settled else 'no'}.",
        "",
    ]
    md += ["## Harmonics (last 10 periods)", ""]
    md.append(table(["order", "f [Hz]", "piston P [mm]", "mold P [mm]", "mold/piston P", "piston filter [mm]",
                     "mold filter [mm]", "piston reduction", "mold reduction"], _harmonic_rows(s_p, s_f)))
    md += ["", "## Positions", "", "![positions](positions.png)", "",
           "## Mold velocity and negative strip", "", "![mold velocity](mold_velocity.png)", ""]
    md.append(table(["casting metric", label_p, label_f], _metric_rows(s_p, s_f)))
    md += ["", "## Spectra", "", "![spectra](spectra.png)", "", "![zoomed spectra](spectra_zoom.png)", ""]
    md += ["## Runs", ""]
    md.append(table(["run", "simulated [s]", "wall [s]", "× real time", "integrator", "substeps per sample"],
                    _run_rows(runs)))
    md += ["", "# Beam analyses", "", *beam_md]
    md.append(f"Written by `moldosc reproduce {plant.name}` in {time.perf_counter() - started:.1f} s.")

    summary = {
        "case": plant.name,
        "matching": matching.to_dict() if matching else None,
        "p": s_p.to_dict(),
        "imc": s_f.to_dict(),
        "fundamental_tracking": t,
        "runs": {"p": plain.metadata() | {"config": None}, "imc": filtered.metadata() | {"config": None}},
        "config": plain.metadata()["config"],
        "beam": beam_summary,
    }
    write_json(out / "summary.json", summary)
    return Report(out, write_text(out / "report.md", "\n".join(md) + "\n"), summary)
