"""Graph algorithms over an MDP's CSR arrays, as fused loops (:mod:`gspnr_cli.jit` kernels).

The MDP is read as it is stored: state ``s`` owns the choices ``row_start[s] : row_start[s+1]``
(rows of ``P``), choice ``c`` the entries ``indptr[c] : indptr[c+1]`` (successor states
``indices``). The algorithms here (end components, backward reachability, attractors,
topological levels) used to build COO copies and scipy graphs of every non-zero, several
times 16 bytes per non-zero; these loops need one int32 per kept non-zero (a reverse
adjacency) or nothing per non-zero at all, plus a few arrays per state. Every result is
defined independently of the visiting order (sets, minima, canonical numberings), so it is the
same whichever order a loop takes.
"""

from __future__ import annotations

import numpy as np

from gspnr_cli import jit
from gspnr_cli.planning.bellman import unsigned

__all__ = ["attractor", "can_reach", "choice_states", "end_components", "enters", "flatnonzero", "index_dtype",
           "reverse_entries", "rows_by_level", "topological_levels"]


@jit.kernel
def _reverse_count(indptr, indices, keep, into, rev_ptr):
    """``rev_ptr[d + 1]`` += the kept choices' entries into ``d`` (``into[d]``, or every ``d``
    when ``into`` is empty), then prefix sums."""
    every = len(into) == 0
    for c in range(len(keep)):
        if keep[c]:
            for k in range(indptr[c], indptr[c + 1]):
                d = indices[k]
                if every or into[d]:
                    rev_ptr[d + 1] += 1
    for s in range(len(rev_ptr) - 1):
        rev_ptr[s + 1] += rev_ptr[s]


@jit.kernel
def _reverse_fill(indptr, indices, keep, into, rev_ptr, rev_choice):
    """``rev_choice[rev_ptr[d] : rev_ptr[d+1]]``: the kept choices with an entry into ``d`` (as
    in :func:`_reverse_count`), one per entry, in increasing order (``rev_ptr[d]`` serves as
    ``d``'s cursor, then every start moves back into place)."""
    every = len(into) == 0
    for c in range(len(keep)):
        if keep[c]:
            for k in range(indptr[c], indptr[c + 1]):
                d = indices[k]
                if every or into[d]:
                    rev_choice[rev_ptr[d]] = c
                    rev_ptr[d] += 1
    for s in range(len(rev_ptr) - 1, 0, -1):
        rev_ptr[s] = rev_ptr[s - 1]
    rev_ptr[0] = 0


def index_dtype(n: int):
    """The smallest signed dtype for indices below ``n`` (and -1): per-state work arrays in int32."""
    return np.int32 if n < 2**31 - 1 else np.int64


def flatnonzero(mask: np.ndarray, dtype) -> np.ndarray:
    """``np.flatnonzero(mask)`` in ``dtype`` (wide enough for ``len(mask)``), a block at a time:
    no int64 array of the full count."""
    out = np.empty(int(np.count_nonzero(mask)), dtype=dtype)
    pos, block = 0, 1 << 20
    for a in range(0, len(mask), block):
        idx = np.flatnonzero(mask[a:a + block])
        out[pos:pos + len(idx)] = idx + a
        pos += len(idx)
    return out


@jit.kernel
def _enters(indptr, indices, keep, into):
    """Whether a kept choice has an entry into an ``into`` state."""
    for c in range(len(keep)):
        if keep[c]:
            for k in range(indptr[c], indptr[c + 1]):
                if into[indices[k]]:
                    return True
    return False


def enters(indptr: np.ndarray, indices: np.ndarray, keep: np.ndarray, into: np.ndarray) -> bool:
    """Whether one of the ``keep`` choices (a mask) has an entry into an ``into`` state (a mask)."""
    keep, into = np.ascontiguousarray(keep, dtype=bool), np.ascontiguousarray(into, dtype=bool)
    return bool(_enters.for_work(2.0 * len(indices) + len(keep))(unsigned(indptr), unsigned(indices), keep, into))


def choice_states(row_start: np.ndarray) -> np.ndarray:
    """Per choice, the state owning it (``MDP.choice_state``) in the smallest index dtype."""
    n = len(row_start) - 1
    return np.repeat(np.arange(n, dtype=index_dtype(n)), np.diff(row_start))


