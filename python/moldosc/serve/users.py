"""Who may use the OPC UA server, with which role, and how their passwords are kept.

A users file is UTF-8 text, one account per line (LF or CRLF; a leading
byte-order mark is dropped; blank lines and lines whose first non-blank
character is ``#`` are skipped)::

    name:role:$scrypt$ln=15,r=8,p=1$SALT$KEY

``role`` is ``viewer`` (read, browse, subscribe) or ``operator`` (also write
the inputs and call the methods). The password is kept as its scrypt key
(RFC 7914; SALT and KEY in unpadded base64), written by ``moldosc opcua
adduser FILE NAME --role ROLE``. A line ``name:password`` is the older form:
an operator whose password is kept in clear, accepted with a warning at
start (the password is everything after the first ``:``, so it cannot begin
with ``viewer:$scrypt$`` or ``operator:$scrypt$``). ``$MOLDOSC_OPCUA_USERS``
holds comma-separated entries of the same forms. Anonymous clients
(``--allow-anonymous``) are viewers.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import hashlib
import hmac
import os
import re
import secrets
import stat
import tempfile
from pathlib import Path

from moldosc.errors import ConfigError, quoted

__all__ = ["MIN_PASSWORD", "ROLES", "USERS_ENV", "USERS_FILE_LIMIT", "Account", "add_user", "hash_password",
           "load_users", "parse_users", "parse_users_file", "unknown_account"]

#: Environment variable with ``user:password[,user:password…]``.
USERS_ENV = "MOLDOSC_OPCUA_USERS"

#: The roles, each allowed what the one before it is and more (:mod:`moldosc.serve.roles`).
ROLES = ("viewer", "operator")

#: The largest users file read: it holds a few lines of accounts, so a
#: bigger file is the wrong file (and is not read into memory whole).
USERS_FILE_LIMIT = 1 << 20

#: Characters of a file name shown in a message (a path is worth reading whole, a flood is not).
PATH_SHOWN = 240

#: Fewest characters of a password ``adduser`` accepts (NIST SP 800-63B asks at least 8 of a chosen one).
MIN_PASSWORD = 10

#: scrypt's cost for new keys: 2**15 × 8 × 128 B = 32 MiB and ~0.1 s a login (OWASP's minimum is 2**17 at
#: r = 8 for web logins at scale; one testbed's handful of operators, behind a lockout, is not that).
SCRYPT_LN, SCRYPT_R, SCRYPT_P = 15, 8, 1
#: What a file's key may ask for: enough for any sensible choice, not a login that takes minutes or
#: gigabytes (the file is the operator's, but a wrong one should not stall the server).
_SCRYPT_LIMITS = {"ln": (10, 20), "r": (1, 16), "p": (1, 4)}
_SCRYPT_KEY_BYTES = 32
#: The most memory one login's key derivation may take (128 · r · 2**ln bytes): a few logins at once must not
#: take the machine's memory from the real-time loop.
_SCRYPT_MAX_MEMORY = 256 << 20

_HASHED = re.compile(r"^([A-Za-z0-9_-]+):\$scrypt\$(.*)$")
_PARAMS = re.compile(r"^ln=(\d+),r=(\d+),p=(\d+)\$([A-Za-z0-9+/]+)\$([A-Za-z0-9+/]+)$")

#: Characters no user name or password may hold: controls (a tab inside a
#: password is kept) and the Unicode line and paragraph separators.
_CONTROL = {chr(c) for c in (*range(0x20), *range(0x7F, 0xA0)) if c != 0x09} | {"\u2028", "\u2029"}


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii").rstrip("=")


def _unb64(text: str) -> bytes:
    return base64.b64decode(text + "=" * (-len(text) % 4), validate=True)


@dataclasses.dataclass(frozen=True)
class Account:
    """One user's role and secret: an scrypt key (``hashed``), or the password itself (the older form)."""

    role: str
    secret: str
    hashed: bool

    def verifies(self, password: str) -> bool:
        """Whether ``password`` is this account's, in time that does not depend on where it differs."""
        if not self.hashed:
            return hmac.compare_digest(self.secret.encode(), password.encode())
        ln, r, p, salt, key = _scrypt_parts(self.secret)
        derived = hashlib.scrypt(password.encode(), salt=salt, n=1 << ln, r=r, p=p, dklen=len(key),
                                 maxmem=256 * r * (1 << ln) + (1 << 20))
        return hmac.compare_digest(derived, key)


