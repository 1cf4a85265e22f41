"""OPC UA access to the real-time testbed with asyncua's client (not ours):
login over Basic256Sha256 SignAndEncrypt, measurements with units, checked
writes, methods, refused credentials, a P loop closed over OPC UA."""

import asyncio
import json
import os
import socket
import stat
import time

import numpy as np
import pytest

asyncua = pytest.importorskip("asyncua")

from asyncua import Client, ua  # noqa: E402
from asyncua.crypto.cert_gen import setup_self_signed_certificate  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID  # noqa: E402

from moldosc.config import load_preset  # noqa: E402
from moldosc.errors import ConfigError  # noqa: E402
from moldosc.serve.opcua import NAMESPACE, OpcUaOptions, OpcUaServer  # noqa: E402
from moldosc.serve.pki import PkiFolder  # noqa: E402
from moldosc.serve.server import start_session  # noqa: E402
from moldosc.serve.users import Account, load_users  # noqa: E402

TESTBED = load_preset("nucor-testbed")
PASSWORD = "correct horse battery"
USERS = {"operator": Account("operator", PASSWORD, hashed=False)}


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("opcua")
    # OPC UA controllers run at tens of Hz: a watchdog longer than their period.
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp / "server"))
    server.start()
    yield session, server, endpoint, tmp
    server.stop()
    session.stop()


