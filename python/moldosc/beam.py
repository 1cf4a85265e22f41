"""Beam models: thin façades over the core returning NumPy/SciPy objects.

Two kinds of model share one interface (:class:`BeamModel`): the analytical
continuous beam (SPEC §2.1, the accuracy reference) and the finite-difference
beams (SPEC §2.2). Use :func:`beam_model` to build the one a plant asks for.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from moldosc import _core
from moldosc.arguments import between, checked, one_of, shown
from moldosc.config import BeamConfig, DiscretizationConfig, PlantConfig
from moldosc.errors import ConfigError

__all__ = [
    "AnalyticBeam",
    "BeamModel",
    "FdBeam",
    "MODEL_NAMES",
    "StateSpaceModel",
    "StaticSag",
    "CELLS",
    "beam_model",
    "shear_cutoff_hz",
]

#: Names accepted by :func:`beam_model`.
MODEL_NAMES = ("analytic", *_core.fd_schemes())


def _cells_range() -> tuple[int, int]:
    """The cells per half beam a discretized model may have: the configuration's own limits of
    ``discretization.n`` (one place; the core refuses the same)."""
    meta = DiscretizationConfig.model_fields["n"].metadata
    return (next(int(m.ge) for m in meta if hasattr(m, "ge")), next(int(m.le) for m in meta if hasattr(m, "le")))


#: Lowest and highest ``n`` of a finite-difference or spectral model.
CELLS: tuple[int, int] = _cells_range()


class BeamModel(Protocol):
    """What every beam model offers."""

    name: str
    config: BeamConfig

    def response(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x_m/x_p, F_b/x_p)`` at complex frequencies ``s`` [rad/s]."""

    @property
    def label(self) -> str:
        """Short human-readable name, e.g. ``fd n=35``."""

    @property
    def seconds_per_point(self) -> float:
        """About how long one frequency of :meth:`response` takes [s] (to announce long work)."""


def _as_s(s: np.ndarray | complex) -> np.ndarray:
    """``s`` as the core takes it: a contiguous 1-D complex array, each value finite (a NaN frequency gave a
    NaN response, a string a TypeError from NumPy)."""
    try:
        values = np.ascontiguousarray(np.atleast_1d(np.asarray(s, dtype=np.complex128)))
    except (TypeError, ValueError):
        raise ConfigError(f"response(): s = {shown(s)}: must be complex frequencies [rad/s], a number or an array "
                          "of them", key="s") from None
    if not np.isfinite(values).all():
        bad = values[~np.isfinite(values)][0]
        raise ConfigError(f"response(): s = {shown(s)}: must be finite frequencies (holds {bad})", key="s")
    return values


@dataclasses.dataclass(frozen=True)
class StaticSag:
    """Static gravity deflection with the piston end held at ``x_p``.

    Attributes
    ----------
    mold_m : float
        Mold position [m] (negative: the mold end sags).
    piston_force_n : float
        Force of the beam on the piston [N].
    """

    mold_m: float
    piston_force_n: float


class AnalyticBeam:
    """The continuous two-span Timoshenko beam of SPEC §2.1."""

    name = "analytic"
    #: One frequency: an 8 × 8 solve (measured 1.6 µs).
    seconds_per_point = 1.6e-6

    @checked
    def __init__(self, config: BeamConfig):
        self.config = config
        self._params = config.to_core()

    @property
    def label(self) -> str:
        return "analytic"

    def response(self, s):
        return _core.analytic_response(self._params, _as_s(s))

    def static_sag(self) -> StaticSag:
        """Closed-form sag under gravity (unit-load method), piston held at 0."""
        mold, force = _core.analytic_static_gravity(self._params)
        return StaticSag(mold, force)


@dataclasses.dataclass(frozen=True)
class StateSpaceModel:
    """``Ẋ = A X + B u``, ``y = C X + D u`` of a discretized beam.

    Inputs ``u = [x_p (m), g (m/s²)]``; outputs ``y = [x_m (m), ẋ_m (m/s),
    F_b (N)]``; state ``X = [q, q̇]`` with ``q`` the unknowns of the beam in
    position order. Matrices are SciPy CSR; :meth:`dense` gives NumPy arrays.
    """

    A: sp.csr_matrix
    B: sp.csr_matrix
    C: sp.csr_matrix
    D: sp.csr_matrix
    input_names: tuple[str, ...] = ("x_p", "g")
    output_names: tuple[str, ...] = ("x_m", "v_m", "F_b")

    def dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.A.toarray(), self.B.toarray(), self.C.toarray(), self.D.toarray()

    def to_control(self):
        """The model as a ``control.StateSpace`` (needs python-control)."""
        try:
            import control
        except ImportError:
            raise ImportError("python-control is not installed: pip install control") from None
        return control.StateSpace(*self.dense(), inputs=list(self.input_names), outputs=list(self.output_names))


