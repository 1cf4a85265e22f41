"""Who may try to log in, and the record of who did (OPC UA Part 2 §4.3, §4.4).

:class:`LoginGuard` locks a user name out after :data:`ATTEMPTS` refused logins within :data:`WINDOW_S`,
and separately a remote peer address (its host, whatever the port) after :data:`HOST_ATTEMPTS`: for
:data:`LOCKOUT_S`, doubled with each further refusal up to :data:`LOCKOUT_MAX_S`. While locked, even the
right password is refused (else guessing goes on at full speed and only the hit is slowed). The host's
threshold is higher than the account's, and a try refused because its account is locked does not count
against the host. A loopback peer is never locked out as a host: every local user is that host, so 20
wrong logins sprayed over names locked the operator out; there the lockout of each name (known or not)
stops the guessing of any one account. A login that succeeds clears its user's and peer's count. At most
:data:`MAX_TRACKED` names and hosts are tracked (a spray over many names costs bounded memory): beyond, the
one tracked longest ago whose lockout is over is forgotten first.

:class:`KeyDerivations` runs the password checks (scrypt, ~0.1 s and 32 MiB each) on a small pool of
threads, awaited by the server's event loop, which goes on serving meanwhile (23 logins with fresh names
in 8 s cut a page's frames from 201 to 18); beyond :data:`KDF_PENDING` checks waiting a login is refused
at once as busy, so a flood costs a bounded share of the CPU and memory.

:class:`AuditLog` appends one JSON line per security event (time in UTC,
peer, user, event, result) to a file, flushed at once, so that an operator
can see who tried what and when.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import datetime
import ipaddress
import json
import math
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

__all__ = ["ATTEMPTS", "HOST_ATTEMPTS", "KDF_PENDING", "KDF_WORKERS", "LOCKOUT_MAX_S", "LOCKOUT_S", "MAX_TRACKED",
           "WINDOW_S", "AuditLog", "KeyDerivations", "LoginBusy", "LoginGuard", "WriteAudit", "is_loopback",
           "key_derivations", "peer_host"]

#: Seconds between two audit lines of one kind of event from one host that anyone can cause at will.
THROTTLE_S = 1.0
#: Refused logins within the window that lock a user out, and a peer's host (all its accounts).
ATTEMPTS = 5
HOST_ATTEMPTS = 4 * ATTEMPTS
#: Seconds over which refusals are counted.
WINDOW_S = 60.0
#: First lockout, doubled with each refusal after it, up to the largest.
LOCKOUT_S, LOCKOUT_MAX_S = 30.0, 900.0
#: Names and hosts whose refusals are kept at most (a few hundred bytes each).
MAX_TRACKED = 4096


@dataclasses.dataclass
class _Record:
    refusals: list[float] = dataclasses.field(default_factory=list)
    locked_until: float = 0.0
    lockout_s: float = 0.0


def peer_host(peer: str) -> str:
    """The host of ``host:port`` (IPv6 with or without brackets: the port is what follows the last colon)."""
    host, colon, port = peer.rpartition(":")
    return host.strip("[]") if colon and port.isdigit() else peer


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address, no port) is this machine's loopback (all of 127.0.0.0/8, ``::1``)."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LoginGuard:
    """Counts refusals per user name and per peer; say whether either is locked now."""

    def __init__(self) -> None:
        #: By (kind, name), the one refused longest ago first.
        self._records: OrderedDict[tuple[str, str], _Record] = OrderedDict()
        self._lock = threading.Lock()

    def locked_for(self, user: str | None, peer: str | None, now: float) -> float:
        """Seconds the user or the peer is still locked out (0: may try)."""
        with self._lock:
            return max([0.0] + [r.locked_until - now for r in self._of(user, peer, now)])

    def refused(self, user: str | None, peer: str | None, now: float, *, while_locked: bool = False) -> None:
        """A refused login; ``while_locked``: refused for a lockout (no password checked), which counts only
        against what is locked (a locked account's tries must not lock its host out)."""
        with self._lock:
            for key, record in zip(self._keys(user, peer), self._of(user, peer, now)):
                if while_locked and record.locked_until <= now:
                    continue
                self._records.move_to_end(key)
                kind = key[0]
                record.refusals = [t for t in record.refusals if now - t < WINDOW_S] + [now]
                limit = ATTEMPTS if kind == "user" else HOST_ATTEMPTS
                if record.locked_until > now or len(record.refusals) >= limit:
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
        if host is not None and is_loopback(host):
            host = None  # every local user: counted per account only
        return [(kind, name) for kind, name in (("user", user), ("peer", host)) if name is not None]

    def _of(self, user: str | None, peer: str | None, now: float) -> list[_Record]:
        keys = self._keys(user, peer)
        for key in keys:
            if key not in self._records:
                self._make_room(keys, now)
                self._records[key] = _Record()
        return [self._records[key] for key in keys]

    def _make_room(self, keep: list[tuple[str, str]], now: float) -> None:
        if len(self._records) < MAX_TRACKED:
            return
        # A lockout that is over costs nothing to forget; a live one only when every record is live (then a
        # spray has cost MAX_TRACKED × ATTEMPTS key derivations).
        gone = next((k for k, r in self._records.items() if r.locked_until <= now and k not in keep), None)
        if gone is None:
            gone = next(k for k in self._records if k not in keep)
        del self._records[gone]


class LoginBusy(Exception):
    """More password checks are waiting than :data:`KDF_PENDING`: the login is refused without one."""


#: Password checks run at once (threads: scrypt releases the GIL), and the most waiting or running.
KDF_WORKERS, KDF_PENDING = 2, 8


class KeyDerivations:
    """A bounded pool for the password checks, awaited from an event loop."""

    def __init__(self, workers: int = KDF_WORKERS, pending: int = KDF_PENDING) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="moldosc-kdf")
        self.pending_limit = pending
        self._pending = 0
        self._lock = threading.Lock()

    async def run(self, check: Callable[[], bool]) -> bool:
        """``check()`` on the pool; :class:`LoginBusy` at once when the pool has its fill."""
        with self._lock:
            if self._pending >= self.pending_limit:
                raise LoginBusy(f"{self._pending} logins are being checked")
            self._pending += 1
        job = self._pool.submit(check)
        # Counted down when the check ends, or when it is dropped before it started (the client went away):
        # a check already running runs to its end and counts until then.
        job.add_done_callback(self._done)
        return await asyncio.wrap_future(job)

    def _done(self, _job) -> None:
        with self._lock:
            self._pending -= 1


