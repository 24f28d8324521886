"""Writing a net as a GreatSPN project (``.PNPRO``), and the drawing layout every export uses.

One ``<gspn>`` page named after the net (what :mod:`gspnr_cli.io.pnpro` reads back):

- places: ``marking`` (written only when not 0), ``x``/``y`` from :func:`layout`;
- ``timed`` transitions: ``type="EXP"``, ``delay`` = the rate (exact ``repr``), ``nservers``
  always written (``Infinite`` or the number: absent would mean infinite to GreatSPN and
  Storm, and explicit is clearer);
- ``random`` transitions: ``type="IMM"`` with their ``weight`` and ``priority``;
- ``action`` transitions: ``type="IMM" weight="0"`` with their ``priority``: the GSPNR
  toolbox's convention, read back as actions, so ``import(export(net))`` has the same net_id
  once the rewards sidecar is applied (roles, classes and rewards have no place in PNPRO);
- arcs: ``kind="INPUT|OUTPUT|INHIBITOR"`` with ``mult`` (written only when not 1).

Storm (``stormpy.gspn``) reads these files; it reads ``weight="0"`` as weight 1 (it has no
actions), which is why the GSPNR toolbox's convention is documented in docs/interop.md.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, TIMED, Net

__all__ = ["pnpro_text", "layout", "check_xml_names", "number", "LAYOUT_ENGINES"]

LAYOUT_ENGINES = ("auto", "map", "dot", "grid")
CELL = 5.0  # editor units between neighbouring elements
DOT_TIMEOUT = 30.0
DOT_MAX_NODES = 4000

_XML_BAD = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def number(x: float) -> str:
    """A finite float exactly (``repr``): what every reader parses back to the same double."""
    x = float(x)
    if not math.isfinite(x):
        raise GspnrError(f"not a finite number: {x}")
    return repr(x)


def check_xml_names(net: Net, fmt: str) -> None:
    """Names with characters XML 1.0 cannot hold: one line naming the element."""
    for what, names in (("place", net.places), ("transition", net.transitions)):
        for n in names:
            if _XML_BAD.search(n):
                raise GspnrError(f"{what} '{n!r}': its name has a control character, which {fmt} (XML) cannot hold")
    if net.name and _XML_BAD.search(net.name):
        raise GspnrError(f"the net's name {net.name!r} has a control character, which {fmt} (XML) cannot hold")


# --- layout -------------------------------------------------------------------------------------

def layout(net: Net, engine: str = "auto") -> dict[str, tuple[float, float]]:
    """Drawing positions (editor units, y down) of every place and transition.

    ``auto``: from the map's node coordinates when the net was composed over a map that has
    them (``provenance["origins"]["places"][p]["bindings"]``, ``provenance["map"]["nodes"]``),
    else Graphviz ``dot -Tplain`` when installed, else a grid. All of them are deterministic.
    """
    if engine not in LAYOUT_ENGINES:
        raise GspnrError(f"unknown layout '{engine}' (use {', '.join(LAYOUT_ENGINES)})")
    if engine in ("auto", "map"):
        pos = _map_layout(net)
        if pos is not None or engine == "map":
            return pos if pos is not None else _grid_layout(net)
    if engine in ("auto", "dot"):
        pos = _dot_layout(net)
        if pos is not None:
            return pos
    return _grid_layout(net)


def _grid_layout(net: Net) -> dict[str, tuple[float, float]]:
    """Places on even rows, transitions on odd rows, in name order."""
    pos: dict[str, tuple[float, float]] = {}
    width = max(1, math.ceil(math.sqrt(max(net.n_places, net.n_transitions, 1))))
    for i, p in enumerate(net.places):
        pos[p] = (2.0 + CELL * (i % width), 2.0 + 2 * CELL * (i // width))
    for j, t in enumerate(net.transitions):
        pos[t] = (2.0 + CELL / 2 + CELL * (j % width), 2.0 + CELL + 2 * CELL * (j // width))
    return pos


def _node_xy(net: Net) -> dict[str, tuple[float, float]]:
    nodes = (net.provenance.get("map") or {}).get("nodes") or {}
    out = {}
    for n, info in nodes.items():
        if isinstance(info, dict) and isinstance(info.get("x"), (int, float)) and isinstance(info.get("y"), (int, float)):
            out[str(n)] = (float(info["x"]), float(info["y"]))
    return out


def _map_layout(net: Net) -> dict[str, tuple[float, float]] | None:
    xy = _node_xy(net)
    origins = ((net.provenance.get("origins") or {}).get("places")) or {}
    if not xy or not origins:
        return None
    anchor: dict[str, tuple[float, float]] = {}
    for p in net.places:
        b = (origins.get(p) or {}).get("bindings") or {}
        if not isinstance(b, dict):
            continue
        ends = [str(b[k]) for k in ("from", "to") if k in b] or [str(b[k]) for k in ("node",) if k in b]
        if not ends:
            ends = [str(b[k]) for k in ("1", "2") if k in b]
        pts = [xy[e] for e in ends if e in xy]
        if pts and len(pts) == len(ends):
            anchor[p] = (sum(x for x, _ in pts) / len(pts), sum(y for _, y in pts) / len(pts))
    if not anchor:
        return None
    groups: dict[tuple[float, float], list[str]] = {}
    for p, a in anchor.items():
        groups.setdefault((round(a[0], 9), round(a[1], 9)), []).append(p)
    points = sorted(groups)
    if len(points) > 2000:
        return None
    dmin = math.inf
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            d = math.dist(points[i], points[j])
            if d > 0:
                dmin = min(dmin, d)
    side = max(math.ceil(math.sqrt(len(g))) for g in groups.values())
    extent = (side + 1) * CELL
    scale = extent / dmin if math.isfinite(dmin) else 1.0
    xs = [x for x, _ in points]
    ys = [y for _, y in points]
    x0, y1 = min(xs), max(ys)
    pos: dict[str, tuple[float, float]] = {}
    for pt, members in groups.items():
        cx, cy = 2.0 + (pt[0] - x0) * scale, 2.0 + (y1 - pt[1]) * scale  # map y up, drawing y down
        members.sort()
        w = math.ceil(math.sqrt(len(members)))
        for k, p in enumerate(members):
            pos[p] = (cx + CELL * (k % w), cy + CELL * (k // w))
    # places without a map anchor: a row below everything
    bottom = max((y for _, y in pos.values()), default=0.0) + 2 * CELL
    rest = [p for p in net.places if p not in pos]
    for k, p in enumerate(rest):
        pos[p] = (2.0 + CELL * k, bottom)
    # transitions: between their places, stacked where several share a spot
    pre, post, inh = net.pre.tocsr(), net.post.tocsr(), net.inhibit.tocsr()
    taken: dict[tuple[float, float], int] = {}
    for j, t in enumerate(net.transitions):
        idx = set(pre.indices[pre.indptr[j]:pre.indptr[j + 1]].tolist()) | \
            set(post.indices[post.indptr[j]:post.indptr[j + 1]].tolist()) | \
            set(inh.indices[inh.indptr[j]:inh.indptr[j + 1]].tolist())
        pts = [pos[net.places[i]] for i in sorted(idx)]
        if pts:
            x = sum(a for a, _ in pts) / len(pts) + CELL / 2
            y = sum(b for _, b in pts) / len(pts) + CELL / 2
        else:
            x, y = 2.0, bottom + CELL
        key = (round(x, 6), round(y, 6))
        k = taken.get(key, 0)
        taken[key] = k + 1
        pos[t] = (x, y + 1.5 * k)
    return pos


def _dot_layout(net: Net) -> dict[str, tuple[float, float]] | None:
    exe = shutil.which("dot")
    if exe is None or net.n_places + net.n_transitions > DOT_MAX_NODES or net.n_places + net.n_transitions == 0:
        return None
    names = list(net.places) + list(net.transitions)
    lines = ["digraph g {", "rankdir=LR;", "node [fixedsize=true, width=0.5, height=0.5, label=\"\"];"]
    for i in range(net.n_places):
        lines.append(f"n{i} [shape=circle];")
    for j in range(net.n_transitions):
        lines.append(f"n{net.n_places + j} [shape=box, width=0.2];")
    P = net.n_places
    for a in net.arcs():
        p, t = net.place_index[a.place], P + net.transition_index[a.transition]
        lines.append(f"n{t} -> n{p};" if a.direction == "out" else f"n{p} -> n{t};")
    lines.append("}")
    try:
        res = subprocess.run([exe, "-Tplain"], input="\n".join(lines), capture_output=True, text=True,
                             timeout=DOT_TIMEOUT, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    if res.returncode != 0:
        return None
    raw: dict[int, tuple[float, float]] = {}
    height = 0.0
    for line in res.stdout.splitlines():
        parts = line.split()
        if parts and parts[0] == "graph" and len(parts) >= 4:
            height = float(parts[3])
        elif parts and parts[0] == "node" and len(parts) >= 4 and parts[1].startswith("n"):
            try:
                raw[int(parts[1][1:])] = (float(parts[2]), float(parts[3]))
            except ValueError:
                return None
    if len(raw) != len(names):
        return None
    scale = 4.0  # inches -> editor units
    return {names[i]: (round(2.0 + x * scale, 4), round(2.0 + (height - y) * scale, 4)) for i, (x, y) in raw.items()}


# --- PNPRO --------------------------------------------------------------------------------------

def _coord(v: float) -> str:
    return repr(round(float(v), 4))


def pnpro_text(net: Net, positions: dict[str, tuple[float, float]] | None = None,
               comment: str | None = None) -> str:
    """The net as a GreatSPN project with one page (module doc)."""
    check_xml_names(net, "PNPRO")
    pos = positions if positions is not None else layout(net)
    name = net.name or "net"
    project = ET.Element("project", {"name": name, "version": "121"})
    page = ET.SubElement(project, "gspn", {"name": name})
    nodes = ET.SubElement(page, "nodes")
    initial = net.initial.tolist()
    for i, p in enumerate(net.places):
        attrs = {}
        if initial[i]:
            attrs["marking"] = str(int(initial[i]))
        attrs["name"] = p
        x, y = pos[p]
        attrs.update(x=_coord(x), y=_coord(y))
        ET.SubElement(nodes, "place", attrs)
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority = net.servers.tolist(), net.priority.tolist()
    for j, t in enumerate(net.transitions):
        x, y = pos[t]
        if kind[j] == TIMED:
            attrs = {"delay": number(rate[j]), "name": t,
                     "nservers": "Infinite" if servers[j] == INFINITE else str(int(servers[j])), "type": "EXP"}
        else:
            w = "0" if kind[j] == ACTION else number(weight[j])
            attrs = {"name": t, "priority": str(int(priority[j])), "type": "IMM", "weight": w}
            assert kind[j] in (ACTION, RANDOM)
        attrs.update(x=_coord(x), y=_coord(y))
        ET.SubElement(nodes, "transition", attrs)
    edges = ET.SubElement(page, "edges")
    kinds = {"in": "INPUT", "out": "OUTPUT", "inhibitor": "INHIBITOR"}
    for a in net.arcs():
        head, tail = (a.place, a.transition) if a.direction == "out" else (a.transition, a.place)
        attrs = {"head": head, "kind": kinds[a.direction]}
        if a.weight != 1:
            attrs["mult"] = str(int(a.weight))
        attrs["tail"] = tail
        ET.SubElement(edges, "arc", attrs)
    ET.indent(project, space="  ")
    body = ET.tostring(project, encoding="unicode")
    head = '<?xml version="1.0" encoding="UTF-8" standalone="no"?>\n'
    if comment:
        head += f"<!-- {_comment(comment)} -->\n"
    return head + body + "\n"


def _comment(text: str) -> str:
    return text.replace("--", "- -")
