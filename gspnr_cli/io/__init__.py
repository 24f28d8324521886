"""The io layer: input files -> file models and nets, with located one-line errors."""

from __future__ import annotations

import difflib
import json
import os
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.io import netjson
from gspnr_cli.io.source import Source, load, parse, read_text
from gspnr_cli.model.spec import KINDS, MapFile, MissionFile, NetFile, infer_kind
from gspnr_cli.model.net import Net

__all__ = ["Document", "load_document", "load_net", "net_from_documents"]


@dataclass
class Document:
    """One input file: its kind ('net', 'map', 'mission', 'net.json', or imported 'pnpro'/'pnml')
    and validated model (a :class:`Net` for net.json and imported files)."""

    kind: str
    source: Source
    model: Any  # NetFile | MapFile | MissionFile | Net (for net.json)


_SINGULAR = {"places": "place", "transitions": "transition", "arcs": "arc", "nodes": "node",
             "edges": "edge", "robots": "robot", "rewards": "reward", "apply": "apply rule",
             "actions": "action"}
_NAMED_MAPS = {"templates": "template", "classes": "class", "sets": "set"}
_ARC_KEYS = ("in", "out", "inhibit")


def _labelled(prefix: tuple) -> bool:
    """Whether lists under ``prefix`` hold the file's elements (not e.g. an apply rule's nodes)."""
    return prefix in ((), ("net",)) or (len(prefix) == 2 and prefix[0] == "templates")


def _element_at(data: Any, loc: tuple) -> tuple[str, int]:
    """The element a path points into, as a label (``transition 'Go'``) and the number of
    path parts it spans; ``("", 0)`` for top-level fields."""
    label, depth, outer = "", 0, ""
    node = data
    for i, part in enumerate(loc):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            break
        parent = loc[i - 1] if i > 0 else None
        if isinstance(part, int) and parent in _SINGULAR and _labelled(loc[:i - 1]):
            what = _SINGULAR[parent]
            name = node.get("name") if isinstance(node, dict) else node if isinstance(node, str) else None
            if what in ("edge", "arc") and isinstance(node, dict) and isinstance(node.get("from"), str) \
                    and isinstance(node.get("to"), str):
                label = f"{what} {node['from']}->{node['to']}"
            elif isinstance(name, (str, int, float)) and not isinstance(name, bool) and name != "":
                label = f"{what} '{name}'"
            else:
                label = f"{what} #{part + 1}"
            depth = i + 1
        elif i == 1 and parent in _NAMED_MAPS:
            label, depth = f"{_NAMED_MAPS[parent]} '{part}'", i + 1
            outer = label
    if outer and label != outer:
        label = f"{outer}, {label}"  # template 'nav', transition 'Go<from>'
    return label, depth


def _element(data: Any, loc: tuple) -> str:
    """'transition 'GoL1'' for a path into a list of named elements, else ''."""
    return _element_at(data, loc)[0]


def _show(value: Any) -> str:
    """A user's value as they would write it (short)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (dict, list)):
        text = json.dumps(value, ensure_ascii=False, default=str)
        return text if len(text) <= 40 else text[:37] + "..."
    return repr(value)


def _known_fields() -> frozenset[str]:
    names: set[str] = set()
    seen: set[type] = set()

    def visit(tp: Any) -> None:
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if tp in seen:
                return
            seen.add(tp)
            for fname, f in tp.model_fields.items():
                names.add(fname)
                if f.alias:
                    names.add(f.alias)
                visit(f.annotation)
            return
        for arg in typing.get_args(tp):
            visit(arg)

    for model in KINDS.values():
        visit(model)
    return frozenset(names)


_FIELDS = _known_fields()


def _fields_of(model: Any, loc: tuple) -> list[str]:
    """Field names (as written in files) of the model that ``loc`` points at, if any."""
    tp = model
    for part in loc:
        tp = _step(tp, part)
        if tp is None:
            return []
    tp = _step(tp, None)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [f.alias or n for n, f in tp.model_fields.items()]
    return []


def _step(tp: Any, part: Any) -> Any:
    """The type inside ``tp`` at ``part`` (``None``: only unwrap Optional/Annotated)."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            arms = [a for a in typing.get_args(tp) if a is not type(None)
                    and typing.get_origin(a) is not typing.Literal]
            if len(arms) != 1:
                return None
            tp = arms[0]
        else:
            break
    if part is None:
        return tp
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        for n, f in tp.model_fields.items():
            if part in (n, f.alias):
                return f.annotation
        return None
    origin = typing.get_origin(tp)
    if origin is list and isinstance(part, int):
        return typing.get_args(tp)[0]
    if origin is dict:
        return typing.get_args(tp)[1]
    return None


