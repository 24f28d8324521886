"""Monte Carlo simulation of a net under a controller (``gspnr simulate``): a compiled per-event loop.

Semantics (``docs/simulation.md``), on the states of the MDP the controller acts in:

- in a vanishing marking a choice is sampled by ``Controller.prob``: an action choice fires
  its transition, the random switch fires one enabled random transition drawn by weight, the
  wait action moves to the marking's wait copy; none of these take time;
- in a tangible marking or a wait copy the sojourn is Exp(exit rate) and the timed transition
  that fires is drawn in proportion to its effective rate (rate x busy servers);
- a dead marking stays until the horizon.

Rewards accrue as ``solve`` defines them: place rewards per unit of time spent in tangible
markings and wait copies (not in dead ones), transition rewards on each firing.

Speed: every outcome of every state (choice x transition) is one row of a flat table sorted
by state, with the key ``state + cumulative probability``, repacked (:func:`packed`) so that a
state with at most three outcomes (most of them) holds them in its own 64-byte record (an event
reads one line) and the others a guide table into the outcome records (a bucket lookup and
usually no step). The per-event loop :func:`_advance` is a :mod:`gspnr_cli.jit` kernel:
numba-compiled for large simulations, interpreted for small ones (same source, same bits),
picked from the events a short pilot predicts. Compiled, it advances the runs in groups of
:data:`GROUP`, finding the outcomes of all of a group's runs in tight loops before doing the
rest of their events, so the cache misses of different runs overlap.

Reproducibility: runs are cut into fixed batches of :data:`BATCH` runs; batch ``b`` draws its
random numbers from ``SeedSequence(seed, spawn_key=(b,))`` in blocks of :data:`BLOCK` events
(``BATCH x BLOCK`` uniforms, then as many standard exponentials), one block per round while
any of its runs is active; run ``i`` of the batch uses row ``i``, column ``e mod BLOCK`` at its
``e``-th event. So the numbers a run uses depend only on ``(seed, run)``, never on how runs
are grouped into processes or kernel calls: ``jobs=2`` gives the same bytes as ``jobs=1``.
"""

from __future__ import annotations

import math
import sys
import weakref
from typing import Any, Callable

import numpy as np

from gspnr_cli import jit
from gspnr_cli.simulation.tables import (BATCH, BLOCK, F_DEAD, F_HOPELESS, F_MISSING, F_TARGET, F_ZENO, GUIDE,
                                        RunData, SimConfig, Tables, _missing_error, _zeno_error)

__all__ = ["EVENT_UNITS", "F_GUIDE", "GROUP", "NUMBA_LOADED_FACTOR", "PILOT", "choose_kernel", "estimate_events",
           "packed", "run_batches"]
__all__ += ["_run_data", "_run_group"]  # shared with simulate and durations

_NO_ERROR = np.iinfo(np.int64).max
GROUP = 64  # runs the compiled kernel advances together through a block


