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

import bisect
import gc
import json
import os
import re
import sys
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import yaml

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.located import Loc, Source

# --- limits -----------------------------------------------------------------------------

MAX_INPUT_BYTES = 64 * 1024 * 1024  # per input file (or standard input)
MAX_DEPTH = 100                     # nested collections (lists, mappings, tables)
MAX_NODES = 2_000_000               # elements of one document as written (each counted once)
MAX_ALIAS_NODES = 1_000_000         # elements YAML aliases (and merge keys) add to a document

_LIMIT_VARS = {  # field of Limits: (environment variable, default)
    "input_bytes": ("GSPNR_MAX_INPUT_BYTES", MAX_INPUT_BYTES),
    "depth": ("GSPNR_MAX_DEPTH", MAX_DEPTH),
    "nodes": ("GSPNR_MAX_NODES", MAX_NODES),
    "alias_nodes": ("GSPNR_MAX_ALIAS_NODES", MAX_ALIAS_NODES),
}


@dataclass(frozen=True)
class Limits:
    """The input limits in force (docs/limits.md); :func:`limits` reads them."""

    input_bytes: int = MAX_INPUT_BYTES
    depth: int = MAX_DEPTH
    nodes: int = MAX_NODES
    alias_nodes: int = MAX_ALIAS_NODES


def limits() -> Limits:
    """The defaults, each overridden by its environment variable (a positive whole number)."""
    values = {}
    for field, (var, default) in _LIMIT_VARS.items():
        raw = os.environ.get(var, "").strip()
        if not raw:
            values[field] = default
            continue
        try:
            value = int(raw.replace("_", "").replace(",", ""))
        except ValueError:
            value = 0
        if value <= 0:
            raise GspnrError(f"environment variable {var} must be a positive whole number "
                             f"(got {raw[:40]!r}; the default is {default:,})")
        values[field] = value
    return Limits(**values)


class LimitError(GspnrError):
    """An input over one of the :class:`Limits`, reported like any input problem (exit 2)."""


def _size(n: int) -> str:
    if n < 1024 * 1024:
        return f"{n:,} bytes"
    mib = f"{n / (1024 * 1024):.1f}".removesuffix(".0")
    return f"{mib} MiB ({n:,} bytes)"


def _over(what: str, limit: str, var: str) -> str:
    """Every limit's message: ``<what>: over the limit of <limit> (set <var> to raise it)``."""
    return f"{what}: over the limit of {limit} (set {var} to raise it)"


def _size_error(name: str, what: str, limit: int) -> LimitError:
    return LimitError(_over(what, f"{_size(limit)} per input", "GSPNR_MAX_INPUT_BYTES"), name)


