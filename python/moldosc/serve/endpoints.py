"""Where ``moldosc serve`` listens: the one parser of its endpoints
(``--udp HOST:PORT``, ``--opcua opc.tcp://HOST:PORT/PATH``, ``--web HOST:PORT``) and the one check
that they can be listened on, both before anything is built or started.

A HOST is an IP address (IPv6 in brackets, ``[::1]``) or ``localhost``; an
OPC UA endpoint may also name this machine by a host name. Loopback is the
default; any other address (``0.0.0.0`` included: every interface) needs
``allow_remote``. A PORT is 1 to 65535. The check binds the address and
releases it at once, so an address in use, one that is not this machine's
or a privileged port is refused with a message naming the argument, instead
of failing deep inside the loop or the OPC UA server after the plant is built.
"""

from __future__ import annotations

import dataclasses
import errno
import ipaddress
import re
import socket

from moldosc.errors import ConfigError, quoted

__all__ = ["Endpoint", "bind_error", "check_bindable", "check_endpoints", "parse_opcua", "parse_udp", "parse_web"]

#: An RFC 1123 host name label.
_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")

_UDP_EXAMPLE = "e.g. 127.0.0.1:5005 or [::1]:5005"
_OPCUA_EXAMPLE = "e.g. opc.tcp://127.0.0.1:4840/moldosc/"
_WEB_EXAMPLE = "e.g. 127.0.0.1:8080 or [::1]:8080"


@dataclasses.dataclass(frozen=True)
class Endpoint:
    """A parsed endpoint.

    Attributes
    ----------
    key
        The library argument it came from (``udp`` or ``endpoint``), for
        messages and the CLI's flag.
    text
        As given.
    host
        An IP address (IPv6 without brackets) or a host name.
    port
        1 to 65535 (0, "any free port", only where a caller allows it).
    path
        OPC UA: what follows the port (``/moldosc/``); empty for UDP.
    loopback
        Whether only this machine can reach it.
    """

    key: str
    text: str
    host: str
    port: int
    path: str = ""
    loopback: bool = True

    @property
    def socket_address(self) -> str:
        """``HOST:PORT`` as a socket address (IPv6 in brackets), what the real-time loop binds."""
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


def _refuse(key: str, text: str, why: str) -> ConfigError:
    return ConfigError(f"{key} = {quoted(text)}: {why}", key=key)


def _port(key: str, text: str, port: str, any_port: bool, example: str) -> int:
    if not port:
        raise _refuse(key, text, f"no port after the host's ':' ({example})")
    # ASCII digits only: int() also takes '+5', ' 5', '٥' and '5_000'.
    if not (port.isascii() and port.isdigit()):
        raise _refuse(key, text, f"port {quoted(port)} is not a number from 1 to 65535 ({example})")
    # Compared as text first: int() refuses digit strings over 4300 characters.
    value = int(port) if len(port) <= 6 else 1 << 20
    lowest = 0 if any_port else 1
    if not lowest <= value <= 65535:
        # Port 0 would bind any free port: no controller could be told where to connect.
        tail = " (0 would be any free port, which no controller could be told)" if value == 0 else ""
        raise _refuse(key, text, f"port {port[:8] + ('…' if len(port) > 8 else '')} is outside {lowest} to 65535{tail}")
    return value


def _bare_ipv6(host: str) -> bool:
    """Whether ``host`` is an IPv6 address (or one with part of the port) written without brackets."""
    if host.startswith("[") or ":" not in host:
        return False
    try:
        ipaddress.IPv6Address(host.partition("%")[0])
    except ValueError:
        return False
    return True


def _host(key: str, text: str, host: str, names: bool, example: str) -> tuple[str, bool]:
    """The host (brackets removed) and whether it is loopback."""
    if not host:
        raise _refuse(key, text, f"no host before the port ({example})")
    if host.startswith("[") or host.endswith("]"):
        inner = host[1:-1] if host.startswith("[") and host.endswith("]") else None
        if inner is None or "%" in inner:
            why = "scoped IPv6 addresses (%zone) are not supported" if inner else "unbalanced brackets"
            raise _refuse(key, text, f"{why} ({example})")
        try:
            address = ipaddress.IPv6Address(inner)
        except ValueError:
            raise _refuse(key, text, f"{quoted(inner)} in brackets is not an IPv6 address ({example})") from None
        return inner, _is_loopback(key, text, address)
    if host.lower() == "localhost":
        return "localhost", True
    try:
        v4 = ipaddress.IPv4Address(host)
    except ValueError:
        v4 = None
    if v4 is not None:
        return host, _is_loopback(key, text, v4)
    if names and len(host) <= 253 and all(_LABEL.fullmatch(label) for label in host.split(".")) \
            and not host.replace(".", "").isdigit():
        return host, False
    what = "an IP address, localhost or a host name" if names else "an IP address (IPv6 in brackets) or localhost"
    raise _refuse(key, text, f"host {quoted(host)} is not {what} ({example})")