def _csr(t: dict) -> sp.csr_matrix:
    return sp.coo_matrix((t["values"], (t["rows"], t["cols"])), shape=tuple(t["shape"])).tocsr()


#: Measured seconds of one response point: fd 1.05e-7 per unknown (n = 200), spectral 2.6e-10 per unknown³.
FD_SECONDS_PER_DOF = 1.05e-7
SPECTRAL_SECONDS_PER_DOF3 = 2.6e-10


class FdBeam:
    """A finite-difference beam (SPEC §2.2) with ``n`` cells per half beam."""

    def __init__(self, config: BeamConfig, n: int, scheme: str = "fd"):
        self.config = config
        self.name = scheme
        self.n = n
        self._core = _core.FdBeam(config.to_core(), n, scheme)

    # The core's own refusal of n names it in Rust's words, and is no MoldoscError: the range is checked first.
    __init__ = checked(__init__, n=between(*CELLS), scheme=one_of(_core.fd_schemes, "a discretized model"))

    @property
    def label(self) -> str:
        return f"{self.name} n={self.n}"

    def response(self, s):
        return self._core.response(_as_s(s))

    @property
    def seconds_per_point(self) -> float:
        """About how long one frequency of :meth:`response` takes [s] on the development machine: the fd
        schemes solve a banded system (fd n = 200: 0.084 ms), the spectral one a dense one (n = 96, 384
        unknowns: 14.5 ms), so that a long sweep or tuning can be announced."""
        dofs = len(self.dof_positions)
        return SPECTRAL_SECONDS_PER_DOF3 * dofs**3 if self.name == "spectral" else FD_SECONDS_PER_DOF * dofs

    @property
    def dof_positions(self) -> np.ndarray:
        """Position of each unknown along the beam, −l (piston) … +l (mold) [m]."""
        return self._core.dof_positions

    @property
    def dof_fields(self) -> list[str]:
        """``"y"`` (displacement, m) or ``"psi"`` (angle, rad) for each unknown."""
        return self._core.dof_fields

    @property
    def mold_dof(self) -> int:
        return self._core.mold_dof

    @property
    def piston_end_mass(self) -> float:
        """Beam mass on the prescribed piston-end node [kg] (belongs to the piston)."""
        return self._core.piston_end_mass

    def state_space(self) -> StateSpaceModel:
        m = self._core.state_space()
        return StateSpaceModel(_csr(m["A"]), _csr(m["B"]), _csr(m["C"]), _csr(m["D"]))

    def second_order(self) -> dict[str, np.ndarray | sp.csr_matrix]:
        """``M q̈ + C q̇ + K q = b_p x_p + b_g g``: diagonals of M and C, K (CSR), loads."""
        m = self._core.second_order()
        return {
            "mass": m["mass"],
            "damping": m["damping"],
            "stiffness": _csr(m["stiffness"]),
            "load_piston": m["load_piston"],
            "load_gravity": m["load_gravity"],
        }

    @checked
    def static_sag(self, x_p: float = 0.0) -> StaticSag:
        """Static deflection under the preset's gravity with the piston held at ``x_p`` [m]."""
        _, mold, force = self._static(x_p, "static_sag")
        return StaticSag(mold, force)

    @checked
    def static_deflection(self, x_p: float = 0.0) -> np.ndarray:
        """All unknowns of the static solution (see :attr:`dof_positions`)."""
        q, _, _ = self._static(x_p, "static_deflection")
        return q

    def _static(self, x_p: float, method: str) -> tuple[np.ndarray, float, float]:
        # A linear beam's piston end moves by a small part of its length; far beyond (1e289 m) the solution
        # overflows into NaN, which would be returned as a sag.
        if abs(x_p) > self.config.half_length:
            raise ConfigError(f"FdBeam.{method}(): x_p = {x_p!r}: must be within ±{self.config.half_length:g} m "
                              "(the beam's half length; the linear beam holds for small displacements)", key="x_p")
        return self._core.static_response(x_p, self.config.gravity)


