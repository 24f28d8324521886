"""A toolbox project's pages as mission templates (``gspnr import PROJECT.PNPRO --templates``).

The MATLAB GSPNR toolbox keeps its action templates as the pages of one GreatSPN project
(e.g. ``navigation``, ``mopping``, ``vacuuming``), with ``<1>`` (and ``<2>``) placeholders
in the names for the node (the edge's two nodes). Each page becomes one template of a
mission file (README.md's Mission section, :class:`gspnr_cli.model.spec.TemplateSpec`):

- ``per: edge`` when a name of the page holds ``<2>``, ``per: node`` when one holds ``<1>``,
  else ``per: once``; names are kept (compose accepts ``<1>``/``<2>`` as the node / the edge's
  ends);
- places with their tokens (``r.*`` are resources, the others robot places, as every
  importer reads them); transitions with their arcs (``in``, ``out``, ``inhibit``): EXP ->
  ``timed`` with its rate and servers (an edge's ``duration`` replaces the rate of an edge
  template's single timed transition when composing), IMM weight 0 -> ``action``, other IMM
  -> ``random`` with their weight; priorities kept;
- ``apply`` uses every template everywhere (``edges: all``, ``nodes: all``, once); edit it to
  apply a template only at some nodes (``nodes: [..]``, ``tags: [..]``);
- no robots and no rewards: add them (a commented example is written).

Elements compose would refuse are left out, each with a comment in the file and a note in
:attr:`TemplateImport.notes`: a transition without input arcs (the toolbox's global
``InspectedAll`` has none on its page: its arcs are added by the toolbox's code), a place no
arc touches (after that). A placeholder other than ``<1>``/``<2>``, or names colliding across
pages with different definitions, are errors (one line naming the element).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from gspnr_cli.errors import GspnrError, literal
from gspnr_cli.io.pnpro import from_pnpro
from gspnr_cli.io.sidecar import yaml_float, yaml_str
from gspnr_cli.io.xml import read_xml
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, RESOURCE, TIMED, Net

__all__ = ["templates_from_pnpro", "import_templates", "TemplateImport"]

_PLACEHOLDER = re.compile(r"<([^<>]*)>")


@dataclass
class TemplateImport:
    text: str  # the mission file (YAML)
    templates: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # elements left out, one line each


def templates_from_pnpro(path: str) -> str:
    """The mission file (YAML text) of a toolbox project's template pages (module doc)."""
    return import_templates(path).text


def _per(net: Net, page: str, xml_name: str) -> str:
    found: set[str] = set()
    for n in net.places + net.transitions:
        for ph in _PLACEHOLDER.findall(n):
            if ph not in ("1", "2"):
                raise GspnrError(f"page '{page}': '{n}' has the placeholder <{ph}>: only <1> (the node) and <2> "
                                 f"(an edge's second node) are supported in toolbox templates", xml_name)
            found.add(ph)
    if "2" in found:
        return "edge"
    if "1" in found:
        return "node"
    return "once"


def import_templates(path: str) -> TemplateImport:
    """The template pages of a GreatSPN project as a mission file, with notes on what was left out."""
    xml = read_xml(path)
    if xml.root.tag != "project":
        raise xml.parameter_error(xml.root, "{} " + literal(f"needs a GreatSPN project (.PNPRO), not <{xml.root.tag}>"),
                                  "templates")
    pages = [g.get("name", "") for g in xml.root if g.tag == "gspn"]
    if not pages:
        raise xml.error(xml.root, "the project has no <gspn> page")
    seen_pages: set[str] = set()
    for p in pages:
        if not p:
            raise xml.error(xml.root, "a <gspn> page without a name")
        if p in seen_pages:
            raise xml.error(xml.root, f"two GSPN pages are named '{p}'")
        seen_pages.add(p)
    out = TemplateImport("")
    defs: dict[str, tuple[str, str]] = {}  # element name -> (definition text, page) across pages
    blocks: list[str] = []
    applies: list[str] = []
    for page in pages:
        net = from_pnpro(xml, page)
        per = _per(net, page, xml.name)
        lines, notes = _template(net, page, per, defs, xml.name)
        out.notes.extend(notes)
        key = page if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", page) else yaml_str(page)
        blocks.append(f"  {key}:")
        blocks.extend(lines)
        out.templates.append(page)
        target = {"edge": ", edges: all", "node": ", nodes: all", "once": ""}[per]
        applies.append(f"  - {{template: {yaml_str(page)}{target}}}")
    project = xml.root.get("name") or Path(xml.name).stem
    head = [
        f"# Mission templates imported from the GreatSPN project {Path(xml.name).name} ('{project}'),",
        "# one per page (gspnr import --templates). Compose over a map:",
        "#   gspnr compose THIS_FILE --map MAP.yaml -o net.json",
        "# IMM transitions of weight 0 are actions; add robots and rewards below.",
        "kind: mission",
        f"name: {yaml_str(project)}",
        "templates:",
    ]
    tail = ["apply:"] + applies + [
        "robots: []            # e.g. - {at: NODE, count: 2}",
        "rewards: []           # e.g. - {transition: \"Arrived_*\", value: 1}",
    ]
    out.text = "\n".join(head + blocks + tail) + "\n"
    return out