def _strip_tags(data: Any, loc: tuple) -> tuple[tuple, bool]:
    """``loc`` without pydantic's union-member tags (``int``, ``literal['all']``, ...)."""
    out: list = []
    node: Any = data
    tagged = False
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(part, str) and part in _FIELDS:
            node = None
        elif isinstance(part, int):
            node = None
        else:
            tagged = True  # a union member's tag: not a place in the file
            continue
        out.append(part)
    return tuple(out), tagged


_EXPECTED = {"list_type": "a list", "string_type": "a string", "int_type": "an integer",
             "int_parsing": "an integer", "int_from_float": "an integer", "float_type": "a number",
             "float_parsing": "a number", "dict_type": "a mapping", "model_type": "a mapping",
             "model_attributes_type": "a mapping", "bool_type": "true or false",
             "bool_parsing": "true or false", "none_required": "null"}
_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"),
           "less_than": ("<", "lt"), "less_than_equal": ("<=", "le")}
_SHORTHAND = {"PlaceSpec": "a place name or a mapping", "NodeSpec": "a node name or a mapping",
              "ActionSpec": "an action name or a mapping"}


def _say(e: dict) -> str:
    """A pydantic error as a short sentence ('must be > 0')."""
    kind, ctx = e["type"], e.get("ctx") or {}
    got = e.get("input")
    if kind == "invalid_key":
        return f"key {_show(got)} must be a string (put it in quotes)"
    if kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        bound = ctx.get(key)
        if isinstance(bound, float) and bound.is_integer():
            bound = int(bound)
        text = f"must be {op} {bound}"
    elif kind == "string_too_short":
        text = "must not be empty"
    elif kind == "model_type" and ctx.get("class_name") in _SHORTHAND:
        text = f"must be {_SHORTHAND[ctx['class_name']]}"
    elif kind in _EXPECTED:
        text = f"must be {_EXPECTED[kind]}"
    else:
        text = e["msg"].removeprefix("Value error, ").replace("Input should be", "must be")
    if kind in ("string_type", "model_type") and isinstance(got, (bool, int, float)):
        return f"{text} (got {_show(got)}: put names that look like numbers or booleans in quotes)"
    if "(got " not in text and "input" in e and kind not in ("missing", "value_error", "set_error",
                                                            "arc_list"):
        text += " (the value is empty)" if got is None else f" (got {_show(got)})"
    return text


def _expected(e: dict) -> str:
    kind, ctx = e["type"], e.get("ctx") or {}
    if kind == "literal_error":
        return str(ctx.get("expected", "")).replace(" or ", ", ")
    if kind == "model_type" and ctx.get("class_name") in _SHORTHAND:
        return _SHORTHAND[ctx["class_name"]]
    return _EXPECTED.get(kind) or e["msg"].removeprefix("Value error, ").replace("Input should be ", "")


