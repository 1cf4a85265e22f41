"""The UDP fast path's packets as a controller writes and reads them, and the key that authenticates them.

The format is the core's (``crates/moldosc-rt/src/packet.rs``). Version 3,
authenticated with HMAC-SHA256 under a 32-byte key both sides hold and bound
to a nonce the plant draws for each run and anew at each reset: 64-byte
controller packets ``<4sBBHIIdQ`` + tag (magic ``MOSC``, 3, kind, 0,
sequence, 0, u, nonce: a command, kind 1; a hello, kind 3, carries the
controller's random challenge where a command has u, and nonce 0), the
plant's 64-byte welcome answering a hello (kind 4: flags (2: a command was
applied under the nonce), the last sequence applied, 0, the challenge, the
nonce; the tag) and its 120-byte measurement (the version 1 fields with
version 3, then ``<Q`` nonce, then the tag over the 88 bytes before it).
A controller says hello, sends its commands under the welcome's nonce with
sequences after the one acknowledged, and starts afresh under the new nonce
a measurement carries after a reset; a command under another nonce (a
replay from another run or from before a reset) is stale, as is an older
sequence. :class:`Controller` does this.

Version 1 (24-byte command ``<4sBBHIId``, 80-byte measurement, no key, no
nonce) is served only on loopback behind ``--udp-insecure-no-auth``: any
local process can command the valve through it.

The key file holds the key as 64 hexadecimal characters (one line), made by
``moldosc udpkey FILE``; it may be readable by its owner only.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import socket
import stat
import struct
import tempfile
import time
from pathlib import Path

from moldosc.errors import ConfigError, quoted

__all__ = ["KEY_BYTES", "Controller", "decode_measurement", "decode_welcome", "encode_command", "encode_hello",
           "load_key", "new_key_file"]

KEY_BYTES = 32
VERSION_AUTHENTICATED = 3
_V1 = struct.Struct("<4sBBHIId")
#: The part of a version 3 controller packet the tag signs.
_V3 = struct.Struct("<4sBBHIIdQ")
_WELCOME = struct.Struct("<4sBBHIIQQ")
_MEASUREMENT = struct.Struct("<4sBBHII8d")
_NONCE = struct.Struct("<Q")
TAG_BYTES = 32
_SEQUENCE_FLAG = 2


def _sign(key: bytes, body: bytes) -> bytes:
    return body + hmac.new(key, body, hashlib.sha256).digest()


def _verified(data: bytes, key: bytes, size: int, what: str) -> bytes:
    body, tag = data[:-TAG_BYTES], data[-TAG_BYTES:]
    if len(data) != size + TAG_BYTES or not hmac.compare_digest(tag, hmac.new(key, body, hashlib.sha256).digest()):
        raise ValueError(f"not a {what} signed with this key")
    return body


def encode_command(sequence: int, command: float, key: bytes | None = None, nonce: int = 0) -> bytes:
    """A command packet: version 1 without a key, version 3 (signed, under the plant's ``nonce``) with one."""
    if key is None:
        return _V1.pack(b"MOSC", 1, 1, 0, sequence, 0, command)
    return _sign(key, _V3.pack(b"MOSC", VERSION_AUTHENTICATED, 1, 0, sequence, 0, command, nonce))


def encode_hello(key: bytes, challenge: int) -> bytes:
    """A hello: asks the plant for its nonce; ``challenge`` (random, 64 bits) comes back in the welcome."""
    body = _V3.pack(b"MOSC", VERSION_AUTHENTICATED, 3, 0, 0, 0, 0.0, 0)
    return _sign(key, body[:16] + challenge.to_bytes(8, "little") + body[24:])


def decode_welcome(data: bytes, key: bytes, challenge: int) -> dict:
    """The nonce and the last sequence applied under it (None: none) of the welcome to ``challenge``."""
    body = _verified(data, key, _WELCOME.size, "welcome")
    magic, version, kind, flags, sequence, _, echoed, nonce = _WELCOME.unpack(body)
    if (magic, version, kind) != (b"MOSC", VERSION_AUTHENTICATED, 4) or echoed != challenge:
        raise ValueError("not the welcome to this hello")
    return {"nonce": nonce, "acknowledged": sequence if flags & _SEQUENCE_FLAG else None}


def decode_measurement(data: bytes, key: bytes | None = None) -> dict:
    """A measurement packet's fields; with a key, only one the key signed (else ValueError)."""
    if key is not None:
        data = _verified(data, key, _MEASUREMENT.size + _NONCE.size, "measurement")
    elif len(data) != _MEASUREMENT.size:
        raise ValueError(f"{len(data)} bytes: a version 1 measurement has {_MEASUREMENT.size}")
    magic, version, kind, flags, step, acknowledged, *values = _MEASUREMENT.unpack(data[:_MEASUREMENT.size])
    if magic != b"MOSC" or kind != 2 or version != (1 if key is None else VERSION_AUTHENTICATED):
        raise ValueError("not a moldosc measurement of this version")
    fields = dict(zip(("t", "x_p", "x_m", "v_m", "P_A", "P_B", "x_s", "u"), values))
    out = {"flags": flags, "step": step, "acknowledged": acknowledged, **fields}
    if key is not None:
        out["nonce"] = _NONCE.unpack(data[_MEASUREMENT.size:])[0]
    return out


class Controller:
    """A version 3 controller's side of the protocol over a UDP socket: hello, then commands under the
    plant's nonce with increasing sequences, following a new nonce a measurement carries (a reset)."""

    def __init__(self, sock: socket.socket, address: tuple[str, int], key: bytes) -> None:
        self.sock, self.address, self.key = sock, address, key
        self.nonce: int | None = None
        self.sequence = 0

    def hello(self, tries: int = 20) -> int:
        """Learn the nonce (and the sequence to go on from); the socket's timeout bounds each try."""
        wait = self.sock.gettimeout() or 1.0
        for _ in range(tries):
            challenge = secrets.randbits(64)
            self.sock.sendto(encode_hello(self.key, challenge), self.address)
            # Measurements keep arriving while the welcome is awaited: each try ends at its deadline, not at
            # the first quiet moment (which a running plant never leaves).
            deadline = time.monotonic() + wait
            try:
                while time.monotonic() < deadline:
                    data = self.sock.recvfrom(512)[0]
                    try:
                        welcome = decode_welcome(data, self.key, challenge)
                    except ValueError:
                        continue  # a measurement or another hello's welcome
                    self.nonce, self.sequence = welcome["nonce"], welcome["acknowledged"] or 0
                    return self.nonce
            except TimeoutError:
                continue
        raise TimeoutError(f"no welcome from {self.address} in {tries} hellos")

    def send(self, command: float) -> None:
        if self.nonce is None:
            self.hello()
        self.sequence = (self.sequence + 1) % 2**32
        self.sock.sendto(encode_command(self.sequence, command, self.key, self.nonce or 0), self.address)

    def receive(self) -> dict:
        """The next measurement (signed with the key); a new nonce in it is followed from the next command."""
        while True:
            data = self.sock.recvfrom(512)[0]
            try:
                m = decode_measurement(data, self.key)
            except ValueError:
                continue  # a late welcome
            if m["nonce"] != self.nonce:
                self.nonce, self.sequence = m["nonce"], 0
            return m


def load_key(path: str | os.PathLike) -> bytes:
    """The 32-byte key of a key file (64 hex characters), refused if others may read it."""
    where = f"udp_key = {quoted(os.fspath(path), 240)}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read ({exc.strerror})", key="udp_key") from None
    with os.fdopen(fd, "rb") as f:
        mode = os.fstat(f.fileno()).st_mode
        if not stat.S_ISREG(mode):
            raise ConfigError(f"{where}: not a regular file", key="udp_key")
        if mode & 0o077:
            raise ConfigError(f"{where}: others can read it (mode {stat.S_IMODE(mode):o}): whoever reads the key "
                              "can command the valve; chmod 600 it", key="udp_key")
        data = f.read(1024)
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(f"{where}: holds no key of {KEY_BYTES} bytes as {2 * KEY_BYTES} hexadecimal characters "
                          "(`moldosc udpkey FILE` makes one)", key="udp_key")
    return key


def new_key_file(path: str | os.PathLike) -> Path:
    """Write a new random key to ``path`` (mode 0600; an existing file is not replaced)."""
    target = Path(path)
    if os.path.lexists(target):
        raise ConfigError(f"udp_key = {quoted(os.fspath(path), 240)}: exists; a key is not replaced (controllers "
                          "hold it): remove it first to make a new one", key="udp_key")
    temporary = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)  # as every output's missing folders are made
        fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}-")  # mode 0600
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(secrets.token_bytes(KEY_BYTES).hex() + "\n")
        os.link(temporary, target)  # whole, and never over a file made meanwhile
    except OSError as exc:
        raise ConfigError(f"udp_key = {quoted(os.fspath(path), 240)}: cannot write ({exc.strerror or exc})",
                          key="udp_key") from None
    finally:
        if temporary is not None and os.path.exists(temporary):
            os.unlink(temporary)
    return target