def _read_stdin(limit: int) -> bytes:
    """Standard input, reading no more than one byte past ``limit``."""
    stream = getattr(sys.stdin, "buffer", None)
    if stream is not None:
        data = stream.read(limit + 1)
    else:  # replaced by a text stream (embedding): characters, then their UTF-8 bytes
        data = sys.stdin.read(limit + 1).encode("utf-8")
    if len(data) > limit:
        raise _size_error("<stdin>", "standard input is too long", limit)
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
            raise _size_error(path, f"file is {_size(size)}", limit)
        with p.open("rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:  # also from exists(): a name too long, a loop of links
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None
    if len(data) > limit:
        raise _size_error(path, "file is too long", limit)
    return path, data


def read_text(path: str) -> tuple[str, str]:
    """Return ``(display name, text)`` of a file, ``-`` meaning standard input."""
    name, data = read_bytes(path)  # stdin as bytes too: checked as UTF-8 like a file
    try:
        return name, data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GspnrError(f"not UTF-8 text (byte {exc.start})", name) from None
    except OSError as exc:
        raise GspnrError(f"cannot read: {exc.strerror}", path) from None


def parse(name: str, text: str, syntax: str | None = None) -> Source:
    """Parse ``text`` as YAML, TOML or JSON (by the file suffix, else by sniffing), within the
    :class:`Limits`: they are checked before the text is turned into Python data."""
    lim = limits()
    if len(text) > lim.input_bytes:  # a text that did not come through read_text()
        raise _size_error(name, f"input is {len(text):,} characters", lim.input_bytes)
    if syntax is None:
        suffix = Path(name).suffix.lower()
        syntax = {".toml": "toml", ".json": "json", ".yaml": "yaml", ".yml": "yaml"}.get(suffix)
    if syntax is None:
        syntax = _sniff(text)
    try:
        with _gc_paused():  # millions of new objects, no cycles: collecting would be wasted time
            if syntax == "toml":
                return _parse_toml(name, text, lim)
            if syntax == "json":
                return _parse_json(name, text, lim)
            return _parse_yaml(name, text, lim)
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


def _lines(text: str, start: int = 0) -> Iterator[str]:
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
    for line in _lines(text, start):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if re.match(r"^\[\[?[A-Za-z0-9_.\"' -]+\]\]?$", s) or re.match(r"^[A-Za-z0-9_\"'.-]+\s*=", s):
            return "toml"
        return "yaml"
    return "yaml"


# --- YAML -------------------------------------------------------------------------------

# YAML 1.1 reads `1e-3` and `1e308` (no dot) as strings: these loaders read them, and every
# other YAML 1.2 float (`1.5e3`, `-.5`), as numbers. Ints stay ints (`1`, `1_000`, `0x1f`: no
# float form matches them) and `.inf`/`.nan` are as YAML defines them (non-finite numbers are
# refused where it matters, by the model's checks).
_FLOAT = re.compile(r'''^(?:[-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
                    |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$''', re.VERBOSE)
_FLOAT_TAG = "tag:yaml.org,2002:float"
_RESOLVERS = {first: [(tag, _FLOAT if tag == _FLOAT_TAG else regexp) for tag, regexp in resolvers]
              for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}


class _SafeLoader(yaml.SafeLoader):
    yaml_implicit_resolvers = _RESOLVERS


_CLoader: Any = None
if getattr(yaml, "CSafeLoader", None) is not None:
    class _CSafeLoader(yaml.CSafeLoader):  # type: ignore[misc,valid-type]
        yaml_implicit_resolvers = _RESOLVERS

    _CLoader = _CSafeLoader

_NOT_YAML_PRINTABLE = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x84\x86-\x9f\ufffe\uffff]")


def _parse_yaml(name: str, text: str, lim: Limits) -> Source:
    """Read with libyaml when available: the data straight from its events (:func:`_build_yaml`,
    no node tree), or, for what that does not read, its nodes (:func:`_parse_yaml_nodes`).
    The limits are checked on the events, before any node is built. The pure Python parser
    has the last word on what is wrong (its messages and positions are the ones reported):
    it reads the text again when libyaml finds a problem, unless the text is too long for
    that to be quick (:data:`_PYTHON_REREAD`: then libyaml's word is final)."""
    if _CLoader is None or _NOT_YAML_PRINTABLE.search(text):
        return _parse_yaml_python(name, text, lim)
    if len(text) > lim.nodes // 2 and _events(text) // 2 > lim.nodes:  # most likely too many:
        loader = _CLoader(text)  # say where, without building anything
        try:
            _check_yaml(name, loader, lim)
        except yaml.YAMLError:
            pass  # reported in turn below
        finally:
            loader.dispose()
    try:
        return _build_yaml(name, text, lim, _CLoader)
    except _Fallback:
        pass  # (outside the handler: the partial data is freed first)
    except LimitError:
        raise  # the same for both parsers: no need to read it all again, slowly
    except GspnrError as exc:  # a duplicate key
        _python_verdict(name, text, lim, exc)
    except yaml.YAMLError as exc:
        if len(text) > _PYTHON_REREAD:
            raise _libyaml_error(name, exc) from None
        return _parse_yaml_python(name, text, lim)
    return _parse_yaml_nodes(name, text, lim)


_PYTHON_REREAD = 4 * 1024 * 1024  # characters: the pure Python parser reads ~1 MiB/s


def _events(text: str) -> int:
    """How many events libyaml reads in ``text``, counted in C (40 MB/s): a document of N
    elements has between N and about 2N. 0 if the text is not valid YAML."""
    loader = _CLoader(text)
    try:
        return loader.raw_parse()
    except yaml.YAMLError:
        return 0
    finally:
        loader.dispose()


def _libyaml_error(name: str, exc: yaml.YAMLError) -> GspnrError:
    if isinstance(exc, yaml.MarkedYAMLError):
        return _yaml_error(name, exc)
    return GspnrError(f"invalid YAML: {exc}", name)