def validation_errors(exc: ValidationError, source: Source, model: Any = None) -> GspnrErrors:
    """One located line per problem pydantic found (union alternatives merged into one)."""
    groups: dict[tuple, list[dict]] = {}
    unions: set[tuple] = set()
    for e in exc.errors():
        loc, tagged = _strip_tags(source.data, tuple(e["loc"]))
        at = (e.get("ctx") or {}).get("at")
        if isinstance(at, tuple):
            loc += at
        groups.setdefault(loc, []).append(e)
        if tagged:
            unions.add(loc)
    # an alternative of a union that got further (deeper) explains the problem better
    for loc in list(unions):
        if any(other != loc and other[:len(loc)] == loc for other in unions):
            groups.pop(loc, None)
    out: list[GspnrError] = []
    items = [(loc, errs) for loc, errs in groups.items() if loc in unions and len(errs) > 1] + \
            [(loc, [e]) for loc, errs in groups.items() if not (loc in unions and len(errs) > 1) for e in errs]
    order = {loc: i for i, loc in enumerate(groups)}
    items.sort(key=lambda item: order[item[0]])  # file order as pydantic reports it
    for loc, errs in items:
        label, depth = _element_at(source.data, loc)
        inner = [p for p in loc[depth:] if isinstance(p, str)]
        e = errs[0]
        if e["type"] == "extra_forbidden":
            field = inner[-1] if inner else str(loc[-1])
            text = f"unknown field '{field}'"
            allowed = _fields_of(model, loc[:-1]) if model is not None else []
            close = difflib.get_close_matches(field, allowed, n=1, cutoff=0.6)
            if close:
                text += f" (did you mean '{close[0]}'?)"
        elif e["type"] == "missing":
            text = f"missing field '{inner[-1] if inner else loc[-1]}'"
        else:
            if len(errs) > 1:
                expected = list(dict.fromkeys(_expected(x) for x in errs))
                got = e.get("input")
                text = "must be " + " or ".join(expected) + (f" (got {_show(got)})" if got is not None else "")
            else:
                text = _say(e)
            if e["type"] == "invalid_key":
                inner = inner[:-1]
            if len(inner) >= 2 and inner[-2] in _ARC_KEYS:
                text = f"{inner[-2]}: weight of place '{inner[-1]}' {text}"
            elif inner:
                text = f"{'.'.join(inner)}: {text}"
        out.append(source.error(loc, f"{label}: {text}" if label else text))
        if len(out) >= 20:
            break
    return GspnrErrors(out)


_NOT_GSPNR = "expected a mapping with 'kind: net', 'kind: map' or 'kind: mission'"


RULES_KIND = "policy-rules"  # handcrafted policies (gspnr_cli.io.rules)
EXECUTION_KIND = "execution"  # execution configs (gspnr_cli.io.execution)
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
            what = "a list" if isinstance(data, list) else f"{_show(data)}"
            raise source.error((), f"not a gspnr file: {_NOT_GSPNR}, got {what}")
        if "kind" in data and not isinstance(data["kind"], str):
            raise source.error(("kind",), f"kind: must be net, map or mission (got {_show(data['kind'])})")
        kind = infer_kind(data)
        if kind is None:
            raise source.error((), "not a gspnr file: add 'kind: net', 'kind: map' or 'kind: mission' "
                               "(no 'kind' and none of the fields of a net, map or mission)")
        if kind in CHECKED_LATER:  # checked against a net when used (gspnr_cli.io.rules, .execution)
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


def net_from_documents(doc: Document, map_doc: Document | None = None) -> Net:
    """The net a document describes (a mission is composed over ``map_doc`` or its own map)."""
    from gspnr_cli.model.compose import compose_mission, compose_net_file

    if doc.kind in ("net.json", "pnpro", "pnml"):
        return doc.model
    if doc.kind == "net":
        return compose_net_file(doc.model, doc.source)
    if doc.kind == "map":
        raise doc.source.error((), "this is a map: compose a mission over it (gspnr compose MISSION --map MAP)")
    if doc.kind == RULES_KIND:
        raise doc.source.error((), "this is a policy-rules file, not a net: use it with "
                                   "gspnr simulate/evaluate NET --policy FILE")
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
    """Any net source as a :class:`Net`: a net.json, a hand-written net, or a mission (+ map)."""
    doc = load_document(path)
    map_doc = load_document(map_path, expect="map") if map_path else None
    return net_from_documents(doc, map_doc)


__all__ += ["MapFile", "MissionFile", "NetFile"]
