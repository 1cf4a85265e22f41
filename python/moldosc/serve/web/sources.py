"""Where a web view's samples come from: the running loop's live tap, or a recording replayed.

:class:`LiveSource` drains the loop's tap (``_core.Realtime.take_live``: a bounded ring the loop fills and
never waits on) into a :class:`~moldosc.serve.web.frames.History`. :class:`Recording` holds a ``simulate
--out`` or ``serve --record`` file; each page replays it with its own :class:`Playback` (position, speed).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.beam import lever_ratio
from moldosc.config import PlantConfig
from moldosc.errors import ConfigError
from moldosc.recordings import read_recording
from moldosc.serve.controls import finite_number, shown
from moldosc.serve.server import rejected_packets
from moldosc.serve.web.frames import CHANNELS, MAX_WINDOW_S, History, Plot
from moldosc.tables import CONTROLLER_KINDS

__all__ = ["LiveSource", "Playback", "Recording", "estimate_frequency", "plot_of"]

#: Fastest and slowest replay [× real time].
SPEEDS = (0.01, 100.0)


def plot_of(plant: PlantConfig, controller: str) -> Plot:
    """What the view draws besides the samples, from the plant and the controller serving it."""
    op = plant.operation
    filters = tuple(op.filter_frequencies) if controller != "external" and CONTROLLER_KINDS[controller][0] else ()
    return Plot(casting_speed=op.casting_speed, lever=lever_ratio(plant), intended=op.waveform.kind != "sinusoidal",
                filter_frequencies=filters, design_frequency_hz=op.reference_frequency,
                filters_follow=op.imc_follow_reference)


def estimate_frequency(t: np.ndarray, x: np.ndarray, periods: int = 11) -> float | None:
    """The frequency [Hz] of ``x`` from its last ``periods + 1`` upward crossings of its mean (interpolated);
    None for a signal that does not cross it twice."""
    if t.size < 4:
        return None
    y = x - float(np.mean(x))
    if not np.ptp(y) > 0:
        return None
    up = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))[-(periods + 1):]
    if up.size < 2:
        return None
    times = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    return float((up.size - 1) / (times[-1] - times[0]))


class LiveSource:
    """The running session's samples, status and controls."""

    def __init__(self, session, controls) -> None:
        self.session = session
        self.controls = controls
        self.rate_hz = float(session.plant.operation.control_rate)
        self.history = History(self.rate_hz)
        self.plot = plot_of(session.plant, session.controller)
        channels = _core.Realtime.recorded_channels()
        self._rows = [channels.index(name) for name in CHANNELS]
        #: Samples the tap dropped because this view fell behind.
        self.dropped = 0

    def poll(self) -> None:
        """Take what the loop's tap holds into the history."""
        block, dropped = self.session.realtime.take_live()
        self.dropped += dropped
        self.history.append(block[self._rows])

    def frequency_hz(self, signals: dict[str, np.ndarray]) -> float | None:
        """The reference frequency as last set (the loop serves it); estimated from the piston where the
        controller is outside (the loop has no reference of its own)."""
        known = self.controls.values().get("frequency")
        if known is not None:
            return known
        return estimate_frequency(signals["time"], signals["piston"])

    def status(self) -> dict:
        s = self.session.status()
        p = s["packets"]
        rejected = rejected_packets(p)
        return {"running": s["running"], "sim_time_s": s["sim_time_s"], "steps": s["steps"],
                "late_steps": s["late_steps"], "lateness_p999_s": s["lateness_p999_s"],
                "lateness_worst_s": s["lateness_worst_s"], "watchdog_tripped": s["watchdog_tripped"],
                "watchdog_trips": s["watchdog_trips"], "error": s["error"],
                "packets": {"received": p["received"], "applied": p["applied"], "rejected": rejected,
                            "sent": p["sent"], "kernel_drops": p.get("kernel_drops")},
                "on_end_stop": s.get("on_end_stop", 0), "recording_error": s.get("recording_error"),
                "view_dropped_samples": self.dropped, "inputs": self.controls.values()}


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recording to replay: its signals (:data:`~moldosc.serve.web.frames.CHANNELS`), plant, and the
    session's final status (``serve --record``) or the run's summary (``simulate --out``)."""

    path: Path
    signals: dict[str, np.ndarray]
    plant: PlantConfig
    controller: str
    plot: Plot
    status: dict | None
    summary: dict | None
    #: The first sample replayed: after the last reset (or restore) of the session recorded, 0 without one.
    first_sample: int = 0

    @property
    def summary_t_n_s(self) -> float | None:
        """``simulate``'s mean t_N of the run [s] (None for a ``serve --record`` file)."""
        return None if self.summary is None else _summary_t_n(self.summary)

    @property
    def span(self) -> tuple[float, float]:
        t = self.signals["time"]
        return float(t[0]), float(t[-1])

    @classmethod
    def read(cls, path: str | Path) -> Recording:
        """Read ``path``; ConfigError naming it for a file that is not a moldosc recording."""
        from moldosc.recordings import last_run, open_hdf5, uniform_sampling

        path = Path(path)
        if path.suffix.lower() not in (".h5", ".hdf5"):
            raise ConfigError(f"recording {str(path)!r}: `view` replays the HDF5 file of `simulate --out` or "
                              "`serve --record` (.h5)", key="recording")
        recording = read_recording(path)
        try:
            with open_hdf5(path) as f:  # a killed `serve --record`'s .part.h5 as well, up to its last flush
                attrs = {k: f.attrs[k] for k in ("config", "metadata", "controller", "status", "summary")
                         if k in f.attrs}
        except OSError as exc:
            raise ConfigError(f"recording {str(path)!r}: cannot read as HDF5 ({exc})", key="recording") from None
        text = attrs.get("config") or json.dumps(_json(attrs.get("metadata"), path, "metadata").get("config"))
        try:
            plant = PlantConfig.model_validate_json(text if isinstance(text, str) else bytes(text))
        except ValueError:
            raise ConfigError(f"recording {str(path)!r}: holds no plant configuration (attribute config, or "
                              "metadata.config): `view` replays files written by `simulate --out` or "
                              "`serve --record`", key="recording") from None
        kinds = {"time": "time", "reference": "position", "piston": "position", "mold": "position"}
        # Each column's memory is checked as it is read (the recordings' rule); the replay keeps them.
        signals = dict(zip(CHANNELS, recording.select([(name, name, kinds.get(name)) for name in CHANNELS])))
        t = signals["time"]
        # A session reset or restored while recording: its last run is what is replayed (said at the start).
        first = last_run(t)
        signals = {k: np.ascontiguousarray(v[first:], dtype=float) for k, v in signals.items()}
        uniform_sampling(signals["time"], label=f"recording {str(path)!r}: time")
        controller = str(attrs.get("controller", plant.operation.controller))
        if controller not in CONTROLLER_KINDS and controller != "external":
            controller = plant.operation.controller
        summary = _json(attrs.get("summary"), path, "summary") or None
        if summary is not None and _summary_t_n(summary) is None:
            raise ConfigError(f"recording {str(path)!r}: its summary attribute has no casting.negative_strip_time_s "
                              "number (not a summary `simulate --out` writes)", key="recording")
        return cls(path, signals, plant, controller, plot_of(plant, controller),
                   _json(attrs.get("status"), path, "status") or None, summary, first)


