"""What an element of a composed net stands for: its template, its pattern and its map node.

A mission's net records where each place came from (``provenance["origins"]["places"]``: the
template, the name pattern, the placeholder values); transitions are not recorded, and get the
origin most of their places share (:func:`transition_origin`). From these:

- :func:`name_pattern`: a name with its placeholder values put back (``FinishedInspect_P1_High``
  -> ``FinishedInspect_<node>_<battery>``), word-aligned (``P1`` is not a word of ``P10``);
- :func:`location_of`: the one map node a name mentions; :func:`place_node` /
  :func:`transition_node`: the map node where a place's tokens are, where a transition happens;
- :func:`transition_key` / :func:`place_key`: an element's group under a grouping
  (:data:`GROUPINGS`: ``pattern``, ``template``, ``node``, ``transition``), for the plots of
  ``gspnr simulate`` and the grouped drawing of ``gspnr render``.
"""

from __future__ import annotations

import re
from typing import Any, Collection

__all__ = ["GROUPINGS", "BETWEEN", "location_of", "name_pattern", "node_pattern", "transition_origin",
           "transition_key", "place_key", "place_node", "transition_node", "map_nodes"]

GROUPINGS = ("pattern", "template", "node", "transition")
BETWEEN = "between nodes"


def _char_class(ch: str) -> int:
    return 0 if ch.isdigit() else 1 if ch.islower() else 2 if ch.isupper() else 3


def _boundary(a: str, b: str) -> bool:
    """Whether a word of a name may end between characters ``a`` and ``b`` (and the next begin).

    Words are separated by non-alphanumerics, by a change to upper case (``GoL1``), and by
    letter/digit changes other than digit-then-lower-case: ``P1`` is not a word of ``P10``
    nor of ``P1a``, nor ``Hall`` of ``Hallway``.
    """
    if not (a.isalnum() and b.isalnum()):
        return True
    ca, cb = _char_class(a), _char_class(b)
    return not (ca == cb or (ca in (0, 2) and cb == 1))


def location_of(name: str, locations: Collection[str]) -> str | None:
    """The one map location an element's name mentions as a word, or None (none, or several:
    an element of a move between locations). Longer locations win (``L10`` over ``L1``)."""
    cuts = [0] + [i for i in range(1, len(name)) if _boundary(name[i - 1], name[i])] + [len(name)]
    hits = [(i, j) for a, i in enumerate(cuts) for j in cuts[a + 1:] if name[i:j] in locations]
    if not hits:
        return None
    found: set[str] = set()
    taken: list[tuple[int, int]] = []
    for i, j in sorted(hits, key=lambda h: (h[0] - h[1], name[h[0]:h[1]], h[0])):  # longest first
        if not any(a < j and i < b for a, b in taken):
            found.add(name[i:j])
            taken.append((i, j))
    return found.pop() if len(found) == 1 else None


_BARE = re.compile(r"<[A-Za-z_][A-Za-z0-9_]*>")


def transition_origin(net, t: int) -> dict[str, Any] | None:
    """The template origin of transition ``t`` (``provenance["origins"]["places"]``): the
    template most of its places (inputs, then outputs) come from, leaving out places whose
    pattern is a bare placeholder (a map node's place, ``<from>``, is shared by templates), with
    the bindings of those places (the most specific first): ``GoL1-L3`` gets ``{from: L1, to: L3}``."""
    origins = ((net.provenance or {}).get("origins") or {}).get("places") or {}
    if not origins:
        return None
    found = [o for p in [*net.pre[t].indices.tolist(), *net.post[t].indices.tolist()]
             if (o := origins.get(net.places[int(p)]))]
    specific = [o for o in found if not _BARE.fullmatch(str(o.get("pattern", "")))] or found
    if not specific:
        return None
    votes: dict[str, int] = {}
    for o in specific:
        votes[o.get("template")] = votes.get(o.get("template"), 0) + 1
    template = max(votes, key=lambda k: votes[k])  # ties: the first seen
    bindings: dict[str, str] = {}
    for o in sorted((o for o in specific if o.get("template") == template),
                    key=lambda o: -len(o.get("bindings") or {})):
        for k, v in (o.get("bindings") or {}).items():
            bindings.setdefault(k, v)
    return {"template": template, "bindings": bindings}


def _words(name: str) -> list[int]:
    return [0] + [i for i in range(1, len(name)) if _boundary(name[i - 1], name[i])] + [len(name)]


