"""moldosc: software testbed for continuous-casting mold oscillation systems.

The physics runs in the Rust core (``moldosc._core``); this package holds the
configuration, the analyses (which return data objects), plots and reports.
"""

from collections.abc import Callable as _Callable
from sys import float_info as _float_info
from typing import ParamSpec as _ParamSpec
from typing import TypeVar as _TypeVar

from moldosc._core import __version__
from moldosc.analysis import (
    DiscretizationStudy,
    FrequencyResponse,
    ModalAnalysis,
    TuningResult,
    analytic_modes,
    discretization_study,
    frequency_response,
    modes,
    resonance,
    tune,
)
from moldosc.analysis.casting import CastingMetrics, casting_metrics
from moldosc.analysis.condition import ConditionCheck, check_condition
from moldosc.analysis.diagnosis import Diagnosis, diagnose_signals
from moldosc.analysis.harmonics import HarmonicAnalysis, Spectrum, harmonic_analysis, spectrum
from moldosc.analysis.summary import OscillationSummary, summarize
from moldosc.arguments import Rule as _Rule
from moldosc.arguments import above as _above
from moldosc.arguments import at_least as _at_least
from moldosc.arguments import between as _between
from moldosc.arguments import checked as _arguments_checked
from moldosc.arguments import one_of as _one_of
from moldosc.beam import CELLS as _CELLS
from moldosc.beam import AnalyticBeam, FdBeam, StateSpaceModel, beam_model
from moldosc.case import FilterCase, run_filter_case
from moldosc.config import PlantConfig, list_presets, load_plant, load_preset
from moldosc.design import ConditionViolated, FilterDesign, design_filters
from moldosc.engine import RunResult, RunSpec, build_spec, read_spec
from moldosc.errors import ConfigError, MoldoscError, ParameterError, SimulationDiverged, TuningError
from moldosc.prepare import Prepared, prepare
from moldosc.simulate import SimulationResult, default_duration, simulate, simulate_spec
from moldosc.sweeps.cluster import RemoteCluster as _RemoteCluster
from moldosc.sweeps.robustness import RobustnessResult, robustness
from moldosc.sweeps.space import ParameterSpace, space_of
from moldosc.sweeps.sweep import SweepResult, sweep
from moldosc.tables import INTEGRATORS as _INTEGRATORS
from moldosc.tables import SCHEMES as _SCHEMES

# Every function the façade exports checks its call against its own signature first (moldosc.arguments): a
# wrong type, a misspelt keyword or NaN is one line of ConfigError naming the argument, not a TypeError from
# deep inside. The rules are the limits a type does not say; what a function checks itself is left to it.
# The modules' own functions stay unwrapped: the library's internal calls pay nothing.

_P = _ParamSpec("_P")
_R = _TypeVar("_R")
_EPS = _float_info.epsilon
_preset = _one_of(list_presets, "a shipped preset")
_positive, _count = _above(0), _at_least(1)
# A scheduler is annotated Any (a distributed.Client is not imported until a sweep runs): what it may be.
_scheduler = _Rule(lambda v: isinstance(v, str | _RemoteCluster) or callable(getattr(v, "scheduler_info", None)),
                   "'local', 'serial', a scheduler's address, a RemoteCluster or a distributed.Client")


def _checked(func: _Callable[_P, _R], /, **rules: _Rule) -> _Callable[_P, _R]:
    """``func`` checked (:func:`moldosc.arguments.checked`), found by pickle under ``moldosc``."""
    wrapped = _arguments_checked(func, **rules)
    wrapped.__module__ = __name__
    return wrapped


analytic_modes = _checked(analytic_modes, fmax_hz=_positive, seed_cells=_between(*_CELLS))
beam_model = _checked(beam_model, n=_between(*_CELLS))
build_spec = _checked(build_spec, integrator=_one_of(lambda: list(_INTEGRATORS), "an integrator"),
                      max_step=_positive, duration_s=_positive)
casting_metrics = _checked(casting_metrics, frequency_hz=_positive, casting_speed=_positive, periods=_count)
check_condition = _checked(check_condition, probe_amplitude=_positive)
default_duration = _checked(default_duration, law_decay=_positive)
design_filters = _checked(design_filters)
diagnose_signals = _checked(diagnose_signals, orders=_count)
discretization_study = _checked(discretization_study, ns=_between(*_CELLS),
                                model=_one_of(lambda: list(_SCHEMES), "a discretized model"))
frequency_response = _checked(frequency_response)
harmonic_analysis = _checked(harmonic_analysis, fundamental_hz=_positive, periods=_count, orders=_count)
list_presets = _checked(list_presets)
load_plant = _checked(load_plant, preset=_preset)
load_preset = _checked(load_preset, name=_preset)
modes = _checked(modes)
prepare = _checked(prepare)
read_spec = _checked(read_spec)
resonance = _checked(resonance)
robustness = _checked(robustness, samples=_count, workers=_count, scheduler=_scheduler)
run_filter_case = _checked(run_filter_case)
simulate = _checked(simulate)
simulate_spec = _checked(simulate_spec)
space_of = _checked(space_of, samples=_at_least(0), seed=_at_least(0))
spectrum = _checked(spectrum, fundamental_hz=_positive, periods=_count, fmax_hz=_positive, points_per_bin=_count)
summarize = _checked(summarize, fundamental_hz=_positive, casting_speed=_positive, periods=_count,
                     reference_amplitude=_at_least(0), resolution=_at_least(0))
sweep = _checked(sweep, workers=_count, scheduler=_scheduler)
# Root finding cannot ask for less than a few rounding errors (SciPy's brentq refuses below 4 ε, a ValueError).
tune = _checked(tune, rtol=_at_least(4 * _EPS))

__all__ = [
    "ParameterSpace",
    "RobustnessResult",
    "SweepResult",
    "robustness",
    "space_of",
    "sweep",
    "ConditionCheck",
    "ConditionViolated",
    "Diagnosis",
    "FilterDesign",
    "check_condition",
    "design_filters",
    "diagnose_signals",
    "AnalyticBeam",
    "CastingMetrics",
    "FilterCase",
    "HarmonicAnalysis",
    "OscillationSummary",
    "SimulationDiverged",
    "SimulationResult",
    "Prepared",
    "RunResult",
    "RunSpec",
    "build_spec",
    "prepare",
    "read_spec",
    "simulate_spec",
    "Spectrum",
    "casting_metrics",
    "default_duration",
    "harmonic_analysis",
    "run_filter_case",
    "simulate",
    "spectrum",
    "summarize",
    "ConfigError",
    "DiscretizationStudy",
    "FdBeam",
    "FrequencyResponse",
    "ModalAnalysis",
    "MoldoscError",
    "ParameterError",
    "PlantConfig",
    "StateSpaceModel",
    "TuningError",
    "TuningResult",
    "__version__",
    "analytic_modes",
    "beam_model",
    "discretization_study",
    "frequency_response",
    "list_presets",
    "load_plant",
    "load_preset",
    "modes",
    "resonance",
    "tune",
]
