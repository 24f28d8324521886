"""What the ROS graph says about the action servers the ROS 2 backend uses: preflight checks,
duplicate and mistyped servers, restarted server processes.

Every action server has exactly one publisher on ``<server>/_action/feedback``; its type is the
action type with ``_FeedbackMessage`` appended, its endpoint gid identifies the server process.
So, from the graph alone (no goal is sent):

- :func:`offers`: ``(node, action type)`` of every server on a name: two processes under one
  node name count twice (another fleet in the same ROS domain, a restarted robot whose dead
  process is still in the graph);
- :func:`processes`: endpoint gid -> node of every named server process on a name;
- :func:`takeover`: whether the processes on a name show a restart (a new process under a node
  name already seen there, or in place of every process seen);
- :func:`wait_for_servers` and :func:`server_check`: preflight, one
  :class:`~gspnr_cli.execution.backend.ServerCheck` per (server, action type): ``missing``
  (no server answered within the timeout), ``type`` (served with another action type: found
  without waiting for the timeout) or ``duplicate`` (more than one server; the nodes named).

Graph queries are hints: one that fails counts as an empty answer (logged at debug level).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from gspnr_cli.execution import rosenv
from gspnr_cli.execution.backend import DUPLICATE, MISMATCH, MISSING, ServerCheck

log = logging.getLogger(__name__)

__all__ = ["NAMES_WAIT", "SETTLE", "UNNAMED", "duplicate_detail", "offers", "processes",
           "server_check", "takeover", "wait_for_servers"]

_FEEDBACK_SUFFIX = "_FeedbackMessage"
#: How :func:`offers` names a server endpoint discovered before its node's name.
UNNAMED = "(a node not yet named in the graph)"
#: Wall seconds preflight keeps looking at the graph once every server is up (0.3 s missed a
#: second server on a name now and then: endpoints arrive participant by participant).
SETTLE = 1.0
#: Wall seconds preflight waits for the graph to name the nodes offering a name.
NAMES_WAIT = 2.0


def _feedback_publishers(node, server: str) -> list:
    try:
        return node.get_publishers_info_by_topic(server + "/_action/feedback")
    except Exception as e:      # noqa: BLE001 - a graph query is only a hint
        log.debug("graph query for '%s' failed: %s", server, e)
        return []


def offers(node, server: str) -> list[tuple[str, str]]:
    """``(node, action type)`` of every action server the graph has on ``server``, sorted: one
    per feedback publisher (every action server has exactly one), so two processes with the same
    node name count twice; an endpoint whose node is not named yet is :data:`UNNAMED`."""
    out = []
    for info in _feedback_publishers(node, server):
        kind = info.topic_type
        if kind.endswith(_FEEDBACK_SUFFIX):
            kind = kind[:-len(_FEEDBACK_SUFFIX)]
        if info.node_name.startswith("_NODE_NAME_UNKNOWN"):
            out.append((UNNAMED, kind))   # endpoint discovered before its node's name
            continue
        ns = info.node_namespace.rstrip("/")
        out.append((f"{ns}/{info.node_name}", kind))
    return sorted(out)


def processes(node, server: str) -> dict[tuple, str]:
    """The endpoint gid -> node of every named action server process on ``server`` (one
    feedback publisher each; endpoints not yet named in the graph are left for later)."""
    return {tuple(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in _feedback_publishers(node, server)
            if not i.node_name.startswith("_NODE_NAME_UNKNOWN")}


def takeover(seen: dict[tuple, str], current: dict[tuple, str]) -> dict[tuple, str]:
    """The new processes of ``current`` (endpoint gid -> node) when they took a server name over
    from the processes ``seen`` there before: one runs under a node name already seen, or none
    of the seen processes is left; else ``{}`` (nothing new, nothing seen before, or a second
    server beside the first)."""
    new = {g: node for g, node in current.items() if g not in seen}
    replaced = bool(new and seen) and (any(node in seen.values() for node in new.values())
                                       or not any(g in current for g in seen))
    return new if replaced else {}


def mistyped(node, key: tuple[str, str]) -> bool:
    """The graph has servers on ``key``'s name, none of ``key``'s action type."""
    found = offers(node, key[0])
    return bool(found) and all(kind != key[1] for _, kind in found)


def duplicate_detail(server: str, action_type: str, found: Sequence[tuple[str, str]]) -> str:
    """One line: ``server`` is offered by several servers (the nodes of ``found`` named)."""
    nodes = ", ".join(node for node, _ in found)
    return (f"action server {server} ({action_type}) is offered by {len(found)} servers "
            f"(nodes {nodes}): goals could reach the wrong robot; another fleet in this "
            f"ROS domain? ({rosenv.describe_environment()})")


def server_check(node, server: str, action_type: str, ready: bool, timeout: float) -> ServerCheck:
    """The preflight check of ``(server, action_type)`` from the graph: a type mismatch first,
    then duplicates, then ``ready`` (its three services were up within ``timeout`` s)."""
    found = offers(node, server)
    nodes = tuple(n for n, _ in found)
    types = sorted({kind for _, kind in found})
    if found and action_type not in types:
        return ServerCheck(server, action_type, False,
                           f"action server {server} has type {', '.join(types)} (nodes "
                           f"{', '.join(nodes)}), not {action_type} as the config says",
                           MISMATCH, nodes)
    if len(found) > 1:
        return ServerCheck(server, action_type, False,
                           duplicate_detail(server, action_type, found), DUPLICATE, nodes)
    if ready:
        return ServerCheck(server, action_type, True, nodes=nodes)
    return ServerCheck(server, action_type, False,
                       f"action server '{server}' ({action_type}) not available after "
                       f"{timeout:g} s ({rosenv.describe_environment()})", MISSING, nodes)


def wait_for_servers(node, keys: list[tuple[str, str]], servers: list, timeout: float) -> list[ServerCheck]:
    """Preflight: wait up to ``timeout`` wall seconds until every ``servers[i]`` (the clients
    of ``keys[i]``, with ``ready()``) is ready or its name is served with another type, then
    :data:`SETTLE` s more (to let a second server on a name show up), and up to
    :data:`NAMES_WAIT` s for the graph to name the nodes offering each name; then one
    :func:`server_check` per key."""
    deadline = time.monotonic() + max(0.0, timeout)
    ready = [False] * len(keys)
    settle_until: float | None = None
    while True:
        ready = [r or s.ready() for r, s in zip(ready, servers)]
        now = time.monotonic()
        settled = all(r or mistyped(node, k) for r, k in zip(ready, keys))
        if settled and settle_until is None:   # let a second server on a name show up
            settle_until = now + SETTLE
        if (settle_until is not None and now >= settle_until) or now >= deadline:
            break
        time.sleep(0.05)
    names_by = time.monotonic() + NAMES_WAIT     # to name the nodes in a problem report
    while time.monotonic() < names_by and any(
            n == UNNAMED for server, _ in keys for n, _ in offers(node, server)):
        time.sleep(0.05)
    return [server_check(node, server, action_type, ok, timeout)
            for (server, action_type), ok in zip(keys, ready)]
