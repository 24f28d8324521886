"""Input files -> documents (net, map, mission, net.json, imported PNPRO/PNML) -> nets, with
located one-line errors."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from gspnr_cli.errors import GspnrError, ParameterError, Spelled
from gspnr_cli.io import netjson
from gspnr_cli.io.source import Source, load, parse, read_text
from gspnr_cli.io.validation import show, validation_errors
from gspnr_cli.model.net import Net
from gspnr_cli.model.spec import KINDS, MapFile, MissionFile, NetFile, infer_kind

__all__ = ["Document", "document_from_source", "load_document", "load_net", "net_from_documents",
           "CHECKED_LATER", "EXECUTION_KIND", "RULES_KIND"]


@dataclass
class Document:
    """One input file: its kind ('net', 'map', 'mission', 'net.json', or imported 'pnpro'/'pnml')
    and validated model (a :class:`Net` for net.json and imported files)."""

    kind: str
    source: Source
    model: Any  # NetFile | MapFile | MissionFile | Net (for net.json)



_NOT_GSPNR = "expected a mapping with 'kind: net', 'kind: map' or 'kind: mission'"


RULES_KIND = "policy-rules"  # handcrafted policies (gspnr_cli.control.rules_file)
EXECUTION_KIND = "execution"  # execution configs (gspnr_cli.execution.config)
CHECKED_LATER = (RULES_KIND, EXECUTION_KIND)  # kinds checked against a net when used


def document_from_source(source: Source, expect: str | None = None) -> Document:
    """Validate a parsed file as a net, map, mission or net.json."""
    data = source.data
    if isinstance(data, dict) and "kind" not in data and ("format" in data or "net_id" in data):
        try:
            net = netjson.from_source(source)
        except OverflowError:
            raise source.error((), "corrupted net.json: a number is too large") from None
        _check_derived(source, net)
        doc = Document("net.json", source, net)
    else:
        if data is None or data == {}:
            raise source.error((), f"empty file: {_NOT_GSPNR}")
        if not isinstance(data, dict):
            what = "a list" if isinstance(data, list) else f"{show(data)}"
            raise source.error((), f"not a gspnr file: {_NOT_GSPNR}, got {what}")
        if "kind" in data and not isinstance(data["kind"], str):
            raise source.error(("kind",), f"kind: must be net, map or mission (got {show(data['kind'])})")
        kind = infer_kind(data)
        if kind is None:
            raise source.error((), "not a gspnr file: add 'kind: net', 'kind: map' or 'kind: mission' "
                               "(no 'kind' and none of the fields of a net, map or mission)")
        if kind in CHECKED_LATER:  # checked against a net when used (gspnr_cli.control.rules_file, gspnr_cli.execution.config)
            doc = Document(kind, source, None)
            if expect is not None and expect != kind:
                raise source.error((), f"expected a {expect} file, got a {kind} file")
            return doc
        if kind not in KINDS:
            raise source.error(("kind",), f"unknown kind '{kind}' (expected net, map, mission, {RULES_KIND} or {EXECUTION_KIND})")
        try:
            model = KINDS[kind].model_validate(data)
        except ValidationError as exc:
            raise validation_errors(exc, source, KINDS[kind]) from None
        doc = Document(kind, source, model)
    if expect is not None and doc.kind != expect:
        raise source.error((), f"expected a {expect} file, got a {doc.kind} file")
    return doc


def _check_derived(source: Source, net: Net) -> None:
    """The net_id covers the net itself; fields derived from it (the initial marking, the
    classes) must agree with it too, or a reader trusting them would see another net."""
    canonical = net.canonical()
    for key in ("initial_marking", "classes"):
        if key in canonical and key in source.data and source.data[key] != canonical[key]:
            raise source.error((key,), f"corrupted net.json: '{key}' does not match the places "
                               f"(edited by hand? re-run 'gspnr compose')")


def load_document(path: str, expect: str | None = None, syntax: str | None = None) -> Document:
    """Read one input file: YAML/TOML/JSON gspnr files, or (by suffix ``.pnpro``/``.pnml``/``.xml``
    or XML content) a GreatSPN project or PNML file, imported with its defaults
    (:mod:`gspnr_cli.io.pnpro`, :mod:`gspnr_cli.io.pnml`)."""
    from gspnr_cli.io import xml as pnxml

    if syntax is None:
        if path == "-":
            name, text = read_text(path)
            if pnxml.looks_like_xml(text):
                return _xml_document(pnxml.parse_xml(name, text), expect)
            return document_from_source(parse(name, text), expect)
        if pnxml.is_xml_path(path) or pnxml.starts_like_xml(path):
            return _xml_document(pnxml.read_xml(path), expect)
    return document_from_source(load(path, syntax), expect)


_XML_KINDS = {"project": "pnpro", "pnml": "pnml"}


def _xml_document(xml: Any, expect: str | None) -> Document:
    """An imported GreatSPN project or PNML file as a document whose model is its :class:`Net`."""
    from gspnr_cli.io.imports import import_xml

    kind = _XML_KINDS.get(xml.root.tag)
    if expect is not None and kind is not None and kind != expect:
        raise GspnrError(f"expected a {expect} file, got a {kind} file", xml.name, *xml.where(xml.root))
    net, kind = import_xml(xml)
    return Document(kind, Source(xml.name, xml.text, None, {(): xml.where(xml.root)}, "xml"), net)


def _not_a_net(source: Source, template: str, use: Spelled) -> ParameterError:
    """The refusal of a document that is not a net, at its top, with how to use it instead (a
    library call, or the command line's command)."""
    line, col = source.where(())
    return ParameterError(template, use, file=source.name, line=line, col=col)


def net_from_documents(doc: Document, map_doc: Document | None = None) -> Net:
    """The net a document describes (a mission is composed over ``map_doc`` or its own map)."""
    from gspnr_cli.model.compose import compose_mission, compose_net_file

    if doc.kind in ("net.json", "pnpro", "pnml"):
        return doc.model
    if doc.kind == "net":
        return compose_net_file(doc.model, doc.source)
    if doc.kind == "map":
        raise _not_a_net(doc.source, "this is a map: compose a mission over it ({})",
                         Spelled("load_net(MISSION, map_path=MAP)", "gspnr compose MISSION --map MAP"))
    if doc.kind == RULES_KIND:
        raise _not_a_net(doc.source, "this is a policy-rules file, not a net: use it with {}",
                         Spelled("gspnr_cli.control.rules_file.load_rules(FILE, net)",
                                 "gspnr simulate/evaluate NET --policy FILE"))
    mission: MissionFile = doc.model
    if map_doc is None and mission.map:
        map_path = os.path.normpath(str(doc.source.directory / mission.map))
        if not Path(map_path).exists():
            raise doc.source.error(("map",), f"map file '{mission.map}' not found (looked at {map_path})")
        if not Path(map_path).is_file():
            raise doc.source.error(("map",), f"map '{mission.map}' is not a file (looked at {map_path})")
        map_doc = load_document(map_path, expect="map")
    if map_doc is not None and map_doc.kind != "map":
        raise map_doc.source.error((), f"expected a map file, got a {map_doc.kind} file")
    return compose_mission(mission, doc.source, map_doc.model if map_doc else None,
                           map_doc.source if map_doc else None)


def load_net(path: str, map_path: str | None = None) -> Net:
    """Read any net source as a :class:`Net`: a net.json, a hand-written net, or a mission (+ map).

    The file's kind is taken from its content (``kind:``, or the fields of a ``net.json``) or,
    for GreatSPN projects and PNML, from the suffix ``.pnpro``/``.pnml``/``.xml`` or XML content
    (imported with their defaults: :func:`load_document`). A hand-written net is normalized and a
    mission composed over its map (:mod:`gspnr_cli.model.compose`); places and transitions are
    sorted by name, so two files describing the same net give the same :attr:`Net.net_id`.

    Parameters
    ----------
    path : str
        The file to read (YAML, TOML, JSON or XML); ``"-"`` reads standard input.
    map_path : str, optional
        The map a mission is composed over, instead of the file named by its ``map:`` (a path
        relative to the mission's directory).

    Returns
    -------
    Net
        The validated net, with the files it came from in ``provenance``.

    Raises
    ------
    GspnrError
        A missing or unreadable file, a map or rules file given as the net, or any invalid
        element, located as ``file:line:col`` (:class:`~gspnr_cli.errors.GspnrErrors` when
        several are found in one pass).

    Example
    -------
    >>> net = load_net("models/navigation.yaml")  # a mission over maps/three_locations.yaml
    >>> net.name, net.n_places, net.n_transitions
    ('navigation', 7, 8)
    >>> load_net("models/navigation_manual.yaml").net_id == net.net_id  # the same net by hand
    True
    """
    doc = load_document(path)
    map_doc = load_document(map_path, expect="map") if map_path else None
    return net_from_documents(doc, map_doc)


__all__ += ["MapFile", "MissionFile", "NetFile"]
