"""pydantic validation errors as located one-line messages in model terms: ``file:line:col:
place 'P1': rate must be > 0``, with "did you mean" for unknown fields."""

from __future__ import annotations

import json
import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationError

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.io.source import Source
from gspnr_cli.model.names import closest
from gspnr_cli.model.spec import KINDS

__all__ = ["say", "show", "validation_errors"]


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


def show(value: Any) -> str:
    """A user's value as they would write it (short)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (dict, list)):
        text = json.dumps(value, ensure_ascii=False, default=str)
        return text if len(text) <= 40 else text[:37] + "..."
    return repr(value)


def _known_fields(models: Any = None) -> frozenset[str]:
    """Every field name (and alias) of the file models (``models``: default, the net, map and
    mission files) and of the models they nest."""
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

    for model in (KINDS.values() if models is None else models):
        visit(model)
    return frozenset(names)


_FIELDS = _known_fields()
_MODEL_FIELDS: dict[type, frozenset[str]] = {}


def _fields_for(model: Any) -> frozenset[str]:
    """The known field names when validating against ``model`` (another file kind's, e.g. an
    execution config's, besides the net, map and mission fields)."""
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        return _FIELDS
    if model not in _MODEL_FIELDS:
        _MODEL_FIELDS[model] = _FIELDS | _known_fields([model])
    return _MODEL_FIELDS[model]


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


def _strip_tags(data: Any, loc: tuple, fields: frozenset[str] = _FIELDS) -> tuple[tuple, bool]:
    """``loc`` without pydantic's union-member tags (``int``, ``literal['all']``, ...)."""
    out: list = []
    node: Any = data
    tagged = False
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(part, str) and part in fields:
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


def say(e: dict) -> str:
    """A pydantic error as a short sentence ('must be > 0')."""
    kind, ctx = e["type"], e.get("ctx") or {}
    got = e.get("input")
    if kind == "invalid_key":
        return f"key {show(got)} must be a string (put it in quotes)"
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
        return f"{text} (got {show(got)}: put names that look like numbers or booleans in quotes)"
    if "(got " not in text and "input" in e and kind not in ("missing", "value_error", "set_error",
                                                            "arc_list"):
        text += " (the value is empty)" if got is None else f" (got {show(got)})"
    return text


def _expected(e: dict) -> str:
    kind, ctx = e["type"], e.get("ctx") or {}
    if kind == "literal_error":
        return str(ctx.get("expected", "")).replace(" or ", ", ")
    if kind == "model_type" and ctx.get("class_name") in _SHORTHAND:
        return _SHORTHAND[ctx["class_name"]]
    return _EXPECTED.get(kind) or e["msg"].removeprefix("Value error, ").replace("Input should be ", "")


def _unknown_first(errors: list[dict]) -> list[dict]:
    """pydantic's errors with, per element, its unknown fields before its missing ones (a
    misspelt field explains the missing one: ``sever`` for ``server``)."""
    def parent(e: dict) -> tuple:
        return tuple(e["loc"][:-1])

    unknown = {parent(e) for e in errors if e["type"] == "extra_forbidden"}
    first = [e for e in errors if e["type"] == "extra_forbidden"]
    rank = {id(e): i for i, e in enumerate(errors)}
    # an element's unknown field takes the place of its first error (file order kept otherwise)
    out: list[dict] = []
    placed: set[tuple] = set()
    for e in errors:
        if e["type"] == "extra_forbidden":
            continue
        key = parent(e)
        if key in unknown and key not in placed:
            out.extend(x for x in first if parent(x) == key)
            placed.add(key)
        out.append(e)
    out.extend(x for x in first if parent(x) not in placed)
    return sorted(out, key=lambda e: rank[id(e)]) if not unknown else out


def validation_errors(exc: ValidationError, source: Source, model: Any = None) -> GspnrErrors:
    """One located line per problem pydantic found (union alternatives merged into one)."""
    groups: dict[tuple, list[dict]] = {}
    unions: set[tuple] = set()
    fields = _fields_for(model)
    for e in _unknown_first(exc.errors()):
        loc, tagged = _strip_tags(source.data, tuple(e["loc"]), fields)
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
    suggested: set[tuple] = set()  # (element, field) an unknown field's "did you mean" named
    items.sort(key=lambda item: order[item[0]])  # file order as pydantic reports it
    for loc, errs in items:
        label, depth = _element_at(source.data, loc)
        inner = [p for p in loc[depth:] if isinstance(p, str)]
        e = errs[0]
        if e["type"] == "extra_forbidden":
            field = inner[-1] if inner else str(loc[-1])
            text = f"unknown field '{field}'"
            allowed = _fields_of(model, loc[:-1]) if model is not None else []
            close = closest(field, allowed)
            if close is not None:
                text += f" (did you mean '{close}'?)"
                suggested.add((loc[:-1], close))
        elif e["type"] == "missing":
            if (loc[:-1], loc[-1]) in suggested:  # the unknown field above is this one, misspelt
                continue
            text = f"missing field '{inner[-1] if inner else loc[-1]}'"
        else:
            if len(errs) > 1:
                expected = list(dict.fromkeys(_expected(x) for x in errs))
                got = e.get("input")
                text = "must be " + " or ".join(expected) + (f" (got {show(got)})" if got is not None else "")
            else:
                text = say(e)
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

