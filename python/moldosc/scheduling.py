"""Frequency scheduling studies (SPEC §5.4): a case run through changes of
the reference frequency, with the filters following their harmonics, against
P control alone."""

from __future__ import annotations

import dataclasses

import numpy as np

from moldosc.analysis.sliding import SlidingHarmonics, reference_phase, sliding_harmonics
from moldosc.config import PlantConfig
from moldosc.simulate import simulate

__all__ = ["ScheduleRun", "ScheduleStudy", "run_schedule", "scheduling_studies", "standard_schedules"]

#: Seconds at the nominal frequency before the first change (the start transient decays).
SETTLE_S = 12.0

#: Window centres before this are left out of the maxima (start transient).
IGNORE_BEFORE_S = 8.0


def standard_schedules(f0: float) -> dict[str, list[tuple[float, float]]]:
    """The ±0.05 Hz steps of the caster, and a large slow sweep
    ``f₀ → 1.15 f₀ → 0.92 f₀`` (0.02 f₀ per second). The lower end stays
    above where the caster's filters, with the phases designed at 4.35 Hz,
    stop being stable (3.9 Hz: ``docs/filters.md`` §8)."""
    s = SETTLE_S
    steps = [(0.0, f0), (s, f0), (s, f0 + 0.05), (s + 6, f0 + 0.05), (s + 6, f0), (s + 12, f0), (s + 12, f0 - 0.05),
             (s + 18, f0 - 0.05)]
    up, down = 1.15 * f0, 0.92 * f0
    t_up = s + (up - f0) / (0.02 * f0)
    t_down = t_up + (up - down) / (0.02 * f0)
    sweep = [(0.0, f0), (s, f0), (t_up, up), (t_down, down), (t_down + 6, down)]
    return {"steps of ±0.05 Hz": steps, f"sweep {f0:g} → {up:.3g} → {down:.3g} Hz": sweep}


@dataclasses.dataclass(frozen=True)
class ScheduleRun:
    """One controller through one schedule: sliding harmonics of the mold."""

    label: str
    schedule: list[tuple[float, float]]
    velocity: SlidingHarmonics
    position: SlidingHarmonics
    #: Fastest exact pole [1/s] of the linearised loop over the schedule's range (None under P control).
    pole_max: complex | None = None

    def _settled(self) -> np.ndarray:
        return self.velocity.time > IGNORE_BEFORE_S

    @property
    def max_velocity_thd(self) -> float:
        return float(self.velocity.thd[self._settled()].max())

    def max_order(self, k: int) -> float:
        return float(self.position.order(k)[self._settled()].max())


@dataclasses.dataclass(frozen=True)
class ScheduleStudy:
    name: str
    plain: ScheduleRun
    filtered: ScheduleRun


def run_schedule(plant: PlantConfig, schedule: list[tuple[float, float]], label: str) -> ScheduleRun:
    """Simulate ``plant`` (mold mass matched, filters designed) through ``schedule``."""
    f0 = schedule[0][1]
    config = plant.with_section("operation", frequency_schedule=[list(p) for p in schedule])
    duration = schedule[-1][0] + 2.0
    result = simulate(config, duration, matched=True)
    s = result.signals
    phase = reference_phase(s["time"], schedule, f0)
    poles = [p for _, p in result.design.schedule_poles] if result.design is not None else []
    return ScheduleRun(label, schedule, sliding_harmonics(s["time"], s["mold_velocity"], phase),
                       sliding_harmonics(s["time"], s["mold"], phase), max(poles, key=lambda p: p.real, default=None))


def scheduling_studies(
    p_plant: PlantConfig, filtered_plant: PlantConfig, labels: tuple[str, str]
) -> list[ScheduleStudy]:
    """P and the designed filters through :func:`standard_schedules`."""
    f0 = p_plant.operation.reference_frequency
    return [ScheduleStudy(name, run_schedule(p_plant, sched, labels[0]), run_schedule(filtered_plant, sched, labels[1]))
            for name, sched in standard_schedules(f0).items()]
