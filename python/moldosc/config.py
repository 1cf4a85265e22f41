"""Plant configurations: presets, user files and overrides, validated.

A configuration travels one road: TOML (a shipped preset, optionally a user's
file on top of it, then ``--set section.key=value`` overrides) → the pydantic
models below, which check names, types, units and physical ranges → the typed
structs of the core. Defaults live only in the presets.

A configuration file may start from a preset with ``base = "nucor-testbed"``.
"""

from __future__ import annotations

import copy
import datetime
import functools
import re
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BeforeValidator,
    Field,
    StrictInt,
    ValidationError,
    field_validator,
    model_validator,
)

from moldosc import _core
from moldosc.errors import ConfigError, quoted
from moldosc.fields import Quantity, Section, one_of, quantity
from moldosc.friction_model import FrictionConfig, SensorConfig
from moldosc.io import TEXT_INPUT_BYTES, check_input_file
from moldosc.tables import (
    CONTROLLER_KINDS,
    INTEGRATORS,
    MAX_SKEW,
    MODAL_INTEGRATOR,
    MODAL_MAX_CELLS,
    SCHEDULE,
    SCHEMES,
    SPECTRAL_MAX_DEGREE,
)
from moldosc.units import to_si
from moldosc.waveforms import WaveformConfig

__all__ = [
    "BeamConfig",
    "Calibration",
    "DiscretizationConfig",
    "EndStopsConfig",
    "OperationConfig",
    "ServoConfig",
    "PlantConfig",
    "SERVED_ALPHA_BAND",
    "SERVED_BAND",
    "SERVED_FREQUENCIES_HZ",
    "TRACKING_CONTROLLER",
    "WaveformConfig",
    "apply_overrides",
    "list_presets",
    "load_plant",
    "field_unit",
    "load_preset",
    "parse_override",
    "parameter_table",
    "plant_differences",
    "validate_plant",
]


#: Controller kinds with a law of their own (the external kind is for stepped runs).
_LAW_KINDS = tuple(k for k, (_, _, external) in CONTROLLER_KINDS.items() if not external)


class BeamConfig(Section):
    """Beam and mold of SPEC §2 (all fields required; values come from presets)."""

    youngs_modulus: Annotated[float, quantity("Pa", 1e6, 1e18), Field(description="Young's modulus E")]
    shear_modulus: Annotated[float, quantity("Pa", 1e5, 1e18), Field(description="shear modulus G")]
    density: Annotated[float, quantity("kg/m^3", 1.0, 1e5), Field(description="density ρ")]
    area: Annotated[float, quantity("m^2", 1e-8, 10.0), Field(description="effective cross-section a_b")]
    second_moment: Annotated[
        float, quantity("m^4", 1e-16, 10.0), Field(description="second moment of area I (before inertia_factor)")
    ]
    inertia_factor: Annotated[float, quantity("1", 1e-3, 1e3), Field(description="factor k on I, in EI and ρI")]
    shear_coefficient: Annotated[
        float, quantity("1", 1e-3, 10.0), Field(description="Timoshenko shear coefficient k'")
    ]
    half_length: Annotated[float, quantity("m", 1e-3, 100.0), Field(description="half length l (pivot to either end)")]
    mold_mass: Annotated[float, quantity("kg", 1e-3, 1e7), Field(description="mold mass M")]
    damping_transverse: Annotated[
        float, quantity("kg/(m*s)", 0.0, 1e12), Field(description="distributed transverse damping γ_y")
    ]
    damping_rotational: Annotated[
        float, quantity("kg*m/s", 0.0, 1e12), Field(description="distributed rotational damping γ_ψ")
    ]
    mold_damping: Annotated[float, quantity("N*s/m", 0.0, 1e12), Field(description="mold viscous damping γ_m")]
    gravity: Annotated[float, quantity("m/s^2", 0.0, 100.0), Field(description="gravitational acceleration g")]

    def to_core(self) -> _core.BeamParams:
        """The core's typed parameter struct."""
        return _core.BeamParams(**self.model_dump())


