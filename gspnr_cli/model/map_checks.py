"""Map checks (networkx): disconnected maps, nodes no robot can reach, nodes no robot can leave.

The map is the directed graph of its edges (a ``two_way`` edge both ways). Warnings, not
errors: a map may have a node only a node template uses, but in a team whose robots move
along the edges these are usually mistakes (a missing edge, a one-way edge meant two-way):

- *disconnected*: the map falls into several weakly connected parts;
- *dead end*: a node some edge enters and none leaves: a robot that goes there stays;
- *unreachable* (missions, when robots move along edges, i.e. an edge template is applied):
  a node no directed path leads to from any robot's start node.

Edges naming unknown nodes are errors reported by composition; they are left out here.
"""

from __future__ import annotations

from gspnr_cli.model.spec import MapFile, MissionFile

SHOW = 4  # nodes named per warning


def _some(names: list[str], n: int = SHOW) -> str:
    shown = ", ".join(f"'{x}'" for x in names[:n])
    return shown + (f", … (+{len(names) - n} more)" if len(names) > n else "")


def map_graph(spec: MapFile):
    """The map as a :class:`networkx.DiGraph` (nodes in file order, edges both ways for two_way)."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(n.name for n in spec.nodes)
    for e in spec.edges:
        if e.source in g and e.target in g:
            g.add_edge(e.source, e.target)
            if e.two_way:
                g.add_edge(e.target, e.source)
    return g


def map_warnings(spec: MapFile, starts: list[str] | None = None) -> list[str]:
    """Warnings about the map ``spec``; ``starts`` (the robots' start nodes) adds reachability."""
    import networkx as nx

    g = map_graph(spec)
    order = {n.name: i for i, n in enumerate(spec.nodes)}
    out: list[str] = []
    if g.number_of_edges() == 0:
        return out  # a map of places only: robots do not move along edges
    parts = sorted((sorted(c, key=order.get) for c in nx.weakly_connected_components(g)),
                   key=lambda c: order[c[0]])
    if len(parts) > 1:
        shown = "; ".join("{" + ", ".join(p[:SHOW]) + (", …" if len(p) > SHOW else "") + "}" for p in parts[:SHOW])
        out.append(f"the map falls into {len(parts)} disconnected parts ({shown}{'; …' if len(parts) > SHOW else ''}): "
                   f"no edge joins them")
    dead = [n for n in g if g.in_degree(n) > 0 and g.out_degree(n) == 0]
    if dead:
        out.append(f"no edge leaves map node{'s' if len(dead) > 1 else ''} {_some(dead)}: a robot that goes "
                   f"there cannot leave (make the edge two_way: true?)")
    starts = [s for s in dict.fromkeys(starts or ()) if s in g]
    if starts:
        reach = set(starts).union(*(nx.descendants(g, s) for s in starts))
        lost = [n for n in g if n not in reach]
        if lost:
            out.append(f"no robot can reach map node{'s' if len(lost) > 1 else ''} {_some(lost)}: no path of "
                       f"edges leads there from where the robots start ({_some(starts)})")
    return out


def mission_map_warnings(mission: MissionFile, spec: MapFile) -> list[str]:
    """:func:`map_warnings` for a mission: reachability from its robots' start nodes when it
    applies an edge template (its robots move along the map's edges)."""
    moves = any(mission.templates.get(r.template) is not None and mission.templates[r.template].per == "edge"
                for r in mission.apply)
    return map_warnings(spec, [r.at for r in mission.robots] if moves else None)


__all__ = ["map_graph", "map_warnings", "mission_map_warnings"]
