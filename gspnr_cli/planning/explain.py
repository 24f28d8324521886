"""How error messages name markings' places and firing sequences: bounded, readable text."""

from __future__ import annotations

import numpy as np

from gspnr_cli.model.net import Net

__all__ = ["NAME_CHARS", "PATH_ENDS", "path_steps", "short_name", "steps_text"]


def path_steps(net: Net, src: np.ndarray, trans: np.ndarray, par: np.ndarray, state: int) -> list[str]:
    """The transitions of the BFS path from the initial marking to ``state`` (during exploration:
    the edges' sources and transitions, the states' parent edges so far)."""
    steps = []
    while state != 0 and state < len(par):
        e = int(par[state])
        steps.append(net.transitions[int(trans[e])])
        state = int(src[e])
    return steps[::-1]


PATH_ENDS = 8  # steps shown at each end of a long path in an error message


NAME_CHARS = 80  # characters of a name in an error message


def short_name(name: str, limit: int = NAME_CHARS) -> str:
    return name if len(name) <= limit else name[:limit - 1] + "…"


def steps_text(steps: list[str]) -> str:
    """A path for an error message, bounded: ``a -> b (2 steps)``; of a long path only its first
    and last :data:`PATH_ENDS` steps, ``a -> … -> z (65,536 steps; the first 8 and last 8 shown)``."""
    n = len(steps)
    if n <= 2 * PATH_ENDS + 1:
        return " -> ".join(map(short_name, steps)) + f" ({n:,} step{'s' if n != 1 else ''})"
    head, tail = " -> ".join(map(short_name, steps[:PATH_ENDS])), " -> ".join(map(short_name, steps[-PATH_ENDS:]))
    return f"{head} -> … -> {tail} ({n:,} steps; the first {PATH_ENDS} and last {PATH_ENDS} shown)"
