"""The core's tables, read once: channels with units, beam schemes,
controller kinds and integrators. Python keeps no copy of its own."""

from __future__ import annotations

from moldosc import _core

__all__ = ["CHANNEL_UNITS", "CONTROLLER_KINDS", "EXTERNAL_CONTROLLER", "INTEGRATORS", "MODAL_INTEGRATOR",
           "MAX_SKEW", "MODAL_MAX_CELLS", "MODAL_SCHEMES", "SECONDS_PER_VALUE", "SCHEMES", "SCHEDULE",
           "SPECTRAL_MAX_DEGREE"]

#: Recorded channel → unit, in recording order.
CHANNEL_UNITS: dict[str, str] = {name: unit for name, unit, _ in _core.channel_table()}

#: Beam scheme → whether it has the modal reduction (``modal-etd2``).
SCHEMES: dict[str, bool] = {name: modal for name, modal, _ in _core.beam_schemes()}
MODAL_SCHEMES: tuple[str, ...] = tuple(name for name, modal in SCHEMES.items() if modal)

#: Controller kind → (has filters, runs in continuous time, is external).
CONTROLLER_KINDS: dict[str, tuple[bool, bool, bool]] = {
    name: (filters, continuous, external) for name, filters, continuous, external, _ in _core.controller_kinds()
}
#: The kind whose command is set from outside (co-simulation, production controllers).
EXTERNAL_CONTROLLER: str = next(name for name, (_, _, external) in CONTROLLER_KINDS.items() if external)

#: Integrator names; the first with a modal reduction is the fast one the linear analyses need.
INTEGRATORS: tuple[str, ...] = tuple(_core.integrators())
MODAL_INTEGRATOR: str = _core.MODAL_INTEGRATOR

#: Cells per half beam of an fd model the modal integrator can reduce (the core refuses more).
MODAL_MAX_CELLS: int = _core.MODAL_MAX_CELLS

#: Highest polynomial degree per half beam of the spectral model (the core refuses more).
SPECTRAL_MAX_DEGREE: int = _core.SPECTRAL_MAX_DEGREE

#: Cost of advancing one state value by one substep [s], the core's work estimate (measured: rk4 on fd
#: n = 600, 4800 values, 64 µs a substep).
SECONDS_PER_VALUE: float = _core.SECONDS_PER_VALUE

#: Largest |α| of a skewed waveform (the core refuses more: one half-stroke would be instantaneous).
MAX_SKEW: float = _core.MAX_SKEW

#: Vectorised piecewise-linear frequency schedule: ``SCHEDULE(points, t) -> (f [Hz], phase [rad])``.
SCHEDULE = _core.frequency_schedule