_shared: KeyDerivations | None = None
_shared_lock = threading.Lock()


def key_derivations() -> KeyDerivations:
    """The process's pool, shared by the OPC UA server and the web view: together they use at most
    :data:`KDF_WORKERS` CPUs for logins."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = KeyDerivations()
        return _shared


class AuditLog:
    """Security events as JSON lines in ``path`` (created 0600: it names users and addresses)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o600)
        # A client's text may hold lone surrogates (JSON allows "\ud800"): kept as escapes, never an error.
        self._file = os.fdopen(fd, "a", encoding="utf-8", errors="backslashreplace")
        self._throttled: dict[tuple, tuple[float, int]] = {}

    def record(self, event: str, result: str, *, user: str | None = None, peer: str | None = None,
               detail: str | None = None, throttle: str | None = None) -> None:
        """One line; with ``throttle`` (the kind of event, e.g. its reason), at most one line per kind and
        peer host every :data:`THROTTLE_S`, the next saying how many were left out: events anyone can cause
        at will (a WebSocket without a session, a request beyond a limit) cannot fill the disk."""
        line = {"time": datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds"), "peer": peer,
                "user": user, "event": event, "result": result}
        if detail:
            line["detail"] = detail
        with self._lock:
            if throttle is not None:
                key = (event, result, throttle, peer_host(peer) if peer else None)
                now = time.monotonic()
                last, left_out = self._throttled.get(key, (-math.inf, 0))
                if now - last < THROTTLE_S:
                    self._throttled[key] = (last, left_out + 1)
                    return
                if len(self._throttled) > 4096:  # many hosts: forget the oldest kinds
                    self._throttled.clear()
                self._throttled[key] = (now, 0)
                if left_out:
                    line["detail"] = f"{detail or ''} ({left_out} more like it left out)".strip()
            self._file.write(json.dumps(line, ensure_ascii=False) + "\n")
            self._file.flush()

    def close(self) -> None:
        with self._lock:
            self._file.close()


#: Seconds between two audit lines of one user's accepted writes to one input (a controller writing its
#: command over OPC UA at 100 Hz would fill the disk with one line a write): the line says how many.
ACCEPTED_WRITES_EVERY_S = 1.0


class WriteAudit:
    """The audit lines of writes to the inputs: every refusal, with its value and reason; accepted writes
    one line per user and input every :data:`ACCEPTED_WRITES_EVERY_S` at most, with the value and how many
    were accepted since the last line. ``record(event, result, *, user, peer, detail)``; writes without a
    peer (the server's own) are not recorded."""

    def __init__(self, record: Callable[..., None], clock: Callable[[], float] | None = None) -> None:
        import time

        self._record = record
        self._clock = clock or time.monotonic
        self._last: dict[tuple[str | None, str], tuple[float, int]] = {}

    def refused(self, peer: str | None, user: str | None, name: str, value: object, why: str) -> None:
        if peer is not None:
            shown = f"{name} = {getattr(value, 'Value', value)!r}"
            # A check's own reason already names the input and value (`u = 0.5: allowed …`).
            self._record("write", "refused", user=user, peer=peer,
                         detail=why if why.startswith(f"{name} = ") else f"{shown}: {why}")

    def accepted(self, peer: str | None, user: str | None, name: str, value: float) -> None:
        if peer is None:
            return
        now = self._clock()
        last, since = self._last.get((user, name), (-float("inf"), 0))
        if now - last < ACCEPTED_WRITES_EVERY_S:
            self._last[(user, name)] = (last, since + 1)
            return
        more = f" ({since} more accepted since the last line)" if since else ""
        self._record("write", "accepted", user=user, peer=peer, detail=f"{name} = {value!r}{more}")
        self._last[(user, name)] = (now, 0)
