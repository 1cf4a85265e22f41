"""What one OPC UA client may hold of the server, and for how long (asyncua's client, not ours): subscriptions and
monitored items capped per session and in all, published in ServerCapabilities; orphaned sessions gone after a
capped timeout; connections before login in a pool where a newcomer evicts the one that got least far; single
requests within the OperationLimits served in slices short enough that other sessions go on; logins sprayed
over many names on loopback lock no account out."""

import asyncio
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

asyncua = pytest.importorskip("asyncua")

from asyncua import ua  # noqa: E402

from moldosc.serve.opcua import OpcUaOptions, OpcUaServer  # noqa: E402
from moldosc.serve.server import start_session  # noqa: E402
from moldosc.serve.users import Account  # noqa: E402
from test_serve_opcua import PASSWORD, TESTBED, _connect, _free_port, _nodes  # noqa: E402

USERS = {"operator": Account("operator", PASSWORD, hashed=False), "viewer": Account("viewer", PASSWORD, hashed=False)}


class _Served:
    def __init__(self, tmp, **options):
        self.tmp = tmp
        self.session = start_session(TESTBED, "external", 1000.0, watchdog_s=0.5)
        self.endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/moldosc/"
        self.server = OpcUaServer(self.session, OpcUaOptions(endpoint=self.endpoint, users=USERS,
                                                             cert_dir=tmp / "server", **options))
        self.server.start()

    def stop(self):
        self.server.stop()
        self.session.stop()

    def audit(self) -> list[dict]:
        return [json.loads(line) for line in (self.tmp / "server" / "audit.jsonl").read_text().splitlines()]


@pytest.fixture
def served(tmp_path):
    s = _Served(tmp_path)
    yield s
    s.stop()


class _Reader:
    """Another session's reads of x_p, every 5 ms, on a thread of its own; ``worst(since)`` of those after."""

    def __init__(self, served: _Served):
        self.latencies: list[float] = []
        self.reading, self.done = threading.Event(), threading.Event()
        folder = served.tmp / "reader"
        folder.mkdir(exist_ok=True)
        if not (folder / "server").exists():
            (folder / "server").symlink_to(served.tmp / "server")

        async def reads():
            client = await _connect(served.endpoint, folder)
            try:
                x_p = await (await _nodes(client))[1]("Measurements", "x_p")
                self.reading.set()
                while not self.done.is_set():
                    start = time.perf_counter()
                    await x_p.read_value()
                    self.latencies.append(time.perf_counter() - start)
                    await asyncio.sleep(0.005)
            finally:
                await client.disconnect()

        self.thread = threading.Thread(target=lambda: asyncio.run(reads()))
        self.thread.start()
        assert self.reading.wait(30)

    def mark(self) -> int:
        return len(self.latencies)

    def worst(self, since: int) -> float:
        return max(self.latencies[since:], default=0.0)

    def stop(self):
        self.done.set()
        self.thread.join(30)


class _Quiet:
    def datachange_notification(self, *args):
        pass

    def status_change_notification(self, *args):
        pass


