"""The real-time virtual testbed (`moldosc serve`): the plant, and unless the
controller is external its controller too, stepped in wall-clock time on a
native thread (``_core.Realtime``), reachable over the UDP fast path.

Packets (little-endian, see ``crates/moldosc-rt/src/packet.rs``): command
``<4sBBHIId`` = ``b"MOSC", 1, 1, 0, sequence, 0, u`` (24 bytes); measurement
``<4sBBHII8d`` = ``b"MOSC", 1, 2, flags, step, acknowledged sequence, t, x_p,
x_m, v_m, P_A, P_B, x_s, u`` (80 bytes), sent after every step to the last
controller heard from. With a key, version 2: signed with HMAC-SHA256, with a
session (:mod:`moldosc.serve.packets`).
"""

from moldosc.serve.server import COMMAND_FORMAT, MEASUREMENT_FORMAT, RealtimeSession, start_session

__all__ = ["COMMAND_FORMAT", "MEASUREMENT_FORMAT", "RealtimeSession", "start_session"]
