"""Cost of one FMU communication step, seen from an importer (FMPy through
ctypes) and, for comparison, of the same step inside the core."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from moldosc.config import load_preset

__all__ = ["FmuStepCost", "fmu_step_cost"]


@dataclasses.dataclass(frozen=True)
class FmuStepCost:
    controller: str
    steps: int
    median_us: float
    p999_us: float
    worst_us: float
    core_median_us: float

    @property
    def realtime_factor(self) -> float:
        """Simulated over wall time at the median step (0.5 ms per step)."""
        return 500.0 / self.median_us


def fmu_step_cost(steps: int = 20000, controllers: tuple[str, ...] = ("none", "p")) -> list[FmuStepCost]:
    """Time ``fmi2SetReal + fmi2DoStep(0.5 ms) + fmi2GetReal`` per step of the
    testbed FMU driven through FMPy, and the core's own ``Simulation.step``."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from moldosc.engine import simulation_of
    from moldosc.fmu import export_fmu
    from moldosc.prepare import match_resonance

    plant = load_preset("nucor-testbed")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for controller in controllers:
            path = export_fmu(plant, controller, Path(tmp) / f"{controller}.fmu").path
            unzipped = extract(str(path), str(Path(tmp) / controller))
            md = read_model_description(unzipped)
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier)
            vr = {v.name: v.valueReference for v in md.modelVariables}
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            inp, out = [vr["u" if controller == "none" else "r"]], [vr["x_p"], vr["x_m"]]
            x_p, t, dt = 0.0, 0.0, 5e-4
            times = np.empty(steps)
            for k in range(steps):
                value = 3e-3 * np.sin(2 * np.pi * 4.6 * t)
                start = time.perf_counter()
                slave.setReal(inp, [0.6 * (value - x_p) if controller == "none" else value])
                slave.doStep(t, dt)
                x_p = slave.getReal(out)[0]
                times[k] = time.perf_counter() - start
                t += dt
            slave.terminate()
            slave.freeInstance()
            matched, _ = match_resonance(plant.with_section("operation", controller="p"))
            core = simulation_of(matched).step_times(steps)
            rows.append(FmuStepCost(controller, steps, 1e6 * float(np.median(times)),
                                    1e6 * float(np.percentile(times, 99.9)), 1e6 * float(times.max()),
                                    1e-3 * float(np.median(core))))
    return rows
