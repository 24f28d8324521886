"""TOML with the line and column of every element: a linear scan checks its shape within the
:mod:`~gspnr_cli.io.limits` before :mod:`tomllib` reads it."""

from __future__ import annotations

import bisect
import re
import tomllib

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.limits import Limits, depth_error, nodes_error
from gspnr_cli.io.positions import line_col
from gspnr_cli.model.located import Loc, Source

__all__ = ["parse_toml"]


_TOML_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)")
_TOML_END = re.compile(r"\s*\(at end of document\)")
_TOML_BARE = re.compile(r"[A-Za-z0-9_-]+")
_TOML_SCALAR = re.compile(r"[^,\]\}\s#]+(?: [0-9][^,\]\}\s#]*)?")  # numbers, booleans, dates
_TOML_LINE_KEY = re.compile(r"\s*([A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')")


# the tokens of a TOML text that matter to its shape; every alternative matches up to the end
# of a line (or of the text) at the latest, so the scan stays linear even on broken strings
_TOML_TOKEN = re.compile(r'''
      (\n)
    | \#[^\n]*
    | ( """(?:[^"\\]++|\\[\s\S]|"(?!""))*+(?:"{3,5}|\Z)
      | \'\'\'[\s\S]*?(?:\'\'\'\'{0,2}|\Z)
      | "(?:[^"\\\n]++|\\[\s\S])*+(?:"|$)
      | '[^'\n]*+(?:'|$)
      | [^\s"'\#\[\]{},=.]++ )
    | ([\[\]{},=.])
    ''', re.VERBOSE | re.MULTILINE)

# states of the TOML check
_KEY, _KEY_DOT, _KEY_END, _VALUE, _ITEM, _AFTER, _HEADER, _HEADER_END = range(8)


def _check_toml(name: str, text: str, lim: Limits) -> None:
    """Check a TOML text against the depth and element limits in one linear scan of its
    tokens, before :mod:`tomllib` (which recurses on nested arrays and inline tables). Depth
    counts the tables of headers and dotted keys as well as arrays and inline tables, the
    top-level table being level 1. Elements: the top-level table, the parts of keys and
    headers, values, array items. Tokens out of place are skipped: tomllib reports them."""
    state = _KEY
    cur = 1  # depth of the innermost table or array a key or an item would be in
    key_parts = 0
    header_parts = 0
    header_at = 0
    aot = False
    stack: list[tuple[str, int, int]] = []  # open '[' or '{' in values: (char, cur, key_parts) outside
    nodes = 1  # the top-level table
    for m in _TOML_TOKEN.finditer(text):
        newline, word, punct = m.groups()
        if newline is not None:
            if not stack:
                state, key_parts = _KEY, 0
            continue
        if word is not None:
            if state == _KEY or state == _KEY_DOT:
                key_parts = 1 if state == _KEY else key_parts + 1
                if cur + key_parts - 1 > lim.depth:  # a dotted key's tables
                    raise depth_error(name, *line_col(text, m.start()), lim)
                state = _KEY_END
            elif state == _VALUE or state == _ITEM:
                state = _AFTER
            elif state == _HEADER and header_parts == 0:
                header_parts = 1
                continue
            else:
                continue
            nodes += 1
            if nodes > lim.nodes:
                raise nodes_error(name, *line_col(text, m.start()), lim)
            continue
        if punct is None:
            continue  # a comment
        if punct == "[" or punct == "{":
            if state == _VALUE or state == _ITEM:
                depth = cur + key_parts if state == _VALUE else cur + 1
                if depth > lim.depth:
                    raise depth_error(name, *line_col(text, m.start()), lim)
                stack.append((punct, cur, key_parts))
                cur, key_parts = depth, 0
                state = _ITEM if punct == "[" else _KEY
                nodes += 1
                if nodes > lim.nodes:
                    raise nodes_error(name, *line_col(text, m.start()), lim)
            elif punct == "[" and state == _KEY and not stack:
                state, header_parts, header_at, aot = _HEADER, 0, m.start(), False
            elif punct == "[" and state == _HEADER and header_parts == 0:
                aot = True
        elif punct == "." :
            if state == _KEY_END:
                state = _KEY_DOT
            elif state == _HEADER:
                header_parts += 1
                if 1 + header_parts + aot > lim.depth:
                    raise depth_error(name, *line_col(text, m.start()), lim)
        elif punct == "=":
            if state == _KEY_END:
                state = _VALUE
        elif punct == ",":
            if stack:
                state, key_parts = (_ITEM, 0) if stack[-1][0] == "[" else (_KEY, 0)
        elif punct == "]" and state == _HEADER:
            cur = 1 + header_parts + aot  # the table a header opens (an element of an array: +1)
            if cur > lim.depth:
                raise depth_error(name, *line_col(text, header_at), lim)
            nodes += header_parts
            if nodes > lim.nodes:
                raise nodes_error(name, *line_col(text, header_at), lim)
            state = _HEADER_END
        elif stack and (punct == "]") == (stack[-1][0] == "["):  # the closing bracket
            _, cur, key_parts = stack.pop()
            state = _AFTER


def parse_toml(name: str, text: str, lim: Limits) -> Source:
    _check_toml(name, text, lim)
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
