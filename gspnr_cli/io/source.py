"""Reading YAML, TOML and JSON documents with the line and column of every element.

A :class:`Source` keeps the parsed data together with a map from each element's path
(``("transitions", 3, "rate")``) to its 1-based ``(line, column)``, so later stages can name
the exact spot of a problem: ``models/x.yaml:12:7: transition 'Go': rate must be > 0``.
"""

from __future__ import annotations

import bisect
import json
import re
import sys
import tomllib
from pathlib import Path
from typing import Any

import yaml

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.located import Loc, Source

def read_bytes(path: str) -> tuple[str, bytes]:
    """Return ``(display name, bytes)`` of a file, ``-`` meaning standard input."""
    if path == "-":
        stream = getattr(sys.stdin, "buffer", None)
        return "<stdin>", stream.read() if stream is not None else sys.stdin.read().encode("utf-8")
    p = Path(path)
    if not p.exists():
        raise GspnrError("no such file", path)
    if p.is_dir():
        raise GspnrError("is a directory, expected a file", path)
    try:
        return path, p.read_bytes()
    except OSError as exc:
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None


def read_text(path: str) -> tuple[str, str]:
    """Return ``(display name, text)`` of a file, ``-`` meaning standard input."""
    if path == "-":
        return "<stdin>", sys.stdin.read()
    name, data = read_bytes(path)
    try:
        return name, data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GspnrError(f"not UTF-8 text (byte {exc.start})", path) from None
    except OSError as exc:
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None


def parse(name: str, text: str, syntax: str | None = None) -> Source:
    """Parse ``text`` as YAML, TOML or JSON (by the file suffix, else by sniffing)."""
    if syntax is None:
        suffix = Path(name).suffix.lower()
        syntax = {".toml": "toml", ".json": "json", ".yaml": "yaml", ".yml": "yaml"}.get(suffix)
    if syntax is None:
        syntax = _sniff(text)
    if syntax == "toml":
        return _parse_toml(name, text)
    if syntax == "json":
        return _parse_json(name, text)
    return _parse_yaml(name, text)


def load(path: str, syntax: str | None = None) -> Source:
    name, text = read_text(path)
    return parse(name, text, syntax)


def _sniff(text: str) -> str:
    stripped = text.lstrip()
    if stripped.startswith("{"):
        return "json"
    # a TOML table header or `key = value` line before any YAML-looking `key:` line
    for line in stripped.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if re.match(r"^\[\[?[A-Za-z0-9_.\"' -]+\]\]?$", s) or re.match(r"^[A-Za-z0-9_\"'.-]+\s*=", s):
            return "toml"
        return "yaml"
    return "yaml"


# --- YAML -------------------------------------------------------------------------------

_CLoader = getattr(yaml, "CSafeLoader", None)
_NOT_YAML_PRINTABLE = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x84\x86-\x9f\ufffe\uffff]")


def _parse_yaml(name: str, text: str) -> Source:
    """Parse with libyaml when available (5x faster); any problem is re-parsed by the pure
    Python loader, whose messages and positions the error reports use."""
    if _CLoader is not None and not _NOT_YAML_PRINTABLE.search(text):
        try:
            loader = _CLoader(text)
            try:
                node = loader.get_single_node()
                data = loader.construct_document(node) if node is not None else None
            finally:
                loader.dispose()
            return _yaml_source(name, text, node, data)
        except (yaml.YAMLError, GspnrError):
            pass
    return _parse_yaml_python(name, text)


def _yaml_source(name: str, text: str, node: Any, data: Any) -> Source:
    positions: dict[Loc, tuple[int, int]] = {(): (1, 1)}  # an empty document: its first line
    if node is not None:
        positions[()] = (node.start_mark.line + 1, node.start_mark.column + 1)
        _walk_yaml(name, node, (), positions)
    return Source(name, text, data, positions, "yaml")


def _parse_yaml_python(name: str, text: str) -> Source:
    try:
        loader = yaml.SafeLoader(text)
    except yaml.reader.ReaderError as exc:  # a control character: checked before parsing starts
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        raise GspnrError(f"invalid YAML: character #x{exc.character:04x} is not allowed "
                         f"(control characters cannot appear in YAML)", name, line, col) from None
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.MarkedYAMLError as exc:
        raise _yaml_error(name, exc) from None
    except yaml.YAMLError as exc:
        raise GspnrError(f"invalid YAML: {exc}", name) from None
    finally:
        loader.dispose()
    return _yaml_source(name, text, node, data)