class ServoConfig(Section):
    """Valve, cylinder and spool of SPEC §3 (values come from presets)."""

    underlap: Annotated[float, quantity("m", 1e-9, 1e-2), Field(description="valve underlap d of each metering edge")]
    piston_area: Annotated[float, quantity("m^2", 1e-6, 10.0), Field(description="piston area a (both sides)")]
    supply_pressure: Annotated[float, quantity("Pa", 1e3, 1e9), Field(description="supply pressure P_s")]
    tank_pressure: Annotated[float, quantity("Pa", 0.0, 1e9), Field(description="tank pressure P_t")]
    orifice_coefficient: Annotated[
        float,
        quantity("m^2/(s*Pa^0.5)", 1e-12, 1.0),
        Field(description="orifice coefficient c (with area gradient)"),
    ]
    bulk_modulus: Annotated[float, quantity("Pa", 1e6, 1e11), Field(description="oil bulk modulus β")]
    dead_volume_a: Annotated[float, quantity("m^3", 1e-9, 10.0), Field(description="dead volume V_A of chamber A")]
    dead_volume_b: Annotated[float, quantity("m^3", 1e-9, 10.0), Field(description="dead volume V_B of chamber B")]
    half_stroke: Annotated[float, quantity("m", 1e-5, 10.0), Field(description="half stroke L of the piston")]
    piston_mass: Annotated[float, quantity("kg", 1e-3, 1e6), Field(description="piston and rod mass m")]
    piston_friction: Annotated[float, quantity("N*s/m", 0.0, 1e12), Field(description="piston viscous friction b")]
    spool_frequency: Annotated[float, quantity("rad/s", 1.0, 1e6), Field(description="spool natural frequency ω_s")]
    spool_damping: Annotated[float, quantity("1", 1e-3, 100.0), Field(description="spool damping ratio ζ_s")]
    spool_limit: Annotated[float, quantity("m", 1e-7, 1.0), Field(description="spool travel limit x_s,max")]
    laminar_band: Annotated[
        float, quantity("Pa", 1.0, 1e8), Field(description="half width of the laminar band of the orifice law")
    ]
    spool_dynamics: bool = Field(description="second-order spool (false: spool follows u at once)")
    initial_pressure: Annotated[
        float, quantity("Pa", 1e3, 1e9), Field(description="both chamber pressures of the 'pressures' start")
    ]

    @model_validator(mode="after")
    def _tank_below_supply(self):
        if not self.tank_pressure < self.supply_pressure:
            raise ValueError(f"servo.tank_pressure = {self.tank_pressure:g} Pa: must be below servo.supply_pressure = "
                             f"{self.supply_pressure:g} Pa (the oil flows from supply to tank)")
        return self

    def to_core(self) -> _core.ServoParams:
        """The core's typed parameter struct."""
        return _core.ServoParams(**self.model_dump(exclude={"spool_dynamics", "initial_pressure"}))


#: The mold-referenced tracking law (the core registry's name).
TRACKING_CONTROLLER = "mold-tracking"

#: The reference frequencies [Hz] an operator may set on a served plant (its OPC UA input's range); a stepped
#: run's mold-tracking law has its beam response tabulated over them.
SERVED_FREQUENCIES_HZ = (0.1, 20.0)

#: Share of its reference frequency a served plant with designed filters may be moved by (its OPC UA input's
#: range): the designs hold near the frequency they were made at, and `serve` checks them over this band.
SERVED_BAND = 0.05

#: How far an operator may move a served skewed waveform's α from the configured one (its OPC UA input's range):
#: `serve` runs the corners of α and frequency offline before it starts (α = 0.8 on the testbed, accepted as any α
#: the samples carry, drove the served mold-tracking loop onto its end stops).
SERVED_ALPHA_BAND = 0.1

#: Most orders the mold-tracking law may follow (each brings an internal model the design checks exactly).
MAX_TRACKED_ORDERS = 50

