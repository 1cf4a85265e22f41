"""Export of the plant as an FMI 2.0 co-simulation FMU.

The FMU is the Rust crate ``moldosc-fmu`` (``binaries/linux64/moldosc_plant.so``,
built by ``scripts/setup.sh``), the plant's configuration as
``resources/moldosc-plant.cfg`` and ``modelDescription.xml``, which the crate's
own variable table generates from that configuration (``_core.fmu_model_description``),
so the description and the binary always agree (the GUID is the
configuration's hash and the binary checks it).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from importlib import resources
from pathlib import Path

from moldosc import _core
from moldosc.config import PlantConfig
from moldosc.errors import ConfigError
from moldosc.io import atomic_path

__all__ = ["CONTROLLERS", "FmuExport", "export_fmu", "fmu_config_text"]

#: What the FMU's input drives: the valve directly, or the internal P / P + filter loop.
CONTROLLERS = ("none", "p", "imc")

#: Environment variable naming another FMU library to pack (a cross-built one, say).
LIBRARY_ENV = "MOLDOSC_FMU_LIBRARY"


@dataclasses.dataclass(frozen=True)
class FmuExport:
    path: Path
    guid: str
    model_identifier: str
    controller: str
    config_text: str


def _library() -> Path:
    override = os.environ.get(LIBRARY_ENV)
    if override:
        path = Path(override)
    else:
        path = Path(str(resources.files("moldosc") / "fmu_binaries" / "linux64" / "moldosc_plant.so"))
    if not path.is_file():
        raise ConfigError(f"the FMU library {path} is missing: run `bash scripts/setup.sh` to build it "
                          f"(or point {LIBRARY_ENV} at one)")
    return path


def fmu_config_text(plant: PlantConfig, controller: str) -> str:
    """``resources/moldosc-plant.cfg`` for ``plant`` (mold mass already
    matched, filter phases designed for ``imc``)."""
    if controller not in CONTROLLERS:
        raise ConfigError(f"--controller {controller!r}: use one of {', '.join(CONTROLLERS)}")
    op = plant.operation
    if plant.discretization.model == "fd-collocated" and op.integrator == "modal-etd2":
        raise ConfigError("discretization.model fd-collocated has no modal reduction: export with "
                          "--set operation.integrator=rk4 or another model")
    freqs = op.filter_frequencies if controller == "imc" else []
    phases = list(op.imc_phases or [0.0] * len(freqs)) if controller == "imc" else []
    lines = [
        f"preset = {plant.name}",
        f"controller = {controller}",
        f"model = {plant.discretization.model}",
        f"n = {plant.discretization.n}",
        f"rate_hz = {op.control_rate!r}",
        f"integrator = {op.integrator}",
        f"modal_cutoff_hz = {op.modal_cutoff!r}",
        f"spool_dynamics = {'true' if plant.servo.spool_dynamics else 'false'}",
        f"gain = {op.gain!r}",
        f"imc_zeta = {op.imc_zeta!r}",
        "imc_frequencies_hz = " + ", ".join(repr(f) for f in freqs),
        "imc_phases_deg = " + ", ".join(repr(p) for p in phases),
    ]
    for section in ("beam", "servo"):
        values = getattr(plant, section).model_dump(exclude={"spool_dynamics", "initial_pressure"})
        lines += [f"{section}.{k} = {v!r}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def export_fmu(plant: PlantConfig, controller: str, out: str | Path) -> FmuExport:
    """Write the FMU of ``plant`` to ``out``, atomically.

    The mold mass is matched first (``operation.match_resonance``) and, for
    ``controller="imc"``, the filters are designed (and checked) as
    ``moldosc simulate`` would.
    """
    from moldosc.design import design_filters
    from moldosc.simulate import match_resonance

    out = Path(out)
    if out.suffix.lower() != ".fmu":
        raise ConfigError(f"--out {out}: an FMU file name ends in .fmu")
    plant, _ = match_resonance(plant)
    if controller == "imc":
        plant = design_filters(plant.with_section("operation", controller="imc", frequency_schedule=None)).plant
    text = fmu_config_text(plant, controller)
    xml, guid, identifier = _core.fmu_model_description(text)
    library = _library()
    with atomic_path(out) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(library, f"binaries/linux64/{identifier}.so")
            z.writestr("resources/moldosc-plant.cfg", text)
            z.writestr("documentation/index.html", _documentation(plant, controller, guid))
    return FmuExport(out, guid, identifier, controller, text)


def _documentation(plant: PlantConfig, controller: str, guid: str) -> str:
    what = {"none": "the input <code>u</code> is the spool command [m], held over each communication step",
            "p": "the input <code>r</code> is the piston reference [m]; the FMU runs u = K (r − x_p)",
            "imc": "the input <code>r</code> is the piston reference [m]; the FMU runs P + internal-model filters"}
    op = plant.operation
    return (f"<html><body><h1>moldosc plant: {plant.name}</h1><p>{plant.description}</p>"
            f"<p>Controller: {what[controller]}, sampled at {op.control_rate:g} Hz (zero-order hold). "
            f"Beam {plant.discretization.model} n = {plant.discretization.n}, integrator {op.integrator}. "
            "Outputs: x_p, x_m, v_m, P_A, P_B, x_s, F_b, u_applied (SI units). The FMU starts at the static "
            f"equilibrium for its input at initialization. GUID {guid}.</p></body></html>\n")