def _is_loopback(key: str, text: str, address: ipaddress.IPv4Address | ipaddress.IPv6Address) -> bool:
    mapped = getattr(address, "ipv4_mapped", None)
    address = mapped or address
    if address.is_multicast or address == ipaddress.IPv4Address("255.255.255.255"):
        raise _refuse(key, text, f"{address} is a multicast or broadcast address: listen on an address of this "
                                 "machine (127.0.0.1 for this machine only)")
    return address.is_loopback


def _remote_check(endpoint: Endpoint, allow_remote: bool) -> Endpoint:
    if not endpoint.loopback and not allow_remote:
        raise ConfigError(f"{endpoint.key} = {quoted(endpoint.text)} listens beyond this machine "
                          "(loopback is 127.0.0.1, [::1] or localhost): set allow_remote to do that on purpose",
                          key="allow_remote")
    return endpoint


def parse_udp(text: str, *, allow_remote: bool = False, any_port: bool = False) -> Endpoint:
    """``--udp HOST:PORT``.

    Parameters
    ----------
    text
        ``HOST:PORT``: an IPv4 address, ``[IPv6]`` or ``localhost``.
    allow_remote
        Accept an address other than loopback.
    any_port
        Accept port 0 (the system picks a free one; tests read it back).

    Returns
    -------
    Endpoint

    Raises
    ------
    ConfigError
        Naming ``udp`` (or ``allow_remote``), the value and what is allowed.
    """
    return _host_port("udp", text, allow_remote, any_port, _UDP_EXAMPLE)


def parse_web(text: str, *, allow_remote: bool = False, any_port: bool = False) -> Endpoint:
    """``--web HOST:PORT``: as :func:`parse_udp` (a TCP port), naming ``web``."""
    return _host_port("web", text, allow_remote, any_port, _WEB_EXAMPLE)


def _host_port(key: str, text: str, allow_remote: bool, any_port: bool, example: str) -> Endpoint:
    if not isinstance(text, str):
        raise ConfigError(f"{key} = {quoted(repr(text))}: expected a string HOST:PORT ({example})", key=key)
    if not text.strip():
        raise _refuse(key, text, f"give HOST:PORT ({example})")
    if text != text.strip() or any(c.isspace() for c in text):
        raise _refuse(key, text, f"spaces are not part of HOST:PORT ({example})")
    if text.endswith("]") or ":" not in text:
        raise _refuse(key, text, f"expected HOST:PORT ({example})")
    if "://" in text:
        raise _refuse(key, text, f"HOST:PORT takes no scheme ({example})")
    host, _, port = text.rpartition(":")
    if _bare_ipv6(host):  # the port cannot be told from the address
        raise _refuse(key, text, f"an IPv6 address is written in brackets, e.g. {example.split(' or ')[-1]}")
    name, loopback = _host(key, text, host, names=False, example=example)
    number = _port(key, text, port, any_port, example)
    # The listener binds an IP address: localhost is its IPv4 loopback.
    name = "127.0.0.1" if name == "localhost" else name
    return _remote_check(Endpoint(key, text, name, number, loopback=loopback), allow_remote)


def parse_opcua(text: str, *, allow_remote: bool = False) -> Endpoint:
    """``--opcua opc.tcp://HOST:PORT/PATH``.

    Parameters
    ----------
    text
        The endpoint URL; HOST as for :func:`parse_udp`, or (with
        ``allow_remote``) a host name of this machine.
    allow_remote
        Accept an address other than loopback.

    Returns
    -------
    Endpoint

    Raises
    ------
    ConfigError
        Naming ``endpoint`` (or ``allow_remote``), the value and what is allowed.
    """
    key = "endpoint"
    if not isinstance(text, str):
        raise ConfigError(f"endpoint = {quoted(repr(text))}: expected a URL ({_OPCUA_EXAMPLE})", key=key)
    if not text.strip() or any(c.isspace() or not c.isprintable() for c in text):
        raise _refuse(key, text, f"expected opc.tcp://HOST:PORT/PATH without spaces ({_OPCUA_EXAMPLE})")
    scheme, sep, rest = text.partition("://")
    if not sep or scheme.lower() != "opc.tcp":
        raise _refuse(key, text, f"expected opc.tcp://HOST:PORT/PATH ({_OPCUA_EXAMPLE})")
    if "?" in rest or "#" in rest:
        raise _refuse(key, text, "an endpoint has no query (?) or fragment (#)")
    netloc, slash, path = rest.partition("/")
    if "@" in netloc:
        # Not echoed: what stands before the @ may be a password.
        raise ConfigError("endpoint: the URL holds a user name or password (before '@'); they do not go in the "
                          "endpoint: give them in the users file", key=key)
    host, colon, port = netloc.rpartition(":")
    if not colon or netloc.endswith("]"):
        raise _refuse(key, text, f"no port: expected opc.tcp://HOST:PORT/PATH ({_OPCUA_EXAMPLE})")
    if _bare_ipv6(host):
        raise _refuse(key, text, "an IPv6 address is written in brackets, e.g. opc.tcp://[::1]:4840/")
    name, loopback = _host(key, text, host, names=True, example=_OPCUA_EXAMPLE)
    number = _port(key, text, port, False, _OPCUA_EXAMPLE)
    return _remote_check(Endpoint(key, text, name, number, slash + path, loopback=loopback), allow_remote)


