"""The map view of a net (``gspnr render --view map``): the map's nodes where they are, the robots
where they start, and the flows of robots between nodes.

:func:`map_layout` computes what is drawn (pure data, what the tests check); :func:`map_figure`
draws it with matplotlib (Agg; PNG, SVG and PDF without timestamps: the same net gives the same
bytes).

- Nodes sit at their map coordinates (``x``, ``y``: the net's ``provenance["map"]`` or the map
  file). When no node has coordinates, networkx's Kamada-Kawai layout places them (graph
  distances kept: a grid stays a grid); when only some have, a seeded spring layout places the
  others around them, which stay fixed. A node's circle is as wide as its name.
- A *flow* is a robot place between two nodes (its template values give ``from`` and ``to``, or
  its name mentions two map nodes, in that order): an arrow ``from -> to`` per robot class,
  labelled with the mean travel time (``1/rate`` of the timed transitions leaving the place;
  a range when they differ).
- Robots at start: the initial tokens of robot places at one node (by name or template values),
  per class.
- Tasks: per node (the node of the transition's robot input places, else of its name), the
  patterns of its rewarded transitions (a move's own name: ``GoL1-L3``, not ``Go<from>-<to>``)
  and their rewards (up to :data:`MAX_TASKS` lines); the tasks that every node with tasks has
  (``shared_tasks``) are said once, in the legend, instead of under each of those nodes.
- Travel times: when every flow has one and the same mean, it is said once in the legend
  instead of on every arrow.
"""

from __future__ import annotations

import io
from typing import Any, Mapping, Optional

from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.model.net import RESOURCE, TIMED, Net
from gspnr_cli.model.patterns import _words, place_node, transition_key, transition_node

__all__ = ["map_layout", "map_figure", "map_bytes", "node_radius", "one_travel_time", "MAP_FORMATS", "MAX_TASKS"]

MAP_FORMATS = ("png", "svg", "pdf")
MAX_TASKS = 3
PALETTE = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


def _origins(net: Net) -> Mapping[str, Any]:
    return ((net.provenance or {}).get("origins") or {}).get("places") or {}


def _two_nodes(name: str, nodes: frozenset[str]) -> Optional[tuple[str, str]]:
    """The two distinct map nodes a name mentions as words, in order (``GoL1-L3``: L1, L3)."""
    cuts = _words(name)
    hits = sorted(((i, j) for a, i in enumerate(cuts) for j in cuts[a + 1:] if name[i:j] in nodes),
                  key=lambda h: (h[0], -h[1]))
    found, pos = [], 0
    for i, j in hits:
        if i >= pos:
            found.append(name[i:j])
            pos = j
    return (found[0], found[1]) if len(found) == 2 and found[0] != found[1] else None


def _place_move(net: Net, p: int, nodes: frozenset[str]) -> Optional[tuple[str, str]]:
    name = net.places[p]
    b = (_origins(net).get(name) or {}).get("bindings") or {}
    if b.get("from") in nodes and b.get("to") in nodes and b["from"] != b["to"]:
        return b["from"], b["to"]
    return _two_nodes(name, nodes)


def _spring(names: list[str], xy: dict[str, tuple[float, float]], edges: dict[tuple[str, str], float]):
    """``(positions of every node, the layout's name)``: those in ``xy`` fixed, the others by
    networkx (Kamada-Kawai when none is fixed and the graph is connected: the distance between
    two nodes follows the shortest mean travel time between them, ``edges``' values; else a
    seeded spring layout)."""
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(names)
    for (a, b), length in edges.items():
        g.add_edge(a, b, length=min(length, g.edges[a, b]["length"]) if g.has_edge(a, b) else length)
    fixed = [n for n in names if n in xy]
    if not fixed and len(names) > 2 and nx.is_connected(g):
        how, pos = "Kamada-Kawai", nx.kamada_kawai_layout(g, pos=nx.circular_layout(g), weight="length")
    else:
        how, pos = "spring", nx.spring_layout(g, pos=dict(xy) if fixed else None, fixed=fixed or None, seed=0)
    return {n: (float(pos[n][0]), float(pos[n][1])) for n in names}, how


