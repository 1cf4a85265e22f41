"""What one OPC UA session may subscribe to (Part 4 §5.13–5.14, Part 5 §6.3.2 ServerCapabilities).

asyncua takes every subscription and monitored item asked for (within its server-wide count of subscriptions)
and every publishing interval as asked. A monitored item costs the server's one event loop at every write of
its node, not at its sampling interval: the measurements are written every update period (5 ms), so a viewer's
2 subscriptions × 5 calls × 1000 items of x_p made other sessions' reads take 110–1300 ms and disconnected an
operator. Here a session holds at most :data:`SUBSCRIPTION_LIMITS` ``MaxSubscriptionsPerSession``
subscriptions and :data:`MAX_MONITORED_ITEMS_PER_SESSION` monitored items (``MaxMonitoredItemsPerSubscription``
in one subscription, ``MaxMonitoredItems`` in all sessions together); beyond, a subscription is answered
``BadTooManySubscriptions`` and each item ``BadTooManyMonitoredItems``, audited. The publishing interval is
revised into [:data:`MIN_PUBLISHING_INTERVAL_MS`, :data:`MAX_PUBLISHING_INTERVAL_MS`] (0 would publish at every
write of a node), and an item's sampling interval to the update period: the server samples each value when it
writes it. The limits are written into ``Server.ServerCapabilities`` (standard clients read them there).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

__all__ = ["MAX_MONITORED_ITEMS_PER_SESSION", "MAX_PUBLISHING_INTERVAL_MS", "MIN_PUBLISHING_INTERVAL_MS",
           "SUBSCRIPTION_LIMITS", "bound_subscriptions", "own_subscriptions_only", "publish_subscription_limits",
           "users_of_sessions"]

#: Published in ServerCapabilities and enforced. A controller needs one subscription of a few items, a viewer
#: such as UaExpert one per view of tens; the totals keep the notifications of every write within a few ms.
SUBSCRIPTION_LIMITS = {
    "MaxSubscriptionsPerSession": 4,
    "MaxMonitoredItemsPerSubscription": 100,
    "MaxSubscriptions": 64,
    "MaxMonitoredItems": 500,
}
#: Monitored items one session may hold in all its subscriptions (OPC UA has no capability for it).
MAX_MONITORED_ITEMS_PER_SESSION = 200
#: And one account in all its sessions: half the server's, so that one account (a viewer's four sessions took
#: all 500) leaves the others room to subscribe.
MAX_MONITORED_ITEMS_PER_ACCOUNT = 250
#: Publishing intervals a subscription is revised into [ms]: 50 Hz at most (a controller over OPC UA runs at
#: tens of Hz), and a subscription whose client stops publishing expires after its lifetime count of these.
MIN_PUBLISHING_INTERVAL_MS, MAX_PUBLISHING_INTERVAL_MS = 20.0, 10_000.0


def _items(subscription) -> int:
    # asyncua keeps a subscription's monitored items in this dict and counts them nowhere else.
    return len(subscription.monitored_item_srv._monitored_items)


def bound_subscriptions(iserver, update_ms: float, record: Callable[..., None],
                        who: Callable[[], tuple[str | None, str | None]]) -> None:
    """Enforce the limits above on the asyncua InternalServer ``iserver`` whose nodes are written every
    ``update_ms``; refusals go to ``record(event, result, *, user, peer, detail, throttle)``, ``who()`` naming
    the (user, peer) of the request being served."""
    # asyncua on first use only: opcua.py imports the limits above without it.
    from asyncua import ua
    from asyncua.common.utils import ServiceError

    service = iserver.subscription_service
    create_subscription, create_items = service.create_subscription, service.create_monitored_items
    modify_items = service.modify_monitored_items

    def refused(event: str, status: str, detail: str) -> None:
        user, peer = who()
        # Anyone logged in can ask at will: one line a second per host, with the count of those left out.
        record(event, "refused", user=user, peer=peer, detail=f"{status}: {detail}", throttle=status)

    async def subscription(params, callback, session_id, request_callback=None):
        own = sum(1 for s in service.subscriptions.values() if s.session_id == session_id)
        if own >= SUBSCRIPTION_LIMITS["MaxSubscriptionsPerSession"]:
            refused("subscription", "BadTooManySubscriptions",
                    f"the session holds {own} (MaxSubscriptionsPerSession)")
            raise ServiceError(ua.StatusCodes.BadTooManySubscriptions)
        if len(service.subscriptions) >= SUBSCRIPTION_LIMITS["MaxSubscriptions"]:
            refused("subscription", "BadTooManySubscriptions",
                    f"the server holds {len(service.subscriptions)} (MaxSubscriptions)")
            raise ServiceError(ua.StatusCodes.BadTooManySubscriptions)
        interval = params.RequestedPublishingInterval
        interval = min(max(interval, MIN_PUBLISHING_INTERVAL_MS), MAX_PUBLISHING_INTERVAL_MS) \
            if interval == interval else MIN_PUBLISHING_INTERVAL_MS  # NaN: the fastest allowed
        # asyncua revises the interval to what is asked: ask it the revised one.
        params = dataclasses.replace(params, RequestedPublishingInterval=interval)
        return await create_subscription(params, callback, session_id, request_callback=request_callback)

    async def monitored_items(params):
        sub = service.subscriptions.get(params.SubscriptionId)
        if sub is None:
            return await create_items(params)  # BadSubscriptionIdInvalid
        session = sum(_items(s) for s in service.subscriptions.values() if s.session_id == sub.session_id)
        total = sum(_items(s) for s in service.subscriptions.values())
        users = users_of_sessions(iserver)
        user = users.get(sub.session_id)
        account = sum(_items(s) for s in service.subscriptions.values()
                      if user is not None and users.get(s.session_id) == user)
        room = max(0, min(SUBSCRIPTION_LIMITS["MaxMonitoredItemsPerSubscription"] - _items(sub),
                          MAX_MONITORED_ITEMS_PER_SESSION - session, SUBSCRIPTION_LIMITS["MaxMonitoredItems"] - total,
                          MAX_MONITORED_ITEMS_PER_ACCOUNT - account))
        asked = params.ItemsToCreate
        made = list(await create_items(dataclasses.replace(params, ItemsToCreate=asked[:room]))) if room else []
        for result in made:
            result.RevisedSamplingInterval = update_ms
        if len(asked) > room:
            refused("monitored items", "BadTooManyMonitoredItems",
                    f"{len(asked) - room} of {len(asked)} (the subscription holds {_items(sub)}, the session "
                    f"{session + len(made)}, the account {account + len(made)}, the server {total + len(made)}; at "
                    f"most {SUBSCRIPTION_LIMITS['MaxMonitoredItemsPerSubscription']}, "
                    f"{MAX_MONITORED_ITEMS_PER_SESSION}, {MAX_MONITORED_ITEMS_PER_ACCOUNT}, "
                    f"{SUBSCRIPTION_LIMITS['MaxMonitoredItems']})")
            beyond = ua.UInt32(ua.StatusCodes.BadTooManyMonitoredItems)
            made += [ua.MonitoredItemCreateResult(StatusCode=ua.StatusCode(beyond)) for _ in asked[room:]]
        return made

    def modified_items(params):
        results = modify_items(params)
        for result in results:
            result.RevisedSamplingInterval = update_ms
        return results

    service.create_subscription = subscription
    service.create_monitored_items = monitored_items
    service.modify_monitored_items = modified_items


async def publish_subscription_limits(server, update_ms: float) -> None:
    """Write the limits above, and the fastest sampling (the update period), into ServerCapabilities."""
    from asyncua import ua

    values: dict[str, tuple[float, ua.VariantType]] = {
        name: (value, ua.VariantType.UInt32) for name, value in SUBSCRIPTION_LIMITS.items()}
    values["MinSupportedSampleRate"] = (update_ms, ua.VariantType.Double)
    for name, (value, vtype) in values.items():
        node = server.get_node(ua.NodeId(getattr(ua.ObjectIds, f"Server_ServerCapabilities_{name}")))
        await node.write_value(ua.Variant(value, vtype))


_OWNED_MARK = "_moldosc_own_subscriptions_only"


def own_subscriptions_only(session) -> None:
    """Let this asyncua InternalSession name only its own subscriptions (idempotent).

    asyncua keeps one table of subscriptions for the whole server and looks an id up there whoever asks: a
    viewer deleted, modified, paused and took over an operator's subscription by its id (small sequential
    numbers, 1000 guessed in one request). Part 4 §5.13 makes a subscription its session's; another
    session's id is answered ``BadSubscriptionIdInvalid``, as an id that does not exist. TransferSubscriptions
    (a reconnecting client's) moves only subscriptions of the same user.
    """
    if session is None or getattr(session, _OWNED_MARK, False):
        return
    from asyncua import ua
    from asyncua.common.utils import ServiceError

    service = session.subscription_service

    def owned(sid) -> bool:
        sub = service.subscriptions.get(int(sid))
        return sub is not None and sub.session_id == session.session_id

    def invalid() -> ua.StatusCode:
        return ua.StatusCode(ua.UInt32(ua.StatusCodes.BadSubscriptionIdInvalid))

    def one(method, field: str = "SubscriptionId"):
        # Services that name one subscription: refused whole where it is not the session's.
        def guarded(params, *args, **kwargs):
            if not owned(getattr(params, field)):
                raise ServiceError(ua.StatusCodes.BadSubscriptionIdInvalid)
            return method(params, *args, **kwargs)
        return guarded

    delete, publishing, transfer = (session.delete_subscriptions, session.set_publishing_mode,
                                    session.transfer_subscriptions)

    async def for_allowed(ids, allowed, call, refusal):
        # Services that name many subscriptions: the allowed ones served, each other one answered `refusal`.
        passed = [i for i in ids if allowed(i)]
        done = iter(await call(passed) if passed else [])
        keep = set(passed)
        return [next(done) if i in keep else refusal() for i in ids]

    async def delete_subscriptions(ids):
        return await for_allowed(ids, owned, delete, invalid)

    async def set_publishing_mode(params):
        return await for_allowed(params.SubscriptionIds, owned,
                                 lambda ids: publishing(dataclasses.replace(params, SubscriptionIds=ids)), invalid)

    async def transfer_subscriptions(params, *args, **kwargs):
        user = getattr(getattr(session, "user", None), "name", None)
        users = users_of_sessions(session.iserver)

        def same_user(sid) -> bool:
            sub = service.subscriptions.get(int(sid))
            return user is not None and sub is not None and users.get(sub.session_id) == user

        return await for_allowed(
            params.SubscriptionIds, same_user,
            lambda ids: transfer(dataclasses.replace(params, SubscriptionIds=ids), *args, **kwargs),
            lambda: ua.TransferResult(StatusCode=invalid()))

    session.delete_subscriptions = delete_subscriptions
    session.set_publishing_mode = set_publishing_mode
    session.transfer_subscriptions = transfer_subscriptions
    for name in ("create_monitored_items", "modify_monitored_items", "set_monitoring_mode", "delete_monitored_items",
                 "republish", "modify_subscription"):
        setattr(session, name, one(getattr(session, name)))
    setattr(session, _OWNED_MARK, True)


def users_of_sessions(iserver) -> dict:
    """Session id → the user name of each activated session of the asyncua InternalServer ``iserver`` (None:
    anonymous), from asyncua's table of sessions."""
    return {session.session_id: getattr(getattr(session, "user", None), "name", None)
            for session in getattr(iserver, "_external_sessions", {}).values() if session.is_activated()}