def test_subscriptions_and_monitored_items_are_capped_published_and_other_reads_stay_fast(served):
    """Before, a viewer's 2 subscriptions × 5 calls × 1000 monitored items of x_p made another session's reads
    take 110–1300 ms and disconnected an operator; publishing interval 0 and sampling interval 0 were taken
    as asked. Now a session holds at most MaxSubscriptionsPerSession subscriptions and MAX_MONITORED_ITEMS_PER_SESSION
    items (BadTooManySubscriptions / BadTooManyMonitoredItems beyond, audited), published in
    ServerCapabilities, and the intervals are revised to at least the server's update period."""
    from moldosc.serve.subscriptions import MAX_MONITORED_ITEMS_PER_SESSION, SUBSCRIPTION_LIMITS

    reader = _Reader(served)

    async def scenario():
        client = await _connect(served.endpoint, served.tmp, "viewer")
        try:
            for name, value in SUBSCRIPTION_LIMITS.items():
                node = client.get_node(ua.NodeId(getattr(ua.ObjectIds, f"Server_ServerCapabilities_{name}")))
                assert await node.read_value() == value, name
            x_p = await (await _nodes(client))[1]("Measurements", "x_p")
            subs, refused = [], None
            for _ in range(SUBSCRIPTION_LIMITS["MaxSubscriptionsPerSession"] + 1):
                try:
                    subs.append(await client.create_subscription(0, _Quiet()))
                except ua.UaStatusCodeError as exc:
                    refused = exc
            assert refused is not None and "BadTooManySubscriptions" in str(refused)
            assert len(subs) == SUBSCRIPTION_LIMITS["MaxSubscriptionsPerSession"]
            revised = served.server._server.iserver.subscription_service.subscriptions[
                subs[0].subscription_id].data.RevisedPublishingInterval
            assert revised >= 1e3 * served.server.options.update_s, "publishing interval 0 revised upwards"
            mark, made, over = reader.mark(), 0, 0
            per_call = SUBSCRIPTION_LIMITS["MaxMonitoredItemsPerSubscription"]
            for k in range(10):
                sub = subs[k % len(subs)]
                params = ua.CreateMonitoredItemsParameters()
                params.SubscriptionId = sub.subscription_id
                params.TimestampsToReturn = ua.TimestampsToReturn.Both
                for h in range(per_call):
                    item = ua.MonitoredItemCreateRequest()
                    item.ItemToMonitor = ua.ReadValueId(NodeId=x_p.nodeid, AttributeId=ua.AttributeIds.Value)
                    item.MonitoringMode = ua.MonitoringMode.Reporting
                    item.RequestedParameters = ua.MonitoringParameters(ClientHandle=h, SamplingInterval=0,
                                                                       QueueSize=1)
                    params.ItemsToCreate.append(item)
                results = await client.uaclient.create_monitored_items(params)
                good = [r for r in results if r.StatusCode.is_good()]
                made += len(good)
                over += sum(r.StatusCode.value == ua.StatusCodes.BadTooManyMonitoredItems for r in results)
                assert all(r.RevisedSamplingInterval >= 1e3 * served.server.options.update_s for r in good)
            await asyncio.sleep(1.0)  # the items' notifications while the other session reads
            return made, over, reader.worst(mark)
        finally:
            await client.disconnect()

    try:
        made, over, worst = asyncio.run(scenario())
    finally:
        reader.stop()
    print(f"\n{made} monitored items made, {over} refused; the other session's worst read {1e3 * worst:.1f} ms")
    assert made == MAX_MONITORED_ITEMS_PER_SESSION
    assert over == 10 * SUBSCRIPTION_LIMITS["MaxMonitoredItemsPerSubscription"] - made
    assert worst < 0.1  # before: 110–1300 ms
    assert any(e["event"] == "monitored items" and e["result"] == "refused" and "BadTooManyMonitoredItems"
               in e.get("detail", "") for e in served.audit())
    assert any(e["event"] == "subscription" and e["result"] == "refused" for e in served.audit())


_ORPHAN = """
import asyncio, os, pathlib, sys
sys.path.insert(0, {tests!r})
from test_serve_opcua import _connect, _nodes

class Quiet:
    def datachange_notification(self, *a): pass
    def status_change_notification(self, *a): pass

async def main():
    client = await _connect({endpoint!r}, pathlib.Path({folder!r}), "viewer")
    x_p = await (await _nodes(client))[1]("Measurements", "x_p")
    sub = await client.create_subscription(100, Quiet())
    await sub.subscribe_data_change([x_p] * 10)
    print(client.session_timeout, flush=True)
    os._exit(0)  # no CloseSession: the session and its subscription are orphaned

asyncio.run(main())
"""


def _orphan(served: _Served) -> float:
    """A viewer in another process that subscribes and exits without closing its session; its revised session
    timeout [ms]."""
    folder = served.tmp / "orphan"
    folder.mkdir(exist_ok=True)
    if not (folder / "server").exists():
        (folder / "server").symlink_to(served.tmp / "server")
    code = _ORPHAN.format(tests=str(Path(__file__).parent), endpoint=served.endpoint, folder=str(folder))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    return float(done.stdout.split()[-1])


def test_an_orphaned_sessions_subscriptions_go_when_its_capped_timeout_ends(tmp_path, monkeypatch):
    """Before, a client that exited without CloseSession left its session and subscriptions for the revised
    session timeout of 600 000 ms asked by asyncua's client (10 minutes of a stall). Now the timeout is capped
    (RESOURCE_LIMITS, 60 s) and the session goes with its subscriptions when it ends (2 s here)."""
    from moldosc.serve import opcua

    assert opcua.RESOURCE_LIMITS["max_session_timeout_ms"] <= 60_000
    monkeypatch.setitem(opcua.RESOURCE_LIMITS, "max_session_timeout_ms", 2000.0)
    monkeypatch.setitem(opcua.RESOURCE_LIMITS, "min_session_timeout_ms", 1000.0)
    served = _Served(tmp_path)
    try:
        revised = _orphan(served)
        assert revised == 2000.0
        subscriptions = served.server._server.iserver.subscription_service.subscriptions
        assert subscriptions, "the orphan's subscription outlives its channel until the session times out"
        deadline = time.monotonic() + 10
        while subscriptions and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not subscriptions
    finally:
        served.stop()


