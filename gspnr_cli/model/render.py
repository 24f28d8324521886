"""Drawing a net as Graphviz DOT, and as SVG/PNG/PDF through the ``dot`` binary.

Visual conventions (every label sits inside its node, so Graphviz lays the names out without
overlaps even on nets of a hundred elements and more):

- places are ellipses with their name, their tokens (``●`` up to three, else ``5 ●``) and
  their rewards (``r=1/t`` while marked, ``r=-1/t/token`` per token); robot places are
  outlined in their robot class's colour, resource places in dashed grey; marked places are
  shaded;
- transitions are boxes told apart by their fill: ``action`` black (white text), ``random``
  grey with its weight (``w=``), ``timed`` white with its rate (``λ=0.1``, or ``λ=1/90`` when
  that is exact and shorter; ``servers=k`` when finite); immediate priorities other than 1
  are written ``π=``, transition rewards ``r=``;
- an arc's weight, when above 1, is written in bold beside the arc's transition end;
  inhibitor arcs are dashed and end in a circle;
- when the net's map is known, the elements whose names mention exactly one map node are
  boxed per node (the moves between nodes stay outside): the picture follows the map;
- a legend at the bottom names the robot classes by colour and the transition kinds.

The other views of ``gspnr render`` (:mod:`gspnr_cli.model.drawing`): large nets by pattern
(:mod:`gspnr_cli.model.render_grouped`), the map with robots and flows
(:mod:`gspnr_cli.model.render_map`).
"""

from __future__ import annotations

import shutil
import subprocess
from typing import Iterable

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, RESOURCE, TIMED, Net
from gspnr_cli.model.patterns import location_of

__all__ = ["BINARY_FORMATS", "FORMATS", "KIND_LEGEND", "PALETTE", "RESOURCE_COLOUR", "TEXT_FORMATS",
           "TRANSITION_STYLE", "check_format", "class_colours", "dot_program", "location_of", "render", "to_dot"]
__all__ += ["_attrs", "_legend", "_num", "_q", "_rate", "_tokens"]  # shared with render_grouped

PALETTE = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
RESOURCE_COLOUR = "#7f7f7f"
BINARY_FORMATS = ("svg", "png", "pdf")
TEXT_FORMATS = ("dot", "gv")
FORMATS = TEXT_FORMATS + BINARY_FORMATS

# drawing attributes of each transition kind: the fill tells them apart
TRANSITION_STYLE = {
    ACTION: {"shape": "box", "style": "filled", "fillcolor": "black", "color": "black", "fontcolor": "white"},
    RANDOM: {"shape": "box", "style": "filled", "fillcolor": "#c8c8c8", "color": "black", "fontcolor": "black"},
    TIMED: {"shape": "box", "style": "filled", "fillcolor": "white", "color": "black", "fontcolor": "black",
            "penwidth": "1.4"},
}
KIND_LEGEND = {ACTION: "action", RANDOM: "random (w=weight)", TIMED: "timed (λ=rate)"}