def _scrypt_parts(text: str) -> tuple[int, int, int, bytes, bytes]:
    """``ln=…,r=…,p=…$SALT$KEY`` as numbers and bytes, or ValueError."""
    match = _PARAMS.match(text)
    if match is None:
        raise ValueError("expected $scrypt$ln=N,r=N,p=N$SALT$KEY")
    ln, r, p = (int(g) for g in match.groups()[:3])
    for name, value in (("ln", ln), ("r", r), ("p", p)):
        low, high = _SCRYPT_LIMITS[name]
        if not low <= value <= high:
            raise ValueError(f"scrypt {name} = {value}: allowed {low} to {high}")
    if 128 * r << ln > _SCRYPT_MAX_MEMORY:
        raise ValueError(f"scrypt ln = {ln}, r = {r} take {128 * r << ln >> 20} MiB a login; allowed "
                         f"{_SCRYPT_MAX_MEMORY >> 20} MiB")
    try:
        salt, key = _unb64(match.group(4)), _unb64(match.group(5))
    except ValueError:
        raise ValueError("its salt or key is not base64") from None
    if len(salt) < 16 or len(key) < 16:
        raise ValueError("its salt and key must be at least 16 bytes")
    return ln, r, p, salt, key


def hash_password(password: str, *, ln: int = SCRYPT_LN, r: int = SCRYPT_R, p: int = SCRYPT_P) -> str:
    """``ln=…,r=…,p=…$SALT$KEY``: the scrypt key of ``password`` with a new random salt."""
    salt = secrets.token_bytes(16)
    key = hashlib.scrypt(password.encode(), salt=salt, n=1 << ln, r=r, p=p, dklen=_SCRYPT_KEY_BYTES,
                         maxmem=256 * r * (1 << ln) + (1 << 20))
    return f"ln={ln},r={r},p={p}${_b64(salt)}${_b64(key)}"


@functools.cache
def unknown_account() -> Account:
    """What an unknown user name is checked against, so that its refusal takes as long as a wrong password's
    (the time would otherwise tell which names exist); made once, when first needed."""
    return Account("viewer", hash_password(secrets.token_urlsafe(16)), True)


def load_users(path: str | Path | None) -> dict[str, Account]:
    """Accounts from a users file, or from ``$MOLDOSC_OPCUA_USERS`` when ``path`` is None.

    Returns
    -------
    dict
        Each user name's :class:`Account` (empty where the variable is unset).

    Raises
    ------
    ConfigError
        One line naming the file (or variable) and the line (or entry) at
        fault; a password is never shown.
    """
    if path is None:
        text = os.environ.get(USERS_ENV, "")
        return parse_users([(i, entry) for i, entry in enumerate(text.split(","), 1)], f"${USERS_ENV}", "entry",
                           None)
    where = f"users = {quoted(os.fspath(path), PATH_SHOWN)}"
    return parse_users_file(_read_users_file(path, where), where)


def _read_users_file(path: str | Path, where: str) -> bytes:
    try:
        # Non-blocking, so that a FIFO given by mistake is refused below instead of waiting for a writer.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read ({exc.strerror})", key="users") from None
    except ValueError:  # a NUL in the path
        raise ConfigError(f"{where}: not a usable path", key="users") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        what = "is a directory, not a users file" if stat.S_ISDIR(mode) else \
            "is not a regular file (a FIFO, device or socket)"
        raise ConfigError(f"{where}: {what}", key="users")
    if mode & 0o022:
        os.close(fd)
        raise ConfigError(f"{where}: others can write it (mode {stat.S_IMODE(mode):o}): they could add an operator; "
                          "chmod 600 it", key="users")
    with os.fdopen(fd, "rb") as f:
        try:
            data = f.read(USERS_FILE_LIMIT + 1)
        except OSError as exc:
            raise ConfigError(f"{where}: cannot read ({exc.strerror})", key="users") from None
    if len(data) > USERS_FILE_LIMIT:
        raise ConfigError(f"{where}: is larger than {USERS_FILE_LIMIT >> 20} MiB; a users file holds lines of "
                          "name:role:key", key="users")
    return data


def parse_users_file(data: bytes, where: str = "users file") -> dict[str, Account]:
    """Accounts from the bytes of a users file (the module's format; see :func:`parse_users`).

    Raises
    ------
    ConfigError
        Key ``users``; one line, no password shown.
    """
    lines = data.split(b"\n")
    for number, raw in enumerate(lines, 1):
        if b"\0" in raw:
            raise ConfigError(f"{where}: line {number} holds a NUL byte: this is a binary file, not a users file",
                              key="users")
    entries = []
    for number, raw in enumerate(lines, 1):
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"{where}: line {number} is not UTF-8 text", key="users") from None
        if number == 1:
            text = text.removeprefix("\ufeff")  # the mark some editors put first
        entries.append((number, text.removesuffix("\r")))
    users = parse_users(entries, where, "line", "users")
    if not users:
        raise ConfigError(f"{where}: holds no account (name:role:key, or name:password)", key="users")
    return users