def test_a_server_stopped_with_orphaned_sessions_ends_them_cleanly(tmp_path, capfd):
    """Before, stopping the server with orphaned sessions printed `Task was destroyed but it is pending!` for
    each of their tasks. Now the server closes its sessions before it stops."""
    import gc

    served = _Served(tmp_path)
    try:
        _orphan(served)
        _orphan(served)
    finally:
        served.stop()
    gc.collect()
    assert "Task was destroyed" not in capfd.readouterr().err


def test_local_connections_churned_by_ten_threads_do_not_keep_an_operator_out(served):
    """Before, the 8-connections-per-host cap applied to loopback too: 10 threads reconnecting idle sockets
    kept every local client off (`BadMaxConnectionsReached`/closed), and the refusals were not audited. Now the
    cap is for remote hosts; connections without an activated session share a bounded pool where a newcomer
    evicts the one that got least far (the oldest idle socket first), audited once a second per host."""
    from moldosc.serve.secure_channels import MAX_UNACTIVATED

    port = int(served.endpoint.rsplit(":", 1)[1].split("/")[0])
    stop = threading.Event()

    def churn():
        while not stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=1)
            except OSError:
                time.sleep(0.01)
                continue
            s.settimeout(0.2)
            while not stop.is_set():
                try:
                    if s.recv(10) == b"":
                        break
                except TimeoutError:
                    continue
                except OSError:
                    break
            s.close()

    threads = [threading.Thread(target=churn, daemon=True) for _ in range(max(10, MAX_UNACTIVATED + 8))]
    for t in threads:
        t.start()
    time.sleep(0.5)

    async def operator():
        for _ in range(3):
            client = await _connect(served.endpoint, served.tmp, timeout=4)
            assert await (await (await _nodes(client))[1]("Status", "steps")).read_value() >= 0
            await client.disconnect()

    try:
        asyncio.run(operator())
    finally:
        stop.set()
        for t in threads:
            t.join(5)
    evicted = [e for e in served.audit() if e["event"] == "connection" and e["result"] == "evicted"]
    assert evicted and len(evicted) < 20, evicted[:3]  # audited, at most a line a second


def test_a_large_translate_or_browse_within_the_limits_holds_no_other_session_up(served):
    """Before, TranslateBrowsePathsToNodeIds of 1000 four-element paths (not sliced) held another session's
    reads up to 612 ms, and a Browse of node 85 in both directions, sliced by 100, ~130 ms a slice. Now they
    are served a few operations at a time, yielding every few ms; a path longer than MAX_PATH_ELEMENTS is
    BadQueryTooComplex. The address space is frozen out of the garbage collector's walks (a full collection of
    its ~450 000 objects took ~180 ms on the loop, set off every few seconds by the requests' allocations)."""
    import gc

    from moldosc.serve.operation_limits import MAX_PATH_ELEMENTS, OPERATION_LIMITS

    assert gc.get_freeze_count() > 100_000

    reader = _Reader(served)

    async def scenario():
        client = await _connect(served.endpoint, served.tmp, "viewer", timeout=30)
        try:
            ns = (await _nodes(client))[0]

            def step(name, index):
                return ua.RelativePathElement(ReferenceTypeId=ua.NodeId(ua.ObjectIds.HierarchicalReferences),
                                              IsInverse=False, IncludeSubtypes=True,
                                              TargetName=ua.QualifiedName(name, index))

            path = ua.BrowsePath(StartingNode=ua.NodeId(ua.ObjectIds.RootFolder), RelativePath=ua.RelativePath(
                Elements=[step("Objects", 0), step("Testbed", ns), step("Measurements", ns), step("x_p", ns)]))
            n = OPERATION_LIMITS["MaxNodesPerTranslateBrowsePathsToNodeIds"]
            worst = {}
            mark = reader.mark()
            results = await client.uaclient.translate_browsepaths_to_nodeids([path] * n)
            worst["translate"] = reader.worst(mark)
            assert len(results) == n and all(r.StatusCode.is_good() and r.Targets for r in results)
            long = ua.BrowsePath(StartingNode=ua.NodeId(ua.ObjectIds.RootFolder),
                                 RelativePath=ua.RelativePath(Elements=[step("Objects", 0)] * (MAX_PATH_ELEMENTS + 1)))
            [too] = await client.uaclient.translate_browsepaths_to_nodeids([long])
            assert too.StatusCode.value == ua.StatusCodes.BadQueryTooComplex
            browse = ua.BrowseParameters()
            browse.View = ua.ViewDescription()
            browse.NodesToBrowse = [ua.BrowseDescription(
                NodeId=ua.NodeId(ua.ObjectIds.ObjectsFolder), BrowseDirection=ua.BrowseDirection.Both,
                ReferenceTypeId=ua.NodeId(ua.ObjectIds.HierarchicalReferences), IncludeSubtypes=True,
                ResultMask=63)] * OPERATION_LIMITS["MaxNodesPerBrowse"]
            mark = reader.mark()
            browsed = await client.uaclient.browse(browse)
            worst["browse"] = reader.worst(mark)
            assert len(browsed) == len(browse.NodesToBrowse) and all(r.StatusCode.is_good() for r in browsed)
            return worst
        finally:
            await client.disconnect()

    try:
        worst = asyncio.run(scenario())
    finally:
        reader.stop()
    print(f"\nthe other session's worst read: {', '.join(f'{k} {1e3 * v:.0f} ms' for k, v in worst.items())}")
    assert max(worst.values()) < 0.3  # before: 612 ms (translate), 130 ms a slice (browse)


