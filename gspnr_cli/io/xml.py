"""What the XML importers (GreatSPN ``.PNPRO``, PNML) share: safe parsing with element
positions, numbers and expressions over constants, arc accumulation, and the dispatch from a
file's root element to its importer (:func:`import_net`, :func:`import_xml`).

Parsing refuses DOCTYPE/ENTITY declarations (no entity expansion, no external entities).
Values are numbers or expressions (``+ - * /``, parentheses) over constants; naming a constant
the file does not declare is an error.
"""

from __future__ import annotations

import hashlib
import math
import re
import xml.etree.ElementTree as ET
import xml.parsers.expat as expat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

from gspnr_cli.errors import GspnrError, ParameterError, Spelled, literal
from gspnr_cli.model.net import ArcDef, PlaceDef

__all__ = ["ArcSet", "Constants", "XML_SUFFIXES", "XmlFile", "as_count", "evaluate", "is_xml_path",
           "looks_like_xml", "parse_xml", "place_def", "read_xml", "starts_like_xml", "unique_names"]

XML_SUFFIXES = (".pnpro", ".pnml", ".xml")


# --- XML with element lines (shared with gspnr_cli.io.pnml) -------------------------------------

@dataclass
class XmlFile:
    """A parsed XML file: its root element and the line/column where each element starts."""

    name: str  # as the user named it ("<stdin>" for -)
    data: bytes
    root: ET.Element
    positions: dict[int, tuple[int, int]] = field(default_factory=dict)  # id(element) -> (line, col)
    text: str = ""

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    def where(self, element: ET.Element | None) -> tuple[int | None, int | None]:
        if element is None:
            return None, None
        return self.positions.get(id(element), (None, None))

    def error(self, element: ET.Element | None, message: str) -> GspnrError:
        return GspnrError(message, self.name, *self.where(element))

    def parameter_error(self, element: ET.Element | None, template: str, *parameters: str) -> ParameterError:
        """A located :class:`ParameterError`: a reader's parameter (``page``, ``const``) is wrong."""
        return ParameterError(template, *parameters, file=self.name, line=self.where(element)[0],
                              col=self.where(element)[1])

    def provenance(self, fmt: str, **extra) -> dict:
        from gspnr_cli import __version__
        return {"tool": f"gspnr {__version__}", "sources": [{"path": self.name, "sha256": self.sha256}],
                "imported": {"format": fmt, **extra}}


def is_xml_path(path: str) -> bool:
    """Whether ``path`` names an XML net by its suffix (``.pnpro``, ``.pnml``, ``.xml``, any case)."""
    return Path(path).suffix.lower() in XML_SUFFIXES


def looks_like_xml(text: str | bytes) -> bool:
    """Whether a file's content starts like XML (after a byte order mark and blanks)."""
    if isinstance(text, bytes):
        for bom, encoding in ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be")):
            if text.startswith(bom):
                return text[len(bom):len(bom) + 512].decode(encoding, errors="ignore").lstrip().startswith("<")
        return text.lstrip(b" \t\r\n").startswith(b"<")
    return text.lstrip("\ufeff \t\r\n").startswith("<")


def starts_like_xml(path: str) -> bool:
    """Whether the file at ``path`` starts like XML (False when it cannot be read)."""
    try:
        with open(path, "rb") as f:
            return looks_like_xml(f.read(1024))
    except OSError:
        return False


def read_xml(path: str) -> XmlFile:
    """Read and parse an XML file (``-``: standard input)."""
    from gspnr_cli.io.source import read_bytes

    return parse_xml(*read_bytes(path))


#: How a net becomes JANI: the library's writer, the command line's command.
_JANI_EXPORT = Spelled("gspnr_cli.interop.jani.to_jani(net)", "gspnr export --format jani")


