"""Export of the plant as an FMI 2.0 co-simulation FMU.

The FMU is the Rust crate ``moldosc-fmu`` (``binaries/linux64/moldosc_plant.so``
and ``binaries/win64/moldosc_plant.dll``, both built by ``scripts/setup.sh``; the
DLL cross-built by ``scripts/build-fmu-win64.sh``), the plant's configuration as
its run specification as ``resources/moldosc-spec.json`` (the core's JSON
text form) and ``modelDescription.xml``, which the crate's own variable table
generates from that spec (``_core.fmu_model_description``), so the
description and the binary always agree (the GUID is the spec's digest and
the binary checks it). The parameters' ranges are the configuration's own rules
(:func:`parameter_ranges`), packed as ``resources/moldosc-ranges.json``: the
description's ``min``/``max`` and the binary's ``fmi2SetReal`` check both read
that one file, so a value the configuration refuses is refused by the FMU too.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import zipfile
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel

from moldosc import _core
from moldosc.config import BeamConfig, OperationConfig, PlantConfig, ServoConfig
from moldosc.errors import ConfigError
from moldosc.fields import Quantity
from moldosc.friction_model import FrictionConfig
from moldosc.io import atomic_path
from moldosc.limits import check_disk
from moldosc.prepare import prepare
from moldosc.tables import CONTROLLER_KINDS, MODAL_INTEGRATOR, SCHEMES

__all__ = ["CONTROLLERS", "FmuExport", "export_fmu", "parameter_ranges"]

#: What the FMU's input drives: the valve directly (the external kind), or an internal law.
CONTROLLERS = tuple(CONTROLLER_KINDS)

#: Environment variable naming another FMU library to pack (a cross-built one, say).
LIBRARY_ENV = "MOLDOSC_FMU_LIBRARY"


@dataclasses.dataclass(frozen=True)
class FmuExport:
    path: Path
    guid: str
    model_identifier: str
    controller: str
    #: The run specification in ``resources/`` (JSON).
    config_text: str
    #: The FMI platforms whose binary it holds.
    platforms: tuple[str, ...]


#: The binary of each FMI platform: ``binaries/PLATFORM/ID.SUFFIX`` in the FMU.
BINARIES = {"linux64": ("moldosc_plant.so", ".so"), "win64": ("moldosc_plant.dll", ".dll")}


def _library(platform: str) -> Path:
    name = BINARIES[platform][0]
    override = os.environ.get(LIBRARY_ENV) if platform == "linux64" else None
    path = Path(override) if override else Path(str(resources.files("moldosc") / "fmu_binaries" / platform / name))
    if not path.is_file():
        raise ConfigError(f"the FMU's {platform} binary {path} is missing: run `bash scripts/setup.sh` to build it"
                          + (f" (or point {LIBRARY_ENV} at one)" if platform == "linux64" else ""))
    return path


#: The configuration section whose rule each FMU parameter follows, by the name's prefix.
_SECTIONS: dict[str, type[BaseModel]] = {"beam": BeamConfig, "servo": ServoConfig, "friction": FrictionConfig,
                                         "controller": OperationConfig}
#: FMU parameters named apart from their key: the friction's casting speed is `operation.casting_speed`.
_KEYS: dict[str, tuple[type[BaseModel], str]] = {"friction.casting_speed": (OperationConfig, "casting_speed")}
#: FMU parameters without a fixed range of their own (the core checks them when the plant is built).
_UNRANGED = {"initial_piston_position"}  # inside the stroke, which is itself a parameter


def _range(metadata: Iterable[Any]) -> dict[str, Any] | None:
    """The bounds of a field's metadata: a :class:`Quantity` (inclusive) or pydantic's ``gt``/``ge``/``lt``/``le``."""
    out: dict[str, Any] = {}
    for rule in metadata:
        if isinstance(rule, Quantity):
            out.update(min=rule.lo, max=rule.hi)
        elif isinstance(rule, Gt):
            out.update(min=float(rule.gt), min_exclusive=True)  # type: ignore[arg-type]  # a number here
        elif isinstance(rule, Ge):
            out.update(min=float(rule.ge))  # type: ignore[arg-type]
        elif isinstance(rule, Lt):
            out.update(max=float(rule.lt), max_exclusive=True)  # type: ignore[arg-type]
        elif isinstance(rule, Le):
            out.update(max=float(rule.le))  # type: ignore[arg-type]
    return out if "min" in out and "max" in out else None


def parameter_ranges(names: Iterable[str]) -> dict[str, dict[str, Any]]:
    """The range of each FMU parameter in ``names`` (``beam.area``, ``controller.gain``, …), read from the
    configuration model's field for the same key: the one rule `--set` and a TOML file are checked by, so the
    FMU cannot accept a plant the configuration refuses (a contact area of 1000 m²)."""
    out = {}
    for name in names:
        if name in _UNRANGED:
            continue
        section, _, key = name.partition(".")
        model, key = _KEYS[name] if name in _KEYS else (_SECTIONS.get(section), key)
        field = model.model_fields.get(key) if model is not None else None
        rule = _range(field.metadata) if field is not None else None
        if rule is None:
            # A parameter added to the FMU's table without a rule in the configuration: say so at export.
            raise ConfigError(f"FMU parameter {name}: no range in the configuration's rules (moldosc.config)")
        out[name] = rule
    return out


def export_fmu(plant: PlantConfig, controller: str, out: str | Path, *, external_force: bool = False) -> FmuExport:
    """Write the FMU of ``plant`` to ``out``, atomically.

    The mold mass is matched first (``operation.match_resonance``) and, for
    ``controller="imc"``, the filters are designed (and checked) as
    ``moldosc simulate`` would. ``external_force`` adds the input ``F_ext``
    on the mold; a plant with ``[friction]`` has its parameters as the
    FMU's ``friction.*``.
    """
    out = Path(out)
    if out.suffix.lower() != ".fmu":
        raise ConfigError(f"out = {str(out)!r}: an FMU file name ends in .fmu", key="out")
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller = {controller!r}: must be one of {', '.join(CONTROLLERS)}", key="controller")
    model = plant.discretization.model
    if not SCHEMES[model] and plant.operation.integrator == MODAL_INTEGRATOR:
        raise ConfigError(f"discretization.model = {model!r} has no modal reduction for operation.integrator = "
                          f"{MODAL_INTEGRATOR!r}: use operation.integrator = \"rk4\" or another model")
    # The FMU's reference is its input: a schedule would only constrain the design.
    prepared = prepare(plant.with_section("operation", frequency_schedule=None), controller=controller, batch=False)
    plant, text = prepared.plant, prepared.spec.text
    if external_force:
        spec = json.loads(text)
        spec["plant"]["external_force"] = 0.0
        text = _core.normalize_spec(json.dumps(spec))
    ranges = json.dumps(parameter_ranges(_core.fmu_parameters(text)), indent=1, sort_keys=True)
    xml, guid, identifier, resource, ranges_resource = _core.fmu_model_description(text, ranges)
    libraries = {platform: _library(platform) for platform in BINARIES}
    # Packed in memory first (a few MB): the free space it needs is then its exact size, not a guess.
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        for platform, library in libraries.items():
            z.write(library, f"binaries/{platform}/{identifier}{BINARIES[platform][1]}")
        z.writestr(f"resources/{resource}", text)
        z.writestr(f"resources/{ranges_resource}", ranges)
        z.writestr("documentation/index.html", _documentation(plant, controller, guid, external_force))
    check_disk(out, archive.tell(), f"out {out}", "free space or write elsewhere", key="out")
    with atomic_path(out) as tmp:
        tmp.write_bytes(archive.getbuffer())
    return FmuExport(out, guid, identifier, controller, text, tuple(libraries))


def _documentation(plant: PlantConfig, controller: str, guid: str, external_force: bool) -> str:
    what = {"none": "the input <code>u</code> is the spool command [m], held over each communication step",
            "p": "the input <code>r</code> is the piston reference [m]; the FMU runs u = K (r − x_p)",
            "imc": "the input <code>r</code> is the piston reference [m]; the FMU runs P + internal-model filters"}
    op = plant.operation
    return (f"<html><body><h1>moldosc plant: {plant.name}</h1><p>{plant.description}</p>"
            f"<p>Controller: {what[controller]}, sampled at {op.control_rate:g} Hz (zero-order hold). "
            f"Beam {plant.discretization.model} n = {plant.discretization.n}, integrator {op.integrator}. "
            + ("A second input <code>F_ext</code> [N] is a force on the mold (up positive), held over each step. "
               if external_force else "")
            + ("The mold-strand friction's parameters are <code>friction.*</code> (docs/friction.md); its "
               f"events ({len(plant.friction.events)}: changes of the solid part at set times) run on the FMU's own "
               "clock from its start. "
               if plant.friction is not None else "")
            + "Outputs: x_p, x_m, v_m, P_A, P_B, x_s, F_b, u_applied, F_mold (SI units). The FMU starts at the static "
            f"equilibrium for its input at initialization. GUID {guid}.</p></body></html>\n")
