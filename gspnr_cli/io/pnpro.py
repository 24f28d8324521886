"""Importing GreatSPN projects (``.PNPRO``).

A GreatSPN project holds one or more ``<gspn>`` pages. Each page becomes one :class:`Net`:

- places: ``marking`` (default 0; a number, a constant name or an expression over constants);
  role ``resource`` when the name starts with ``r.``, else ``robot`` of class ``robot``;
- ``EXP`` transitions are ``timed``: ``delay`` is the *rate* (GreatSPN's and Storm's reading;
  default 1.0, GreatSPN's default), ``nservers`` ``Single`` / ``Infinite`` / a number, absent:
  infinite servers (as GreatSPN and Storm read it);
- ``IMM`` transitions: ``weight`` (default 1) ``> 0`` is a ``random`` transition of that
  weight, ``weight="0"`` is an ``action`` (the MATLAB GSPNR toolbox's convention for a
  controllable transition); ``priority`` (default 1) is kept;
- arcs anywhere under the page: ``kind="INPUT|OUTPUT|INHIBITOR" mult="2"`` (editor v.121) or
  ``type="INPUT" multiplicity="1"`` (editor v.100); parallel input/output arcs add up,
  parallel inhibitor arcs keep the smallest weight;
- values are numbers or expressions (``+ - * /``, parentheses) over the page's
  ``<constant name value>`` and ``<template name last-binding>`` elements; ``constants``
  overrides any of them (``{"N": 4}``); naming a constant the page does not declare is an
  error, so is a template without a ``last-binding`` that a value needs.

Page choice: a project with one ``<gspn>`` page imports it; with several, ``page=`` must name
one (the error lists them). Names are kept verbatim, so template pages of the GSPNR toolbox
(``Go_<1>_<2>``) import with their placeholders.

Not supported (a located one-line error): coloured/fluid nets, ``DET``/``GEN`` transitions,
marking-dependent expressions (``#P``), DOCTYPE/ENTITY declarations.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Mapping

from gspnr_cli.errors import ParameterError, Spelled, literal
from gspnr_cli.io.xml import ArcSet, Constants, XmlFile, as_count, evaluate, place_def, unique_names
from gspnr_cli.model.net import INFINITE, Net, PlaceDef, TransitionDef, build_net

__all__ = ["from_pnpro"]


_COLOURED = ("colorclass", "color-class", "colorvar", "color-var", "colour-class")


def from_pnpro(xml: XmlFile, page: str | None = None,
               constants: Mapping[str, str | float] | None = None) -> Net:
    """The net of one ``<gspn>`` page of a GreatSPN project."""
    root = xml.root
    if root.tag != "project":
        raise xml.error(root, f"not a GreatSPN project: the root element is <{root.tag}>, expected <project>")
    pages = [g for g in root if g.tag == "gspn"]
    names = [g.get("name", "") for g in pages]
    listing = ", ".join(f"'{n}'" for n in names)
    if not pages:
        others = sorted({c.tag for c in root})
        raise xml.error(root, "the project has no <gspn> page" + (f" (it has: {', '.join(others)})" if others else ""))
    if page is None:
        if len(pages) > 1:
            line, col = xml.where(root)
            raise ParameterError(literal(f"the project has {len(pages)} GSPN pages ({listing}): choose one with ")
                                 + "{} NAME ({})", "page", Spelled("import_net(FILE, page=NAME)",
                                                                    "gspnr import FILE --page NAME -o net.json"),
                                 file=xml.name, line=line, col=col)
        g = pages[0]
    else:
        matching = [g for g in pages if g.get("name", "") == page]
        if not matching:
            raise ParameterError("{} " + literal(f"{page}: no such GSPN page (pages: {listing})"), "page",
                                 file=xml.name)
        if len(matching) > 1:
            raise xml.error(matching[1], f"two GSPN pages are named '{page}'")
        g = matching[0]
    page_name = g.get("name", "") or Path(xml.name).stem
    return _page_net(xml, g, page_name, constants)


def _page_net(xml: XmlFile, g: ET.Element, page_name: str,
              given: Mapping[str, str | float] | None) -> Net:
    consts = Constants(xml, f"page '{page_name}'")
    for e in g.iter():
        if e.tag in _COLOURED:
            raise xml.error(e, f"coloured GSPN (<{e.tag}>) is not supported")
        if e.tag == "constant":
            consts.declare(e.get("name", ""), e.get("value"), e.get("consttype", e.get("type", "REAL")), e,
                           "constant")
        elif e.tag == "template":
            consts.declare(e.get("name", ""), e.get("last-binding"), e.get("type", e.get("consttype", "REAL")), e,
                           "template")
    consts.override(given, strict=True)

    places: list[PlaceDef] = []
    transitions: list[TransitionDef] = []
    kinds: dict[str, str] = {}  # node name -> "place" | "transition"
    named: list[tuple[str, str, ET.Element]] = []
    for e in g.iter("place"):
        name = e.get("name", "")
        if not name:
            raise xml.error(e, "place without a name")
        label = f"place '{name}'"
        if e.get("domain"):
            raise xml.error(e, f"{label}: coloured places (domain '{e.get('domain')}') are not supported")
        if e.get("type", "").upper() == "CONTINUOUS":
            raise xml.error(e, f"{label}: continuous (fluid) places are not supported")
        tokens = as_count(evaluate(e.get("marking", "0"), consts, e, f"{label}: marking"), xml, e,
                          f"{label}: marking", 0)
        places.append(place_def(name, tokens))
        kinds[name] = "place"
        named.append(("place", name, e))
    for e in g.iter("transition"):
        name = e.get("name", "")
        if not name:
            raise xml.error(e, "transition without a name")
        transitions.append(_transition(xml, e, name, consts))
        kinds.setdefault(name, "transition")
        named.append(("transition", name, e))
    unique_names(xml, named)

    arcs = ArcSet()
    for e in g.iter("arc"):
        head, tail = e.get("head"), e.get("tail")
        label = f"arc {tail}->{head}"
        if not head or not tail:
            raise xml.error(e, f"{label}: an arc needs a 'head' and a 'tail'")
        kind = (e.get("kind") or e.get("type") or "").upper()
        if kind not in ("INPUT", "OUTPUT", "INHIBITOR"):
            raise xml.error(e, f"{label}: unknown arc kind '{kind}' (expected INPUT, OUTPUT or INHIBITOR)"
                            if kind else f"{label}: no arc kind (kind=\"INPUT|OUTPUT|INHIBITOR\")")
        mult_text = e.get("mult", e.get("multiplicity", "1"))
        weight = as_count(evaluate(mult_text, consts, e, f"{label}: multiplicity"), xml, e,
                          f"{label}: multiplicity", 1)
        place, transition = (head, tail) if kind == "OUTPUT" else (tail, head)
        for node, want in ((place, "place"), (transition, "transition")):
            have = kinds.get(node)
            if have is None:
                raise xml.error(e, f"{label}: unknown {want} '{node}'")
            if have != want:
                end = "head" if node == head else "tail"
                raise xml.error(e, f"{label}: the {end} of an {kind} arc must be a {want}, "
                                   f"'{node}' is a {have}")
        arcs.add(place, transition, {"INPUT": "in", "OUTPUT": "out", "INHIBITOR": "inhibitor"}[kind], weight)

    provenance = xml.provenance("GreatSPN PNPRO", page=page_name, constants=consts.resolved())
    return build_net(places, transitions, arcs.defs(), name=page_name, provenance=provenance)


def _transition(xml: XmlFile, e: ET.Element, name: str, consts: Constants) -> TransitionDef:
    label = f"transition '{name}'"
    ttype = e.get("type", "EXP").upper()
    if e.get("guard"):
        raise xml.error(e, f"{label}: guards (coloured GSPN) are not supported")
    if ttype == "EXP":
        if e.get("delay") is not None and not e.get("delay", "").strip():
            raise xml.error(e, f"{label}: missing rate (empty 'delay')")
        rate = evaluate(e.get("delay", "1.0"), consts, e, f"{label}: delay (rate)")
        if rate <= 0:
            raise xml.error(e, f"{label}: delay (rate) must be > 0 (got {rate:g})")
        servers = _servers(xml, e, label, consts)
        return TransitionDef(name, "timed", rate=rate, servers=servers)
    if ttype == "IMM":
        weight = evaluate(e.get("weight", "1"), consts, e, f"{label}: weight")
        priority = as_count(evaluate(e.get("priority", "1"), consts, e, f"{label}: priority"), xml, e,
                            f"{label}: priority", 1)
        if weight < 0:
            raise xml.error(e, f"{label}: weight must be >= 0 (got {weight:g})")
        if weight == 0:  # the GSPNR toolbox's controllable transition
            return TransitionDef(name, "action", priority=priority)
        return TransitionDef(name, "random", weight=weight, priority=priority)
    raise xml.error(e, f"{label}: transition type '{e.get('type')}' is not supported (expected EXP or IMM)")


def _servers(xml: XmlFile, e: ET.Element, label: str, consts: Constants) -> int:
    text = e.get("nservers")
    if text is None:
        return INFINITE
    low = text.strip().lower()
    if low in ("infinite", "inf"):
        return INFINITE
    if low == "single":
        return 1
    return as_count(evaluate(text, consts, e, f"{label}: nservers"), xml, e,
                    f"{label}: nservers (Single, Infinite or a number)", 1)