def shear_cutoff_hz(beam: BeamConfig) -> float:
    """Cut-off of the Timoshenko beam's second (shear) spectrum [Hz].

    ``ω_c = √(k'GA / (ρ k I))``: there a wavelength is 2π radii of gyration
    of the section, and the beam theory (plane sections, one shear
    coefficient) stops describing the structure: above it a model's response
    is an artefact of the theory, not of the plant.
    """
    return math.sqrt(beam.shear_coefficient * beam.shear_modulus * beam.area
                     / (beam.density * beam.inertia_factor * beam.second_moment)) / (2 * math.pi)


def beam_model(plant: PlantConfig | BeamConfig, model: str | None = None, n: int | None = None) -> BeamModel:
    """The beam model named ``model`` (default: the plant's discretization).

    Parameters
    ----------
    plant
        A plant (its ``discretization`` gives defaults) or just its beam section.
    model
        ``"analytic"``, ``"fd"`` or ``"fd-collocated"``.
    n
        Cells per half beam of a finite-difference model.
    """
    beam = plant.beam if isinstance(plant, PlantConfig) else plant
    disc = plant.discretization if isinstance(plant, PlantConfig) else None
    model = model or (disc.model if disc else "analytic")
    if model not in MODEL_NAMES:
        raise ConfigError(f"model = {model!r}: must be one of {', '.join(MODEL_NAMES)}")
    if model == "analytic":
        if n is not None:
            raise ConfigError(f"n = {n}: the analytic model is continuous and has no cells; leave n out or choose "
                              "a discretized model", key="cells")
        return AnalyticBeam(beam)
    if n is None:
        if disc is None:
            raise ConfigError("n: a finite-difference model needs the number of cells per half beam")
        n = disc.n
    return FdBeam(beam, n, model)


#: The mold-tracking law interpolates the beam's response linearly between tabulated frequency scales; the table
#: is refined until the interpolation errs by less than this share of the response anywhere (checked at the
#: midpoints): dense where a resonance turns the response, sparse elsewhere.
RESPONSE_TOLERANCE = 1e-4
#: Points a table starts from, and the most one order's table may hold (a spec file stays well under 1 MiB).
RESPONSE_START_POINTS = 33
RESPONSE_MAX_POINTS = 2000


def lever_ratio(plant: PlantConfig) -> float:
    """``H(0)``: the mold's static displacement per piston displacement of the plant's beam model [-]."""
    return float(beam_model(plant).response(np.array([0j]))[0][0].real)


def tracking_response(plant: PlantConfig, orders: int, scales: tuple[float, float]) -> list[list[list[float]]]:
    """The beam model's ``x_m/x_p`` at ``k f₀ s`` for ``k = 1 … orders`` and frequency scales ``s`` spanning
    ``scales`` (``f₀`` the reference frequency): ``[[[s, Re H, Im H], ...] per order]``, the mold-tracking
    law's table, refined where linear interpolation misses the response by more than
    :data:`RESPONSE_TOLERANCE` of its size."""
    lo, hi = scales
    model = beam_model(plant)
    f0 = plant.operation.reference_frequency
    out = []
    for k in range(1, orders + 1):
        def response(s: np.ndarray, k: int = k) -> np.ndarray:
            return model.response(2j * np.pi * k * f0 * np.asarray(s))[0]

        if hi <= lo:
            grid, h = np.array([lo]), response(np.array([lo]))
        else:
            grid = np.linspace(lo, hi, RESPONSE_START_POINTS)
            h = response(grid)
            size = float(np.max(np.abs(h)))
            while True:
                mids = 0.5 * (grid[1:] + grid[:-1])
                at_mids = response(mids)
                # Relative to the response there (where it is 1/1000 of its largest, to that).
                off = np.abs(at_mids - 0.5 * (h[1:] + h[:-1])) > RESPONSE_TOLERANCE * np.maximum(np.abs(at_mids),
                                                                                             1e-3 * size)
                if not off.any():
                    break
                if grid.size + int(off.sum()) > RESPONSE_MAX_POINTS:
                    raise ConfigError(f"the beam's response at order {k} over the frequency scales {lo:g} … {hi:g} "
                                      f"needs more than {RESPONSE_MAX_POINTS} points to be interpolated to "
                                      f"{RESPONSE_TOLERANCE:g}: narrow the frequency schedule",
                                      key="frequency_schedule")
                order = np.argsort(np.concatenate([grid, mids[off]]))
                grid = np.concatenate([grid, mids[off]])[order]
                h = np.concatenate([h, at_mids[off]])[order]
        out.append([[float(s), float(z.real), float(z.imag)] for s, z in zip(grid, h)])
    return out