def _summary_t_n(summary: dict) -> float | None:
    """The summary's ``casting.negative_strip_time_s`` if it is a finite number."""
    casting = summary.get("casting")
    return finite_number(casting.get("negative_strip_time_s")) if isinstance(casting, dict) else None


def _json(value, path: Path, name: str) -> dict:
    if value is None:
        return {}
    try:
        data = json.loads(value)
    except (TypeError, ValueError, RecursionError):
        raise ConfigError(f"recording {str(path)!r}: its {name} attribute is not JSON", key="recording") from None
    if not isinstance(data, dict):
        raise ConfigError(f"recording {str(path)!r}: its {name} attribute is not a JSON object", key="recording")
    return data


class Playback:
    """One page's replay of a :class:`Recording`: where it is, how fast it goes, whether it plays."""

    def __init__(self, recording: Recording, clock=time.monotonic):
        self.recording = recording
        self.plot = recording.plot
        self._clock = clock
        start, end = recording.span
        # From a window's length in: the first frame already shows a full window.
        self.head = min(end, start + 2.0)
        self.speed = 1.0
        self.playing = True
        self._wall = clock()

    def advance(self) -> None:
        now = self._clock()
        if self.playing:
            start, end = self.recording.span
            self.head = min(end, self.head + (now - self._wall) * self.speed)
            if self.head >= end:
                self.playing = False
        self._wall = now

    def seek(self, time_s: object) -> None:
        start, end = self.recording.span
        number = finite_number(time_s)
        if number is None or not start <= number <= end:
            raise ConfigError(f"time = {shown(time_s)}: allowed {start:.6g} … {end:.6g} s (the recording)",
                              key="time")
        self.head = number
        self._wall = self._clock()

    def set_speed(self, speed: object) -> None:
        lo, hi = SPEEDS
        number = finite_number(speed)
        if number is None or not lo <= number <= hi:
            raise ConfigError(f"speed = {shown(speed)}: allowed {lo:g} … {hi:g} × real time", key="speed")
        self.advance()
        self.speed = number

    def play(self, playing: bool) -> None:
        self.advance()
        start, end = self.recording.span
        if playing and self.head >= end:
            self.head = start + min(2.0, end - start)
        self.playing = playing

    def signals(self) -> dict[str, np.ndarray]:
        """The samples up to the head, at most the history a live view keeps."""
        t = self.recording.signals["time"]
        lo, hi = np.searchsorted(t, [self.head - MAX_WINDOW_S, self.head], side="right")
        return {k: v[lo:hi] for k, v in self.recording.signals.items()}

    def frequency_hz(self, signals: dict[str, np.ndarray]) -> float | None:
        return estimate_frequency(signals["time"], signals["reference"]) or \
            estimate_frequency(signals["time"], signals["piston"])

    def status(self) -> dict:
        start, end = self.recording.span
        return {"replay": {"start_s": start, "end_s": end, "head_s": self.head, "speed": self.speed,
                           "playing": self.playing}, "recorded": self.recording.status}