def _aligned(shape: tuple[int, int], dtype) -> np.ndarray:
    """A zeroed C array whose rows start on 64-byte cache lines (rows of 64 bytes or a divisor)."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.zeros(nbytes + 64, np.uint8)
    off = (-raw.ctypes.data) % 64
    return raw[off:off + nbytes].view(dtype).reshape(shape)


_PACKED: "weakref.WeakKeyDictionary[Any, tuple]" = weakref.WeakKeyDictionary()
F_GUIDE = 256  # state-record bit (above the F_* flags): the state's outcomes are found by its guide


def packed(tab: Tables) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The tables as the kernel reads them, one 64-byte cache line per state: ``srec_f`` (S, 8)
    float64 / ``srec_i`` (S, 16) int32 views of the state records, ``orec_f`` (K, 2) / ``orec_i``
    (K, 4) views of the outcome records (four per line: ``f[0]`` key, ``i[2]`` dst, ``i[3]``
    transition, T for the move to a wait copy), ``treward`` (T + 1): the reward of an outcome
    by its transition (index T: the move to a wait copy) and ``guide`` (S, GUIDE) the guide
    table of every state (the interpreted kernel's); the same numbers as ``tab``.

    A state record holds ``f[0]`` mean sojourn, ``f[1]`` place reward rate, ``i[4]`` flags,
    ``i[5]`` marking, and either (1 to 3 outcomes, most states) the outcomes themselves:
    ``f[3]``, ``f[4]`` the keys of all but the last (``inf`` past them), ``i[10 + 2 j]``,
    ``i[11 + 2 j]`` dst and transition of outcome ``j``, so an event reads one line; or (the
    bit :data:`F_GUIDE` in ``i[4]``) the guide ``i[8:8 + GUIDE]`` into the outcome records."""
    try:
        return _PACKED[tab]
    except (KeyError, TypeError):
        pass
    S, K, T = len(tab.inv_rate), len(tab.key), tab.n_transitions
    assert GUIDE <= 8 and int(tab.marking.max(initial=0)) < 2 ** 31
    tidx = np.where(tab.trans >= 0, tab.trans, T).astype(np.int32)
    counts = np.bincount(tab.outcome_state, minlength=S)
    start = np.zeros(S, np.int64)
    np.cumsum(counts[:-1], out=start[1:])
    inline = (counts >= 1) & (counts <= 3)
    srec_i = _aligned((S, 16), np.int32)
    srec_f = srec_i.view(np.float64)
    srec_f[:, 0], srec_f[:, 1] = tab.inv_rate, tab.rho
    srec_i[:, 4] = tab.flags.astype(np.int32) | np.where(inline, 0, F_GUIDE)
    srec_i[:, 5] = tab.marking
    # i[6:16]: the outcomes (inline records) or the guide in i[8:16]; unused words 0
    own = np.zeros((S, 10), np.int32)
    own_f = own.view(np.float64)
    for j in range(3):
        k = np.minimum(start + j, max(K - 1, 0))
        has = j < counts
        if j < 2:
            own_f[:, j] = np.where(j < counts - 1, tab.key[k] if K else 0.0, np.inf)
        own[:, 4 + 2 * j] = np.where(has, tab.dst[k] if K else 0, 0)
        own[:, 5 + 2 * j] = np.where(has, tidx[k] if K else 0, 0)
    guide = np.zeros((S, 10), np.int32)
    guide[:, 2:2 + GUIDE] = tab.guide.reshape(S, GUIDE)
    srec_i[:, 6:16] = np.where(inline[:, None], own, guide)
    orec_i = _aligned((K, 4), np.int32)
    orec_f = orec_i.view(np.float64)
    orec_f[:, 0] = tab.key
    orec_i[:, 2], orec_i[:, 3] = tab.dst, tidx
    treward = np.zeros(T + 1)
    treward[tidx] = tab.reward
    if not np.array_equal(treward[tidx].view(np.int64), np.asarray(tab.reward, np.float64).view(np.int64)):  # pragma: no cover
        raise ValueError("outcome rewards that are not a function of the transition")
    out = (srec_f, srec_i, orec_f, orec_i, treward, np.ascontiguousarray(tab.guide.reshape(S, GUIDE)))
    try:
        _PACKED[tab] = out
    except TypeError:  # pragma: no cover - not weakly referenceable
        pass
    return out