class OperationConfig(Section):
    """How the plant is run: reference, controller, timing and casting conditions."""

    reference_amplitude: Annotated[
        float, quantity("m", 0.0, 10.0), Field(description="reference stroke amplitude (half of peak to peak)")
    ]
    reference_frequency: Annotated[
        float, quantity("Hz", 1e-3, 1e3), Field(description="reference (oscillation) frequency")
    ]
    controller: Annotated[str, one_of("controller", _LAW_KINDS)] = Field(
        description="default controller of `moldosc simulate` (a kind of the core's registry with a law of its own)"
    )
    gain: Annotated[
        float, quantity("1", 1e-9, 1e6), Field(description="proportional gain K (m of spool per m of error)")
    ]
    imc_frequencies: list[Annotated[float, quantity("Hz", 1e-3, 1e6)]] = Field(
        min_length=1, description="frequencies the internal-model filters remove [Hz]", json_schema_extra={"unit": "Hz"}
    )
    imc_zeta: float = Field(gt=0, le=1, description="filter damping ζ (notch width)")
    imc_topology: Literal["plain", "modified"] = Field(
        default="plain",
        description="plain: the sources' filter (refused where Re T(jω) ≤ 0); modified: each filter's residue "
                    "rotated by arg T(jω) (SPEC §5.3)",
    )
    imc_fundamental: bool = Field(
        default=False, description="add an internal model at the reference frequency itself (exact tracking)"
    )
    imc_phases: list[Annotated[float, Field(ge=-180, le=180)]] | None = Field(
        default=None,
        description="compensation phase of each filter [deg] (harmonics, then the fundamental); "
                    "default: designed from T(jω)",
        json_schema_extra={"unit": "deg"},
    )
    waveform: WaveformConfig = Field(default_factory=WaveformConfig,
                                     description="shape of one period of the reference")
    tracking_orders: StrictInt = Field(
        default=6, ge=1, le=MAX_TRACKED_ORDERS,
        description="mold-tracking: the reference's orders 1..K the mold follows (an internal model each)")
    tracking_adaptation_rate: Annotated[
        Annotated[float, Field(gt=0)] | None,
        BeforeValidator(lambda v: None if v is None or v is False else to_si(v, "1/s")),
        Field(description="mold-tracking: rate μ at which the correction learns from the measured mold position "
                          "(false: the mold is not measured, the beam model alone)",
              json_schema_extra={"unit": "1/s"}),
    ] = 0.3
    tracking_estimation_rate: Annotated[
        float, quantity("1/s", 1e-3, 1e3),
        Field(description="mold-tracking: rate λ of the beam-response estimate from the measured positions"),
    ] = 1.0
    imc_follow_reference: bool = Field(
        default=True, description="filters stay on their harmonics when the reference frequency changes"
    )
    frequency_schedule: list[
        tuple[Annotated[float, quantity("s", 0.0, 1e9)], Annotated[float, quantity("Hz", 1e-3, 1e3)]]
    ] | None = Field(
        default=None,
        description="reference frequency over time, [[t s, f Hz], ...], piecewise linear; f at t = 0 must be "
                    "reference_frequency",
        json_schema_extra={"unit": "[s, Hz]"},
    )
    control_rate: Annotated[
        float, quantity("Hz", 1.0, 1e7), Field(description="controller sample rate (zero-order hold)")
    ]
    timing: Literal["discrete", "continuous"] = Field(description="controller in discrete or continuous time")
    match_resonance: Annotated[
        Annotated[float, Field(gt=0)] | None,
        BeforeValidator(lambda v: None if v is None or v is False else to_si(v, "Hz")),
        Field(description="tune the mold mass so the discretized beam resonates here (false: keep the mass)",
              json_schema_extra={"unit": "Hz"}),
    ] = None
    start: Literal["equilibrium", "pressures"] = Field(
        description="start at the computed static equilibrium or at servo.initial_pressure in both chambers"
    )
    casting_speed: Annotated[float, quantity("m/s", 1e-5, 1.0), Field(description="strand casting speed v_c")]
    integrator: Annotated[str, one_of("integrator", INTEGRATORS)] = Field(description="time integrator (the core's)")
    modal_cutoff: Annotated[
        float,
        quantity("Hz", 1.0, 1e9),
        Field(description="modal-etd2 keeps the mechanical modes below this frequency"),
    ]


    @field_validator("frequency_schedule")
    @classmethod
    def _increasing_times(cls, points):
        if points is not None:
            if not points:
                raise ValueError("give at least one [t, f] point or leave it out")
            times = [t for t, _ in points]
            if any(b < a for a, b in zip(times, times[1:])):
                raise ValueError("times must be in increasing order")
        return points

    @model_validator(mode="after")
    def _consistent_filters(self):
        if self.frequency_schedule is not None:
            f0 = self.scheduled_frequency(0.0)
            if abs(f0 - self.reference_frequency) > 1e-9 * self.reference_frequency:
                raise ValueError(f"frequency_schedule starts at {f0:g} Hz but reference_frequency is "
                                 f"{self.reference_frequency:g} Hz: they must agree at t = 0")
        frequencies = self.filter_frequencies
        if len(frequencies) > MAX_FILTERS:
            raise ValueError(f"imc_frequencies: {len(frequencies)} filters; at most {MAX_FILTERS} (the design checks "
                             "every filter's pole in the loop with all of them: 168 took 13 s on the development "
                             "machine)")
        # Neighbours in frequency order: twins found in n log n, not by comparing every pair.
        order = sorted(range(len(frequencies)), key=frequencies.__getitem__)
        for a, b in zip(order, order[1:]):
            f, g = frequencies[a], frequencies[b]
            if abs(g - f) <= 1e-9 * g:
                fundamental = max(a, b) == len(self.imc_frequencies)
                where = "the reference frequency (imc_fundamental)" if fundamental else "another filter"
                raise ValueError(f"imc_frequencies: {frequencies[max(a, b)]:g} Hz is also {where}: two internal "
                                 "models at one frequency make the design singular; give each filter its own "
                                 "frequency")
        # The core's rule (spec.rs), checked here in the configuration's keys and before a design of minutes.
        nyquist = 0.5 * self.control_rate
        points = self.frequency_schedule or [(0.0, self.reference_frequency)]
        top = max(f_hz for _, f_hz in points)
        if top >= nyquist:
            which = "frequency_schedule reaches" if self.frequency_schedule else "reference_frequency ="
            raise ValueError(f"operation.{which} {top:g} Hz: the reference must stay below the Nyquist frequency "
                             f"{nyquist:g} Hz of operation.control_rate = {self.control_rate:g} Hz")
        scale = top / points[0][1] if self.imc_follow_reference else 1.0
        for f in self.filter_frequencies if CONTROLLER_KINDS[self.controller][0] else ():
            if f * scale >= nyquist:
                moved = f" (it follows the reference up to {f * scale:g} Hz)" if scale != 1.0 else ""
                raise ValueError(f"operation.imc_frequencies: {f:g} Hz{moved} is not below the Nyquist frequency "
                                 f"{nyquist:g} Hz of operation.control_rate = {self.control_rate:g} Hz: a filter "
                                 "acts only below it")
        if self.controller == TRACKING_CONTROLLER and not self.imc_follow_reference:
            raise ValueError("operation.imc_follow_reference = false: the mold-tracking law's internal models sit on "
                             "the reference's orders and follow its frequency")
        if self.imc_phases is not None and len(self.imc_phases) != len(self.filter_frequencies):
            raise ValueError(f"imc_phases has {len(self.imc_phases)} values for {len(self.filter_frequencies)} "
                             "filters (imc_frequencies, then the fundamental if imc_fundamental)")
        return self

    @property
    def filter_frequencies(self) -> list[float]:
        """Every filter's frequency [Hz]: the harmonics, then the fundamental if asked. The mold-tracking law
        has its own: the reference's orders 2..K, then the fundamental."""
        if self.controller == TRACKING_CONTROLLER:
            f = self.reference_frequency
            return [k * f for k in range(2, self.tracking_orders + 1)] + [f]
        return list(self.imc_frequencies) + ([self.reference_frequency] if self.imc_fundamental else [])

    def served_frequencies(self) -> tuple[float, float]:
        """The reference frequencies [Hz] an operator may set while the plant is served: any in
        :data:`SERVED_FREQUENCIES_HZ` under P control; with designed filters the band of :data:`SERVED_BAND`
        around the design's frequency (``serve`` checks the design over it)."""
        lo, hi = SERVED_FREQUENCIES_HZ
        if not CONTROLLER_KINDS[self.controller][0]:
            return lo, hi
        f = self.reference_frequency
        return max(lo, f * (1 - SERVED_BAND)), min(hi, f * (1 + SERVED_BAND))

    def served_alphas(self) -> tuple[float, float] | None:
        """The α an operator may set on a served skewed waveform (None for another shape)."""
        if self.waveform.kind != "skewed" or self.waveform.alpha is None:
            return None
        a = self.waveform.alpha
        return max(-MAX_SKEW, a - SERVED_ALPHA_BAND), min(MAX_SKEW, a + SERVED_ALPHA_BAND)

    def scheduled_frequency(self, t: float) -> float:
        """Reference frequency [Hz] at time ``t`` (the core's piecewise-linear schedule)."""
        if self.frequency_schedule is None:
            return self.reference_frequency
        return float(SCHEDULE([(t_s, f_hz) for t_s, f_hz in self.frequency_schedule], np.array([float(t)]))[0][0])


