"""Importing GSPNs from PNML: PIPE's dialect and Storm's.

- Places, transitions and arcs may sit anywhere under a ``<net>`` (also inside ``<page>``).
  A file with several ``<net>`` elements needs ``page=`` naming one by its ``id``.
- Names: an element's ``<name>`` (``<value>`` or ``<text>``) when present, else its ``id``
  (Storm's files have ids only). When two elements would get the same name, every element
  is named by its ``id`` instead (ids are unique). Places named ``r.*`` are resources, others
  robot places of class ``robot``.
- Values are ``<value>`` or ``<text>`` children: a plain number, or PIPE's ``Default,N``
  (one token class; several classes are coloured tokens, not supported). An empty or absent
  initial marking is 0, an absent inscription 1.
- ``<timed>`` ``true``: a ``timed`` transition of rate ``<rate>`` (required, > 0), with
  ``<infiniteServer>`` ``true`` infinite servers, else (``false`` or absent, PIPE's and
  Storm's default) one server. ``false``: an immediate transition whose ``<rate>`` is its
  weight (default 1): ``random`` with that weight, or ``action`` for weight 0 (the MATLAB GSPNR
  toolbox's convention, as in PNPRO); ``<priority>`` (default 1) is kept. The priority of a
  timed transition has no meaning in a GSPN and is ignored.
- Arcs: ``<type value="normal|inhibitor|inhibition"/>`` (PIPE writes ``inhibitor``, Storm
  reads ``inhibition``); weights from ``<inscription>``.
- ``<toolspecific tool="gspnr">`` directly under the ``<net>`` (what ``gspnr export`` writes):
  a rewards sidecar (:mod:`gspnr_cli.io.sidecar`) applied to the net.
- Values may be expressions over constants given by ``constants`` (PNML declares none);
  a given constant that no value uses is an error.

Not supported (a located one-line error): place capacities, coloured or high-level PNML,
functional (marking-dependent) rates.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Mapping

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.io.xml import (ArcSet, Constants, XmlFile, as_count, evaluate, place_def, read_xml,
                                unique_names)
from gspnr_cli.model.net import INFINITE, Net, TransitionDef, build_net

__all__ = ["from_pnml", "import_pnml"]

_HIGH_LEVEL = ("hlinitialMarking", "hlinscription", "declaration", "structure")


def import_pnml(path: str, page: str | None = None,
                constants: Mapping[str, str | float] | None = None) -> Net:
    return from_pnml(read_xml(path), page, constants)


def _label(e: ET.Element, tag: str) -> tuple[str | None, ET.Element | None]:
    """The text of ``<tag><value>..</value></tag>`` (or ``<text>``): ``(None, None)`` if absent."""
    child = e.find(tag)
    if child is None:
        return None, None
    for inner in ("value", "text"):
        v = child.find(inner)
        if v is not None:
            return (v.text or "").strip(), v
    if child.get("value") is not None:
        return child.get("value", "").strip(), child
    return (child.text or "").strip(), child


def _amount(xml: XmlFile, text: str, element: ET.Element, consts: Constants, context: str) -> float:
    """PIPE's ``Default,N`` (one token class) or a plain value."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) == 1:
        return evaluate(parts[0], consts, element, context)
    if len(parts) % 2 or len(parts) > 2:
        classes = parts[0::2] if len(parts) % 2 == 0 else parts
        raise xml.error(element, f"{context}: tokens of several classes ({', '.join(classes)}) are coloured "
                                 f"tokens, not supported")
    return evaluate(parts[1], consts, element, context)


