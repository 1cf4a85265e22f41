"""moldosc: software testbed for continuous-casting mold oscillation systems.

The physics runs in the Rust core (``moldosc._core``); this package holds the
configuration, the analyses (which return data objects), plots and reports.
"""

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
from moldosc.beam import AnalyticBeam, FdBeam, StateSpaceModel, beam_model
from moldosc.case import FilterCase, run_filter_case
from moldosc.config import PlantConfig, list_presets, load_plant, load_preset
from moldosc.design import ConditionViolated, FilterDesign, design_filters
from moldosc.engine import RunResult, RunSpec, build_spec, read_spec
from moldosc.errors import ConfigError, MoldoscError, ParameterError, SimulationDiverged, TuningError
from moldosc.prepare import Prepared, prepare
from moldosc.simulate import SimulationResult, default_duration, simulate, simulate_spec
from moldosc.sweeps.robustness import RobustnessResult, robustness
from moldosc.sweeps.space import ParameterSpace, space_of
from moldosc.sweeps.sweep import SweepResult, sweep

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