#: Harmonic orders of the reference a run's summary analyses (moldosc.analysis.harmonics.DEFAULT_ORDERS).
ANALYSED_ORDERS = 6
#: The modal step's cut-off must lie this far above the highest analysed frequency (a mode near it shapes
#: the response there).
MODAL_CUTOFF_MARGIN = 2.0

#: Most internal-model filters a plant may have (see OperationConfig._consistent_filters).
MAX_FILTERS = 200


class DiscretizationConfig(Section):
    """Default discretized beam model of the plant."""

    model: Annotated[str, one_of("beam model", tuple(SCHEMES))] = Field(
        description="discretized beam model (spectral: n is the polynomial degree)"
    )
    # Strict: true is not 1 cell (Python's bool is an int), nor 4.0 a whole number of them.
    n: StrictInt = Field(ge=4, le=20000, description="cells per half beam")

    @model_validator(mode="after")
    def _spectral_degree(self):
        if self.model == "spectral" and self.n > SPECTRAL_MAX_DEGREE:
            raise ValueError(f"discretization.n = {self.n}: the spectral model's polynomial degree per half beam is "
                             f"at most {SPECTRAL_MAX_DEGREE} (its error falls to rounding well before, "
                             "docs/beam.md); use fewer")
        return self


class Calibration(Section):
    """Record of how a tuned preset value was obtained (SPEC §6.4)."""

    param: Literal["mold_mass", "inertia_factor", "mold_damping"]
    model: Annotated[str, one_of("model", ("analytic", *SCHEMES))]
    n: StrictInt | None = Field(default=None, ge=4, le=20000)
    target_resonance_hz: float | None = Field(default=None, gt=0)
    target_peak_gain: float | None = Field(default=None, gt=0)

    @model_validator(mode="after")
    def _one_target(self):
        if (self.target_resonance_hz is None) == (self.target_peak_gain is None):
            raise ValueError("calibration: give exactly one of target_resonance_hz and target_peak_gain")
        return self

    def describe(self) -> str:
        """The target in words, e.g. ``peak gain |x_m/x_p| 40`` or ``resonance 5.5 Hz``."""
        if self.target_peak_gain is not None:
            return f"peak gain |x_m/x_p| {self.target_peak_gain:g}"
        return f"resonance {self.target_resonance_hz:g} Hz"


@functools.lru_cache(maxsize=64)
def _held_at_rest(beam: BeamConfig, n: int, scheme: str, piston_mass: float) -> float:
    """The force [N] the servo holds with the plant at rest, as the core computes it for a run
    (``Plant::equilibrium``): the piston's and the piston end's weight less the beam's static force on the
    piston, for the configured discretization (the analytic beam where the core cannot build that one; the
    beam's own refusal then comes from what builds it)."""
    try:
        model = _core.FdBeam(beam.to_core(), n, scheme)
        _, _, force = model.static_response(0.0, beam.gravity)
        end_mass = model.piston_end_mass
    except _core.ParameterError:
        _, force = _core.analytic_static_gravity(beam.to_core())
        end_mass = 0.0
    return (piston_mass + end_mass) * beam.gravity - force


