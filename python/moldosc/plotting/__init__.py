"""Figures from analysis data objects. Plotting never recomputes physics."""

from moldosc.plotting.beam import discretization_plot, frequency_response_plot, save_figure
from moldosc.plotting.oscillation import mold_velocity_plot, positions_plot, scheduling_plot, spectra_plot

__all__ = [
    "discretization_plot",
    "frequency_response_plot",
    "mold_velocity_plot",
    "positions_plot",
    "save_figure",
    "scheduling_plot",
    "spectra_plot",
]
