"""Figures from analysis data objects. Plotting never recomputes physics."""

from moldosc.plotting.beam import discretization_plot, frequency_response_plot, save_figure

__all__ = ["discretization_plot", "frequency_response_plot", "save_figure"]
