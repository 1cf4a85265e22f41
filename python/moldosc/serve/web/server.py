"""The web view's server: uvicorn on its own thread and asyncio loop, over HTTP on loopback or HTTPS.

Beyond loopback (``allow_remote``) the view is served over HTTPS only, with the key pair in ``cert_dir``
(:data:`WEB_KEY`, :data:`WEB_CERT`, PEM): the operator's own, or, when neither file is there, a self-signed
one made at the first start (its SHA-256 fingerprint is printed, to be compared with the browser's). The
folder is checked as the OPC UA server's is (nobody else may write it; the key is its owner's only).
"""

from __future__ import annotations

import asyncio
import dataclasses
import datetime
import hashlib
import ipaddress
import logging
import os
import stat
import threading
import time
from pathlib import Path
from typing import Any

from moldosc.errors import ConfigError, MoldoscError
from moldosc.serve.endpoints import bind_error, parse_web
from moldosc.serve.logins import AuditLog, is_loopback
from moldosc.serve.users import USERS_ENV, Account
from moldosc.serve.web.app import LOOPBACK_HOSTS, build_app
from moldosc.serve.web.auth import WebSessions
from moldosc.serve.web.clients import MAX_MESSAGE_BYTES, ViewHub

__all__ = ["AUDIT_LOG", "WEB_CERT", "WEB_KEY", "WebOptions", "WebServer", "check_web_cert_dir", "check_web_options"]

log = logging.getLogger("moldosc.web")

#: The HTTPS key pair in ``cert_dir``, and the audit log (shared with the OPC UA server's).
WEB_KEY, WEB_CERT, AUDIT_LOG = "web-key.pem", "web-cert.pem", "audit.jsonl"
#: Days a self-signed certificate made here is valid.
SELF_SIGNED_DAYS = 365


@dataclasses.dataclass(frozen=True)
class WebOptions:
    endpoint: str = "127.0.0.1:8080"
    users: dict[str, Account] = dataclasses.field(default_factory=dict)
    cert_dir: Path = Path(".moldosc-opcua")
    allow_anonymous: bool = False
    allow_remote: bool = False
    #: Accept port 0 (any free port; tests read it back from :attr:`WebServer.url`).
    any_port: bool = False


def check_web_cert_dir(cert_dir: Path, https: bool) -> None:
    """Refuse the folder as the OPC UA server does (:func:`~moldosc.serve.opcua.check_cert_dir`: others may
    write it, its OPC UA key pair is broken), and, over HTTPS, a web key pair of one file, a key others may
    read, or a pair that does not belong together."""
    from moldosc.serve.opcua import check_cert_dir

    def refuse(what: str) -> ConfigError:
        return ConfigError(f"cert_dir = {str(cert_dir)!r}: {what}", key="cert_dir")

    check_cert_dir(cert_dir)
    if not https or not cert_dir.exists():
        return
    key, cert = cert_dir / WEB_KEY, cert_dir / WEB_CERT
    if key.exists() != cert.exists():
        have, missing = (key, cert) if key.exists() else (cert, key)
        raise refuse(f"{have.name} without {missing.name}: give both (PEM), or neither for a self-signed pair")
    if key.exists() and stat.S_IMODE(key.stat().st_mode) & 0o077:
        raise refuse(f"{WEB_KEY} is readable by others (mode {stat.S_IMODE(key.stat().st_mode):o}): chmod 600 it")
    if key.exists():
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization

        try:
            certificate = x509.load_pem_x509_certificate(cert.read_bytes())
            private = serialization.load_pem_private_key(key.read_bytes(), password=None)
        except (ValueError, TypeError, OSError) as exc:
            raise refuse(f"{WEB_CERT} / {WEB_KEY}: not a PEM certificate and an unencrypted PEM key ({exc})") \
                from None
        der = serialization.PublicFormat.SubjectPublicKeyInfo
        if certificate.public_key().public_bytes(serialization.Encoding.DER, der) != \
                private.public_key().public_bytes(serialization.Encoding.DER, der):
            raise refuse(f"{WEB_CERT} and {WEB_KEY} do not belong together (the certificate is of another key)")


def check_web_options(options: WebOptions):
    """The endpoint (:func:`~moldosc.serve.endpoints.parse_web`) and that someone may log in; the parsed
    endpoint, or ConfigError, before anything is read or built."""
    endpoint = parse_web(options.endpoint, allow_remote=options.allow_remote, any_port=options.any_port)
    if not options.users and not options.allow_anonymous:
        raise ConfigError("no web view users: give a users file (`moldosc opcua adduser FILE NAME`; the web view "
                          f"and OPC UA share them) or set {USERS_ENV}; there is no built-in default")
    return endpoint