async def _connect(endpoint, tmp, user="operator", password=PASSWORD, secure=True, timeout=4.0, trust=True):
    """A client of the server whose --cert-dir is ``tmp``/server, its certificate trusted there (as an operator
    does with `moldosc opcua trust`) unless ``trust`` is False."""
    client = Client(endpoint, timeout=timeout)
    client.application_uri = "urn:moldosc:test-client"
    if user is not None:
        client.set_user(user)
        client.set_password(password)
    if secure:
        key, cert = tmp / "client-key.pem", tmp / "client-cert.der"
        await setup_self_signed_certificate(key, cert, client.application_uri, "localhost",
                                            [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": "moldosc test"})
        if trust:
            PkiFolder(tmp / "server").trust(str(cert))
        await client.set_security_string(f"Basic256Sha256,SignAndEncrypt,{cert},{key}")
    await client.connect()
    return client


async def _nodes(client):
    ns = await client.get_namespace_index(NAMESPACE)
    root = client.nodes.objects

    async def node(*path):
        return await root.get_child([f"{ns}:{p}" for p in ("Testbed", *path)])

    return ns, node


def test_measurements_inputs_status_and_methods(served):
    session, server, endpoint, tmp = served

    async def scenario():
        client = await _connect(endpoint, tmp)
        try:
            ns, node = await _nodes(client)
            x_p = await node("Measurements", "x_p")
            eu = await (await x_p.get_child("0:EngineeringUnits")).read_value()
            assert eu.DisplayName.Text == "m" and eu.NamespaceUri.endswith("cefact")
            pa = await (await (await node("Measurements", "P_A")).get_child("0:EngineeringUnits")).read_value()
            assert pa.DisplayName.Text == "Pa"
            steps0 = await (await node("Status", "steps")).read_value()
            await asyncio.sleep(0.2)
            assert await (await node("Status", "steps")).read_value() > steps0 + 100
            u = await node("Inputs", "u")
            await u.write_value(1.5e-5)
            await asyncio.sleep(0.05)
            assert await (await node("Measurements", "u_applied")).read_value() == pytest.approx(1.5e-5)
            for bad in (float("nan"), float("inf"), 0.5):
                with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                    await u.write_value(bad)
            assert await (await node("Measurements", "u_applied")).read_value() == pytest.approx(1.5e-5)
            testbed = await node()
            # Refusals are status codes the client can act on (not BadUnexpectedError and a server traceback).
            with pytest.raises(ua.UaStatusCodeError, match="BadInvalidState"):
                await testbed.call_method(f"{ns}:RestoreState")  # nothing saved yet
            with pytest.raises(ua.UaStatusCodeError, match="BadTooManyArguments"):
                await testbed.call_method(f"{ns}:Start", ua.Variant(1.0, ua.VariantType.Double))
            await testbed.call_method(f"{ns}:SaveState")
            t_saved = await (await node("Measurements", "sim_time")).read_value()
            await asyncio.sleep(0.1)
            await testbed.call_method(f"{ns}:RestoreState")
            await asyncio.sleep(0.02)
            t_back = await (await node("Measurements", "sim_time")).read_value()
            assert t_back < t_saved + 0.05
            await testbed.call_method(f"{ns}:Stop")
            await asyncio.sleep(0.05)
            assert await (await node("Status", "running")).read_value() is False
            await testbed.call_method(f"{ns}:Start")
            await asyncio.sleep(0.05)
            assert await (await node("Status", "running")).read_value() is True
        finally:
            await client.disconnect()

    asyncio.run(scenario())


def test_wrong_password_anonymous_and_insecure_are_refused(served):
    session, server, endpoint, tmp = served
    before = server.refused_logins

    async def attempt(**kwargs):
        client = await _connect(endpoint, tmp, **kwargs)
        await client.disconnect()

    with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied|BadIdentityTokenRejected"):
        asyncio.run(attempt(password="wrong"))
    with pytest.raises(ua.UaStatusCodeError):  # anonymous: the identity token is rejected
        asyncio.run(attempt(user=None))
    # The server offers no insecure endpoint and refuses the session the client tries on its None channel.
    with pytest.raises(ua.UaError, match="BadSecurityPolicyRejected"):
        asyncio.run(attempt(secure=False))
    assert server.refused_logins >= before + 1


def test_disconnect_mid_run_and_reconnect(served):
    session, server, endpoint, tmp = served

    async def read_steps():
        client = await _connect(endpoint, tmp)
        _, node = await _nodes(client)
        value = await (await node("Status", "steps")).read_value()
        client.uaclient.protocol.transport.close()  # drop the connection without closing the session
        return value

    first = asyncio.run(read_steps())
    second = asyncio.run(read_steps())
    assert second > first and session.status()["error"] is None


def test_p_loop_over_opcua_tracks_the_reference(served):
    """A P controller over OPC UA (read x_p, write u, as fast as the round trips
    allow, ~100 Hz), K = 0.1 so that rate is fast enough: the piston follows a
    0.5 Hz, 2 mm reference. The same loop offline at that rate with one period
    of delay tracks with the same amplitude within 10 %."""
    session, server, endpoint, tmp = served
    session.realtime.reset()
    session.realtime.start()
    gain, amplitude, f = 0.1, 2e-3, 0.5

    async def loop():
        client = await _connect(endpoint, tmp)
        try:
            _, node = await _nodes(client)
            x_p, u, t_node = (await node("Measurements", "x_p"), await node("Inputs", "u"),
                              await node("Measurements", "sim_time"))
            trace, t = [], 0.0
            while t < 6.0:
                t, x = await t_node.read_value(), await x_p.read_value()
                r = amplitude * np.sin(2 * np.pi * f * t)
                await u.write_value(float(np.clip(gain * (r - x), -1e-3, 1e-3)))
                trace.append((t, x))
                await asyncio.sleep(0.005)
            await (await node()).call_method(f"{(await client.get_namespace_index(NAMESPACE))}:Stop")
            return np.array(trace)
        finally:
            await client.disconnect()

    trace = asyncio.run(loop())
    online, offline, period = _against_offline(session, trace, gain, amplitude, f)
    print(f"\nP over OPC UA (asyncua): loop period {1e3 * period:.1f} ms; fundamental {1e3 * online:.3f} mm "
          f"online vs {1e3 * offline:.3f} mm offline")
    assert online == pytest.approx(offline, rel=0.1)
    assert session.status()["error"] is None


def _against_offline(session, trace, gain, amplitude, f):
    """The fundamental of x_p over the last 2 periods of an OPC UA loop, and of
    the same P law offline with the loop's own timing: command i computed from
    the offline x_p at the sim time the client read (trace[i, 0]) and applied
    from the sim time it was known to be in (trace[i, 2], if recorded; else
    one loop period later)."""
    from moldosc.analysis.harmonics import harmonic_analysis
    from moldosc.engine import simulation_of

    period = float(np.median(np.diff(trace[:, 0])))
    online = harmonic_analysis(trace[:, 0], trace[:, 1], f, periods=2).amplitude(1)
    reads = trace[:, 0]
    applies = trace[:, 2] if trace.shape[1] > 2 else reads + period
    sim = simulation_of(session.plant.with_section("operation", controller="p"), controller="none")
    dt = sim.period
    times, xs, pending = [], [], []
    i_read = i_apply = 0
    for _ in range(int(trace[-1, 0] / dt)):
        t = sim.time
        while i_apply < len(pending) and applies[i_apply] <= t + 1e-9:
            sim.set_command(pending[i_apply])
            i_apply += 1
        out = sim.step()
        times.append(out["time"])
        xs.append(out["piston"])
        while i_read < len(reads) and reads[i_read] <= out["time"] + 1e-9:
            r = amplitude * np.sin(2 * np.pi * f * reads[i_read])
            pending.append(float(np.clip(gain * (r - out["piston"]), -1e-3, 1e-3)))
            i_read += 1
    offline = harmonic_analysis(np.array(times), np.array(xs), f, periods=2).amplitude(1)
    return online, offline, period


NODE_DIR = __import__("pathlib").Path(__file__).parent / "node"


def _node_client_ready() -> bool:
    import shutil
    import subprocess

    if shutil.which("node") is None or shutil.which("npm") is None:
        return False
    if not (NODE_DIR / "node_modules" / "node-opcua").is_dir():
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=NODE_DIR, check=True, timeout=600,
                       capture_output=True)
    return True


@pytest.mark.slow
@pytest.mark.parametrize("gain, amplitude, f", [(0.1, 2e-3, 0.5), (0.6, 3e-3, 4.6)],
                         ids=["slow reference", "testbed case"])
def test_node_opcua_client_closes_the_loop(served, gain, amplitude, f):
    """node-opcua (npm, pinned in tests/node/package-lock.json): refused wrong
    password, NaN write answered BadOutOfRange, a P loop matching the same loop
    offline (as in the asyncua test) within 10 % in amplitude."""
    import json
    import subprocess

    if not _node_client_ready():
        pytest.skip("node and npm are needed for the node-opcua client")
    session, server, endpoint, tmp = served
    session.realtime.reset()
    session.realtime.start()
    out = tmp / "node-result.json"
    pki = PkiFolder(tmp / "server")

    def run():
        return subprocess.run(["node", "p_loop_client.js", endpoint, "operator", PASSWORD, "9", str(gain),
                               str(amplitude), str(f), str(out)], cwd=NODE_DIR, capture_output=True, text=True,
                              timeout=120)

    proc = run()
    rejected = [s for s in pki.summaries() if s.folder == "rejected"]
    if proc.returncode != 0 and rejected:
        # node-opcua's own certificate, unknown to the server on its first visit: an operator trusts it.
        for summary in rejected:
            pki.trust(summary.thumbprint)
        proc = run()
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["refusedPassword"] is True and result["nanWrite"] == "BadOutOfRange"
    assert result["stopStatus"] == "Good"
    trace = np.array(result["trace"])
    online, offline, period = _against_offline(session, trace, gain, amplitude, f)
    print(f"\nP over OPC UA (node-opcua): {len(trace)} cycles, period {1e3 * period:.1f} ms, fundamental "
          f"{1e3 * online:.3f} mm online vs {1e3 * offline:.3f} mm offline")
    assert online == pytest.approx(offline, rel=0.1)
    assert session.status()["error"] is None


def _served_run(tmp_path, plant, controller, scenario):
    """Serve ``plant`` under ``controller`` over OPC UA, run ``scenario(node)`` as the operator, stop; the
    session and its loop's status just before the stop."""
    session = start_session(plant, controller, 1000.0)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server"))
    server.start()

    async def run():
        client = await _connect(endpoint, tmp_path)
        try:
            _, node = await _nodes(client)
            await scenario(node)
        finally:
            await client.disconnect()

    try:
        asyncio.run(run())
        return session, session.status()
    finally:
        server.stop()
        session.stop()


def test_filter_width_is_writable_and_checked(tmp_path):
    # The caster's two filters: ζ = 0.5 passes the range but fails the exact stability check.
    async def scenario(node):
        zeta = await node("Inputs", "imc_zeta")
        await zeta.write_value(0.05)
        assert await zeta.read_value() == pytest.approx(0.05)
        for bad in (2.0, 0.5):
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                await zeta.write_value(bad)
        assert await zeta.read_value() == pytest.approx(0.05)
        amplitude = await node("Inputs", "reference_amplitude")
        await amplitude.write_value(2e-3)
        with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
            await amplitude.write_value(float("nan"))

    session, status = _served_run(tmp_path, load_preset("nucor-caster"), "imc", scenario)
    assert session.plant.operation.imc_zeta == pytest.approx(0.05)
    assert status["error"] is None


def test_users_come_from_a_file_or_the_environment_and_none_means_refusal(tmp_path, monkeypatch):
    f = tmp_path / "users"
    f.write_text("# operators\nalice:one two\nbob:x\n")
    assert load_users(f) == {"alice": Account("operator", "one two", False), "bob": Account("operator", "x", False)}
    monkeypatch.setenv("MOLDOSC_OPCUA_USERS", "carol:pw")
    assert load_users(None) == {"carol": Account("operator", "pw", False)}
    monkeypatch.delenv("MOLDOSC_OPCUA_USERS")
    session = start_session(TESTBED, "external", 1000.0)
    try:
        with pytest.raises(ConfigError, match="no built-in default"):
            OpcUaServer(session, OpcUaOptions(users={}))
        with pytest.raises(ConfigError, match="allow_remote"):
            OpcUaServer(session, OpcUaOptions(endpoint="opc.tcp://0.0.0.0:4840/", users=USERS))
        with pytest.raises(ConfigError, match="expected opc.tcp://HOST:PORT/PATH"):
            OpcUaServer(session, OpcUaOptions(endpoint="http://127.0.0.1/", users=USERS))
        with pytest.raises(ConfigError, match="name:password"):
            f.write_text("nopassword\n")
            load_users(f)
    finally:
        session.stop()


def test_the_server_key_is_private_and_an_exposed_one_is_refused(served, tmp_path):
    session, _, _, tmp = served
    key = tmp / "server" / "server-key.pem"
    # Made under any umask: only the owner can read it, and its folder is the owner's.
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp / "server").stat().st_mode) & 0o077 == 0
    exposed = tmp_path / "exposed"
    exposed.mkdir()
    (exposed / "server-key.pem").write_bytes(key.read_bytes())
    (exposed / "server-cert.der").write_bytes((tmp / "server" / "server-cert.der").read_bytes())
    os.chmod(exposed / "server-key.pem", 0o644)
    server = OpcUaServer(session, OpcUaOptions(endpoint=f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/",
                                               users=USERS, cert_dir=exposed))
    with pytest.raises(ConfigError, match="can be read by others"):
        server.start()
    server.stop()