class EndStopsConfig(Section):
    """The cylinder's mechanical end stops: a stiff, damped contact at ``±position``."""

    model: Literal["auto", "contact", "error"] = Field(
        description="contact: the piston rests on a stop; error: a run ends where the piston reaches the stroke end; "
                    "auto: contact in serve and the FMU (a controller under test meets the stop), error offline")
    position: Annotated[float, quantity("m", 1e-6, 10.0), Field(description="where the piston meets a stop (±)")]
    stiffness: Annotated[float, quantity("N/m", 1e3, 1e13), Field(description="contact stiffness")]
    damping: Annotated[float, quantity("N*s/m", 0.0, 1e12), Field(description="contact damping")]

    def to_spec(self) -> dict[str, float]:
        """The core spec's ``plant.end_stops``."""
        return {"position_m": self.position, "stiffness_n_per_m": self.stiffness, "damping_n_s_per_m": self.damping}


class PlantConfig(Section):
    """A complete plant: what a preset or a user's file describes."""

    name: str
    description: str
    beam: BeamConfig
    servo: ServoConfig
    discretization: DiscretizationConfig
    operation: OperationConfig
    calibration: list[Calibration] = Field(default_factory=list)
    #: None (a file without the section): every run ends where the piston reaches the stroke end.
    end_stops: EndStopsConfig | None = None
    #: None: no friction between mold and strand.
    friction: FrictionConfig | None = None
    #: None: the observer's noise levels must be given another way (the friction command refuses).
    sensors: SensorConfig | None = None

    @model_validator(mode="after")
    def _stops_inside_the_stroke(self):
        stops, servo = self.end_stops, self.servo
        if stops is None:
            return self
        # The core's rule (spec.rs), with the user's keys: the piston pressed onto a stop by the servo's whole
        # pressure difference and the weight it holds (together at most twice a (P_s − P_t)) stays inside the
        # stroke, where the chamber model ends.
        if not stops.position < servo.half_stroke:
            raise ValueError(f"end_stops.position = {stops.position:g} m: must lie inside the stroke, below "
                             f"servo.half_stroke = {servo.half_stroke:g} m")
        force = 2.0 * servo.piston_area * (servo.supply_pressure - servo.tank_pressure)
        if stops.position + force / stops.stiffness >= servo.half_stroke:
            raise ValueError(f"end_stops.stiffness = {stops.stiffness:g} N/m: the servo's largest push {force:.0f} N "
                             f"presses the piston {force / stops.stiffness:.3g} m into a stop at {stops.position:g} m, "
                             f"beyond servo.half_stroke = {servo.half_stroke:g} m; at least "
                             f"{force / (servo.half_stroke - stops.position):.3g} N/m, or a stop further in")
        return self

    @model_validator(mode="after")
    def _reducible(self):
        d = self.discretization
        if self.operation.integrator == MODAL_INTEGRATOR and d.model.startswith("fd") and d.n > MODAL_MAX_CELLS:
            # Checked here as well as in the core: before the resonance matching spends minutes on the model.
            raise ValueError(f"discretization.n = {d.n}: modal-etd2 reduces an fd beam of at most {MODAL_MAX_CELLS} "
                             "cells per half beam (its subspace iteration converges no further); use fewer cells or "
                             "operation.integrator = \"rk4\"")
        return self

    @model_validator(mode="after")
    def _integrator_fits_the_timing(self):
        op = self.operation
        if op.timing == "continuous" and op.integrator == MODAL_INTEGRATOR and not CONTROLLER_KINDS[op.controller][2]:
            # The core's rule (simulation.rs): a continuous law needs the plant's full state at every substep.
            raise ValueError(f"operation.timing = \"continuous\" with operation.integrator = \"{MODAL_INTEGRATOR}\": "
                             "a controller in continuous time is integrated with the plant's whole state, which the "
                             "modal step does not carry; use operation.integrator = \"rk4\"")
        return self

    @model_validator(mode="after")
    def _modes_kept_cover_the_analysed_frequencies(self):
        op = self.operation
        if op.integrator != MODAL_INTEGRATOR:
            return self
        # The modal step keeps the modes below the cut-off and corrects the rest statically: a cut-off near or below
        # a frequency the run excites and analyses changes the response there (a tester's 1 Hz cut-off, below the
        # testbed's first mode at 9 Hz, moved the 2nd harmonic by 11 % without a word).
        points = op.frequency_schedule or [(0.0, op.reference_frequency)]
        fastest = max(f for _, f in points)
        top = fastest * ANALYSED_ORDERS
        filters = op.filter_frequencies if CONTROLLER_KINDS[op.controller][0] else []
        highest = max([top, *filters])
        if op.modal_cutoff < MODAL_CUTOFF_MARGIN * highest:
            # Named by what the user most likely changed: the frequency that set the need, not the cut-off.
            if highest == top:
                key = "operation.frequency_schedule" if op.frequency_schedule else "operation.reference_frequency"
                what = (f"{key} reaches {fastest:g} Hz: the run analyses its harmonics up to {ANALYSED_ORDERS} "
                        f"({top:g} Hz)")
                allowed = f"at most {op.modal_cutoff / (MODAL_CUTOFF_MARGIN * ANALYSED_ORDERS):.4g} Hz"
            else:
                key = "operation.imc_frequencies"
                what = f"{key} has a filter at {highest:g} Hz"
                allowed = f"filters at most {op.modal_cutoff / MODAL_CUTOFF_MARGIN:.4g} Hz"
            raise ValueError(f"{what}, and the modal step keeps the modes up to operation.modal_cutoff = "
                             f"{op.modal_cutoff:g} Hz, which must be at least {MODAL_CUTOFF_MARGIN:g} × that "
                             f"({MODAL_CUTOFF_MARGIN * highest:g} Hz): {allowed} with this cut-off, or raise "
                             "operation.modal_cutoff")
        return self

    @model_validator(mode="after")
    def _inside_the_stroke(self):
        amplitude, half_stroke = self.operation.reference_amplitude, self.servo.half_stroke
        lo, hi = self.operation.waveform.extent()
        reach = amplitude * max(-lo, hi)
        if reach >= half_stroke:
            shaped = "" if reach == amplitude else f" (its {self.operation.waveform.kind} waveform reaches {reach:g} m)"
            raise ValueError(f"operation.reference_amplitude = {amplitude:g} m{shaped}: the piston would leave its "
                             f"stroke; must be below servo.half_stroke = {half_stroke:g} m")
        return self

    @model_validator(mode="after")
    def _pressures_start_between_tank_and_supply(self):
        servo = self.servo
        if self.operation.start == "pressures" and not (
                servo.tank_pressure <= servo.initial_pressure <= servo.supply_pressure):
            raise ValueError(f"servo.initial_pressure = {servo.initial_pressure:g} Pa: a chamber's pressure lies "
                             f"between servo.tank_pressure = {servo.tank_pressure:g} Pa and servo.supply_pressure = "
                             f"{servo.supply_pressure:g} Pa")
        return self

    @model_validator(mode="after")
    def _servo_holds_the_weight(self):
        # The core's rule (plant.rs, Plant::equilibrium), checked here so that every command refuses such a
        # plant, not only the ones that simulate it: at rest the piston carries its own weight and what the beam
        # passes on through the pivot, which a (P_s − P_t) must exceed.
        servo = self.servo
        held = _held_at_rest(self.beam, self.discretization.n, self.discretization.model, servo.piston_mass)
        most = servo.piston_area * (servo.supply_pressure - servo.tank_pressure)
        try:
            servo.to_core().equilibrium(held)
        except _core.ParameterError:
            raise ValueError(f"at rest the piston carries {abs(held):.0f} N (its mass and the beam's and mold's "
                             "weight through the pivot), more than the servo can hold, servo.piston_area × "
                             f"(servo.supply_pressure − servo.tank_pressure) = {most:.0f} N: a lighter mold "
                             "(beam.mold_mass), or a larger supply pressure or piston area") from None
        return self

    def with_beam(self, **changes: float) -> PlantConfig:
        """A copy with some beam parameters replaced (validated again)."""
        return self.with_section("beam", **changes)

    def with_section(self, section: str, **changes: Any) -> PlantConfig:
        """A copy with some parameters of ``section`` replaced (validated again)."""
        data = self.model_dump()
        data[section].update(changes)
        return validate_plant(data, f"{self.name} (modified)")


