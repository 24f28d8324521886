"""The input limits every reader works within, and the errors for going over them.

Each limit has a default and an environment variable that raises it (docs/limits.md); going over one is a
:class:`LimitError`, a :class:`~gspnr_cli.errors.GspnrError` naming the file, the spot and the variable."""

from __future__ import annotations

import os
from dataclasses import dataclass

from gspnr_cli.errors import GspnrError

__all__ = ["LimitError", "Limits", "MAX_ALIAS_NODES", "MAX_DEPTH", "MAX_INPUT_BYTES", "MAX_NODES", "depth_error",
           "limits", "nodes_error", "over_limit", "size_error", "size_text"]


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


def size_text(n: int) -> str:
    if n < 1024 * 1024:
        return f"{n:,} bytes"
    mib = f"{n / (1024 * 1024):.1f}".removesuffix(".0")
    return f"{mib} MiB ({n:,} bytes)"


def over_limit(what: str, limit: str, var: str) -> str:
    """Every limit's message: ``<what>: over the limit of <limit> (set <var> to raise it)``."""
    return f"{what}: over the limit of {limit} (set {var} to raise it)"


def size_error(name: str, what: str, limit: int) -> LimitError:
    return LimitError(over_limit(what, f"{size_text(limit)} per input", "GSPNR_MAX_INPUT_BYTES"), name)


def depth_error(name: str, line: int | None, col: int | None, lim: Limits, why: str = "") -> LimitError:
    return LimitError(over_limit(f"nesting is too deep{why}", f"{lim.depth:,} levels", "GSPNR_MAX_DEPTH"),
                      name, line, col)


def nodes_error(name: str, line: int | None, col: int | None, lim: Limits) -> LimitError:
    return LimitError(over_limit("too many elements in one document", f"{lim.nodes:,} elements",
                            "GSPNR_MAX_NODES"), name, line, col)
