"""Writing a net as PNML: PIPE's dialect (what PIPE opens) or Storm's.

Every element's ``id`` is its name (Storm names elements by id, PIPE shows the ``<name>``;
both are written). Values are PIPE's ``Default,N`` token counts and plain numbers:

- places: ``<initialMarking><value>Default,N</value>``; PIPE's dialect also writes
  ``<capacity><value>0</value>`` (unbounded), which Storm would read as capacity 0, so the
  Storm dialect leaves it out;
- transitions: ``<timed>`` true/false; ``<rate>`` the rate (timed) or the weight (immediate;
  ``0`` for an ``action``, the GSPNR toolbox's convention, read back as an action);
  ``<infiniteServer>``: true for infinite servers, false for one server. PNML has no
  k-server transitions: a net with one cannot be written (an error naming it);
  ``<priority>`` of immediate transitions: PIPE writes ``<value>k</value>``, which Storm's
  reader cannot parse (it expects ``<text>k</text>`` or ``Default,k``), so the Storm dialect
  writes ``<text>k</text>``;
- arcs: ``<inscription><value>Default,w</value>``, ``<type value="normal"/>``; inhibitor arcs
  are ``inhibitor`` for PIPE and ``inhibition`` for Storm. PIPE's inhibitor arcs have no
  weight (the place must be empty), so an inhibitor arc of weight > 1 cannot be written in
  PIPE's dialect (an error naming it; Storm's dialect keeps the weight).
- ``<toolspecific tool="gspnr" version="1">`` at the end of the net holds the rewards sidecar
  (:mod:`gspnr_cli.io.sidecar`: rewards, resources, robot classes), which
  :mod:`gspnr_cli.io.pnml` applies on import, so our own round trip keeps everything. PIPE and
  Storm ignore it (Storm prints a note about the unknown element).

Storm's PNML reader ignores ``<infiniteServer>`` (every timed transition is single-server
to it); for Storm, PNPRO and JANI keep the server semantics.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.io.pnpro_writer import check_xml_names, layout, number
from gspnr_cli.io.sidecar import TOOL, sidecar_text
from gspnr_cli.model.net import ACTION, INFINITE, TIMED, Net

__all__ = ["pnml_text", "DIALECTS", "check_pnml"]

DIALECTS = ("pipe", "storm")
PIXELS = 20.0  # editor units -> PIPE pixels


def check_pnml(net: Net, dialect: str = "pipe") -> None:
    """What PNML (in this dialect) cannot hold: one line naming the element."""
    if dialect not in DIALECTS:
        raise GspnrError(f"unknown PNML dialect '{dialect}' (use {', '.join(DIALECTS)})")
    check_xml_names(net, "PNML")
    kind, servers = net.kind.tolist(), net.servers.tolist()
    for j, t in enumerate(net.transitions):
        if kind[j] == TIMED and servers[j] not in (1, INFINITE):
            raise GspnrError(f"transition '{t}' has {servers[j]} servers, which PNML cannot hold (only one or "
                             f"infinite servers): export to .PNPRO, .net or .jani instead")
    if dialect == "pipe":
        for a in net.arcs():
            if a.direction == "inhibitor" and a.weight != 1:
                raise ParameterError(literal(f"inhibitor arc {a.place} -o {a.transition} has weight {a.weight}, "
                                             f"which PIPE's PNML cannot hold (its inhibitor arcs have no weight): use ")
                                     + "{} pnml-storm, .PNPRO or .net", "format")


def _value(parent: ET.Element, tag: str, text: str, offset: bool = False) -> ET.Element:
    e = ET.SubElement(parent, tag)
    ET.SubElement(e, "value").text = text
    if offset:
        g = ET.SubElement(e, "graphics")
        ET.SubElement(g, "offset", {"x": "0.0", "y": "0.0"})
    return e


def _position(parent: ET.Element, xy: tuple[float, float]) -> None:
    g = ET.SubElement(parent, "graphics")
    ET.SubElement(g, "position", {"x": repr(round(xy[0] * PIXELS, 2)), "y": repr(round(xy[1] * PIXELS, 2))})


def pnml_text(net: Net, dialect: str = "pipe", positions: dict[str, tuple[float, float]] | None = None,
              embed_sidecar: bool = True, comment: str | None = None) -> str:
    """The net as PNML (module doc)."""
    check_pnml(net, dialect)
    pos = positions if positions is not None else layout(net)
    storm = dialect == "storm"
    root = ET.Element("pnml")
    net_el = ET.SubElement(root, "net", {"id": net.name or "net", "type": "P/T net"})
    ET.SubElement(net_el, "token", {"id": "Default", "enabled": "true", "red": "0", "green": "0", "blue": "0"})
    initial = net.initial.tolist()
    for i, p in enumerate(net.places):
        e = ET.SubElement(net_el, "place", {"id": p})
        _position(e, pos[p])
        _value(e, "name", p, offset=True)
        _value(e, "initialMarking", f"Default,{int(initial[i])}", offset=True)
        if not storm:
            _value(e, "capacity", "0")
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority = net.servers.tolist(), net.priority.tolist()
    for j, t in enumerate(net.transitions):
        e = ET.SubElement(net_el, "transition", {"id": t})
        _position(e, pos[t])
        _value(e, "name", t, offset=True)
        _value(e, "orientation", "0")
        timed = kind[j] == TIMED
        if timed:
            _value(e, "rate", number(rate[j]))
        else:
            _value(e, "rate", "0" if kind[j] == ACTION else number(weight[j]))
        _value(e, "timed", "true" if timed else "false")
        _value(e, "infiniteServer", "true" if timed and servers[j] == INFINITE else "false")
        if storm:
            if not timed:
                ET.SubElement(ET.SubElement(e, "priority"), "text").text = str(int(priority[j]))
        else:
            _value(e, "priority", str(int(priority[j]) if not timed else 1))
    for a in net.arcs():
        src, dst = (a.transition, a.place) if a.direction == "out" else (a.place, a.transition)
        aid = f"{src} to {dst}" + (" (inhibitor)" if a.direction == "inhibitor" else "")
        e = ET.SubElement(net_el, "arc", {"id": aid, "source": src, "target": dst})
        ET.SubElement(e, "graphics")
        ins = _value(e, "inscription", f"Default,{int(a.weight)}")
        ET.SubElement(ins, "graphics")
        if not storm:
            _value(e, "tagged", "false")
        atype = "normal" if a.direction != "inhibitor" else ("inhibition" if storm else "inhibitor")
        ET.SubElement(e, "type", {"value": atype})
    if embed_sidecar:
        ts = ET.SubElement(net_el, "toolspecific", {"tool": TOOL, "version": "1"})
        ts.text = "\n" + sidecar_text(net)
    ET.indent(root, space="  ")
    if embed_sidecar:  # keep the embedded YAML as written (indent() only touched tails and empty texts)
        ts.text = "\n" + sidecar_text(net)
    head = '<?xml version="1.0" encoding="UTF-8"?>\n'
    if comment:
        head += f"<!-- {comment.replace('--', '- -')} -->\n"
    return head + ET.tostring(root, encoding="unicode") + "\n"