def _python_verdict(name: str, text: str, lim: Limits, exc: Exception) -> NoReturn:
    """Raise ``exc`` (libyaml read the text, then data or checks failed), unless the pure
    Python parser finds the text invalid: then its error, as before. Only its events are read
    (one pass, no nodes): the rest is the same Python code for both parsers."""
    if len(text) <= _PYTHON_REREAD:
        _python_loader(name, text, lambda loader: _check_yaml(name, loader, lim))
    if isinstance(exc, yaml.YAMLError):
        raise _libyaml_error(name, exc) from None
    raise exc


def _python_loader(name: str, text: str, read: Any) -> Any:
    """``read(loader)`` with the pure Python loader of ``text``, its errors located."""
    try:
        loader = _SafeLoader(text)
    except yaml.reader.ReaderError as exc:  # a control character: checked before parsing starts
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        raise GspnrError(f"invalid YAML: character #x{exc.character:04x} is not allowed "
                         f"(control characters cannot appear in YAML)", name, line, col) from None
    try:
        return read(loader)
    except yaml.MarkedYAMLError as exc:
        raise _yaml_error(name, exc) from None
    except yaml.YAMLError as exc:
        raise GspnrError(f"invalid YAML: {exc}", name) from None
    finally:
        loader.dispose()


def _parse_yaml_python(name: str, text: str, lim: Limits) -> Source:
    """The pure Python loader: the data from its events, or from its nodes (as libyaml's)."""
    try:
        return _python_loader(name, text, lambda loader: _build_yaml(name, text, lim, loader))
    except _Fallback:
        pass

    def from_nodes(loader: Any) -> Source:
        _check_yaml(name, loader, lim)
        loader = _SafeLoader(text)
        try:
            node = loader.get_single_node()
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
        return _yaml_source(name, text, node, data)

    return _python_loader(name, text, from_nodes)


class _Fallback(Exception):
    """:func:`_build_yaml` met what only the node path reads as before (tags, merge keys,
    complex keys, anchors used twice, several documents, a scalar that fails to construct)."""


_SEQ_TAG = "tag:yaml.org,2002:seq"
_MAP_TAG = "tag:yaml.org,2002:map"
_SCALAR_TAGS = {f"tag:yaml.org,2002:{t}": yaml.SafeLoader.yaml_constructors[f"tag:yaml.org,2002:{t}"]
                for t in ("null", "bool", "int", "float", "binary", "timestamp")}
_NO_KEY = object()