def from_pnml(xml: XmlFile, page: str | None = None,
              constants: Mapping[str, str | float] | None = None) -> Net:
    root = xml.root
    if root.tag != "pnml":
        raise xml.error(root, f"not a PNML file: the root element is <{root.tag}>, expected <pnml>")
    nets = [n for n in root.iter("net")]
    ids = [n.get("id", "") for n in nets]
    listing = ", ".join(f"'{i}'" for i in ids)
    if not nets:
        raise xml.error(root, "the PNML file has no <net>")
    if page is None:
        if len(nets) > 1:
            raise xml.parameter_error(root, literal(f"the file has {len(nets)} nets ({listing}): choose one with ")
                                      + "{} ID", "page")
        net_el = nets[0]
    else:
        matching = [n for n in nets if n.get("id", "") == page]
        if not matching:
            raise ParameterError("{} " + literal(f"{page}: no such net (nets: {listing})"), "page", file=xml.name)
        net_el = matching[0]
    for e in net_el.iter():
        if e.tag in _HIGH_LEVEL:
            raise xml.error(e, f"high-level (coloured) PNML (<{e.tag}>) is not supported")

    consts = Constants(xml, "a PNML file")
    consts.override(constants, strict=False)

    place_els = list(net_el.iter("place"))
    trans_els = list(net_el.iter("transition"))
    by_id: dict[str, tuple[str, ET.Element]] = {}
    for what, els in (("place", place_els), ("transition", trans_els)):
        for e in els:
            i = e.get("id")
            if not i:
                raise xml.error(e, f"{what} without an id")
            if i in by_id:
                line = xml.where(by_id[i][1])[0]
                raise xml.error(e, f"{what} id '{i}' is already used" + (f" (line {line})" if line else ""))
            by_id[i] = (what, e)
    names = _names(xml, by_id)

    places = []
    for e in place_els:
        name = names[e.get("id")]
        label = f"place '{name}'"
        text, where = _label(e, "initialMarking")
        tokens = 0
        if text:
            tokens = as_count(_amount(xml, text, where, consts, f"{label}: initial marking"), xml, where,
                              f"{label}: initial marking", 0)
        cap, cap_el = _label(e, "capacity")
        if cap:
            c = _amount(xml, cap, cap_el, consts, f"{label}: capacity")
            if c != 0:
                raise xml.error(cap_el, f"{label}: capacity {c:g} is not supported (model the bound with an "
                                        f"inhibitor arc)")
        places.append(place_def(name, tokens))

    transitions = [_transition(xml, e, names[e.get("id")], consts) for e in trans_els]

    arcs = ArcSet()
    for e in net_el.iter("arc"):
        src, dst = e.get("source"), e.get("target")
        label = f"arc '{e.get('id')}'" if e.get("id") else f"arc {src}->{dst}"
        if not src or not dst:
            raise xml.error(e, f"{label}: an arc needs a 'source' and a 'target'")
        for end in (src, dst):
            if end not in by_id:
                raise xml.error(e, f"{label}: unknown place or transition '{end}'")
        (skind, _), (dkind, _) = by_id[src], by_id[dst]
        if skind == dkind:
            raise xml.error(e, f"{label}: connects two {skind}s ('{src}' and '{dst}')")
        type_el = e.find("type")
        atype = "normal"
        if type_el is not None:
            atype = (type_el.get("value") or (type_el.findtext("value") or type_el.findtext("text") or
                                              type_el.text or "")).strip().lower() or "normal"
        text, where = _label(e, "inscription")
        weight = 1
        if text:
            weight = as_count(_amount(xml, text, where, consts, f"{label}: weight"), xml, where,
                              f"{label}: weight", 1)
        if atype == "normal":
            if skind == "place":
                arcs.add(names[src], names[dst], "in", weight)
            else:
                arcs.add(names[dst], names[src], "out", weight)
        elif atype in ("inhibitor", "inhibition"):
            if skind != "place":
                raise xml.error(e, f"{label}: an inhibitor arc goes from a place to a transition")
            arcs.add(names[src], names[dst], "inhibitor", weight)
        else:
            raise xml.error(type_el if type_el is not None else e,
                            f"{label}: arc type '{atype}' is not supported (expected normal or inhibitor)")

    unused = sorted(set(consts.overrides) - consts.used)
    if unused:
        raise ParameterError("{} " + literal(f"{unused[0]}: no value in this file uses the constant '{unused[0]}'"),
                             "const", file=xml.name)
    name = _net_name(net_el) or ("stdin" if xml.name == "<stdin>" else Path(xml.name).stem)
    provenance = xml.provenance("PNML", net=net_el.get("id", ""), constants=consts.resolved())
    net = build_net(places, transitions, arcs.defs(), name=name, provenance=provenance)
    for ts in net_el.findall("toolspecific"):  # gspnr's own: rewards, resources, classes
        if ts.get("tool") == "gspnr":
            from gspnr_cli.io.sidecar import pnml_toolspecific
            net = pnml_toolspecific(net, ts.text or "", (xml.name, xml.where(ts)[0]))
    return net


def _names(xml: XmlFile, by_id: dict[str, tuple[str, ET.Element]]) -> dict[str, str]:
    """id -> name: the ``<name>`` labels if they are unique (and non-empty), else the ids."""
    out: dict[str, str] = {}
    for i, (_, e) in by_id.items():
        text, _ = _label(e, "name")
        out[i] = text or i
    if len(set(out.values())) != len(out):
        out = {i: i for i in by_id}
    unique_names(xml, [(what, out[i], e) for i, (what, e) in by_id.items()])
    return out


def _net_name(net_el: ET.Element) -> str:
    text, _ = _label(net_el, "name")
    return text or ""


def _bool(xml: XmlFile, text: str, element: ET.Element | None, context: str) -> bool:
    low = text.strip().lower()
    if low in ("true", "1", "yes"):
        return True
    if low in ("false", "0", "no"):
        return False
    raise xml.error(element, f"{context}: expected true or false (got '{text}')")


def _transition(xml: XmlFile, e: ET.Element, name: str, consts: Constants) -> TransitionDef:
    label = f"transition '{name}'"
    timed_text, timed_el = _label(e, "timed")
    if timed_text is None:
        raise xml.error(e, f"{label}: no <timed> element (true: timed, false: immediate); is this a GSPN?")
    timed = _bool(xml, timed_text, timed_el, f"{label}: timed")
    rate_text, rate_el = _label(e, "rate")
    if timed:
        if not rate_text:
            raise xml.error(rate_el if rate_el is not None else e, f"{label}: missing rate")
        rate = _amount(xml, rate_text, rate_el, consts, f"{label}: rate")
        if rate <= 0:
            raise xml.error(rate_el, f"{label}: rate must be > 0 (got {rate:g})")
        inf_text, inf_el = _label(e, "infiniteServer")
        infinite = bool(inf_text) and _bool(xml, inf_text, inf_el, f"{label}: infiniteServer")
        return TransitionDef(name, "timed", rate=rate, servers=INFINITE if infinite else 1)
    weight = 1.0
    if rate_text:
        weight = _amount(xml, rate_text, rate_el, consts, f"{label}: rate (weight)")
        if weight < 0:
            raise xml.error(rate_el, f"{label}: rate (weight) must be >= 0 (got {weight:g})")
    prio_text, prio_el = _label(e, "priority")
    priority = 1
    if prio_text:
        priority = as_count(_amount(xml, prio_text, prio_el, consts, f"{label}: priority"), xml, prio_el,
                            f"{label}: priority", 1)
    if weight == 0:
        return TransitionDef(name, "action", priority=priority)
    return TransitionDef(name, "random", weight=weight, priority=priority)
