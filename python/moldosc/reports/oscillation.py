"""The reproduce report of an oscillation case: the filter design with its
technical condition, the plant under P control, under P + internal-model
filters and with an internal model at the fundamental, what a plant engineer
looks at (positions, mold velocity against the strand, spectra), then the
beam analyses."""

from __future__ import annotations

import cmath
import math
import time
from pathlib import Path

import numpy as np

from moldosc.analysis.harmonics import spectrum
from moldosc.analysis.summary import OscillationSummary
from moldosc.case import CaseRun, FilterCase, run_filter_case
from moldosc.config import PlantConfig
from moldosc.design import FilterDesign
from moldosc.io import write_json, write_text
from moldosc.plotting import mold_velocity_plot, positions_plot, save_figure, scheduling_plot, spectra_plot
from moldosc.progress import ProgressReport, silent, within
from moldosc.reports.beam import REPORT_CELLS, beam_sections
from moldosc.reports.markdown import Report, table
from moldosc.scheduling import IGNORE_BEFORE_S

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
    rows.append(["negative-strip distance [mm]", f"{1e3 * a['negative_strip_distance_m']:.3f}",
                 f"{1e3 * b['negative_strip_distance_m']:.3f}"])
    rows.append(["peak mold speed up / down [mm/s]",
                 f"{1e3 * a['peak_up_velocity_m_s']:.1f} / {1e3 * a['peak_down_velocity_m_s']:.1f}",
                 f"{1e3 * b['peak_up_velocity_m_s']:.1f} / {1e3 * b['peak_down_velocity_m_s']:.1f}"])
    if p.waveform_error is not None and f.waveform_error is not None:
        rows.append(["mold waveform error against H(0)(r − r̄), RMS / max [% of stroke]",
                     f"{100 * p.waveform_error.rms:.3f} / {100 * p.waveform_error.peak:.3f}",
                     f"{100 * f.waveform_error.rms:.3f} / {100 * f.waveform_error.peak:.3f}"])
    for name, s in (("THD of mold position [%]", "thd_position"), ("THD of mold velocity [%]", "thd_velocity")):
        rows.append([name, f"{100 * (p.mold.position if s == 'thd_position' else p.mold.velocity).thd:.3f}",
                     f"{100 * (f.mold.position if s == 'thd_position' else f.mold.velocity).thd:.3f}"])
    return rows


def _run_rows(runs: list[CaseRun]) -> list[list[str]]:
    return [[r.label, f"{r.result.duration_s:.3f}", f"{r.result.wall_s:.3g}",
             f"{r.result.duration_s / r.result.wall_s:.4g}",
             f"{r.result.integrator} (order {r.result.integrator_order})", str(r.result.substeps)] for r in runs]


def _c(z: complex | None) -> str:
    return "–" if z is None else f"{z.real:.4f} {z.imag:+.4f}j"


def _design_rows(design: FilterDesign) -> list[list[str]]:
    rows = []
    for s in design.stages:
        c = s.check
        rows.append([f"{s.frequency_hz:g}", c.loop, _c(c.t_model), _c(c.t_sim), _c(c.t_rest),
                     "yes" if c.satisfied else "**no**", f"{s.phase_deg:.1f}", _c(s.root_shift),
                     _c(s.pole_near), f"{s.pole_max.real:+.3f}"])
    return rows


def _design_section(case: FilterCase) -> list[str]:
    d = case.design
    op = d.plant.operation
    md = ["## Filter design and the technical condition", ""]
    md += [
        "Each filter is checked against the loop that already holds the ones before it (product form, "
        "`u = K e Π 1/(1 − F_i)`). `T` = x_p/r of that loop at the filter frequency: *model* from the reduced "
        "plant's Jacobian averaged over one period of the running P loop's orbit (zero-order hold, exact "
        "discrete law); *sim* from two 10 µm probes added to the reference of the running P loop, carried "
        "through the earlier filters by loop algebra; *rest* from the linearisation at the static "
        "equilibrium, shown to say why it is not used (the valve's gain there is twice its gain on the "
        "stroke). The condition is `Re T > 0`. φ is the compensation phase (0: the sources' filter; "
        "modified topology: arg T), the estimate `−ζω e^{−jφ} T` the first-order pole shift, and the last "
        "two columns the exact closed-loop poles of the linearised loop with the filters up to this one.",
        "",
        table(["f [Hz]", "loop it joins", "T model", "T sim", "T rest", "Re T > 0", "φ [°]",
               "estimate −ζωe^{−jφ}T [1/s]", "exact pole near jω [1/s]", "max Re pole [1/s]"],
              _design_rows(d)),
        "",
    ]
    needs = [s.frequency_hz for s in d.stages if not s.check.satisfied]
    topology = ("modified topology (each filter rotated by arg T of the loop it joins)"
                if op.imc_topology == "modified" else "plain topology (the sources' filter)")
    md.append(f"- Topology: {topology}. " + (
        f"The condition fails at {', '.join(f'{f:g}' for f in needs)} Hz, so those filters need it."
        if needs else "The condition holds at every filter frequency, so the plain filter would be "
        "admissible too; the modified topology moves each pole by the largest amount ζω|T| its width allows."
        if op.imc_topology == "modified" else "The condition holds at every filter frequency."))
    grows = [s for s in d.stages[:-1] if s.pole_max.real >= 0]
    if grows:
        md.append("- Intermediate loops with a growing pole (the design is only stable complete): " + "; ".join(
            f"with the filters up to {s.frequency_hz:g} Hz, {_c(s.pole_max)} 1/s "
            f"({abs(s.pole_max.imag) / (2 * math.pi):.2f} Hz)" for s in grows) + ".")
    md.append("")
    return md


