"""Sweeps and robustness studies of a plant and its filter design, on Dask.

* :func:`sweep`: every point of a grid or a sample of configuration keys, run and measured, as a table
  (:mod:`~moldosc.sweeps.space` the points, :mod:`~moldosc.sweeps.evaluate` one sample,
  :mod:`~moldosc.sweeps.cluster` where batches run, :mod:`~moldosc.sweeps.store` the Parquet file);
* :func:`robustness`: the filters designed once at nominal, held fixed while the plant varies: the band of
  each quantity where the loop stays stable and the harmonic removed, jointly and per ζ.
"""

from moldosc.sweeps.space import ParameterSpace, space_of
from moldosc.sweeps.sweep import SweepResult, sweep

# The study is imported from moldosc.sweeps.robustness (its module's name) or as moldosc.robustness.
__all__ = ["ParameterSpace", "SweepResult", "space_of", "sweep"]