def test_a_port_taken_after_the_check_is_one_error_naming_the_endpoint(tmp_path):
    """The OPC UA server binds after the up-front check; if the port was taken
    meanwhile, its failure is the check's one line, not asyncua's traceback."""
    session = start_session(TESTBED, "external", 1000.0, running=False)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"opc.tcp://127.0.0.1:{taken.getsockname()[1]}/moldosc/"
        server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server"))
        try:
            with pytest.raises(ConfigError, match="is already in use on 127.0.0.1") as refused:
                server.start()
        finally:
            server.stop()
            session.stop()
    assert refused.value.key == "endpoint" and "\n" not in str(refused.value)


def test_a_certificate_folder_the_server_should_not_use_is_refused_before_start(tmp_path):
    from moldosc.serve.opcua import check_cert_dir

    folder = tmp_path / "pki"
    check_cert_dir(folder)  # absent: a new pair is made on start
    folder.mkdir(mode=0o700)
    (folder / "server-key.pem").write_text("garbage")
    os.chmod(folder / "server-key.pem", 0o600)
    with pytest.raises(ConfigError, match="holds server-key.pem but not server-cert.der"):
        check_cert_dir(folder)
    (folder / "server-cert.der").write_bytes(b"\x30\x03\x02\x01\x00")
    with pytest.raises(ConfigError, match="server-key.pem is not an unencrypted PEM private key"):
        check_cert_dir(folder)
    os.chmod(folder, 0o777)
    with pytest.raises(ConfigError, match=r"others can write it \(mode 777\)"):
        check_cert_dir(folder)
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="not a directory"):
        check_cert_dir(tmp_path / "file")


