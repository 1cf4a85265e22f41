"""What each role may ask of the OPC UA server (OPC UA Part 2 §4.4, Part 3 §5.2.9: roles).

A ``viewer`` holds a session and reads: browse, read, subscribe to the
measurements and the status. An ``operator`` may also change the plant:
write the inputs and call the methods (Start, Stop, Reset, SaveState,
RestoreState). Nobody changes the address space (AddNodes, DeleteNodes,
references) or registers servers. Anonymous sessions are viewers. A request
a role does not allow is answered BadUserAccessDenied by asyncua, before
the service runs, and recorded.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["OPERATOR_ONLY", "role_ruleset"]

#: The request types (their binary encoding's ObjectIds name) only an operator may send.
OPERATOR_ONLY = ("WriteRequest", "CallRequest", "HistoryUpdateRequest")

#: The request types a viewer may send: sessions, reading, browsing, subscriptions.
VIEWER = ("CreateSessionRequest", "CloseSessionRequest", "ActivateSessionRequest", "CancelRequest",
          "ReadRequest", "BrowseRequest", "BrowseNextRequest", "TranslateBrowsePathsToNodeIdsRequest",
          "RegisterNodesRequest", "UnregisterNodesRequest", "GetEndpointsRequest", "FindServersRequest",
          "CreateSubscriptionRequest", "ModifySubscriptionRequest", "DeleteSubscriptionsRequest",
          "TransferSubscriptionsRequest", "SetPublishingModeRequest", "PublishRequest", "RepublishRequest",
          "CreateMonitoredItemsRequest", "ModifyMonitoredItemsRequest", "DeleteMonitoredItemsRequest",
          "SetMonitoringModeRequest", "SetTriggeringRequest", "HistoryReadRequest", "CloseSecureChannelRequest")


def role_ruleset(role_of: Callable[[str], str | None], refused: Callable[[str | None, str], None]):
    """An asyncua permission ruleset that allows each session's role its requests.

    Parameters
    ----------
    role_of
        The role of a logged-in user name (None: no longer an account).
    refused
        Called with (user name, why in words: ``Write needs the operator role``, ``AddNodes is not allowed``)
        for each request refused.
    """
    from asyncua import ua
    from asyncua.crypto.permission_rules import PermissionRuleset, UserRole

    suffix = "_Encoding_DefaultBinary"

    def ids(names) -> dict[ua.NodeId, str]:
        return {ua.NodeId(getattr(ua.ObjectIds, f"{name}{suffix}")): name for name in names}

    viewer, operator = ids(VIEWER), ids(OPERATOR_ONLY)
    allowed = {"viewer": set(viewer), "operator": set(viewer) | set(operator)}
    # Every service by its name in the standard (AddNodes, RegisterServer2, …), for the audit log.
    services = {ua.NodeId(getattr(ua.ObjectIds, name)): name[:-len(f"Request{suffix}")]
                for name in dir(ua.ObjectIds) if name.endswith(f"Request{suffix}")}

    class Roles(PermissionRuleset):
        def check_validity(self, user, action_type_id, body) -> bool:
            if user is None:  # before a session is activated: only what asyncua lets through without one
                return action_type_id in viewer
            role = "viewer" if user.role == UserRole.Anonymous else role_of(user.name)
            if role is not None and action_type_id in allowed[role]:
                return True
            name = services.get(action_type_id, f"the request of type {action_type_id.to_string()}")
            refused(user.name, f"{name} needs the operator role" if action_type_id in operator
                    else f"{name} is not allowed")
            return False

    return Roles()