def test_names_sprayed_on_loopback_lock_no_account_out_but_one_accounts_guesses_lock_it(served):
    """Before, 20 wrong logins under different names locked the host out, and on loopback every local user is
    that host: the operator was locked out (each try while locked doubling it up to 900 s). Now the host is
    locked only beyond loopback; each name, known or not, still locks after ATTEMPTS."""
    from moldosc.serve.logins import ATTEMPTS, HOST_ATTEMPTS

    async def scenario():
        for k in range(HOST_ATTEMPTS + 2):
            with pytest.raises(ua.UaStatusCodeError):
                await (await _connect(served.endpoint, served.tmp, f"sprayed{k}", "wrong")).disconnect()
        await (await _connect(served.endpoint, served.tmp)).disconnect()  # before: locked out
        for _ in range(ATTEMPTS):
            with pytest.raises(ua.UaStatusCodeError):
                await (await _connect(served.endpoint, served.tmp, "viewer", "wrong")).disconnect()
        with pytest.raises(ua.UaStatusCodeError):
            await (await _connect(served.endpoint, served.tmp, "viewer")).disconnect()  # the account is locked

    asyncio.run(scenario())
    assert any(e["event"] == "login" and e["result"] == "locked out" and e["user"] == "viewer"
               for e in served.audit())


def test_an_anonymous_attempt_and_a_refused_addnodes_are_audited_in_words(served):
    """Before, an anonymous login (BadIdentityTokenRejected without --allow-anonymous) left no audit line, and
    an AddNodes was audited as `request NodeId(Identifier=488, ...) needs the (no role has it) role`."""

    async def scenario():
        with pytest.raises(ua.UaStatusCodeError, match="BadIdentityTokenRejected"):
            await _connect(served.endpoint, served.tmp, None)
        client = await _connect(served.endpoint, served.tmp)
        try:
            with pytest.raises(ua.UaStatusCodeError, match="BadUserAccessDenied"):
                await client.nodes.objects.add_folder(2, "intruder")
        finally:
            await client.disconnect()

    asyncio.run(scenario())
    audit = served.audit()
    assert any(e["event"] == "login" and e["result"] == "refused" and "anonymous" in e.get("detail", "")
               for e in audit), audit
    assert any(e["event"] == "request" and e["detail"] == "AddNodes is not allowed" for e in audit), audit