def parse_users(entries: list[tuple[int, str]], where: str, unit: str, key: str | None) -> dict[str, Account]:
    """Accounts from numbered entries, ``name:role:$scrypt$…`` or ``name:password``.

    An entry is stripped of surrounding white space; blank entries and those
    starting with ``#`` are skipped. The user name is what comes before the
    first ``:`` (nothing else, no spaces before the colon). Neither name nor
    password may be empty or hold control characters, and each user is given
    once.

    Parameters
    ----------
    entries
        (number, text) of each line or entry, numbered as the user sees them.
    where
        How messages name the source.
    unit
        ``line`` or ``entry``, for messages.
    key
        The error's key (None for the environment variable).

    Raises
    ------
    ConfigError
        One line naming the source and the entry by its number: nothing of
        the entries is shown (a line without ``:`` may be a password, a
        "name" may be the end of one).
    """
    users: dict[str, Account] = {}
    seen: dict[str, list[int]] = {}
    for number, text in entries:
        entry = text.strip()
        if not entry or entry.startswith("#"):
            continue
        at = f"{where}: {unit} {number}"
        bad = sorted({c for c in entry if c in _CONTROL or "\ud800" <= c <= "\udfff"})
        if bad:
            what = "is not UTF-8 text" if "\ud800" <= bad[-1] <= "\udfff" else \
                f"holds the control character U+{ord(bad[0]):04X}"
            raise ConfigError(f"{at} {what}; expected name:role:key or name:password", key=key)
        name, colon, rest = entry.partition(":")
        if not colon:
            raise ConfigError(f"{at} has no ':' after the user name; expected name:role:key or name:password",
                              key=key)
        if not name:
            raise ConfigError(f"{at}: no user name before the ':'", key=key)
        if name != name.rstrip():
            raise ConfigError(f"{at}: the user name is followed by spaces before the ':'", key=key)
        if not rest:
            raise ConfigError(f"{at}: the password after the ':' is empty", key=key)
        hashed = _HASHED.match(rest)
        if hashed is not None:
            role = hashed.group(1)
            if role not in ROLES:
                raise ConfigError(f"{at}: role {role!r} is not one of {', '.join(ROLES)}", key=key)
            try:
                _scrypt_parts(hashed.group(2))
            except ValueError as exc:
                raise ConfigError(f"{at}: the password key is malformed ({exc})", key=key) from None
            account = Account(role, hashed.group(2), True)
        else:
            account = Account("operator", rest, False)
        seen.setdefault(name, []).append(number)
        users[name] = account
    for numbers in seen.values():
        if len(numbers) > 1:
            listed = ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]}"
            units = "entries" if unit == "entry" else f"{unit}s"
            raise ConfigError(f"{where}: {units} {listed} name the same user: give each user once", key=key)
    return users


def add_user(path: str | Path, name: str, role: str, password: str, *, replace: bool = False) -> bool:
    """Add (or, with ``replace``, change) the account ``name`` in the users file ``path``, keeping its password
    as an scrypt key; made if missing. Returns whether an account was replaced.

    The file is rewritten whole, atomically, readable by its owner only (it
    holds keys that an offline search could attack); its other lines are
    kept as they are.

    Raises
    ------
    ConfigError
        A name, role or password the format cannot hold, a password shorter
        than :data:`MIN_PASSWORD`, a name already present without ``replace``,
        or an existing file that is not a users file.
    """
    where = f"users = {quoted(os.fspath(path), PATH_SHOWN)}"
    if role not in ROLES:
        raise ConfigError(f"role = {role!r}: must be one of {', '.join(ROLES)}", key="role")
    if not name or ":" in name or name != name.strip() or name.startswith("#") or any(c in _CONTROL for c in name):
        raise ConfigError(f"name = {name!r}: a user name is not empty, holds no ':', control characters or "
                          "surrounding spaces, and does not start with '#'", key="name")
    if len(password) < MIN_PASSWORD or any(c in _CONTROL for c in password) or password != password.strip():
        raise ConfigError(f"the password: must be at least {MIN_PASSWORD} characters, without control characters "
                          "or surrounding spaces", key="password")
    target = Path(path)
    lines: list[str] = []
    replaced = False
    if os.path.lexists(target):
        data = _read_users_file(target, where)
        if data.strip():
            parse_users_file(data, where)  # a file that is not a users file is refused, not rewritten
        for line in data.decode("utf-8").removeprefix("\ufeff").splitlines():
            if line.strip().partition(":")[0] == name and not line.strip().startswith("#"):
                if not replace:
                    raise ConfigError(f"{where}: already has the user {name!r}; give --replace to change its role "
                                      "or password", key="name")
                replaced = True
                continue
            lines.append(line)
    lines.append(f"{name}:{role}:$scrypt${hash_password(password)}")
    temporary = None
    try:
        fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}-")  # mode 0600
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write("\n".join(lines) + "\n")
        os.replace(temporary, target)
    except OSError as exc:
        if temporary is not None and os.path.exists(temporary):
            os.unlink(temporary)
        raise ConfigError(f"{where}: cannot write ({exc.strerror or exc})", key="users") from None
    return replaced
