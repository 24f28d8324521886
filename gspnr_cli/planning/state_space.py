"""The reachable state space of a net: markings, their kinds and the firings between them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gspnr_cli.model.net import Net
from gspnr_cli.planning.explain import steps_text

__all__ = ["DEAD", "FIRE", "STATE_KIND_NAMES", "TANGIBLE", "VANISHING", "WAIT_FIRE", "StateSpace", "find_marking"]


TANGIBLE, VANISHING, DEAD = 0, 1, 2


STATE_KIND_NAMES = ("tangible", "vanishing", "dead")


# edge flags
FIRE, WAIT_FIRE = 0, 1  # WAIT_FIRE: a timed firing offered by the wait action of a vanishing marking


@dataclass(frozen=True, eq=False)
class StateSpace:
    """The reachable markings of a net and the firings between them.

    ``markings[N, P]`` (smallest unsigned dtype that fits), state 0 is the initial marking;
    ``kind[N]`` TANGIBLE/VANISHING/DEAD. Edges (sorted by source, then flag, then
    transition): ``src``, ``trans``, ``dst`` and ``mult`` (timed firings: number of busy
    servers, min(enabling degree, servers), so the effective rate is ``rate * mult``;
    immediate firings: 1), ``flag`` (FIRE, or WAIT_FIRE for the timed firings a vanishing
    marking offers through the wait action, present only with ``allow_wait``).

    Dtypes, decided per net as small as the values allow (the values do not depend on them;
    cast before arithmetic that could overflow them): ``markings`` the smallest unsigned
    integer holding the most tokens of a place; ``src`` / ``dst`` int32 (int64 only when
    ``max_states`` reaches 2**31 - 1); ``trans`` int16 (int32 from 32768 transitions: one
    compiled variant of the edge kernels for almost every net); ``mult`` the smallest unsigned
    integer holding the largest multiplicity (uint8 usually); ``parent``
    int32 (int64 only past 2**31 - 1 edges); ``kind`` and ``flag`` uint8.
    """

    net: Net
    markings: np.ndarray
    kind: np.ndarray
    src: np.ndarray
    trans: np.ndarray
    dst: np.ndarray
    mult: np.ndarray
    flag: np.ndarray
    parent: np.ndarray  # BFS tree: index of the edge that first reached each state (-1 for 0)
    allow_wait: bool
    levels: int

    @property
    def n_states(self) -> int:
        return int(self.markings.shape[0])

    def counts(self) -> dict[str, int]:
        return {"markings": self.n_states,
                "vanishing": int((self.kind == VANISHING).sum()),
                "tangible": int((self.kind == TANGIBLE).sum()),
                "dead": int((self.kind == DEAD).sum())}

    def path_to(self, state: int) -> list[int]:
        """Edge indices of the BFS path from the initial marking to ``state``."""
        path = []
        while state != 0:
            e = int(self.parent[state])
            path.append(e)
            state = int(self.src[e])
        return path[::-1]

    def describe_path(self, state: int) -> str:
        steps = [self.net.transitions[int(self.trans[e])] for e in self.path_to(state)]
        return steps_text(steps) if steps else "(the initial marking)"


def find_marking(ss: StateSpace, marking: np.ndarray) -> int:
    """The index of ``marking`` among the state space's markings, or -1 (one vectorized scan:
    for the rare lookups outside an exploration, e.g. a resumed run's marking)."""
    m = np.asarray(marking, dtype=np.int64)
    if m.shape != (ss.markings.shape[1],) or m.min(initial=0) < 0 or m.max(initial=0) > np.iinfo(ss.markings.dtype).max:
        return -1
    hit = np.flatnonzero((ss.markings == m.astype(ss.markings.dtype)).all(axis=1))
    return int(hit[0]) if len(hit) else -1
