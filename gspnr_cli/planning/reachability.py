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
same numbering.

See ``docs/semantics.md`` section 4.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from gspnr_cli import jit
from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import ACTION, INFINITE, TIMED, Net
from gspnr_cli.planning import explore_kernels
from gspnr_cli.planning.options import DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND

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
        return _steps_text(steps) if steps else "(the initial marking)"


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


class _HashCollision(Exception):
    pass


class _Hasher:
    """Two independent linear 64-bit hashes of markings, so successor hashes are parent hash
    plus transition hash (no pass over the places per successor). ``h1`` (mixed) is the
    lookup key; ``h2`` tells apart markings whose ``h1`` collide (a collision of both, below
    1e-20 for a billion markings, is the only way two markings could be merged)."""

    def __init__(self, n_places: int, seed: int):
        rng = np.random.default_rng(seed)
        self.m1 = rng.integers(1, 2**63, size=n_places, dtype=np.uint64) * np.uint64(2) + np.uint64(1)
        self.m2 = rng.integers(1, 2**63, size=n_places, dtype=np.uint64) * np.uint64(2) + np.uint64(1)

    def linear(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear hashes of rows of M (wrapping uint64 arithmetic; negative entries allowed)."""
        with np.errstate(over="ignore"):
            X = M.astype(np.int64).view(np.uint64)
            return (X * self.m1).sum(axis=1, dtype=np.uint64), (X * self.m2).sum(axis=1, dtype=np.uint64)

    def linear_rows(self, A: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`linear` of the rows of a sparse integer matrix (e.g. the incidence matrix)."""
        rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        X = A.data.astype(np.int64).view(np.uint64)
        out = []
        with np.errstate(over="ignore"):
            for m in (self.m1, self.m2):
                h = np.zeros(A.shape[0], dtype=np.uint64)
                np.add.at(h, rows, X * m[A.indices])
                out.append(h)
        return out[0], out[1]


def kernel_units(steps: float) -> float:
    """The work units (:meth:`jit.Kernel.for_work`) of a job of about ``steps`` inner-loop
    steps, counting the work to come as a few times that (the kernels then run compiled once
    that pays for numba's import, or, once numba is loaded, for a kernel's cache load)."""
    return 4.0 * steps


def explore(net: Net, *, allow_wait: bool = False, max_states: int = DEFAULT_MAX_STATES,
            token_bound: int = DEFAULT_TOKEN_BOUND, progress: Callable[[int, int], None] | None = None,
            check_traps: bool = True) -> StateSpace:
    """All markings reachable from ``net.initial`` under GSPN rules (breadth-first).

    Raises :class:`GspnrError` past ``max_states`` markings, when a place exceeds
    ``token_bound`` tokens (the net is probably unbounded), and (``check_traps``) on a
    timeless trap: vanishing markings that can never be left, with a path to it.
    """
    for seed in (20260101, 7, 99991, 123456789):
        try:
            ss, unsafe = _explore(net, allow_wait, max_states, token_bound, progress, seed, check_traps)
        except _HashCollision:
            continue
        if check_traps:
            _check_traps(ss, unsafe)
        return ss
    raise RuntimeError("repeated 64-bit hash collisions during exploration")  # pragma: no cover


def _explore(net: Net, allow_wait: bool, max_states: int, token_bound: int,
             progress: Callable[[int, int], None] | None, seed: int,
             check_traps: bool = False) -> tuple[StateSpace, int | None]:
    """The state space, and (``check_traps``) the vanishing markings the compiled kernel's trap
    check left unsafe (``explore_kernels.explore_rows``; None when the last call ran
    interpreted: :func:`_check_traps` then counts them by numpy)."""
    K = explore_kernels
    arcs = _Arcs(net)
    init = net.initial.astype(np.int64)[None, :]
    top = int(init.max(initial=0))
    if top > token_bound:
        raise GspnrError(f"initial marking exceeds --token-bound {token_bound}")
    ex = _Exploration(net, arcs, _Hasher(net.n_places, seed), allow_wait, _smallest_uint(top + arcs.max_gain),
                      np.int32 if max_states < 2**31 - 1 else np.int64, _smallest_uint(arcs.max_mult(top)))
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
    INTERPRETED_ROWS = 256  # rows per call of the interpreted kernel (the choice is made again after)
    CHUNK_STEPS = 32_000_000  # inner-loop steps of a chunk of rows (between the kernel's checkpoints)

    def __init__(self, net: Net, arcs: _Arcs, hasher: _Hasher, allow_wait: bool, dtype, idx_dtype,
                 mult_dtype) -> None:
        self.net, self.arcs, self.allow_wait = net, arcs, allow_wait
        self.T = T = net.n_transitions
        self.hasher = hasher
        ns, ne = self.CAPACITY, 4 * self.CAPACITY
        self.M = _Growable(dtype, net.n_places, capacity=ns)
        self.H1, self.H2 = _Growable(np.uint64, capacity=ns), _Growable(np.uint64, capacity=ns)
        self.kinds, self.parent = _Growable(np.uint8, capacity=ns), _Growable(np.int32, capacity=ns)
        self.e_src, self.e_dst = _Growable(idx_dtype, capacity=ne), _Growable(idx_dtype, capacity=ne)
        self.e_trans = _Growable(_smallest_int(T - 1), capacity=ne)
        self.e_mult = _Growable(mult_dtype, capacity=ne)
        self.e_flag = _Growable(np.uint8, capacity=ne)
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
        # marking its places); the work to come is a few times that (compiled or not)
        self.work = 0
        self.rows = 0  # rows explored so far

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
        """One call of the kernel (compiled once the work pays for it; interpreted, a few rows at
        a time, no more than the work left until the compiled kernel pays, so that it takes over
        then); the compiled kernel checks for traps at the end with ``check_traps``. Returns its
        status (``explore_kernels.DONE``, ...)."""
        K = explore_kernels
        c = self.ctl
        run = K.explore_rows.for_work(kernel_units(self.work))
        r0, n0, e0 = int(c[K.ROW]), self.n, self.e
        interpreted = run is K.explore_rows.py
        c[K.ROW_LIMIT] = r0 + self._interpreted_rows() if interpreted else np.iinfo(np.int64).max
        c[K.TRAPS] = check_traps and not interpreted
        with np.errstate(over="ignore"):  # the hashes and token removals wrap around (uint64), as meant
            status = int(run(*(g.a for g in self.states), *(g.a for g in self.edges), self.words, c, *self.tables,
                             self.delta_h1, self.delta_h2, *self.inc, self.arcs.inc_add(self.M.a.dtype), *self.scratch))
        P, rows = self.M.a.shape[1], int(c[K.ROW]) - r0
        self.rows += rows
        self.work += (P + self.T) * rows + self.e - e0 + P * (self.n - n0)  # a new marking: a copy of P places
        return status

    def raise_on_limits(self, status: int, max_states: int, token_bound: int) -> None:
        """Raise past the indexable states or ``max_states``; at the end of a chunk of rows (the
        kernel's ``status``), on a marking over ``token_bound`` and (:class:`_HashCollision`)
        when two markings were merged."""
        K = explore_kernels
        if self.n >= _MAX_INDEX:
            raise GspnrError(f"more than {_MAX_INDEX - 1:,} markings: beyond what exploration indexes")
        if self.n > max_states:
            raise GspnrError(f"more than --max-states {max_states} reachable markings "
                             f"(explored {int(self.ctl[K.N_CHUNK])} so far, {self.levels} levels); raise "
                             f"--max-states or simplify the model")
        if status not in (K.DONE, K.LEVEL, K.CHECKPOINT):
            return
        if self.ctl[K.OVER_STATE] >= 0:
            raise self.token_error(token_bound)
        if self.ctl[K.MERGED]:  # a merge of two markings that the lookup hash confuses
            raise _HashCollision

    def widen_to_top(self) -> None:
        """Widen the markings (and the multiplicities) for the most tokens in a place so far
        (``ctl[TOP]``) when a firing might overflow them, and tell the kernel the most tokens
        for which they suffice (``ctl[TOP_LIMIT]``)."""
        K = explore_kernels
        arcs, top = self.arcs, int(self.ctl[K.TOP])
        if top + arcs.max_gain > np.iinfo(self.M.a.dtype).max:
            self.M.widen(_smallest_uint(top + arcs.max_gain))
        if arcs.max_mult(top) > np.iinfo(self.e_mult.a.dtype).max:
            self.e_mult.widen(_smallest_uint(arcs.max_mult(top)))  # a multiplicity might not fit
        limit = int(np.iinfo(self.M.a.dtype).max) - arcs.max_gain
        mult_max = int(np.iinfo(self.e_mult.a.dtype).max)
        if arcs.max_cap > mult_max:
            limit = min(limit, mult_max)
        self.ctl[K.TOP_LIMIT] = min(limit, 2**63 - 1)

    def _interpreted_rows(self) -> int:
        """Rows for the next call of the interpreted kernel: up to :data:`INTERPRETED_ROWS`, fewer
        when the work so far is close to that from which the kernel runs compiled (at the steps
        per row so far; before any row, its places and transitions, one new marking's copy and
        one firing)."""
        steps = jit.compiles_from() / kernel_units(1.0) - self.work  # steps left until then
        P = self.M.a.shape[1]
        per_row = self.work / self.rows if self.rows else 2 * P + self.T + 1
        return int(min(self.INTERPRETED_ROWS, max(1.0, np.ceil(steps / max(per_row, 1)))))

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
        steps = _path_steps(self.net, src, trans, self.parent.a[:self.n], int(src[edge]))
        return GspnrError(f"place '{_short(self.net.places[p])}' exceeds --token-bound {token_bound} "
                          f"(the net looks unbounded); reached after "
                          f"{_steps_text(steps + [self.net.transitions[int(trans[edge])]])}")

    def finish(self) -> StateSpace:
        """The state space: the buffers trimmed (markings in the smallest dtype for the most
        tokens in a place, the multiplicities for the largest one, parent edges in int32 when
        they fit)."""
        n, e, top = self.n, self.e, int(self.ctl[explore_kernels.TOP])
        self.H1 = self.H2 = self.words = None  # free them before trimming the rest
        markings = self.M.finish(n)
        if _smallest_uint(top) != markings.dtype:
            markings = markings.astype(_smallest_uint(top))
        mult = self.e_mult.finish(e)
        if _smallest_uint(int(mult.max(initial=1))) != mult.dtype:
            mult = mult.astype(_smallest_uint(int(mult.max(initial=1))))  # widened for nothing, or a loose bound
        parent = self.parent.finish(n)
        if parent.dtype == np.int64 and e <= _MAX_INDEX - 1:
            parent = parent.astype(np.int32)
        return StateSpace(
            net=self.net, markings=markings, kind=self.kinds.finish(n), src=self.e_src.finish(e),
            trans=self.e_trans.finish(e), dst=self.e_dst.finish(e), mult=mult, flag=self.e_flag.finish(e),
            parent=parent, allow_wait=self.allow_wait, levels=self.levels)


class _Growable:
    """A buffer that grows along its first axis by reallocation in place (``ndarray.resize``):
    large buffers are remapped, so growing does not copy what is already written (numpy zeroes
    the new part), and the result is the buffer itself, trimmed. A view of the buffer must not
    be used after a call that may grow it."""

    GROWTH = 1.25  # capacity factor per growth: the unused tail stays below a quarter

    def __init__(self, dtype, width: int | None = None, capacity: int = 1024) -> None:
        self.a = np.zeros((capacity,) if width is None else (capacity, width), dtype=dtype)

    def ensure(self, need: int) -> None:
        """Capacity for at least ``need`` rows."""
        if need > len(self.a):
            self.a.resize((max(need, int(len(self.a) * self.GROWTH)),) + self.a.shape[1:], refcheck=False)

    def widen(self, dtype) -> None:
        self.a = self.a.astype(dtype)

    def finish(self, n: int) -> np.ndarray:
        """The first ``n`` rows (the buffer itself, trimmed)."""
        self.a.resize((n,) + self.a.shape[1:], refcheck=False)
        return self.a


def _smallest_uint(top: int):
    for dt in (np.uint8, np.uint16, np.uint32, np.uint64):
        if top <= np.iinfo(dt).max:
            return dt
    raise GspnrError(f"{top} tokens in a place: beyond 64 bits")  # pragma: no cover


def _smallest_int(top: int):
    """The smallest signed integer dtype holding 0 .. ``top``, int16 at least: int8 would save a
    byte per edge on nets of under 128 transitions, at the price of a second compiled variant of
    every kernel that reads the edges (compiled once per machine, a few seconds each)."""
    for dt in (np.int16, np.int32):
        if top <= np.iinfo(dt).max:
            return dt
    return np.int64


def _path_steps(net: Net, src: np.ndarray, trans: np.ndarray, par: np.ndarray, state: int) -> list[str]:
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


def _short(name: str, limit: int = NAME_CHARS) -> str:
    return name if len(name) <= limit else name[:limit - 1] + "…"


def _steps_text(steps: list[str]) -> str:
    """A path for an error message, bounded: ``a -> b (2 steps)``; of a long path only its first
    and last :data:`PATH_ENDS` steps, ``a -> … -> z (65,536 steps; the first 8 and last 8 shown)``."""
    n = len(steps)
    if n <= 2 * PATH_ENDS + 1:
        return " -> ".join(map(_short, steps)) + f" ({n:,} step{'s' if n != 1 else ''})"
    head, tail = " -> ".join(map(_short, steps[:PATH_ENDS])), " -> ".join(map(_short, steps[-PATH_ENDS:]))
    return f"{head} -> … -> {tail} ({n:,} steps; the first {PATH_ENDS} and last {PATH_ENDS} shown)"


def _check_traps(ss: StateSpace, unsafe: int | None = None, max_rounds: int = 64) -> None:
    """Raise on a timeless trap: a closed set of vanishing markings (no policy can leave).

    Fast path: a vanishing marking is safe when a firing leads from it to a non-vanishing
    marking (or it offers the wait action), or to a safe marking; safety spreads backwards over
    the vanishing firings. ``unsafe``: how many vanishing markings the compiled exploration
    kernel's check left unsafe (0: none, -1: not settled); None: counted here, vectorized
    (:func:`_unsafe_left`, at most ``max_rounds`` rounds). Markings left unsafe cannot reach
    time passing: their closed SCCs are the traps (:func:`_raise_trap`, also used when the
    rounds did not settle).
    """
    if not (ss.kind == VANISHING).any():
        return
    left = _unsafe_left(ss, max_rounds) if unsafe is None else unsafe
    if left != 0:
        _raise_trap(ss)


def _unsafe_left(ss: StateSpace, max_rounds: int) -> int:
    """The vanishing markings :func:`_check_traps` leaves unsafe, by numpy: the firings that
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


def _raise_trap(ss: StateSpace) -> None:
    """Find the closed vanishing SCCs and raise on the first (no-op when there is none)."""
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
            f"leave, e.g. [{_short(net.marking_str(ss.markings[first_state]), 400)}], reached by "
            f"{ss.describe_path(first_state)}")


def find_marking(ss: StateSpace, marking: np.ndarray) -> int:
    """The index of ``marking`` among the state space's markings, or -1 (one vectorized scan:
    for the rare lookups outside an exploration, e.g. a resumed run's marking)."""
    m = np.asarray(marking, dtype=np.int64)
    if m.shape != (ss.markings.shape[1],) or m.min(initial=0) < 0 or m.max(initial=0) > np.iinfo(ss.markings.dtype).max:
        return -1
    hit = np.flatnonzero((ss.markings == m.astype(ss.markings.dtype)).all(axis=1))
    return int(hit[0]) if len(hit) else -1