def field_unit(field) -> str:
    """The unit of a configuration field (``-`` for a pure number)."""
    for item in field.metadata:
        if isinstance(item, Quantity):
            return "-" if item.unit == "1" else item.unit
    extra = field.json_schema_extra
    return extra["unit"] if isinstance(extra, dict) else "-"


def parameter_table(plant: PlantConfig) -> list[tuple[str, object, str, str]]:
    """Rows ``(key, value, unit, description)`` of every parameter of ``plant``."""
    rows = []
    for section in ("beam", "servo", "discretization", "operation", "end_stops", "friction", "sensors"):
        config = getattr(plant, section)
        if config is None:
            continue
        for name, field in type(config).model_fields.items():
            rows.append((f"{section}.{name}", getattr(config, name), field_unit(field), field.description or ""))
    return rows


def plant_differences(before: PlantConfig, after: PlantConfig) -> list[str]:
    """``key = value unit`` for every parameter (and the name) ``after`` changes from ``before``."""
    old = {key: value for key, value, _, _ in parameter_table(before)}
    out = [f"name = {after.name!r}"] if after.name != before.name else []
    for key, value, unit, _ in parameter_table(after):
        if value != old.get(key):
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            out.append(f"{key} = {shown}" + ("" if unit == "-" else f" {unit}"))
    return out


def list_presets() -> list[str]:
    """Names of the shipped presets."""
    folder = resources.files("moldosc") / "presets"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


#: Deepest nesting of tables and arrays a configuration file may have (a plant's is 2 or 3).
MAX_NESTING = 16


