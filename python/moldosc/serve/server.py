"""Starting, watching and stopping a real-time session; its recording."""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import math
import struct
import time
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.config import PlantConfig
from moldosc.engine import RunSpec, core_simulation
from moldosc.errors import ConfigError
from moldosc.io import write_hdf5
from moldosc.prepare import prepare
from moldosc.tables import CHANNEL_UNITS, EXTERNAL_CONTROLLER

__all__ = ["COMMAND_FORMAT", "MEASUREMENT_FORMAT", "RECORD_CHANNELS", "RealtimeSession", "start_session"]

COMMAND_FORMAT = struct.Struct("<4sBBHIId")
MEASUREMENT_FORMAT = struct.Struct("<4sBBHII8d")

#: Channels of the recording and their units.
RECORD_CHANNELS = {name: CHANNEL_UNITS[name] for name in _core.Realtime.recorded_channels()}

CONTROLLERS = ("external", "p", "imc")


def _check_address(text: str, allow_remote: bool) -> str:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"udp = {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5005", key="udp")
    try:
        remote = not ipaddress.ip_address(host).is_loopback
    except ValueError:
        raise ConfigError(f"udp = {text!r}: HOST must be an IP address", key="udp") from None
    if remote and not allow_remote:
        raise ConfigError(f"udp = {text!r} listens beyond this machine: set allow_remote to do that on purpose",
                          key="allow_remote")
    return text


@dataclasses.dataclass
class RealtimeSession:
    """A running loop and what it was started with."""

    plant: PlantConfig
    controller: str
    realtime: _core.Realtime
    started_at: float
    #: The run specification the loop was built from.
    spec: RunSpec

    def status(self) -> dict:
        return self.realtime.status()

    def stop(self) -> dict:
        """Stops the loop; returns the final status."""
        self.realtime.pause()
        time.sleep(0.01)
        status = self.realtime.status()
        self.realtime.stop()
        return status

    def write_recording(self, path: str | Path, status: dict) -> Path:
        """Every recorded sample to HDF5 (``/signals/NAME`` with units), atomically."""
        data = self.realtime.take_recording()

        def build(f) -> None:
            group = f.create_group("signals")
            for (name, unit), row in zip(RECORD_CHANNELS.items(), data):
                ds = group.create_dataset(name, data=np.ascontiguousarray(row), compression="gzip")
                ds.attrs["unit"] = unit
            f.attrs["moldosc_version"] = _core.__version__
            f.attrs["status"] = json.dumps(status)
            f.attrs["config"] = self.plant.model_dump_json()
            f.attrs["controller"] = self.controller
            f.attrs["spec"] = self.spec.to_json()

        return write_hdf5(path, build)


def start_session(plant: PlantConfig, controller: str = "external", rate_hz: float = 1000.0,
                  udp: str | None = None, watchdog_s: float = 0.02, record: bool = False,
                  allow_remote: bool = False, running: bool = True) -> RealtimeSession:
    """Build the plant (mold mass matched, filters designed) and start its loop.

    ``controller="external"``: the valve command comes from clients; after
    ``watchdog_s`` without one the valve goes to the command that holds the
    load, until commands resume. ``running=False`` leaves the loop paused
    (``session.realtime.start()`` starts it).
    """
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller = {controller!r}: must be one of {', '.join(CONTROLLERS)}", key="controller")
    if not (math.isfinite(rate_hz) and 10.0 <= rate_hz <= 20000.0):
        raise ConfigError(f"rate_hz = {rate_hz}: must be between 10 and 20000 Hz", key="rate_hz")
    if not (math.isfinite(watchdog_s) and watchdog_s > 0):
        raise ConfigError(f"watchdog_s = {watchdog_s}: must be a finite number of seconds > 0", key="watchdog_s")
    if udp is not None:
        _check_address(udp, allow_remote)
    external = controller == "external"
    plant = plant.with_section("operation", control_rate=rate_hz, timing="discrete")
    prepared = prepare(plant, controller=EXTERNAL_CONTROLLER if external else controller, batch=False)
    sim = core_simulation(prepared.spec)
    realtime = _core.Realtime(sim, external=external, watchdog_s=watchdog_s, udp=udp, record=record)
    if running:
        realtime.start()
    return RealtimeSession(prepared.plant, controller, realtime, time.time(), prepared.spec)


def status_line(status: dict) -> str:
    p = status["packets"]
    return (f"t = {status['sim_time_s']:9.3f} s  steps {status['steps']}  late {status['late_steps']}  "
            f"lateness p99.9 {1e6 * status['lateness_p999_s']:.0f} µs, "
            f"worst {1e6 * status['lateness_worst_s']:.0f} µs  "
            f"watchdog {'TRIPPED' if status['watchdog_tripped'] else 'ok'} ({status['watchdog_trips']} trips)  "
            f"packets in {p['received']} applied {p['applied']} rejected "
            f"{p['truncated'] + p['malformed'] + p['out_of_range'] + p['duplicate'] + p['stale']} out {p['sent']}")
