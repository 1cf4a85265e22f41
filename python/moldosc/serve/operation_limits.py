"""The OPC UA server's OperationLimits (Part 5 §6.3.11), published and enforced, and requests served in slices.

asyncua publishes 10 000 for every limit and enforces none: a Read of 40 000 nodes took 7.9 s on the
server's one event loop, during which every other session waited (an operator's reads up to 7.85 s,
asyncua clients dropping their connection), and 20 000 writes took 1.64 s. Here the limits of
:data:`OPERATION_LIMITS` are written into ``Server.ServerCapabilities.OperationLimits`` (standard clients
split their requests by them), a request beyond one is answered ``BadTooManyOperations`` after its
operation count alone is read (not the whole request), and a Read, Browse, TranslateBrowsePathsToNodeIds or
Call within them is served a few operations at a time (:data:`SLICES`), yielding to the event loop once
:data:`YIELD_S` has passed since the last yield, so that no request holds another session up for more than a
few ms. Slices of a fixed count were not enough: an operation's cost varies a hundredfold (a Browse of node 85
in both directions ~1.3 ms, a Read ~0.02 ms): 100 such Browses held other sessions up ~130 ms. A path of a
Translate longer than :data:`MAX_PATH_ELEMENTS` is answered ``BadQueryTooComplex`` (one path of thousands of
elements would be one operation of seconds). BrowseNext, which asyncua does not implement (it logged a
traceback and answered BadInternalError), is answered ``BadServiceUnsupported``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable

from asyncua import ua
from asyncua.common.utils import Buffer
from asyncua.ua.ua_binary import Primitives, struct_from_binary

__all__ = ["MAX_PATH_ELEMENTS", "OPERATION_LIMITS", "SLICES", "YIELD_S", "check_operations", "publish_limits",
           "slice_session"]

#: The published and enforced limits (0: the service is not offered, as the standard reads it).
OPERATION_LIMITS = {
    "MaxNodesPerRead": 1000,
    "MaxNodesPerHistoryReadData": 100,
    "MaxNodesPerHistoryReadEvents": 100,
    # Not sliced (a request's writes to the inputs are counted as one, MAX_INPUT_WRITES): small enough that
    # the whole of one costs ~40 ms.
    "MaxNodesPerWrite": 500,
    "MaxNodesPerHistoryUpdateData": 100,
    "MaxNodesPerHistoryUpdateEvents": 100,
    "MaxNodesPerMethodCall": 100,
    "MaxNodesPerBrowse": 1000,
    "MaxNodesPerRegisterNodes": 1000,
    # Decoding a request of 1000 four-element paths alone took ~100 ms on the event loop, before any slice.
    "MaxNodesPerTranslateBrowsePathsToNodeIds": 250,
    "MaxNodesPerNodeManagement": 100,
    # A subscription holds at most this many (serve/subscriptions.py): a larger call cannot succeed.
    "MaxMonitoredItemsPerCall": 100,
}
#: Operations served in one call of asyncua's service, by service: reads are cheap (and one call has a fixed
#: cost of its own), a Browse, a Translate or a method call may cost a millisecond or more each.
SLICES = {"read": 20, "browse": 1, "translate_browsepaths_to_nodeids": 1, "call": 1}
#: Seconds a request is served before it yields to the other sessions' requests.
YIELD_S = 0.005
#: Elements of one TranslateBrowsePathsToNodeIds path at most (the address space is a few levels deep).
MAX_PATH_ELEMENTS = 32


def _at(offset: int) -> Callable[[Buffer], int]:
    """The count of an array at a fixed byte offset of the request's parameters."""
    def count(body: Buffer) -> int:
        b = body.copy()
        b.skip(offset)
        return Primitives.Int32.unpack(b)
    return count


def _after_view(body: Buffer) -> int:
    # BrowseParameters: a ViewDescription (its NodeId has a variable length), RequestedMaxReferencesPerNode.
    b = body.copy()
    struct_from_binary(ua.ViewDescription, b)
    b.skip(4)
    return Primitives.Int32.unpack(b)


def _history_read(body: Buffer) -> int:
    return len(struct_from_binary(ua.HistoryReadParameters, body.copy()).NodesToRead)


def _request(name: str) -> ua.NodeId:
    return ua.NodeId(ua.Int32(getattr(ua.ObjectIds, f"{name}Request_Encoding_DefaultBinary")))


