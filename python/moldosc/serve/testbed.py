"""The testbed as ``moldosc serve`` runs it: the real-time session and, if
asked, its OPC UA server, started and stopped in the order that keeps a
client from meeting a half-built loop."""

from __future__ import annotations

import dataclasses

from moldosc.config import PlantConfig
from moldosc.serve.endpoints import check_endpoints
from moldosc.serve.opcua import OpcUaOptions, OpcUaServer
from moldosc.serve.server import DEFAULT_WATCHDOG_S, RealtimeSession, start_session

__all__ = ["Testbed", "open_testbed"]


@dataclasses.dataclass
class Testbed:
    session: RealtimeSession
    opcua: OpcUaServer | None

    def stop(self) -> dict:
        """Stops OPC UA first (no client writes into a stopped loop), then the loop; the final status."""
        if self.opcua is not None:
            self.opcua.stop()
        return self.session.stop()


def open_testbed(plant: PlantConfig, controller: str = "external", rate_hz: float = 1000.0, udp: str | None = None,
                 watchdog_s: float = DEFAULT_WATCHDOG_S, record: bool = False, allow_remote: bool = False,
                 opcua: OpcUaOptions | None = None, udp_key: bytes | None = None,
                 udp_allow: tuple[str, ...] = (), realtime_priority: int | None = None,
                 cpu: int | None = None) -> Testbed:
    """Start the loop and its interfaces (see :func:`~moldosc.serve.server.start_session`).

    Both endpoints are parsed and checked to be free before the plant is built
    (:func:`~moldosc.serve.endpoints.check_endpoints`).
    """
    check_endpoints(udp, None if opcua is None else opcua.endpoint, allow_remote)
    # With OPC UA the loop starts once the server is up (its first start makes a certificate).
    session = start_session(plant, controller, rate_hz, udp, watchdog_s, record=record, allow_remote=allow_remote,
                            running=opcua is None, udp_key=udp_key, udp_allow=udp_allow,
                            realtime_priority=realtime_priority, cpu=cpu)
    if opcua is None:
        return Testbed(session, None)
    server = None
    try:
        server = OpcUaServer(session, opcua)
        server.start()
    except BaseException:
        # A refusal, or Ctrl-C / SIGTERM while the server starts: nothing is left running.
        if server is not None:
            server.stop()
        session.stop()
        raise
    session.realtime.start()
    return Testbed(session, server)