@jit.kernel
def _advance(lo, hi, U, E, s, t, rew, ev, gi, it, active,
             srec_f, srec_i, orec_f, orec_i, treward, guide, grid, tmap,
             H, finite_h, max_events, miss_error, K, T, traces, ahead,
             o_time, o_reward, o_events, o_state, o_hit, o_missing, o_trunc,
             firings, ftime, g_state, g_reward, hist, tr_g, tr_k, tr_t, err, sink):
    """Advance the active runs ``lo <= r < hi`` by up to one block of events each (``U[r]``,
    ``E[r]``: the run's uniforms and exponentials; tables: :func:`packed`), in lockstep (event
    ``c`` of every run, then ``c + 1``). Stopped runs get their outputs and ``active[r] = 0``; a
    zeno state (or a missing one with ``miss_error``) stops the run and records ``(event, kind,
    run, state)`` in ``err`` if earlier than what it holds (the least in that order, whatever
    order the runs are processed in). Returns the number of trace entries written to
    ``tr_g/tr_k/tr_t`` (``traces`` only).

    The outcome of run ``r``'s event is the first one with key > ``s[r] + u``: in a record
    with its outcomes, the count of its keys <= ``s + u`` (all keys of earlier states are <= s,
    its last one is s + 1); with the guide, from the bucket's first candidate, one or two
    steps; when ``s + u`` rounds up to ``s + 1``, or with ``traces`` (which record the outcome
    index), a binary search over all keys; interpreted, the guide of every state (``guide``), the
    fewest Python steps. All give the same outcome.

    With ``ahead`` (compiled), runs go in groups of :data:`GROUP` through the block, and per
    event a first tight loop finds the outcome of every run of the group and touches its next
    state's record (a load whose only use is ``sink``): the cache misses of many runs are in
    flight at once, and the loop that does the rest finds its lines in cache. Runs do not
    interact, so the grouping changes no result."""
    G = len(grid)
    last = len(orec_f) - 1
    nb = U.shape[1]
    ntr = 0
    touch = 0
    step_r = GROUP if ahead else max(hi - lo, 1)
    nbuf = step_r if ahead else 0
    kb = np.zeros(nbuf, np.int64)  # per run of the group: outcome index (searched ones only),
    db = np.zeros(nbuf, np.int64)  # next state (always a valid state index: touched even when stale),
    tb = np.zeros(nbuf, np.int64)  # transition (T: the move to a wait copy)
    pb = np.zeros(nbuf, np.int64)  # the runs whose outcome is searched
    for g0 in range(lo, hi, step_r):
        g1 = min(g0 + step_r, hi)
        for c in range(nb):
            npend = 0
            # compiled (ahead): three tight loops find the outcomes of the group's runs first
            # (interpreted: empty ranges, the last loop finds them)
            for r in range(g0, g1 if ahead else g0):
                if active[r] == 0:
                    continue
                st = s[r]
                q = st + U[r, c]
                fl = srec_i[st, 4]
                if (fl & 256) == 0 and q < st + 1.0 and not traces:  # the outcomes in the record
                    j = int(srec_f[st, 3] <= q) + int(srec_f[st, 4] <= q)
                    tb[r - g0] = srec_i[st, 11 + 2 * j]
                    db[r - g0] = srec_i[st, 10 + 2 * j]
                else:  # searched in the next loop (F_GUIDE: from the guide's bucket; -1: binary search)
                    kb[r - g0] = srec_i[st, 8 + int(U[r, c] * GUIDE)] if fl & 256 else -1
                    pb[npend] = r
                    npend += 1
            for i in range(npend):  # one outcome record (or a binary search) each, overlapped
                r = pb[i]
                st = s[r]
                q = st + U[r, c]
                kk = kb[r - g0]
                if kk >= 0:
                    kk += (kk < last) & (orec_f[kk, 0] <= q)
                    kk += (kk < last) & (orec_f[kk, 0] <= q)
                    while kk < last and orec_f[kk, 0] <= q:
                        kk += 1
                else:
                    kk = 0
                    k1 = last
                    while kk < k1:
                        mid = (kk + k1) >> 1
                        if orec_f[mid, 0] <= q:
                            kk = mid + 1
                        else:
                            k1 = mid
                kb[r - g0] = kk
                db[r - g0] = orec_i[kk, 2]
                tb[r - g0] = orec_i[kk, 3]
            for r in range(g0, g1 if ahead else g0):  # the next states' records, overlapped
                touch ^= srec_i[db[r - g0], 4]
            for r in range(g0, g1):  # the events
                if active[r] == 0:
                    continue
                st = s[r]
                if ahead:
                    kk = kb[r - g0]
                    nx = db[r - g0]
                    tr = tb[r - g0]
                else:  # interpreted: from the guide's bucket (fewest Python steps)
                    u = U[r, c]
                    q = st + u
                    kk = guide[st, int(u * GUIDE)]
                    while kk < last and orec_f[kk, 0] <= q:
                        kk += 1
                    nx = orec_i[kk, 2]
                    tr = orec_i[kk, 3]
                t0 = t[r]
                tau = E[r, c] * srec_f[st, 0]
                t1 = t0 + tau
                rw = rew[r]
                g = gi[r]
                if g < G and grid[g] < t1:  # grid points crossed: the state and reward there
                    ra = srec_f[st, 1]
                    mk = srec_i[st, 5]
                    while g < G and grid[g] < t1:
                        g_state[r, g] = mk
                        g_reward[r, g] = rw + ra * (grid[g] - t0)
                        g += 1
                    gi[r] = g
                stop = False
                if t1 > H:  # the horizon comes first: accrue up to it, no event
                    rw += srec_f[st, 1] * (H - t0) + 0.0
                    tn = H
                    stop = True
                else:
                    # tr: T for the move to a wait copy (no transition fires)
                    rw += srec_f[st, 1] * tau + treward[tr]
                    st = nx
                    tn = t1
                    ev[r] += 1
                    firings[r, tr] += 1  # column T: no firing (dropped)
                    ftime[r, tr] += t1
                    if K > 0 and G > 0:
                        m = tmap[tr]
                        if m >= 0:
                            hist[r, m, g] += 1
                    if traces:
                        tr_g[ntr] = r
                        tr_k[ntr] = kk
                        tr_t[ntr] = t1
                        ntr += 1
                    f = srec_i[st, 4]
                    if f != 0:
                        step = it[r] + c
                        if f & 16:  # zeno
                            if step < err[0] or (step == err[0] and (err[1] > 0 or r < err[2])):
                                err[0] = step
                                err[1] = 0
                                err[2] = r
                                err[3] = st
                            active[r] = 0
                            continue
                        if f & 8:  # missing
                            if miss_error:
                                if step < err[0] or (step == err[0] and err[1] == 1 and r < err[2]):
                                    err[0] = step
                                    err[1] = 1
                                    err[2] = r
                                    err[3] = st
                                active[r] = 0
                                continue
                            o_missing[r] += 1
                        if f & 2:  # target
                            o_hit[r] = tn
                            stop = True
                        elif f & 1:  # dead: stays until the horizon (no reward)
                            if finite_h:
                                tn = H
                            stop = True
                        if f & 4:  # hopeless
                            stop = True
                    if not stop and ev[r] >= max_events:
                        o_trunc[r] = True
                        stop = True
                s[r] = st
                t[r] = tn
                rew[r] = rw
                if stop:
                    g = gi[r]
                    mk = srec_i[st, 5]
                    while g < G:
                        g_state[r, g] = mk
                        g_reward[r, g] = rw
                        g += 1
                    gi[r] = g
                    o_time[r] = tn
                    o_reward[r] = rw
                    o_events[r] = ev[r]
                    o_state[r] = st
                    active[r] = 0
    for r in range(lo, hi):
        it[r] += nb
    sink[0] = touch
    return ntr