def _build_yaml(name: str, text: str, lim: Limits, loader: Any) -> Source:
    """The data and positions of a YAML document built from its events in one pass (those of
    ``loader``: libyaml's loader class, or a pure Python loader of the text),
    checking the limits as it goes (as :func:`_check_yaml`): the same data, positions and
    duplicate-key errors as composing, constructing and walking its nodes, without keeping
    a node per element (a third of the memory, a quarter of the time). An alias is the
    aliased object itself, as PyYAML makes it, and its positions a link (:class:`_Positions`).
    Raises :class:`_Fallback` on anything else, ``yaml.YAMLError`` on invalid YAML."""
    E = yaml.events
    scalar, alias, seq_start, map_start = E.ScalarEvent, E.AliasEvent, E.SequenceStartEvent, E.MappingStartEvent
    ends = (E.SequenceEndEvent, E.MappingEndEvent)
    wildcard = tuple(_RESOLVERS.get(None, ()))
    resolvers = {first: tuple(r) + wildcard for first, r in _RESOLVERS.items() if first is not None}
    ctor = _SafeLoader("")
    scalar_node = yaml.ScalarNode
    positions = _Positions({(): (1, 1)})
    links = positions.links
    anchors: dict[str, tuple] = {}  # anchor -> (object, path or None: a scalar, position, nodes, height)
    open_anchors: set[str] = set()
    # open collections: [object, path, is a mapping, pending key, its position, nodes, height, anchor, position]
    stack: list[list] = []
    root: Any = None
    nodes = added = documents = 0
    duplicate: GspnrError | None = None
    own = isinstance(loader, type)  # a loader class (libyaml's), else a loader to read from
    if own:
        loader = loader(text)
    try:
        get_event = loader.get_event
        while True:
            event = get_event()
            kind = type(event)
            frame = None
            target = None  # the path of an aliased collection
            if kind is scalar:
                mark = event.start_mark
                at = (mark.line + 1, mark.column + 1)
                nodes += 1
                if nodes > lim.nodes:
                    raise _nodes_error(name, *at, lim)
                value = event.value
                tag = event.tag
                if tag is None or tag == "!":
                    tag = _STR_TAG
                    if event.implicit[0]:
                        for t, regexp in resolvers.get(value[:1], wildcard):
                            if regexp.match(value):
                                tag = t
                                break
                if tag != _STR_TAG:
                    construct = _SCALAR_TAGS.get(tag)
                    if construct is None:
                        raise _Fallback
                    try:
                        value = construct(ctor, scalar_node(tag, value, mark, event.end_mark, event.style))
                    except Exception:  # noqa: BLE001 - the node path fails the same way, or earlier
                        raise _Fallback from None
                if event.anchor is not None:
                    if event.anchor in anchors or event.anchor in open_anchors:
                        raise _Fallback
                    anchors[event.anchor] = (value, None, at, 1, 0)
                if stack:
                    stack[-1][5] += 1
            elif kind is seq_start or kind is map_start:
                mark = event.start_mark
                at = (mark.line + 1, mark.column + 1)
                nodes += 1
                if nodes > lim.nodes:
                    raise _nodes_error(name, *at, lim)
                if len(stack) >= lim.depth:
                    raise _depth_error(name, *at, lim)
                tag = event.tag
                is_map = kind is map_start
                if tag is not None and tag != "!" and tag != (_MAP_TAG if is_map else _SEQ_TAG):
                    raise _Fallback
                value = {} if is_map else []
                anchor = event.anchor
                if anchor is not None:
                    if anchor in anchors or anchor in open_anchors:
                        raise _Fallback
                    open_anchors.add(anchor)
                frame = [value, None, is_map, _NO_KEY, None, 1, 1, anchor, at]
            elif kind in ends:
                value, path, _, _, _, size, height, anchor, at = stack.pop()
                if anchor is not None:
                    anchors[anchor] = (value, path, at, size, height)
                    open_anchors.discard(anchor)
                if stack:
                    top = stack[-1]
                    top[5] += size
                    top[6] = max(top[6], height + 1)
                continue
            elif kind is alias:
                a = event.anchor
                if a not in anchors:
                    raise _Fallback  # undefined, or recursive: the node path says which, in turn
                value, target, at, size, height = anchors[a]
                added += size
                if added > lim.alias_nodes:
                    raise _alias_error(name, a, size, added, lim, event.start_mark)
                if len(stack) + height > lim.depth:
                    raise _depth_error(name, *_at(event.start_mark), lim,
                                       f" (alias '*{a}' brings {height} levels)")
                if stack:
                    top = stack[-1]
                    top[5] += size
                    top[6] = max(top[6], height + 1)
            elif kind is E.DocumentStartEvent:
                documents += 1
                if documents > 1:
                    raise _Fallback  # the composer says there must be one
                continue
            elif event is None or kind is E.StreamEndEvent:
                break
            else:
                continue
            # place the new element: a key, a value, an item or the document itself
            if not stack:
                root = value
                path: Loc = ()
                positions[()] = at
            else:
                top = stack[-1]
                if top[2]:  # in a mapping
                    if top[3] is _NO_KEY:  # this is a key
                        if frame is not None or target is not None:
                            raise _Fallback  # a collection as a key: unhashable
                        if value in top[0] and duplicate is None:  # reported once the rest is read
                            if kind is alias:
                                raise _Fallback
                            first = positions[top[1] + (value,)]
                            duplicate = GspnrError(f"duplicate key '{event.value}' (first at line "
                                                   f"{first[0]}, column {first[1]})", name, *at)
                        top[3] = value
                        top[4] = at
                        continue
                    key = top[3]
                    top[0][key] = value
                    top[3] = _NO_KEY
                    path = top[1] + (key,)
                    positions[path] = top[4]
                else:
                    items = top[0]
                    path = top[1] + (len(items),)
                    items.append(value)
                    positions[path] = at
            if frame is not None:
                frame[1] = path
                stack.append(frame)
            elif target is not None:
                links[path] = target
    finally:
        if own:
            loader.dispose()
    if duplicate is not None:
        raise duplicate
    return Source(name, text, root, positions, "yaml")