def bind_error(endpoint: Endpoint, exc: OSError) -> ConfigError:
    """What an :class:`OSError` from binding ``endpoint`` means, in one line naming its argument."""
    where = f"{endpoint.key} = {quoted(endpoint.text)}"
    code = exc.errno
    if isinstance(exc, socket.gaierror):
        why = f"cannot resolve the host {quoted(endpoint.host)} ({exc.strerror})"
    elif code == errno.EADDRINUSE:
        why = (f"port {endpoint.port} is already in use on {endpoint.host} (another server, or a moldosc serve "
               "still running): choose another port or stop the other")
    elif code == errno.EADDRNOTAVAIL:
        why = (f"{endpoint.host} is not an address of this machine: listen on one of its own addresses "
               "(0.0.0.0 listens on all of them)")
    elif code in (errno.EACCES, errno.EPERM) and endpoint.port < 1024:
        why = (f"port {endpoint.port} is privileged (below 1024): it needs root or CAP_NET_BIND_SERVICE; choose "
               "a port from 1024 to 65535")
    elif code == errno.EAFNOSUPPORT:
        why = f"this machine has no {'IPv6' if ':' in endpoint.host else 'IPv4'} networking"
    else:
        why = f"cannot listen there ({exc.strerror or exc})"
    return ConfigError(f"{where}: {why}", key=endpoint.key)


def _addresses(endpoint: Endpoint, kind: int) -> list[tuple[int, tuple]]:
    """The socket addresses binding ``endpoint`` means (a host name may give several)."""
    flags = socket.AI_PASSIVE | (socket.AI_NUMERICHOST if endpoint.key in ("udp", "web") else 0)
    infos = socket.getaddrinfo(endpoint.host, endpoint.port, type=kind, flags=flags)
    return list(dict.fromkeys((family, address) for family, _, _, _, address in infos))


def check_bindable(endpoint: Endpoint) -> None:
    """Bind ``endpoint`` (UDP for ``udp``, TCP for OPC UA) and release it at once.

    The sockets are set up as their real listeners set theirs up (asyncio's
    TCP server: ``SO_REUSEADDR``, IPv6 only on IPv6 sockets; Rust's UDP
    socket: neither), so what binds here binds there.

    Raises
    ------
    ConfigError
        From :func:`bind_error`.
    """
    kind = socket.SOCK_DGRAM if endpoint.key == "udp" else socket.SOCK_STREAM
    try:
        for family, address in _addresses(endpoint, kind):
            with socket.socket(family, kind) as s:
                if kind == socket.SOCK_STREAM:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    if family == socket.AF_INET6:
                        s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
                s.bind(address)
    except OSError as exc:
        raise bind_error(endpoint, exc) from None


def check_endpoints(udp: str | None, opcua: str | None, allow_remote: bool = False,
                    any_port: bool = False, web: Endpoint | None = None) -> tuple[Endpoint | None, Endpoint | None]:
    """Parse the UDP and OPC UA endpoints and check that they, and the web view's (``web``, parsed by
    :func:`parse_web` with its own options), can be listened on; the two TCP ones on different ports.

    Returns
    -------
    tuple
        The UDP and OPC UA :class:`Endpoint` (None where not given).
    """
    udp_endpoint = None if udp is None else parse_udp(udp, allow_remote=allow_remote, any_port=any_port)
    opcua_endpoint = None if opcua is None else parse_opcua(opcua, allow_remote=allow_remote)
    if web is not None and opcua_endpoint is not None and web.port == opcua_endpoint.port:
        raise ConfigError(f"web = {quoted(web.text)} and endpoint = {quoted(opcua_endpoint.text)}: both on port "
                          f"{web.port}; give each its own port", key="web")
    for endpoint in (udp_endpoint, opcua_endpoint, web):
        if endpoint is not None and endpoint.port:
            check_bindable(endpoint)
    return udp_endpoint, opcua_endpoint
