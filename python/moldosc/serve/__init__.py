"""The real-time virtual testbed (`moldosc serve`): the plant, and unless the
controller is external its controller too, stepped in wall-clock time on a
native thread (``_core.Realtime``), reachable over the UDP fast path.

Packets (little-endian, see ``crates/moldosc-rt/src/packet.rs``): by default
version 3, signed with HMAC-SHA256 under a key and bound to the run's nonce
(:mod:`moldosc.serve.packets`). Version 1, unauthenticated, only on loopback
behind ``--udp-insecure-no-auth``: command
``<4sBBHIId`` = ``b"MOSC", 1, 1, 0, sequence, 0, u`` (24 bytes); measurement
``<4sBBHII8d`` = ``b"MOSC", 1, 2, flags, step, acknowledged sequence, t, x_p,
x_m, v_m, P_A, P_B, x_s, u`` (80 bytes), sent after every step to the last
controller heard from.
"""

from moldosc.serve.server import COMMAND_FORMAT, MEASUREMENT_FORMAT, RealtimeSession, start_session

__all__ = ["COMMAND_FORMAT", "MEASUREMENT_FORMAT", "RealtimeSession", "start_session"]