def _nesting(data: object) -> int:
    """How deeply tables and arrays nest in ``data`` (iteratively: no recursion limit to hit)."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if depth <= MAX_NESTING:
            children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else ()
            stack.extend((child, depth + 1) for child in children)
    return deepest


def _unclosed_string(text: str) -> tuple[int, int] | None:
    """Line and column (1-based) where a TOML string opens that is still open at the end of ``text``.

    tomllib reports a string never closed at the end of the document; the user needs the quote that
    opened it. Comments and the four kinds of string (basic and literal, single- and multi-line) are
    followed, a basic string's backslash escapes included.
    """
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end + 1
            continue
        if c not in "\"'":
            i += 1
            continue
        quote = c * 3 if text.startswith(c * 3, i) else c
        start, j = i, i + len(quote)
        while True:
            # Open at the end, or a single-line string cut by its line's end (tomllib looks for a literal
            # string's closing quote to the end of the document): the first string not closed is the one.
            if j >= n or (len(quote) == 1 and text[j] == "\n"):
                line = text.count("\n", 0, start) + 1
                return line, start - (text.rfind("\n", 0, start) + 1) + 1
            if c == '"' and text[j] == "\\":
                j += 2
            elif text.startswith(quote, j):
                # A multi-line string may end in one or two more quotes: they are its content.
                j += len(quote)
                while len(quote) == 3 and j < n and text[j] == c:
                    j += 1
                break
            else:
                j += 1
        i = j
    return None


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # A string never closed: tomllib reports the end of the document (or, for a single-line basic string,
        # its line's end); the quote that opened it is what to show.
        message = str(exc)
        cut = re.fullmatch(r"Illegal character '\\n' \(at line (\d+), column \d+\)", message)
        opened = _unclosed_string(text) if cut or "(at end of document)" in message else None
        if opened is not None and (cut is None or int(cut.group(1)) == opened[0]):
            raise ConfigError(f"{source}: not valid TOML (line {opened[0]}, column {opened[1]}: a string opened "
                              "here is never closed)") from None
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    except ValueError:  # Python reads at most 4300 digits of an integer
        raise ConfigError(f"{source}: an integer of more than 4300 digits; no parameter is that large") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ConfigError(f"{source}: arrays or tables nested too deeply to be a configuration") from None
    # Dotted keys (a.a.a…) nest without recursing in the parser, then in everything that copies the tables.
    if _nesting(data) > MAX_NESTING:
        raise ConfigError(f"{source}: tables or arrays nested more than {MAX_NESTING} deep; a configuration "
                          "nests 2 or 3 (section.key)")
    return data


@functools.cache
def _raw_preset(name: str) -> dict[str, Any]:
    if name not in list_presets():
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(list_presets())}")
    text = (resources.files("moldosc") / "presets" / f"{name}.toml").read_text(encoding="utf-8")
    return _read_toml(text, f"preset {name}")


def _resolve_base(data: dict[str, Any], source: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """Merge ``data`` onto the preset it names as ``base`` (recursively)."""
    data = copy.deepcopy(data)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{source}: `base` must be a preset name, got {base!r}")
    if base in seen:
        raise ConfigError(f"{source}: presets inherit in a cycle: {' -> '.join(seen + (base,))}")
    merged = _resolve_base(_raw_preset(base), f"preset {base}", seen + (base,))
    # A derived plant does not inherit the record of how its base was tuned.
    merged.pop("calibration", None)
    return _deep_merge(merged, data)


def _preset_data(name: str) -> dict[str, Any]:
    return _resolve_base(_raw_preset(name), f"preset {name}", (name,))


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


#: pydantic's words for a value of the wrong type, in the words of a TOML file.
_PLAIN_WORDS = (("Input should be", "must be"), ("a valid dictionary", "a section of keys (a TOML table)"),
                ("a valid number", "a number"), ("a valid integer", "a whole number"),
                ("a valid string", "text in quotes"), ("a valid boolean", "true or false"),
                ("a valid list", "a list [ … ]"),
                ("a number, unable to parse string as a number", "a plain number (this key takes no unit string)"),
                ("unable to parse string as a number", "not a number"),
                ("unable to parse string as an integer", "not a whole number"))


def _plain(msg: str) -> str:
    """A validation message without pydantic's type names (``or instance of OperationConfig``)."""
    msg = re.sub(r",? or instance of \w+", "", msg)
    for theirs, ours in _PLAIN_WORDS:
        msg = msg.replace(theirs, ours)
    return msg


def _shown(value: Any) -> str:
    """A value as the user wrote it: TOML's dates and times in its own notation, not as Python's repr."""
    if isinstance(value, bool):
        return "true" if value else "false"
    text = value.isoformat() if isinstance(value, datetime.date | datetime.time) else repr(value)
    return text if len(text) <= 60 else text[:59] + "…"


