"""Figures from analysis data objects. Plotting never recomputes physics."""

from moldosc.plotting.beam import discretization_plot, frequency_response_plot, save_figure
from moldosc.plotting.oscillation import mold_velocity_plot, positions_plot, scheduling_plot, spectra_plot
from moldosc.plotting.waveform import cycle_error_plot, error_harmonics_plot, mold_period_plot, waveform_shapes_plot

__all__ = [
    "cycle_error_plot",
    "error_harmonics_plot",
    "mold_period_plot",
    "waveform_shapes_plot",
    "discretization_plot",
    "frequency_response_plot",
    "mold_velocity_plot",
    "positions_plot",
    "save_figure",
    "scheduling_plot",
    "spectra_plot",
]