def reverse_entries(indptr: np.ndarray, indices: np.ndarray, keep: np.ndarray, n: int,
                    into: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The entries of the ``keep`` choices by successor state: ``(rev_ptr[n + 1], rev_choice)``,
    the choices with an entry into ``d`` being ``rev_choice[rev_ptr[d] : rev_ptr[d + 1]]``
    (int32 when the entries and choices fit, one per entry). With ``into`` (a mask over
    states), only the entries into those states (the others' lists are empty)."""
    keep = np.ascontiguousarray(keep, dtype=bool)
    into = np.zeros(0, dtype=bool) if into is None else np.ascontiguousarray(into, dtype=bool)
    rev_ptr = np.zeros(n + 1, dtype=index_dtype(len(indices) + 1))
    work = 2.0 * len(indices) + len(keep)
    ip, ix = unsigned(indptr), unsigned(indices)
    _reverse_count.for_work(work)(ip, ix, keep, into, rev_ptr)
    rev_choice = np.empty(int(rev_ptr[n]), dtype=index_dtype(len(keep)))
    _reverse_fill.for_work(work)(ip, ix, keep, into, rev_ptr, rev_choice)
    return rev_ptr, rev_choice


@jit.kernel
def _backward_closure(rev_ptr, rev_choice, choice_state, seen, queue, n_queue):
    """Extend ``seen`` (the ``queue[:n_queue]`` states) by every state with a choice that has an
    entry into a seen state, breadth-first; returns the states seen."""
    head = 0
    while head < n_queue:
        d = queue[head]
        head += 1
        for e in range(rev_ptr[d], rev_ptr[d + 1]):
            s = choice_state[rev_choice[e]]
            if not seen[s]:
                seen[s] = True
                queue[n_queue] = s
                n_queue += 1
    return n_queue


def can_reach(indptr: np.ndarray, indices: np.ndarray, choice_state: np.ndarray, n: int,
              seeds: np.ndarray) -> np.ndarray:
    """Per state: whether some policy reaches a state of ``seeds`` (a mask) with positive
    probability, i.e. whether a path of choice entries leads there."""
    rev_ptr, rev_choice = reverse_entries(indptr, indices, np.ones(len(choice_state), dtype=bool), n)
    seen = np.asarray(seeds, dtype=bool).copy()
    queue = np.empty(n, dtype=index_dtype(n))
    start = np.flatnonzero(seen)
    queue[:len(start)] = start
    _backward_closure.for_work(4.0 * len(rev_choice) + n)(rev_ptr, unsigned(rev_choice), unsigned(choice_state), seen,
                                                         queue, len(start))
    return seen


@jit.kernel
def _attractor_layers(rev_ptr, rev_choice, choice_state, done, choice, frontier, n_front, best, none, touched):
    """Layer by layer from the ``frontier[:n_front]`` (the ``done`` states): each state not done
    with a kept choice that has an entry into the last layer takes the smallest such choice
    and joins the next layer (``best``: all ``none`` on entry and exit). In place on ``done``
    and ``choice``."""
    while n_front > 0:
        n_touched = 0
        for i in range(n_front):
            d = frontier[i]
            for e in range(rev_ptr[d], rev_ptr[d + 1]):
                c = np.int64(rev_choice[e])
                s = choice_state[c]
                if done[s]:
                    continue
                if best[s] == none:
                    touched[n_touched] = s
                    n_touched += 1
                if c < best[s]:
                    best[s] = c
        for i in range(n_touched):
            s = touched[i]
            choice[s] = best[s]
            best[s] = none
            done[s] = True
            frontier[i] = s
        n_front = n_touched


def attractor(indptr: np.ndarray, indices: np.ndarray, choice_state: np.ndarray, n: int, keep: np.ndarray,
              target: np.ndarray, choice: np.ndarray) -> None:
    """Make every state that can reach ``target`` through ``keep`` choices pick, in ``choice``,
    a kept choice with an entry one layer closer to it (the smallest choice index among those
    of the first layer it joins): positive probability of progress at every step, so ``target``
    is reached with probability 1 from a set the choices do not leave. In place on ``choice``;
    states of ``target`` and those that cannot reach it are left alone."""
    rev_ptr, rev_choice = reverse_entries(indptr, indices, keep, n)
    done = np.asarray(target, dtype=bool).copy()
    frontier = np.empty(n, dtype=index_dtype(n))
    start = np.flatnonzero(done)
    frontier[:len(start)] = start
    big = index_dtype(len(choice_state))
    best = np.full(n, np.iinfo(big).max, dtype=big)
    touched = np.empty(n, dtype=index_dtype(n))
    _attractor_layers.for_work(4.0 * len(rev_choice) + n)(rev_ptr, unsigned(rev_choice), unsigned(choice_state), done,
                                                         choice, frontier, len(start), best, np.iinfo(big).max, touched)


@jit.kernel
def _kahn_levels(rev_ptr, rev_choice, choice_state, inner, pending, level, frontier, n_front):
    """Topological levels: ``frontier[:n_front]`` (states with ``pending == 0``) is level 0;
    a state joins level ``k + 1`` when the last of its ``pending`` entries into (``inner``)
    states of levels <= k is removed. Returns the number of levels."""
    k = 0
    while n_front > 0:
        n_next = 0
        for i in range(n_front):
            level[frontier[i]] = k
        for i in range(n_front):
            d = frontier[i]
            if not inner[d]:
                continue
            for e in range(rev_ptr[d], rev_ptr[d + 1]):
                s = choice_state[rev_choice[e]]
                pending[s] -= 1
                if pending[s] == 0:
                    frontier[n_front + n_next] = s
                    n_next += 1
        for i in range(n_next):
            frontier[i] = frontier[n_front + i]
        n_front = n_next
        k += 1
    return k


@jit.kernel
def _count_into(indptr, indices, rows, choice_state, inner, pending):
    """``pending[owner]`` += the entries of ``rows`` into ``inner`` states."""
    for i in range(len(rows)):
        c = rows[i]
        for k in range(indptr[c], indptr[c + 1]):
            if inner[indices[k]]:
                pending[choice_state[c]] += 1


def topological_levels(indptr: np.ndarray, indices: np.ndarray, choice_state: np.ndarray, n: int,
                       rows: np.ndarray, inner: np.ndarray) -> np.ndarray | None:
    """Backup levels of the states owning ``rows`` (choice indices): level 0 holds the states
    whose rows have no entry into ``inner`` states (a mask), level ``k`` those whose rows lead
    into ``inner`` states of levels < k only. ``level[state]`` (-1 for states not owning
    ``rows``), or ``None`` when those entries form a cycle (or lead into an ``inner`` state
    that owns none of ``rows``)."""
    inner = np.ascontiguousarray(inner, dtype=bool)
    pending = np.zeros(n, dtype=index_dtype(len(indices) + 1))
    cs = unsigned(choice_state)
    _count_into.for_work(2.0 * len(rows))(unsigned(indptr), unsigned(indices), unsigned(rows), cs, inner, pending)
    owns = np.zeros(n, dtype=bool)
    owns[choice_state[rows]] = True
    level = np.full(n, -1, dtype=index_dtype(n))
    if not pending.any():  # no entry into an inner state: every owner is on level 0
        level[owns] = 0
        return level
    keep = np.zeros(len(choice_state), dtype=bool)
    keep[rows] = True
    rev_ptr, rev_choice = reverse_entries(indptr, indices, keep, n, inner)  # only entries into inner states count
    del keep
    work = 4.0 * len(rev_choice) + n
    frontier = np.empty(n, dtype=index_dtype(n))
    start = flatnonzero(owns & (pending == 0), index_dtype(n))
    frontier[:len(start)] = start
    _kahn_levels.for_work(work)(rev_ptr, unsigned(rev_choice), cs, inner, pending, level, frontier, len(start))
    return None if (level[owns] < 0).any() else level


def rows_by_level(rows: np.ndarray, level: np.ndarray, choice_state: np.ndarray) -> np.ndarray:
    """``rows`` (increasing choice indices) grouped by their state's ``level`` (from
    :func:`topological_levels`), level 0 first, each level's rows in their order: a stable
    counting sort, in the rows' dtype."""
    if 2.0 * len(rows) < jit.compiles_from():  # interpreted: numpy's sort is faster
        return rows[np.argsort(level[choice_state[rows]], kind="stable")]
    out = np.empty(len(rows), dtype=rows.dtype)
    levels = int(level.max()) + 1 if len(level) else 0
    start = np.zeros(levels + 1, dtype=np.int64)
    _bucket_rows.for_work(2.0 * len(rows))(unsigned(rows), level, unsigned(choice_state), start, out)
    return out


@jit.kernel
def _bucket_rows(rows, level, choice_state, start, out):
    """Counting sort of ``rows`` by ``level[choice_state[row]]`` into ``out`` (stable; ``start``
    zeroed, one slot per level and one more)."""
    for i in range(len(rows)):
        start[level[choice_state[rows[i]]] + 1] += 1
    for k in range(len(start) - 1):
        start[k + 1] += start[k]
    for i in range(len(rows)):
        k = level[choice_state[rows[i]]]
        out[start[k]] = rows[i]
        start[k] += 1


@jit.kernel
def _mec_round(indptr, indices, row_start, alive_choice, alive_state, label, index, low, stack, on_stack,
               call_s, call_c, call_k):
    """One round of the MEC refinement: the strongly connected components (iterative Tarjan)
    of the graph of the alive states and the entries of their alive choices, written to
    ``label`` (-1 for states not alive); then every alive choice with an entry leaving its
    state's component (or into a state not alive) dies, and states left without an alive
    choice die. Returns the number of choices that died."""
    n = len(row_start) - 1
    for s in range(n):
        index[s] = -1
        on_stack[s] = False
    counter = 0
    n_label = 0
    top = 0
    for root in range(n):
        if not alive_state[root] or index[root] >= 0:
            continue
        depth = 0
        call_s[0] = root
        call_c[0] = row_start[root]
        call_k[0] = -1
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[top] = root
        top += 1
        on_stack[root] = True
        while depth >= 0:
            s = call_s[depth]
            c = call_c[depth]
            k = call_k[depth]
            descended = False
            while c < row_start[s + 1]:
                if not alive_choice[c]:
                    c += 1
                    k = -1
                    continue
                if k < 0:
                    k = indptr[c]
                while k < indptr[c + 1]:
                    d = indices[k]
                    k += 1
                    if not alive_state[d]:
                        continue
                    if index[d] < 0:
                        call_c[depth] = c
                        call_k[depth] = k
                        depth += 1
                        call_s[depth] = d
                        call_c[depth] = row_start[d]
                        call_k[depth] = -1
                        index[d] = counter
                        low[d] = counter
                        counter += 1
                        stack[top] = d
                        top += 1
                        on_stack[d] = True
                        descended = True
                        break
                    if on_stack[d] and index[d] < low[s]:
                        low[s] = index[d]
                if descended:
                    break
                c += 1
                k = -1
            if descended:
                continue
            if low[s] == index[s]:
                while True:
                    top -= 1
                    w = stack[top]
                    on_stack[w] = False
                    label[w] = n_label
                    if w == s:
                        break
                n_label += 1
            depth -= 1
            if depth >= 0:
                p = call_s[depth]
                if low[s] < low[p]:
                    low[p] = low[s]
    died = 0
    for s in range(n):
        if not alive_state[s]:
            label[s] = -1
    for s in range(n):
        if not alive_state[s]:
            continue
        any_alive = False
        for c in range(row_start[s], row_start[s + 1]):
            if not alive_choice[c]:
                continue
            for k in range(indptr[c], indptr[c + 1]):
                d = indices[k]
                if not alive_state[d] or label[d] != label[s]:
                    alive_choice[c] = False
                    died += 1
                    break
            if alive_choice[c]:
                any_alive = True
        if not any_alive:
            alive_state[s] = False
    return died


def end_components(indptr: np.ndarray, indices: np.ndarray, row_start: np.ndarray, choice_state: np.ndarray,
                   allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal end components of the MDP (of the sub-MDP of the ``allowed`` choices, a mask):
    ``(mec[state], internal[choice])``, MEC ids 0..k-1 numbered by their smallest state, -1
    outside any; ``internal[c]``: choice ``c`` stays inside its state's MEC with probability 1.
    Iterated SCC decomposition, removing choices that can leave their SCC, until stable; a
    state's removal within a round takes effect in the next (the fixed point is the same)."""
    n = len(row_start) - 1
    n_choices = len(choice_state)
    if allowed is None:
        alive_choice = np.ones(n_choices, dtype=bool)
        alive_state = np.ones(n, dtype=bool)
    else:
        alive_choice = np.asarray(allowed, dtype=bool).copy()
        alive_state = np.zeros(n, dtype=bool)
        alive_state[choice_state[alive_choice]] = True
    small = index_dtype(n)
    label, index, low, stack, call_s = (np.empty(n, dtype=small) for _ in range(5))
    on_stack = np.empty(n, dtype=bool)
    call_c, call_k = np.empty(n, dtype=index_dtype(n_choices)), np.empty(n, dtype=index_dtype(len(indices) + 1))
    run = _mec_round.for_work(8.0 * len(indices) + 4.0 * n)
    ip, ix, rs = np.ascontiguousarray(indptr), np.ascontiguousarray(indices), np.ascontiguousarray(row_start)
    while alive_choice.any():
        if run(ip, ix, rs, alive_choice, alive_state, label, index, low, stack, on_stack, call_s, call_c,
               call_k) == 0:
            break
    del index, low, stack, on_stack, call_s, call_c, call_k
    mec = np.where(alive_state, label, -1).astype(small, copy=False)
    del label
    inside = np.flatnonzero(alive_state)
    ids = np.unique(mec[inside])
    if len(ids):
        first = np.full(ids.max() + 1, n, dtype=small)
        np.minimum.at(first, mec[inside], inside.astype(small))
        order = np.argsort(first[ids], kind="stable")
        remap = np.full(ids.max() + 1, -1, dtype=small)
        remap[ids[order]] = np.arange(len(ids), dtype=small)
        mec[inside] = remap[mec[inside]]
    return mec, alive_choice & alive_state[choice_state]
