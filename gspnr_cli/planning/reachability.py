"""Reachable markings: breadth-first exploration vectorized over whole frontiers.

Each BFS level computes, for all frontier markings at once, the enabling degrees of the
transitions that can be enabled (each is anchored at one input place, so the work is per
marked place rather than per transition), keeps the transitions allowed by the GSPN rules (immediate
transitions of the highest enabled priority pre-empt timed ones), and deduplicates the
successors against all markings seen so far in a vectorized open-addressing hash table keyed
by a 64-bit linear hash (successor hash = parent hash + transition hash, no pass over the
places), checked by a second independent 64-bit hash; only new successors are materialized,
written straight into the one buffer that holds all markings (in the smallest unsigned dtype
in which no firing can overflow; a frontier is a range of its rows). State numbering is
breadth-first and does not depend on the hash: same net, same numbering.

See ``docs/semantics.md`` section 4.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning import explore_kernels
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, TIMED, Net

TANGIBLE, VANISHING, DEAD = 0, 1, 2
STATE_KIND_NAMES = ("tangible", "vanishing", "dead")
# edge flags
FIRE, WAIT_FIRE = 0, 1  # WAIT_FIRE: a timed firing offered by the wait action of a vanishing marking

DEFAULT_MAX_STATES = 5_000_000
DEFAULT_TOKEN_BOUND = 65535


@dataclass(frozen=True, eq=False)
class StateSpace:
    """The reachable markings of a net and the firings between them.

    ``markings[N, P]`` (smallest unsigned dtype that fits), state 0 is the initial marking;
    ``kind[N]`` TANGIBLE/VANISHING/DEAD. Edges (sorted by source, then flag, then
    transition): ``src``, ``trans``, ``dst`` and ``mult`` (timed firings: number of busy
    servers, min(enabling degree, servers), so the effective rate is ``rate * mult``;
    immediate firings: 1), ``flag`` (FIRE, or WAIT_FIRE for the timed firings a vanishing
    marking offers through the wait action, present only with ``allow_wait``).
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
        self.has_input = counts > 0
        inh = net.inhibit.tocsr()
        self.inh_rows = np.repeat(np.arange(T), np.diff(inh.indptr))
        self.inh_p = inh.indices.astype(np.intp)
        self.inh_w = inh.data.astype(np.int64)
        self.servers = net.servers.astype(np.int64)
        # per transition, the most firings that proceed at once: servers (timed), 1 (immediate)
        self.cap = np.where(net.kind == TIMED, np.where(self.servers == INFINITE, np.iinfo(np.int64).max,
                                                        self.servers), 1).astype(np.int64)
        self.timed = net.kind == TIMED
        self.immediate = ~self.timed
        self.action = net.kind == ACTION
        self.random = net.kind == RANDOM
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
        self._buffers: list | None = None  # successors' outputs, reused

    def _sparse_tables(self, net: Net, pre: sp.csr_matrix, inh: sp.csr_matrix, counts: np.ndarray) -> None:
        """Tables for :meth:`enabled`: each transition with inputs is *anchored* at its first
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
        self.anchor_cnt = np.diff(self.anchor_ptr)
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
        self.unit_anchor = bool((self.in_weight[0] == 1).all()) if k_in else True
        self.max_weight = int(self.in_w.max(initial=1))
        # does enabled() list each row's pairs in transition order already (anchors in that order)?
        self.in_order = not len(self.no_input) and bool((np.diff(self.anchor_t) > 0).all())
        # can a transition anchored at a marked place still be disabled?
        self.may_disable = k_in > 1 or k_inh > 0 or not self.unit_anchor
        self.max_gain = int(max(self.inc_value.max(initial=0), 0))  # most tokens a firing adds to a place
        # the kernel's priorities: all alike (0) when one level, so every enabled immediate one fires
        self.kernel_priority = np.zeros(T, dtype=np.int64) if self.single_priority else self.priority

    def successors(self, F: np.ndarray, F1: np.ndarray, F2: np.ndarray, *, allow_wait: bool,
                   delta_h1: np.ndarray, delta_h2: np.ndarray, work: float) -> tuple:
        """The firings the GSPN rules allow in the markings ``F`` (hashes ``F1``, ``F2``):
        ``(kind per marking, rows, transitions, mult, flags, h1, h2, lookup key)``, sorted by
        row, flag, transition, in one pass over the rows (:func:`explore_kernels.successors`,
        compiled or not by ``work``)."""
        n, T = len(F), len(self.cap)
        run = explore_kernels.successors.for_work(work)
        kind = np.empty(n, dtype=np.uint8)
        out = self._scratch(4 * n + T)
        buf_t, buf_d = np.empty(T, dtype=np.intp), np.empty(T, dtype=np.int64)
        r, end = 0, 0
        while True:
            with np.errstate(over="ignore"):  # the hashes wrap around (uint64), as meant
                r, end = run(F, F1, F2, r, self.anchor_ptr, self.anchor_t, self.n_in, self.in_place, self.in_weight,
                             self.n_inh, self.inh_place, self.inh_weight, self.no_input, self.immediate,
                             self.action, self.kernel_priority, self.cap, delta_h1, delta_h2, allow_wait, end,
                             kind, *out, buf_t, buf_d)
            if r == n:
                break
            out = self._scratch(len(out[0]) + max(len(out[0]) // 2, 4 * (n - r) + T))  # ~4 firings a row left
        rows, ts, mult, flags, h1, h2, key = (x[:end] for x in out)
        return kind, rows, ts, mult, flags, h1, h2, key

    _SCRATCH = (np.intp, np.intp, np.int64, np.uint8, np.uint64, np.uint64, np.uint64)

    def _scratch(self, size: int) -> list:
        """The successors' output buffers, at least ``size`` long: kept from one call to the next
        (memory already touched is reused; the caller consumes a call's outputs before the next)."""
        have = self._buffers
        if have is None or len(have[0]) < size:
            if have is not None:
                size = max(size, len(have[0]) * 3 // 2)
            keep = 0 if have is None else len(have[0])
            grown = [np.empty(size, dtype=dt) for dt in self._SCRATCH]
            for g, h in zip(grown, have or ()):
                g[:keep] = h
            self._buffers = have = grown
        return have

    def fire_into(self, F: np.ndarray, rows: np.ndarray, ts: np.ndarray, out: np.ndarray) -> None:
        """Write the markings reached by firing ``ts[i]`` in ``F[rows[i]]`` into ``out``. Only
        the places a transition changes are touched (its row of the incidence matrix); the
        caller makes sure the dtype cannot overflow (unsigned wrap-around makes the removal
        of tokens exact)."""
        np.take(F, rows, axis=0, out=out, mode="clip")
        if not len(ts):
            return
        W = out.shape[1]
        cnt = self.inc_count[ts]
        ends = np.cumsum(cnt)
        offs = np.repeat(self.inc_ptr[ts] - (ends - cnt), cnt) + np.arange(int(ends[-1]))
        flat = out.reshape(-1)
        flat[np.repeat(np.arange(len(ts), dtype=np.intp) * W, cnt) + self.inc_place[offs]] += \
            self.inc_value[offs].astype(out.dtype)


_MAX_INDEX = 1 << 31  # state indices must fit in 31 bits (int32 edge arrays)


class _Table:
    """Open-addressing hash table (linear probing, load <= 1/2): 64-bit key -> state index.

    One 64-bit word per slot, so a probe is one memory access: the key's low 32 bits (its
    fingerprint, never 0) above a 32-bit value; the slot comes from the key's high bits. Two
    keys alike in both are taken for one marking, which the caller's second hash catches.
    ``resolve`` handles a whole batch of keys, duplicates included, key by key in batch order
    (one compiled loop, :func:`explore_kernels.table_resolve`), so every group of equal keys
    is represented by its first occurrence, which gets the next state index. The table keeps
    no keys: ``keys_of(n)`` gives back those of states ``0 .. n - 1`` when it grows.
    """

    def __init__(self, keys_of: Callable[[int], np.ndarray], bits: int = 16) -> None:
        self.keys_of = keys_of
        self.bits = bits
        self.words = np.zeros(1 << bits, dtype=np.uint64)
        self.n = 0

    def _grow(self, n_old: int, batch_new: np.ndarray, work: float) -> None:
        """Rehash into a table twice as large: the states before the batch (``keys_of``), then
        the batch's new keys so far, in index order."""
        self.bits += 1
        self.words = np.zeros(1 << self.bits, dtype=np.uint64)
        keys = np.concatenate([self.keys_of(n_old), batch_new])
        explore_kernels.table_insert.for_work(work)(self.words, 64 - self.bits, keys)

    def resolve(self, keys: np.ndarray, work: float) -> tuple[np.ndarray, np.ndarray]:
        """``(state, new)``: the state index of each key, and the batch indices of the keys not
        seen before (first occurrences, in batch order), which get the next state indices."""
        n = len(keys)
        if self.n + n >= _MAX_INDEX:
            raise GspnrError(f"more than {_MAX_INDEX - 1:,} markings: beyond what exploration indexes")
        run = explore_kernels.table_resolve.for_work(work)
        state = np.empty(n, dtype=np.int64)
        new = np.empty(n, dtype=np.intp)
        i, n_new, n_old = 0, 0, self.n
        while True:
            i, n_next, n_new = run(self.words, 64 - self.bits, keys, i, self.n, len(self.words) // 2,
                                   state, new, n_new)
            self.n = int(n_next)
            if i == n:
                return state, new[:n_new]
            self._grow(n_old, keys[new[:n_new]], work)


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

    @staticmethod
    def mix(x: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):
            x = x ^ (x >> np.uint64(31))
            x *= np.uint64(0x9E3779B97F4A7C15)
            x ^= x >> np.uint64(29)
        return x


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
            ss = _explore(net, allow_wait, max_states, token_bound, progress, seed)
        except _HashCollision:
            continue
        if check_traps:
            _check_traps(ss)
        return ss
    raise RuntimeError("repeated 64-bit hash collisions during exploration")  # pragma: no cover


def _explore(net: Net, allow_wait: bool, max_states: int, token_bound: int,
             progress: Callable[[int, int], None] | None, seed: int) -> StateSpace:
    arcs = _Arcs(net)
    P, T = net.n_places, net.n_transitions
    hasher = _Hasher(P, seed)
    init = net.initial.astype(np.int64)[None, :]
    top = int(init.max(initial=0))
    if top > token_bound:
        raise GspnrError(f"initial marking exceeds --token-bound {token_bound}")
    delta_h1, delta_h2 = hasher.linear_rows(arcs.incidence)
    # all markings so far, in a dtype in which no firing can overflow (widened as tokens grow)
    M = _Growable(_smallest_uint(top + arcs.max_gain), P)
    M.append(init)
    f1, f2 = hasher.linear(init)
    H1, H2 = _Growable(np.uint64), _Growable(np.uint64)  # both hashes of every marking
    H1.append(f1)
    H2.append(f2)
    table = _Table(lambda n: hasher.mix(H1.a[:n]))
    table.resolve(hasher.mix(f1), 0)
    idx_dtype = np.int32 if max_states < 2**31 - 1 else np.int64
    kinds = _Growable(np.uint8)
    e_src, e_dst = _Growable(idx_dtype), _Growable(idx_dtype)
    e_trans, e_mult, e_flag = _Growable(np.int32), _Growable(np.int32), _Growable(np.uint8)
    parent = _Growable(np.int64)
    parent.append(np.array([-1]))
    levels = 0
    # inner-loop steps so far; the work to come is a few times that (kernels compiled or not)
    work = 0
    lo, hi = 0, 1  # the frontier: states lo .. hi - 1
    chunk = max(1, 32_000_000 // max(1, P + T))  # rows per step: bounds the per-step arrays
    while lo < hi:
        levels += 1
        for a in range(lo, hi, chunk):
            b = min(a + chunk, hi)
            work += (P + T) * (b - a)
            kind, rows, ts, mult, flags, h1, h2, key = arcs.successors(
                M.a[a:b], H1.a[a:b], H2.a[a:b], allow_wait=allow_wait,
                delta_h1=delta_h1, delta_h2=delta_h2, work=4 * work)
            kinds.append(kind)
            if len(rows) == 0:
                continue
            work += len(key)
            state, new = table.resolve(key, 4 * work)  # new: first occurrences, so numbering is BFS
            n_states = M.n
            if n_states + len(new) > max_states:
                raise GspnrError(f"more than --max-states {max_states} reachable markings "
                                 f"(explored {n_states} so far, {levels} levels); raise --max-states "
                                 f"or simplify the model")
            if top + arcs.max_gain > np.iinfo(M.a.dtype).max:
                M.widen(_smallest_uint(top + arcs.max_gain))
            M.reserve(len(new))
            out = M.a[n_states:n_states + len(new)]
            arcs.fire_into(M.a[a:b], rows[new], ts[new], out)
            new_top = int(out.max()) if out.size else 0
            if new_top > token_bound:
                r, p = np.argwhere(out > token_bound)[0]
                at = int(new[r])
                steps = _path_steps(net, e_src, e_trans, parent, a + int(rows[at]))
                raise GspnrError(f"place '{_short(net.places[p])}' exceeds --token-bound {token_bound} "
                                 f"(the net looks unbounded); reached after "
                                 f"{_steps_text(steps + [net.transitions[int(ts[at])]])}")
            top = max(top, new_top)
            M.n += len(new)
            H1.append(h1[new])
            H2.append(h2[new])
            if not np.array_equal(H2.a[state], h2):  # a merge of two markings that h1 confuses
                raise _HashCollision
            parent.append(e_src.n + new)
            if mult.dtype.itemsize >= 4 and e_mult.a.dtype == np.int32 and int(mult.max()) > 2**31 - 1:
                e_mult.widen(np.int64)  # more than 2**31 tokens in an input place
            e_src.append(a + rows)
            e_trans.append(ts)
            e_dst.append(state)
            e_mult.append(mult)
            e_flag.append(flags)
        if progress is not None:
            progress(M.n, levels)
        lo, hi = hi, M.n
    markings = M.finish()
    if _smallest_uint(top) != markings.dtype:
        markings = markings.astype(_smallest_uint(top))
    return StateSpace(
        net=net, markings=markings, kind=kinds.finish(), src=e_src.finish(), trans=e_trans.finish(),
        dst=e_dst.finish(), mult=e_mult.finish(), flag=e_flag.finish(), parent=parent.finish(),
        allow_wait=allow_wait, levels=levels)


class _Growable:
    """An array that grows along its first axis by reallocation in place (``ndarray.resize``):
    large buffers are remapped, so growing neither copies nor touches again what is already
    written, and the result is the buffer itself, trimmed. A view of the buffer must not be
    used after a call that may grow it."""

    def __init__(self, dtype, width: int | None = None, capacity: int = 1024) -> None:
        self.a = np.zeros((capacity,) if width is None else (capacity, width), dtype=dtype)
        self.n = 0

    def reserve(self, extra: int) -> None:
        need = self.n + extra
        if need > len(self.a):
            self.a.resize((max(need, len(self.a) * 3 // 2),) + self.a.shape[1:], refcheck=False)

    def append(self, x: np.ndarray) -> None:
        self.reserve(len(x))
        self.a[self.n:self.n + len(x)] = x
        self.n += len(x)

    def widen(self, dtype) -> None:
        self.a = self.a.astype(dtype)

    def finish(self) -> np.ndarray:
        self.a.resize((self.n,) + self.a.shape[1:], refcheck=False)
        return self.a


def _smallest_uint(top: int):
    for dt in (np.uint8, np.uint16, np.uint32, np.uint64):
        if top <= np.iinfo(dt).max:
            return dt
    raise GspnrError(f"{top} tokens in a place: beyond 64 bits")  # pragma: no cover


def _path_steps(net: Net, e_src: _Growable, e_trans: _Growable, parent: _Growable, state: int) -> list[str]:
    """The transitions of the BFS path from the initial marking to ``state`` (during exploration)."""
    src, trans, par = e_src.a[:e_src.n], e_trans.a[:e_trans.n], parent.a[:parent.n]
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


def _check_traps(ss: StateSpace, max_rounds: int = 64) -> None:
    """Raise on a timeless trap: a closed set of vanishing markings (no policy can leave).

    Fast path: a vanishing marking is safe when a firing leads from it to a non-vanishing
    marking (or it offers the wait action), or to a safe marking; safety spreads backwards
    over the vanishing firings for as many rounds as the longest vanishing chain. Markings
    left unsafe cannot reach time passing: their closed SCCs are the traps
    (:func:`_raise_trap`, also used when the chains are longer than ``max_rounds``).
    """
    van = ss.kind == VANISHING
    if not van.any():
        return
    fire = ss.flag == FIRE
    s, d = ss.src[fire], ss.dst[fire]
    keep = van[s]
    s, d = s[keep], d[keep]
    safe = np.zeros(ss.n_states, dtype=bool)
    safe[s[~van[d]]] = True
    if ss.allow_wait:
        safe[ss.src[ss.flag == WAIT_FIRE]] = True
    keep = ~safe[s]
    s, d = s[keep], d[keep]
    for _ in range(max_rounds):
        hit = safe[d]
        if not hit.any():
            if (van & ~safe).any():
                _raise_trap(ss)
            return
        safe[s[hit]] = True
        keep = ~safe[s]
        s, d = s[keep], d[keep]
    _raise_trap(ss)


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
