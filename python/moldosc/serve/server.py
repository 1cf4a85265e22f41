"""Starting, watching and stopping a real-time session; its recording."""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import math
import os
import socket
import struct
import time
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.analysis.settling import default_duration
from moldosc.config import SERVED_ALPHA_BAND, SERVED_BAND, PlantConfig
from moldosc.design import ConditionViolated, design_filters
from moldosc.engine import RunSpec, core_simulation, run
from moldosc.errors import ConfigError
from moldosc.io import write_hdf5
from moldosc.limits import check_disk
from moldosc.prepare import prepare
from moldosc.serve.endpoints import check_bindable, check_endpoints
from moldosc.tables import CHANNEL_UNITS, CONTROLLER_KINDS, EXTERNAL_CONTROLLER

#: The SCHED_FIFO priority of --realtime: that of the kernel's threaded interrupt handlers (50), which a higher
#: one could starve (the network's among them), and the one `chrt -f 50` was measured at.
REALTIME_PRIORITY = 50

#: Seconds of samples the loop's live tap holds for a web view between two drains (it drains every 20 ms; a
#: view stalled longer loses the oldest, counted, and the loop never waits).
LIVE_TAP_S = 2.0

__all__ = ["COMMAND_FORMAT", "LIVE_TAP_S", "MEASUREMENT_FORMAT", "REALTIME_PRIORITY", "RECORD_CHANNELS",
           "RECORD_LIMIT", "RealtimeSession", "check_timing",
           "start_session"]

COMMAND_FORMAT = struct.Struct("<4sBBHIId")
MEASUREMENT_FORMAT = struct.Struct("<4sBBHII8d")

#: Channels of the recording and their units.
RECORD_CHANNELS = {name: CHANNEL_UNITS[name] for name in _core.Realtime.recorded_channels()}

CONTROLLERS = ("external", *(k for k, (_, _, external) in CONTROLLER_KINDS.items() if not external))


#: Lowest step rate. The native loop serves pause, stop, status and OPC UA
#: requests between steps (a step is one sleep until its slot): below 10 Hz
#: they would wait longer than 0.1 s.
MIN_RATE_HZ = 10.0

#: Share of a step period that computing the step may take; the rest is the
#: packets', the OPC UA server's and the operating system's.
STEP_SHARE = 0.5

#: Steps timed on a copy of the plant before the loop starts.
TIMING_STEPS = 200

#: The watchdog when not given (external mode) [s]: measured by `moldosc bench --soak 600` (testbed at 1 kHz, a
#: UDP P controller in another process, this shared 2-core VM): the longest run of steps without a fresh command
#: was 76 ms (during a 76 ms stall of the loop itself, whose catch-up steps count as silence); 20 ms would have
#: tripped 9 … 14 times in those 10 minutes, 0.1 s never. Not longer: at full opening the piston crosses the whole
#: stroke in ~75 ms (0.41 m/s), so a controller that needs the valve safe sooner sets --watchdog.
DEFAULT_WATCHDOG_S = 0.1

#: Samples the loop holds between two appends of the streamed recording (a second is a few thousand; the
#: bound is for a stream that stopped, whose loop must not fill the memory).
RECORD_LIMIT = 50_000_000


def _unstable(rate_hz: float, controller: str, exc: Exception) -> ConfigError:
    return ConfigError(f"rate_hz = {rate_hz:g}: run offline at this rate, the {controller} controller's loop fails "
                       f"on its own ({exc}): choose a higher rate", key="rate_hz")