def _shared_tasks(tasks: dict[str, list[tuple[str, float]]], names: list[str]) -> tuple[list, list[str]]:
    """``(tasks, nodes)``: the tasks every node with tasks has, when there are two such nodes or
    more (in the first one's order), and those nodes (in map order); else ``([], [])``."""
    at = [n for n in names if tasks.get(n)]
    if len(at) < 2:
        return [], []
    common = set.intersection(*(set(tasks[n]) for n in at))
    return [t for t in tasks[at[0]] if t in common], (at if common else [])


def map_layout(net: Net, map_nodes: Optional[Mapping[str, Mapping[str, Any]]] = None) -> dict[str, Any]:
    """What :func:`map_figure` draws.

    ``map_nodes``: node name -> ``{x, y, tags}`` (default: the net's ``provenance["map"]["nodes"]``).
    Returns ``nodes`` (name -> ``(x, y)``), ``placed`` (the nodes without coordinates, laid
    out by networkx), ``layout`` (how: ``"Kamada-Kawai"``, ``"spring"``, or None when every node
    has coordinates), ``tags`` (name -> tags), ``flows`` (``(from, to, class)`` -> ``{places,
    mean}``: the travel places and their mean time(s), ``(lo, hi)``), ``robots`` (node ->
    class -> tokens at start), ``tasks`` (node -> ``[(pattern, reward)]``), ``shared_tasks``
    (the tasks every node with tasks has, when two nodes or more have tasks) and ``shared_at``
    (those nodes), ``classes`` (robot classes, sorted). A net without a map is a
    :class:`GspnrError`.
    """
    if map_nodes is None:
        map_nodes = ((net.provenance or {}).get("map") or {}).get("nodes") or {}
    if not map_nodes:
        raise ParameterError("the map view needs the net's map: compose it from a mission, or give {} FILE", "map")
    names = list(map_nodes)
    nodes = frozenset(names)
    xy = {n: (float(v["x"]), float(v["y"])) for n, v in map_nodes.items()
          if isinstance(v, Mapping) and v.get("x") is not None and v.get("y") is not None}
    flows: dict[tuple[str, str, str], dict[str, Any]] = {}
    robots: dict[str, dict[str, int]] = {}
    kind, rate, initial, role = net.kind.tolist(), net.rate.tolist(), net.initial.tolist(), net.role.tolist()
    consumers = net.pre.tocsc()  # T x P, by column: the transitions consuming each place
    for p, name in enumerate(net.places):
        if role[p] == RESOURCE:
            continue
        cls = net.place_class[p]
        move = _place_move(net, p, nodes)
        if move is not None:
            f = flows.setdefault((move[0], move[1], cls), {"places": [], "times": []})
            f["places"].append(name)
            f["times"] += [1.0 / rate[t] for t in consumers[:, p].indices.tolist() if kind[t] == TIMED and rate[t] > 0]
            continue
        if initial[p]:
            at = place_node(net, p, nodes)
            if at is not None:
                robots.setdefault(at, {})
                robots[at][cls] = robots[at].get(cls, 0) + int(initial[p])
    for f in flows.values():
        times = f.pop("times")
        f["mean"] = (min(times), max(times)) if times else None
    tasks: dict[str, list[tuple[str, float]]] = {}
    tr = net.transition_reward.tolist()
    for t in range(net.n_transitions):
        if not tr[t]:
            continue
        at = transition_node(net, t, nodes, moves_at_start=True)
        if at in nodes:
            pat = transition_key(net, t, "pattern", nodes)
            pat = net.transitions[t] if "<to>" in pat else pat  # a move's reward: which move
            if (pat, tr[t]) not in tasks.setdefault(at, []):
                tasks[at].append((pat, tr[t]))
    missing = [n for n in names if n not in xy]
    lengths: dict[tuple[str, str], float] = {}
    for (a, b, _), f in sorted(flows.items()):  # the shortest mean time of any class, else 1
        t = f["mean"][0] if f["mean"] and f["mean"][0] > 0 else 1.0
        lengths[(a, b)] = min(t, lengths.get((a, b), t))
    pos, how = (xy, None) if not missing else _spring(names, xy, lengths)
    return {"nodes": {n: pos[n] for n in names}, "placed": missing, "layout": how,
            "tags": {n: list((map_nodes[n] or {}).get("tags") or []) for n in names},
            "flows": dict(sorted(flows.items())), "robots": robots, "tasks": tasks,
            **dict(zip(("shared_tasks", "shared_at"), _shared_tasks(tasks, names))),
            "classes": sorted({c for _, _, c in flows} | {c for r in robots.values() for c in r})}