def _parse_yaml_nodes(name: str, text: str, lim: Limits) -> Source:
    """libyaml's nodes, constructed and walked (the limits checked on its events first)."""
    problem: Exception | None = None
    parsed = False
    node = data = None
    loader = _CLoader(text)
    try:
        _check_yaml(name, loader, lim)
        loader.dispose()
        loader = _CLoader(text)
        node = loader.get_single_node()
        parsed = True
        data = loader.construct_document(node) if node is not None else None
        return _yaml_source(name, text, node, data)
    except LimitError:
        raise
    except (yaml.YAMLError, GspnrError) as exc:
        problem = exc.with_traceback(None)
    finally:
        loader.dispose()
    node = data = None
    if not parsed:  # the text failed: the Python parser says how
        if len(text) > _PYTHON_REREAD:
            raise _libyaml_error(name, problem) from None
        return _parse_yaml_python(name, text, lim)
    _python_verdict(name, text, lim, problem)  # the data failed: the same code for both parsers


def _yaml_source(name: str, text: str, node: Any, data: Any) -> Source:
    positions = _Positions({(): (1, 1)})  # an empty document: its first line
    if node is not None:
        positions[()] = (node.start_mark.line + 1, node.start_mark.column + 1)
        _walk_yaml(name, node, (), positions)
    return Source(name, text, data, positions, "yaml")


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


def _at(mark: Any) -> tuple[int, int]:
    return mark.line + 1, mark.column + 1


def _check_yaml(name: str, loader: Any, lim: Limits) -> None:
    """Check a YAML document against the limits, reading its events once, without recursion
    and without keeping them: its nesting depth, its number of nodes as written (scalars,
    sequences, mappings, keys included) and the nodes its aliases add when the data is built
    (``*a`` adds every node under ``&a``, aliases in there expanded). An alias inside the
    collection it names (recursive data) is refused too, once the rest is read. Syntax errors
    are the parser's, raised as it finds them; the composer's (an undefined alias, an anchor
    defined twice) are raised here where the composer would find them."""
    E = yaml.events
    scalar, alias, seq_start, map_start = E.ScalarEvent, E.AliasEvent, E.SequenceStartEvent, E.MappingStartEvent
    ends = (E.SequenceEndEvent, E.MappingEndEvent)
    anchors: dict[str, tuple[int, int]] = {}  # anchor -> (nodes under it, its height)
    marks: dict[str, Any] = {}  # anchor -> where it is defined
    stack: list[list] = []  # open collections: [nodes so far, height so far, anchor]
    open_anchors: set[str] = set()
    nodes = added = 0
    recursive: LimitError | None = None
    root_mark = None  # the first document's
    get_event = loader.get_event
    while True:
        event = get_event()
        kind = type(event)
        if kind is scalar or kind is seq_start or kind is map_start:
            if root_mark is None:
                root_mark = event.start_mark
            nodes += 1
            if nodes > lim.nodes:
                raise _nodes_error(name, *_at(event.start_mark), lim)
            anchor = event.anchor
            if anchor is not None:
                if anchor in marks:
                    raise yaml.composer.ComposerError(
                        f"found duplicate anchor {anchor!r}; first occurrence", marks[anchor],
                        "second occurrence", event.start_mark)
                marks[anchor] = event.start_mark
            if kind is scalar:
                if anchor is not None:
                    anchors[anchor] = (1, 0)
                if stack:
                    stack[-1][0] += 1
                continue
            if len(stack) >= lim.depth:
                raise _depth_error(name, *_at(event.start_mark), lim)
            stack.append([1, 1, anchor])
            if anchor is not None:
                open_anchors.add(anchor)
        elif kind in ends:
            size, height, anchor = stack.pop()
            if anchor is not None:
                anchors[anchor] = (size, height)
                open_anchors.discard(anchor)
            if stack:
                top = stack[-1]
                top[0] += size
                top[1] = max(top[1], height + 1)
        elif kind is alias:
            a = event.anchor
            if a in open_anchors:
                if recursive is None:
                    recursive = _recursive_error(name, a, event.start_mark)
                continue
            if a not in anchors:
                raise yaml.composer.ComposerError(None, None, f"found undefined alias {a!r}",
                                                  event.start_mark)
            size, height = anchors[a]
            added += size
            if added > lim.alias_nodes:
                raise _alias_error(name, a, size, added, lim, event.start_mark)
            if len(stack) + height > lim.depth:
                raise _depth_error(name, *_at(event.start_mark), lim,
                                   f" (alias '*{a}' brings {height} levels)")
            if stack:
                top = stack[-1]
                top[0] += size
                top[1] = max(top[1], height + 1)
        elif kind is E.DocumentStartEvent:
            if root_mark is not None:
                raise yaml.composer.ComposerError("expected a single document in the stream", root_mark,
                                                  "but found another document", event.start_mark)
        elif event is None or kind is E.StreamEndEvent:
            if recursive is not None:
                raise recursive
            return


