"""Timeless traps: closed sets of vanishing markings that no policy can leave (time never passes)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.explain import short_name
from gspnr_cli.planning.state_space import FIRE, VANISHING, WAIT_FIRE, StateSpace

__all__ = ["refuse_traps", "raise_trap", "unsafe_left"]


def refuse_traps(ss: StateSpace, unsafe: int | None = None, max_rounds: int = 64) -> None:
    """Raise on a timeless trap: a closed set of vanishing markings (no policy can leave).

    Fast path: a vanishing marking is safe when a firing leads from it to a non-vanishing
    marking (or it offers the wait action), or to a safe marking; safety spreads backwards over
    the vanishing firings. ``unsafe``: how many vanishing markings the compiled exploration
    kernel's check left unsafe (0: none, -1: not settled); None: counted here, vectorized
    (:func:`unsafe_left`, at most ``max_rounds`` rounds). Markings left unsafe cannot reach
    time passing: their closed SCCs are the traps (:func:`raise_trap`, also used when the
    rounds did not settle).
    """
    if not (ss.kind == VANISHING).any():
        return
    left = unsafe_left(ss, max_rounds) if unsafe is None else unsafe
    if left != 0:
        raise_trap(ss)


def unsafe_left(ss: StateSpace, max_rounds: int) -> int:
    """The vanishing markings :func:`refuse_traps` leaves unsafe, by numpy: the firings that
    let time pass mark their sources, then each round the vanishing firings (flag FIRE) from
    unsafe markings to safe ones mark theirs, over the firings still undecided. Returns how
    many are left unsafe (0: no trap), or -1 when ``max_rounds`` rounds did not settle it."""
    src, dst = ss.src, ss.dst
    esc = ss.kind[dst] != VANISHING
    esc |= ss.flag != FIRE
    safe = np.zeros(ss.n_states, dtype=bool)
    safe[src[esc]] = True
    unsafe = ss.kind == VANISHING
    unsafe &= ~safe
    if not unsafe.any():
        return 0
    undecided = np.flatnonzero(unsafe[src] & ~esc)  # vanishing firings between vanishing markings
    s, d = src[undecided], dst[undecided]
    for _ in range(max_rounds):
        hit = safe[d]
        if not hit.any():
            return int(np.count_nonzero(unsafe & ~safe))
        safe[s[hit]] = True
        keep = ~safe[s]
        s, d = s[keep], d[keep]
    return -1 if len(s) and safe[d].any() else int(np.count_nonzero(unsafe & ~safe))


def raise_trap(ss: StateSpace) -> None:
    """Find the closed vanishing SCCs and raise on the first (no-op when there is none)."""
    from scipy.sparse.csgraph import connected_components  # (only here: scipy.sparse.linalg comes with it, 0.1 s)

    van = ss.kind == VANISHING
    fire = ss.flag == FIRE
    s, d = ss.src[fire], ss.dst[fire]
    within = van[s] & van[d]
    N = ss.n_states
    g = sp.csr_matrix((np.ones(int(within.sum()), dtype=np.int8), (s[within], d[within])), shape=(N, N))
    _, label = connected_components(g, directed=True, connection="strong")
    # a vanishing SCC is left if any of its edges leads out of it (to any other state)
    from_van = van[s]
    leaves = np.zeros(N, dtype=bool)
    out_edge = from_van & (label[s] != label[d])
    leaves[label[s[out_edge]]] = True
    # the wait action leaves too (to a wait copy that lets time pass)
    if ss.allow_wait:
        leaves[label[ss.src[ss.flag == WAIT_FIRE]]] = True
    present = np.zeros(int(label.max()) + 1, dtype=bool)
    present[label[van]] = True
    van_labels = np.flatnonzero(present)
    trapped = van_labels[~leaves[van_labels]]
    if len(trapped):
        members = np.flatnonzero(van & np.isin(label, trapped[:1]))
        first_state = int(members.min())
        net = ss.net
        raise GspnrError(
            f"timeless trap: {len(members)} vanishing marking(s) that immediate transitions can never "
            f"leave, e.g. [{short_name(net.marking_str(ss.markings[first_state]), 400)}], reached by "
            f"{ss.describe_path(first_state)}")