def _self_signed(cert_dir: Path, host: str) -> None:
    """A new RSA-3072 key and a self-signed certificate for ``host`` and localhost, the key born 0600."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=3072)
    names: list[x509.GeneralName] = [x509.DNSName("localhost")]
    try:
        names.append(x509.IPAddress(ipaddress.ip_address(host)))
    except ValueError:
        names.append(x509.DNSName(host))
    now = datetime.datetime.now(datetime.UTC)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "moldosc web view")])
    certificate = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
                   .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=SELF_SIGNED_DAYS))
                   .add_extension(x509.SubjectAlternativeName(names), critical=False)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .sign(key, hashes.SHA256()))
    cert_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    fd = os.open(cert_dir / WEB_KEY, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))
    (cert_dir / WEB_CERT).write_bytes(certificate.public_bytes(serialization.Encoding.PEM))


#: A connection must have sent a request's headers this long after it opened or after its last response [s];
#: a remote host may hold at most this many connections at once: without them a few idle sockets would take
#: every place (``limit_concurrency``) from everyone. (Loopback peers are all this machine: not capped.)
HEADER_TIMEOUT_S, CONNECTIONS_PER_HOST = 10.0, 16


def _guarded_h11():
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class Guarded(H11Protocol):
        """uvicorn's HTTP/1.1 protocol with a deadline for the first request's headers and a cap per host."""

        served = 0

        def connection_made(self, transport) -> None:
            super().connection_made(transport)
            host = self.client[0] if self.client else None
            same = sum(1 for c in self.connections if (getattr(c, "client", None) or (None,))[0] == host)
            if host is not None and not is_loopback(host) and same > CONNECTIONS_PER_HOST:
                transport.close()
                return
            self.loop.call_later(HEADER_TIMEOUT_S, self._headers_due, 0)

        def on_response_complete(self) -> None:
            super().on_response_complete()
            self.served += 1
            self.loop.call_later(HEADER_TIMEOUT_S, self._headers_due, self.served)

        def _headers_due(self, served: int) -> None:
            import h11

            # No request's headers since (an upgraded WebSocket is past IDLE; a request served moved the count).
            waiting = self.cycle is None or self.cycle.response_complete
            if self.served == served and waiting and self.conn.their_state is h11.IDLE \
                    and not self.transport.is_closing():
                self.transport.close()

    return Guarded


def fingerprint(cert: Path) -> str:
    """SHA-256 of the certificate's DER bytes, as browsers show it (hex pairs)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    der = x509.load_pem_x509_certificate(cert.read_bytes()).public_bytes(serialization.Encoding.DER)
    return ":".join(f"{b:02X}" for b in hashlib.sha256(der).digest())


class WebServer:
    """A web view of ``source`` (:class:`~moldosc.serve.web.sources.LiveSource` or ``Recording``); its endpoint
    is checked free by the caller (:func:`~moldosc.serve.endpoints.check_endpoints`), before the work of
    building what it serves."""

    def __init__(self, source, options: WebOptions):
        self.endpoint = check_web_options(options)
        # Beyond loopback only over HTTPS; allow_remote is what opens the door, whatever the address given.
        self.https = options.allow_remote
        self.options = options
        self.source = source
        cert_dir = Path(options.cert_dir)
        check_web_cert_dir(cert_dir, self.https)
        self.fingerprint: str | None = None
        self.sessions: WebSessions | None = None
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._hub: ViewHub | None = None
        self._audit: AuditLog | None = None

    @property
    def url(self) -> str:
        host = self.endpoint.host
        host = f"[{host}]" if ":" in host else host
        port = self._bound_port() or self.endpoint.port
        return f"{'https' if self.https else 'http'}://{host}:{port}/"

    def _bound_port(self) -> int | None:
        servers = getattr(self._server, "servers", None) or []
        for server in servers:
            for sock in server.sockets:
                return sock.getsockname()[1]
        return None

    @property
    def refused_logins(self) -> int:
        return 0 if self.sessions is None else self.sessions.refused_logins

    def start(self, timeout: float = 30.0) -> None:
        import uvicorn

        cert_dir = Path(self.options.cert_dir)
        cert_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        ssl: dict[str, Any] = {}
        if self.https:
            if not (cert_dir / WEB_KEY).exists():
                _self_signed(cert_dir, self.endpoint.host)
            check_web_cert_dir(cert_dir, True)
            self.fingerprint = fingerprint(cert_dir / WEB_CERT)
            ssl = {"ssl_keyfile": str(cert_dir / WEB_KEY), "ssl_certfile": str(cert_dir / WEB_CERT)}
        self._audit = AuditLog(cert_dir / AUDIT_LOG)
        self.sessions = WebSessions(self.options.users, self._audit, self.options.allow_anonymous)
        self._hub = ViewHub(self.source, self.sessions)
        hosts = None if self.options.allow_remote else LOOPBACK_HOSTS | {self.endpoint.host.lower()}
        config = uvicorn.Config(
            build_app(self._hub, self.sessions, self.https, hosts), host=self.endpoint.host, port=self.endpoint.port,
            http=_guarded_h11(),
            ws="websockets-sansio",
            ws_max_size=MAX_MESSAGE_BYTES, ws_ping_interval=5.0, ws_ping_timeout=10.0, ws_per_message_deflate=False,
            lifespan="off", log_level="warning", access_log=False, server_header=False, limit_concurrency=64,
            timeout_keep_alive=5, h11_max_incomplete_event_size=16 * 1024, **ssl)
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._run, name="moldosc-web", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started and self._thread.is_alive():
            if time.monotonic() > deadline:
                self.stop()
                raise ConfigError("the web view did not start in time")
            time.sleep(0.01)
        if self._server.started:
            return
        self._thread.join()
        if isinstance(self._error, MoldoscError):
            raise self._error
        if isinstance(self._error, OSError):
            raise bind_error(self.endpoint, self._error)
        # uvicorn logs why it could not listen and exits its loop (SystemExit).
        raise ConfigError(f"{self.endpoint.key} = {self.endpoint.text!r}: the web view could not start"
                          + (f" ({' '.join(str(self._error).split())})" if not isinstance(self._error, SystemExit)
                             else ""), key="web")

    def _run(self) -> None:
        assert self._server is not None and self._hub is not None
        server, hub = self._server, self._hub

        async def serve() -> None:
            beside = asyncio.create_task(hub.run())
            try:
                await server.serve()
            finally:
                hub.stopped.set()
                await beside

        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(serve())
        except BaseException as exc:  # reported to start()
            self._error = exc
        finally:
            loop.close()
            if self._audit is not None:
                self._audit.close()

    def stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10)
