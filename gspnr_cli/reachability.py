"""Reachable markings: breadth-first exploration vectorized over whole frontiers.

Each BFS level computes, for all frontier markings at once, the enabling degrees of the
transitions that can be enabled (each is anchored at one input place, so the work is per
marked place rather than per transition), keeps the transitions allowed by the GSPN rules (immediate
transitions of the highest enabled priority pre-empt timed ones), and deduplicates the
successors against all markings seen so far in a vectorized open-addressing hash table keyed
by a 64-bit linear hash (successor hash = parent hash + transition hash, no pass over the
places), checked by a second independent 64-bit hash; only new successors are materialized.
State numbering is breadth-first and does not depend on the hash: same net, same numbering.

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

    def _sparse_tables(self, net: Net, pre: sp.csr_matrix, inh: sp.csr_matrix, counts: np.ndarray) -> None:
        """Tables for :meth:`enabled`: each transition with inputs is *anchored* at its first
        input place (it can only be enabled where that place is marked); input and inhibitor
        arcs padded to a fixed number per transition (pad columns: P holds 'infinitely many'
        tokens, P + 1 none)."""
        P, T = net.n_places, net.n_transitions
        anchor = np.where(counts > 0, self.in_p[np.minimum(pre.indptr[:-1], max(len(self.in_p) - 1, 0))]
                          if len(self.in_p) else 0, -1)
        with_in = np.flatnonzero(counts > 0)
        order = np.argsort(anchor[with_in], kind="stable")
        self.anchor_t = with_in[order]
        self.anchor_ptr = np.concatenate([[0], np.cumsum(np.bincount(anchor[with_in], minlength=P))]).astype(np.intp)
        self.no_input = np.flatnonzero(counts == 0)
        k_in = int(counts.max(initial=0))
        self.pad_in_p = np.full((k_in, T), P, dtype=np.intp)
        self.pad_in_w = np.ones((k_in, T), dtype=np.int64)
        slot = np.arange(len(self.in_p)) - np.repeat(pre.indptr[:-1], counts)
        rows_of_arc = np.repeat(np.arange(T), counts)
        self.pad_in_p[slot, rows_of_arc] = self.in_p
        self.pad_in_w[slot, rows_of_arc] = self.in_w
        n_inh = np.diff(inh.indptr)
        k_inh = int(n_inh.max(initial=0))
        self.pad_inh_p = np.full((k_inh, T), P + 1, dtype=np.intp)
        self.pad_inh_w = np.ones((k_inh, T), dtype=np.int64)
        islot = np.arange(len(self.inh_p)) - np.repeat(inh.indptr[:-1], n_inh)
        self.pad_inh_p[islot, self.inh_rows] = self.inh_p
        self.pad_inh_w[islot, self.inh_rows] = self.inh_w
        self.unit_weights = bool((self.in_w == 1).all())

    def pad(self, M: np.ndarray) -> np.ndarray:
        """Markings with the two pad columns :meth:`enabled` reads (P: 'infinitely many'
        tokens, P + 1: none). Frontiers are kept padded; firing leaves the pads unchanged."""
        n, P = M.shape
        out = np.empty((n, P + 2), dtype=M.dtype)
        out[:, :P] = M
        out[:, P] = np.iinfo(M.dtype).max
        out[:, P + 1] = 0
        return out

    def enabled(self, Fp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Enabled (row, transition) pairs of the padded markings ``Fp`` with their enabling
        degrees, sorted by row then transition. Work is per marked place, not per transition."""
        n, P = Fp.shape[0], Fp.shape[1] - 2
        T = len(self.has_input)
        big = np.iinfo(Fp.dtype).max
        flat_nz = np.flatnonzero(Fp[:, :P] != 0)  # 1-D nonzero of a bool array: fast
        nzr = flat_nz // P
        nzp = flat_nz - nzr * P
        cnt = np.diff(self.anchor_ptr)[nzp]
        total = int(cnt.sum())
        ends = np.cumsum(cnt)
        offs = np.repeat(self.anchor_ptr[nzp] - (ends - cnt), cnt) + np.arange(total)
        rows = np.repeat(nzr, cnt)
        ts = self.anchor_t[offs]
        if len(self.no_input):
            rows = np.concatenate([rows, np.repeat(np.arange(n), len(self.no_input))])
            ts = np.concatenate([ts, np.tile(self.no_input, n)])
        flat = Fp.ravel()
        base = rows.astype(np.intp) * (P + 2)
        deg = np.full(len(rows), big, dtype=Fp.dtype)
        for k in range(self.pad_in_p.shape[0]):
            tokens = flat[base + self.pad_in_p[k, ts]]
            deg = np.minimum(deg, tokens if self.unit_weights else tokens // self.pad_in_w[k, ts].astype(Fp.dtype))
        for k in range(self.pad_inh_p.shape[0]):
            deg[flat[base + self.pad_inh_p[k, ts]] >= self.pad_inh_w[k, ts]] = 0
        keep = deg > 0
        rows, ts, deg = rows[keep], ts[keep], deg[keep]
        order = np.argsort(rows.astype(np.int64) * T + ts, kind="stable")
        return rows[order], ts[order], deg[order]

    def successors(self, F: np.ndarray, F1: np.ndarray, F2: np.ndarray, *, allow_wait: bool,
                   delta_h1: np.ndarray, delta_h2: np.ndarray, mix: Callable) -> tuple:
        """The firings the GSPN rules allow in the padded markings ``F`` (hashes ``F1``, ``F2``):
        ``(kind per marking, rows, transitions, mult, flags, h1, h2, lookup key)``, sorted by
        row, flag, transition."""
        rows, ts, deg = self.enabled(F)
        n = len(F)
        imm = self.immediate[ts]
        vanishing = np.zeros(n, dtype=bool)
        vanishing[rows[imm]] = True
        if self.single_priority:
            v_row = vanishing[rows]
            fire = v_row == imm  # vanishing: its immediate pairs; otherwise its timed ones
        else:
            prio = np.where(imm, self.priority[ts], 0)
            top = np.zeros(n, dtype=np.int64)
            np.maximum.at(top, rows, prio)
            v_row = vanishing[rows]
            fire = np.where(v_row, imm & (prio == top[rows]), ~imm)
        has_timed = np.zeros(n, dtype=bool)
        has_timed[rows[~imm]] = True
        kind = np.where(vanishing, VANISHING, np.where(has_timed, TANGIBLE, DEAD)).astype(np.uint8)
        flags = None
        if allow_wait:
            has_act = np.zeros(n, dtype=bool)
            has_act[rows[fire & self.action[ts]]] = True
            wait = v_row & ~imm & has_act[rows] & has_timed[rows]
            if wait.any():
                sel = fire | wait
                flags = (wait & ~fire)[sel].astype(np.uint8)  # a timed pair is never in `fire` here
                r2, t2, d2 = rows[sel], ts[sel], deg[sel]
                order = np.lexsort((t2, flags, r2))
                rows, ts, deg, flags = r2[order], t2[order], d2[order], flags[order]
        if flags is None:
            rows, ts, deg = rows[fire], ts[fire], deg[fire]
            flags = np.zeros(len(rows), dtype=np.uint8)
        cap = np.minimum(self.cap, np.iinfo(deg.dtype).max).astype(deg.dtype)
        mult = np.minimum(deg, cap[ts])  # busy servers (timed); 1 (immediate)
        with np.errstate(over="ignore"):
            h1 = F1[rows] + delta_h1[ts]
            h2 = F2[rows] + delta_h2[ts]
        return kind, rows, ts, mult, flags, h1, h2, mix(h1)

    def fire(self, F: np.ndarray, rows: np.ndarray, ts: np.ndarray) -> np.ndarray:
        """Successor markings (padded like ``F``: the pads are unchanged). Only the places a
        transition changes are touched (its row of the incidence matrix)."""
        out = F[rows]
        W = out.shape[1]
        cnt = self.inc_count[ts]
        ends = np.cumsum(cnt)
        offs = np.repeat(self.inc_ptr[ts] - (ends - cnt), cnt) + np.arange(int(ends[-1]) if len(ends) else 0)
        flat = out.ravel()
        flat[np.repeat(np.arange(len(ts), dtype=np.intp) * W, cnt) + self.inc_place[offs]] += \
            self.inc_value[offs].astype(out.dtype)
        return out


_LOW32 = np.uint64(0xFFFFFFFF)
_CLAIM = 1 << 31  # values >= this mark a slot claimed by batch key (value - _CLAIM)


class _Table:
    """Open-addressing hash table (linear probing, load <= 1/4): 64-bit key -> state index.

    One 64-bit word per slot, so a probe is one memory access: the key's low 32 bits (its
    fingerprint, never 0) above a 32-bit value; the slot comes from the key's high bits. Two
    keys alike in both are taken for one marking, which the caller's second hash catches.
    ``resolve`` handles a whole batch of keys at once, duplicates included, in a few
    vectorized probing rounds: each round reads the probed slots, claims empty ones (when
    several keys race for one slot the lowest batch index wins, so every group of equal keys
    is represented by its first occurrence) and moves the losers to the next slot. A value is
    a state index, or ``_CLAIM + i`` while batch key ``i`` holds the slot.
    """

    def __init__(self, bits: int = 16) -> None:
        self._alloc(bits)
        self.n = 0
        self.all_keys = np.zeros(1024, dtype=np.uint64)

    def _alloc(self, bits: int) -> None:
        self.bits = bits
        self.words = np.zeros(1 << bits, dtype=np.uint64)

    def _home(self, keys: np.ndarray) -> np.ndarray:
        return (keys >> np.uint64(64 - self.bits)).astype(np.int64)

    @staticmethod
    def _tag(keys: np.ndarray) -> np.ndarray:
        fp = keys & _LOW32
        fp[fp == 0] = 1
        return fp << np.uint64(32)

    def _grow(self, need: int) -> None:
        if 4 * need <= len(self.words):
            return
        bits = self.bits
        while (1 << bits) < 4 * need:
            bits += 1
        self._alloc(bits)
        keys = self.all_keys[:self.n]
        slot, idx = self._home(keys), np.arange(self.n, dtype=np.uint64)
        word = self._tag(keys) | idx
        mask = (1 << bits) - 1
        while len(word):  # distinct keys: only empty slots matter
            free = self.words[slot] == 0
            self.words[slot[free]] = word[free]
            won = free & (self.words[slot] == word)
            word, slot = word[~won], (slot[~won] + 1) & mask

    def resolve(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each key: ``(state, rep)``; ``state >= 0`` for keys already in the table, else
        ``rep`` is the batch index of the key's first occurrence (``rep == i`` for new keys)."""
        n = len(keys)
        if self.n + n >= _CLAIM:
            raise GspnrError(f"more than {_CLAIM - 1:,} markings: beyond what exploration indexes")
        self._grow(self.n + n)
        mask = len(self.words) - 1
        raw = np.empty(n, dtype=np.int64)
        final = np.empty(n, dtype=np.int64)
        idx = np.arange(n)
        slot = self._home(keys)
        tag = self._tag(keys)
        while len(idx):
            w = self.words[slot]
            free = w == 0
            if free.any():  # claim: reversed scatter, so the lowest index writes last and wins
                fs = slot[free][::-1]
                self.words[fs] = (tag[free] | (idx[free].astype(np.uint64) + np.uint64(_CLAIM)))[::-1]
                w = self.words[slot]
            hit = (w & ~_LOW32) == tag
            if hit.all():
                raw[idx] = (w & _LOW32).astype(np.int64)
                final[idx] = slot
                break
            hi = idx[hit]
            raw[hi] = (w[hit] & _LOW32).astype(np.int64)
            final[hi] = slot[hit]
            miss = ~hit
            idx, slot, tag = idx[miss], (slot[miss] + 1) & mask, tag[miss]
        claimed = raw >= _CLAIM
        state = np.where(claimed, -1, raw)
        rep = np.where(claimed, raw - _CLAIM, -1)
        new = np.flatnonzero(rep == np.arange(n))
        ids = self.n + np.arange(len(new), dtype=np.uint64)
        self.words[final[new]] = self._tag(keys[new]) | ids
        if self.n + len(new) > len(self.all_keys):
            grown = np.zeros(max(2 * len(self.all_keys), self.n + len(new)), dtype=np.uint64)
            grown[:self.n] = self.all_keys[:self.n]
            self.all_keys = grown
        self.all_keys[self.n:self.n + len(new)] = keys[new]
        self.n += len(new)
        return state, rep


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
    work = np.int32 if token_bound < 2**31 - 2**20 else np.int64  # frontier arithmetic
    init = net.initial.astype(work)[None, :]
    if init.size and init.max() > token_bound:
        raise GspnrError(f"initial marking exceeds --token-bound {token_bound}")
    delta_h1, delta_h2 = hasher.linear_rows(arcs.incidence)
    table = _Table()
    f1, f2 = hasher.linear(init)
    table.resolve(hasher.mix(f1))
    seen_h2 = _Column(np.uint64)
    seen_h2.append(f2)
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
    frontier, first = arcs.pad(init), 0  # first: global index of frontier[0]
    chunk = max(1, 32_000_000 // max(1, P + 2 + T))  # rows per step: bounds the per-step arrays
    idx_dtype = np.int32 if max_states < 2**31 - 1 else np.int64
    blocks = [(frontier, f1, f2)]  # the frontier, as the blocks the previous level produced
    while blocks:
        levels += 1
        next_blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        level_start = n_states
        base = first
        for F, F1, F2 in _split(blocks, chunk):
            kind, rows, ts, mult, flags, h1, h2, key = arcs.successors(
                F, F1, F2, allow_wait=allow_wait, delta_h1=delta_h1, delta_h2=delta_h2, mix=hasher.mix)
            kinds.append(kind)
            if len(rows) == 0:
                base += len(F)
                continue
            state, rep = table.resolve(key)
            old = state >= 0
            if old.any() and not np.array_equal(seen_h2.take(state[old]), h2[old]):
                raise _HashCollision
            if not np.array_equal(h2[~old], h2[rep[~old]]):
                raise _HashCollision
            new = np.flatnonzero(rep == np.arange(len(rep)))  # first occurrences: BFS order
            cand = arcs.fire(F, rows[new], ts[new])  # one row per new successor
            top = int(cand[:, :P].max()) if cand.size else 0
            if top > token_bound:
                r, p = np.argwhere(cand[:, :P] > token_bound)[0]
                at = int(new[r])
                raise GspnrError(f"place '{net.places[p]}' exceeds --token-bound {token_bound} "
                                 f"(the net looks unbounded); reached after "
                                 f"{_path_text(net, e_src, e_trans, parent, base + int(rows[at]))} -> "
                                 f"{net.transitions[int(ts[at])]}")
            if n_states + len(new) > max_states:
                raise GspnrError(f"more than --max-states {max_states} reachable markings "
                                 f"(explored {n_states} so far, {levels} levels); raise --max-states "
                                 f"or simplify the model")
            id_of = np.empty(len(rep), dtype=np.int64)
            id_of[new] = np.arange(n_states, n_states + len(new))
            ids = np.where(old, state, id_of[np.maximum(rep, 0)])
            store.append(cand, top)
            seen_h2.append(h2[new])
            if len(new):
                next_blocks.append((cand, h1[new], h2[new]))
            parent.append(n_edges + new.astype(np.int64))
            n_states += len(new)
            e_src.append((base + rows).astype(idx_dtype))
            e_trans.append(ts.astype(np.int32))
            e_dst.append(ids.astype(idx_dtype))
            e_mult.append(mult.astype(work))
            e_flag.append(flags)
            n_edges += len(rows)
            base += len(F)
        if progress is not None:
            progress(n_states, levels)
        first = level_start
        blocks = next_blocks
    markings = store.finish()

    def cat(parts: list[np.ndarray], dtype) -> np.ndarray:
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype=dtype)

    mult_all = cat(e_mult, work)
    return StateSpace(
        net=net, markings=markings, kind=cat(kinds, np.uint8),
        src=cat(e_src, idx_dtype), trans=cat(e_trans, np.int32), dst=cat(e_dst, idx_dtype),
        mult=mult_all.astype(np.int32 if (mult_all.max(initial=0) < 2**31) else np.int64, copy=False),
        flag=cat(e_flag, np.uint8), parent=cat(parent, np.int64), allow_wait=allow_wait, levels=levels)


def _split(blocks: list, chunk: int):
    """The frontier blocks ``(markings, h1, h2)`` in order, cut to at most ``chunk`` rows."""
    for F, a, b in blocks:
        for c0 in range(0, len(F), chunk):
            yield F[c0:c0 + chunk], a[c0:c0 + chunk], b[c0:c0 + chunk]


class _Column:
    """A growable 1-D array (capacity doubling)."""

    def __init__(self, dtype) -> None:
        self.buf = np.zeros(1024, dtype=dtype)
        self.n = 0

    def append(self, x: np.ndarray) -> None:
        need = self.n + len(x)
        if need > len(self.buf):
            grown = np.zeros(max(need, 2 * len(self.buf)), dtype=self.buf.dtype)
            grown[:self.n] = self.buf[:self.n]
            self.buf = grown
        self.buf[self.n:need] = x
        self.n = need

    def take(self, idx: np.ndarray) -> np.ndarray:
        return self.buf[idx]


class _Store:
    """All explored markings, kept as the per-level blocks (each in the smallest unsigned
    dtype that fits it) and joined once at the end."""

    def __init__(self, dtype, n_places: int) -> None:
        self.dtype, self.P = dtype, n_places
        self.blocks: list[np.ndarray] = []
        self.top = 0

    def append(self, rows: np.ndarray, top: int | None = None) -> None:
        """Add markings (padded rows allowed); ``top``: their largest entry, when known."""
        m = rows[:, :self.P]
        top = int(m.max()) if top is None and m.size else (top or 0)
        self.top = max(self.top, top)
        self.blocks.append(m.astype(_smallest_uint(top, self.dtype)))

    def finish(self) -> np.ndarray:
        dt = _smallest_uint(self.top, self.dtype)
        if not self.blocks:
            return np.zeros((0, self.P), dtype=dt)
        return np.concatenate([b.astype(dt, copy=False) for b in self.blocks])


def _smallest_uint(top: int, fallback):
    for dt in (np.uint8, np.uint16, np.uint32):
        if top <= np.iinfo(dt).max:
            return dt
    return fallback  # pragma: no cover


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
            f"leave, e.g. [{net.marking_str(ss.markings[first_state])}], reached by "
            f"{ss.describe_path(first_state)}")
