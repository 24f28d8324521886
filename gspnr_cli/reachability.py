"""Reachable markings: breadth-first exploration vectorized over whole frontiers.

Each BFS level computes, for all frontier markings at once, the enabling degree of every
transition (numpy over arcs), keeps the transitions allowed by the GSPN rules (immediate
transitions of the highest enabled priority pre-empt timed ones), fires them, and
deduplicates the successors against all markings seen so far with 64-bit hashes kept in
sorted chunks (``searchsorted``), verified against the stored markings. State numbering is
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
from gspnr_cli.net import ACTION, INFINITE, RANDOM, TIMED, Net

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
        return " -> ".join(steps) if steps else "(the initial marking)"


class _Arcs:
    """Arc arrays grouped by transition, for vectorized enabling tests."""

    def __init__(self, net: Net):
        T = net.n_transitions
        pre = net.pre.tocsr()
        self.in_p = pre.indices.astype(np.intp)
        self.in_w = pre.data.astype(np.int64)
        counts = np.diff(pre.indptr)
        self.has_input = counts > 0
        # reduceat needs a start index per transition; transitions without inputs are fixed after
        self.in_start = np.minimum(pre.indptr[:-1], max(len(self.in_p) - 1, 0)).astype(np.intp)
        inh = net.inhibit.tocsr()
        self.inh_rows = np.repeat(np.arange(T), np.diff(inh.indptr))
        self.inh_p = inh.indices.astype(np.intp)
        self.inh_w = inh.data.astype(np.int64)
        self.servers = net.servers.astype(np.int64)
        self.timed = net.kind == TIMED
        self.immediate = ~self.timed
        self.action = net.kind == ACTION
        self.random = net.kind == RANDOM
        self.priority = np.where(self.immediate, net.priority, 0).astype(np.int64)
        self.heavy = self.in_w > 1
        self.single_input = bool((counts == 1).all())
        self.single_priority = len(np.unique(self.priority[self.immediate])) <= 1
        self.delta = np.asarray(net.incidence.toarray(), dtype=np.int32) if T * net.n_places <= 50_000_000 else None
        self.incidence = net.incidence

    def degree(self, F: np.ndarray) -> np.ndarray:
        """Enabling degree (n x T): min over input arcs of floor(m[p]/w); 0 when disabled."""
        n, T = F.shape[0], len(self.has_input)
        big = np.iinfo(F.dtype).max
        if len(self.in_p) == 0:
            deg = np.full((n, T), big, dtype=F.dtype)
        elif self.single_input:
            deg = F[:, self.in_p]
            if self.heavy.any():
                deg[:, self.heavy] //= self.in_w[self.heavy].astype(F.dtype)
        else:
            per_arc = F[:, self.in_p]
            if self.heavy.any():
                per_arc[:, self.heavy] //= self.in_w[self.heavy].astype(F.dtype)
            deg = np.minimum.reduceat(per_arc, self.in_start, axis=1)
        if not self.has_input.all():
            deg[:, ~self.has_input] = big
        if len(self.inh_p):
            blocked = F[:, self.inh_p] >= self.inh_w
            if blocked.any():
                rows, arcs = np.nonzero(blocked)
                deg[rows, self.inh_rows[arcs]] = 0
        return deg

    def fire(self, F: np.ndarray, rows: np.ndarray, ts: np.ndarray) -> np.ndarray:
        if self.delta is not None:
            return F[rows] + self.delta[ts]
        return F[rows] + np.asarray(self.incidence[ts].toarray(), dtype=F.dtype)


class _Visited:
    """Hash -> state index, as sorted chunks merged like a binary counter."""

    def __init__(self) -> None:
        self.chunks: list[tuple[np.ndarray, np.ndarray]] = []

    def lookup(self, h: np.ndarray) -> np.ndarray:
        out = np.full(len(h), -1, dtype=np.int64)
        for keys, idx in self.chunks:
            pos = np.searchsorted(keys, h)
            pos[pos == len(keys)] = 0
            hit = (keys[pos] == h) & (out < 0)
            out[hit] = idx[pos[hit]]
        return out

    def add(self, h: np.ndarray, idx: np.ndarray) -> None:
        order = np.argsort(h, kind="stable")
        self.chunks.append((h[order], idx[order]))
        while len(self.chunks) > 1 and len(self.chunks[-2][0]) <= 2 * len(self.chunks[-1][0]):
            (k1, i1), (k2, i2) = self.chunks[-2], self.chunks[-1]
            keys = np.concatenate([k1, k2])
            order = np.argsort(keys, kind="stable")
            self.chunks[-2:] = [(keys[order], np.concatenate([i1, i2])[order])]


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
    work = np.int32 if token_bound < 2**31 - 2**20 else np.int64  # frontier arithmetic
    init = net.initial.astype(work)[None, :]
    if init.size and init.max() > token_bound:
        raise GspnrError(f"initial marking exceeds --token-bound {token_bound}")
    delta_h1, delta_h2 = hasher.linear(arcs.delta if arcs.delta is not None else net.incidence.toarray())
    visited = _Visited()
    f1, f2 = hasher.linear(init)
    visited.add(hasher.mix(f1), np.array([0], dtype=np.int64))
    store = _Store(np.uint16 if token_bound <= 65535 else np.uint32, P)
    store.append(init)
    kinds: list[np.ndarray] = []
    e_src: list[np.ndarray] = []
    e_trans: list[np.ndarray] = []
    e_dst: list[np.ndarray] = []
    e_mult: list[np.ndarray] = []
    e_flag: list[np.ndarray] = []
    parent = [np.array([-1], dtype=np.int64)]
    n_states, n_edges, levels = 1, 0, 0
    frontier, first = init, 0  # first: global index of frontier[0]
    chunk = max(1, 8_000_000 // max(1, len(arcs.in_p) + T))
    while len(frontier):
        levels += 1
        next_rows: list[np.ndarray] = []
        next_h1: list[np.ndarray] = []
        next_h2: list[np.ndarray] = []
        level_start = n_states
        for c0 in range(0, len(frontier), chunk):
            F = frontier[c0:c0 + chunk]
            F1, F2 = f1[c0:c0 + chunk], f2[c0:c0 + chunk]
            base = first + c0
            deg = arcs.degree(F)
            enabled = deg > 0
            imm = enabled & arcs.immediate
            if arcs.single_priority:
                vanishing = imm.any(axis=1)
                fire_imm = imm
            else:
                top = np.where(imm, arcs.priority, 0).max(axis=1) if T else np.zeros(len(F), np.int64)
                vanishing = top > 0
                fire_imm = imm & (arcs.priority == top[:, None])
            timed_en = enabled & arcs.timed
            fire = np.where(vanishing[:, None], fire_imm, timed_en)
            kinds.append(np.where(vanishing, VANISHING,
                                  np.where(timed_en.any(axis=1), TANGIBLE, DEAD)).astype(np.uint8))
            rows, ts = np.nonzero(fire)
            flags = np.zeros(len(rows), dtype=np.uint8)
            if allow_wait:
                wait_rows = vanishing & (fire_imm & arcs.action).any(axis=1) & timed_en.any(axis=1)
                if wait_rows.any():
                    wr, wt = np.nonzero(timed_en & wait_rows[:, None])
                    rows = np.concatenate([rows, wr])
                    ts = np.concatenate([ts, wt])
                    flags = np.concatenate([flags, np.ones(len(wr), dtype=np.uint8)])
                    order = np.lexsort((ts, flags, rows))
                    rows, ts, flags = rows[order], ts[order], flags[order]
            if len(rows) == 0:
                continue
            d = deg[rows, ts].astype(np.int64)
            srv = arcs.servers[ts]
            mult = np.where(arcs.timed[ts], np.where(srv == INFINITE, d, np.minimum(d, srv)), 1)
            with np.errstate(over="ignore"):
                h1 = hasher.mix(F1[rows] + delta_h1[ts])
                h2 = F2[rows] + delta_h2[ts]
            uniq, first_idx, inverse = np.unique(h1, return_index=True, return_inverse=True)
            if not np.array_equal(h2, h2[first_idx[inverse]]):
                raise _HashCollision
            cand = arcs.fire(F, rows[first_idx], ts[first_idx])  # one row per distinct successor
            if cand.size and cand.max() > token_bound:
                r, p = np.argwhere(cand > token_bound)[0]
                at = int(first_idx[r])
                raise GspnrError(f"place '{net.places[p]}' exceeds --token-bound {token_bound} "
                                 f"(the net looks unbounded); reached after "
                                 f"{_path_text(net, e_src, e_trans, parent, base + int(rows[at]))} -> "
                                 f"{net.transitions[int(ts[at])]}")
            found = visited.lookup(uniq)
            old = found >= 0
            if old.any() and not np.array_equal(store.rows(found[old]), cand[old]):
                raise _HashCollision
            new = np.flatnonzero(~old)
            new = new[np.argsort(first_idx[new], kind="stable")]  # BFS order, hash-independent
            if n_states + len(new) > max_states:
                raise GspnrError(f"more than --max-states {max_states} reachable markings "
                                 f"(explored {n_states} so far, {levels} levels); raise --max-states "
                                 f"or simplify the model")
            ids = found
            ids[new] = np.arange(n_states, n_states + len(new))
            visited.add(uniq[new], ids[new])
            new_rows = cand[new]
            store.append(new_rows)
            next_rows.append(new_rows)
            nh2 = h2[first_idx[new]]
            with np.errstate(over="ignore"):
                next_h1.append(F1[rows[first_idx[new]]] + delta_h1[ts[first_idx[new]]])
            next_h2.append(nh2)
            parent.append(n_edges + first_idx[new].astype(np.int64))
            n_states += len(new)
            e_src.append(base + rows.astype(np.int64))
            e_trans.append(ts.astype(np.int32))
            e_dst.append(ids[inverse])
            e_mult.append(mult)
            e_flag.append(flags)
            n_edges += len(rows)
        if progress is not None:
            progress(n_states, levels)
        first = level_start
        if next_rows:
            frontier = np.concatenate(next_rows)
            f1, f2 = np.concatenate(next_h1), np.concatenate(next_h2)
        else:
            frontier = np.zeros((0, P), dtype=work)
    markings = store.finish()
    idx_dtype = np.int32 if n_states < 2**31 else np.int64

    def cat(parts: list[np.ndarray], dtype) -> np.ndarray:
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype=dtype)

    mult_all = cat(e_mult, np.int64)
    return StateSpace(
        net=net, markings=markings, kind=cat(kinds, np.uint8),
        src=cat(e_src, idx_dtype), trans=cat(e_trans, np.int32), dst=cat(e_dst, idx_dtype),
        mult=mult_all.astype(np.int32 if (mult_all.max(initial=0) < 2**31) else np.int64),
        flag=cat(e_flag, np.uint8), parent=cat(parent, np.int64), allow_wait=allow_wait, levels=levels)


class _Store:
    """All explored markings in one growable buffer (capacity doubling)."""

    def __init__(self, dtype, n_places: int) -> None:
        self.buf = np.zeros((1024, n_places), dtype=dtype)
        self.n = 0

    def append(self, rows: np.ndarray) -> None:
        need = self.n + len(rows)
        if need > len(self.buf):
            grown = np.zeros((max(need, 2 * len(self.buf)), self.buf.shape[1]), dtype=self.buf.dtype)
            grown[:self.n] = self.buf[:self.n]
            self.buf = grown
        self.buf[self.n:need] = rows
        self.n = need

    def rows(self, idx: np.ndarray) -> np.ndarray:
        return self.buf[idx]

    def finish(self) -> np.ndarray:
        m = self.buf[:self.n]
        top = int(m.max()) if m.size else 0
        for dt in (np.uint8, np.uint16, np.uint32):
            if top <= np.iinfo(dt).max:
                return np.ascontiguousarray(m, dtype=dt)
        return m.copy()  # pragma: no cover


def _path_text(net: Net, e_src, e_trans, parent, state: int) -> str:
    src = np.concatenate(e_src) if e_src else np.zeros(0, np.int64)
    trans = np.concatenate(e_trans) if e_trans else np.zeros(0, np.int32)
    par = np.concatenate(parent)
    steps = []
    while state != 0 and state < len(par):
        e = int(par[state])
        steps.append(net.transitions[int(trans[e])])
        state = int(src[e])
    return " -> ".join(steps[::-1]) if steps else "the initial marking"


def _check_traps(ss: StateSpace) -> None:
    """Raise on a timeless trap: a closed set of vanishing markings (no policy can leave)."""
    van = ss.kind == VANISHING
    if not van.any():
        return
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
    van_labels = np.unique(label[van])
    trapped = van_labels[~leaves[van_labels]]
    if len(trapped):
        members = np.flatnonzero(van & np.isin(label, trapped[:1]))
        first_state = int(members.min())
        net = ss.net
        raise GspnrError(
            f"timeless trap: {len(members)} vanishing marking(s) that immediate transitions can never "
            f"leave, e.g. [{net.marking_str(ss.markings[first_state])}], reached by "
            f"{ss.describe_path(first_state)}")