def _alias_error(name: str, anchor: str, size: int, added: int, lim: Limits, mark: Any) -> LimitError:
    return LimitError(_over(f"alias '*{anchor}' adds {size:,} nodes ({added:,} added by aliases in all)",
                            f"{lim.alias_nodes:,} nodes added by aliases", "GSPNR_MAX_ALIAS_NODES"),
                      name, *_at(mark))


def _recursive_error(name: str, anchor: str, mark: Any) -> LimitError:
    return LimitError(f"alias '*{anchor}' is inside the collection it names: recursive data is "
                      f"not supported", name, *_at(mark))


def _depth_error(name: str, line: int | None, col: int | None, lim: Limits, why: str = "") -> LimitError:
    return LimitError(_over(f"nesting is too deep{why}", f"{lim.depth:,} levels", "GSPNR_MAX_DEPTH"),
                      name, line, col)


def _nodes_error(name: str, line: int | None, col: int | None, lim: Limits) -> LimitError:
    return LimitError(_over("too many elements in one document", f"{lim.nodes:,} elements",
                            "GSPNR_MAX_NODES"), name, line, col)


class _Positions(dict):
    """``path -> (line, column)``, where the paths through a YAML alias (or a merge key) lead to
    the aliased element: ``("b", "x")`` under ``b: *a`` is ``("a", "x")``. So each node's
    positions are recorded once however often it is referenced (:func:`_walk_yaml`)."""

    def __init__(self, *args: Any):
        super().__init__(*args)
        self.links: dict[Loc, Loc] = {}  # path of a reference -> path where the node was walked

    def _resolve(self, path: Loc) -> Loc | None:
        links = self.links
        if links:
            for k in range(len(path) - 1, 0, -1):
                target = links.get(path[:k])
                if target is not None:  # a walked path never passes through a reference
                    return target + path[k:]
        return None

    def __contains__(self, path: object) -> bool:
        if dict.__contains__(self, path):
            return True
        resolved = self._resolve(path) if isinstance(path, tuple) else None
        return resolved is not None and dict.__contains__(self, resolved)

    def __getitem__(self, path: Loc) -> tuple[int, int]:
        try:
            return dict.__getitem__(self, path)
        except KeyError:
            resolved = self._resolve(path) if isinstance(path, tuple) else None
            if resolved is None:
                raise
            return dict.__getitem__(self, resolved)

    def get(self, path: Loc, default: Any = None) -> Any:
        try:
            return self[path]
        except KeyError:
            return default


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
    """Record the position of every element under ``node`` (at ``path``) and refuse duplicate
    keys, in document order. Iterative, and each collection is walked once: one referenced
    again (an alias, a merge key) is linked to the path it was walked at (:class:`_Positions`)."""
    if constructor is None:
        constructor = _SafeLoader("")
    links = getattr(positions, "links", None)
    walked: dict[yaml.Node, Loc] = {}
    stack: list[tuple[Any, Loc, dict | None]] = []  # (children left, path, keys seen: mappings)

    def enter(child: yaml.Node, at: Loc) -> None:
        if isinstance(child, yaml.MappingNode):
            seen: dict | None = {}
        elif isinstance(child, yaml.SequenceNode):
            seen = None
        else:
            return
        first = walked.get(child)
        if first is not None and links is not None:
            links[at] = first
            return
        walked[child] = at
        stack.append((iter(child.value) if seen is not None else enumerate(child.value), at, seen))

    enter(node, path)
    while stack:
        children, at, seen = stack[-1]
        item = next(children, None)
        if item is None:
            stack.pop()
            continue
        if seen is None:  # a sequence
            i, child = item
            positions[at + (i,)] = (child.start_mark.line + 1, child.start_mark.column + 1)
            enter(child, at + (i,))
            continue
        key_node, value_node = item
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
        positions[at + (key,)] = where
        enter(value_node, at + (key,))


