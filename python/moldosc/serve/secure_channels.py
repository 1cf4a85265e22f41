"""No OPC UA session on an unencrypted channel (OPC UA Part 2 §4.2, Part 4 §5.6.2).

An asyncua server accepts a channel with the None security policy whatever
endpoints it offers: a client needs one for discovery (GetEndpoints). But it
also lets a session be created and activated on that channel, so a client
that skips its own endpoint check reads and writes the plant with the
password in clear. A server marked by :func:`require_encrypted_sessions`
answers CreateSession and ActivateSession on such a channel with
``BadSecurityPolicyRejected`` and counts the refusal; discovery still works.

While a request is handled, :func:`current_peer` names the
client's address, so that the login check can count refusals per peer and
the audit log can say who it was.

asyncua checks a user name and password in a synchronous call on its event
loop, where an scrypt key derivation (~0.1 s) stalls every other session (18
logins raised a viewer's read latency from 4 ms to 234 ms). On a server
given a check by :func:`check_logins_with`, an ActivateSession's password
is checked first, awaited off the loop, and asyncua's call finds the
verdict in :func:`login_verdict`.

asyncua has no hook for this: the binary server builds one
``UaProcessor`` per connection, and this module makes it build the subclass
below instead (for every server of the process; the refusal applies only to
the servers marked).
"""

from __future__ import annotations

import contextvars
import logging
from collections.abc import Callable

from asyncua import ua
from asyncua.common.utils import ServiceError
from asyncua.server import binary_server_asyncio
from asyncua.server.uaprocessor import UaProcessor
from asyncua.ua.ua_binary import struct_from_binary

from moldosc.serve.logins import is_loopback
from moldosc.serve.operation_limits import OPERATION_LIMITS, check_operations, slice_session
from moldosc.serve.subscriptions import own_subscriptions_only

__all__ = ["audit_with", "check_logins_with", "current_peer", "current_user", "install", "login_verdict",
           "require_encrypted_sessions"]

log = logging.getLogger("moldosc.serve")

_NONE_POLICY = "http://opcfoundation.org/UA/SecurityPolicy#None"
_CREATE_SESSION = ua.NodeId(ua.Int32(ua.ObjectIds.CreateSessionRequest_Encoding_DefaultBinary))
_SESSION_REQUESTS = {ua.NodeId(ua.Int32(ua.ObjectIds.CreateSessionRequest_Encoding_DefaultBinary)),
                     ua.NodeId(ua.Int32(ua.ObjectIds.ActivateSessionRequest_Encoding_DefaultBinary))}
#: Attribute of an asyncua InternalServer holding the refusal callback of a marked server.
_MARK = "_moldosc_refuse_plain_session"
#: Attribute of an InternalServer holding the asynchronous login check, and the ActivateSession request.
_LOGIN_CHECK = "_moldosc_login_check"
#: Attribute of an InternalServer holding its audit callback ``(event, result, *, user, peer, detail)``.
_AUDIT = "_moldosc_audit"
_ACTIVATE_SESSION = ua.NodeId(ua.Int32(ua.ObjectIds.ActivateSessionRequest_Encoding_DefaultBinary))

#: (user name, password, verdict) of the ActivateSession being handled.
_verdict: contextvars.ContextVar[tuple[str, str, object] | None] = contextvars.ContextVar(
    "moldosc_opcua_login_verdict", default=None)

_peer: contextvars.ContextVar[str | None] = contextvars.ContextVar("moldosc_opcua_peer", default=None)
_user: contextvars.ContextVar[str | None] = contextvars.ContextVar("moldosc_opcua_user", default=None)


def current_peer() -> str | None:
    """``host:port`` of the client whose request is being handled (None elsewhere)."""
    return _peer.get()


def current_user() -> str | None:
    """The user name of the session whose request is being handled (None: anonymous, or no session)."""
    return _user.get()


def login_verdict(username: str | None, password: str | None) -> object:
    """What the asynchronous check said of these credentials in the ActivateSession being handled (None: they
    were not checked)."""
    verdict = _verdict.get()
    if verdict is None or username is None or (verdict[0], verdict[1]) != (username, password or ""):
        return None
    return verdict[2]


