"""Drawing a net as Graphviz DOT, and as SVG/PNG/PDF through the ``dot`` binary.

Visual conventions (GreatSPN-like): places are circles with their token count (resource
places dashed, robot classes coloured); ``action`` transitions are filled black bars,
``random`` transitions hollow bars labelled with their weight, ``timed`` transitions white
boxes labelled with their rate (and servers when finite); inhibitor arcs end in a circle; arc
weights above 1 are written on the arc; rewards are shown as ``r=`` labels.
"""

from __future__ import annotations

import shutil
import subprocess

from gspnr_cli.errors import GspnrError
from gspnr_cli.net import ACTION, INFINITE, RANDOM, RESOURCE, TIMED, Net

PALETTE = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
BINARY_FORMATS = ("svg", "png", "pdf")


def _q(s: str) -> str:
    """A DOT string; a newline in ``s`` becomes a DOT line break."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _num(x: float) -> str:
    return f"{x:.6g}"


def to_dot(net: Net) -> str:
    """The DOT text of ``net`` (deterministic: same net, same text)."""
    colours = {c: PALETTE[i % len(PALETTE)] for i, c in enumerate(net.robot_classes)}
    lines = [f"digraph {_q(net.name or 'net')} {{",
             "  rankdir=LR;",
             '  graph [fontname="Helvetica", nodesep=0.3, ranksep=0.5];',
             '  node [fontname="Helvetica", fontsize=10];',
             '  edge [fontname="Helvetica", fontsize=9, arrowsize=0.7];']
    if len(colours) > 1:
        legend = ", ".join(f"{c}" for c in colours)
        lines.append(f"  label={_q('robot classes: ' + legend)}; labelloc=b;")
    for i, name in enumerate(net.places):
        tokens = int(net.initial[i])
        label = name + ("\n" + ("●" * tokens if tokens <= 3 else str(tokens)) if tokens else "")
        rewards = []
        if net.place_reward[i]:
            rewards.append(f"r={_num(net.place_reward[i])}/t")
        if net.place_reward_per_token[i]:
            rewards.append(f"r={_num(net.place_reward_per_token[i])}/t/token")
        attrs = ["shape=circle", "fixedsize=false", f"label={_q(label)}"]
        if rewards:
            attrs.append(f"xlabel={_q(' '.join(rewards))}")
        if net.role[i] == RESOURCE:
            attrs.append('style=dashed')
        else:
            attrs.append(f'color={_q(colours[net.place_class[i]])}')
            attrs.append("penwidth=1.6")
        if tokens:
            attrs.append('style="filled' + (',dashed' if net.role[i] == RESOURCE else '') + '"')
            attrs.append('fillcolor="#f3f3f3"')
        lines.append(f"  {_q('p:' + name)} [{', '.join(attrs)}];")
    for j, name in enumerate(net.transitions):
        k = int(net.kind[j])
        notes = []
        if k == RANDOM:
            notes.append(f"w={_num(net.weight[j])}")
        if k != TIMED and net.priority[j] != 1:
            notes.append(f"π={int(net.priority[j])}")
        if net.transition_reward[j]:
            notes.append(f"r={_num(net.transition_reward[j])}")
        if k == TIMED:
            rate = f"λ={_num(net.rate[j])}" + (f" ×{int(net.servers[j])}" if net.servers[j] != INFINITE else "")
            attrs = ["shape=box", f"label={_q(chr(10).join([name, rate] + notes[-1:]))}"]
        else:  # immediate: a bar, filled for actions, hollow for random switches
            fill = "black" if k == ACTION else "white"
            attrs = ["shape=box", "style=filled", f"fillcolor={fill}", "width=0.12", "height=0.45",
                     'label=""', f"xlabel={_q(chr(10).join([name] + ([' '.join(notes)] if notes else [])))}"]
        lines.append(f"  {_q('t:' + name)} [{', '.join(attrs)}];")
    for a in net.arcs():
        p, t = _q("p:" + a.place), _q("t:" + a.transition)
        label = f", label={_q(str(a.weight))}" if a.weight > 1 else ""
        if a.direction == "in":
            lines.append(f"  {p} -> {t} [{label[2:]}];" if label else f"  {p} -> {t};")
        elif a.direction == "out":
            lines.append(f"  {t} -> {p} [{label[2:]}];" if label else f"  {t} -> {p};")
        else:
            lines.append(f"  {p} -> {t} [arrowhead=odot, style=dashed{label}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def render(net: Net, fmt: str) -> bytes:
    """The drawing of ``net`` in ``fmt`` ('dot', 'svg', 'png' or 'pdf')."""
    dot_text = to_dot(net)
    if fmt in ("dot", "gv"):
        return dot_text.encode("utf-8")
    if fmt not in BINARY_FORMATS:
        raise GspnrError(f"unknown render format '{fmt}' (use dot, svg, png or pdf)")
    exe = shutil.which("dot")
    if exe is None:
        raise GspnrError(f"rendering .{fmt} needs Graphviz's 'dot' program, which is not installed "
                         f"(Debian/Ubuntu: apt-get install graphviz); write a .dot file instead")
    proc = subprocess.run([exe, f"-T{fmt}"], input=dot_text.encode("utf-8"), capture_output=True,
                          timeout=600)
    if proc.returncode != 0:
        msg = proc.stderr.decode("utf-8", "replace").strip().splitlines()
        raise RuntimeError(f"dot failed: {msg[0] if msg else proc.returncode}")
    return proc.stdout