# --- TOML -------------------------------------------------------------------------------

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
                    raise _depth_error(name, *_line_col(text, m.start()), lim)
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
                raise _nodes_error(name, *_line_col(text, m.start()), lim)
            continue
        if punct is None:
            continue  # a comment
        if punct == "[" or punct == "{":
            if state == _VALUE or state == _ITEM:
                depth = cur + key_parts if state == _VALUE else cur + 1
                if depth > lim.depth:
                    raise _depth_error(name, *_line_col(text, m.start()), lim)
                stack.append((punct, cur, key_parts))
                cur, key_parts = depth, 0
                state = _ITEM if punct == "[" else _KEY
                nodes += 1
                if nodes > lim.nodes:
                    raise _nodes_error(name, *_line_col(text, m.start()), lim)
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
                    raise _depth_error(name, *_line_col(text, m.start()), lim)
        elif punct == "=":
            if state == _KEY_END:
                state = _VALUE
        elif punct == ",":
            if stack:
                state, key_parts = (_ITEM, 0) if stack[-1][0] == "[" else (_KEY, 0)
        elif punct == "]" and state == _HEADER:
            cur = 1 + header_parts + aot  # the table a header opens (an element of an array: +1)
            if cur > lim.depth:
                raise _depth_error(name, *_line_col(text, header_at), lim)
            nodes += header_parts
            if nodes > lim.nodes:
                raise _nodes_error(name, *_line_col(text, header_at), lim)
            state = _HEADER_END
        elif stack and (punct == "]") == (stack[-1][0] == "["):  # the closing bracket
            _, cur, key_parts = stack.pop()
            state = _AFTER


def _parse_toml(name: str, text: str, lim: Limits) -> Source:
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


# --- JSON -------------------------------------------------------------------------------

def _line_col(text: str, offset: int) -> tuple[int, int]:
    line_start = text.rfind("\n", 0, offset) + 1
    return text.count("\n", 0, line_start) + 1, offset - line_start + 1


# everything up to the next bracket, comma or colon outside strings (possessive: no backtracking)
_JSON_BLANK = re.compile(r"[ \t\r\n]*")
_JSON_SKIP = re.compile(r'(?:[^"\[\]{},:]++|"(?:[^"\\]++|\\.)*+")*+', re.DOTALL)


def _check_json(name: str, text: str, lim: Limits) -> None:
    """Check a JSON text against the depth and element limits in one linear scan of its
    brackets, commas and colons (strings skipped), before :func:`json.loads`. Counts the
    elements as written: members (key and value) and array items, each container and the
    top-level value. Stops at an unterminated string: ``json.loads`` says what is wrong."""
    skip = _JSON_SKIP.match
    n = len(text)
    depth = 0
    nodes = 1
    i = 0
    while True:
        i = skip(text, i).end()
        if i >= n:
            return
        c = text[i]
        if c == "[" or c == "{":
            depth += 1
            if depth > lim.depth:
                raise _depth_error(name, *_line_col(text, i), lim)
        elif c == "]" or c == "}":
            depth -= 1
            i += 1
            continue
        elif c == '"':
            return
        nodes += 1  # a container's first item, the item after a comma, the value after a key
        if nodes > lim.nodes:  # at that element
            raise _nodes_error(name, *_line_col(text, _JSON_BLANK.match(text, i + 1).end()), lim)
        i += 1


def _parse_json(name: str, text: str, lim: Limits) -> Source:
    _check_json(name, text, lim)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GspnrError(f"invalid JSON: {exc.msg}", name, exc.lineno, exc.colno) from None
    # JSON is YAML: reuse the YAML walker for positions (cheap for our artifact sizes)
    positions = _Positions({(): (1, 1)})
    if len(text) < 300_000:
        try:
            node = yaml.compose(text, Loader=_SafeLoader)
            if node is not None:
                _walk_yaml(name, node, (), positions)
        except (yaml.YAMLError, GspnrError):
            pass
    return Source(name, text, data, positions, "json")
