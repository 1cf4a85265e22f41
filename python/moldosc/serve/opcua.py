"""OPC UA access to a real-time session (asyncua): measurements, writable
inputs, status and methods, with username/password over Basic256Sha256
SignAndEncrypt by default.

The server runs its own asyncio loop on a Python thread; the plant steps on
the native thread of ``_core.Realtime``, so no OPC UA client can hold it up.
Every variable carries its engineering unit (UNECE code, OPC UA Part 8).
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import logging
import os
import stat
import threading
import time
from pathlib import Path

from moldosc.errors import ConfigError, MoldoscError
from moldosc.serve.controls import ControlRefused, Controls
from moldosc.serve.endpoints import bind_error, parse_opcua
from moldosc.serve.logins import AuditLog, LoginBusy, LoginGuard, WriteAudit, key_derivations
from moldosc.serve.pki import CertificateRefused, PkiFolder
from moldosc.serve.subscriptions import SUBSCRIPTION_LIMITS, users_of_sessions
from moldosc.serve.users import USERS_ENV, Account, unknown_account

__all__ = ["OpcUaOptions", "OpcUaServer"]

log = logging.getLogger("moldosc.opcua")

NAMESPACE = "urn:moldosc:testbed"
#: Most writes to the inputs one WriteRequest may make (a filter width costs a design check each);
#: the rest are answered BadTooManyOperations.
MAX_INPUT_WRITES = 16
UNECE = "http://www.opcfoundation.org/UA/units/un/cefact"
#: unit → (UNECE common code, display name)
UNITS = {"m": ("MTR", "m"), "m/s": ("MTS", "m/s"), "Pa": ("PAL", "Pa"), "s": ("SEC", "s"), "Hz": ("HTZ", "Hz"),
         "1": ("C62", "1"), "N": ("NEW", "N")}

MEASUREMENTS = [("x_p", "piston", "m", "piston position"), ("x_m", "mold", "m", "mold position"),
                ("v_m", "mold_velocity", "m/s", "mold velocity"), ("P_A", "pressure_a", "Pa", "chamber A pressure"),
                ("P_B", "pressure_b", "Pa", "chamber B pressure"), ("x_s", "spool", "m", "spool position"),
                ("u_applied", "command", "m", "spool command applied"), ("sim_time", "time", "s", "simulated time")]
#: A plant with [friction] also publishes the force on the mold (docs/friction.md).
FRICTION_MEASUREMENT = ("F_mold", "mold_force", "N", "friction on the mold (up positive)")


@dataclasses.dataclass(frozen=True)
class OpcUaOptions:
    endpoint: str = "opc.tcp://127.0.0.1:4840/moldosc/"
    users: dict[str, Account] = dataclasses.field(default_factory=dict)
    cert_dir: Path = Path(".moldosc-opcua")
    allow_anonymous: bool = False
    allow_insecure: bool = False
    allow_remote: bool = False
    #: Seconds between updates of the measurement and status nodes.
    update_s: float = 0.005


#: What one server gives its clients at most (asyncua's knobs; its defaults are sized for a busy data hub, not
#: for a plant's controller and a few viewers). A connection that has activated no session within
#: ``max_pending_activation_seconds`` is closed; a subscription whose client stops publishing expires after
#: ``max_lifetime_count`` publishing intervals, and keeps at most ``max_unacked_messages_per_subscription``
#: notifications unacknowledged. A session whose client went away without closing it (its subscriptions kept
#: for a reconnect, Part 4 §6.7) ends, with them, after its revised timeout: at most
#: ``max_session_timeout_ms`` (asyncua's 10 minutes kept a vanished client's load for as long).
#: Sessions one account may hold at once: a plant's operators and viewers log in from a few stations each, and
#: one account cannot fill the server's :data:`RESOURCE_LIMITS` ``max_connections`` for the others.
MAX_SESSIONS_PER_ACCOUNT = 8


RESOURCE_LIMITS = {"max_connections": 64, "max_pending_activation_seconds": 10.0,
                   "max_pending_messages_per_connection": 32,
                   "max_subscriptions": SUBSCRIPTION_LIMITS["MaxSubscriptions"],
                   "max_monitored_item_queue_size": 100, "max_unacked_messages_per_subscription": 100,
                   "max_lifetime_count": 600, "max_keep_alive_count": 200,
                   "min_session_timeout_ms": 5_000.0, "max_session_timeout_ms": 60_000.0}
#: The largest request accepted [bytes]: a WriteRequest of MAX_INPUT_WRITES inputs is a few kB.
MAX_MESSAGE_BYTES = 1 << 20


def _bound_resources(server) -> None:
    for name, value in RESOURCE_LIMITS.items():
        if not hasattr(server.iserver, name):
            raise ConfigError(f"the installed asyncua has no {name}: the OPC UA server's resources cannot be bound")
        setattr(server.iserver, name, value)
    limits = server.limits
    limits.max_message_size = MAX_MESSAGE_BYTES
    limits.max_chunk_count = -(-MAX_MESSAGE_BYTES // limits.max_recv_buffer)


#: The server's key pair in ``--cert-dir``.
SERVER_KEY, SERVER_CERT = "server-key.pem", "server-cert.der"
#: The audit log in ``--cert-dir`` (JSON lines: time, peer, user, event, result).
AUDIT_LOG = "audit.jsonl"


def _reason(exc: Exception) -> str:
    """A library's error in a few words: its first sentence, on one line."""
    return " ".join(str(exc).split(". See ")[0].split())[:80]