def _fundamental_rows(case: FilterCase) -> list[list[str]]:
    op = case.plant.operation
    reference = -1j * op.reference_amplitude
    rows = []
    for r in case.runs:
        s = r.summary
        ratio = s.piston.position.harmonic(1).phasor / reference
        mold = s.mold.position.harmonic(1).amplitude
        stages = r.result.design.stages if r.result.design else []
        taus = ", ".join(f"{st.frequency_hz:g} Hz: {-1 / st.pole_near.real:.2f}" for st in stages)
        rows.append([r.label, f"{1e3 * s.piston.position.amplitude(1):.4f}", f"{100 * (abs(ratio) - 1):+.3f}",
                     f"{math.degrees(cmath.phase(ratio)):+.3f}", f"{1e3 * mold:.4f}",
                     f"{100 * s.mold.velocity.thd:.3f}", f"{1e3 * s.casting.negative_strip_time:.2f}",
                     taus or "–"])
    return rows


def _harmonic_sentences(case: FilterCase) -> list[str]:
    p, f = case.plain.summary, case.filtered.summary
    f0 = case.plant.operation.reference_frequency
    md = []
    for freq in case.plant.operation.imc_frequencies:
        h = freq / f0
        if abs(h - round(h)) > 1e-6:
            continue
        order = round(h)
        hp, hm = p.piston.position.harmonic(order), p.mold.position.harmonic(order)
        fp, fm = f.piston.position.harmonic(order), f.mold.position.harmonic(order)
        md.append(
            f"- {hp.frequency_hz:g} Hz (order {order}): under P control the piston carries **{_mm(hp.amplitude)} mm** "
            f"({100 * hp.amplitude / p.piston.position.amplitude(1):.2f} % of its stroke amplitude) and the mold "
            f"**{_mm(hm.amplitude)} mm**, amplified **{hm.amplitude / hp.amplitude:.1f}×** by the beam. With the "
            f"filters: piston {_mm(fp.amplitude)} mm ({hp.amplitude / fp.amplitude:.3g}× less), mold "
            f"{_mm(fm.amplitude)} mm ({hm.amplitude / fm.amplitude:.3g}× less).")
    return md


def _scheduling_section(case: FilterCase, out: Path) -> list[str]:
    if not case.scheduling:
        return []
    save_figure(scheduling_plot(case.scheduling), out / "scheduling.png")
    orders = [round(f / case.plant.operation.reference_frequency) for f in case.plant.operation.imc_frequencies]
    rows = []
    for study in case.scheduling:
        for run in (study.plain, study.filtered):
            rows.append([study.name, run.label, f"{100 * run.max_velocity_thd:.2f}",
                         *(f"{1e3 * run.max_order(k):.4g}" for k in orders),
                         "–" if run.pole_max is None else f"{run.pole_max.real:+.3f}"])
    md = ["## Frequency scheduling", ""]
    md += [
        "The caster changes the oscillation frequency with the casting speed. The filters are tied to their "
        "harmonics, `ω_i(t) = n_i ω_r(t)`; their states are the phasors of the learnt sinusoids, so retuning "
        "keeps amplitude and phase (no bump), and the reference's phase is the integral of its frequency (no "
        "jump of `r`). The compensation phases stay those designed at the nominal frequency; before a run the "
        "design is checked over the schedule's range (exact poles of the loop linearised along the orbit at "
        "9 reference frequencies; the last column is the fastest of them). Maxima over sliding 4-period "
        f"windows after the first {IGNORE_BEFORE_S:g} s (the start transient):",
        "",
        table(["schedule", "controller", "max mold velocity THD [%]",
               *(f"max mold order {k} [mm]" for k in orders), "fastest pole over the range [1/s]"], rows),
        "",
        "![scheduling](scheduling.png)",
        "",
    ]
    return md