def name_pattern(name: str, bindings: dict[str, str]) -> str:
    """``name`` with each word-aligned occurrence of a binding's value replaced by ``<key>``
    (longer values first): ``FinishedInspect_P1_High`` with ``{node: P1, battery: High}`` ->
    ``FinishedInspect_<node>_<battery>``."""
    if not bindings:
        return name
    cuts = _words(name)
    out, i = [], 0
    by_len = sorted(bindings.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    while i < len(name):
        for key, value in by_len:
            j = i + len(value)
            if value and name.startswith(value, i) and i in cuts and j in cuts:
                out.append(f"<{key}>")
                i = j
                break
        else:
            out.append(name[i])
            i += 1
    return "".join(out)


def map_nodes(net) -> list[str]:
    nodes = ((net.provenance or {}).get("map") or {}).get("nodes") or {}
    return list(nodes)


def transition_key(net, t: int, how: str, nodes: frozenset[str]) -> str:
    """The group of transition ``t`` under grouping ``how`` (one of :data:`GROUPINGS`)."""
    name = net.transitions[t]
    o = transition_origin(net, t)
    if how == "transition":
        return name
    if how == "template":
        return str(o["template"]) if o else name
    if how == "node":
        return (transition_node(net, t, nodes) if nodes else None) or BETWEEN
    # pattern
    if o:
        return name_pattern(name, _at_node(name, dict(o.get("bindings") or {}), nodes))
    return node_pattern(name, nodes) if nodes else name


def place_node(net, p: int, nodes: frozenset[str]) -> str | None:
    """The map node place ``p`` belongs to: the one its name mentions, else the one its origin's
    placeholders name (``node``, or ``from`` and ``to`` when equal); None between nodes."""
    name = net.places[p]
    loc = location_of(name, nodes)
    if loc is not None:
        return loc
    o = (((net.provenance or {}).get("origins") or {}).get("places") or {}).get(name) or {}
    b = o.get("bindings") or {}
    ends = [b[k] for k in ("node", "from", "to") if b.get(k) in nodes]
    return ends[0] if len(set(ends)) == 1 else None


def transition_node(net, t: int, nodes: frozenset[str], *, moves_at_start: bool = False) -> str | None:
    """Where transition ``t`` happens: the one map node of its robot input places (a cooperative
    ``Upload`` taking the rover at Base happens at Base, whatever resources of other nodes it
    refills), else the node its name mentions, else its template origin's ``node`` (or ``from``
    of an origin without ``to``). A move between nodes (a name mentioning two nodes, an origin
    whose ``from`` and ``to`` differ) gives None, or with ``moves_at_start`` the node its robots
    set off from (the map view shows a move's reward there)."""
    from gspnr_cli.model.net import RESOURCE

    name, o = net.transitions[t], transition_origin(net, t)
    b = (o or {}).get("bindings") or {}
    move = _mentions_two(name, nodes) or (b.get("from") in nodes and b.get("to") in nodes and b["from"] != b["to"])
    if move and not moves_at_start:
        return None
    robot_in = [int(p) for p in net.pre[t].indices.tolist() if net.role[int(p)] != RESOURCE]
    at = {place_node(net, p, nodes) for p in robot_in}
    if len(at) == 1 and None not in at:
        return at.pop()
    loc = location_of(name, nodes)
    if loc is None and o:
        loc = b.get("node") or (None if "to" in b else b.get("from"))
    return loc


def _mentions_two(name: str, nodes: frozenset[str]) -> bool:
    """Whether ``name`` mentions two different map nodes as words (``GoL1-L3``)."""
    cuts = _words(name)
    return len({name[i:j] for a, i in enumerate(cuts) for j in cuts[a + 1:] if name[i:j] in nodes}) >= 2


def node_pattern(name: str, nodes: frozenset[str]) -> str:
    """``name`` with each map node it mentions as a word replaced by ``<node>``."""
    cuts = _words(name)
    hits = sorted(((i, j) for a, i in enumerate(cuts) for j in cuts[a + 1:] if name[i:j] in nodes),
                  key=lambda h: (h[0], -h[1]))
    out, pos = [], 0
    for i, j in hits:
        if i >= pos:
            out.append(name[pos:i] + "<node>")
            pos = j
    return "".join(out) + name[pos:]


def place_key(net, p: int, how: str, nodes: frozenset[str]) -> str:
    """The group of place ``p`` under grouping ``how``: its origin's pattern (``pattern``) or
    template (``template``), the map node its name mentions (``node``), else its name (or, for
    ``pattern`` without an origin, its name with map nodes as ``<node>``)."""
    name = net.places[p]
    o = (((net.provenance or {}).get("origins") or {}).get("places") or {}).get(name)
    if how == "template":
        return str(o["template"]) if o else name
    if how == "node":
        return location_of(name, nodes) or BETWEEN if nodes else name
    if how == "pattern":
        if o:
            return name_pattern(name, _at_node(name, dict(o.get("bindings") or {}), nodes))
        return node_pattern(name, nodes) if nodes else name
    return name


def _at_node(name: str, bindings: dict[str, str], nodes: frozenset[str]) -> dict[str, str]:
    """``bindings`` with a ``from``/``to`` key renamed ``node`` when ``name`` mentions that one
    map node only: the same pattern, ``<node>_Charger``, whichever end of a move created the place."""
    if not nodes or "node" in bindings:
        return bindings
    loc = location_of(name, nodes)
    return {("node" if k in ("from", "to") and v == loc else k): v for k, v in bindings.items()}