def _arcs(net: Net, m, j: int) -> dict[str, int]:
    lo, hi = m.indptr[j], m.indptr[j + 1]
    return {net.places[p]: int(w) for p, w in zip(m.indices[lo:hi].tolist(), m.data[lo:hi].tolist())}


def _flow(d: dict[str, int]) -> str:
    if all(w == 1 for w in d.values()):
        return "[" + ", ".join(yaml_str(p) for p in d) + "]"
    return "{" + ", ".join(f"{yaml_str(p)}: {w}" for p, w in d.items()) + "}"


def _template(net: Net, page: str, per: str, defs: dict[str, tuple[str, str]],
              xml_name: str) -> tuple[list[str], list[str]]:
    notes: list[str] = []
    pre, post, inh = net.pre.tocsr(), net.post.tocsr(), net.inhibit.tocsr()
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority = net.servers.tolist(), net.priority.tolist()
    kept_t = []
    for j, t in enumerate(net.transitions):
        if pre.indptr[j] == pre.indptr[j + 1]:
            notes.append(f"page '{page}': transition '{t}' has no input arc on its page (it could fire forever): "
                         f"left out; add it under 'net:' with its arcs")
            continue
        kept_t.append(j)
    touched: set[str] = set()
    for j in kept_t:
        for m in (pre, post, inh):
            touched.update(_arcs(net, m, j))
    lines = [f"    per: {per}"]
    place_lines = []
    initial, role = net.initial.tolist(), net.role.tolist()
    for i, p in enumerate(net.places):
        if p not in touched:
            notes.append(f"page '{page}': place '{p}' is touched by no arc (once transitions without input arcs "
                         f"are left out): left out")
            continue
        if initial[i]:
            text = f"{{name: {yaml_str(p)}, tokens: {int(initial[i])}}}"
        else:
            text = yaml_str(p)
        _same(defs, p, f"place tokens={initial[i]} role={role[i] == RESOURCE}", page, xml_name)
        place_lines.append(f"      - {text}")
    lines.append("    places:" + ("" if place_lines else " []"))
    lines.extend(place_lines)
    trans_lines = []
    for j in kept_t:
        t = net.transitions[j]
        parts = [f"name: {yaml_str(t)}"]
        if kind[j] == TIMED:
            parts.append("kind: timed")
            parts.append(f"rate: {yaml_float(rate[j])}")
            if servers[j] != INFINITE:
                parts.append(f"servers: {int(servers[j])}")
        elif kind[j] == ACTION:
            parts.append("kind: action")
        else:
            assert kind[j] == RANDOM
            parts.append("kind: random")
            parts.append(f"weight: {yaml_float(weight[j])}")
        if kind[j] != TIMED and priority[j] != 1:
            parts.append(f"priority: {int(priority[j])}")
        arcs = []
        for key, m in (("in", pre), ("out", post), ("inhibit", inh)):
            d = _arcs(net, m, j)
            if d:
                arcs.append(f"{key}: {_flow(d)}")
        _same(defs, t, "transition " + ", ".join(parts[1:]), page, xml_name)  # arcs merge as a union
        trans_lines.append("      - {" + ", ".join(parts + arcs) + "}")
    lines.append("    transitions:" + ("" if trans_lines else " []"))
    lines.extend(trans_lines)
    for n in notes:
        lines.append(f"    # {n}")
    return lines, notes


def _same(defs: dict[str, tuple[str, str]], name: str, definition: str, page: str, xml_name: str) -> None:
    """Global names (without placeholders) shared by pages must agree, as compose will merge them."""
    if _PLACEHOLDER.search(name):
        return
    old = defs.get(name)
    if old is None:
        defs[name] = (definition, page)
    elif old[0] != definition:
        raise GspnrError(f"'{name}' is defined differently on pages '{old[1]}' and '{page}' (compose would refuse "
                         f"to merge them)", xml_name)