def parse_xml(name: str, data: bytes | str) -> XmlFile:
    """Parse XML with expat, recording element positions; DOCTYPE and ENTITY declarations are
    refused (no entity expansion, no external resources)."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    if not looks_like_xml(raw):
        if name.lower().endswith(".jani") or b'"jani-version"' in raw[:4096]:
            raise ParameterError("JANI is export-only ({}): import reads GreatSPN (.PNPRO, .net/.def) and PNML "
                                 "files", _JANI_EXPORT, file=name)
        raise GspnrError("not an XML file: expected a GreatSPN project (.PNPRO) or a PNML file", name, 1, 1)
    parser = expat.ParserCreate()
    parser.buffer_text = True
    try:
        parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    except (AttributeError, expat.ExpatError):  # pragma: no cover - very old expat
        pass
    builder = ET.TreeBuilder()
    positions: dict[int, tuple[int, int]] = {}

    def start(tag: str, attrs: dict) -> None:
        element = builder.start(tag.rsplit(":", 1)[-1], attrs)
        positions[id(element)] = (parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)

    def refuse(what: str) -> Callable:
        def handler(*_args) -> None:
            raise GspnrError(f"{what} declarations are not accepted in net files (refusing to expand "
                             f"entities)", name, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)
        return handler

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: builder.end(tag.rsplit(":", 1)[-1])
    parser.CharacterDataHandler = builder.data
    parser.StartDoctypeDeclHandler = refuse("DOCTYPE")
    parser.EntityDeclHandler = refuse("ENTITY")
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise GspnrError(f"invalid XML: {expat.ErrorString(exc.code)}", name, exc.lineno,
                         exc.offset + 1) from None
    root = builder.close()
    text = data if isinstance(data, str) else raw.decode("utf-8", errors="replace")
    return XmlFile(name, raw, root, positions, text)


_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op>[-+*/()]))")


class Constants:
    """The constants of a page or file: definitions, user overrides, resolved on first use."""

    def __init__(self, xml: XmlFile, scope: str):
        self.xml = xml
        self.scope = scope  # "page 'FMS'" / "this file": for messages
        self.defs: dict[str, tuple[str | None, str, ET.Element | None]] = {}  # name -> (text, type, element)
        self.overrides: dict[str, str] = {}
        self.values: dict[str, float] = {}
        self.used: set[str] = set()
        self._resolving: list[str] = []

    def declare(self, name: str, text: str | None, ctype: str, element: ET.Element, what: str) -> None:
        if not name:
            raise self.xml.error(element, f"{what} without a name")
        if name in self.defs:
            line = self.xml.where(self.defs[name][2])[0]
            raise self.xml.error(element, f"{what} '{name}' is declared twice"
                                          + (f" (first at line {line})" if line else ""))
        self.defs[name] = (text, ctype, element)

    def override(self, given: Mapping[str, str | float] | None, strict: bool) -> None:
        for k, v in (given or {}).items():
            if strict and k not in self.defs:
                known = ", ".join(sorted(self.defs)) or "none"
                raise ParameterError("{} " + literal(f"{k}: {self.scope} declares no constant '{k}' (declared: {known})"),
                                     "const", file=self.xml.name)
            if isinstance(v, bool) or not isinstance(v, (str, int, float)):
                raise ParameterError("{} " + literal(f"{k}: value must be a number (got {v!r})"), "const",
                                     file=self.xml.name)
            self.overrides[k] = repr(float(v)) if isinstance(v, (int, float)) else str(v)
        for k in self.overrides:  # a bad value is an error even if nothing uses the constant
            self.value(k, None, _Given(k))

    def value(self, name: str, element: ET.Element | None, context: str) -> float:
        if name in self.values:
            return self.values[name]
        if name in self._resolving:
            cycle = " -> ".join(self._resolving[self._resolving.index(name):] + [name])
            raise _context_error(self.xml, element, context, f"constants refer to each other in a cycle ({cycle})")
        if name in self.overrides:
            text, ctype, where, source = self.overrides[name], self.defs.get(name, (None, "", None))[1], None, \
                _Given(name)
        elif name in self.defs:
            text, ctype, where = self.defs[name]
            source = f"constant '{name}'"
            if text is None or not text.strip():
                raise self.xml.parameter_error(where, literal(f"template '{name}' has no value (no last-binding): "
                                                              f"give one with ") + "{} " + literal(f"{name}=VALUE"),
                                               "const")
        else:
            known = ", ".join(sorted(set(self.defs) | set(self.overrides)))
            raise _context_error(self.xml, element, context, f"unknown constant '{name}'"
                                + (f" (known: {known})" if known else " (none declared)"))
        self._resolving.append(name)
        try:
            v = evaluate(text, self, where, source)
        finally:
            self._resolving.pop()
        if ctype.upper() == "INTEGER" and v != math.floor(v):
            raise _context_error(self.xml, where, source, f"INTEGER constant '{name}' has the value {v:g}")
        self.values[name] = v
        return v

    def resolved(self) -> dict[str, float | int]:
        """The values of the constants the net uses and of the overrides, for the provenance."""
        return {k: (int(v) if float(v).is_integer() else v) for k, v in sorted(self.values.items())
                if k in self.used or k in self.overrides}


class _Given(str):
    """The context of a value given by the caller for constant ``name`` (``const``, the
    ``constants`` of the readers): it reads ``const NAME``, and its errors name the parameter,
    which the command line shows as its option (``--const NAME: ...``)."""

    name: str

    def __new__(cls, name: str) -> "_Given":
        self = super().__new__(cls, f"const {name}")
        self.name = name
        return self


def _context_error(xml: XmlFile | None, element: ET.Element | None, context: str, message: str) -> GspnrError:
    """``context: message``, located at ``element`` of ``xml`` when known; a
    :class:`~gspnr_cli.errors.ParameterError` when ``context`` is a :class:`_Given` value."""
    if isinstance(context, _Given):
        template = "{} " + literal(f"{context.name}: {message}")
        if xml is not None:
            return xml.parameter_error(element, template, "const")
        return ParameterError(template, "const")
    if xml is not None:
        return xml.error(element, f"{context}: {message}")
    return GspnrError(f"{context}: {message}")


def evaluate(text: str | None, constants: Constants | None, element: ET.Element | None, context: str) -> float:
    """A number or an expression (``+ - * /``, parentheses, constant names)."""
    xml = constants.xml if constants is not None else None

    def fail(msg: str) -> GspnrError:
        return _context_error(xml, element, context, msg)

    if text is None or not text.strip():
        raise fail("empty value")
    s = text.strip()
    if len(s) > 500:
        raise fail("expression too long")
    if "#" in s:
        raise fail(f"marking-dependent expression '{s}' is not supported")
    tokens: list[tuple[str, str]] = []
    pos = 0
    while pos < len(s):
        m = _TOKEN.match(s, pos)
        if m is None or m.end() == pos:
            if s[pos:].strip() == "":
                break
            raise fail(f"cannot read the value '{s}' (unsupported at '{s[pos:].strip()[:12]}'): expected a "
                       f"number or an expression of + - * / over constants")
        kind = m.lastgroup
        tokens.append((kind, m.group(kind)))
        pos = m.end()
    i = 0

    def peek() -> tuple[str, str] | None:
        return tokens[i] if i < len(tokens) else None

    def take() -> tuple[str, str]:
        nonlocal i
        if i >= len(tokens):
            raise fail(f"incomplete expression '{s}'")
        i += 1
        return tokens[i - 1]

    def expr() -> float:
        v = term()
        while peek() in (("op", "+"), ("op", "-")):
            op = take()[1]
            w = term()
            v = v + w if op == "+" else v - w
        return v

    def term() -> float:
        v = factor()
        while peek() in (("op", "*"), ("op", "/")):
            op = take()[1]
            w = factor()
            if op == "/" and w == 0:
                raise fail(f"division by zero in '{s}'")
            v = v * w if op == "*" else v / w
        return v

    def factor() -> float:
        kind, tok = take()
        if kind == "op" and tok in "+-":
            v = factor()
            return -v if tok == "-" else v
        if kind == "num":
            return float(tok)
        if kind == "name":
            if constants is None:
                raise fail(f"unknown constant '{tok}'")
            constants.used.add(tok)
            return constants.value(tok, element, context)
        if tok == "(":
            v = expr()
            if take() != ("op", ")"):
                raise fail(f"missing ')' in '{s}'")
            return v
        raise fail(f"unexpected '{tok}' in '{s}'")

    v = expr()
    if i != len(tokens):
        raise fail(f"unexpected '{tokens[i][1]}' in '{s}'")
    if not math.isfinite(v):
        raise fail(f"'{s}' is not a finite number")
    return v


def as_count(v: float, xml: XmlFile, element: ET.Element | None, context: str, minimum: int) -> int:
    if v != math.floor(v) or v < minimum or v > 2**53:
        need = "an integer >= 1" if minimum >= 1 else "an integer >= 0"
        raise xml.error(element, f"{context}: must be {need} (got {v:g})")
    return int(v)


def place_def(name: str, tokens: int) -> PlaceDef:
    """A place by the seed paper's convention: ``r.*`` is a resource, else a robot place."""
    if name.startswith("r."):
        return PlaceDef(name, tokens, "resource", None)
    return PlaceDef(name, tokens, "robot", "robot")


class ArcSet:
    """Arcs of an imported net: parallel input/output arcs add up, parallel inhibitors keep the
    smallest weight (the strongest condition)."""

    def __init__(self) -> None:
        self.weights: dict[tuple[str, str, str], int] = {}

    def add(self, place: str, transition: str, direction: str, weight: int) -> None:
        key = (place, transition, direction)
        if key in self.weights:
            old = self.weights[key]
            weight = min(old, weight) if direction == "inhibitor" else old + weight
        self.weights[key] = weight

    def defs(self) -> list[ArcDef]:
        return [ArcDef(p, t, d, w) for (p, t, d), w in self.weights.items()]


def unique_names(xml: XmlFile, named: Iterable[tuple[str, str, ET.Element]]) -> None:
    """Names must be unique among places and transitions together."""
    seen: dict[str, tuple[str, ET.Element]] = {}
    for what, name, element in named:
        if name in seen:
            first_what, first = seen[name]
            line = xml.where(first)[0]
            raise xml.error(element, f"{what} '{name}': the name is already used by a {first_what}"
                                     + (f" (line {line})" if line else ""))
        seen[name] = (what, element)


# --- GreatSPN PNPRO -----------------------------------------------------------------------------
