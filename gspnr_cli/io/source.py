"""Reading YAML, TOML and JSON documents with the line and column of every element.

A :class:`Source` keeps the parsed data together with a map from each element's path
(``("transitions", 3, "rate")``) to its 1-based ``(line, column)``, so later stages can name
the exact spot of a problem: ``models/x.yaml:12:7: transition 'Go': rate must be > 0``.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gspnr_cli.errors import GspnrError

Loc = tuple  # a path of keys and indices into the document


@dataclass
class Source:
    """A parsed input document and where each of its elements stands in the file."""

    name: str  # as the user named it ("-" shows as "<stdin>")
    text: str
    data: Any
    positions: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    syntax: str = "yaml"

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    @property
    def directory(self) -> Path:
        return Path(".") if self.name == "<stdin>" else Path(self.name).parent

    def where(self, loc: Loc) -> tuple[int | None, int | None]:
        """Line and column of the deepest known element on the path ``loc``."""
        best: tuple[int | None, int | None] = (None, None)
        path: tuple = ()
        for part in loc:
            candidate = path + (part,)
            if candidate in self.positions:
                path = candidate
                best = self.positions[candidate]
            # parts the document does not have (pydantic union tags, defaults) are skipped
        if best == (None, None) and () in self.positions:
            best = self.positions[()]
        return best

    def error(self, loc: Loc, message: str) -> GspnrError:
        line, col = self.where(loc)
        return GspnrError(message, self.name, line, col)


def read_text(path: str) -> tuple[str, str]:
    """Return ``(display name, text)`` of a file, ``-`` meaning standard input."""
    if path == "-":
        return "<stdin>", sys.stdin.read()
    p = Path(path)
    if not p.exists():
        raise GspnrError("no such file", path)
    if p.is_dir():
        raise GspnrError("is a directory, expected a file", path)
    try:
        return path, p.read_text(encoding="utf-8")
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

def _parse_yaml(name: str, text: str) -> Source:
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem:
            problem = f"{exc.problem} ({exc.context})"
        raise GspnrError(f"invalid YAML: {problem}", name,
                         mark.line + 1 if mark else None, mark.column + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise GspnrError(f"invalid YAML: {exc}", name) from None
    finally:
        loader.dispose()
    positions: dict[Loc, tuple[int, int]] = {}
    if node is not None:
        positions[()] = (node.start_mark.line + 1, node.start_mark.column + 1)
        _walk_yaml(name, node, (), positions)
    return Source(name, text, data, positions, "yaml")


def _walk_yaml(name: str, node: yaml.Node, path: Loc, positions: dict) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: set = set()
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else str(key_node)
            if key in seen:
                raise GspnrError(f"duplicate key '{key}'", name, key_node.start_mark.line + 1,
                                 key_node.start_mark.column + 1)
            seen.add(key)
            positions[path + (key,)] = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            _walk_yaml(name, value_node, path + (key,), positions)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            positions[path + (i,)] = (item.start_mark.line + 1, item.start_mark.column + 1)
            _walk_yaml(name, item, path + (i,), positions)


# --- TOML -------------------------------------------------------------------------------

_TOML_AT = re.compile(r"\(at line (\d+), column (\d+)\)")
_TOML_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*(\]\]?)\s*(#.*)?$")
_TOML_KEY = re.compile(r"^(\s*)([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')(\s*\.\s*(?:[A-Za-z0-9_\-]+|\"[^\"]*\"))*\s*=")


def _parse_toml(name: str, text: str) -> Source:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = _TOML_AT.search(msg)
        line, col = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        raise GspnrError(f"invalid TOML: {_TOML_AT.sub('', msg).strip()}", name, line, col) from None
    return Source(name, text, data, _toml_positions(text), "toml")


def _split_dotted(key: str) -> list[str]:
    parts = re.findall(r"\"[^\"]*\"|'[^']*'|[^.\s]+", key)
    return [p[1:-1] if p[:1] in "\"'" else p for p in parts]


def _toml_positions(text: str) -> dict[Loc, tuple[int, int]]:
    """Line/column of TOML tables and keys (inline values share their key's line)."""
    positions: dict[Loc, tuple[int, int]] = {(): (1, 1)}
    counters: dict[tuple, int] = {}
    table: tuple = ()
    depth = 0  # brackets/braces open from a multi-line value: its lines hold no keys of ours
    for lineno, line in enumerate(text.splitlines(), start=1):
        if depth == 0:
            header = _TOML_HEADER.match(line)
            if header:
                keys = tuple(_split_dotted(header.group(2)))
                col = line.index("[") + 1
                if header.group(1) == "[[":
                    index = counters.get(keys, 0)
                    counters[keys] = index + 1
                    # resolve earlier array-of-tables parents to their current element
                    table = _resolve_aot(keys, counters) + (index,)
                else:
                    table = _resolve_aot(keys, counters)
                for n in range(1, len(table) + 1):
                    positions.setdefault(table[:n], (lineno, col))
                positions[table] = (lineno, col)
                continue
            key = _TOML_KEY.match(line)
            if key:
                dotted = line[: key.end() - 1].strip()
                loc = table + tuple(_split_dotted(dotted))
                positions[loc] = (lineno, len(key.group(1)) + 1)
                # an inline array of inline tables on this line: index its elements too
                value = line[key.end():]
                _index_inline(value, loc, lineno, key.end(), positions)
        depth += _bracket_delta(line)
        depth = max(depth, 0)
    return positions


def _resolve_aot(keys: tuple, counters: dict) -> tuple:
    resolved: tuple = ()
    for n in range(1, len(keys)):
        resolved += (keys[n - 1],)
        if keys[:n] in counters:
            resolved += (counters[keys[:n]] - 1,)
    return resolved + (keys[-1],) if keys else resolved


def _index_inline(value: str, loc: Loc, lineno: int, offset: int, positions: dict) -> None:
    stripped = value.lstrip()
    if not stripped.startswith("["):
        return
    index, level = 0, 0
    for i, ch in enumerate(value):
        if ch in "[{":
            level += 1
            if level == 2:
                positions.setdefault(loc + (index,), (lineno, offset + i + 1))
        elif ch in "]}":
            level -= 1
        elif ch == "," and level == 1:
            index += 1


def _bracket_delta(line: str) -> int:
    code = re.sub(r"\"(?:[^\"\\]|\\.)*\"|'[^']*'", "", line).split("#", 1)[0]
    if _TOML_HEADER.match(line):
        return 0
    return code.count("[") + code.count("{") - code.count("]") - code.count("}")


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
