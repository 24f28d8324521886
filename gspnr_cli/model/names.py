""""Did you mean" for names and glob patterns that match nothing (places, transitions, nodes)."""

from __future__ import annotations

import difflib
import fnmatch
import re
from typing import Iterable

__all__ = ["closest", "did_you_mean"]

_GLOB = re.compile(r"[*?\[]")


def did_you_mean(name: str, names: Iterable[str]) -> str:
    """`` (did you mean 'X'?)`` for the closest of ``names`` to ``name``, or ``''``.

    A glob pattern (``*``, ``?``, ``[``) that matches nothing: the pattern matching with the
    letters' case ignored (``*_rlow`` -> ``'P1_RLow'``), else the name closest to the pattern's
    text, as an example of what it might have meant to match."""
    names = list(names)
    if not names:
        return ""
    if _GLOB.search(name):
        rx = re.compile(fnmatch.translate(name), re.IGNORECASE)
        hits = [n for n in names if rx.match(n)]
        if hits:
            return f" (names are case-sensitive: it would match '{hits[0]}')"
        close = difflib.get_close_matches(_GLOB.sub("", name), names, n=1, cutoff=0.5)
        return f" (did you mean a pattern matching '{close[0]}'?)" if close else ""
    close = closest(name, names)
    return f" (did you mean '{close}'?)" if close is not None else ""


def closest(name: str, names: Iterable[str]) -> str | None:
    """The one of ``names`` that ``name`` most likely misspells, or ``None``.

    The name equal to ``name`` with the letters' case ignored, else the closest by
    :func:`difflib.get_close_matches` (similarity ratio at least 0.6)."""
    names = list(names)
    low = {n.lower(): n for n in names}
    if name.lower() in low:
        return low[name.lower()]
    close = difflib.get_close_matches(name, names, n=1)
    return close[0] if close else None