def case_report(plant: PlantConfig, out_dir: str | Path, cells: tuple[int, ...] = REPORT_CELLS,
                case: FilterCase | None = None, progress: ProgressReport = silent) -> Report:
    """Design the filters of ``plant``, simulate with and without them and
    write the report.

    The filter settings, reference and rate come from ``plant.operation``;
    the mold mass is matched first if ``operation.match_resonance`` is set.
    Pass ``case`` to report runs already made by :func:`run_filter_case`;
    ``progress`` hears of each stage.
    """
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    op = plant.operation
    if case is None:
        progress(0.0, "filter design, runs and frequency scheduling")
        case = run_filter_case(plant, with_scheduling=True)
    progress(0.35, "spectra and figures")
    matched, matching, runs, tracking = case.matched, case.matching, case.runs, case.tracking
    s_p, s_f = case.plain.summary, case.filtered.summary
    f0, vc = op.reference_frequency, op.casting_speed

    save_figure(positions_plot([(r.label, r.result.signals) for r in runs], f0), out / "positions.png")
    save_figure(mold_velocity_plot([(r.label, r.result.signals, r.summary.casting) for r in runs], f0),
                out / "mold_velocity.png")
    fmax = 8.5 * f0
    marks = tuple(op.imc_frequencies)
    zoom = (float(math.floor(min(marks) - 1.0)), float(math.ceil(max(marks) + 1.0)))
    zoom_grid = np.linspace(*zoom, 401 * round(zoom[1] - zoom[0]))
    spectra = {}
    for r in runs[:2]:
        for sig in ("piston", "mold"):
            t, x = r.result.signals["time"], r.result.signals[sig]
            spectra[r.label, sig] = (spectrum(t, x, f0, periods=SPECTRUM_PERIODS, fmax_hz=fmax, points_per_bin=1),
                                     spectrum(t, x, f0, periods=SPECTRUM_PERIODS, frequency_hz=zoom_grid))
    panels = [(f"{sig} position", [(r.label, spectra[r.label, sig][0]) for r in runs[:2]])
              for sig in ("piston", "mold")]
    save_figure(spectra_plot(panels, f"Amplitude spectra, last {SPECTRUM_PERIODS} periods (Hann window)",
                             marks_hz=marks), out / "spectra.png")
    panels = [(f"{sig} position, zoom", [(r.label, spectra[r.label, sig][1]) for r in runs[:2]])
              for sig in ("piston", "mold")]
    save_figure(spectra_plot(panels, f"Zoom {zoom[0]:g}–{zoom[1]:g} Hz", log=False, marks_hz=marks),
                out / "spectra_zoom.png")

    beam_md, beam_summary = beam_sections(plant, out, cells, progress=within(progress, 0.45, 1.0, "beam: "))

    md = [f"# moldosc — {plant.name}: resonance excitation and the internal-model filter", "", plant.description, ""]
    md += ["## The case", ""]
    freqs = ", ".join(f"{f:g}" for f in op.imc_frequencies)
    md += [
        f"- Reference `r = {1e3 * op.reference_amplitude:g} mm · sin(2π·{f0:g} Hz·t)`, P gain K = {op.gain:g}, "
        f"controller sampled at {op.control_rate:g} Hz with a zero-order hold ({op.timing}).",
        f"- Filters: ζ = {op.imc_zeta:g}, ω = 2π·{freqs} Hz, {op.imc_topology} topology (pre-warped Tustin "
        "resonators in rotation form: exact notch at ω).",
        f"- Beam `{matched.discretization.model}` n = {matched.discretization.n}; "
        + (f"mold mass matched to **{matching.value:.4f} kg** so the model resonates at {matching.achieved:.6f} Hz "
           f"(target {matching.target:g} Hz, the sources' procedure)." if matching else "mold mass as in the preset."),
        f"- Start at the computed static equilibrium; {case.plain.result.duration_s:.2f} s simulated (6 time "
        "constants of the slowest excited beam mode + 20 periods); the summary is over the last 10 whole periods.",
        "- Positions are the model's (up positive). The lever reverses the motion, so plots draw the mold as `−x_m`.",
        "",
    ]
    md += _design_section(case)
    md += ["## What the simulation shows", ""]
    md += _harmonic_sentences(case)
    tr = tracking.to_dict()
    md += [
        f"- Tracking at {f0:g} Hz: the filters change the piston's fundamental by "
        f"{100 * tr['amplitude_change']:+.2f} % in amplitude and {tr['phase_shift_deg']:+.2f}° in phase; "
        f"the linear prediction from the P loop's measured "
        f"`T(j·2π·{f0:g})` = {tracking.t_p.real:.4f} {tracking.t_p.imag:+.4f}j and the filters' `Π 1/(1 − F_d)` "
        f"gives {100 * tr['amplitude_change_predicted']:+.2f} % and {tr['phase_shift_predicted_deg']:+.2f}°.",
        f"- Mold velocity THD: {100 * s_p.mold.velocity.thd:.2f} % → {100 * s_f.mold.velocity.thd:.2f} %; negative "
        f"strip time {1e3 * s_p.casting.negative_strip_time:.2f} ms → {1e3 * s_f.casting.negative_strip_time:.2f} ms "
        f"at v_c = {60 * vc:g} m/min.",
        "- Settled (harmonics changed < 1 % between the last two 10-period windows): "
        + ", ".join(f"{r.label} {'yes' if r.summary.settled else 'no'}" for r in runs) + ".",
        "",
    ]
    md += ["## Harmonics (last 10 periods)", ""]
    md.append(table(["order", "f [Hz]", "piston P [mm]", "mold P [mm]", "mold/piston P", "piston filter [mm]",
                     "mold filter [mm]", "piston reduction", "mold reduction"], _harmonic_rows(s_p, s_f)))
    if case.fundamental is not None:
        md += ["", "## Exact tracking: an internal model at the fundamental (beyond the sources)", ""]
        md += [
            "The sources' filters leave the fundamental a few per cent short. A further filter at the reference "
            "frequency itself (designed last, against the loop with the harmonic filters) puts infinite loop gain "
            "there, so the piston follows the stroke's amplitude and phase exactly (the mold's fundamental is the "
            "piston's times the beam's response at that frequency). The price: one more slowly converging pole "
            "(the last column: the exact closed-loop pole nearest each filter frequency, as a time constant; a "
            "change of stroke or frequency takes a few of them to be tracked exactly), and the loop's "
            "sensitivity rises between the filter frequencies (waterbed), which shows in the other harmonics.",
            "",
            table(["run", "piston fundamental [mm]", "x_p/r amplitude error [%]", "x_p/r phase [°]",
                   "mold fundamental [mm]", "mold velocity THD [%]", "t_N [ms]", "filter poles τ = −1/Re s [s]"],
                  _fundamental_rows(case)),
            "",
        ]
    md += _scheduling_section(case, out)
    md += ["", "## Positions", "", "![positions](positions.png)", "",
           "## Mold velocity and negative strip", "", "![mold velocity](mold_velocity.png)", ""]
    md.append(table(["casting metric", case.plain.label, case.filtered.label], _metric_rows(s_p, s_f)))
    md += ["", "## Spectra", "", "![spectra](spectra.png)", "", "![zoomed spectra](spectra_zoom.png)", ""]
    md += ["## Runs", ""]
    md.append(table(["run", "simulated [s]", "wall [s]", "× real time", "integrator", "substeps per sample"],
                    _run_rows(runs)))
    keys = {id(case.plain): "p", id(case.filtered): "imc", id(case.fundamental): "imc_fundamental"}
    for r in runs:
        r.result.spec.write(out / f"spec-{keys[id(r)]}.json")
    md += ["", "Each run's specification is `spec-p.json`, `spec-imc.json`, `spec-imc_fundamental.json` beside this "
           "report: `moldosc simulate --spec FILE` re-runs it bit for bit."]
    md += ["", "# Beam analyses", "", *beam_md]
    md.append(f"Written by `moldosc reproduce {plant.name}` in {time.perf_counter() - started:.1f} s.")

    summary = {
        "case": plant.name,
        "matching": matching.to_dict() if matching else None,
        "p": s_p.to_dict(),
        "imc": s_f.to_dict(),
        "imc_fundamental": case.fundamental.summary.to_dict() if case.fundamental else None,
        "filter_design": case.design.to_dict(),
        "fundamental_tracking": tr,
        "scheduling": [{"schedule": st.name, "points": st.filtered.schedule,
                        **{key: {"max_velocity_thd": run.max_velocity_thd,
                                 "max_order_m": {k: run.max_order(k) for k in (2, 3)}}
                           for key, run in (("p", st.plain), ("imc", st.filtered))}} for st in case.scheduling],
        "runs": {keys[id(r)]: r.result.metadata() | {"config": None, "spec_digest": r.result.spec.digest}
                 for r in runs},
        "config": case.plain.result.metadata()["config"],
        "beam": beam_summary,
    }
    write_json(out / "summary.json", summary)
    return Report(out, write_text(out / "report.md", "\n".join(md) + "\n"), summary)
