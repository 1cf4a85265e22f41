"""Who may try to log in, and the record of who did (OPC UA Part 2 §4.3, §4.4).

:class:`LoginGuard` locks a user name, and separately a peer address
(its host, whatever the port), out after :data:`ATTEMPTS` refused logins within :data:`WINDOW_S`: for
:data:`LOCKOUT_S`, doubled with each further refusal up to
:data:`LOCKOUT_MAX_S`. While locked, even the right password is refused
(else guessing goes on at full speed and only the hit is slowed). A login
that succeeds clears its user's and peer's count.

:class:`AuditLog` appends one JSON line per security event (time in UTC,
peer, user, event, result) to a file, flushed at once, so that an operator
can see who tried what and when.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import threading
from pathlib import Path

__all__ = ["ATTEMPTS", "LOCKOUT_MAX_S", "LOCKOUT_S", "WINDOW_S", "AuditLog", "LoginGuard", "peer_host"]

#: Refused logins within the window that lock a user or a peer out.
ATTEMPTS = 5
#: Seconds over which refusals are counted.
WINDOW_S = 60.0
#: First lockout, doubled with each refusal after it, up to the largest.
LOCKOUT_S, LOCKOUT_MAX_S = 30.0, 900.0


@dataclasses.dataclass
class _Record:
    refusals: list[float] = dataclasses.field(default_factory=list)
    locked_until: float = 0.0
    lockout_s: float = 0.0


def peer_host(peer: str) -> str:
    """The host of ``host:port`` (IPv6 with or without brackets: the port is what follows the last colon)."""
    host, colon, port = peer.rpartition(":")
    return host.strip("[]") if colon and port.isdigit() else peer


class LoginGuard:
    """Counts refusals per user name and per peer; say whether either is locked now."""

    def __init__(self) -> None:
        self._records: dict[tuple[str, str], _Record] = {}
        self._lock = threading.Lock()

    def locked_for(self, user: str | None, peer: str | None, now: float) -> float:
        """Seconds the user or the peer is still locked out (0: may try)."""
        with self._lock:
            return max([0.0] + [r.locked_until - now for r in self._of(user, peer)])

    def refused(self, user: str | None, peer: str | None, now: float) -> None:
        with self._lock:
            for record in self._of(user, peer):
                record.refusals = [t for t in record.refusals if now - t < WINDOW_S] + [now]
                if record.locked_until > now or len(record.refusals) >= ATTEMPTS:
                    record.lockout_s = min(LOCKOUT_MAX_S, 2 * record.lockout_s if record.lockout_s else LOCKOUT_S)
                    record.locked_until = now + record.lockout_s

    def succeeded(self, user: str | None, peer: str | None) -> None:
        with self._lock:
            for key in self._keys(user, peer):
                self._records.pop(key, None)

    @staticmethod
    def _keys(user: str | None, peer: str | None) -> list[tuple[str, str]]:
        # A peer is its host: a client that opens a new connection for each guess comes from a new port.
        host = peer_host(peer) if peer is not None else None
        return [(kind, name) for kind, name in (("user", user), ("peer", host)) if name is not None]

    def _of(self, user: str | None, peer: str | None) -> list[_Record]:
        return [self._records.setdefault(key, _Record()) for key in self._keys(user, peer)]


class AuditLog:
    """Security events as JSON lines in ``path`` (created 0600: it names users and addresses)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o600)
        # A client's text may hold lone surrogates (JSON allows "\ud800"): kept as escapes, never an error.
        self._file = os.fdopen(fd, "a", encoding="utf-8", errors="backslashreplace")

    def record(self, event: str, result: str, *, user: str | None = None, peer: str | None = None,
               detail: str | None = None) -> None:
        line = {"time": datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds"), "peer": peer,
                "user": user, "event": event, "result": result}
        if detail:
            line["detail"] = detail
        with self._lock:
            self._file.write(json.dumps(line, ensure_ascii=False) + "\n")
            self._file.flush()

    def close(self) -> None:
        with self._lock:
            self._file.close()