def test_a_write_of_the_wrong_type_or_a_bad_status_is_refused_before_it_is_applied(served):
    """A Boolean or an Int32 to a Double input was applied, then answered BadTypeMismatch by asyncua's own
    check; a value whose status is Bad (a failed sensor upstream) was applied as if good."""
    session, server, endpoint, tmp = served
    session.realtime.reset()  # the loop tests before this one end with Stop
    session.realtime.start()

    async def scenario():
        client = await _connect(endpoint, tmp)
        try:
            _, node = await _nodes(client)
            u, applied = await node("Inputs", "u"), await node("Measurements", "u_applied")
            await u.write_value(2e-5)
            await asyncio.sleep(0.05)
            for wrong in (ua.Variant(True, ua.VariantType.Boolean), ua.Variant(0, ua.VariantType.Int32),
                          ua.Variant([1e-5], ua.VariantType.Double)):
                (status,) = await client.uaclient.write_attributes([u.nodeid], [ua.DataValue(wrong)])
                assert status.name == "BadTypeMismatch", (wrong, status)
            bad = ua.DataValue(ua.Variant(1e-5, ua.VariantType.Double),
                               StatusCode=ua.StatusCode(ua.StatusCodes.BadSensorFailure))
            (status,) = await client.uaclient.write_attributes([u.nodeid], [bad])
            assert status.name == "BadWriteNotSupported"
            await asyncio.sleep(0.05)
            assert await applied.read_value() == pytest.approx(2e-5), "none of them reached the valve"
        finally:
            await client.disconnect()

    asyncio.run(scenario())