def check_cert_dir(cert_dir: str | Path) -> None:
    """Refuse a certificate folder the server could not use or should not trust.

    The folder, if it exists, is a directory nobody else can write (else another
    user could swap the server's identity); its key pair is both files or
    neither (neither: a new pair is made on start), each readable as what it
    claims, the two belonging together, and the key readable by its owner only.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    folder = Path(cert_dir)

    def refuse(what: str) -> ConfigError:
        return ConfigError(f"cert_dir = {str(folder)!r}: {what}", key="cert_dir")

    if not folder.exists():
        return
    if not folder.is_dir():
        raise refuse("not a directory")
    mode = stat.S_IMODE(folder.stat().st_mode)
    if mode & 0o022:
        raise refuse(f"others can write it (mode {mode:o}): they could replace the server's certificate; "
                     "chmod 700 it")
    key, cert = folder / SERVER_KEY, folder / SERVER_CERT
    present = [p for p in (key, cert) if os.path.lexists(p)]
    if not present:
        return
    if len(present) == 1:
        missing = cert if present[0] == key else key
        raise refuse(f"holds {present[0].name} but not {missing.name}: a key pair is both files; remove the one "
                     "to have a new pair made, or restore the other")
    for path in (key, cert):
        if not path.is_file():
            raise refuse(f"{path.name} is not a regular file")
    exposed = stat.S_IMODE(key.stat().st_mode) & 0o077
    if exposed:
        raise refuse(f"the server's private key {key.name} can be read by others (mode "
                     f"{stat.S_IMODE(key.stat().st_mode):o}); make it private (chmod 600) or remove both files to "
                     "have a new pair made")
    try:
        private = serialization.load_pem_private_key(key.read_bytes(), password=None)
    except (ValueError, TypeError, OSError) as exc:
        raise refuse(f"{key.name} is not an unencrypted PEM private key ({_reason(exc)}); "
                     "remove both files to have a new pair made") from None
    try:
        certificate = x509.load_der_x509_certificate(cert.read_bytes())
    except (ValueError, OSError) as exc:
        raise refuse(f"{cert.name} is not a DER certificate ({_reason(exc)}); remove both "
                     "files to have a new pair made") from None
    ours = private.public_key().public_bytes(serialization.Encoding.DER,
                                             serialization.PublicFormat.SubjectPublicKeyInfo)
    theirs = certificate.public_key().public_bytes(serialization.Encoding.DER,
                                                   serialization.PublicFormat.SubjectPublicKeyInfo)
    if ours != theirs:
        raise refuse(f"{cert.name} is not the certificate of {key.name}; remove both files to have a new pair made")


async def _end_sessions(iserver) -> None:
    """Close every client's session and subscription before the server stops: asyncua's stop leaves those of
    clients gone without CloseSession (kept for a reconnect) with their tasks pending."""
    # asyncua keeps its clients' sessions in this dict (by authentication token) and lists them nowhere else.
    for session in list(getattr(iserver, "_external_sessions", {}).values()):
        await session.close_session(True)
    service = iserver.subscription_service
    await service.delete_subscriptions(list(service.subscriptions))


def _unit(ua, unit: str):
    code, name = UNITS[unit]
    unit_id = (ord(code[0]) << 16) | (ord(code[1]) << 8) | ord(code[2])
    return ua.EUInformation(NamespaceUri=UNECE, UnitId=unit_id, DisplayName=ua.LocalizedText(name),
                            Description=ua.LocalizedText(name))


class OpcUaServer:
    """An OPC UA server over a :class:`~moldosc.serve.server.RealtimeSession`."""

    def __init__(self, session, options: OpcUaOptions, controls: Controls | None = None):
        self.endpoint = parse_opcua(options.endpoint, allow_remote=options.allow_remote)
        if not options.users and not options.allow_anonymous:
            raise ConfigError("no OPC UA users: give a users file (`moldosc opcua adduser FILE NAME`) or set "
                              f"{USERS_ENV}; there is no built-in default")
        clear = sorted(name for name, account in options.users.items() if not account.hashed)
        if clear:
            log.warning("OPC UA: %d account(s) keep the password in clear (%s): `moldosc opcua adduser FILE NAME "
                        "--replace` keeps it as an scrypt key instead", len(clear), ", ".join(clear[:5]))
        self.session = session
        self.options = options
        #: The inputs' checks, shared with the session's other doors.
        self.controls = controls if controls is not None else Controls(session)
        self.refused_logins = 0
        self.logins = LoginGuard()
        #: Security events, in ``--cert-dir``/:data:`AUDIT_LOG` once the server runs.
        self.audit: AuditLog | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self, timeout: float = 30.0) -> None:
        self._thread = threading.Thread(target=self._run, name="moldosc-opcua", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise ConfigError("the OPC UA server did not start in time")
        if isinstance(self._error, MoldoscError):
            raise self._error
        if self._error is not None:
            # asyncua's messages may span lines; ours is one.
            raise ConfigError(f"the OPC UA server could not start: {' '.join(str(self._error).split())}")

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=10)

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported to start()
            self._error = exc
            self._ready.set()
        finally:
            # What the server left running (a task of asyncua's own) ends here, not as "Task was destroyed but
            # it is pending!" when the loop is gone.
            leftover = asyncio.all_tasks(self._loop)
            for task in leftover:
                task.cancel()
            if leftover:
                self._loop.run_until_complete(asyncio.gather(*leftover, return_exceptions=True))
            self._loop.close()

    def _record(self, event: str, result: str, *, user: str | None = None, peer: str | None = None,
                detail: str | None = None, throttle: str | None = None) -> None:
        """A security event: in the audit log (see AuditLog.record for ``throttle``), and, unless accepted, as a
        warning and a refused login."""
        if self.audit is not None:
            self.audit.record(event, result, user=user, peer=peer, detail=detail, throttle=throttle)
        if result != "accepted":
            log.warning("OPC UA: %s %s (user %r, peer %s)%s", event, result, user, peer,
                        f": {detail}" if detail else "")
            if event in ("login", "session", "certificate"):
                self.refused_logins += 1

    # -- the server -----------------------------------------------------------------------------
    async def _serve(self) -> None:
        from asyncua import Server, ua
        from asyncua.crypto.cert_gen import setup_self_signed_certificate
        from asyncua.crypto.permission_rules import User, UserRole
        from asyncua.server.user_managers import UserManager
        from cryptography.x509.oid import ExtendedKeyUsageOID

        from moldosc.serve.operation_limits import publish_limits
        from moldosc.serve.roles import role_ruleset
        from moldosc.serve.secure_channels import (
            audit_with,
            check_logins_with,
            current_peer,
            current_user,
            install,
            login_verdict,
            require_encrypted_sessions,
        )
        from moldosc.serve.subscriptions import bound_subscriptions, publish_subscription_limits

        outer = self

        class Users(UserManager):
            def get_user(self, iserver, username=None, password=None, certificate=None):
                peer, now = current_peer(), time.monotonic()
                if username is None:
                    if outer.options.allow_anonymous:
                        outer._record("login", "accepted", peer=peer, detail="anonymous, viewer")
                        return User(role=UserRole.Anonymous)
                    outer._record("login", "refused", peer=peer, detail="anonymous")
                    return None
                wait = outer.logins.locked_for(username, peer, now)
                if wait > 0:
                    outer._record("login", "locked out", user=username, peer=peer, detail=f"{wait:.0f} s more")
                    outer.logins.refused(username, peer, now, while_locked=True)
                    return None
                account = outer.options.users.get(username)
                verdict = login_verdict(username, password)
                if verdict == "busy":
                    outer._record("login", "refused", user=username, peer=peer, detail="busy: the password checks "
                                  "are full", throttle="busy")
                    return None
                if verdict is None:
                    # Not checked off the loop (no user name token asyncua decrypts): checking it here would stall
                    # every session, so it is refused.
                    outer._record("login", "refused", user=username, peer=peer, detail="credentials not checked")
                    return None
                if verdict is True and account is not None:
                    held = list(users_of_sessions(iserver).values()).count(username)
                    if held >= MAX_SESSIONS_PER_ACCOUNT:
                        # One account's sessions must leave the others their places (70 viewer sessions filled
                        # the server's 64 and kept the operator out).
                        outer._record("login", "refused", user=username, peer=peer,
                                      detail=f"the account holds {held} sessions (at most "
                                             f"{MAX_SESSIONS_PER_ACCOUNT})", throttle="sessions per account")
                        return None
                    outer.logins.succeeded(username, peer)
                    outer._record("login", "accepted", user=username, peer=peer, detail=account.role)
                    return User(role=UserRole.User, name=username)
                outer._record("login", "refused", user=username, peer=peer, detail="wrong user name or password")
                outer.logins.refused(username, peer, now)
                return None

        async def check_login(username: str, password: str) -> object:
            # Locked: no key derivation (asyncua's call then refuses it); else on the bounded pool.
            if outer.logins.locked_for(username, current_peer(), time.monotonic()) > 0:
                return "locked"
            account = outer.options.users.get(username)
            try:
                return await key_derivations().run(
                    lambda: (account or unknown_account()).verifies(password) and account is not None)
            except LoginBusy:
                return "busy"

        server = Server(user_manager=Users())
        await server.init()
        _bound_resources(server)
        server.set_endpoint(self.options.endpoint)
        server.set_server_name("moldosc real-time testbed")
        uri = "urn:moldosc:server"
        await server.set_application_uri(uri)
        policies = [ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt]
        if self.options.allow_insecure:
            policies.append(ua.SecurityPolicyType.NoSecurity)
        server.set_security_policy(policies, permission_ruleset=role_ruleset(
            lambda name: self.options.users[name].role if name in self.options.users else None,
            lambda user, why: outer._record("request", "refused", user=user, peer=current_peer(), detail=why)))
        install()
        check_logins_with(server.iserver, check_login)
        audit_with(server.iserver, outer._record)
        if not self.options.allow_insecure:
            require_encrypted_sessions(server.iserver, lambda peer, why: outer._record(
                "session", "refused", peer=peer, detail=why))
        tokens: list[type] = [ua.UserNameIdentityToken]
        if self.options.allow_anonymous:
            tokens.append(ua.AnonymousIdentityToken)
        server.set_identity_tokens(tokens)
        cert_dir = Path(self.options.cert_dir)
        cert_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.audit = AuditLog(cert_dir / AUDIT_LOG)
        key, cert = cert_dir / SERVER_KEY, cert_dir / SERVER_CERT
        # The private key is born private: no moment in which others could read it.
        mask = os.umask(0o077)
        try:
            await setup_self_signed_certificate(key, cert, uri, "localhost", [ExtendedKeyUsageOID.SERVER_AUTH],
                                                {"commonName": "moldosc testbed"})
        finally:
            os.umask(mask)
        check_cert_dir(cert_dir)
        await server.load_certificate(str(cert))
        await server.load_private_key(str(key))
        pki = PkiFolder(cert_dir)
        pki.create()

        async def validate(certificate, description) -> None:
            from asyncua.common.utils import ServiceError
            from cryptography.hazmat.primitives.serialization import Encoding

            try:
                pki.check(certificate.public_bytes(Encoding.DER), description.ApplicationUri)
            except CertificateRefused as refusal:
                outer._record("certificate", "refused", peer=current_peer(), detail=str(refusal))
                raise ServiceError(getattr(ua.StatusCodes, refusal.status)) from None

        server.set_certificate_validator(validate)

        await publish_limits(server)
        update_ms = 1e3 * self.options.update_s
        bound_subscriptions(server.iserver, update_ms, outer._record, lambda: (current_user(), current_peer()))
        await publish_subscription_limits(server, update_ms)
        ns = await server.register_namespace(NAMESPACE)
        testbed = await server.nodes.objects.add_object(ns, "Testbed")
        measurements = await testbed.add_folder(ns, "Measurements")
        inputs = await testbed.add_folder(ns, "Inputs")
        status_folder = await testbed.add_folder(ns, "Status")

        async def variable(parent, name, value, unit, description, vtype=ua.VariantType.Double, limits=None):
            node = await parent.add_variable(ns, name, ua.Variant(value, vtype))
            text = ua.Variant(ua.LocalizedText(description))
            await node.write_attribute(ua.AttributeIds.Description, ua.DataValue(text))
            if unit is not None:
                # The standard properties (Part 8 §5.6: browse names in namespace 0, EUInformation with the
                # UNECE code, Range) are what UaExpert, Ignition and Kepware show. (asyncua takes a browse name
                # for a duplicate whatever its namespace: the project's own EngineeringUnits, in its namespace
                # with the same content, is this one now.)
                props = [(0, "EngineeringUnits", _unit(ua, unit), ua.ObjectIds.EUInformation)]
                if limits is not None:
                    props.append((0, "EURange", ua.Range(Low=limits[0], High=limits[1]), ua.ObjectIds.Range))
                for browse_ns, browse_name, content, datatype in props:
                    # The node in this server's namespace (a new id), its browse name in the standard's.
                    prop = await node.add_property(ua.NodeId(ua.Int32(0), ua.Int16(ns)),
                                                   ua.QualifiedName(browse_name, browse_ns),
                                                   ua.Variant(content, ua.VariantType.ExtensionObject),
                                                   datatype=ua.NodeId(ua.Int32(datatype)))
                    await prop.set_read_only()
            return node

        published = MEASUREMENTS + ([FRICTION_MEASUREMENT] if self.session.plant.friction is not None else [])
        self._measurements = {key: await variable(measurements, name, 0.0, unit, desc)
                              for name, key, unit, desc in published}
        self._node_names = {self._measurements[key].nodeid: f"Measurements/{name}" for name, key, _, _ in published}
        self._inputs = {}
        #: Each input's node and the value it shows (another door may change the input).
        self._shown: dict[str, tuple] = {}
        for spec in self.controls.inputs.values():
            start = self.controls.values()[spec.key]
            node = await variable(inputs, spec.name, 0.0 if start is None else start, spec.unit, spec.description,
                                  limits=(spec.low, spec.high))
            self._inputs[node.nodeid] = spec.key
            self._shown[spec.key] = (node, start)
        for nodeid in self._inputs:
            await server.get_node(nodeid).set_writable()
        st = ua.VariantType
        # (status key, node name, unit, description, its variant type): each value is written as its node's type.
        status_variables = (
            ("running", "running", None, "stepping", st.Boolean),
            ("steps", "steps", "1", "steps taken", st.UInt64),
            ("late_steps", "late_steps", "1", "steps started > 0.1 period after their slot", st.UInt64),
            ("lateness_worst_s", "worst_lateness", "s", "worst start lateness", st.Double),
            ("lateness_p999_s", "p999_lateness", "s", "99.9 % start lateness", st.Double),
            ("watchdog_tripped", "watchdog_tripped", None, "valve at its safe position for lack of commands",
             st.Boolean),
            ("watchdog_trips", "watchdog_trips", "1", "times tripped", st.UInt64),
            ("on_end_stop", "on_end_stop", "1", "the end stop the piston rests on: +1 extended, -1 retracted, "
             "0 neither", st.Int16),
            ("end_stop_steps", "end_stop_steps", "1", "steps that ended with the piston on an end stop", st.UInt64),
        )
        initial = {st.Boolean: False, st.UInt64: 0, st.Int16: 0, st.Double: 0.0}
        self._status = {key: (await variable(status_folder, name, initial[vtype], unit, description, vtype), vtype)
                        for key, name, unit, description, vtype in status_variables}
        self._install_write_checks(server, ua)
        await self._add_methods(testbed, ns, ua)

        # The standard address space is ~450 000 objects that live as long as the server: a full collection of
        # the garbage collector walked them in ~180 ms on the event loop, and any client's requests (a Translate of
        # 250 paths allocates thousands) set one off every few seconds, holding every session up 100–300 ms.
        # Frozen, a collection walks only what was made since.
        gc.freeze()
        try:
            await server.start()
        except OSError as exc:  # binding: the port taken since it was checked, or the address gone
            raise bind_error(self.endpoint, exc) from None
        try:
            self._stop = asyncio.Event()
            self._ready.set()
            self._server = server
            while not self._stop.is_set():
                await self._update(server, ua)
                try:
                    await asyncio.wait_for(self._stop.wait(), self.options.update_s)
                except TimeoutError:
                    pass
        finally:
            await _end_sessions(server.iserver)
            await server.stop()
            if self.audit is not None:
                self.audit.close()

    def _install_write_checks(self, server, ua) -> None:
        """Writes to the inputs are checked before they are stored or applied:
        a value that is not a Double gets BadTypeMismatch, one with a status
        other than Good BadWriteNotSupported, NaN or a value outside its
        physical range BadOutOfRange; the inputs of one request beyond
        :data:`MAX_INPUT_WRITES` get BadTooManyOperations."""
        from moldosc.serve.secure_channels import current_peer, current_user

        service = server.iserver.attribute_service
        original = service.write
        controls = self.controls
        audit = WriteAudit(self._record)

        async def write(params, user=None):
            # A client's request (the server's own writes to its nodes have no peer, and are not audited).
            peer = current_peer()
            verdicts: list[object] = []  # None: passed on to the server; else the refusal's status
            inputs = 0
            for wv in params.NodesToWrite:
                key = self._inputs.get(wv.NodeId)
                if key is None or wv.AttributeId != ua.AttributeIds.Value:
                    verdicts.append(None)
                    continue
                name = controls.inputs[key].name
                variant = wv.Value.Value if wv.Value else None
                inputs += 1
                if inputs > MAX_INPUT_WRITES:
                    verdicts.append(ua.StatusCode(ua.StatusCodes.BadTooManyOperations))
                    audit.refused(peer, current_user(), name, variant, f"more than {MAX_INPUT_WRITES} in one request")
                    continue
                if variant is None or variant.VariantType != ua.VariantType.Double or variant.is_array:
                    why = f"{'no value' if variant is None else variant.VariantType.name}, not a Double"
                    audit.refused(peer, current_user(), name, variant, why)
                    verdicts.append(ua.StatusCode(ua.StatusCodes.BadTypeMismatch))
                    continue
                status = wv.Value.StatusCode
                if status is not None and not status.is_good():
                    audit.refused(peer, current_user(), name, variant, f"its status is {status.name}")
                    verdicts.append(ua.StatusCode(ua.StatusCodes.BadWriteNotSupported))
                    continue
                try:
                    # A filter width runs the design's checks: off the event loop.
                    if key == "zeta":
                        await asyncio.to_thread(controls.set, key, variant.Value)
                    else:
                        controls.set(key, variant.Value)
                except ControlRefused as exc:
                    audit.refused(peer, current_user(), name, variant, str(exc))
                    verdicts.append(ua.StatusCode(ua.StatusCodes.BadOutOfRange))
                    continue
                audit.accepted(peer, current_user(), name, variant.Value)
                verdicts.append(None)
            passed = [wv for wv, v in zip(params.NodesToWrite, verdicts) if v is None]
            results = list(await original(ua.WriteParameters(NodesToWrite=passed), user=user) if passed else [])
            # Writes to other nodes (read-only measurements, the server's own): the refused ones, one line a request.
            others = [(wv.NodeId, r) for wv, r in zip(passed, results)
                      if wv.NodeId not in self._inputs and not r.is_good()]
            if others and peer is not None:
                first, status = others[0]
                self._record("write", "refused", user=current_user(), peer=peer,
                             detail=f"{self._node_name(first)}: {status.name}"
                                    + (f" (and {len(others) - 1} more in the request)" if len(others) > 1 else ""),
                             throttle="not an input")
            it = iter(results)
            return [v if v is not None else next(it) for v in verdicts]

        service.write = write

    async def _add_methods(self, testbed, ns, ua) -> None:
        from moldosc.serve.secure_channels import current_peer, current_user

        def method(action):
            # A refusal is the call's status code: asyncua logs anything raised with a traceback and answers
            # BadUnexpectedError, which tells the client nothing.
            async def call(parent, *arguments):
                def audited(result: str, why: str | None = None):
                    self._record("call", result, user=current_user(), peer=current_peer(),
                                 detail=names[action] + (f": {why}" if why else ""))

                if arguments:
                    audited("refused", f"BadTooManyArguments ({len(arguments)} given, none taken)")
                    return ua.StatusCode(ua.StatusCodes.BadTooManyArguments)
                try:
                    self.controls.act(action)
                except ControlRefused as exc:
                    audited("refused", f"BadInvalidState ({exc})")
                    return ua.StatusCode(ua.StatusCodes.BadInvalidState)  # a restore with nothing saved
                audited("accepted")
                return [ua.Variant(True, ua.VariantType.Boolean)]
            return call

        names = {"start": "Start", "stop": "Stop", "reset": "Reset", "save": "SaveState", "restore": "RestoreState"}
        for name, action in (("Start", "start"), ("Stop", "stop"), ("Reset", "reset"), ("SaveState", "save"),
                             ("RestoreState", "restore")):
            await testbed.add_method(ns, name, method(action), [], [ua.VariantType.Boolean])

    def _node_name(self, nodeid) -> str:
        """A node's name for the audit log: the measurement or status it shows, else its id."""
        return self._node_names.get(nodeid) or nodeid.to_string()

    async def _update(self, server, ua) -> None:
        out = self.session.realtime.outputs()
        if out is not None:
            for key, node in self._measurements.items():
                value = ua.DataValue(ua.Variant(out[key], ua.VariantType.Double))
                await server.write_attribute_value(node.nodeid, value)
        for key, value in self.controls.values().items():
            node, shown = self._shown[key]
            if value is not None and value != shown:
                await server.write_attribute_value(node.nodeid, ua.DataValue(ua.Variant(value, ua.VariantType.Double)))
                self._shown[key] = (node, value)
        status = self.session.realtime.status()
        for key, (node, vtype) in self._status.items():
            await server.write_attribute_value(node.nodeid, ua.DataValue(ua.Variant(status[key], vtype)))
