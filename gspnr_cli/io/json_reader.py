"""JSON with the line and column of every element, checked within the :mod:`~gspnr_cli.io.limits`
before :mod:`json` reads it."""

from __future__ import annotations

import json
import re

import yaml

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.limits import Limits, depth_error, nodes_error
from gspnr_cli.io.positions import Positions, line_col
from gspnr_cli.io.yaml_reader import SafeLoader, walk_yaml
from gspnr_cli.model.located import Source

__all__ = ["parse_json"]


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
                raise depth_error(name, *line_col(text, i), lim)
        elif c == "]" or c == "}":
            depth -= 1
            i += 1
            continue
        elif c == '"':
            return
        nodes += 1  # a container's first item, the item after a comma, the value after a key
        if nodes > lim.nodes:  # at that element
            raise nodes_error(name, *line_col(text, _JSON_BLANK.match(text, i + 1).end()), lim)
        i += 1


def parse_json(name: str, text: str, lim: Limits) -> Source:
    _check_json(name, text, lim)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GspnrError(f"invalid JSON: {exc.msg}", name, exc.lineno, exc.colno) from None
    # JSON is YAML: reuse the YAML walker for positions (cheap for our artifact sizes)
    positions = Positions({(): (1, 1)})
    if len(text) < 300_000:
        try:
            node = yaml.compose(text, Loader=SafeLoader)
            if node is not None:
                walk_yaml(name, node, (), positions)
        except (yaml.YAMLError, GspnrError):
            pass
    return Source(name, text, data, positions, "json")
