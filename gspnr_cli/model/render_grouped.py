"""A large net drawn by its patterns: the readable default of ``gspnr render`` for big nets.

Every place and transition of a mission's net is an instance of a template's pattern
(:mod:`gspnr_cli.model.patterns`): ``Inspecting_P1_High`` of ``Inspecting_<node>_<battery>``.
:func:`to_dot_grouped` draws one node per pattern (``×8`` when eight elements share it), one
arc per pair of patterns some arc joins, and boxes the patterns of each template; the styles are
those of the full drawing (:mod:`gspnr_cli.model.render`): robot classes by outline colour,
transition kinds by fill, rates (``λ=1/90``, or a range ``λ 1/29..1/11`` when instances
differ), rewards (``(on 5 of 8)`` when only some instances carry one), tokens of the initial
marking (summed over the group).

Nets without template origins (hand-written, imported) are grouped by their names with the
map's nodes as ``<node>`` when a map is known, else not at all.
"""

from __future__ import annotations

from typing import Iterable

from gspnr_cli.model.net import RANDOM, RESOURCE, TIMED, Net
from gspnr_cli.model.patterns import place_key, transition_key
from gspnr_cli.model.render import (RESOURCE_COLOUR, TRANSITION_STYLE, _attrs, _legend, _num, _q, _rate, _tokens,
                                    class_colours)

__all__ = ["to_dot_grouped", "groups"]


def groups(net: Net, locations: Iterable[str] | None = None) -> tuple[dict[str, list[int]], dict[str, list[int]]]:
    """``(place groups, transition groups)``: pattern -> element indices, in first-seen order."""
    nodes = frozenset(locations or ())
    pg: dict[str, list[int]] = {}
    for i in range(net.n_places):
        pg.setdefault(place_key(net, i, "pattern", nodes), []).append(i)
    tg: dict[str, list[int]] = {}
    for j in range(net.n_transitions):
        tg.setdefault(transition_key(net, j, "pattern", nodes), []).append(j)
    return pg, tg


def _template(net: Net, members: list[int], places: bool) -> str | None:
    origins = ((net.provenance or {}).get("origins") or {}).get("places") or {}
    if places:
        o = origins.get(net.places[members[0]])
        return str(o["template"]) if o else None
    from gspnr_cli.model.patterns import transition_origin

    o = transition_origin(net, members[0])
    return str(o["template"]) if o else None


def _spread(values: list[float], fmt) -> str:
    lo, hi = min(values), max(values)
    return fmt(lo) if lo == hi else f"{fmt(lo)}..{fmt(hi)}"


def _count(k: int) -> str:
    return f" ×{k}" if k > 1 else ""


def _share(rewarded: list, members: list) -> str:
    """`` (on 5 of 8)`` when only some of a group's elements carry the reward, else ``''``."""
    return f" (on {len(rewarded)} of {len(members)})" if len(rewarded) < len(members) else ""


