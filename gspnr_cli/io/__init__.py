"""The io layer: input files -> file models and nets, with located one-line errors."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.io import netjson
from gspnr_cli.io.source import Source, load
from gspnr_cli.models import KINDS, MapFile, MissionFile, NetFile, infer_kind
from gspnr_cli.net import Net

__all__ = ["Document", "load_document", "load_net", "net_from_documents"]


@dataclass
class Document:
    """One input file: its kind ('net', 'map', 'mission' or 'net.json') and validated model."""

    kind: str
    source: Source
    model: Any  # NetFile | MapFile | MissionFile | Net (for net.json)


def _element(data: Any, loc: tuple) -> str:
    """'transition 'GoL1'' for a path into a list of named elements, else ''."""
    singular = {"places": "place", "transitions": "transition", "arcs": "arc", "nodes": "node",
                "edges": "edge", "robots": "robot", "rewards": "reward", "apply": "apply rule",
                "actions": "action", "templates": "template"}
    label = ""
    node = data
    for i, part in enumerate(loc):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            break
        parent = loc[i - 1] if i > 0 else None
        if parent in singular and isinstance(part, int):
            name = node.get("name") if isinstance(node, dict) else (node if isinstance(node, str) else None)
            label = f"{singular[parent]} '{name}'" if name else f"{singular[parent]} #{part + 1}"
        elif parent == "templates" and isinstance(part, str):
            label = f"template '{part}'"
    return label


def validation_errors(exc: ValidationError, source: Source) -> GspnrErrors:
    """One located line per pydantic error."""
    out: list[GspnrError] = []
    for e in exc.errors()[:20]:
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and p[:1].isupper() and "[" in p) )
        msg = e["msg"].removeprefix("Value error, ")
        element = _element(source.data, loc)
        field = next((p for p in reversed(loc) if isinstance(p, str)), None)
        if e["type"] == "extra_forbidden":
            text = f"unknown field '{field}'"
        elif e["type"] == "missing":
            text = f"missing field '{field}'"
        else:
            field_part = f"{field}: " if field and e["type"] != "value_error" else ""
            got = e.get("input")
            shown = f" (got {got!r})" if got is not None and not isinstance(got, (dict, list)) \
                and e["type"] != "value_error" else ""
            text = f"{field_part}{msg}{shown}"
        out.append(source.error(loc, f"{element}: {text}" if element else text))
    return GspnrErrors(out)


def document_from_source(source: Source, expect: str | None = None) -> Document:
    """Validate a parsed file as a net, map, mission or net.json."""
    data = source.data
    if netjson.is_netjson(data):
        doc = Document("net.json", source, netjson.from_source(source))
    else:
        kind = infer_kind(data)
        if kind is None:
            raise source.error((), "not a gspnr file: expected a mapping with 'kind: net', 'kind: map' "
                               "or 'kind: mission'")
        if kind not in KINDS:
            raise source.error(("kind",), f"unknown kind '{kind}' (expected net, map or mission)")
        try:
            model = KINDS[kind].model_validate(data)
        except ValidationError as exc:
            raise validation_errors(exc, source) from None
        doc = Document(kind, source, model)
    if expect is not None and doc.kind != expect:
        raise source.error((), f"expected a {expect} file, got a {doc.kind} file")
    return doc


def load_document(path: str, expect: str | None = None, syntax: str | None = None) -> Document:
    return document_from_source(load(path, syntax), expect)


def net_from_documents(doc: Document, map_doc: Document | None = None) -> Net:
    """The net a document describes (a mission is composed over ``map_doc`` or its own map)."""
    from gspnr_cli.compose import compose_mission, compose_net_file

    if doc.kind == "net.json":
        return doc.model
    if doc.kind == "net":
        return compose_net_file(doc.model, doc.source)
    if doc.kind == "map":
        raise doc.source.error((), "this is a map: compose a mission over it (gspnr compose MISSION --map MAP)")
    mission: MissionFile = doc.model
    if map_doc is None and mission.map:
        map_path = os.path.normpath(str(doc.source.directory / mission.map))
        if not Path(map_path).exists():
            raise doc.source.error(("map",), f"map file '{mission.map}' not found (looked at {map_path})")
        map_doc = load_document(map_path, expect="map")
    if map_doc is not None and map_doc.kind != "map":
        raise map_doc.source.error((), f"expected a map file, got a {map_doc.kind} file")
    return compose_mission(mission, doc.source, map_doc.model if map_doc else None,
                           map_doc.source if map_doc else None)


def load_net(path: str, map_path: str | None = None) -> Net:
    """Any net source as a :class:`Net`: a net.json, a hand-written net, or a mission (+ map)."""
    doc = load_document(path)
    map_doc = load_document(map_path, expect="map") if map_path else None
    return net_from_documents(doc, map_doc)


__all__ += ["MapFile", "MissionFile", "NetFile"]