def test_a_session_names_only_its_own_subscriptions(served):
    """asyncua looks subscription ids up server-wide: a viewer deleted, paused, modified and took over an
    operator's subscription by its id (1000 guessed in one request; the independent security re-check)."""

    class Seen:
        def __init__(self):
            self.count = 0

        def datachange_notification(self, node, value, data):
            self.count += 1

    async def scenario():
        operator = await _connect(served.endpoint, served.tmp)
        seen = Seen()
        subscription = await operator.create_subscription(50, seen)
        x_p = await (await _nodes(operator))[1]("Measurements", "x_p")
        await subscription.subscribe_data_change(x_p)
        sid = subscription.subscription_id
        viewer_dir = served.tmp / "viewer"
        viewer_dir.mkdir()
        (viewer_dir / "server").symlink_to(served.tmp / "server")
        viewer = await _connect(served.endpoint, viewer_dir, "viewer")
        try:
            client = viewer.uaclient
            assert not any(r.is_good() for r in await client.delete_subscriptions(list(range(1, 1001))))
            assert not any(r.is_good() for r in await client.set_publishing_mode(
                ua.SetPublishingModeParameters(PublishingEnabled=False, SubscriptionIds=[sid])))
            for call in (lambda: client.modify_subscription(ua.ModifySubscriptionParameters(SubscriptionId=sid)),
                         lambda: client.delete_monitored_items(ua.DeleteMonitoredItemsParameters(
                             SubscriptionId=sid, MonitoredItemIds=[1]))):
                with pytest.raises(ua.UaStatusCodeError, match="BadSubscriptionIdInvalid"):
                    await call()
            transferred = await client.transfer_subscriptions(
                ua.TransferSubscriptionsParameters(SubscriptionIds=[sid], SendInitialValues=True))
            assert not transferred[0].StatusCode.is_good()
            # The operator's subscription lives on and keeps delivering.
            before = seen.count
            await asyncio.sleep(0.5)
            assert seen.count > before
            assert (await operator.uaclient.delete_subscriptions([sid]))[0].is_good()
        finally:
            await viewer.disconnect()
            await operator.disconnect()

    asyncio.run(scenario())


def test_one_account_holds_a_bounded_number_of_sessions(served):
    """70 sessions of one viewer account filled the server's 64 places and kept the operator out (the
    security re-check); an account now holds at most MAX_SESSIONS_PER_ACCOUNT, and the others keep theirs."""
    from moldosc.serve.opcua import MAX_SESSIONS_PER_ACCOUNT

    async def scenario():
        folder = served.tmp / "viewer"
        folder.mkdir()
        (folder / "server").symlink_to(served.tmp / "server")
        held = [await _connect(served.endpoint, folder, "viewer") for _ in range(MAX_SESSIONS_PER_ACCOUNT)]
        try:
            with pytest.raises(Exception):  # noqa: B017 (asyncua raises its own status error on activation)
                extra = await _connect(served.endpoint, folder, "viewer")
                await extra.disconnect()
            operator = await _connect(served.endpoint, served.tmp)
            await operator.disconnect()
        finally:
            for client in held:
                await client.disconnect()

    asyncio.run(scenario())
    assert any(e["event"] == "login" and "sessions (at most" in (e.get("detail") or "") for e in served.audit())


def test_one_account_leaves_the_others_room_to_subscribe(served):
    """A viewer's four sessions took all 500 of the server's monitored items and the operator got none (the
    security re-check); an account holds at most MAX_MONITORED_ITEMS_PER_ACCOUNT in all its sessions."""
    from moldosc.serve.subscriptions import MAX_MONITORED_ITEMS_PER_ACCOUNT, MAX_MONITORED_ITEMS_PER_SESSION

    async def fill(client, x_p) -> int:
        made = 0
        for _ in range(MAX_MONITORED_ITEMS_PER_SESSION // 100 + 1):
            sub = await client.create_subscription(100, _Quiet())
            results = await sub.subscribe_data_change([x_p] * 100)
            made += sum(not isinstance(r, ua.StatusCode) for r in results)
        return made

    async def scenario():
        folder = served.tmp / "viewer"
        folder.mkdir()
        (folder / "server").symlink_to(served.tmp / "server")
        viewers = [await _connect(served.endpoint, folder, "viewer") for _ in range(2)]
        operator = await _connect(served.endpoint, served.tmp)
        try:
            x_p = await (await _nodes(viewers[0]))[1]("Measurements", "x_p")
            taken = [await fill(v, x_p) for v in viewers]
            sub = await operator.create_subscription(100, _Quiet())
            mine = await sub.subscribe_data_change([x_p] * 3)
            return taken, mine
        finally:
            for client in (*viewers, operator):
                await client.disconnect()

    taken, mine = asyncio.run(scenario())
    assert sum(taken) == MAX_MONITORED_ITEMS_PER_ACCOUNT and taken[0] == MAX_MONITORED_ITEMS_PER_SESSION
    assert all(not isinstance(r, ua.StatusCode) for r in mine)  # the operator's three items are made
