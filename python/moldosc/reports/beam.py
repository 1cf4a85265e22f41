"""The beam side of the reports (SPEC §2, §6.1–6.4): parameters, calibration,
static sag, frequency responses, modes and the discretization study."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from moldosc.analysis import (
    analytic_modes,
    discretization_study,
    frequency_response,
    modes,
    resonance,
)
from moldosc.beam import AnalyticBeam, FdBeam
from moldosc.config import PlantConfig, list_presets, load_preset, parameter_table
from moldosc.io import write_json, write_text
from moldosc.plotting import discretization_plot, frequency_response_plot, save_figure
from moldosc.progress import ProgressReport, silent, within
from moldosc.reports.markdown import Report, table

__all__ = ["REPORT_CELLS", "beam_report", "beam_sections"]

#: Cell counts of the report's discretization tables (the sources' values).
REPORT_CELLS = (20, 35, 48, 56, 100, 300)

#: Polynomial degrees of the report's spectral table.
SPECTRAL_DEGREES = (4, 6, 8, 12, 16)


def _discretization_section(study) -> str:
    rows = [
        [
            str(r.n),
            f"{r.max_real_eig_per_s:.4g}",
            "yes" if r.stable else "**no**",
            f"{r.damped_natural_hz:.4f}",
            f"{r.normalized_damped_natural:.5f}",
            f"{r.resonance_hz:.4f}",
            f"{r.normalized_resonance:.5f}",
            f"{r.time_s:.2f}",
        ]
        for r in study.rows
    ]
    return table(
        ["n", "max Re λ [1/s]", "stable", "damped nat. [Hz]", "/analytic", "resonance [Hz]", "/analytic", "time [s]"],
        rows,
    )


def beam_sections(plant: PlantConfig, out: Path, cells: tuple[int, ...] = REPORT_CELLS,
                  progress: ProgressReport = silent) -> tuple[list[str], dict]:
    """Run the beam analyses of ``plant``, write their figures into ``out``;
    return the Markdown lines (headed ``##``) and the summary entries."""
    analytic = AnalyticBeam(plant.beam)
    n0 = plant.discretization.n
    fd = FdBeam(plant.beam, n0, "fd")
    colloc = FdBeam(plant.beam, n0, "fd-collocated")

    progress(0.0, "frequency responses")
    wide = [frequency_response(m, 0.5, 50.0, 3000) for m in (analytic, fd, colloc)]
    ref = resonance(analytic)
    zoom_lo, zoom_hi = 0.85 * ref.frequency_hz, 1.15 * ref.frequency_hz
    zoom = [frequency_response(m, zoom_lo, zoom_hi, 1500) for m in (analytic, fd, colloc)]
    save_figure(frequency_response_plot(wide, f"{plant.name}: x_m / x_p"), out / "freqresp.png")
    save_figure(
        frequency_response_plot(zoom, f"{plant.name}: around the resonance", xlim=(zoom_lo, zoom_hi)),
        out / "freqresp_zoom.png",
    )
    progress(0.1, "analytic modes")
    high = analytic_modes(analytic, 1200.0)
    studies = [discretization_study(plant, list(cells), model, progress=within(progress, lo, lo + 0.38))
               for lo, model in ((0.12, "fd"), (0.5, "fd-collocated"))]
    save_figure(discretization_plot(studies, f"{plant.name}: discretization"), out / "discretization.png")
    spectral = discretization_study(plant, list(SPECTRAL_DEGREES), "spectral", progress=within(progress, 0.88, 0.98))
    modal = modes(fd)
    sag_exact = analytic.static_sag()
    sag_fd = fd.static_sag()
    tuned = []
    for name in list_presets():
        other = load_preset(name)
        peak = resonance(AnalyticBeam(other.beam))
        tuned.append((name, other, peak))

    md = ["## Parameters", ""]
    md.append(table(["key", "value", "unit", "meaning"],
                    [[k, f"{v:.6g}" if isinstance(v, float) else str(v), u, d]
                     for k, v, u, d in parameter_table(plant)]))
    md += ["", "## Calibration and tuned presets", ""]
    for c in plant.calibration:
        md.append(f"- `{c.param}` = {getattr(plant.beam, c.param):.6g} puts the {c.model} {c.describe()} "
                  f"(achieved: {ref.gain:.4f} at {ref.frequency_hz:.4f} Hz).")
    md += ["", table(["preset", "inertia factor", "γ_m [N·s/m]", "analytic resonance [Hz]", "peak gain"],
                      [[n, f"{p.beam.inertia_factor:.6f}", f"{p.beam.mold_damping:.2f}", f"{k.frequency_hz:.4f}",
                        f"{k.gain:.2f}"] for n, p, k in tuned])]
    md += ["", "## Static equilibrium (piston held at x_p = 0)", ""]
    md.append(table(["model", "mold sag x_m [mm]", "force on piston F_b [N]"], [
        ["closed form (unit-load method)", f"{1e3 * sag_exact.mold_m:.5f}", f"{sag_exact.piston_force_n:.2f}"],
        [fd.label, f"{1e3 * sag_fd.mold_m:.5f}", f"{sag_fd.piston_force_n:.2f}"],
    ]))
    md += ["", "## Frequency response", "", "![frequency response](freqresp.png)", "",
           "![zoom](freqresp_zoom.png)", ""]
    md.append(table(["model", "peaks in 0.5–50 Hz (frequency [Hz]: gain)"],
                     [[fr.model, ", ".join(f"{p.frequency_hz:.4f}: {p.gain:.2f}" for p in fr.peaks)]
                      for fr in wide]))
    md += ["", "### Analytical modes below 1.2 kHz (poles of H(s), peaks of |H|)", ""]
    md.append(table(["natural [Hz]", "damped [Hz]", "damping ratio", "peak [Hz]", "peak gain"], [
        [f"{m.mode.frequency_hz:.4f}", f"{m.mode.damped_frequency_hz:.4f}", f"{m.mode.damping_ratio:.3e}",
         "—" if m.peak_frequency_hz is None else f"{m.peak_frequency_hz:.4f}",
         "—" if m.peak_gain is None else f"{m.peak_gain:.4g}"] for m in high]))
    md += ["", f"### Lowest modes of {fd.label} (piston end held)", ""]
    md.append(table(["natural [Hz]", "damped [Hz]", "damping ratio"],
                     [[f"{m.frequency_hz:.4f}", f"{m.damped_frequency_hz:.4f}", f"{m.damping_ratio:.3e}"]
                      for m in modal.modes[:8]]))
    md += ["", "## Discretization: stability, resonance and cost against n", "",
           "![discretization](discretization.png)", ""]
    for st in studies:
        md += [f"### `{st.model}`", "", _discretization_section(st), ""]
        if st.unstable_n:
            md.append(f"Unstable for n = {', '.join(map(str, st.unstable_n))}.")
        else:
            md.append("Stable for every n in the table.")
        md.append("")
    md += ["### `spectral` (n = polynomial degree per half beam)", "",
           table(["n", "unknowns", "max Re λ [1/s]", "|resonance / analytic − 1|", "time [s]"],
                 [[str(r.n), str(4 * r.n), f"{r.max_real_eig_per_s:.4g}", f"{abs(r.normalized_resonance - 1):.2e}",
                   f"{r.time_s:.2f}"] for r in spectral.rows]),
           "",
           "The spectral element converges exponentially: a few degrees reach what `fd` does not reach "
           "with hundreds of cells (its error falls as n⁻²).", ""]
    md += [
        f"Analytical resonance {studies[0].analytic_resonance_hz:.6f} Hz "
        f"(gain {studies[0].analytic_resonance_gain:.3f}), "
        f"damped natural frequency {studies[0].analytic_damped_natural_hz:.6f} Hz.",
        "",
        "Why `fd-collocated` can be unstable: its one-sided second-order stencils for ψ' = 0 at the ends, "
        "for the moment continuity at the pivot and for the shear at the mold make the stiffness matrix "
        "non-symmetric; the discrete energy is then no longer conserved by the undamped scheme and spurious "
        "high-frequency eigenvalues can cross into the right half plane, depending on n. `fd` derives the "
        "stiffness from the discrete strain energy (staggered shear strain), so it is symmetric positive "
        "definite and every eigenvalue has a negative real part for every n. See docs/beam.md.",
        "",
    ]
    summary = {
        "plant": plant.name,
        "analytic_resonance": ref.to_dict(),
        "frequency_response_peaks": {fr.model: [p.to_dict() for p in fr.peaks] for fr in wide},
        "analytic_modes_below_1200_hz": [m.to_dict() for m in high],
        "static_sag": {"closed_form": dataclasses.asdict(sag_exact), fd.label: dataclasses.asdict(sag_fd)},
        "discretization": [st.to_dict() for st in (*studies, spectral)],
        "tuned_presets": {n: {"inertia_factor": p.beam.inertia_factor, "mold_damping": p.beam.mold_damping,
                              "analytic_resonance": k.to_dict()} for n, p, k in tuned},
    }
    return md, summary


def beam_report(plant: PlantConfig, out_dir: str | Path, cells: tuple[int, ...] = REPORT_CELLS) -> Report:
    """The beam analyses of ``plant`` alone, as a report in ``out_dir``."""
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, summary = beam_sections(plant, out, cells)
    md = [f"# moldosc — {plant.name}: beam analyses", "", plant.description, "", *md,
          f"Written in {time.perf_counter() - started:.1f} s."]
    write_json(out / "summary.json", summary)
    return Report(out, write_text(out / "report.md", "\n".join(md) + "\n"), summary)
