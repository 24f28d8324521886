"""Where an ``apply:`` rule instantiates its template: once, at chosen nodes (by name, tag or
all), or along chosen edges (``A->B`` or ``[A, B]``, or all) with the edge's rate 1/duration."""

from __future__ import annotations

from typing import Iterator

from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.map_graph import MapEdge
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net_builder import NetBuilder
from gspnr_cli.model.spec import ApplySpec, TemplateSpec

__all__ = ["targets"]


def targets(rule: ApplySpec, template: TemplateSpec, rloc: Loc, nodes: dict[str, int],
             edges: dict[tuple[str, str], MapEdge], node_tags: dict[str, set[str]], source: Source,
             builder: NetBuilder) -> Iterator[tuple[dict[str, str], float | None, Loc]]:
    """Placeholder values (and edge rate) of each place an apply rule instantiates at."""
    if template.per == "once":
        if rule.nodes is not None or rule.edges is not None or rule.tags is not None:
            key = "nodes" if rule.nodes is not None else "edges" if rule.edges is not None else "tags"
            builder.fail(source.error(rloc + (key,), f"template '{rule.template}' is 'per: once': "
                                      f"it takes no nodes, edges or tags"))
            return
        yield {}, None, rloc
        return
    if template.per == "node":
        if rule.edges is not None:
            builder.fail(source.error(rloc + ("edges",), f"template '{rule.template}' is a node "
                                      f"template (per: node): apply it to nodes, not edges"))
            return
        if rule.tags is not None:
            chosen = [n for n in nodes if node_tags.get(n, set()) & set(rule.tags)]
            if not chosen:
                tags = sorted(set().union(*node_tags.values())) if node_tags else []
                builder.fail(source.error(rloc + ("tags",), f"no map node has tag(s) {', '.join(rule.tags)}"
                                          f"{did_you_mean(rule.tags[0], tags) if len(rule.tags) == 1 else ''}"))
        elif rule.nodes is None or rule.nodes == "all":
            chosen = list(nodes)
        else:
            chosen = []
            for k, n in enumerate(rule.nodes):
                if n not in nodes:
                    builder.fail(source.error(rloc + ("nodes", k), f"unknown node '{n}' in apply rule "
                                              f"of template '{rule.template}'{did_you_mean(n, nodes)}"))
                else:
                    chosen.append(n)
        for n in chosen:
            yield {"node": n, "1": n}, None, rloc
        return
    # edge template
    if rule.nodes is not None or rule.tags is not None:
        key = "nodes" if rule.nodes is not None else "tags"
        builder.fail(source.error(rloc + (key,), f"template '{rule.template}' is an edge template "
                                  f"(per: edge): apply it to edges, not {key}"))
        return
    if rule.edges is None or rule.edges == "all":
        chosen_edges = list(edges.values())
    else:
        chosen_edges = []
        for k, e in enumerate(rule.edges):
            pair = _edge_pair(e)
            if pair is None:
                shown = "[" + ", ".join(map(str, e)) + "]" if isinstance(e, list) else f"'{e}'"
                builder.fail(source.error(rloc + ("edges", k), f"edge {shown}: write 'A->B' or [A, B]"))
            elif pair not in edges:
                known = [f"{a}->{b}" for a, b in edges]
                builder.fail(source.error(rloc + ("edges", k), f"unknown edge {pair[0]}->{pair[1]} "
                                          f"(not in the map){did_you_mean(f'{pair[0]}->{pair[1]}', known)}"))
            else:
                chosen_edges.append(edges[pair])
    for e in chosen_edges:
        rate = 1.0 / e.duration if e.duration is not None else None
        yield {"from": e.source, "to": e.target, "1": e.source, "2": e.target}, rate, rloc


def _edge_pair(e) -> tuple[str, str] | None:
    if isinstance(e, list):
        return (e[0], e[1]) if len(e) == 2 else None
    for sep in ("->", "→"):
        if sep in e:
            a, b = e.split(sep, 1)
            return a.strip(), b.strip()
    return None