#: Request → (its limit, how its operations are counted from the encoded parameters).
_COUNTED = {
    _request("Read"): ("MaxNodesPerRead", _at(12)),  # MaxAge (Double), TimestampsToReturn, NodesToRead
    _request("Write"): ("MaxNodesPerWrite", _at(0)),
    _request("Browse"): ("MaxNodesPerBrowse", _after_view),
    _request("Call"): ("MaxNodesPerMethodCall", _at(0)),
    _request("TranslateBrowsePathsToNodeIds"): ("MaxNodesPerTranslateBrowsePathsToNodeIds", _at(0)),
    _request("RegisterNodes"): ("MaxNodesPerRegisterNodes", _at(0)),
    _request("UnregisterNodes"): ("MaxNodesPerRegisterNodes", _at(0)),
    _request("CreateMonitoredItems"): ("MaxMonitoredItemsPerCall", _at(8)),
    _request("ModifyMonitoredItems"): ("MaxMonitoredItemsPerCall", _at(8)),
    _request("SetMonitoringMode"): ("MaxMonitoredItemsPerCall", _at(8)),
    _request("DeleteMonitoredItems"): ("MaxMonitoredItemsPerCall", _at(4)),
    _request("HistoryRead"): ("MaxNodesPerHistoryReadData", _history_read),
    _request("AddNodes"): ("MaxNodesPerNodeManagement", _at(0)),
    _request("DeleteNodes"): ("MaxNodesPerNodeManagement", _at(0)),
    _request("AddReferences"): ("MaxNodesPerNodeManagement", _at(0)),
    _request("DeleteReferences"): ("MaxNodesPerNodeManagement", _at(0)),
}


def check_operations(typeid: ua.NodeId, body: Buffer) -> tuple[str, int] | None:
    """``(limit name, count)`` of a request beyond its limit (to be answered BadTooManyOperations), else None.
    A body too short to hold its count is left to asyncua (which answers it as malformed)."""
    counted = _COUNTED.get(typeid)
    if counted is None:
        return None
    name, count = counted
    try:
        n = count(body)
    except Exception:  # noqa: BLE001 - a truncated or malformed request: asyncua's decoding refuses it
        return None
    return (name, n) if n > OPERATION_LIMITS[name] else None


async def publish_limits(server) -> None:
    """Write :data:`OPERATION_LIMITS` over asyncua's defaults in the server's address space."""
    for name, value in OPERATION_LIMITS.items():
        node = server.get_node(ua.NodeId(getattr(ua.ObjectIds, f"Server_ServerCapabilities_OperationLimits_{name}")))
        await node.write_value(ua.Variant(value, ua.VariantType.UInt32))


def _sliced(original, items: Callable, rebuild: Callable, size: int):
    async def serve(params, *args, **kwargs):
        every = items(params)
        if len(every) <= size:
            return await original(params, *args, **kwargs)
        results: list = []
        since = time.perf_counter()
        for start in range(0, len(every), size):
            results += await original(rebuild(params, every[start:start + size]), *args, **kwargs)
            if time.perf_counter() - since >= YIELD_S:
                await asyncio.sleep(0)  # the other sessions' requests
                since = time.perf_counter()
        return results
    return serve


def _with(params, field: str, part):
    return dataclasses.replace(params, **{field: part})


def _bounded_paths(translate):
    async def serve(paths):
        results = await translate([p for p in paths if len(p.RelativePath.Elements) <= MAX_PATH_ELEMENTS])
        too_long = ua.BrowsePathResult(StatusCode=ua.StatusCode(ua.UInt32(ua.StatusCodes.BadQueryTooComplex)))
        it = iter(results)
        return [next(it) if len(p.RelativePath.Elements) <= MAX_PATH_ELEMENTS else too_long for p in paths]
    return serve


async def _browse_next(params):
    from asyncua.common.utils import ServiceError

    raise ServiceError(ua.StatusCodes.BadServiceUnsupported)


_MARK = "_moldosc_sliced"


def slice_session(session) -> None:
    """Serve this asyncua InternalSession's Read, Browse, TranslateBrowsePathsToNodeIds and Call in slices
    (idempotent)."""
    if session is None or getattr(session, _MARK, False):
        return
    session.read = _sliced(session.read, lambda p: p.NodesToRead, lambda p, part: _with(p, "NodesToRead", part),
                           SLICES["read"])
    session.browse = _sliced(session.browse, lambda p: p.NodesToBrowse,
                             lambda p, part: _with(p, "NodesToBrowse", part), SLICES["browse"])
    session.translate_browsepaths_to_nodeids = _bounded_paths(_sliced(
        session.translate_browsepaths_to_nodeids, lambda paths: paths, lambda _, part: part,
        SLICES["translate_browsepaths_to_nodeids"]))
    session.call = _sliced(session.call, lambda methods: methods, lambda _, part: part, SLICES["call"])
    session.browse_next = _browse_next
    setattr(session, _MARK, True)
