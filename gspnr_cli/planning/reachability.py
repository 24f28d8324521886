"""Reachable markings: breadth-first exploration, one compiled pass over each stretch of rows.

For each frontier marking, in order, :func:`explore_kernels.explore_rows` finds the enabling
degrees of the transitions that can be enabled (each is anchored at one input place, so the
work is per marked place rather than per transition), keeps the transitions allowed by the
GSPN rules (immediate transitions of the highest enabled priority pre-empt timed ones), and
looks the successors up among all markings seen so far in an open-addressing hash table keyed
by a 64-bit linear hash (successor hash = parent hash + transition hash, no pass over the
places), checked by a second independent 64-bit hash; only new successors are materialized,
written straight into the one buffer that holds all markings (in the smallest unsigned dtype
in which no firing can overflow; a frontier is a range of its rows), and the edges straight
into theirs. State numbering is breadth-first and does not depend on the hash: same net,
same numbering. Explorations too small to pay numba's start run the same steps by numpy, a
chunk of rows at a time (:meth:`_Exploration._numpy_rows`: the same arrays, bit for bit); the
compiled kernel takes over once the work done and pending says it pays.

See ``docs/semantics.md`` section 4.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli import jit
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.model.net import ACTION, INFINITE, TIMED, Net
from gspnr_cli.planning import explore_kernels
from gspnr_cli.planning.explain import path_steps, short_name, steps_text
from gspnr_cli.planning.buffers import Growable, smallest_int, smallest_uint
from gspnr_cli.planning.marking_hash import HashCollision, MarkingHasher
from gspnr_cli.planning.options import DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND
from gspnr_cli.planning.state_space import (DEAD, FIRE, STATE_KIND_NAMES, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace,
                                            find_marking)
from gspnr_cli.planning.traps import refuse_traps

# explore, and the state space's names (most stages import them from here)
__all__ = ["DEAD", "FIRE", "STATE_KIND_NAMES", "TANGIBLE", "VANISHING", "WAIT_FIRE", "StateLimitError", "StateSpace",
           "explore", "find_marking", "kernel_units", "DEFAULT_MAX_STATES"]


class _Arcs:
    """Arc arrays grouped by transition, for vectorized enabling tests."""

    def __init__(self, net: Net):
        T = net.n_transitions
        pre = net.pre.tocsr()
        self.in_p = pre.indices.astype(np.intp)
        self.in_w = pre.data.astype(np.int64)
        counts = np.diff(pre.indptr)
        inh = net.inhibit.tocsr()
        self.inh_rows = np.repeat(np.arange(T), np.diff(inh.indptr))
        self.inh_p = inh.indices.astype(np.intp)
        self.inh_w = inh.data.astype(np.int64)
        self.servers = net.servers.astype(np.int64)
        # per transition, the most firings that proceed at once: servers (timed), 1 (immediate)
        self.cap = np.where(net.kind == TIMED, np.where(self.servers == INFINITE, np.iinfo(np.int64).max,
                                                        self.servers), 1).astype(np.int64)
        self.max_cap = int(self.cap.max(initial=1))
        self.timed = net.kind == TIMED
        self.immediate = ~self.timed
        self.action = net.kind == ACTION
        self.priority = np.where(self.immediate, net.priority, 0).astype(np.int64)
        self.single_priority = len(np.unique(self.priority[self.immediate])) <= 1
        inc = sp.csr_matrix(net.incidence, copy=True)
        inc.eliminate_zeros()
        inc.sort_indices()
        self.inc_ptr = inc.indptr[:-1].astype(np.intp)
        self.inc_count = np.diff(inc.indptr).astype(np.intp)
        self.inc_place = inc.indices.astype(np.intp)
        self.inc_value = inc.data.astype(np.int64)
        self.incidence = inc
        self._sparse_tables(net, pre, inh, counts)
        self._inc_add: dict = {}  # incidence values by markings' dtype (inc_add)

    def _sparse_tables(self, net: Net, pre: sp.csr_matrix, inh: sp.csr_matrix, counts: np.ndarray) -> None:
        """Tables for the exploration kernel: each transition with inputs is *anchored* at its first
        input place (it can only be enabled where that place is marked); its input arcs and
        its inhibitor arcs are listed by slot (``in_place[k, t]``: the k-th input place of t,
        slot 0 being the anchor)."""
        P, T = net.n_places, net.n_transitions
        first = pre.indptr[:-1]
        anchor = np.full(T, -1, dtype=np.intp)
        anchor[counts > 0] = self.in_p[first[counts > 0]]
        with_in = np.flatnonzero(counts > 0)
        order = np.argsort(anchor[with_in], kind="stable")
        self.anchor_t = with_in[order]
        self.anchor_ptr = np.concatenate([[0], np.cumsum(np.bincount(anchor[with_in], minlength=P))]).astype(np.intp)
        self.no_input = np.flatnonzero(counts == 0)
        self.n_in = counts.astype(np.intp)
        k_in = int(counts.max(initial=0))
        self.in_place = np.zeros((k_in, T), dtype=np.intp)
        self.in_weight = np.ones((k_in, T), dtype=np.int64)
        slot = np.arange(len(self.in_p)) - np.repeat(first, counts)
        rows_of_arc = np.repeat(np.arange(T), counts)
        self.in_place[slot, rows_of_arc] = self.in_p
        self.in_weight[slot, rows_of_arc] = self.in_w
        self.n_inh = np.diff(inh.indptr).astype(np.intp)
        k_inh = int(self.n_inh.max(initial=0))
        self.inh_place = np.zeros((k_inh, T), dtype=np.intp)
        self.inh_weight = np.ones((k_inh, T), dtype=np.int64)
        islot = np.arange(len(self.inh_p)) - np.repeat(inh.indptr[:-1], self.n_inh)
        self.inh_place[islot, self.inh_rows] = self.inh_p
        self.inh_weight[islot, self.inh_rows] = self.inh_w
        self.max_gain = int(max(self.inc_value.max(initial=0), 0))  # most tokens a firing adds to a place
        # the kernel's priorities: all alike (0) when one level, so every enabled immediate one fires
        self.kernel_priority = np.zeros(T, dtype=np.int64) if self.single_priority else self.priority

    def max_mult(self, top: int) -> int:
        """A bound on the multiplicities of the firings of markings with at most ``top`` tokens
        in a place: min(enabling degree <= ``top``, servers), 1 for transitions without inputs."""
        return max(1, min(top, self.max_cap))

    def kernel_tables(self) -> tuple:
        """The net's arrays :func:`explore_kernels.explore_rows` reads, in its argument order
        (up to the incidence values, which depend on the markings' dtype)."""
        return (self.anchor_ptr, self.anchor_t, self.n_in, self.in_place, self.in_weight, self.n_inh,
                self.inh_place, self.inh_weight, self.no_input, self.immediate, self.action,
                self.kernel_priority, self.cap)

    def inc_add(self, dtype) -> np.ndarray:
        """The incidence values cast to the markings' unsigned ``dtype`` (removals wrap around,
        so adding them is exact whenever the result fits)."""
        if dtype not in self._inc_add:
            self._inc_add[dtype] = self.inc_value.astype(dtype)
        return self._inc_add[dtype]


_MAX_INDEX = 1 << 31  # state indices must fit in 31 bits (int32 edge arrays)


class StateLimitError(ParameterError):
    """The net has more reachable markings than ``max_states``: too large to enumerate (the
    online planner and the net-level engine need no state space, docs/planner.md)."""


# Work units (jit.THRESHOLD's, ~0.2 us of numpy work each) one step of the exploration kernel costs the numpy
# chunks (_numpy_rows: 4-35 ns a step from a few thousand markings up, by net) ...
EXPLORE_STEP = 0.1
# ... and those the Gauss-Seidel sweeps of the MDP will cost per edge and marking found (bellman.SWEEPS
# sweeps of bellman.ENTRY units per entry, about one entry per edge, two per marking) ...
SOLVE_UNITS = 300 * 0.03
# ... the exploration goes compiled once their sum reaches this share of jit.THRESHOLD (numba's start): the
# numpy work it would still save is small by then, and a state space that keeps growing will be solved
# compiled anyway (bench/first_solve.py --sizes measures the choice on nets of 10^3-10^5 markings).
EXPLORE_SHARE = 0.5


def kernel_units(steps: float) -> float:
    """The work units (:meth:`jit.Kernel.for_work`) of a job of about ``steps`` inner-loop
    steps: the steps themselves (a job runs compiled once they would cost the interpreter
    about what numba's start costs, or, once numba is loaded, a kernel's cache load). The
    exploration counts the work done and the work its pending rows will take
    (:meth:`_Exploration.expected_work`), not a guess of the work to come: a model whose whole
    exploration costs the interpreter less than numba's start never loads numba."""
    return float(steps)


def explore(net: Net, *, allow_wait: bool = False, max_states: int = DEFAULT_MAX_STATES,
            token_bound: int = DEFAULT_TOKEN_BOUND, progress: Callable[[int, int], None] | None = None,
            check_traps: bool = True) -> StateSpace:
    """All markings reachable from ``net.initial`` under GSPN rules (breadth-first).

    A marking is vanishing when an immediate (action or random) transition is enabled (no time
    passes; only the immediate transitions of the highest enabled priority may fire, timed ones
    are pre-empted), tangible when only timed ones are, dead when none is
    (``docs/semantics.md`` section 4). States are numbered breadth-first, the successors of
    a marking in transition order: state 0 is the initial marking, and the same net always
    gets the same numbering (it does not depend on the hash that looks markings up).

    Parameters
    ----------
    net : Net
        The net to explore.
    allow_wait : bool
        Also record the timed firings a vanishing marking where an action transition and a
        timed transition are both enabled offers through the wait action (edges flagged
        ``WAIT_FIRE``), for the MDP's wait choice (``docs/semantics.md`` section 5).
    max_states : int
        Reachable markings explored before giving up.
    token_bound : int
        Tokens in one place before giving up (the net is probably unbounded).
    progress : callable, optional
        Called as ``progress(markings, levels)`` with the markings found and the breadth-first
        levels done.
    check_traps : bool
        Refuse timeless traps (below).

    Returns
    -------
    StateSpace
        The markings, their kinds and the firings between them.

    Raises
    ------
    GspnrError
        Past ``max_states`` markings, when a place exceeds ``token_bound`` tokens (naming the
        place and a firing sequence that gets there), and (``check_traps``) on a timeless
        trap: vanishing markings that can never be left, with a path to it.

    Example
    -------
    >>> from gspnr_cli import load_net
    >>> ss = explore(load_net("models/navigation.yaml"))
    >>> ss.counts()
    {'markings': 23, 'vanishing': 13, 'tangible': 10, 'dead': 0}
    >>> ss.net.marking_str(ss.markings[0])  # state 0: the initial marking
    'L1=2'
    """
    for seed in (20260101, 7, 99991, 123456789):
        try:
            ss, unsafe = _explore(net, allow_wait, max_states, token_bound, progress, seed, check_traps)
        except HashCollision:
            continue
        if check_traps:
            refuse_traps(ss, unsafe)
        return ss
    raise RuntimeError("repeated 64-bit hash collisions during exploration")  # pragma: no cover


def _explore(net: Net, allow_wait: bool, max_states: int, token_bound: int,
             progress: Callable[[int, int], None] | None, seed: int,
             check_traps: bool = False) -> tuple[StateSpace, int | None]:
    """The state space, and (``check_traps``) the vanishing markings the compiled kernel's trap
    check left unsafe (``explore_kernels.explore_rows``; None when the last call ran
    interpreted: :func:`~gspnr_cli.planning.traps.refuse_traps` then counts them by numpy)."""
    K = explore_kernels
    arcs = _Arcs(net)
    init = net.initial.astype(np.int64)[None, :]
    top = int(init.max(initial=0))
    if top > token_bound:
        raise ParameterError("initial marking exceeds {} " + str(token_bound), "token_bound")
    ex = _Exploration(net, arcs, MarkingHasher(net.n_places, seed), allow_wait, smallest_uint(top + arcs.max_gain),
                      np.int32 if max_states < 2**31 - 1 else np.int64, smallest_uint(arcs.max_mult(top)))
    ex.start(init, top, min(max_states, _MAX_INDEX - 1), token_bound, each_level=progress is not None)
    while True:
        status = ex.step(check_traps)
        ex.raise_on_limits(status, max_states, token_bound)
        if progress is not None and status in (K.DONE, K.LEVEL):
            progress(ex.n, ex.levels - (status == K.LEVEL))  # the levels done
        if status == K.DONE:
            return ex.finish(), (int(ex.ctl[K.UNSAFE]) if ex.ctl[K.TRAPS] else None)
        if status == K.ROOM:
            ex.grow()
        ex.widen_to_top()


class _Exploration:
    """The buffers of an exploration, filled by :func:`explore_kernels.explore_rows`: per state
    its marking ``M``, hashes ``H1``, ``H2`` (the lookup key is ``H1`` mixed), kind and parent
    edge, per edge its source, transition, destination, multiplicity and flag, the hash table
    ``words``, the kernel's control array ``ctl`` (``n``, ``e``, ``levels``: the states, edges
    and levels so far) and its batch scratch."""

    BATCH = 2048  # firings per batch of the kernel (plus one row's worth)
    CAPACITY = 1 << 17  # states the buffers start with (4 times as many edges): zeros not touched until used
    INTERPRETED_ROWS = 2048  # rows per call of the interpreted kernel (the choice is made again after)
    CHUNK_STEPS = 32_000_000  # inner-loop steps of a chunk of rows (between the kernel's checkpoints)
    NUMPY_CELLS = 1 << 20  # rows x transitions, at most, in one call of the numpy exploration (a bound on its rows)

    def __init__(self, net: Net, arcs: _Arcs, hasher: MarkingHasher, allow_wait: bool, dtype, idx_dtype,
                 mult_dtype) -> None:
        self.net, self.arcs, self.allow_wait = net, arcs, allow_wait
        self.T = T = net.n_transitions
        self.hasher = hasher
        ns, ne = self.CAPACITY, 4 * self.CAPACITY
        self.M = Growable(dtype, net.n_places, capacity=ns)
        self.H1, self.H2 = Growable(np.uint64, capacity=ns), Growable(np.uint64, capacity=ns)
        self.kinds, self.parent = Growable(np.uint8, capacity=ns), Growable(np.int32, capacity=ns)
        self.e_src, self.e_dst = Growable(idx_dtype, capacity=ne), Growable(idx_dtype, capacity=ne)
        self.e_trans = Growable(smallest_int(T - 1), capacity=ne)
        self.e_mult = Growable(mult_dtype, capacity=ne)
        self.e_flag = Growable(np.uint8, capacity=ne)
        self.words = np.zeros(0, dtype=np.uint64)  # the hash table (see explore_rows)
        self.ctl = np.zeros(explore_kernels.CTL_SIZE, dtype=np.int64)
        self.delta_h1, self.delta_h2 = hasher.linear_rows(arcs.incidence)
        B = self.BATCH + T
        self.scratch = (np.empty(B, dtype=np.uint64), np.empty(B, dtype=np.uint64), np.empty(B, dtype=np.int64),
                        np.empty(T, dtype=np.intp), np.empty(T, dtype=np.int64),
                        np.empty(net.n_places, dtype=np.intp))
        self.tables = arcs.kernel_tables()
        self.inc = (arcs.inc_ptr, arcs.inc_count, arcs.inc_place)
        # inner-loop steps so far (per row its places and transitions, per firing one, per new
        # marking its places); with the pending rows, the expected work (expected_work)
        self.work = 0
        self.rows = 0  # rows explored so far
        self._keys = np.zeros(0, dtype=np.uint64)  # the numpy chunks' lookup: H1 of states 0.._known - 1, sorted
        self._ids = np.zeros(0, dtype=np.int64)
        self._known = 0

    @property
    def states(self) -> tuple:
        return self.M, self.H1, self.H2, self.kinds, self.parent

    @property
    def edges(self) -> tuple:
        return self.e_src, self.e_trans, self.e_dst, self.e_mult, self.e_flag

    @property
    def n(self) -> int:
        return int(self.ctl[explore_kernels.N])

    @property
    def e(self) -> int:
        return int(self.ctl[explore_kernels.E])

    @property
    def levels(self) -> int:
        return int(self.ctl[explore_kernels.LEVELS])

    def start(self, init: np.ndarray, top: int, max_states: int, token_bound: int, each_level: bool) -> None:
        """State 0: the initial marking ``init`` (one row, at most ``top`` tokens in a place), the
        first level; the kernel stops past ``max_states`` states (and after each level with
        ``each_level``) and flags the first marking over ``token_bound``."""
        K = explore_kernels
        for g in self.states:
            g.ensure(1)
        self.M.a[0] = init[0]
        f1, f2 = self.hasher.linear(init)
        self.H1.a[0], self.H2.a[0] = f1[0], f2[0]
        self.parent.a[0] = -1
        chunk = max(1, self.CHUNK_STEPS // max(1, self.M.a.shape[1] + self.T))  # rows between checkpoints
        c = self.ctl
        c[:] = 0
        c[[K.N, K.LEVEL_END, K.LEVELS, K.N_CHUNK, K.CHECK]] = 1, 1, 1, 1, min(chunk, 1)
        c[[K.CHUNK, K.MAX_STATES, K.TOP, K.OVER_STATE, K.OVER_PLACE]] = chunk, max_states, top, -1, -1
        c.view(np.uint64)[K.BOUND] = min(max(token_bound, 0), 2**64 - 1)  # (the kernel reads it as uint64)
        c[[K.ALLOW_WAIT, K.EACH_LEVEL]] = self.allow_wait, each_level
        self.widen_to_top()
        self._grow_table()

    def step(self, check_traps: bool) -> int:
        """One call of the kernel (compiled once the expected work pays for it; else its work by
        numpy, :meth:`_numpy_rows`, a few rows at a time, no more than the work left until the
        compiled kernel pays, so that it takes over then); the compiled kernel checks for traps
        at the end with ``check_traps``. Returns its status (``explore_kernels.DONE``, ...)."""
        K = explore_kernels
        c = self.ctl
        run = K.explore_rows.compiled if self.expected_units() >= jit.compiles_from() else K.explore_rows.py
        r0, n0, e0 = int(c[K.ROW]), self.n, self.e
        interpreted = run is K.explore_rows.py
        c[K.ROW_LIMIT] = r0 + self._interpreted_rows() if interpreted else np.iinfo(np.int64).max
        c[K.TRAPS] = check_traps and not interpreted
        with np.errstate(over="ignore"):  # the hashes and token removals wrap around (uint64), as meant
            if interpreted:  # the kernel's work by numpy, a chunk of rows at once (the same arrays)
                status = self._numpy_rows()
            else:
                status = int(run(*(g.a for g in self.states), *(g.a for g in self.edges), self.words, c, *self.tables,
                                 self.delta_h1, self.delta_h2, *self.inc, self.arcs.inc_add(self.M.a.dtype),
                                 *self.scratch))
        P, rows = self.M.a.shape[1], int(c[K.ROW]) - r0
        self.rows += rows
        self.work += (P + self.T) * rows + self.e - e0 + P * (self.n - n0)  # a new marking: a copy of P places
        return status

    def _numpy_rows(self) -> int:
        """What one call of the interpreted kernel does (:func:`explore_kernels.explore_rows`:
        the rows from ``ctl[ROW]`` up to its next checkpoint or ``ctl[ROW_LIMIT]``, then the
        checkpoint), by numpy: the firings of all those rows at once
        (:func:`explore_kernels.chunk_firings`), their successors looked up among the states'
        sorted ``H1``, new ones numbered in the order the kernel meets them. Returns the
        kernel's status; the buffers grow here, and the hash table for the states added."""
        K, c, a = explore_kernels, self.ctl, self.arcs
        r, n, e = int(c[K.ROW]), self.n, self.e
        stop = min(int(c[K.CHECK]), int(c[K.ROW_LIMIT]), r + max(1, self.NUMPY_CELLS // max(self.T, 1)))
        kinds, rows, trans, mult, flag, h1, h2 = K.chunk_firings(
            self.M.a[r:stop], self.H1.a[r:stop], self.H2.a[r:stop], a.anchor_ptr, a.anchor_t, a.no_input, a.n_in,
            a.in_place, a.in_weight, a.n_inh, a.inh_place, a.inh_weight, a.immediate, a.action, a.kernel_priority,
            a.cap, self.delta_h1, self.delta_h2, self.allow_wait)
        self.kinds.a[r:stop] = kinds
        self._learn(n)
        dst, first = self._look_up(h1, h2, n)
        m = len(first)  # new states n .. n + m - 1, first reached by the firings ``first``
        new = K.successors(self.M.a[rows[first] + r], trans[first], a.inc_ptr, a.inc_count, a.inc_place, a.inc_value)
        for g in self.states:
            g.ensure(n + m)
        for g in self.edges:
            g.ensure(e + len(rows))
        self.M.a[n:n + m] = new
        self.H1.a[n:n + m], self.H2.a[n:n + m] = h1[first], h2[first]
        self.parent.a[n:n + m] = e + first
        for g, values in zip(self.edges, (rows + r, trans, dst, mult, flag)):
            g.a[e:e + len(rows)] = values
        self._note_tokens(new, n)
        c[K.ROW], c[K.N], c[K.E] = stop, n + m, e + len(rows)
        self._grow_table()
        if n + m > c[K.MAX_STATES]:
            return K.FULL
        return self._checkpoint() if stop == c[K.CHECK] else K.LIMIT

    def _note_tokens(self, new: np.ndarray, n: int) -> None:
        """As the kernel does for the new markings ``new`` (states ``n, n + 1, ...``): the most
        tokens in a place (``ctl[TOP]``) and the first marking over the token bound and its first
        such place (``ctl[OVER_STATE]``, ``ctl[OVER_PLACE]``), unless one was found before (every
        other marking is within both, so a place over them is one the firing changed)."""
        K, c = explore_kernels, self.ctl
        if not len(new):
            return
        c[K.TOP] = max(int(c[K.TOP]), int(new.max()))
        over = new > min(int(c.view(np.uint64)[K.BOUND]), 2**63 - 1)
        if c[K.OVER_STATE] < 0 and over.any():
            s = int(np.argmax(over.any(axis=1)))
            c[K.OVER_STATE], c[K.OVER_PLACE] = n + s, int(np.argmax(over[s]))

    def _learn(self, n: int) -> None:
        """Add the states from ``_known`` to ``n`` (found by the compiled kernel or by the last
        chunk) to the sorted lookup keys."""
        if n > self._known:  # merged in (what a stable sort of old and new keys gives, in O(n))
            new = self.H1.a[self._known:n]
            order = np.argsort(new, kind="stable")
            at = np.searchsorted(self._keys, new[order], side="right")
            self._keys = np.insert(self._keys, at, new[order])
            self._ids = np.insert(self._ids, at, order + self._known)
            self._known = n

    def _look_up(self, h1: np.ndarray, h2: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The states of the successors with hashes ``h1``, ``h2`` (in firing order): known ones by
        their ``H1``, new ones numbered from ``n`` in the order first met; sets ``ctl[MERGED]`` when
        a successor's ``h2`` differs from its state's (two markings merged, as the kernel's check).
        Returns ``(dst, first)``: per firing its state, and the firings that first reach the new
        states."""
        pos = np.minimum(np.searchsorted(self._keys, h1), max(len(self._keys) - 1, 0))
        known = (self._keys[pos] == h1) if len(self._keys) else np.zeros(len(h1), dtype=bool)
        dst = np.where(known, self._ids[pos] if len(self._ids) else 0, -1)
        merged = bool((self.H2.a[dst[known]] != h2[known]).any())
        fresh = np.flatnonzero(~known)
        keys, where, inverse = np.unique(h1[fresh], return_index=True, return_inverse=True)
        order = np.argsort(where, kind="stable")  # new states in the order first met
        number = np.empty(len(keys), dtype=np.int64)
        number[order] = np.arange(len(keys))
        dst[fresh] = n + number[inverse.ravel()]
        first = fresh[where[order]]
        merged |= bool((h2[fresh] != h2[first][number[inverse.ravel()]]).any())
        if merged:
            self.ctl[explore_kernels.MERGED] = 1
        return dst, first

    def _checkpoint(self) -> int:
        """The kernel's checkpoint at the end of a chunk of rows (``ctl[ROW] == ctl[CHECK]``): a
        level that ends starts the next (or the exploration is done); returns ``LEVEL`` /
        ``CHECKPOINT`` when the kernel would stop there, else ``LIMIT`` (go on)."""
        K, c = explore_kernels, self.ctl
        r, n = int(c[K.ROW]), int(c[K.N])
        ended = r == c[K.LEVEL_END]
        if ended:
            if c[K.LEVEL_END] == n:
                return K.DONE
            c[K.LEVELS] += 1
            c[K.LEVEL_END] = n
        c[K.CHECK] = min(r + int(c[K.CHUNK]), int(c[K.LEVEL_END]))
        c[K.N_CHUNK] = n
        if (ended and c[K.EACH_LEVEL]) or c[K.TOP] > c[K.TOP_LIMIT] or c[K.OVER_STATE] >= 0 or c[K.MERGED]:
            return K.LEVEL if ended else K.CHECKPOINT
        return K.LIMIT

    def raise_on_limits(self, status: int, max_states: int, token_bound: int) -> None:
        """Raise past the indexable states or ``max_states``; at the end of a chunk of rows (the
        kernel's ``status``), on a marking over ``token_bound`` and (:class:`HashCollision`)
        when two markings were merged."""
        K = explore_kernels
        if self.n >= _MAX_INDEX:
            raise GspnrError(f"more than {_MAX_INDEX - 1:,} markings: beyond what exploration indexes")
        if self.n > max_states:
            raise StateLimitError("more than {} " + f"{max_states} reachable markings (explored "
                                  f"{int(self.ctl[K.N_CHUNK])} so far, {self.levels} levels); raise "
                                  + "{} or simplify the model", "max_states", "max_states")
        if status not in (K.DONE, K.LEVEL, K.CHECKPOINT):
            return
        if self.ctl[K.OVER_STATE] >= 0:
            raise self.token_error(token_bound)
        if self.ctl[K.MERGED]:  # a merge of two markings that the lookup hash confuses
            raise HashCollision

    def widen_to_top(self) -> None:
        """Widen the markings (and the multiplicities) for the most tokens in a place so far
        (``ctl[TOP]``) when a firing might overflow them, and tell the kernel the most tokens
        for which they suffice (``ctl[TOP_LIMIT]``)."""
        K = explore_kernels
        arcs, top = self.arcs, int(self.ctl[K.TOP])
        if top + arcs.max_gain > np.iinfo(self.M.a.dtype).max:
            self.M.widen(smallest_uint(top + arcs.max_gain))
        if arcs.max_mult(top) > np.iinfo(self.e_mult.a.dtype).max:
            self.e_mult.widen(smallest_uint(arcs.max_mult(top)))  # a multiplicity might not fit
        limit = int(np.iinfo(self.M.a.dtype).max) - arcs.max_gain
        mult_max = int(np.iinfo(self.e_mult.a.dtype).max)
        if arcs.max_cap > mult_max:
            limit = min(limit, mult_max)
        self.ctl[K.TOP_LIMIT] = min(limit, 2**63 - 1)

    def _steps_per_row(self) -> float:
        """The inner-loop steps per row so far (before any row: its places and transitions, one
        new marking's copy and one firing)."""
        return self.work / self.rows if self.rows else 2 * self.M.a.shape[1] + self.T + 1

    def expected_work(self) -> float:
        """The work done plus the work of the rows found but not yet explored, at the steps per
        row so far: what the exploration will cost at least, about (it grows as the frontier
        does; a large state space shows within its first levels)."""
        return self.work + (self.n - int(self.ctl[explore_kernels.ROW])) * self._steps_per_row()

    def expected_units(self) -> float:
        """The work units (:meth:`jit.Kernel.for_work`) of what is still to come: the numpy
        chunks' cost of the expected work (:data:`EXPLORE_STEP`) and the solve's sweeps over the
        markings and the edges expected so far (:data:`SOLVE_UNITS`), over :data:`EXPLORE_SHARE`
        (the solve's own choice is made again on its MDP, :func:`~gspnr_cli.planning.bellman.pick`)."""
        pending = self.n - int(self.ctl[explore_kernels.ROW])
        edges = self.e + pending * (self.e / self.rows if self.rows else 1.0)
        return kernel_units(self.expected_work() * EXPLORE_STEP + SOLVE_UNITS * (edges + 2 * self.n)) / EXPLORE_SHARE

    def _units_per_row(self) -> float:
        """What a row adds to :meth:`expected_units`, at the rows so far (before any: its steps,
        one firing and one new marking)."""
        per_marking = (self.e + 2 * self.n) / self.rows if self.rows else 3.0
        return kernel_units(self._steps_per_row() * EXPLORE_STEP + SOLVE_UNITS * per_marking) / EXPLORE_SHARE

    def _interpreted_rows(self) -> int:
        """Rows for the next call of the interpreted kernel: up to :data:`INTERPRETED_ROWS`, fewer
        when the expected units are close to those from which the kernel runs compiled (at the
        units per row so far)."""
        left = jit.compiles_from() - self.expected_units()  # units left until then
        return int(min(self.INTERPRETED_ROWS, max(1.0, np.ceil(left / max(self._units_per_row(), 1e-9)))))

    def _grow_table(self) -> bool:
        """A larger hash table, when the next batch might fill it past 3/4 (the kernel fills it)."""
        size = explore_kernels.table_size(self.n, len(self.scratch[2]), len(self.words))
        if size == len(self.words):
            return False
        self.words = None  # free the old one first
        self.words = np.zeros(size, dtype=np.uint64)
        self.ctl[explore_kernels.IN_TABLE] = 0
        return True

    def grow(self) -> None:
        """Make room for the next row's firings (the kernel stopped before it)."""
        n, e, T = self.n, self.e, self.T
        grew = self._grow_table()
        if n + T > len(self.H1.a):
            for g in self.states:
                g.ensure(n + T)
            grew = True
        if e + T > len(self.e_src.a):
            for g in self.edges:
                g.ensure(e + T)
            if len(self.e_src.a) > _MAX_INDEX - 1 and self.parent.a.dtype == np.int32:
                self.parent.widen(np.int64)  # edge indices might not fit (narrowed back if none)
            grew = True
        if not grew:  # pragma: no cover - the kernel stops only for want of room
            raise RuntimeError("exploration made no progress")

    def token_error(self, token_bound: int) -> GspnrError:
        """The error for the first new marking over ``token_bound`` (``ctl``): its place and path."""
        s, p = int(self.ctl[explore_kernels.OVER_STATE]), int(self.ctl[explore_kernels.OVER_PLACE])
        edge = int(self.parent.a[s])
        src, trans = self.e_src.a[:self.e], self.e_trans.a[:self.e]
        steps = path_steps(self.net, src, trans, self.parent.a[:self.n], int(src[edge]))
        return ParameterError(literal(f"place '{short_name(self.net.places[p])}' exceeds ") + "{} "
                              + literal(f"{token_bound} (the net looks unbounded); reached after "
                                        f"{steps_text(steps + [self.net.transitions[int(trans[edge])]])}"),
                              "token_bound")

    def finish(self) -> StateSpace:
        """The state space: the buffers trimmed (markings in the smallest dtype for the most
        tokens in a place, the multiplicities for the largest one, parent edges in int32 when
        they fit)."""
        n, e, top = self.n, self.e, int(self.ctl[explore_kernels.TOP])
        self.H1 = self.H2 = self.words = None  # free them before trimming the rest
        markings = self.M.finish(n)
        if smallest_uint(top) != markings.dtype:
            markings = markings.astype(smallest_uint(top))
        mult = self.e_mult.finish(e)
        if smallest_uint(int(mult.max(initial=1))) != mult.dtype:
            mult = mult.astype(smallest_uint(int(mult.max(initial=1))))  # widened for nothing, or a loose bound
        parent = self.parent.finish(n)
        if parent.dtype == np.int64 and e <= _MAX_INDEX - 1:
            parent = parent.astype(np.int32)
        return StateSpace(
            net=self.net, markings=markings, kind=self.kinds.finish(n), src=self.e_src.finish(e),
            trans=self.e_trans.finish(e), dst=self.e_dst.finish(e), mult=mult, flag=self.e_flag.finish(e),
            parent=parent, allow_wait=self.allow_wait, levels=self.levels)