def _yaml_error(name: str, exc: yaml.MarkedYAMLError) -> GspnrError:
    """PyYAML's error at the spot it was found, saying where the unfinished construct began."""
    mark = exc.problem_mark or exc.context_mark
    problem = (exc.problem or exc.context or "invalid YAML").replace("'<stream end>'", "the end of the file")
    if exc.context and exc.problem:
        context = exc.context
        cm = exc.context_mark
        if cm is not None and mark is not None and (cm.line, cm.column) != (mark.line, mark.column):
            context += f" started at line {cm.line + 1}, column {cm.column + 1}"
        problem = f"{problem} ({context})"
    if "<block end>" in problem or "<block mapping start>" in problem:
        problem += "; check the indentation"
    return GspnrError(f"invalid YAML: {problem}", name,
                      mark.line + 1 if mark else None, mark.column + 1 if mark else None)


_STR_TAG = "tag:yaml.org,2002:str"


def _yaml_key(node: yaml.Node, constructor: yaml.SafeLoader) -> Any:
    """A mapping key as the loaded data has it (``1:`` is the int 1, ``on:`` is True)."""
    if not isinstance(node, yaml.ScalarNode):
        return str(node)
    if node.tag == _STR_TAG:
        return node.value
    try:
        return constructor.construct_object(node)
    except (yaml.YAMLError, ValueError, TypeError):
        return node.value


def _walk_yaml(name: str, node: yaml.Node, path: Loc, positions: dict,
               constructor: yaml.SafeLoader | None = None) -> None:
    if constructor is None:
        constructor = yaml.SafeLoader("")
    if isinstance(node, yaml.MappingNode):
        seen: dict = {}
        for key_node, value_node in node.value:
            key = _yaml_key(key_node, constructor)
            try:
                hash(key)
            except TypeError:
                key = str(key)
            where = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            if key == "<<" and key_node.tag == "tag:yaml.org,2002:merge":
                continue  # merged in by PyYAML: its keys have no place of their own here
            if key in seen:
                first = seen[key]
                raise GspnrError(f"duplicate key '{key_node.value}' (first at line {first[0]}, "
                                 f"column {first[1]})", name, *where)
            seen[key] = where
            positions[path + (key,)] = where
            _walk_yaml(name, value_node, path + (key,), positions, constructor)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            positions[path + (i,)] = (item.start_mark.line + 1, item.start_mark.column + 1)
            _walk_yaml(name, item, path + (i,), positions, constructor)


# --- TOML -------------------------------------------------------------------------------

_TOML_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)")
_TOML_END = re.compile(r"\s*\(at end of document\)")
_TOML_BARE = re.compile(r"[A-Za-z0-9_-]+")
_TOML_SCALAR = re.compile(r"[^,\]\}\s#]+(?: [0-9][^,\]\}\s#]*)?")  # numbers, booleans, dates
_TOML_LINE_KEY = re.compile(r"\s*([A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')")


def _parse_toml(name: str, text: str) -> Source:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(name, text, str(exc)) from None
    return Source(name, text, data, _toml_positions(text), "toml")


def _toml_error(name: str, text: str, msg: str) -> GspnrError:
    line: int | None
    col: int | None
    m = _TOML_AT.search(msg)
    if m:
        line, col = int(m.group(1)), int(m.group(2))
        msg = _TOML_AT.sub("", msg)
    elif _TOML_END.search(msg):
        # where tomllib gave up: the end of the text (like PyYAML's '<stream end>')
        line = text.count("\n") + 1
        col = len(text) - (text.rfind("\n") + 1) + 1
        msg = _TOML_END.sub("", msg) + " (at end of file)"
    else:
        line = col = None
    msg = msg.strip()
    if line is not None and msg.startswith("Cannot "):
        # "Cannot overwrite a value" / "Cannot declare ... twice": tomllib stands after the value;
        # point at the key (or table header) that repeats a definition instead
        lines = text.splitlines()
        if 0 < line <= len(lines):
            src = lines[line - 1]
            col = len(src) - len(src.lstrip()) + 1
            key = _TOML_LINE_KEY.match(src)
            if msg.startswith("Cannot overwrite a value") and key and "=" in src[key.end():]:
                msg = f"duplicate key {key.group(1).strip(chr(34) + chr(39))!r} (cannot overwrite a value)"
    return GspnrError(f"invalid TOML: {msg}", name, line, col)


def _toml_positions(text: str) -> dict[Loc, tuple[int, int]]:
    """Line/column of every TOML table, key and array element (``[[x]]`` elements included).

    ``text`` has already been parsed by :mod:`tomllib`, so it is valid TOML; the scanner only
    tracks where things are. Positions are best effort: on any surprise the ones found so far
    are kept.
    """
    scanner = _TomlScanner(text)
    try:
        scanner.document()
    except (IndexError, ValueError, AttributeError, tomllib.TOMLDecodeError):
        pass
    return scanner.positions