def _num(x: float) -> str:
    return f"{x:.3g}"


def _task_text(pattern: str, value: float) -> str:
    return f"{pattern}: {'+' if value > 0 else ''}{_num(value)}"


def node_radius(name: str) -> float:
    """The radius (points) of a node's circle: 18, or wider for a long name (9 pt bold: about
    6 points a character, and a margin)."""
    return max(18.0, 3.0 * len(name) + 6.0)


def one_travel_time(lay: dict[str, Any]) -> Optional[float]:
    """The mean travel time of every flow when they all have one and the same, else None."""
    means = {f["mean"] for f in lay["flows"].values()}
    if len(means) != 1 or None in means:
        return None
    lo, hi = next(iter(means))
    return lo if lo == hi else None


def _draw_node(ax, lay: dict[str, Any], n: str, radius: float, colour: dict[str, str]) -> None:
    """Node ``n``'s circle and name; under it its tags and its own tasks (not the shared ones);
    beside it the robots that start there."""
    x, y = lay["nodes"][n]
    ax.scatter([x], [y], s=(2 * radius) ** 2, color="#f2f2f2", edgecolors="#555555", linewidths=1.2, zorder=3)
    ax.text(x, y, n, fontsize=9, fontweight="bold", ha="center", va="center", zorder=5)
    below = [", ".join(lay["tags"][n])] if lay["tags"][n] else []
    tasks = [t for t in lay["tasks"].get(n, []) if t not in set(lay["shared_tasks"])]
    below += [_task_text(pat, v) for pat, v in tasks[:MAX_TASKS]]
    if len(tasks) > MAX_TASKS:
        below.append(f"(+{len(tasks) - MAX_TASKS} more)")
    if below:  # just under the circle, whatever the map's scale
        ax.annotate("\n".join(below), (x, y), xytext=(0, -radius - 2), textcoords="offset points",
                    fontsize=7, ha="center", va="top", color="#333333", zorder=5,
                    bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.5, "alpha": 0.85})
    for i, (cls, count) in enumerate(sorted(lay["robots"].get(n, {}).items())):
        ax.annotate(f"■ {cls} ×{count}" if count > 1 else f"■ {cls}", (x, y),
                    xytext=(0.75 * radius, 0.75 * radius + 11 * i), textcoords="offset points",
                    fontsize=8, color=colour.get(cls, "black"), ha="left", va="bottom", zorder=5)


def _legend_handles(lay: dict[str, Any], colour: dict[str, str], one_time: Optional[float]) -> list:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=colour[c], linewidth=1.6, label=f"{c}: travel") for c in lay["classes"]]
    handles.append(Line2D([], [], linestyle="none", marker="s", color="black", label="robots at start"))
    handles.append(Line2D([], [], linestyle="none", label="numbers: mean travel time" if one_time is None else
                          f"every move: mean travel time {_num(one_time)}"))
    if lay["shared_tasks"]:
        at = lay["shared_at"]
        where = "every node" if len(at) == len(lay["nodes"]) else ", ".join(at) if len(at) <= 6 else f"{len(at)} nodes"
        handles.append(Line2D([], [], linestyle="none", label=f"at {where}: " + ", ".join(
            _task_text(pat, v) for pat, v in lay["shared_tasks"])))
    return handles