def test_a_request_of_20000_writes_is_capped_and_the_loop_keeps_its_pace(served):
    """One WriteRequest with 20 000 writes of an input froze the loop 5.8 s: now the first MAX_INPUT_WRITES are
    taken (the last of them wins), the rest answered BadTooManyOperations, and the loop steps on. A request of
    more than MaxNodesPerWrite writes is refused whole (BadTooManyOperations), its writes never decoded."""
    from moldosc.serve.opcua import MAX_INPUT_WRITES
    from moldosc.serve.operation_limits import OPERATION_LIMITS

    session, server, endpoint, tmp = served
    session.realtime.reset()  # the loop tests before this one end with Stop
    session.realtime.start()

    async def scenario():
        # asyncua takes seconds to encode and decode 20 000 writes on a busy machine: more than its 4 s default.
        client = await _connect(endpoint, tmp, timeout=60.0)
        try:
            _, node = await _nodes(client)
            u, applied = await node("Inputs", "u"), await node("Measurements", "u_applied")
            with pytest.raises(ua.UaStatusCodeError, match="BadTooManyOperations"):
                await client.uaclient.write_attributes([u.nodeid] * 2_000,
                                                       [ua.DataValue(ua.Variant(0.0, ua.VariantType.Double))] * 2_000)
            values = [1e-6 * (k % 20) for k in range(OPERATION_LIMITS["MaxNodesPerWrite"])]
            steps0 = session.status()["steps"]
            results = await client.uaclient.write_attributes(
                [u.nodeid] * len(values), [ua.DataValue(ua.Variant(v, ua.VariantType.Double)) for v in values])
            assert [r.name for r in results[:MAX_INPUT_WRITES]] == ["Good"] * MAX_INPUT_WRITES
            assert {r.name for r in results[MAX_INPUT_WRITES:]} == {"BadTooManyOperations"}
            await asyncio.sleep(0.1)
            assert await applied.read_value() == pytest.approx(values[MAX_INPUT_WRITES - 1])
            assert session.status()["steps"] > steps0 + 50
        finally:
            await client.disconnect()

    asyncio.run(scenario())
    assert session.status()["error"] is None