class _TomlScanner:
    """Walks a valid TOML text, recording the position of each element path."""

    def __init__(self, text: str):
        self.s = text
        self.i = 0
        self.n = len(text)
        self.line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self.positions: dict[Loc, tuple[int, int]] = {(): (1, 1)}
        self.aot: dict[Loc, int] = {}  # resolved path of an array of tables -> elements so far

    def at(self, offset: int) -> tuple[int, int]:
        line = bisect.bisect_right(self.line_starts, offset) - 1
        return line + 1, offset - self.line_starts[line] + 1

    def skip(self, newlines: bool = True) -> None:
        """Skip blanks and comments (and newlines unless told otherwise)."""
        s, n = self.s, self.n
        while self.i < n:
            c = s[self.i]
            if c in " \t" or (newlines and c in "\r\n"):
                self.i += 1
            elif c == "#":
                end = s.find("\n", self.i)
                self.i = n if end < 0 else end
            else:
                break

    def document(self) -> None:
        table: Loc = ()
        while True:
            self.skip()
            if self.i >= self.n:
                return
            if self.s[self.i] == "[":
                table = self.header()
            else:
                self.keyval(table)

    def header(self) -> Loc:
        start = self.i
        aot = self.s.startswith("[[", self.i)
        self.i += 2 if aot else 1
        names = [name for name, _ in self.key()]
        self.skip(newlines=False)
        self.i += 2 if aot else 1  # ']]' or ']'
        path: Loc = ()
        for k, name in enumerate(names):
            path += (name,)
            if k < len(names) - 1 and path in self.aot:
                path += (self.aot[path] - 1,)  # a table inside the current element of an array
        pos = self.at(start)
        if aot:
            index = self.aot.get(path, 0)
            self.aot[path] = index + 1
            path += (index,)
        for k in range(1, len(path)):
            self.positions.setdefault(path[:k], pos)
        self.positions[path] = pos
        return path

    def key(self) -> list[tuple[str, int]]:
        """A (dotted) key: its parts and the offset of each."""
        parts: list[tuple[str, int]] = []
        s = self.s
        while True:
            self.skip(newlines=False)
            start = self.i
            if s[start] in "\"'":
                self.string()
                raw = s[start:self.i]
                name = tomllib.loads(f"k = {raw}")["k"]
            else:
                m = _TOML_BARE.match(s, start)
                if m is None:
                    raise ValueError("not a key")
                name = m.group(0)
                self.i = m.end()
            parts.append((name, start))
            self.skip(newlines=False)
            if self.i < self.n and s[self.i] == ".":
                self.i += 1
                continue
            return parts

    def keyval(self, base: Loc) -> None:
        path = base
        for name, offset in self.key():
            path += (name,)
            self.positions.setdefault(path, self.at(offset))
        self.positions[path] = self.at(offset)
        self.skip(newlines=False)
        if self.s[self.i] != "=":
            raise ValueError("expected '='")
        self.i += 1
        self.skip(newlines=False)
        self.value(path)

    def value(self, path: Loc) -> None:
        c = self.s[self.i]
        if c == "[":
            self.i += 1
            index = 0
            while True:
                self.skip()
                if self.s[self.i] == "]":
                    self.i += 1
                    return
                self.positions[path + (index,)] = self.at(self.i)
                self.value(path + (index,))
                self.skip()
                if self.s[self.i] == ",":
                    self.i += 1
                    index += 1
        elif c == "{":
            self.i += 1
            while True:
                self.skip()
                if self.s[self.i] == "}":
                    self.i += 1
                    return
                self.keyval(path)
                self.skip()
                if self.s[self.i] == ",":
                    self.i += 1
        elif c in "\"'":
            self.string()
        else:
            m = _TOML_SCALAR.match(self.s, self.i)
            if m is None:
                raise ValueError("not a value")
            self.i = m.end()

    def string(self) -> None:
        """Skip a basic, literal or multi-line string starting at the cursor."""
        s = self.s
        q = s[self.i]
        if s.startswith(q * 3, self.i):
            j = self.i + 3
            while True:
                if q == '"' and s[j] == "\\":
                    j += 2
                    continue
                if s.startswith(q * 3, j):
                    j += 3
                    while j < self.n and s[j] == q:  # up to two quotes right before the closing ones
                        j += 1
                    self.i = j
                    return
                j += 1
        j = self.i + 1
        while s[j] != q:
            j += 2 if (q == '"' and s[j] == "\\") else 1
        self.i = j + 1


# --- JSON -------------------------------------------------------------------------------

def _parse_json(name: str, text: str) -> Source:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GspnrError(f"invalid JSON: {exc.msg}", name, exc.lineno, exc.colno) from None
    # JSON is YAML: reuse the YAML walker for positions (cheap for our artifact sizes)
    positions: dict[Loc, tuple[int, int]] = {(): (1, 1)}
    if len(text) < 300_000:
        try:
            node = yaml.compose(text, Loader=yaml.SafeLoader)
            if node is not None:
                _walk_yaml(name, node, (), positions)
        except (yaml.YAMLError, GspnrError):
            pass
    return Source(name, text, data, positions, "json")