def _kernel_args(tab: Tables, cfg: SimConfig, n: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The (per-run state, outputs) arrays of a group of ``n`` runs."""
    T, grid = tab.n_transitions, cfg.grid_times
    G, K = len(grid), len(cfg.track)
    st = {"s": np.zeros(n, np.int64), "t": np.zeros(n), "rew": np.zeros(n), "ev": np.zeros(n, np.int64),
          "gi": np.zeros(n, np.int64), "it": np.zeros(n, np.int64), "active": np.ones(n, np.uint8)}
    out = {"o_time": np.zeros(n), "o_reward": np.zeros(n), "o_events": np.zeros(n, np.int64),
           "o_state": np.zeros(n, np.int64), "o_hit": np.full(n, np.nan), "o_missing": np.zeros(n, np.int64),
           "o_trunc": np.zeros(n, bool), "firings": np.zeros((n, T + 1), np.int64), "ftime": np.zeros((n, T + 1)),
           "g_state": np.zeros((n, G), np.int32), "g_reward": np.zeros((n, G)),
           "hist": np.zeros((n, K if G else 0, G + 1), np.int32)}
    return st, out


class _Group:
    """One group of runs (the batches of one process) and the kernel calls that advance them."""

    def __init__(self, tab: Tables, cfg: SimConfig, batches: list[int], places: tuple[str, ...] | None = None):
        self.tab, self.cfg, self.batches, self.places = tab, cfg, batches, places
        R = cfg.runs
        self.sizes = [min(BATCH, R - b * BATCH) for b in batches]
        self.start = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)
        n = self.n = int(self.start[-1])
        self.rngs = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(cfg.seed, spawn_key=(b,))))
                     for b in batches]
        self.U, self.E = np.zeros((n, BLOCK)), np.zeros((n, BLOCK))
        self.st, self.out = _kernel_args(tab, cfg, n)
        T = tab.n_transitions
        tmap = np.full(T + 1, -1, dtype=np.int64)
        tmap[np.asarray(cfg.track, dtype=np.int64)] = np.arange(len(cfg.track))
        H = float(cfg.horizon)
        max_events = cfg.max_events if cfg.max_events is not None else np.iinfo(np.int64).max
        self.tables = (*packed(tab), cfg.grid_times, tmap, H, math.isfinite(H), np.int64(max_events),
                       cfg.on_missing == "error", len(cfg.track), T, bool(cfg.traces))
        cap = n * BLOCK if cfg.traces else 0
        self.tr = (np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap))
        self.err = np.array([_NO_ERROR, 0, 0, 0], dtype=np.int64)
        self.sink = np.zeros(1, np.int64)
        self.trace_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.events = 0

    def enter_initial(self) -> None:
        """The flags of the initial state (the same for every run)."""
        tab, cfg, st, out = self.tab, self.cfg, self.st, self.out
        f = int(tab.flags[0])
        if f & F_ZENO:
            raise _zeno_error(cfg, tab, 0, self.places)
        if f & F_MISSING:
            if cfg.on_missing == "error":
                raise _missing_error(cfg, tab, 0, self.places)
            out["o_missing"][:] += 1
        tgt, dead = bool(f & F_TARGET), bool(f & F_DEAD)
        if tgt:
            out["o_hit"][:] = 0.0
        if dead and not tgt and math.isfinite(cfg.horizon):
            st["t"][:] = float(cfg.horizon)
        if tgt or dead or f & F_HOPELESS:
            out["g_state"][:] = tab.marking[0]
            st["gi"][:] = out["g_state"].shape[1]
            out["o_time"][:] = st["t"]
            st["active"][:] = 0

    def round(self, kernel: Callable, batches: range, lo: int = 0, hi: int | None = None) -> None:
        """One block of events for the active runs of ``batches`` (positions in ``self.batches``),
        or only of the runs ``lo <= r < hi`` of them."""
        active = self.st["active"]
        hi = int(self.start[batches.stop]) if hi is None else hi
        for j in batches:
            a, b = int(self.start[j]), int(self.start[j + 1])
            if active[a:b].any():
                self.rngs[j].random(out=self.U[a:b])
                self.rngs[j].standard_exponential(out=self.E[a:b])
        self.step(kernel, lo, hi)

    def step(self, kernel: Callable, lo: int, hi: int, ahead: bool | None = None) -> None:
        """One call of ``kernel`` (:func:`_advance`) on the runs ``lo <= r < hi`` with the numbers in
        ``self.U``, ``self.E``; ``ahead`` (default: when compiled) its grouped mode."""
        st, out, active = self.st, self.out, self.st["active"]
        ahead = kernel is not _advance.py if ahead is None else ahead
        ev0 = int(st["ev"][lo:hi].sum())
        ntr = kernel(lo, hi, self.U, self.E, st["s"], st["t"], st["rew"], st["ev"], st["gi"], st["it"], active,
                     *self.tables, ahead, out["o_time"], out["o_reward"], out["o_events"], out["o_state"],
                     out["o_hit"], out["o_missing"], out["o_trunc"], out["firings"], out["ftime"], out["g_state"],
                     out["g_reward"], out["hist"], *self.tr, self.err, self.sink)
        self.events += int(st["ev"][lo:hi].sum()) - ev0
        if ntr:
            self.trace_parts.append(tuple(a[:ntr].copy() for a in self.tr))

    def check_error(self) -> None:
        if self.err[0] != _NO_ERROR:
            kind, state = int(self.err[1]), int(self.err[3])
            raise (_zeno_error if kind == 0 else _missing_error)(self.cfg, self.tab, state, self.places)

    def result(self) -> RunData:
        out = self.out
        return _run_data(self.tab, self.cfg, self.batches, out["o_time"], out["o_reward"], out["o_events"],
                         out["o_state"], out["o_hit"], out["o_missing"], out["o_trunc"],
                         out["firings"][:, :-1].copy(), out["ftime"][:, :-1].copy(), out["g_state"], out["g_reward"], out["hist"], self.trace_parts)


PILOT = 16  # runs of the pilot
EVENT_UNITS = 4  # jit work units per event: an interpreted event costs about 4 steps of the other kernels' loops
NUMBA_LOADED_FACTOR = 10  # ... and 10 times as many when numba is already imported (no import to pay)


def estimate_events(tab: Tables, cfg: SimConfig) -> float:
    """Events a simulation will take, extrapolated from one interpreted block of the first
    :data:`PILOT` runs (a pilot whose results are thrown away)."""
    g = _Group(tab, cfg, [0])
    m = min(PILOT, g.n)
    try:
        g.enter_initial()
        g.round(_advance.py, range(0, 1), 0, m)
    except Exception:  # errors are reported by the real run
        return 0.0
    if g.events == 0:
        return 0.0
    R, H = cfg.runs, float(cfg.horizon)
    done = g.st["active"][:m] == 0
    per_run = g.events / m
    if math.isfinite(H):
        frac = float(np.where(done, 1.0, np.minimum(g.st["t"][:m], H) / H).sum()) / m  # stopped: complete
        est = per_run / max(frac, 1e-12) * R
    elif done.all():
        est = per_run * R
    else:
        est = float("inf")
    if cfg.max_events is not None:
        est = min(est, float(cfg.max_events) * R)
    return est


def choose_kernel(tab: Tables, cfg: SimConfig) -> Callable:
    """The event loop for this simulation: compiled (loaded before any worker forks) when the
    pilot predicts enough events, interpreted otherwise."""
    import os

    mode = os.environ.get("GSPNR_JIT", "auto")
    events = 0.0 if mode != "auto" else estimate_events(tab, cfg)
    # the threshold weighs numba's import and cache load: once numba is imported (by another
    # kernel), loading this one costs far less, and compiling pays off sooner
    per_event = EVENT_UNITS * (NUMBA_LOADED_FACTOR if "numba" in sys.modules else 1)
    fn = _advance.for_work(per_event * events)
    if fn is not _advance.py:  # compile or load from numba's cache now, once, on an empty range
        g = _Group(tab, SimConfig(runs=1, horizon=cfg.horizon, grid=cfg.grid, track=cfg.track,
                                  traces=cfg.traces, max_events=cfg.max_events, on_missing=cfg.on_missing), [0])
        g.st["active"][:] = 0
        g.round(fn, range(0, 1))
    return fn


def _run_group(tab: Tables, cfg: SimConfig, batches: list[int], places: tuple[str, ...] | None = None,
               progress: Callable[[int], None] | None = None, kernel: Callable | None = None) -> RunData:
    """Simulate the runs of ``batches`` (``kernel``: the event loop, from :func:`choose_kernel`)."""
    if kernel is None:
        kernel = choose_kernel(tab, cfg)
    g = _Group(tab, cfg, batches, places)
    g.enter_initial()
    active = g.st["active"]
    left = int(active.sum())
    if progress is not None and left < g.n:
        progress(g.n - left)
    everything = range(0, len(batches))
    while left:
        g.round(kernel, everything)
        g.check_error()
        now = int(np.count_nonzero(active))
        if progress is not None and now < left:
            progress(left - now)
        left = now
    return g.result()


def _run_data(tab: Tables, cfg: SimConfig, batches: list[int], o_time, o_reward, o_events, o_state, o_hit,
              o_missing, o_trunc, firings, ftime, g_state, g_reward, hist, trace_parts) -> RunData:
    """The per-run outputs of one group as :class:`RunData` (``hist`` (runs, tracked or 0,
    grid + 1): firings of tracked transitions per grid interval, cumulated here; traces sorted
    by run)."""
    n, G, K = len(o_time), g_state.shape[1], len(cfg.track)
    otr = tab.trans
    tracked = np.zeros((n, K, G), np.int32)
    if hist.size:
        tracked = np.cumsum(hist[:, :, :G], axis=2, dtype=np.int32)  # mod 2 ** 32 either way
    traces = None
    if cfg.traces:
        if trace_parts:
            bg = np.concatenate([p[0] for p in trace_parts]); bk = np.concatenate([p[1] for p in trace_parts])
            bt = np.concatenate([p[2] for p in trace_parts])
            order = np.argsort(bg, kind="stable")
            bg, bk, bt = bg[order], bk[order], bt[order]
        else:
            bg = bk = np.zeros(0, np.int64); bt = np.zeros(0)
        run0 = batches[0] * BATCH if batches else 0
        traces = {"run": bg + run0, "time": bt, "trans": otr[bk].astype(np.int64),
                  "marking": tab.marking[tab.dst[bk]], "state": tab.dst[bk], "code": tab.code[bk].astype(np.int64)}
    final = tab.markings[tab.marking[o_state]].astype(np.int64)
    return RunData(end_time=o_time, reward=o_reward, events=o_events, firings=firings,
                   firing_time=ftime, final_marking=final, hit_time=o_hit,
                   missing_visits=o_missing, truncated=o_trunc, grid_state=g_state, grid_reward=g_reward,
                   grid_tracked=tracked, traces=traces)


# ------------------------------------------------------------------ parallel runs

def _run_chunk(engine: Callable, tables: Any, cfg: SimConfig, batches: list[int],
               places: tuple[str, ...] | None, progress: Callable[[int], None] | None) -> RunData:
    """The batches of one process, in groups of at most ``tables.max_group_runs`` runs (to bound
    memory; results do not depend on the grouping)."""
    limit = getattr(tables, "max_group_runs", None)
    per = len(batches) if not limit else max(1, limit // BATCH)
    if len(batches) <= per:
        return engine(tables, cfg, batches, places, progress)
    return RunData.concat([engine(tables, cfg, batches[i:i + per], places, progress)
                           for i in range(0, len(batches), per)])


def _chunks(n_batches: int, jobs: int) -> list[list[int]]:
    jobs = max(1, min(jobs, n_batches))
    bounds = np.linspace(0, n_batches, jobs + 1).round().astype(int)
    return [list(range(bounds[i], bounds[i + 1])) for i in range(jobs) if bounds[i + 1] > bounds[i]]


def _fork(job: Callable[[], Any]) -> tuple[int, int]:
    """Run ``job()`` in a forked child (which inherits everything: tables, compiled kernel) that
    writes its pickled result, or the exception it raised, to a pipe: (pid, read end)."""
    import os
    import pickle

    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (coverage does not follow it)
        code = 0
        try:
            os.close(rfd)
            try:
                msg = (True, job())
            except BaseException as e:  # noqa: BLE001 - handed to the parent
                msg = (False, e)
            try:
                data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
            except Exception as e:  # noqa: BLE001 - an exception that does not pickle
                data = pickle.dumps((False, RuntimeError(f"simulation worker: {msg[1]!r} ({e})")))
            with os.fdopen(wfd, "wb") as f:
                f.write(data)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(wfd)
    return pid, rfd


def _collect(pid: int, rfd: int) -> Any:
    """The result of a :func:`_fork` child (its exception raised here)."""
    import os
    import pickle

    import signal

    data = None
    try:
        with os.fdopen(rfd, "rb") as f:
            data = f.read()
    finally:
        if data is None:  # interrupted: stop the child
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    if not data:
        raise RuntimeError("a simulation worker process died")
    ok, value = pickle.loads(data)
    if not ok:
        raise value
    return value


def run_batches(engine: Callable, tables: Any, cfg: SimConfig, jobs: int = 1,
                places: tuple[str, ...] | None = None,
                progress: Callable[[int], None] | None = None) -> RunData:
    """Run all batches with ``engine(tables, cfg, batches, places, progress)`` on ``jobs`` processes.

    Each batch's random stream is fixed by ``(seed, batch)``, so the result does not depend
    on ``jobs``. The batches are cut into ``jobs`` contiguous chunks; this process runs the
    first while ``jobs - 1`` forked children (which inherit the tables and the compiled kernel,
    nothing is pickled but their results, sent back through a pipe) run the others.
    """
    import os
    import signal

    n_batches = -(-cfg.runs // BATCH)
    chunks = _chunks(n_batches, jobs)
    if len(chunks) <= 1:
        return _run_chunk(engine, tables, cfg, chunks[0] if chunks else [], places, progress)

    def runs_of(c: list[int]) -> int:
        return int(sum(min(BATCH, cfg.runs - b * BATCH) for b in c))

    children: list[tuple[int, int]] = []
    try:
        for c in chunks[1:]:
            children.append(_fork(lambda c=c: _run_chunk(engine, tables, cfg, c, places, None)))
        parts = [_run_chunk(engine, tables, cfg, chunks[0], places, None)]
        if progress is not None:
            progress(runs_of(chunks[0]))
        while children:
            parts.append(_collect(*children.pop(0)))
            if progress is not None:
                progress(runs_of(chunks[len(parts) - 1]))
    finally:
        for pid, rfd in children:  # after an error: stop the others
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                os.close(rfd)
            except OSError:  # pragma: no cover
                pass
    return RunData.concat(parts)
