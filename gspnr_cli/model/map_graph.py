"""A map's nodes and directed edges, checked: nodes listed twice, edges naming unknown nodes,
edges listed twice (a ``two_way`` edge is both directions)."""

from __future__ import annotations

from dataclasses import dataclass

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net_builder import MAX_ERRORS
from gspnr_cli.model.spec import MapFile

__all__ = ["MapEdge", "map_edges", "node_attributes"]


@dataclass(frozen=True)
class MapEdge:
    """One direction of a map edge: its ends, its duration (``None``: not given) and where it
    was written."""

    source: str
    target: str
    duration: float | None
    loc: Loc


def map_edges(spec: MapFile, source: Source) -> tuple[dict[str, int], dict[tuple[str, str], MapEdge]]:
    """Nodes (name -> index in file) and directed edges of a map, checked."""
    errors: list[GspnrError] = []
    nodes: dict[str, int] = {}
    for i, n in enumerate(spec.nodes):
        if n.name in nodes:
            errors.append(source.error(("nodes", i), f"node '{n.name}' listed twice"))
        nodes.setdefault(n.name, i)
    edges: dict[tuple[str, str], MapEdge] = {}
    for i, e in enumerate(spec.edges):
        loc = ("edges", i)
        for end, key in ((e.source, "from"), (e.target, "to")):
            if end not in nodes:
                errors.append(source.error(loc + (key,), f"edge {e.source}->{e.target}: unknown node "
                                                         f"'{end}'{did_you_mean(end, nodes)}"))
        pairs = [(e.source, e.target)] + ([(e.target, e.source)] if e.two_way else [])
        for a, b in pairs:
            if (a, b) in edges:
                errors.append(source.error(loc, f"edge {a}->{b} listed twice"))
            edges[(a, b)] = MapEdge(a, b, e.duration, loc)
    if errors:
        raise GspnrErrors(errors[:MAX_ERRORS])
    return nodes, edges


def node_attributes(node) -> dict:
    """A map node's attributes kept in the net's provenance: coordinates (when given) and tags."""
    out: dict = {"tags": sorted(node.tags)}
    for k in ("x", "y"):
        v = getattr(node, k, None)
        if v is not None:
            out[k] = v
    return out

