"""Preparation: the one place that turns a configured plant into the run
specification every entry point builds from.

``prepare`` matches the mold mass to ``operation.match_resonance`` (the
sources' per-n procedure), designs and checks the internal-model filters if
the controller has them (:mod:`moldosc.design`), and writes the spec.
``simulate``, ``case``, ``fmu``, ``serve`` and the CLI's ``condition`` and
``diagnose`` all call it; none matches or designs on its own.
"""

from __future__ import annotations

import dataclasses
import math

from moldosc.analysis.settling import default_duration
from moldosc.analysis.tuning import TuningResult, tune
from moldosc.config import PlantConfig, parse_override
from moldosc.design import FilterDesign, design_filters
from moldosc.engine import RunSpec, build_spec, core_simulation
from moldosc.errors import ConfigError
from moldosc.tables import CONTROLLER_KINDS, MODAL_INTEGRATOR

__all__ = ["Prepared", "check_matched_overrides", "match_resonance", "prepare"]


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A plant ready to run.

    Attributes
    ----------
    plant
        The configuration after matching and design (``operation.imc_phases``
        filled in).
    spec
        The run specification of ``plant``.
    matching
        The resonance matching applied (None if none was asked or it was
        done before).
    design
        The filter design (None without filters).
    """

    plant: PlantConfig
    spec: RunSpec
    matching: TuningResult | None
    design: FilterDesign | None


def match_resonance(plant: PlantConfig) -> tuple[PlantConfig, TuningResult | None]:
    """Apply ``operation.match_resonance``: the mold mass that puts the
    discretized beam's resonance at the target (the sources' per-n matching)."""
    target = plant.operation.match_resonance
    if target is None:
        return plant, None
    d = plant.discretization
    try:
        result = tune(plant, "mold_mass", target_resonance_hz=target, model=d.model, n=d.n)
    except ConfigError as exc:
        if exc.key != "target":
            raise
        # The target is this key's value: say so, not the tuning's argument.
        raise ConfigError(f"operation.match_resonance: {exc}", key="operation.match_resonance") from None
    return plant.with_beam(mold_mass=result.value), result


def check_matched_overrides(plant: PlantConfig, overrides: list[str]) -> None:
    """Refuse a ``--set beam.mold_mass`` that the resonance matching would replace before the run (a tester's
    report said "modified: beam.mold_mass = 2000 kg" above results of the matched 2163 kg)."""
    if plant.operation.match_resonance is None:
        return
    for text in overrides:
        if parse_override(text)[0] == ["beam", "mold_mass"]:
            raise ConfigError(f"{text!r}: the run matches the mold mass to the resonance operation.match_resonance = "
                              f"{plant.operation.match_resonance:g} Hz first, which would replace it; give "
                              "--no-match-resonance (or --set operation.match_resonance=false) to run this mass",
                              key="override")


def _check_work_before_matching(plant: PlantConfig, duration: float | None) -> None:
    """The core's limit on a batch run's work (``spec.rs``, ``MAX_RUN_WORK``), applied to the plant before the
    resonance matching and the filter design, which take minutes on a model large enough to exceed it (a tester
    waited over 2 min for rk4 at n = 20000, which the core then refuses in a second). Under P control: the
    filters' few states do not change the estimate."""
    law = plant.with_section("operation", controller="p")
    core_simulation(build_spec(law, controller="p", duration_s=default_duration(law) if duration is None
                               else duration))


def prepare(
    plant: PlantConfig,
    *,
    controller: str | None = None,
    matched: bool = False,
    design: FilterDesign | None = None,
    measure: bool = False,
    duration: float | None = None,
    batch: bool = True,
) -> Prepared:
    """Match, design, write the spec.

    Parameters
    ----------
    plant
        The configuration as loaded.
    controller
        A kind of the core's registry replacing ``operation.controller``;
        the external kind (``none``) leaves the command to the caller and
        needs no design.
    matched
        ``operation.match_resonance`` was applied already.
    design
        A design already made for this plant (its ``design.plant`` is used).
    measure
        Design with the P loop's ``T`` measured by probing simulations.
    duration
        Simulated seconds (batch runs); default
        :func:`~moldosc.analysis.settling.default_duration`.
    batch
        Whether the spec is for a run of a given length (``simulate``) or
        a stepped one (FMU, real time: no duration, and the end stops of
        ``end_stops.model = "auto"``).

    Raises
    ------
    moldosc.design.ConditionViolated
        If a filter fails the technical condition or its exact check.
    """
    if controller is not None and controller not in CONTROLLER_KINDS:
        raise ConfigError(f"controller = {controller!r}: must be one of {', '.join(CONTROLLER_KINDS)}",
                          key="controller")
    if batch and plant.operation.integrator != MODAL_INTEGRATOR:
        _check_work_before_matching(plant, duration)
    matching = None
    if not matched:
        plant, matching = match_resonance(plant)
    if design is not None:
        plant = design.plant
    kind = controller or plant.operation.controller
    has_filters = CONTROLLER_KINDS[kind][0]
    if design is None and has_filters:
        design = design_filters(plant.with_section("operation", controller=kind), simulate=measure)
        plant = design.plant
    external = CONTROLLER_KINDS[kind][2]
    if not external and kind != plant.operation.controller:
        plant = plant.with_section("operation", controller=kind)
    duration_s = None
    if batch:
        decay = -max(p.real for _, p in design.tracking_poles) if design and design.tracking_poles else None
        duration_s = default_duration(plant, decay) if duration is None else duration
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"duration = {duration_s}: must be a finite number of seconds > 0", key="duration")
    if not batch and plant.end_stops is not None and plant.end_stops.model == "auto":
        # A controller under test (the FMU, serve) meets the stops; the configuration kept with the run says so.
        plant = plant.with_section("end_stops", model="contact")
    return Prepared(plant, build_spec(plant, controller=kind, duration_s=duration_s), matching, design)