def map_figure(net: Net, map_nodes: Optional[Mapping[str, Mapping[str, Any]]] = None):
    """The map view as a matplotlib ``Figure`` (Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    lay = map_layout(net, map_nodes)
    pos = lay["nodes"]
    colour = {c: PALETTE[i % len(PALETTE)] for i, c in enumerate(lay["classes"])}
    xs = [x for x, _ in pos.values()]
    ys = [y for _, y in pos.values()]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 1e-9)
    fig = Figure(figsize=(9.0, 7.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    ax.axis("off")
    radius = {n: node_radius(n) for n in pos}
    one_time = one_travel_time(lay)  # every flow the same single mean: said once in the legend
    _draw_flows(ax, lay, pos, colour, radius, labels=one_time is None)
    for n in pos:
        _draw_node(ax, lay, n, radius[n], colour)
    pad = 0.18 * span
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(ys) - pad, max(ys) + pad)
    ax.legend(handles=_legend_handles(lay, colour, one_time), loc="upper left", bbox_to_anchor=(1.0, 1.0),
              fontsize=8, frameon=False)
    title = f"{net.name or 'net'}: map view ({len(pos)} nodes"
    title += (f"; {len(lay['placed'])} without coordinates placed by a {lay['layout']} layout)" if lay["placed"]
              else ")")
    ax.set_title(title, fontsize=10)
    return fig


def _span_text(t: Optional[tuple[float, float]]) -> str:
    if t is None:
        return ""
    return _num(t[0]) if t[0] == t[1] else f"{_num(t[0])}..{_num(t[1])}"


def _draw_flows(ax, lay: dict[str, Any], pos: dict[str, tuple[float, float]], colour: dict[str, str],
                radius: dict[str, float], labels: bool = True) -> None:
    """One arrow per pair of nodes and class (double-headed when robots go both ways), the classes
    side by side, from circle edge to circle edge; with ``labels``, one label of mean times per
    pair when the classes and ways agree."""
    from matplotlib.patches import FancyArrowPatch

    classes = lay["classes"]
    pairs: dict[tuple[str, str], dict[str, list]] = {}
    for (a, b, cls), f in lay["flows"].items():
        key = (a, b) if a <= b else (b, a)
        pairs.setdefault(key, {}).setdefault(cls, []).append((a, b, f["mean"]))
    for (a, b), by_cls in pairs.items():
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ordered = sorted(by_cls, key=classes.index)
        texts = []
        for k, cls in enumerate(ordered):
            ways = by_cls[cls]
            rad = 0.0 if len(ordered) == 1 else 0.12 * (k - (len(ordered) - 1) / 2)
            start, end = (pos[ways[0][0]], pos[ways[0][1]])
            style = "<|-|>" if len(ways) == 2 else "-|>"
            ax.add_patch(FancyArrowPatch(start, end, connectionstyle=f"arc3,rad={rad}", arrowstyle=style,
                                         mutation_scale=11, color=colour[cls], linewidth=1.5,
                                         shrinkA=radius[ways[0][0]] - 3, shrinkB=radius[ways[0][1]] - 3,
                                         alpha=0.9, zorder=2))
            texts.append((cls, " / ".join(dict.fromkeys(_span_text(m) for _, _, m in ways if m is not None))))
        distinct = dict.fromkeys(t for _, t in texts if t)
        if not labels or not distinct:
            continue
        text = next(iter(distinct)) if len(distinct) == 1 else "\n".join(f"{c}: {t}" for c, t in texts if t)
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, text, fontsize=7, color="#333333", ha="center", va="center",
                zorder=4, bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.8, "alpha": 0.85})


def map_bytes(net: Net, fmt: str, map_nodes: Optional[Mapping[str, Mapping[str, Any]]] = None) -> bytes:
    """The map view in ``fmt`` (png, svg or pdf), without timestamps."""
    import matplotlib

    if fmt not in MAP_FORMATS:
        raise GspnrError(f"the map view is drawn as png, svg or pdf, not {fmt}")
    meta = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
            "pdf": {"CreationDate": None, "Creator": None, "Producer": None}}[fmt]
    with matplotlib.rc_context({"svg.hashsalt": "gspnr", "svg.fonttype": "none"}):
        fig = map_figure(net, map_nodes)
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=100, bbox_inches="tight", metadata=meta)
    return buf.getvalue()