def to_dot_grouped(net: Net, locations: Iterable[str] | None = None, legend: bool = True) -> str:
    """The DOT text of ``net`` drawn by pattern (deterministic: same net, same text)."""
    colours = class_colours(net)
    pg, tg = groups(net, locations)
    lines = [f"digraph {_q(net.name or 'net')} {{",
             '  graph [rankdir=TB, fontname="Helvetica", fontsize=11, nodesep=0.25, ranksep=0.45,',
             '         outputorder=edgesfirst, pad=0.2];',
             '  node [fontname="Helvetica", fontsize=9, height=0.3, margin="0.06,0.03"];',
             '  edge [fontname="Helvetica", fontsize=9, arrowsize=0.6, penwidth=0.8];']
    note = (f"{net.n_places} places and {net.n_transitions} transitions drawn as {len(pg)} place and "
            f"{len(tg)} transition patterns (×k: k instances; gspnr render --view full draws them all)")
    if legend:
        leg = _legend(net, colours)
        lines.append(f'  label=<<table border="0" cellborder="0"><tr><td>{_html_text(note)}</td></tr>'
                     f"<tr><td>{leg[1:-1]}</td></tr></table>>; labelloc=b; labeljust=c;")
    else:
        lines.append(f"  label={_q(note)}; labelloc=b; labeljust=c;")
    boxed: dict[str | None, list[str]] = {}
    initial, role = net.initial.tolist(), net.role.tolist()
    pr, prt = net.place_reward.tolist(), net.place_reward_per_token.tolist()
    for key, members in pg.items():
        text = [key + _count(len(members))]
        tokens = sum(initial[i] for i in members)
        if tokens:
            text.append(_tokens(tokens))
        rewards = [pr[i] for i in members if pr[i]]
        if rewards:
            text.append(f"r={_spread(rewards, _num)}/t{_share(rewards, members)}")
        rewards = [prt[i] for i in members if prt[i]]
        if rewards:
            text.append(f"r={_spread(rewards, _num)}/t/token{_share(rewards, members)}")
        attrs = {"shape": "ellipse", "label": "\n".join(text)}
        i0 = members[0]
        if role[i0] == RESOURCE:
            attrs.update(color=RESOURCE_COLOUR, style="dashed", penwidth="1.2")
        else:
            attrs.update(color=colours[net.place_class[i0]], penwidth="2")
        if tokens:
            attrs["style"] = "filled,dashed" if role[i0] == RESOURCE else "filled"
            attrs["fillcolor"] = "#eeeeee"
        boxed.setdefault(_template(net, members, True), []).append(f"{_q('p:' + key)} [{_attrs(attrs)}];")
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    tr = net.transition_reward.tolist()
    for key, members in tg.items():
        k = kind[members[0]]
        notes = []
        if k == RANDOM:
            notes.append(f"w={_spread([weight[j] for j in members], _num)}")
        if k == TIMED:
            rates = [rate[j] for j in members]
            notes.append(f"λ={_rate(rates[0])}" if min(rates) == max(rates) else
                         f"λ {_rate(min(rates))}..{_rate(max(rates))}")
        rewards = [tr[j] for j in members if tr[j]]
        if rewards:
            notes.append(f"r={_spread(rewards, _num)}{_share(rewards, members)}")
        attrs = dict(TRANSITION_STYLE[k])
        attrs["label"] = "\n".join([key + _count(len(members))] + ([" ".join(notes)] if notes else []))
        boxed.setdefault(_template(net, members, False), []).append(f"{_q('t:' + key)} [{_attrs(attrs)}];")
    lines.extend("  " + s for s in boxed.get(None, []))
    for n, template in enumerate(sorted(t for t in boxed if t is not None)):
        lines.append(f"  subgraph {_q(f'cluster_{n}')} {{")
        lines.append(f'    label={_q("template " + template)}; labeljust=l; fontsize=12; style="rounded,filled"; '
                     'color="#bbbbbb"; fillcolor="#f6f6f6";')
        lines.extend("    " + s for s in boxed[template])
        lines.append("  }")
    p_of = {i: key for key, members in pg.items() for i in members}
    t_of = {j: key for key, members in tg.items() for j in members}
    t_index = {n: j for j, n in enumerate(net.transitions)}
    seen: set[tuple[str, str, str]] = set()
    for a in net.arcs():
        edge = (p_of[net.place_index[a.place]], t_of[t_index[a.transition]], a.direction)
        if edge in seen:
            continue
        seen.add(edge)
        p, t = _q("p:" + edge[0]), _q("t:" + edge[1])
        if a.direction == "in":
            lines.append(f"  {p} -> {t};")
        elif a.direction == "out":
            lines.append(f"  {t} -> {p};")
        else:
            lines.append(f'  {p} -> {t} [arrowhead="odot", arrowsize="1", style="dashed"];')
    lines.append("}")
    return "\n".join(lines) + "\n"


def _html_text(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
