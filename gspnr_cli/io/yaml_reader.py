"""YAML with the line and column of every element, checked within the :mod:`~gspnr_cli.io.limits`
(nesting depth, elements, the elements aliases add) by a linear, non-recursive scan before it
becomes Python data."""

from __future__ import annotations

import re
from typing import Any, NoReturn

import yaml

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.limits import LimitError, Limits, depth_error, nodes_error, over_limit
from gspnr_cli.io.positions import Positions
from gspnr_cli.model.located import Loc, Source

__all__ = ["SafeLoader", "parse_yaml", "parse_yaml_nodes", "parse_yaml_python", "walk_yaml"]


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


class SafeLoader(yaml.SafeLoader):
    yaml_implicit_resolvers = _RESOLVERS


_CLoader: Any = None
if getattr(yaml, "CSafeLoader", None) is not None:
    class _CSafeLoader(yaml.CSafeLoader):  # type: ignore[misc,valid-type]
        yaml_implicit_resolvers = _RESOLVERS

    _CLoader = _CSafeLoader

_NOT_YAML_PRINTABLE = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x84\x86-\x9f\ufffe\uffff]")


def parse_yaml(name: str, text: str, lim: Limits) -> Source:
    """Read with libyaml when available: the data straight from its events (:func:`_build_yaml`,
    no node tree), or, for what that does not read, its nodes (:func:`parse_yaml_nodes`).
    The limits are checked on the events, before any node is built. The pure Python parser
    has the last word on what is wrong (its messages and positions are the ones reported):
    it reads the text again when libyaml finds a problem, unless the text is too long for
    that to be quick (:data:`_PYTHON_REREAD`: then libyaml's word is final)."""
    if _CLoader is None or _NOT_YAML_PRINTABLE.search(text):
        return parse_yaml_python(name, text, lim)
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
        return parse_yaml_python(name, text, lim)
    return parse_yaml_nodes(name, text, lim)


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
        loader = SafeLoader(text)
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


def parse_yaml_python(name: str, text: str, lim: Limits) -> Source:
    """The pure Python loader: the data from its events, or from its nodes (as libyaml's)."""
    try:
        return _python_loader(name, text, lambda loader: _build_yaml(name, text, lim, loader))
    except _Fallback:
        pass

    def from_nodes(loader: Any) -> Source:
        _check_yaml(name, loader, lim)
        loader = SafeLoader(text)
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
    aliased object itself, as PyYAML makes it, and its positions a link (:class:`Positions`).
    Raises :class:`_Fallback` on anything else, ``yaml.YAMLError`` on invalid YAML."""
    E = yaml.events
    scalar, alias, seq_start, map_start = E.ScalarEvent, E.AliasEvent, E.SequenceStartEvent, E.MappingStartEvent
    ends = (E.SequenceEndEvent, E.MappingEndEvent)
    wildcard = tuple(_RESOLVERS.get(None, ()))
    resolvers = {first: tuple(r) + wildcard for first, r in _RESOLVERS.items() if first is not None}
    ctor = SafeLoader("")
    scalar_node = yaml.ScalarNode
    positions = Positions({(): (1, 1)})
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
                    raise nodes_error(name, *at, lim)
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
                    raise nodes_error(name, *at, lim)
                if len(stack) >= lim.depth:
                    raise depth_error(name, *at, lim)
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
                    raise depth_error(name, *_at(event.start_mark), lim,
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


def parse_yaml_nodes(name: str, text: str, lim: Limits) -> Source:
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
        return parse_yaml_python(name, text, lim)
    _python_verdict(name, text, lim, problem)  # the data failed: the same code for both parsers


def _yaml_source(name: str, text: str, node: Any, data: Any) -> Source:
    positions = Positions({(): (1, 1)})  # an empty document: its first line
    if node is not None:
        positions[()] = (node.start_mark.line + 1, node.start_mark.column + 1)
        walk_yaml(name, node, (), positions)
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
                raise nodes_error(name, *_at(event.start_mark), lim)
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
                raise depth_error(name, *_at(event.start_mark), lim)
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
                raise depth_error(name, *_at(event.start_mark), lim,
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
    return LimitError(over_limit(f"alias '*{anchor}' adds {size:,} nodes ({added:,} added by aliases in all)",
                            f"{lim.alias_nodes:,} nodes added by aliases", "GSPNR_MAX_ALIAS_NODES"),
                      name, *_at(mark))


def _recursive_error(name: str, anchor: str, mark: Any) -> LimitError:
    return LimitError(f"alias '*{anchor}' is inside the collection it names: recursive data is "
                      f"not supported", name, *_at(mark))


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


def walk_yaml(name: str, node: yaml.Node, path: Loc, positions: dict,
               constructor: yaml.SafeLoader | None = None) -> None:
    """Record the position of every element under ``node`` (at ``path``) and refuse duplicate
    keys, in document order. Iterative, and each collection is walked once: one referenced
    again (an alias, a merge key) is linked to the path it was walked at (:class:`Positions`)."""
    if constructor is None:
        constructor = SafeLoader("")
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