def test_no_session_on_an_unencrypted_channel(served):
    """asyncua opens a None channel for discovery, and a client that skips the endpoint check could create and
    activate a session on it (reading and writing, the password in clear). Only GetEndpoints is answered there;
    CreateSession gets BadSecurityPolicyRejected unless the server runs with --allow-insecure."""
    session, server, endpoint, tmp = served

    async def attempt():
        client = Client(endpoint)
        client.set_user("operator")
        client.set_password(PASSWORD)
        await client.connect_socket()
        try:
            await client.send_hello()
            await client.open_secure_channel()
            endpoints = await client.get_endpoints()  # discovery is what the None channel is for
            assert endpoints and all(e.SecurityMode == ua.MessageSecurityMode.SignAndEncrypt for e in endpoints)
            # What asyncua's Client would refuse to do, straight through its protocol layer.
            params = ua.CreateSessionParameters()
            params.ClientDescription = ua.ApplicationDescription(ApplicationUri="urn:attacker",
                                                                 ApplicationType=ua.ApplicationType.Client)
            params.EndpointUrl, params.SessionName = endpoint, "attacker"
            params.ClientNonce, params.RequestedSessionTimeout = os.urandom(32), 60000.0
            await client.uaclient.create_session(params)
            activate = ua.ActivateSessionParameters()
            activate.UserIdentityToken = ua.UserNameIdentityToken(UserName="operator",
                                                                  Password=PASSWORD.encode())
            activate.UserIdentityToken.PolicyId = "username"
            await client.uaclient.activate_session(activate)
            return await client.uaclient.read(ua.ReadParameters(NodesToRead=[ua.ReadValueId(
                NodeId=ua.NodeId(ua.ObjectIds.Server_ServerStatus_State), AttributeId=ua.AttributeIds.Value)]))
        finally:
            client.disconnect_socket()

    with pytest.raises(ua.UaStatusCodeError, match="BadSecurityPolicyRejected"):
        asyncio.run(attempt())


def test_allow_insecure_lets_a_plain_session_in(tmp_path):
    """The opposite door, for a trusted lab network: with allow_insecure the None endpoint is offered and a
    plain client logs in (the rule above marks servers one by one; this one is not marked)."""
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server",
                                               allow_insecure=True))
    server.start()

    async def plain():
        client = await _connect(endpoint, tmp_path, secure=False)
        try:
            _, node = await _nodes(client)
            return await (await node("Status", "steps")).read_value()
        finally:
            await client.disconnect()

    try:
        assert asyncio.run(plain()) > 0
    finally:
        server.stop()
        session.stop()


def test_wrong_passwords_lock_the_user_out_and_every_attempt_is_audited(tmp_path):
    """200 wrong passwords at ~15/s were followed by the right one, accepted at once. After ATTEMPTS refusals
    the user is locked out: the right password too is refused until the lockout ends; the audit log has each
    attempt with time, peer, user, event and result."""
    import json

    from moldosc.serve.logins import ATTEMPTS

    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server"))
    server.start()

    async def attempt(password):
        client = await _connect(endpoint, tmp_path, password=password)
        await client.disconnect()

    try:
        for _ in range(ATTEMPTS):
            with pytest.raises(ua.UaStatusCodeError):
                asyncio.run(attempt("wrong"))
        with pytest.raises(ua.UaStatusCodeError):
            asyncio.run(attempt(PASSWORD))
        assert server.logins.locked_for("operator", None, __import__("time").monotonic()) > 20
    finally:
        server.stop()
        session.stop()
    log = tmp_path / "server" / "audit.jsonl"
    assert stat.S_IMODE(log.stat().st_mode) == 0o600
    events = [json.loads(line) for line in log.read_text().splitlines()]
    logins = [e for e in events if e["event"] == "login"]
    assert [e["result"] for e in logins] == ["refused"] * ATTEMPTS + ["locked out"]
    assert all(e["user"] == "operator" and e["peer"].startswith("127.0.0.1:") and e["time"].endswith("+00:00")
               for e in logins)
    assert "correct horse" not in log.read_text() and "wrong" not in {e.get("detail") for e in logins}


