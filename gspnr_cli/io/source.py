"""Reading YAML, TOML and JSON documents with the line and column of every element.

A :class:`Source` keeps the parsed data together with a map from each element's path
(``("transitions", 3, "rate")``) to its 1-based ``(line, column)``, so later stages can name
the exact spot of a problem: ``models/x.yaml:12:7: transition 'Go': rate must be > 0``.

Hostile input is refused before the expensive step, whatever its shape: every input is read
under a size limit, and each document is checked for its nesting depth, its number of
elements and (YAML) the elements its aliases expand to by a linear, non-recursive scan before
it is turned into Python data (docs/limits.md). Going over a limit is a :class:`LimitError`,
a :class:`GspnrError` naming the file, the spot and the environment variable that raises it.
"""

from __future__ import annotations

import gc
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.json_reader import parse_json
from gspnr_cli.io.limits import LimitError, MAX_DEPTH, limits, size_error, size_text
from gspnr_cli.io.toml_reader import parse_toml
from gspnr_cli.io.yaml_reader import parse_yaml
from gspnr_cli.model.located import Source

__all__ = ["Source", "lines", "load", "parse", "read_bytes", "read_text"]


def _read_stdin(limit: int) -> bytes:
    """Standard input, reading no more than one byte past ``limit``."""
    stream = getattr(sys.stdin, "buffer", None)
    if stream is not None:
        data = stream.read(limit + 1)
    else:  # replaced by a text stream (embedding): characters, then their UTF-8 bytes
        data = sys.stdin.read(limit + 1).encode("utf-8")
    if len(data) > limit:
        raise size_error("<stdin>", "standard input is too long", limit)
    return data


def read_bytes(path: str) -> tuple[str, bytes]:
    """Return ``(display name, bytes)`` of a file, ``-`` meaning standard input.

    A file over the input size limit is refused before it is read when the system knows its
    size; reading stops one byte past the limit otherwise (pipes, devices, standard input)."""
    limit = limits().input_bytes
    if path == "-":
        return "<stdin>", _read_stdin(limit)
    p = Path(path)
    try:
        if not p.exists():
            raise GspnrError("no such file", path)
        if p.is_dir():
            raise GspnrError("is a directory, expected a file", path)
        size = p.stat().st_size
        if size > limit:
            raise size_error(path, f"file is {size_text(size)}", limit)
        with p.open("rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:  # also from exists(): a name too long, a loop of links
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None
    if len(data) > limit:
        raise size_error(path, "file is too long", limit)
    return path, data


def read_text(path: str) -> tuple[str, str]:
    """Return ``(display name, text)`` of a file, ``-`` meaning standard input."""
    name, data = read_bytes(path)  # stdin as bytes too: checked as UTF-8 like a file
    binary = _binary_kind(data)
    if binary is not None:
        raise GspnrError(binary, name)
    try:
        return name, data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GspnrError(f"not UTF-8 text (byte {exc.start})", name) from None
    except OSError as exc:
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None


def _binary_kind(data: bytes) -> str | None:
    """What a binary file given where text was expected is, when it is one of our artifacts."""
    if data[:4] != b"PK\x03\x04":
        return None
    import io
    import zipfile

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return "a zip archive, not a YAML, TOML or JSON file"
    if {"format.npy", "action.npy"} <= names:
        return ("this is a policy file (policy.npz), not a net: give the net it was solved for, "
                "and the policy with -p")
    return "a zip archive, not a YAML, TOML or JSON file"


def parse(name: str, text: str, syntax: str | None = None) -> Source:
    """Parse ``text`` as YAML, TOML or JSON (by the file suffix, else by sniffing), within the
    :class:`Limits`: they are checked before the text is turned into Python data."""
    lim = limits()
    if len(text) > lim.input_bytes:  # a text that did not come through read_text()
        raise size_error(name, f"input is {len(text):,} characters", lim.input_bytes)
    if syntax is None:
        suffix = Path(name).suffix.lower()
        syntax = {".toml": "toml", ".json": "json", ".yaml": "yaml", ".yml": "yaml"}.get(suffix)
    if syntax is None:
        syntax = _sniff(text)
    try:
        with _gc_paused():  # millions of new objects, no cycles: collecting would be wasted time
            if syntax == "toml":
                return parse_toml(name, text, lim)
            if syntax == "json":
                return parse_json(name, text, lim)
            return parse_yaml(name, text, lim)
    except RecursionError:  # a last resort: the depth checks keep parsers well within the stack
        raise LimitError(f"nesting is too deep to read (GSPNR_MAX_DEPTH is {lim.depth:,}, "
                         f"the default {MAX_DEPTH})", name) from None


@contextmanager
def _gc_paused() -> Iterator[None]:
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def load(path: str, syntax: str | None = None) -> Source:
    name, text = read_text(path)
    return parse(name, text, syntax)


_LINE_BREAK = re.compile("\r\n|[\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029]")  # as str.splitlines()


def lines(text: str, start: int = 0) -> Iterator[str]:
    """The lines of ``text[start:]`` one by one (``splitlines()`` would copy them all)."""
    for m in _LINE_BREAK.finditer(text, start):
        yield text[start:m.start()]
        start = m.end()
    if start < len(text):
        yield text[start:]


def _sniff(text: str) -> str:
    start = re.match(r"\s*", text).end()
    if text.startswith("{", start):
        return "json"
    # a TOML table header or `key = value` line before any YAML-looking `key:` line
    for line in lines(text, start):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if re.match(r"^\[\[?[A-Za-z0-9_.\"' -]+\]\]?$", s) or re.match(r"^[A-Za-z0-9_\"'.-]+\s*=", s):
            return "toml"
        return "yaml"
    return "yaml"
