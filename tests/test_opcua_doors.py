"""The OPC UA server's doors against a careless or hostile client (asyncua's client, not ours): logins checked
off the event loop and locked out per account, OperationLimits published and enforced and large requests
served in slices, the standard units and ranges, and the audit of every operator write and call."""

import asyncio
import json

import pytest

asyncua = pytest.importorskip("asyncua")

from asyncua import ua  # noqa: E402

from moldosc.serve.opcua import OpcUaOptions, OpcUaServer  # noqa: E402
from moldosc.serve.server import start_session  # noqa: E402
from moldosc.serve.users import Account  # noqa: E402
from test_serve_opcua import PASSWORD, TESTBED, USERS, _connect, _free_port, _nodes  # noqa: E402


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("opcua-doors")
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp / "server"))
    server.start()
    yield session, server, endpoint, tmp
    server.stop()
    session.stop()


def test_logins_are_checked_off_the_loop_and_one_accounts_lockout_leaves_another_in(tmp_path):
    """Before, the scrypt key derivation ran on the server's event loop: 18 logins raised a viewer's read
    latency from 4 ms to 234 ms median; and on loopback 5 wrong passwords for `vw` locked `op` out. Now the
    derivation runs on a bounded pool and the host locks only after HOST_ATTEMPTS refusals."""
    import subprocess
    import sys
    import threading
    import time
    from pathlib import Path

    from moldosc.serve.logins import ATTEMPTS

    users = {"op": Account("operator", PASSWORD, hashed=False), "vw": Account("viewer", PASSWORD, hashed=False)}
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=users, cert_dir=tmp_path / "server"))
    server.start()
    latencies: list[float] = []
    spraying = threading.Event()
    done = threading.Event()

    async def lock_vw_then_read_as_op():
        for _ in range(ATTEMPTS):
            with pytest.raises(ua.UaStatusCodeError):
                await (await _connect(endpoint, tmp_path, "vw", "wrong")).disconnect()
        op = await _connect(endpoint, tmp_path, "op", PASSWORD)  # before: BadUserAccessDenied
        try:
            _, node = await _nodes(op)
            x_p = await node("Measurements", "x_p")
            spraying.set()
            while not done.is_set():
                start = time.perf_counter()
                await x_p.read_value()
                latencies.append(time.perf_counter() - start)
                await asyncio.sleep(0.005)
        finally:
            await op.disconnect()

    # The logins come from another process, so that their clients' own crypto does not hold this process's
    # reader up.
    spray = f"""
import asyncio, pathlib, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_serve_opcua import _connect
from asyncua import ua

async def fresh(k):
    folder = pathlib.Path({str(tmp_path)!r}) / f"c{{k}}"
    folder.mkdir()
    (folder / "server").symlink_to(folder.parent / "server")  # its certificate trusted by the server
    for j in range(3):
        try:
            await (await _connect({endpoint!r}, folder, f"fresh{{k}}-{{j}}", "wrong")).disconnect()
        except ua.UaStatusCodeError:
            pass
        else:
            sys.exit("a fresh name logged in")

async def main():
    await asyncio.gather(*(fresh(k) for k in range(6)))

asyncio.run(main())
"""

    reader = threading.Thread(target=lambda: asyncio.run(lock_vw_then_read_as_op()))
    try:
        reader.start()
        assert spraying.wait(60), "op could not log in"
        quiet = len(latencies)
        time.sleep(0.3)
        quiet = latencies[quiet:]
        mark = len(latencies)
        sprayed = subprocess.run([sys.executable, "-c", spray], capture_output=True, text=True, timeout=120)
        assert sprayed.returncode == 0, sprayed.stderr[-2000:]
        during = sorted(latencies[mark:])
    finally:
        done.set()
        reader.join(30)
        server.stop()
        session.stop()
    median, p90 = during[len(during) // 2], during[9 * len(during) // 10]
    slow = [t for t in during if t > 0.05]
    print(f"\nOPC UA read latency: quiet median {1e3 * sorted(quiet)[len(quiet) // 2]:.1f} ms; during 18 fresh-name "
          f"logins median {1e3 * median:.1f} ms, p90 {1e3 * p90:.1f} ms, worst {1e3 * during[-1]:.1f} ms over "
          f"{len(during)} reads, {len(slow)} over 50 ms ({sum(slow):.2f} s)")
    # Orders of magnitude only (a shared 2-core machine): a login's 0.1 s derivation no longer holds reads up.
    # Before: 1.5 s of reads over 50 ms, the worst 0.61 s.
    assert median < 0.1 and sum(slow) < 0.5


def test_a_huge_request_is_refused_and_a_large_one_is_served_in_slices_that_let_other_sessions_through(served):
    """Before, a viewer's Read of 40 000 nodes took 7.9 s, during which an operator's reads waited up to 7.85 s
    and asyncua clients dropped their connection; 20 000 writes to a non-input took 1.64 s. Now the server
    publishes its OperationLimits and enforces them (BadTooManyOperations), and serves a request within
    them in slices that yield, so another session's reads stay fast (orders of magnitude asserted only)."""
    import threading
    import time

    from moldosc.serve.operation_limits import OPERATION_LIMITS

    session, server, endpoint, tmp = served
    latencies: list[float] = []
    reading, done = threading.Event(), threading.Event()

    async def operator_reads():
        client = await _connect(endpoint, tmp / "reader")
        try:
            _, node = await _nodes(client)
            x_p = await node("Measurements", "x_p")
            reading.set()
            while not done.is_set():
                start = time.perf_counter()
                await x_p.read_value()
                latencies.append(time.perf_counter() - start)
                await asyncio.sleep(0.005)
        finally:
            await client.disconnect()

    (tmp / "reader").mkdir(exist_ok=True)
    if not (tmp / "reader" / "server").exists():
        (tmp / "reader" / "server").symlink_to(tmp / "server")
    reader = threading.Thread(target=lambda: asyncio.run(operator_reads()))
    reader.start()

    async def scenario():
        client = await _connect(endpoint, tmp)
        try:
            limits = client.get_node(ua.NodeId(ua.ObjectIds.Server_ServerCapabilities_OperationLimits_MaxNodesPerRead))
            most = await limits.read_value()
            assert most == OPERATION_LIMITS["MaxNodesPerRead"] < 40_000
            x_p = (await (await _nodes(client))[1]("Measurements", "x_p")).nodeid
            assert reading.wait(30)
            timings = {}
            for count in (40_000, most):
                params = ua.ReadParameters()
                params.NodesToRead = [ua.ReadValueId(NodeId=x_p, AttributeId=ua.AttributeIds.Value)] * count
                mark, start = len(latencies), time.perf_counter()
                try:
                    results = await client.uaclient.read(params)
                except ua.UaStatusCodeError as exc:
                    results = exc
                timings[count] = (time.perf_counter() - start, max(latencies[mark:], default=0.0),
                                  len(latencies) - mark)
                if count == 40_000:
                    assert isinstance(results, ua.UaStatusCodeError) and "BadTooManyOperations" in str(results)
                else:
                    assert len(results) == most and all(r.StatusCode.is_good() for r in results)
                await asyncio.sleep(0.2)
            # A Browse and a Call within their limits, served in slices, answer every operation in order.
            browse = ua.BrowseParameters()
            objects = ua.NodeId(ua.ObjectIds.ObjectsFolder)
            browse.NodesToBrowse = [ua.BrowseDescription(NodeId=objects if k % 2 else x_p,
                                                         BrowseDirection=ua.BrowseDirection.Forward,
                                                         ResultMask=ua.BrowseResultMask.All) for k in range(300)]
            browsed = await client.uaclient.browse(browse)
            assert len(browsed) == 300 and all(r.StatusCode.is_good() for r in browsed)
            testbed_in = [any(ref.BrowseName.Name == "Testbed" for ref in r.References) for r in browsed]
            assert testbed_in == [k % 2 == 1 for k in range(300)]  # each answer is its own node's
            params = ua.WriteParameters()
            status = client.get_node(ua.NodeId(ua.ObjectIds.Server_ServerStatus_State)).nodeid
            params.NodesToWrite = [ua.WriteValue(NodeId=status, AttributeId=ua.AttributeIds.Value,
                                                 Value=ua.DataValue(ua.Variant(0, ua.VariantType.Int32)))] * 20_000
            with pytest.raises(ua.UaStatusCodeError, match="BadTooManyOperations"):
                await client.uaclient.write(params)
            return timings
        finally:
            await client.disconnect()

    try:
        timings = asyncio.run(scenario())
    finally:
        done.set()
        reader.join(30)
    for count, (took, worst, reads) in timings.items():
        print(f"\nRead of {count} nodes: answered in {1e3 * took:.0f} ms; the other session's worst read meanwhile "
              f"{1e3 * worst:.1f} ms over {reads} reads")
    assert timings[40_000][0] < 2.0  # refused at once: the client encoding 40 000 nodes is most of it (before: 7.9 s)
    assert max(worst for _, worst, _ in timings.values()) < 0.5  # before: 7.85 s


def test_units_and_ranges_are_the_standard_properties_that_standard_clients_show(served):
    """Before, the unit was a property of the project's namespace (`ns:EngineeringUnits`): UaExpert, Ignition
    and Kepware look for the standard `0:EngineeringUnits` (EUInformation, UNECE code) and `0:EURange`
    (Range), and showed none. Now every measurement has the standard unit (in place of the project's, whose
    content it was already), and every input its range too."""
    session, server, endpoint, tmp = served

    async def scenario():
        client = await _connect(endpoint, tmp)
        try:
            ns, node = await _nodes(client)
            for path, code, name in ((("Measurements", "x_p"), "MTR", "m"), (("Measurements", "P_A"), "PAL", "Pa"),
                                     (("Measurements", "v_m"), "MTS", "m/s"), (("Inputs", "u"), "MTR", "m")):
                prop = await (await node(*path)).get_child("0:EngineeringUnits")
                eu = await prop.read_value()
                assert isinstance(eu, ua.EUInformation) and eu.DisplayName.Text == name
                assert eu.NamespaceUri == "http://www.opcfoundation.org/UA/units/un/cefact"
                assert eu.UnitId == (ord(code[0]) << 16) | (ord(code[1]) << 8) | ord(code[2])
                assert await prop.read_data_type() == ua.NodeId(ua.ObjectIds.EUInformation)
                assert (await prop.read_type_definition()) == ua.NodeId(ua.ObjectIds.PropertyType)
            for spec in server.controls.inputs.values():
                r = await (await (await node("Inputs", spec.name)).get_child("0:EURange")).read_value()
                assert isinstance(r, ua.Range) and (r.Low, r.High) == (spec.low, spec.high), spec.name
        finally:
            await client.disconnect()

    asyncio.run(scenario())


def test_every_operator_write_and_call_and_every_refused_write_is_audited(tmp_path):
    """Before, the audit log had logins only: an operator's writes and method calls (accepted or refused, with
    value and reason) and refused writes to read-only nodes left no trace."""
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
    server = OpcUaServer(session, OpcUaOptions(endpoint=endpoint, users=USERS, cert_dir=tmp_path / "server"))
    server.start()

    async def scenario():
        client = await _connect(endpoint, tmp_path)
        try:
            ns, node = await _nodes(client)
            u = await node("Inputs", "u")
            await u.write_value(1.25e-5)
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                await u.write_value(0.5)
            with pytest.raises(ua.UaStatusCodeError):
                await (await node("Measurements", "x_p")).write_value(1.0)
            testbed = await node()
            await testbed.call_method(f"{ns}:SaveState")
            with pytest.raises(ua.UaStatusCodeError, match="BadTooManyArguments"):
                await testbed.call_method(f"{ns}:Start", ua.Variant(1.0, ua.VariantType.Double))
        finally:
            await client.disconnect()

    try:
        asyncio.run(scenario())
    finally:
        server.stop()
        session.stop()
    events = [json.loads(line) for line in (tmp_path / "server" / "audit.jsonl").read_text().splitlines()]

    def has(event, result, *words):
        return any(e["event"] == event and e["result"] == result and e["user"] == "operator"
                   and e["peer"].startswith("127.0.0.1:") and all(w in (e.get("detail") or "") for w in words)
                   for e in events)

    assert has("write", "accepted", "u = 1.25e-05"), events
    assert has("write", "refused", "u = 0.5", "allowed")
    assert has("write", "refused", "Measurements/x_p: Bad")
    assert has("call", "accepted", "SaveState")
    assert has("call", "refused", "Start", "BadTooManyArguments")