def test_a_viewer_reads_and_subscribes_but_cannot_write_or_call(tmp_path):
    """Roles (users file `name:role:$scrypt$…`, written by `moldosc opcua adduser`): before, every user and
    anonymous could Stop, Reset and write every input. A viewer's write or call is BadUserAccessDenied,
    recorded in the audit log; an operator's goes through; an anonymous session is a viewer."""
    from moldosc.serve.users import add_user

    users_file = tmp_path / "users"
    add_user(users_file, "watcher", "viewer", "a viewer's passphrase")
    add_user(users_file, "driver", "operator", "an operator's passphrase")
    assert os.stat(users_file).st_mode & 0o777 == 0o600 and b"passphrase" not in users_file.read_bytes()
    users = load_users(users_file)
    assert {name: (a.role, a.hashed) for name, a in users.items()} == {"watcher": ("viewer", True),
                                                                       "driver": ("operator", True)}
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=users, cert_dir=tmp_path / "server",
                                               allow_anonymous=True))
    server.start()

    async def scenario():
        viewer = await _connect(endpoint, tmp_path, "watcher", "a viewer's passphrase")
        try:
            ns, node = await _nodes(viewer)
            assert await (await node("Status", "steps")).read_value() >= 0
            handler = type("H", (), {"datachange_notification": lambda self, *a: None})()
            subscription = await viewer.create_subscription(50, handler)
            await subscription.subscribe_data_change(await node("Measurements", "x_p"))
            with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                await (await node("Inputs", "u")).write_value(1e-5)
            with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                await (await node()).call_method(f"{ns}:Stop")
        finally:
            await viewer.disconnect()
        anonymous = await _connect(endpoint, tmp_path, None)
        try:
            ns, node = await _nodes(anonymous)
            with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                await (await node("Inputs", "u")).write_value(1e-5)
        finally:
            await anonymous.disconnect()
        operator = await _connect(endpoint, tmp_path, "driver", "an operator's passphrase")
        try:
            ns, node = await _nodes(operator)
            await (await node("Inputs", "u")).write_value(2e-5)
            await asyncio.sleep(0.05)
            assert await (await node("Measurements", "u_applied")).read_value() == pytest.approx(2e-5)
        finally:
            await operator.disconnect()

    try:
        asyncio.run(scenario())
        assert session.status()["error"] is None
    finally:
        server.stop()
        session.stop()
    audit = [json.loads(line) for line in (tmp_path / "server" / "audit.jsonl").read_text().splitlines()]
    refusals = [(e["user"], e["detail"]) for e in audit if e["event"] == "request" and e["result"] == "refused"]
    assert all(e["peer"].startswith("127.0.0.1:") for e in audit if e["event"] == "request")
    assert refusals == [("watcher", "Write needs the operator role"),
                        ("watcher", "Call needs the operator role"),
                        (None, "Write needs the operator role")]


def test_an_unknown_client_certificate_gets_no_session_until_trusted(served):
    """The client's certificate is checked at CreateSession against --cert-dir/pki: unknown, it is refused
    (BadCertificateUntrusted), kept in pki/rejected/certs and audited; trusted, the same client gets in."""
    session, server, endpoint, tmp = served
    stranger = tmp / "stranger"
    stranger.mkdir(exist_ok=True)
    pki = PkiFolder(tmp / "server")

    async def attempt():
        client = await _connect(endpoint, stranger, trust=False)
        await client.disconnect()

    with pytest.raises(ua.UaStatusCodeError, match="BadCertificateUntrusted"):
        asyncio.run(attempt())
    (rejected,) = [s for s in pki.summaries() if s.folder == "rejected"]
    assert rejected.uri == "urn:moldosc:test-client"
    audit = [json.loads(line) for line in (tmp / "server" / "audit.jsonl").read_text().splitlines()]
    assert any(e["event"] == "certificate" and e["result"] == "refused" and "BadCertificateUntrusted" in e["detail"]
               for e in audit)
    pki.trust(rejected.thumbprint[:10])
    asyncio.run(attempt())