class _SessionsOnEncryptedChannels(UaProcessor):
    async def _process_message(self, typeid, requesthdr, seqhdr, body):
        refuse: Callable[[str, str], None] | None = getattr(self.iserver, _MARK, None)
        peer = ":".join(map(str, self.name[:2])) if isinstance(self.name, tuple) else str(self.name)
        if (typeid in _SESSION_REQUESTS and refuse is not None
                and self._connection.security_policy.URI == _NONE_POLICY):
            refuse(peer, "unencrypted channel")
            raise ServiceError(ua.StatusCodes.BadSecurityPolicyRejected)
        if typeid == _CREATE_SESSION and self._connection.security_policy.URI != _NONE_POLICY:
            # The certificate checked must be the one the channel is encrypted with: asyncua checks the one
            # the request names, and none when the request leaves it out.
            params = struct_from_binary(ua.CreateSessionParameters, body.copy())
            if params.ClientCertificate != self._connection.security_policy.peer_certificate:
                if refuse is not None:
                    refuse(peer, "the session's certificate is not the channel's")
                else:
                    log.warning("OPC UA: session refused (peer %s): its certificate is not the channel's", peer)
                raise ServiceError(ua.StatusCodes.BadCertificateInvalid)
        over = check_operations(typeid, body)
        if over is not None:
            name, count = over
            audit = getattr(self.iserver, _AUDIT, None)
            detail = f"{count} operations, more than {name} = {OPERATION_LIMITS[name]}"
            if audit is not None:
                audit("request", "refused", user=getattr(getattr(self.session, "user", None), "name", None),
                      peer=peer, detail=detail, throttle=name)
            else:
                log.warning("OPC UA: request refused (peer %s): %s", peer, detail)
            raise ServiceError(ua.StatusCodes.BadTooManyOperations)
        slice_session(self.session)
        own_subscriptions_only(self.session)
        # Every request knows its peer: a login, and a request its role does not allow, are recorded with it.
        token = _peer.set(peer)
        named = _user.set(getattr(getattr(self.session, "user", None), "name", None))
        try:
            check = getattr(self.iserver, _LOGIN_CHECK, None)
            verdict = None
            if typeid == _ACTIVATE_SESSION:
                activation = struct_from_binary(ua.ActivateSessionParameters, body.copy())
                self._audit_token_refused(activation.UserIdentityToken, peer)
                if check is not None:
                    verdict = await self._checked_login(check, requesthdr, activation)
            checked = _verdict.set(verdict)
            try:
                return await super()._process_message(typeid, requesthdr, seqhdr, body)
            finally:
                _verdict.reset(checked)
        finally:
            _user.reset(named)
            _peer.reset(token)

    def _audit_token_refused(self, token, peer: str) -> None:
        """asyncua refuses an identity token the server does not offer (BadIdentityTokenRejected: anonymous,
        without --allow-anonymous) before any user manager sees it: audited here."""
        if isinstance(token, ua.ExtensionObject) and token.TypeId == ua.NodeId(ua.Int32(ua.ObjectIds.Null)):
            token = ua.AnonymousIdentityToken()  # as asyncua reads it (Part 4 §5.6.3)
        if isinstance(token, self.iserver.supported_tokens):
            return
        audit = getattr(self.iserver, _AUDIT, None)
        kind = "anonymous" if isinstance(token, ua.AnonymousIdentityToken) else type(token).__name__
        detail = f"{kind}: that identity token is not offered (BadIdentityTokenRejected)"
        if audit is not None:
            # Anyone who reaches the port can try at will: one line a second per host, with a count.
            audit("login", "refused", user=None, peer=peer, detail=detail, throttle="identity token")
        else:
            log.warning("OPC UA: login refused (peer %s): %s", peer, detail)

    async def _checked_login(self, check, requesthdr, params) -> tuple[str, str, object] | None:
        """The user name token's credentials and the check's verdict on them (None: no such token, or one
        asyncua will refuse by itself)."""
        token = params.UserIdentityToken
        session = self.session or self.iserver.lookup_external_session(requesthdr.AuthenticationToken)
        if not isinstance(token, ua.UserNameIdentityToken) or session is None:
            return None
        try:
            username, password = self.iserver.decrypt_user_token(session, token)
        except Exception:  # noqa: BLE001 - asyncua's own decryption answers it (BadIdentityTokenInvalid)
            return None
        if not isinstance(username, str) or not isinstance(password, str):
            return None
        return username, password, await check(username, password)


#: Connections one remote client host may hold at once: a controller needs one or two; a flood of idle ones from
#: one host must not take the server's every place (a tester's 1000 locked out a real login). Not loopback:
#: every local process is that host, and 10 threads reconnecting idle sockets kept every local client out.
MAX_CONNECTIONS_PER_HOST = 8
#: Connections without a session activated by an account (an anonymous one included) the server keeps at once;
#: a newcomer beyond evicts one of them rather than being refused, so that nobody's churn of connections keeps
#: a real client out, and what they hold stays bounded (a 64 kB receive buffer and 32 messages each).
MAX_UNACTIVATED = 16


def _logged_in(connection) -> bool:
    session = getattr(connection.processor, "session", None)
    user = getattr(session, "user", None)
    return session is not None and session.is_activated() and getattr(user, "name", None) is not None


