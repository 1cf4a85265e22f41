"""The UDP fast path's packets as a controller writes and reads them, and the key that authenticates them.

The format is the core's (``crates/moldosc-rt/src/packet.rs``): version 1
(24-byte command, 80-byte measurement; loopback only, no key) and version 2,
authenticated with HMAC-SHA256 under a 32-byte key both sides hold: a
56-byte command ``<4sBBHIId`` + tag (magic ``MOSC``, 2, 1, 0, sequence,
session, u; the tag over those 24 bytes) and a 120-byte measurement (the
version 1 fields with version 2, then ``<II`` session, 0, then the tag over
the 88 bytes before it). A controller draws a random session at each start:
the plant follows a new session at once (a restarted controller) but never
one it has replaced (a replay), and within a session the sequence must
increase.

The key file holds the key as 64 hexadecimal characters (one line), made by
``moldosc udpkey FILE``; it may be readable by its owner only.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import struct
import tempfile
from pathlib import Path

from moldosc.errors import ConfigError, quoted

__all__ = ["KEY_BYTES", "decode_measurement", "encode_command", "load_key", "new_key_file"]

KEY_BYTES = 32
#: A command's fields (version 2: the part the tag signs, the reserved word being the session).
_COMMAND = struct.Struct("<4sBBHIId")
_MEASUREMENT = struct.Struct("<4sBBHII8d")
_SESSION = struct.Struct("<II")
TAG_BYTES = 32


def encode_command(sequence: int, command: float, key: bytes | None = None, session: int = 0) -> bytes:
    """A command packet: version 1 without a key, version 2 (signed) with one."""
    if key is None:
        return _COMMAND.pack(b"MOSC", 1, 1, 0, sequence, 0, command)
    body = _COMMAND.pack(b"MOSC", 2, 1, 0, sequence, session, command)
    return body + hmac.new(key, body, hashlib.sha256).digest()


def decode_measurement(data: bytes, key: bytes | None = None) -> dict:
    """A measurement packet's fields; with a key, only one the key signed (else ValueError)."""
    if key is not None:
        body, tag = data[:-TAG_BYTES], data[-TAG_BYTES:]
        if len(data) != _MEASUREMENT.size + _SESSION.size + TAG_BYTES or not hmac.compare_digest(
                tag, hmac.new(key, body, hashlib.sha256).digest()):
            raise ValueError("not a measurement signed with this key")
    elif len(data) != _MEASUREMENT.size:
        raise ValueError(f"{len(data)} bytes: a version 1 measurement has {_MEASUREMENT.size}")
    magic, version, kind, flags, step, acknowledged, *values = _MEASUREMENT.unpack(data[:_MEASUREMENT.size])
    if magic != b"MOSC" or kind != 2 or version != (1 if key is None else 2):
        raise ValueError("not a moldosc measurement of this version")
    fields = dict(zip(("t", "x_p", "x_m", "v_m", "P_A", "P_B", "x_s", "u"), values))
    out = {"flags": flags, "step": step, "acknowledged": acknowledged, **fields}
    if key is not None:
        out["session"] = _SESSION.unpack(data[_MEASUREMENT.size:_MEASUREMENT.size + _SESSION.size])[0]
    return out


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