def _q(s: str) -> str:
    """A DOT string; a newline in ``s`` becomes a DOT line break."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _html(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def _num(x: float) -> str:
    return f"{x:.6g}"


def _rate(rate: float) -> str:
    """A rate as written by a modeller: ``0.1``, or ``1/90`` when that is the shorter exact form."""
    plain = _num(rate)
    mean = _num(1.0 / rate)
    if abs(1.0 / float(mean) - rate) <= 1e-9 * rate and len(mean) + 2 < len(plain):
        return "1/" + mean
    return plain


def _attrs(d: dict[str, str]) -> str:
    return ", ".join(f"{k}={_q(v)}" for k, v in d.items())


def class_colours(net: Net) -> dict[str, str]:
    """Robot class -> outline colour (classes in name order, palette order)."""
    return {c: PALETTE[i % len(PALETTE)] for i, c in enumerate(net.robot_classes)}


def _tokens(tokens: int) -> str:
    return "●" * tokens if tokens <= 3 else f"{tokens} ●"


def _legend(net: Net, colours: dict[str, str]) -> str:
    """An HTML-like graph label: robot classes by colour, resources, transition kinds."""
    cells = []
    for c, colour in colours.items():
        cells.append(f'<td border="2" color="{colour}" style="rounded">{_html(c)}</td>')
    if (net.role == RESOURCE).any():
        cells.append(f'<td border="1" color="{RESOURCE_COLOUR}" style="rounded,dashed">resource</td>')
    kinds = set(net.kind.tolist())
    for k, text in KIND_LEGEND.items():
        if k in kinds:
            st = TRANSITION_STYLE[k]
            cells.append(f'<td border="1" bgcolor="{st["fillcolor"]}"><font color="{st["fontcolor"]}">'
                         f'{_html(text)}</font></td>')
    if net.inhibit.nnz:
        cells.append("<td>--o inhibitor</td>")
    if net.place_reward.any() or net.place_reward_per_token.any() or net.transition_reward.any():
        cells.append("<td>r= reward</td>")
    return ('<<table border="0" cellborder="0" cellspacing="6" cellpadding="3"><tr>' + "".join(cells)
            + "</tr></table>>")


def to_dot(net: Net, locations: Iterable[str] | None = None, legend: bool = True) -> str:
    """The DOT text of ``net`` (deterministic: same net and locations, same text).

    ``locations``: the map's node names; elements whose names mention exactly one of them
    are drawn in a box per location.
    """
    colours = class_colours(net)
    locs = sorted(set(locations or ()))
    loc_set = frozenset(locs)
    lines = [f"digraph {_q(net.name or 'net')} {{",
             '  graph [rankdir=LR, fontname="Helvetica", fontsize=11, nodesep=0.2, ranksep=0.35,',
             '         outputorder=edgesfirst, pad=0.2];',
             '  node [fontname="Helvetica", fontsize=9, height=0.3, margin="0.06,0.03"];',
             '  edge [fontname="Helvetica", fontsize=9, arrowsize=0.6, penwidth=0.8];']
    if legend and (net.n_places or net.n_transitions):
        lines.append(f"  label={_legend(net, colours)}; labelloc=b; labeljust=c;")

    nodes: list[tuple[str | None, str]] = []  # (location, node statement)
    initial, role = net.initial.tolist(), net.role.tolist()
    pr, prt = net.place_reward.tolist(), net.place_reward_per_token.tolist()
    for i, name in enumerate(net.places):
        tokens = initial[i]
        text = [name]
        if tokens:
            text.append(_tokens(tokens))
        if pr[i]:
            text.append(f"r={_num(pr[i])}/t")
        if prt[i]:
            text.append(f"r={_num(prt[i])}/t/token")
        attrs = {"shape": "ellipse", "label": "\n".join(text)}
        if role[i] == RESOURCE:
            attrs.update(color=RESOURCE_COLOUR, style="dashed", penwidth="1.2")
        else:
            attrs.update(color=colours[net.place_class[i]], penwidth="2")
        if tokens:
            attrs["style"] = "filled,dashed" if role[i] == RESOURCE else "filled"
            attrs["fillcolor"] = "#eeeeee"
        nodes.append((location_of(name, loc_set) if loc_set else None,
                      f"{_q('p:' + name)} [{_attrs(attrs)}];"))
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority, tr = net.servers.tolist(), net.priority.tolist(), net.transition_reward.tolist()
    for j, name in enumerate(net.transitions):
        k = kind[j]
        notes = []
        if k == RANDOM:
            notes.append(f"w={_num(weight[j])}")
        if k == TIMED:
            notes.append(f"λ={_rate(rate[j])}" + (f" servers={servers[j]}" if servers[j] != INFINITE else ""))
        elif priority[j] != 1:
            notes.append(f"π={priority[j]}")
        if tr[j]:
            notes.append(f"r={_num(tr[j])}")
        attrs = dict(TRANSITION_STYLE[k])
        attrs["label"] = "\n".join([name] + ([" ".join(notes)] if notes else []))
        nodes.append((location_of(name, loc_set) if loc_set else None,
                      f"{_q('t:' + name)} [{_attrs(attrs)}];"))

    groups: dict[str | None, list[str]] = {}
    for loc, stmt in nodes:
        groups.setdefault(loc, []).append(stmt)
    for stmt in (s for loc, s in nodes if loc is None or len(groups[loc]) < 2):
        lines.append("  " + stmt)
    for n, loc in enumerate(locs):
        if len(groups.get(loc, ())) < 2:  # a box around a lone place says nothing
            continue
        lines.append(f"  subgraph {_q(f'cluster_{n}')} {{")
        lines.append(f'    label={_q(loc)}; labeljust=l; fontsize=12; style="rounded,filled"; '
                     'color="#bbbbbb"; fillcolor="#f6f6f6";')
        lines.extend("    " + s for s in groups[loc])
        lines.append("  }")

    for a in net.arcs():
        p, t = _q("p:" + a.place), _q("t:" + a.transition)
        attrs = {}
        end = "taillabel" if a.direction == "out" else "headlabel"  # the transition's end
        if a.weight > 1:  # in bold, beside the arc's transition end
            attrs.update({end: str(a.weight), "labelfontname": "Helvetica-Bold", "labelfontsize": "10",
                          "labeldistance": "1.6", "labelangle": "-35"})
        if a.direction == "in":
            stmt = f"{p} -> {t}"
        elif a.direction == "out":
            stmt = f"{t} -> {p}"
        else:
            stmt = f"{p} -> {t}"
            attrs.update(arrowhead="odot", arrowsize="1", style="dashed")
        lines.append(f"  {stmt} [{_attrs(attrs)}];" if attrs else f"  {stmt};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def check_format(fmt: str) -> str:
    """``fmt`` lower-cased, or a :class:`GspnrError` naming the formats."""
    f = fmt.lower().lstrip(".")
    if f not in FORMATS:
        raise GspnrError(f"unknown render format '{fmt}' (use dot, svg, png or pdf)")
    return f


def dot_program(fmt: str) -> str:
    """The path of Graphviz's ``dot``, or a :class:`GspnrError` saying how to get it."""
    exe = shutil.which("dot")
    if exe is None:
        raise GspnrError(f"rendering .{fmt} needs Graphviz's 'dot' program, which is not installed "
                         f"(Debian/Ubuntu: apt-get install graphviz); write a .dot file instead")
    return exe


def render(net: Net, fmt: str, locations: Iterable[str] | None = None, legend: bool = True,
           dot_text: str | None = None) -> bytes:
    """The drawing of ``net`` in ``fmt`` ('dot', 'svg', 'png' or 'pdf'); ``dot_text``: another
    drawing of it in DOT (e.g. :func:`gspnr_cli.model.render_grouped.to_dot_grouped`)."""
    fmt = check_format(fmt)
    exe = None if fmt in TEXT_FORMATS else dot_program(fmt)  # fail before the work
    if dot_text is None:
        dot_text = to_dot(net, locations, legend)
    if exe is None:
        return dot_text.encode("utf-8")
    proc = subprocess.run([exe, f"-T{fmt}"], input=dot_text.encode("utf-8"), capture_output=True,
                          timeout=600)
    if proc.returncode != 0:
        msg = proc.stderr.decode("utf-8", "replace").strip().splitlines()
        raise RuntimeError(f"dot failed: {msg[0] if msg else proc.returncode}")
    return proc.stdout