def _progress(connection) -> int:
    """How far a connection without a login got: 0 silent, 1 it sent something (a Hello), 2 a secure channel
    without security (discovery), 3 an encrypted one, 4 a session (its certificate trusted), 5 an anonymous
    session. An attacker without a trusted certificate gets no further than 3, where a real client stays a
    round trip or two; idle sockets, however fast they are renewed, only evict each other."""
    processor = connection.processor
    if processor is None or not processor._connection.is_open():
        return 1 if getattr(connection, "_spoke", False) else 0
    if processor.session is None:
        return 2 if processor._connection.security_policy.URI == _NONE_POLICY else 3
    return 5 if processor.session.is_activated() else 4


class _BoundedConnections(binary_server_asyncio.OPCUAProtocol):
    """A connection that counts against its remote host's places and, until it logs in, against the pool of
    :data:`MAX_UNACTIVATED`; whose chunks are no larger than the transport's receive buffer: a chunk declared
    larger is refused at its header, not buffered whole."""

    def connection_made(self, transport) -> None:
        peer = transport.get_extra_info("peername")
        host = peer[0] if isinstance(peer, tuple) else str(peer)
        name = f"{host}:{peer[1]}" if isinstance(peer, tuple) else host
        audit = getattr(self.iserver, _AUDIT, None)

        def record(result: str, detail: str, kind: str) -> None:
            # Anyone who can reach the port causes these at will: one line a second per host, with a count.
            if audit is not None:
                audit("connection", result, user=None, peer=name, detail=detail, throttle=kind)
            else:
                log.warning("OPC UA: connection %s %s: %s", name, result, detail)

        if not is_loopback(host):
            same = sum(1 for c in self.clients if isinstance(c.peer_name, tuple) and c.peer_name[0] == host)
            if same >= MAX_CONNECTIONS_PER_HOST:
                record("refused", f"its host holds {same} (at most {MAX_CONNECTIONS_PER_HOST})", "per host")
                transport.close()
                return
        pool = [c for c in self.clients if not _logged_in(c)]
        if len(pool) >= MAX_UNACTIVATED or len(self.clients) >= self.iserver.max_connections:
            if not pool:
                record("refused", f"{len(self.clients)} logged-in connections hold every place", "full")
                transport.close()
                return
            # The one that got least far, the oldest of those (the list is in the order they came).
            victim = min(pool, key=_progress)
            record("evicted", f"{len(pool)} connections without a login: the oldest of those that got least "
                   f"far ({victim.peer_name}, stage {_progress(victim)}) closed for this one", "pool")
            self.clients.remove(victim)  # its place is this one's now (connection_lost will find it gone)
            if victim.transport is not None:
                victim.transport.close()
        super().connection_made(transport)

    def data_received(self, data: bytes) -> None:
        if self.transport is None:
            return  # refused in connection_made
        self._spoke = True
        head = self._buffer + data[:8] if len(self._buffer) < 8 else self._buffer[:8]
        if len(head) >= 8:
            size = int.from_bytes(head[4:8], "little")  # MessageSize: the whole chunk, header included
            if size > self.limits.max_recv_buffer:
                log.warning("OPC UA: connection from %s closed: a chunk of %d bytes declared, more than the %d "
                            "its receive buffer allows", self.peer_name, size, self.limits.max_recv_buffer)
                self.transport.close()
                self._buffer = b""
                return
        super().data_received(data)


def install() -> None:
    """Make asyncua's binary servers use the processor and connections above (idempotent)."""
    binary_server_asyncio.UaProcessor = _SessionsOnEncryptedChannels  # type: ignore[misc]
    binary_server_asyncio.OPCUAProtocol = _BoundedConnections  # type: ignore[misc]


def audit_with(iserver, record) -> None:
    """Record what this module refuses on the server whose InternalServer is ``iserver`` with
    ``record(event, result, *, user, peer, detail)`` (else it is logged as a warning)."""
    setattr(iserver, _AUDIT, record)
    install()


def check_logins_with(iserver, check) -> None:
    """Check the passwords of ActivateSession on the server whose InternalServer is ``iserver`` with
    ``await check(username, password)`` before asyncua's synchronous user manager runs (it reads the verdict
    with :func:`login_verdict`)."""
    setattr(iserver, _LOGIN_CHECK, check)
    install()


def require_encrypted_sessions(iserver, on_refusal: Callable[[str, str], None]) -> None:
    """Refuse sessions on unencrypted channels of the server whose InternalServer is ``iserver``;
    ``on_refusal(peer, why)`` is called for each refusal (before the answer is sent)."""
    setattr(iserver, _MARK, on_refusal)
    install()