def _udp_step_cost() -> float:
    """Seconds one step's UDP traffic takes on this machine (a measurement
    out, a command in), timed on loopback; from Python, so an upper bound."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as into:
        into.bind(("127.0.0.1", 0))
        into.settimeout(1.0)
        packet, to = bytes(MEASUREMENT_FORMAT.size), into.getsockname()
        batches = []
        for _ in range(5):
            start = time.perf_counter_ns()
            for _ in range(TIMING_STEPS // 5):
                out.sendto(packet, to)
                into.recv(512)
            batches.append((time.perf_counter_ns() - start) / (TIMING_STEPS // 5))
    return float(np.median(batches)) * 1e-9


def _check_rate(prepared_spec: RunSpec, rate_hz: float, controller: str, udp: bool) -> None:
    """Refuse a rate the computation cannot keep: one step of this plant
    (timed on a copy) and, with the UDP fast path, its packets (timed on
    loopback) must fit in :data:`STEP_SHARE` of the period; with the
    controller inside, the loop must not leave the stroke on its own (nor
    reach an end stop: it is run without them, as offline)."""
    try:
        if prepared_spec.data["controller"]["kind"] != EXTERNAL_CONTROLLER:
            core_simulation(prepared_spec.without_end_stops()).step_times(TIMING_STEPS)
        plant = _step_cost(core_simulation(prepared_spec))
    except _core.SimulationDiverged as exc:
        raise _unstable(rate_hz, controller, exc) from None
    packets = _udp_step_cost() if udp else 0.0
    highest = STEP_SHARE / (plant + packets)
    where = ""
    if rate_hz <= highest:
        # Off the stops it keeps time: on one too? (The modal step is refined there.)
        on_stop = _step_cost_on_a_stop(prepared_spec)
        if on_stop is not None and rate_hz > STEP_SHARE / (on_stop + packets):
            plant, where = on_stop, " with the piston on an end stop (where the modal step is refined)"
            highest = STEP_SHARE / (plant + packets)
    if rate_hz > highest:
        parts = f"{1e6 * plant:.2f} µs for the plant" + (f" + {1e6 * packets:.2f} µs for its UDP packets"
                                                          if udp else "")
        raise ConfigError(f"rate_hz = {rate_hz:g}: one step{where} takes {parts} on this machine (timed), so the loop "
                          f"keeps time up to about {highest:.0f} Hz (a step may use {STEP_SHARE:.0%} of its period): "
                          "choose a lower rate" + (", or a softer or less damped stop (end_stops.stiffness, "
                                                   "end_stops.damping)" if where else ""), key="rate_hz")


def _check_served_band(plant: PlantConfig) -> None:
    """A design holds near its frequency: the served band (``served_frequencies``, the OPC UA input's range) is
    checked as a schedule is, its exact poles at reference frequencies across it."""
    op = plant.operation
    if not CONTROLLER_KINDS[op.controller][0]:
        return
    lo, hi = op.served_frequencies()
    band = plant.with_section("operation", frequency_schedule=[[0.0, op.reference_frequency], [1.0, lo], [2.0, hi]])
    try:
        design_filters(band)
    except ConditionViolated as exc:
        raise ConfigError(f"the {op.controller} design does not hold over the frequencies an operator may serve, "
                          f"{lo:.4g} … {hi:.4g} Hz (±{100 * SERVED_BAND:g} %): {exc}", key="controller") from None


def _check_served_shapes(spec: RunSpec, plant: PlantConfig) -> None:
    """A skewed waveform served with the plant's own law: every corner of what an operator may set (the
    frequency band × the α band) run offline from rest, without the end stops, as long as the law takes to
    settle; the loop must stay inside its stroke at each."""
    op = plant.operation
    alphas = op.served_alphas()
    if alphas is None or spec.data["controller"]["kind"] == EXTERNAL_CONTROLLER:
        return
    base = spec.without_end_stops().data
    duration = spec.data.get("duration_s") or default_duration(plant)
    for alpha in alphas:
        for f in op.served_frequencies():
            data = json.loads(json.dumps(base))
            data["reference"]["waveform"] = {"kind": "skewed", "alpha": alpha}
            data["reference"]["frequency_schedule"] = [[0.0, op.reference_frequency], [1.0, f]]
            data["duration_s"] = duration
            try:
                run(RunSpec.from_text(json.dumps(data)), plant)
            except (ConfigError, _core.ParameterError, _core.SimulationDiverged) as exc:
                lo, hi = alphas
                raise ConfigError(f"the served waveform may be set to α = {alpha:g} at {f:.4g} Hz (α within "
                                  f"{lo:.3g} … {hi:.3g}, ±{SERVED_ALPHA_BAND:g} of operation.waveform.alpha, at "
                                  f"the served frequencies), where the {op.controller} loop fails offline: {exc}",
                                  key="waveform") from None


def _step_cost_on_a_stop(spec: RunSpec) -> float | None:
    """Seconds one step takes with the piston resting on its extended end stop (None without stops): the plant
    of ``spec`` under a held, fully open valve, timed once the piston is on the stop (2 s at most to get there)."""
    data = spec.data
    stops = data["plant"].get("end_stops")
    if stops is None:
        return None
    data["controller"] |= {"kind": EXTERNAL_CONTROLLER, "gain": None, "filters": []}
    data["controller"].pop("tracking", None)
    probe = core_simulation(RunSpec.from_text(json.dumps(data)))
    probe.set_command(data["plant"]["servo"]["spool_limit"])
    for _ in range(int(2.0 * data["controller"]["rate_hz"])):
        if probe.step()["piston"] >= stops["position_m"]:
            return _step_cost(probe)
    return None


def _step_cost(sim: _core.Simulation) -> float:
    """Seconds one step of ``sim`` takes here: the median of :data:`TIMING_STEPS` timed steps."""
    return float(np.median(sim.step_times(TIMING_STEPS))) * 1e-9


def check_timing(rate_hz: float, watchdog_s: float, external: bool, duration_s: float | None = None,
                 record: bool = False) -> None:
    """The session's times against each other.

    Parameters
    ----------
    rate_hz
        Step rate; at least :data:`MIN_RATE_HZ`.
    watchdog_s
        External mode: at least one step period (the loop looks for commands
        once a step, so a shorter silence cannot be told from none) and, with
        ``duration_s``, no longer than the session (it could never trip).
    external
        Whether the command comes from outside (the watchdog applies).
    duration_s
        The session's length, if it has one: at least one step.
    record
        Whether every step is recorded (streamed to disk: no limit but the disk's).

    Raises
    ------
    ConfigError
        Naming ``rate_hz``, ``watchdog_s`` or ``duration``.
    """
    if not (math.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
        raise ConfigError(f"rate_hz = {rate_hz:g}: must be at least {MIN_RATE_HZ:g} Hz (the loop answers stop and "
                          f"status requests between steps, so at a lower rate they would wait over "
                          f"{1 / MIN_RATE_HZ:g} s)", key="rate_hz")
    period = 1.0 / rate_hz
    if not (math.isfinite(watchdog_s) and watchdog_s > 0):
        raise ConfigError(f"watchdog_s = {watchdog_s}: must be a finite number of seconds > 0", key="watchdog_s")
    if external and watchdog_s < period:
        raise ConfigError(f"watchdog_s = {watchdog_s:g}: at rate_hz = {rate_hz:g} the loop looks for commands once a "
                          f"step ({period:g} s), so a shorter silence cannot be detected: give at least {period:g} s",
                          key="watchdog_s")
    if duration_s is None:
        return
    if not (math.isfinite(duration_s) and duration_s >= period):
        raise ConfigError(f"duration = {duration_s:g}: must be at least one step ({period:g} s at rate_hz = "
                          f"{rate_hz:g})", key="duration")
    if external and watchdog_s > duration_s:
        raise ConfigError(f"watchdog_s = {watchdog_s:g} s is longer than the session (duration = {duration_s:g} s): "
                          "it could never trip", key="watchdog_s")


def check_recording(path: str | Path, rate_hz: float, duration_s: float | None) -> None:
    """Refuse, before the session, a recording of ``duration_s`` the disk cannot hold.

    The recording is streamed to disk (:mod:`moldosc.serve.recording`), so its memory is a second of
    samples; without ``duration_s`` its size is not known, and a disk that fills is reported when it does.
    """
    if duration_s is None:
        return
    steps = duration_s * rate_hz
    check_disk(path, steps * 8 * len(RECORD_CHANNELS), f"the file of a recording of {duration_s:g} s at "
               f"rate_hz = {rate_hz:g}", "record a shorter session (--duration)", key="record")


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
        """The loop's status; its packet counters hold the kernel's drops too (``kernel_drops``)."""
        status = self.realtime.status()
        status["packets"]["kernel_drops"] = kernel_drops(self.realtime.udp_address)
        stream = getattr(self, "_stream", None)
        status["recording_error"] = None if stream is None else stream.failure
        return status

    def stop(self) -> dict:
        """Stops the loop; returns the final status."""
        stream = getattr(self, "_stream", None)
        if stream is not None:
            stream.halt()  # no append from its thread while the loop is stopped
        self.realtime.pause()
        time.sleep(0.01)
        status = self.status()
        self.realtime.stop()
        return status

    def start_recording(self, path: str | Path) -> None:
        """Stream every recorded sample to ``path`` while the session runs
        (:class:`~moldosc.serve.recording.RecordingStream`); :meth:`write_recording` completes it."""
        from moldosc.serve.recording import RecordingStream

        self._stream = RecordingStream(path, self.realtime, RECORD_CHANNELS, {
            "config": self.plant.model_dump_json(), "controller": self.controller, "spec": self.spec.to_json()})

    def write_recording(self, path: str | Path, status: dict) -> Path:
        """Every recorded sample to HDF5 (``/signals/NAME`` with units), atomically: the stream
        :meth:`start_recording` began completed and put in place, or, without one, all at once."""
        stream = getattr(self, "_stream", None)
        if stream is not None:
            return stream.close(status)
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
                  udp: str | None = None, watchdog_s: float = DEFAULT_WATCHDOG_S, record: bool = False,
                  allow_remote: bool = False, running: bool = True, udp_key: bytes | None = None,
                  udp_allow: tuple[str, ...] = (), realtime_priority: int | None = None,
                  cpu: int | None = None, live: bool = False, udp_insecure: bool = False) -> RealtimeSession:
    """Build the plant (mold mass matched, filters designed) and start its loop.

    ``controller="external"``: the valve command comes from clients; after
    ``watchdog_s`` without one the valve goes to the command that holds the
    load, until commands resume. ``running=False`` leaves the loop paused
    (``session.realtime.start()`` starts it). ``udp`` is ``HOST:PORT``
    (:func:`~moldosc.serve.endpoints.parse_udp`; port 0 picks a free one,
    read back from ``session.realtime.udp_address``). ``udp_key`` (32 bytes,
    :func:`~moldosc.serve.packets.load_key`): only authenticated packets (version
    3, bound to the run's nonce) are read, and measurements are signed;
    ``udp`` needs one unless ``udp_insecure`` (loopback only: any local
    process can then command the valve). ``udp_allow``: the only source addresses whose packets are read.
    ``realtime_priority``: the loop's thread under SCHED_FIFO at that priority
    (on ``cpu`` if given) and the memory locked; refused, with what it needs,
    where the system does not allow it. ``live``: keep the newest
    :data:`LIVE_TAP_S` of samples for a web view (``realtime.take_live()``).

    Raises
    ------
    ConfigError
        Before the plant is built: times that do not fit together
        (:func:`check_timing`), a malformed, remote (without
        ``allow_remote``) or taken ``udp``. After: a rate whose step the
        computation cannot keep, or at which the internal loop fails offline.
    """
    if realtime_priority is not None and not (isinstance(realtime_priority, int) and 1 <= realtime_priority <= 99):
        raise ConfigError(f"realtime_priority = {realtime_priority!r}: a SCHED_FIFO priority is 1 to 99",
                          key="realtime")
    cpus = os.cpu_count() or 1
    if cpu is not None and (realtime_priority is None or not (isinstance(cpu, int) and 0 <= cpu < cpus)):
        raise ConfigError(f"cpu = {cpu!r}: " + ("applies with --realtime" if realtime_priority is None else
                          f"must be a CPU of this machine, 0 to {cpus - 1}"), key="cpu")
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller = {controller!r}: must be one of {', '.join(CONTROLLERS)}", key="controller")
    external = controller == "external"
    check_timing(rate_hz, watchdog_s, external)
    # Port 0 (any free port) is for callers that read the address back, as tests do.
    endpoint, _ = check_endpoints(udp, None, allow_remote, any_port=True)
    if udp_insecure and (endpoint is None or udp_key is not None):
        raise ConfigError("--udp-insecure-no-auth applies to a UDP fast path without a key: give --udp without "
                          "--udp-key with it, or leave it out", key="udp")
    if endpoint is not None and udp_key is None:
        # Unauthenticated, anyone who can send a datagram there takes the valve (on loopback: any local process;
        # a sequence far ahead locked the real controller out) and one spoofed packet makes the plant send
        # measurements wherever it says, every step.
        if not endpoint.loopback:
            raise ConfigError(f"udp = {udp!r}: a UDP fast path beyond loopback needs authenticated packets: give "
                              "--udp-key FILE (`moldosc udpkey FILE` makes one)", key="udp")
        if not udp_insecure:
            raise ConfigError(f"udp = {udp!r}: the UDP fast path needs authenticated packets: give --udp-key FILE "
                              "(`moldosc udpkey FILE` makes one), or --udp-insecure-no-auth on loopback to let any "
                              "local process command the valve", key="udp")
    allowed = [allowed_address(a) for a in udp_allow]
    plant = plant.with_section("operation", control_rate=rate_hz, timing="discrete")
    try:
        prepared = prepare(plant, controller=EXTERNAL_CONTROLLER if external else controller, batch=False)
    except _core.SimulationDiverged as exc:
        raise _unstable(rate_hz, controller, exc) from None
    _check_rate(prepared.spec, rate_hz, controller, udp=endpoint is not None)
    _check_served_band(prepared.plant)
    _check_served_shapes(prepared.spec, prepared.plant)
    sim = core_simulation(prepared.spec)
    address = None if endpoint is None else endpoint.socket_address
    try:
        realtime = _core.Realtime(sim, external=external, watchdog_s=watchdog_s, udp=address, record=record,
                                  record_limit=RECORD_LIMIT, key=udp_key, allow=allowed,
                                  live=int(LIVE_TAP_S * rate_hz) if live else 0,
                                  realtime_priority=realtime_priority, cpu=cpu)
    except RuntimeError:
        # The port was free when checked; if it was taken since, say so as that check does.
        if endpoint is not None:
            check_bindable(endpoint)
        raise
    if running:
        realtime.start()
    return RealtimeSession(prepared.plant, controller, realtime, time.time(), prepared.spec)


def allowed_address(text: str) -> str:
    """An IP address of the UDP allow-list, in its normal form (brackets of IPv6 dropped)."""
    try:
        return str(ipaddress.ip_address(text.strip().strip("[]")))
    except ValueError:
        raise ConfigError(f"udp_allow: {text!r} is not an IP address (e.g. 192.168.10.7 or ::1)",
                          key="udp_allow") from None


def kernel_drops(address: str | None) -> int | None:
    """Datagrams the kernel dropped for the socket bound to ``address`` (its receive buffer was full), from
    ``/proc/net/udp``/``udp6``; None where unknown (another system, or no socket)."""
    if address is None:
        return None
    port = int(address.rsplit(":", 1)[1])
    found = None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table, encoding="ascii") as f:
                next(f, None)
                for line in f:
                    fields = line.split()
                    if len(fields) >= 13 and int(fields[1].rsplit(":", 1)[1], 16) == port:
                        found = (found or 0) + int(fields[-1])
        except (OSError, ValueError):
            continue
    return found


#: The packet counters of the loop's status that count a packet not applied.
REJECTED_PACKETS = ("truncated", "malformed", "out_of_range", "duplicate", "stale", "unauthenticated", "not_allowed")


def rejected_packets(packets: dict) -> int:
    """Packets the loop received and did not apply, all reasons together."""
    return sum(packets[k] for k in REJECTED_PACKETS)


def status_line(status: dict) -> str:
    p = status["packets"]
    rejected = rejected_packets(p)
    stalls = f"stalls {status['stalls']} ({status['stalled_s']:.3f} s lost)  " if status["stalls"] else ""
    return (f"t = {status['sim_time_s']:9.3f} s  steps {status['steps']}  late {status['late_steps']}  "
            f"lateness p99.9 {1e6 * status['lateness_p999_s']:.0f} µs, "
            f"worst {1e6 * status['lateness_worst_s']:.0f} µs  "
            f"watchdog {'TRIPPED' if status['watchdog_tripped'] else 'ok'} ({status['watchdog_trips']} trips)  "
            f"{stalls}packets in {p['received']} applied {p['applied']} rejected {rejected} out {p['sent']}"
            + (f" dropped by the kernel {p['kernel_drops']}" if p.get("kernel_drops") else "")
            + _end_stop(status)
            + (f"  RECORDING STOPPED: {status['recording_error']}" if status.get("recording_error") else ""))


def _end_stop(status: dict) -> str:
    """The status line's word on the end stops: the piston on one now, or how long it rested on them."""
    side = status.get("on_end_stop", 0)
    if side:
        return f"  ON END STOP ({'extended' if side > 0 else 'retracted'})"
    steps = status.get("end_stop_steps", 0)
    return f"  end stops: {steps} steps" if steps else ""
