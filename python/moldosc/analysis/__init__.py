"""Analyses of moldosc models; each returns a data object (see ``to_dict``)."""

from moldosc.analysis.discretization import DiscretizationRow, DiscretizationStudy, discretization_study
from moldosc.analysis.freqresp import FrequencyResponse, Peak, frequency_response, resonance
from moldosc.analysis.modes import AnalyticMode, ModalAnalysis, Mode, analytic_modes, analytic_pole, lowest_modes, modes
from moldosc.analysis.tuning import TUNABLE, TuningResult, tune

__all__ = [
    "AnalyticMode",
    "DiscretizationRow",
    "DiscretizationStudy",
    "FrequencyResponse",
    "ModalAnalysis",
    "Mode",
    "Peak",
    "TUNABLE",
    "TuningResult",
    "analytic_modes",
    "analytic_pole",
    "discretization_study",
    "frequency_response",
    "lowest_modes",
    "modes",
    "resonance",
    "tune",
]
