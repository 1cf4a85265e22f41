"""The testbed as ``moldosc serve`` runs it: the real-time session and, if
asked, its OPC UA server and its web view, started and stopped in the order
that keeps a client from meeting a half-built loop. Both doors share one
:class:`~moldosc.serve.controls.Controls`: the same checks, the same values."""

from __future__ import annotations

import dataclasses

from moldosc.config import PlantConfig
from moldosc.serve.controls import Controls
from moldosc.serve.endpoints import check_endpoints
from moldosc.serve.opcua import OpcUaOptions, OpcUaServer
from moldosc.serve.server import DEFAULT_WATCHDOG_S, RealtimeSession, start_session
from moldosc.serve.web.server import WebOptions, WebServer, check_web_options
from moldosc.serve.web.sources import LiveSource

__all__ = ["Testbed", "open_testbed"]


@dataclasses.dataclass
class Testbed:
    session: RealtimeSession
    opcua: OpcUaServer | None
    controls: Controls
    web: WebServer | None = None

    def stop(self) -> dict:
        """Stops the doors first (no client writes into a stopped loop), then the loop; the final status."""
        if self.web is not None:
            self.web.stop()
        if self.opcua is not None:
            self.opcua.stop()
        return self.session.stop()


def open_testbed(plant: PlantConfig, controller: str = "external", rate_hz: float = 1000.0, udp: str | None = None,
                 watchdog_s: float = DEFAULT_WATCHDOG_S, record: bool = False, allow_remote: bool = False,
                 opcua: OpcUaOptions | None = None, udp_key: bytes | None = None,
                 udp_allow: tuple[str, ...] = (), realtime_priority: int | None = None,
                 cpu: int | None = None, web: WebOptions | None = None, udp_insecure: bool = False) -> Testbed:
    """Start the loop and its interfaces (see :func:`~moldosc.serve.server.start_session`).

    The endpoints are parsed and checked to be free before the plant is built
    (:func:`~moldosc.serve.endpoints.check_endpoints`).
    """
    check_endpoints(udp, None if opcua is None else opcua.endpoint, allow_remote,
                    web=None if web is None else check_web_options(web))
    # With a door the loop starts once it is up (OPC UA's first start makes a certificate).
    session = start_session(plant, controller, rate_hz, udp, watchdog_s, record=record, allow_remote=allow_remote,
                            running=opcua is None and web is None, udp_key=udp_key, udp_allow=udp_allow,
                            realtime_priority=realtime_priority, cpu=cpu, live=web is not None,
                            udp_insecure=udp_insecure)
    testbed = Testbed(session, None, Controls(session))
    if opcua is None and web is None:
        return testbed
    try:
        if opcua is not None:
            testbed.opcua = OpcUaServer(session, opcua, testbed.controls)
            testbed.opcua.start()
        if web is not None:
            testbed.web = WebServer(LiveSource(session, testbed.controls), web)
            testbed.web.start()
    except BaseException:
        # A refusal, or Ctrl-C / SIGTERM while a server starts: nothing is left running.
        testbed.stop()
        raise
    session.realtime.start()
    return testbed
