"""`moldosc bench --soak MINUTES`: how long a controller on this machine
stays silent, to choose the watchdog from.

The testbed is served at 1 kHz in external mode with the UDP fast path on
loopback; a P controller in another process answers every measurement
(``u = K (r − x_p)``, the 3 mm / 4.6 Hz reference). The watchdog is set far
beyond anything seen (so it never acts), and the loop counts every run of
steps that ended without a fresh command, by length. A watchdog of ``W``
steps would have tripped once for every run of ``W`` or more steps: the
table gives that count for each watchdog time, with the loop's lateness
beside it (the stalls of the server itself).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import secrets
import socket
import time

import numpy as np

from moldosc.config import load_preset

__all__ = ["SoakResult", "run_soak", "soak_table"]

#: Watchdog times the table judges [s].
CANDIDATES_S = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
RATE_HZ = 1000.0
GAIN = 0.6


@dataclasses.dataclass(frozen=True)
class SoakResult:
    """What a soak measured (one session)."""

    seconds: float
    rate_hz: float
    steps: int
    late_steps: int
    lateness_p999_s: float
    lateness_worst_s: float
    stalls: int
    longest_silence_s: float
    #: Runs of ``2^k … 2^(k+1) − 1`` steps without a fresh command.
    silences: tuple[int, ...]
    replies_lost: int

    def trips(self, watchdog_s: float) -> tuple[int, int]:
        """``(at least, at most)`` trips of a watchdog of ``watchdog_s``: the runs of as many steps or more
        (the buckets wholly above it, and those with the one it falls in; equal at a power of two of steps)."""
        steps = max(watchdog_s * self.rate_hz, 1.0)
        longest = round(self.longest_silence_s * self.rate_hz)
        if steps > longest:
            return 0, 0  # longer than the longest silence: it never tripped
        # The longest silence alone trips it once.
        return (max(1, sum(self.silences[math.ceil(math.log2(steps)):])),
                max(1, sum(self.silences[math.floor(math.log2(steps)):])))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"trips": {f"{w:g}": self.trips(w) for w in CANDIDATES_S}}


def _controller(port: int, seconds: float, lost, ready, key: bytes) -> None:
    """The P controller (another process): answer each measurement until ``seconds`` have passed, with the
    authenticated packets (version 3) a production controller sends."""
    from moldosc.serve.packets import Controller

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.5)
    controller = Controller(s, ("127.0.0.1", port), key)
    ready.set()
    controller.hello()  # answered once the loop runs, which it does once this process is ready
    controller.send(0.0)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            m = controller.receive()
        except TimeoutError:
            lost.value += 1
            continue
        u = GAIN * (3e-3 * np.sin(2 * np.pi * 4.6 * m["t"]) - m["x_p"])
        controller.send(float(np.clip(u, -1e-3, 1e-3)))
    s.close()


def run_soak(seconds: float, rate_hz: float = RATE_HZ) -> SoakResult:
    """Serve the testbed for ``seconds`` under the UDP P controller; see the module docs."""
    from moldosc.serve.server import start_session

    key = secrets.token_bytes(32)
    session = start_session(load_preset("nucor-testbed"), "external", rate_hz, udp="127.0.0.1:0", watchdog_s=5.0,
                            running=False, udp_key=key)
    port = int(str(session.realtime.udp_address).rsplit(":", 1)[1])
    context = multiprocessing.get_context("spawn")
    lost, ready = context.Value("q", 0), context.Event()
    client = context.Process(target=_controller, args=(port, seconds, lost, ready, key))
    client.start()
    # The loop starts once the controller is there: its start-up is no silence of a running controller.
    if not ready.wait(120):
        client.kill()
        session.stop()
        raise RuntimeError("the soak's controller process did not start within 120 s")
    session.realtime.start()
    client.join(seconds + 60)
    status = session.stop()
    if client.exitcode != 0:
        raise RuntimeError(f"the soak's controller process ended with exit code {client.exitcode}")
    return SoakResult(seconds, rate_hz, status["steps"], status["late_steps"], status["lateness_p999_s"],
                      status["lateness_worst_s"], status["stalls"], status["longest_silence_steps"] / rate_hz,
                      tuple(status["silences"]), int(lost.value))


def soak_table(result: SoakResult) -> str:
    """The soak as text: the loop's lateness, the longest silence, and trips per watchdog time."""
    r = result
    lines = [f"soak: {r.seconds:g} s at {r.rate_hz:g} Hz, {r.steps} steps, {r.late_steps} late, lateness p99.9 "
             f"{1e3 * r.lateness_p999_s:.2f} ms, worst {1e3 * r.lateness_worst_s:.2f} ms, {r.stalls} stalls, "
             f"{r.replies_lost} replies lost",
             f"longest silence of the controller: {1e3 * r.longest_silence_s:.0f} ms",
             "watchdog [ms]   trips"]
    for w in CANDIDATES_S:
        low, high = r.trips(w)
        lines.append(f"{1e3 * w:13g}   {low}" + (f" … {high}" if high != low else ""))
    return "\n".join(lines)