def test_connections_before_login_are_bounded_per_host_and_in_time(tmp_path, monkeypatch):
    """Before, 1000 idle TCP connections locked a real login out for 30 s and a declared 200 MB message was
    buffered as it came. Now the connections without a login are a pool of MAX_UNACTIVATED (a newcomer evicts
    the oldest silent one; a remote host holds at most 8 connections), one without a session is closed after
    max_pending_activation_seconds, and a chunk declared larger than the receive buffer closes its connection
    at once."""
    from moldosc.serve import opcua
    from moldosc.serve.secure_channels import MAX_UNACTIVATED

    monkeypatch.setitem(opcua.RESOURCE_LIMITS, "max_pending_activation_seconds", 3.0)
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    port = _free_port()
    endpoint = f"opc.tcp://127.0.0.1:{port}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server"))
    server.start()

    def closed_by_server(sock, timeout=3.0) -> bool:
        sock.settimeout(timeout)
        try:
            return sock.recv(1) == b""
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    idle = []
    try:
        idle = [socket.create_connection(("127.0.0.1", port)) for _ in range(MAX_UNACTIVATED)]
        time.sleep(0.2)
        idle.append(socket.create_connection(("127.0.0.1", port)))
        assert closed_by_server(idle[0], 1.0), "a connection beyond the pool evicts the oldest"
        assert not closed_by_server(idle[-1], 0.2)
        idle[0].close()
        idle = idle[1:]
        # The idle ones hold no session: closed after the activation grace (3 s here, 10 s by default).
        assert all(closed_by_server(s, 6.0) for s in idle)
        huge = socket.create_connection(("127.0.0.1", port))
        huge.sendall(b"HELF" + (200 << 20).to_bytes(4, "little") + b"\0" * 1024)
        assert closed_by_server(huge, 1.0), "a chunk declared at 200 MB is refused at its header"
        huge.close()

        async def login():
            client = await _connect(endpoint, tmp_path)
            ns, node = await _nodes(client)
            assert await (await node("Status", "steps")).read_value() >= 0
            await client.disconnect()

        asyncio.run(login())
    finally:
        for s in idle:
            s.close()
        server.stop()
        session.stop()


def test_a_sinusoidal_plant_has_no_alpha_input(served):
    _, _, endpoint, tmp = served

    async def scenario():
        client = await _connect(endpoint, tmp)
        try:
            _, node = await _nodes(client)
            with pytest.raises(ua.UaStatusCodeError, match="BadNoMatch"):
                await node("Inputs", "waveform_alpha")
        finally:
            await client.disconnect()

    asyncio.run(scenario())


def test_the_skewed_waveforms_alpha_and_the_frequency_are_inputs_within_what_the_design_holds(tmp_path):
    """α is an input of a skewed plant within ±0.1 of the configured one, the frequency within ±5 % of the
    design's: the corners the session ran offline before it started; anything else is refused at the write."""

    async def scenario(node):
        alpha, frequency = await node("Inputs", "waveform_alpha"), await node("Inputs", "reference_frequency")
        assert await alpha.read_value() == pytest.approx(0.24)
        await alpha.write_value(0.3)
        assert await alpha.read_value() == pytest.approx(0.3)
        for bad in (0.99, float("nan")):
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                await alpha.write_value(bad)
        with pytest.raises(ua.UaStatusCodeError, match="BadTypeMismatch"):
            await alpha.write_value(ua.Variant(1, ua.VariantType.Int32))
        await frequency.write_value(4.8)
        for bad in (20.0, 5.0, 4.3):
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                await frequency.write_value(bad)
        for bad in (0.5, 0.95, 0.1):
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                await alpha.write_value(bad)
        await alpha.write_value(0.15)
        assert await alpha.read_value() == pytest.approx(0.15)

    _, status = _served_run(tmp_path, load_preset("nucor-testbed-nonsinusoidal"), "mold-tracking", scenario)
    assert status["error"] is None


def test_a_plant_with_friction_publishes_the_force_on_its_mold(tmp_path):
    # The served loop runs the plant's friction; F_mold is the force on the mold, in newtons, opposing the mold's
    # motion against the strand: f(v_rel) with v_rel = v_m + v_c (docs/friction.md).
    plant = load_preset("nucor-testbed-friction")
    friction, vc = plant.friction, plant.operation.casting_speed
    seen = []

    async def scenario(node):
        force, velocity = await node("Measurements", "F_mold"), await node("Measurements", "v_m")
        unit = await (await force.get_child("0:EngineeringUnits")).read_value()
        assert unit.DisplayName.Text == "N"
        for _ in range(40):
            await asyncio.sleep(0.05)
            seen.append((await force.read_value(), await velocity.read_value()))

    _, status = _served_run(tmp_path, plant, "p", scenario)
    assert status["error"] is None
    forces = np.array([f for f, _ in seen])
    assert forces.min() < -0.9 * friction.solid_force and forces.max() > 0.9 * friction.solid_force
    # Reversing with the motion against the strand. The two values are read one after the other, maybe across an
    # update of the published values: most readings, not every one, must agree in sign.
    agree = [np.sign(f) == -np.sign(v + vc) for f, v in seen if abs(v + vc) > 0.02]
    assert len(agree) > 10 and np.mean(agree) > 0.8, seen
