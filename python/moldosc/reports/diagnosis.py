"""The files of a diagnosis (``moldosc diagnose --out DIR``): spectra and
overview figures and the diagnosis as JSON."""

from __future__ import annotations

from pathlib import Path

from moldosc.analysis.diagnosis import Diagnosis
from moldosc.analysis.harmonics import spectrum
from moldosc.io import write_json
from moldosc.plotting import save_figure, spectra_plot
from moldosc.plotting.diagnosis import diagnosis_plot

__all__ = ["write_diagnosis"]


def write_diagnosis(d: Diagnosis, result: dict, out: str | Path, source_name: str) -> Path:
    """Write ``spectra.png``, ``diagnosis.png`` and ``diagnosis.json`` (``result``) to ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    signals = [("piston position", d.signals["piston"])]
    if d.mold_from != "acceleration":
        signals.append(("mold position", d.signals["mold"]))
    fmax = (len(d.piston.harmonics) + 1.5) * d.fundamental_hz
    panels = [(name, [("recording", spectrum(d.signals["time"], x, d.fundamental_hz, periods=d.periods,
                                               fmax_hz=fmax, points_per_bin=1))])
              for name, x in signals]
    part = f" ({d.window_s[0]:.2f}–{d.window_s[1]:.2f} s" + (f"; the first {d.transient_s:.2f} s, the start-up "
                                                              "transient, left out)" if d.transient_s else ")")
    save_figure(spectra_plot(panels, f"{source_name}: amplitude spectra over {d.periods} whole periods{part}",
                             marks_hz=tuple(d.recommended_hz)), out / "spectra.png")
    save_figure(diagnosis_plot(d), out / "diagnosis.png")
    write_json(out / "diagnosis.json", result)
    return out