def _format_errors(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        if not key:
            # A check across sections: its message names the keys.
            lines.append(e["msg"].removeprefix("Value error, "))
        elif e["type"] == "extra_forbidden":
            lines.append(f"{key}: unknown key")
        elif e["type"] == "missing":
            lines.append(f"{key}: missing")
        else:
            msg = _plain(e["msg"].removeprefix("Value error, "))
            value = e.get("input")
            shown = _shown(value)
            # A whole section failing a cross-field check: the message names the fields.
            if isinstance(value, dict):
                lines.append(msg if msg.startswith(f"{key}.") else f"{key}: {msg}")
            else:
                lines.append(f"{key} = {shown}: {msg}")
    # One line: the first problem in full, the others by key (a long list reads as noise at a prompt).
    more = [line.split(" = ", 1)[0].split(": ", 1)[0] for line in lines[1:]]
    tail = f" (and {len(more)} more: {', '.join(more)})" if more else ""
    return f"{source}: {lines[0]}{tail}"


def validate_plant(data: dict[str, Any], source: str) -> PlantConfig:
    """``data`` as a plant, or a :class:`ConfigError` naming ``source`` and every bad key."""
    try:
        return PlantConfig.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]["loc"]
        raise ConfigError(_format_errors(err, source), key=".".join(str(p) for p in first) or None) from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``section.key=value`` into the key path and a TOML-parsed value.

    Values that are not TOML literals (``200GPa``) are kept as strings, which
    the unit-aware fields accept.
    """
    key, sep, raw = text.partition("=")
    path = [p.strip() for p in key.split(".")]
    if not sep or not all(path) or not raw.strip():
        raise ConfigError(f"override {text!r}: expected section.key=value, e.g. beam.mold_mass=2300", key="override")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):
        value = raw.strip()
    except RecursionError:
        raise ConfigError(f"override {text[:60]!r}: the value is nested too deeply", key="override") from None
    else:
        # A number on the command line is written as on every flag (errors.plain_number): TOML would also read
        # 4_6 as 46 and 0x10 as 16, a typing slip taken for a value. TOML files keep TOML's syntax.
        outside_strings = re.sub(r'"(?:[^"\\]|\\.)*"|\'[^\']*\'', '""', raw)
        odd = re.search(r"\d_\d|\b0[xob][0-9a-fA-F_]", outside_strings)
        if odd is not None:
            token = re.search(r"[+-]?[0-9A-Za-z_.+-]*" + re.escape(odd.group()) + r"[0-9A-Za-z_.]*", outside_strings)
            shown = token.group() if token else odd.group()
            raise ConfigError(f"override {quoted(text)}: {shown!r} is not a number as --set takes it; write plain "
                              "decimal digits with a point and an exponent (46, 4.6, 4.6e1), no underscores or "
                              "0x/0o/0b prefixes", key="override")
    return path, value


def load_preset(name: str) -> PlantConfig:
    """The shipped preset ``name``, validated."""
    return validate_plant(copy.deepcopy(_preset_data(name)), f"preset {name}")


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """``data`` (a configuration's tables, changed in place and returned) with each ``section.key=value`` of
    ``overrides`` set; a key set twice is refused."""
    given: dict[str, str] = {}
    for text in overrides:
        path_keys, value = parse_override(text)
        dotted = ".".join(path_keys)
        if dotted in given:
            # The later would silently win; an option and a --set of one key are the usual way to get here.
            raise ConfigError(f"{dotted} is set twice ({given[dotted]!r} and {text!r}; an option such as --n or "
                              "--rate sets it too): give it once", key="override")
        given[dotted] = text
        node = data
        for k in path_keys[:-1]:
            child = node.setdefault(k, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override {text!r}: {k!r} is not a section", key="override")
            node = child
        node[path_keys[-1]] = value
        if path_keys[0] == "beam":
            # Changing the beam invalidates the record of how it was tuned.
            data.pop("calibration", None)
    return data


def load_plant(
    preset: str | None = None,
    config_file: str | Path | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> PlantConfig:
    """Build a plant from a preset, a user's TOML file on top, then overrides.

    Parameters
    ----------
    preset
        Name of a shipped preset (see :func:`list_presets`).
    config_file
        A TOML file with the same sections; it may name its own ``base``.
    overrides
        ``section.key=value`` strings applied last.
    """
    if preset is None and config_file is None:
        raise ConfigError("give a preset name or a configuration file (TOML)", key="config_file")
    data: dict[str, Any] = copy.deepcopy(_preset_data(preset)) if preset else {}
    source = f"preset {preset}" if preset else ""
    if config_file is not None:
        path = check_input_file(config_file, "config_file", TEXT_INPUT_BYTES)
        try:
            # A byte-order mark (Windows editors write one) is not part of the TOML: dropped, as the CSV reader does.
            text = path.read_text(encoding="utf-8-sig")
        except OSError as exc:
            raise ConfigError(f"config_file = {str(path)!r}: cannot read ({exc.strerror})", key="config_file") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config_file = {str(path)!r}: not UTF-8 text (byte {exc.start}); a configuration is "
                              "a TOML file", key="config_file") from None
        raw = _read_toml(text, str(path))
        base = raw.get("base")
        if preset is not None and base is not None and base != preset:
            # Merged onto the preset, the file's own base would replace it silently: another plant under its name.
            raise ConfigError(f"config_file = {str(path)!r} starts from base = {base!r}, not from the preset "
                              f"{preset!r} it is given with: give the file alone, or one with base = {preset!r}",
                              key="config_file")
        user = _resolve_base(raw, str(path))
        data = _deep_merge(data, user)
        source = f"{source} + {path}" if source else str(path)
    data = apply_overrides(data, overrides)
    # The source names the preset and the file; an override's error names its key, which the user typed (or a
    # flag that sets it, which the CLI shows), so listing the overrides would only repeat them, flags as keys.
    return validate_plant(data, source)
