"""Monte Carlo simulation of a net under a controller (``gspnr simulate``), vectorized over runs.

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
by state, with the key ``state + cumulative probability``, so one ``searchsorted`` samples
the next event of all active runs at once; one numpy step advances every active run by one
event. Reproducibility: runs are cut into fixed batches of :data:`BATCH` runs; batch ``b``
draws its random numbers from ``SeedSequence(seed, spawn_key=(b,))`` in blocks of
:data:`BLOCK` events, so the numbers a run uses depend only on ``(seed, run)``, never on how
runs are grouped into processes: ``jobs=2`` gives the same bytes as ``jobs=1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli.controllers import Controller
from gspnr_cli.errors import GspnrError
from gspnr_cli.mdp import MDP, RANDOM_SWITCH, WAIT, WAIT_COPY
from gspnr_cli.net import RANDOM, marking_text
from gspnr_cli.reachability import DEAD, TANGIBLE, WAIT_FIRE, StateSpace

__all__ = ["Tables", "build_tables", "SimConfig", "RunData", "simulate", "summarize", "timeseries",
           "confidence", "BATCH", "BLOCK", "CI_METHOD"]

BATCH = 64  # runs per random stream
BLOCK = 64  # events per block of random numbers (and per flush of the firing buffer)
GUIDE = 8  # guide-table buckets per state (a power of two: state + j/GUIDE is exact)
F_DEAD, F_TARGET, F_HOPELESS, F_MISSING, F_ZENO = 1, 2, 4, 8, 16
CI_METHOD = "Student t, 95%, across runs"


@dataclass(frozen=True, eq=False)
class Tables:
    """Per-state sampling tables of one controller on one MDP.

    Outcomes (rows sorted by state): ``key = state + cumulative probability`` (the last
    outcome of a state has key ``state + 1``), ``dst`` MDP state, ``trans`` the transition
    fired (-1 for the move to a wait copy), ``reward`` (transition reward), ``code`` the
    controller's choice (MDP code). Per state: ``inv_rate`` mean sojourn (0 vanishing,
    1/exit rate timed, inf dead), ``rho`` place reward rate (timed states only), ``flags``
    (dead, target, hopeless, missing bits), ``marking`` index of the state's marking.
    """

    key: np.ndarray
    dst: np.ndarray
    trans: np.ndarray
    reward: np.ndarray
    code: np.ndarray
    inv_rate: np.ndarray
    rho: np.ndarray
    flags: np.ndarray
    marking: np.ndarray
    markings: np.ndarray  # (markings, places) of the state space
    n_transitions: int
    outcome_state: np.ndarray
    guide: np.ndarray  # (S * GUIDE,) first outcome with key > state + j / GUIDE (Chen-Asau guide table)

    @property
    def n_states(self) -> int:
        return len(self.inv_rate)


def _outcomes(ss: StateSpace, mdp: MDP):
    """Every (state, choice code, within-choice probability, dst, transition) of the MDP."""
    net = ss.net
    N, S = ss.n_states, mdp.n_states
    src, trans = ss.src.astype(np.int64), ss.trans.astype(np.int64)
    dst, flag = ss.dst.astype(np.int64), ss.flag
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[mdp.marking[N:]] = np.arange(N, S)
    state = np.where(flag == WAIT_FIRE, copy_of[src], src)
    timed = (flag == WAIT_FIRE) | (ss.kind[src] == TANGIBLE)
    rnd = ~timed & (net.kind[trans] == RANDOM)
    code = np.where(timed, WAIT, np.where(rnd, RANDOM_SWITCH, trans))
    rate = np.where(timed, np.nan_to_num(net.rate[trans]) * ss.mult, 0.0)
    weight = np.where(rnd, np.nan_to_num(net.weight[trans]), 0.0)
    exit_rate = np.bincount(state[timed], weights=rate[timed], minlength=S)
    wsum = np.bincount(state[rnd], weights=weight[rnd], minlength=S)
    within = np.ones(len(src))
    within[timed] = rate[timed] / exit_rate[state[timed]]
    within[rnd] = weight[rnd] / wsum[state[rnd]]
    # the wait action of a vanishing marking: a move to its copy, no firing
    copies = np.arange(N, S)
    state = np.concatenate([state, mdp.marking[N:]])
    code = np.concatenate([code, np.full(len(copies), WAIT)])
    within = np.concatenate([within, np.ones(len(copies))])
    dst = np.concatenate([dst, copies])
    trans = np.concatenate([trans, np.full(len(copies), -1)])
    return state, code, within, dst, trans, exit_rate


def _choice_index(mdp: MDP, state: np.ndarray, code: np.ndarray, T: int) -> np.ndarray:
    cs = mdp.choice_state.astype(np.int64)
    ck = cs * (T + 3) + (mdp.code.astype(np.int64) + 3)
    sorter = np.argsort(ck, kind="stable")
    ok = state * (T + 3) + (code + 3)
    pos = np.searchsorted(ck[sorter], ok)
    pos = np.minimum(pos, len(ck) - 1)
    c = sorter[pos]
    if not np.array_equal(ck[c], ok):  # pragma: no cover - a state space / MDP mismatch
        raise ValueError("an outcome without its MDP choice")
    return c


def sampling_keys(state: np.ndarray, prob: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """Keys ``state + cumulative probability`` (normalized per state, the last exactly
    ``state + 1``) of outcomes sorted by state, and the guide table (``S * GUIDE`` int32)."""
    if len(state) == 0:
        return np.zeros(0), np.zeros(S * GUIDE, dtype=np.int32)
    counts = np.bincount(state, minlength=S)
    start = np.concatenate([[0], np.cumsum(counts)])
    csum = np.cumsum(prob)
    before = np.where(start[:-1] > 0, csum[np.maximum(start[:-1] - 1, 0)], 0.0)
    within_cum = csum - before[state]
    total = np.zeros(S)
    has = counts > 0
    total[has] = within_cum[start[1:][has] - 1]
    within_cum = np.minimum(within_cum / total[state], 1.0)
    within_cum[start[1:][has] - 1] = 1.0
    key = state + within_cum
    marks = (np.arange(S, dtype=np.float64)[:, None] + np.arange(GUIDE) / GUIDE).ravel()
    guide = np.minimum(np.searchsorted(key, marks, side="right"), max(len(key) - 1, 0))
    return key, guide.astype(np.int32)


def sample_outcomes(key: np.ndarray, guide: np.ndarray, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The outcome index of state ``s[i]`` for uniform ``u[i]``: the first key > s + u."""
    last = len(key) - 1
    q = s + u
    kk = guide[s * GUIDE + (u * GUIDE).astype(np.int64)].astype(np.int64)
    adv = key[kk] <= q
    while np.count_nonzero(adv):
        kk += adv
        np.minimum(kk, last, out=kk)
        adv = (key[kk] <= q) & (kk < last)
    return kk


def build_tables(ss: StateSpace, mdp: MDP, controller: Controller, target: np.ndarray | None = None,
                 stop_hopeless: bool = False) -> Tables:
    """The sampling tables of ``controller`` (see :class:`Tables`).

    ``target[m]`` (per marking): the ``--until`` predicate; with ``stop_hopeless``, states
    from which the controller can never reach a target are flagged so runs stop there.
    """
    net = ss.net
    T, S = net.n_transitions, mdp.n_states
    state, code, within, dst, trans, exit_rate = _outcomes(ss, mdp)
    c = _choice_index(mdp, state, code, T)
    prob = controller.prob[c] * within
    keep = prob > 0
    state, code, prob, dst, trans = state[keep], code[keep], prob[keep], dst[keep], trans[keep]
    order = np.argsort(state, kind="stable")
    state, code, prob, dst, trans = state[order], code[order], prob[order], dst[order], trans[order]
    key, guide = sampling_keys(state, prob, S)

    kind = mdp.state_kind
    timed = (kind == TANGIBLE) | (kind == WAIT_COPY)
    inv_rate = np.zeros(S)
    inv_rate[timed] = 1.0 / exit_rate[timed]
    inv_rate[kind == DEAD] = np.inf
    m = ss.markings.astype(np.float64)
    place_rate = (m > 0) @ net.place_reward + m @ net.place_reward_per_token
    rho = np.where(timed, place_rate[mdp.marking], 0.0)
    flags = np.zeros(S, dtype=np.uint8)
    flags[kind == DEAD] |= F_DEAD
    flags[np.asarray(controller.missing, dtype=bool)] |= F_MISSING
    if target is not None:
        tgt = np.asarray(target, dtype=bool)[mdp.marking]
        flags[tgt] |= F_TARGET
        if stop_hopeless:
            flags[~_can_reach(state, dst, tgt, S)] |= F_HOPELESS
    flags[_zeno(state, dst, inv_rate == 0, S)] |= F_ZENO
    rew = net.transition_reward[np.maximum(trans, 0)] * (trans >= 0)
    return Tables(guide=guide, key=key, dst=dst.astype(np.int32), trans=trans.astype(np.int32), reward=rew,
                  code=code.astype(np.int32),
                  inv_rate=inv_rate, rho=rho, flags=flags, marking=mdp.marking.astype(np.int64),
                  markings=ss.markings, n_transitions=T, outcome_state=state)


def _zeno(src: np.ndarray, dst: np.ndarray, vanishing: np.ndarray, S: int) -> np.ndarray:
    """Vanishing states the controller can never leave for a timed one: closed classes of
    immediate choices, where time would stop."""
    from scipy.sparse.csgraph import connected_components

    inner = vanishing[src] & vanishing[dst]
    g = sp.csr_matrix((np.ones(int(inner.sum()), dtype=np.int8), (src[inner], dst[inner])), shape=(S, S))
    _, label = connected_components(g, directed=True, connection="strong")
    from_v = vanishing[src]
    leaves = from_v & (~vanishing[dst] | (label[dst] != label[src]))
    exits = np.zeros(int(label.max()) + 1 if S else 0, dtype=bool)
    exits[label[src[leaves]]] = True
    return vanishing & ~exits[label]


def _can_reach(src: np.ndarray, dst: np.ndarray, target: np.ndarray, S: int) -> np.ndarray:
    """States with a positive-probability path to a target state."""
    from scipy.sparse.csgraph import breadth_first_order

    hub = S
    rows = np.concatenate([dst, np.full(int(target.sum()), hub)])
    cols = np.concatenate([src, np.flatnonzero(target)])
    g = sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(S + 1, S + 1))
    seen = breadth_first_order(g, hub, directed=True, return_predecessors=False)
    out = np.zeros(S + 1, dtype=bool)
    out[seen] = True
    return out[:S]


@dataclass(frozen=True)
class SimConfig:
    runs: int
    horizon: float  # model time; inf with --until only
    seed: int = 0
    grid: int = 100  # time-grid points (0: none)
    track: tuple[int, ...] = ()  # transitions counted on the grid
    on_missing: str = "random"  # or 'error'
    traces: bool = False
    max_events: int | None = None  # per run (default: unbounded with a finite horizon)
    label: str = "policy"

    @property
    def grid_times(self) -> np.ndarray:
        if self.grid <= 0 or not math.isfinite(self.horizon):
            return np.zeros(0)
        return np.linspace(0.0, self.horizon, self.grid)


@dataclass
class RunData:
    """Per-run results, in run order (what both simulators produce)."""

    end_time: np.ndarray  # (R,) model time the run covered
    reward: np.ndarray  # (R,)
    events: np.ndarray  # (R,) firings and moves to wait copies
    firings: np.ndarray  # (R, T) int64
    firing_time: np.ndarray  # (R, T) sum of firing times (for time-averaged tokens)
    final_marking: np.ndarray  # (R, P) int64
    hit_time: np.ndarray  # (R,) nan when the --until predicate was not reached
    missing_visits: np.ndarray  # (R,)
    truncated: np.ndarray  # (R,) bool: stopped by max_events
    grid_state: np.ndarray  # (R, G) marking index at each grid time
    grid_reward: np.ndarray  # (R, G) cumulative reward
    grid_tracked: np.ndarray  # (R, K, G) cumulative firings of tracked transitions
    traces: dict[str, np.ndarray] | None = None  # run, time, trans, marking, code (firings in order)

    @staticmethod
    def concat(parts: list["RunData"]) -> "RunData":
        out = {}
        for name in ("end_time", "reward", "events", "firings", "firing_time", "final_marking", "hit_time",
                     "missing_visits", "truncated", "grid_state", "grid_reward", "grid_tracked"):
            out[name] = np.concatenate([getattr(p, name) for p in parts])
        tr = None
        if parts and parts[0].traces is not None:
            tr = {k: np.concatenate([p.traces[k] for p in parts]) for k in parts[0].traces}
        return RunData(**out, traces=tr)


class MissingStateError(GspnrError):
    """A run reached a state its controller has no decision for (``on_missing='error'``)."""


def _marking_text(tab: Tables, state: int, places: tuple[str, ...] | None) -> str:
    m = tab.markings[tab.marking[state]]
    text = marking_text(places, m) if places else f"state {state}"
    return text or "empty"


def _zeno_error(cfg: SimConfig, tab: Tables, state: int, places: tuple[str, ...] | None) -> GspnrError:
    return GspnrError(f"policy '{cfg.label}' loops through immediate choices forever (time stops) from the "
                      f"marking [{_marking_text(tab, state, places)}] reached in a run")


def _missing_error(cfg: SimConfig, tab: Tables, state: int, net_places: tuple[str, ...] | None) -> GspnrError:
    text = _marking_text(tab, state, net_places)
    return MissingStateError(f"policy '{cfg.label}' has no decision for the marking [{text}] "
                             f"reached in a run (use --on-missing random to fall back to a uniform choice)")


def _run_group(tab: Tables, cfg: SimConfig, batches: list[int], places: tuple[str, ...] | None = None,
               progress: Callable[[int], None] | None = None, clock: Any = None) -> RunData:
    """Simulate the runs of ``batches`` together (one numpy step per event of all active runs).

    ``clock``: the per-server clocks of non-exponential delays
    (:class:`gspnr_cli.durations.Clocks`), which then decide the timed events.
    """
    R, H = cfg.runs, float(cfg.horizon)
    sizes = [min(BATCH, R - b * BATCH) for b in batches]
    n = int(sum(sizes))
    T = tab.n_transitions
    grid = cfg.grid_times
    G = len(grid)
    track = np.asarray(cfg.track, dtype=np.int64)
    K = len(track)
    tmap = np.full(T + 1, -1, dtype=np.int64)  # index T: 'no transition' (-1 wraps to the last)
    tmap[track] = np.arange(K)
    rngs = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(cfg.seed, spawn_key=(b,))))
            for b in batches]
    batch_of = np.repeat(np.arange(len(batches)), sizes)
    row_in_batch = np.concatenate([np.arange(k) for k in sizes]) if n else np.zeros(0, np.int64)
    max_events = cfg.max_events if cfg.max_events is not None else np.iinfo(np.int64).max

    o_time = np.zeros(n); o_reward = np.zeros(n); o_events = np.zeros(n, np.int64)
    o_state = np.zeros(n, np.int64); o_hit = np.full(n, np.nan); o_missing = np.zeros(n, np.int64)
    o_trunc = np.zeros(n, bool)
    firings = np.zeros(n * T, np.int64); ftime = np.zeros(n * T)
    g_state = np.zeros((n, G), np.int32); g_reward = np.zeros((n, G))
    hist = np.zeros(n * K * (G + 1), np.int64) if K and G else np.zeros(0, np.int64)

    # active runs (compacted arrays)
    gid = np.arange(n)
    s = np.zeros(n, np.int64); t = np.zeros(n); rew = np.zeros(n); ev = np.zeros(n, np.int64)
    gi = np.zeros(n, np.int64)
    gnext = np.full(n, grid[0] if G else np.inf)
    U = np.zeros((BLOCK, n)); E = np.zeros((BLOCK, n))
    buf_g: list[np.ndarray] = []; buf_k: list[np.ndarray] = []; buf_t: list[np.ndarray] = []
    trace_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    key, odst, otr, orew, guide = tab.key, tab.dst, tab.trans, tab.reward, tab.guide
    inv_rate, rho, flags = tab.inv_rate, tab.rho, tab.flags
    last_k = len(key) - 1

    def flush() -> None:
        if not buf_g:
            return
        bg = np.concatenate(buf_g); bk = np.concatenate(buf_k); bt = np.concatenate(buf_t)
        buf_g.clear(); buf_k.clear(); buf_t.clear()
        fired = bk >= 0
        bg, bk, bt = bg[fired], bk[fired], bt[fired]
        tr = otr[bk].astype(np.int64)
        is_t = tr >= 0
        if cfg.traces:
            trace_parts.append((bg, bk, bt))
        fg, ft, fti = bg[is_t], tr[is_t], bt[is_t]
        flat = fg * T + ft
        np.add.at(firings, flat, 1)
        np.add.at(ftime, flat, fti)
        if len(hist):
            m = tmap[ft]
            sel = m >= 0
            if sel.any():
                b = np.searchsorted(grid, fti[sel], side="left")
                np.add.at(hist, (fg[sel] * K + m[sel]) * (G + 1) + b, 1)

    grid_ext = np.concatenate([grid, [np.inf]])
    g_state_f, g_reward_f = g_state.reshape(-1), g_reward.reshape(-1)  # flat views: 1-d scatters

    def fill_grid(rows: np.ndarray, upto: np.ndarray, st: np.ndarray, r0: np.ndarray, t0: np.ndarray,
                  accrue: bool) -> None:
        """Grid points j >= gi[rows] with grid[j] < upto: state st, reward r0 (+ rho since t0)."""
        hi = np.searchsorted(grid, upto, side="left")
        lo = gi[rows]
        cnt = hi - lo
        if cnt.min(initial=2) == 1 and cnt.max(initial=0) == 1:  # the usual case: one point each
            flat = gid[rows] * G + lo
            g_state_f[flat] = tab.marking[st]
            g_reward_f[flat] = r0 + rho[st] * (grid[lo] - t0) if accrue else r0
            gi[rows] = hi
            gnext[rows] = grid_ext[hi]
            return
        pos = cnt > 0
        if not np.count_nonzero(pos):
            return
        rows, lo, cnt, st, r0, t0 = rows[pos], lo[pos], cnt[pos], st[pos], r0[pos], t0[pos]
        rr = np.repeat(rows, cnt)
        j = np.repeat(lo - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))
        flat = gid[rr] * G + j
        g_state_f[flat] = tab.marking[np.repeat(st, cnt)]
        val = np.repeat(r0, cnt)
        if accrue:
            val = val + rho[np.repeat(st, cnt)] * (grid[j] - np.repeat(t0, cnt))
        g_reward_f[flat] = val
        gi[rows] = lo + cnt
        gnext[rows] = grid_ext[lo + cnt]

    def finish(mask: np.ndarray) -> None:
        nonlocal gid, s, t, rew, ev, gi, gnext, U, E, batch_of, row_in_batch
        rows = np.flatnonzero(mask)
        if G:
            fill_grid(rows, np.full(len(rows), np.inf), s[rows], rew[rows], t[rows], accrue=False)
        g = gid[rows]
        o_time[g] = t[rows]; o_reward[g] = rew[rows]; o_events[g] = ev[rows]; o_state[g] = s[rows]
        keep = ~mask
        gid, s, t, rew, ev, gi, gnext = gid[keep], s[keep], t[keep], rew[keep], ev[keep], gi[keep], gnext[keep]
        U, E = U[:, keep], E[:, keep]
        if clock is not None:
            clock.compact(keep)
        batch_of, row_in_batch = batch_of[keep], row_in_batch[keep]
        if progress is not None:
            progress(len(rows))

    def check_entered(st: np.ndarray, entered: np.ndarray) -> np.ndarray | None:
        """Handle flags of the states runs just entered; the mask of runs that stop (None: none)."""
        nonlocal t
        f = flags[st]
        if not np.count_nonzero(f):
            return None
        f = np.where(entered, f, 0)
        zeno = (f & F_ZENO) > 0
        if zeno.any():
            raise _zeno_error(cfg, tab, int(st[np.flatnonzero(zeno)[0]]), places)
        miss = (f & F_MISSING) > 0
        if miss.any():
            if cfg.on_missing == "error":
                raise _missing_error(cfg, tab, int(st[np.flatnonzero(miss)[0]]), places)
            o_missing[gid[miss]] += 1
        tgt = (f & F_TARGET) > 0
        if tgt.any():
            o_hit[gid[tgt]] = t[tgt]
        dead = (f & F_DEAD) > 0
        if dead.any() and math.isfinite(H):  # a dead marking stays until the horizon (no reward)
            if G:
                rows = np.flatnonzero(dead & ~tgt)
                fill_grid(rows, np.full(len(rows), np.inf), st[rows], rew[rows], t[rows], accrue=False)
            t = np.where(dead & ~tgt, H, t)  # a new array: the buffered firing times stay
        stop = tgt | dead | ((f & F_HOPELESS) > 0)
        return stop

    if clock is not None:
        clock.start(n, [(rngs[j], sizes[j], np.flatnonzero(batch_of == j)) for j in range(len(batches))], s)
    stop0 = check_entered(s, np.ones(n, bool))
    if stop0 is not None and stop0.any():
        finish(stop0)
    step = 0
    while len(gid):
        k = step % BLOCK
        if k == 0:
            flush()
            for j in np.unique(batch_of):
                draw_u = rngs[j].random((sizes[j], BLOCK))
                draw_e = rngs[j].standard_exponential((sizes[j], BLOCK))
                cols = np.flatnonzero(batch_of == j)
                U[:, cols] = draw_u[row_in_batch[cols]].T
                E[:, cols] = draw_e[row_in_batch[cols]].T
                if clock is not None:
                    clock.refill(rngs[j], sizes[j], cols, row_in_batch[cols])
        # guide table: the bucket of u gives the first candidate; step forward past keys <= s + u
        # (usually zero or one step: a bucket rarely holds more than one outcome boundary)
        q = s + U[k]
        kk = guide[s * GUIDE + (U[k] * GUIDE).astype(np.int64)]
        adv = key[kk] <= q
        while np.count_nonzero(adv):
            kk += adv
            np.minimum(kk, last_k, out=kk)
            adv = (key[kk] <= q) & (kk < last_k)
        if clock is None:
            tau = E[k] * inv_rate[s]
        else:
            kk, tau = clock.choose(s, t, U[k], E[k], kk)
        t1 = t + tau
        over = t1 > H
        if G:
            cross = gnext < t1
            if np.count_nonzero(cross):
                rows = np.flatnonzero(cross)
                fill_grid(rows, t1[rows], s[rows], rew[rows], t[rows], accrue=True)
        r = rho[s]
        if np.count_nonzero(over):
            dt = np.where(over, H - t, tau)
            rew += r * dt + np.where(over, 0.0, orew[kk])
            kk = np.where(over, -1, kk)
            s = np.where(over, s, odst[kk])
            t = np.minimum(t1, H)
            ev += ~over
        else:
            rew += r * tau + orew[kk]
            s = odst[kk]
            t = t1
            ev += 1
        buf_g.append(gid); buf_k.append(kk); buf_t.append(t1)
        step += 1
        if clock is not None:
            clock.after(s, over, t, k, ev)
        stop = check_entered(s, ~over)
        stop = over if stop is None else stop | over
        if cfg.max_events is not None and ev.max() >= max_events:
            cap = ev >= max_events
            o_trunc[gid[cap & ~stop]] = True
            stop = stop | cap
        if np.count_nonzero(stop):
            finish(stop)
    flush()

    firings = firings.reshape(n, T)
    tracked = np.zeros((n, K, G), np.int32)
    if len(hist):
        tracked = np.cumsum(hist.reshape(n, K, G + 1)[:, :, :G], axis=2).astype(np.int32)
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
                  "marking": tab.marking[odst[bk]], "state": odst[bk], "code": tab.code[bk].astype(np.int64)}
    final = tab.markings[tab.marking[o_state]].astype(np.int64)
    return RunData(end_time=o_time, reward=o_reward, events=o_events, firings=firings,
                   firing_time=ftime.reshape(n, T), final_marking=final, hit_time=o_hit,
                   missing_visits=o_missing, truncated=o_trunc, grid_state=g_state, grid_reward=g_reward,
                   grid_tracked=tracked, traces=traces)


# ------------------------------------------------------------------ parallel runs

_WORK: dict[str, Any] = {}


def _worker(batches: list[int]) -> RunData:
    w = _WORK
    return _run_chunk(w["engine"], w["tables"], w["cfg"], batches, w["places"], None)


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


def run_batches(engine: Callable, tables: Any, cfg: SimConfig, jobs: int = 1,
                places: tuple[str, ...] | None = None,
                progress: Callable[[int], None] | None = None) -> RunData:
    """Run all batches with ``engine(tables, cfg, batches, places, progress)`` on ``jobs`` processes.

    Each batch's random stream is fixed by ``(seed, batch)``, so the result does not depend
    on ``jobs``.
    """
    n_batches = -(-cfg.runs // BATCH)
    chunks = _chunks(n_batches, jobs)
    if len(chunks) <= 1:
        return _run_chunk(engine, tables, cfg, chunks[0] if chunks else [], places, progress)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    _WORK.update(engine=engine, tables=tables, cfg=cfg, places=places)
    try:
        ctx = mp.get_context("fork")
        with ProcessPoolExecutor(max_workers=len(chunks), mp_context=ctx) as pool:
            futures = [pool.submit(_worker, c) for c in chunks]
            parts = []
            for c, f in zip(chunks, futures):
                parts.append(f.result())
                if progress is not None:
                    progress(int(sum(min(BATCH, cfg.runs - b * BATCH) for b in c)))
    finally:
        _WORK.clear()
    return RunData.concat(parts)


def simulate(ss: StateSpace, mdp: MDP, controller: Controller, cfg: SimConfig, *,
             target: np.ndarray | None = None, jobs: int = 1, durations: Any = None,
             progress: Callable[[int], None] | None = None, tables: Tables | None = None,
             durations_engine: str = "vector") -> RunData:
    """Simulate ``cfg.runs`` runs of the net of ``ss`` under ``controller``.

    ``target[m]`` per marking: the ``--until`` predicate (runs stop when it holds).
    ``durations``: a :class:`gspnr_cli.durations.Durations` for non-exponential delays
    (the marking-level simulator of :mod:`gspnr_cli.durations`). ``tables``: prebuilt by
    :func:`build_tables` with the same controller and target (to simulate again without
    rebuilding them).
    """
    if cfg.runs < 1:
        raise GspnrError(f"--runs must be >= 1, got {cfg.runs}")
    if not cfg.horizon > 0:
        raise GspnrError(f"--horizon must be > 0, got {cfg.horizon:g}")
    if math.isinf(cfg.horizon) and target is None:
        raise GspnrError("give --horizon (or --until to stop each run when a condition holds)")
    stop_hopeless = math.isinf(cfg.horizon)
    tab = tables if tables is not None else build_tables(ss, mdp, controller, target,
                                                         stop_hopeless=stop_hopeless)
    places = ss.net.places
    if durations is not None and durations.active:
        from gspnr_cli import durations as dmod

        if durations_engine == "loop":  # the marking-level reference loop (tests)
            dt = dmod.build_duration_tables(tab, ss, mdp, durations)
            return run_batches(dmod.run_group_durations, dt, cfg, jobs, places, progress)
        ct = dmod.build_clock_tables(tab, ss, mdp, durations)
        return run_batches(dmod.run_group_clocks, ct, cfg, jobs, places, progress)
    return run_batches(_run_group, tab, cfg, jobs, places, progress)


# ------------------------------------------------------------------ statistics

def confidence(x: np.ndarray) -> dict[str, Any]:
    """Mean, sample std and a 95% Student-t confidence interval of the mean."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return {"mean": None, "std": None, "ci95": [None, None], "n": 0}
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "std": 0.0, "ci95": [mean, mean], "n": 1}
    from scipy.stats import t as student

    std = float(x.std(ddof=1))
    half = float(student.ppf(0.975, n - 1)) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": n}


def time_averaged_tokens(data: RunData, net_incidence: np.ndarray, m0: np.ndarray) -> np.ndarray:
    """(R, P) time-averaged tokens per run: (m_final T - sum_k t_k Delta_k) / T (m0 for T = 0)."""
    T = data.end_time[:, None]
    integral = data.final_marking * T - data.firing_time @ net_incidence
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(T > 0, integral / np.where(T > 0, T, 1.0), m0[None, :].astype(np.float64))


def summarize(data: RunData, net, cfg: SimConfig, *, until: str | None = None, missing_states: int = 0,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The per-policy section of summary.json."""
    T = data.end_time
    inc = np.asarray(net.incidence.toarray(), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_time = np.where(T > 0, data.reward / np.where(T > 0, T, 1.0), np.nan)
        thr = np.where(T[:, None] > 0, data.firings / np.where(T > 0, T, 1.0)[:, None], np.nan)
    tokens = time_averaged_tokens(data, inc, net.initial)
    out: dict[str, Any] = {
        "runs": int(cfg.runs),
        "horizon": cfg.horizon if math.isfinite(cfg.horizon) else None,
        "seed": int(cfg.seed),
        "events": int(data.events.sum()),
        "time": confidence(T),
        "reward": {"total": confidence(data.reward), "per_time": confidence(per_time)},
        "ci": CI_METHOD,
        "transitions": {name: {"firings": float(data.firings[:, i].mean()),
                               "throughput": float(np.nanmean(thr[:, i])) if np.isfinite(thr[:, i]).any() else None}
                        for i, name in enumerate(net.transitions)},
        "tokens": {name: float(tokens[:, i].mean()) for i, name in enumerate(net.places)},
        "missing": {"states": int(missing_states), "visits": int(data.missing_visits.sum()),
                    "runs_with_visits": int((data.missing_visits > 0).sum())},
    }
    if len(cfg.track):
        # all tracked transitions together, per run (e.g. every FinishedInspect_*: inspections)
        k = data.firings[:, list(cfg.track)].sum(axis=1).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            k_rate = np.where(T > 0, k / np.where(T > 0, T, 1.0), np.nan)
        out["tracked"] = {"transitions": [net.transitions[i] for i in cfg.track],
                          "firings": confidence(k), "per_time": confidence(k_rate)}
    if data.truncated.any():
        out["truncated_runs"] = int(data.truncated.sum())
    if until is not None:
        hit = np.isfinite(data.hit_time)
        out["until"] = {"predicate": until, "reached": int(hit.sum()),
                        "probability": confidence(hit.astype(np.float64)),
                        "time_to_reach": confidence(data.hit_time[hit])}
    if extra:
        out.update(extra)
    return out


QUANTILES = (0.05, 0.5, 0.95)
ALL_TRACKED = "all tracked"  # the quantity 'firings:all tracked' of timeseries.csv


def timeseries(data: RunData, net, cfg: SimConfig, places: tuple[int, ...],
               markings: np.ndarray) -> list[dict[str, Any]]:
    """Rows (time, quantity, mean, std, q05, q50, q95) on the grid, across runs.

    Quantities: ``reward`` (cumulative), ``firings:all tracked`` (their sum, with two or more
    tracked transitions), ``firings:T`` (cumulative firings of each tracked transition), ``tokens:P`` (tokens in each chosen place); ``markings`` are the state
    space's markings (``grid_state`` indexes them).
    """
    grid = cfg.grid_times
    if not len(grid):
        return []
    series: list[tuple[str, np.ndarray]] = [("reward", data.grid_reward)]
    if len(cfg.track) > 1:  # all tracked transitions together, per run (e.g. inspections)
        series.append((f"firings:{ALL_TRACKED}", data.grid_tracked.sum(axis=1).astype(np.float64)))
    for k, t in enumerate(cfg.track):
        series.append((f"firings:{net.transitions[t]}", data.grid_tracked[:, k, :].astype(np.float64)))
    for p in places:
        series.append((f"tokens:{net.places[p]}", markings[data.grid_state, p].astype(np.float64)))
    rows = []
    for name, values in series:
        mean = values.mean(axis=0)
        std = values.std(axis=0, ddof=1) if values.shape[0] > 1 else np.zeros(len(grid))
        q = np.quantile(values, QUANTILES, axis=0)
        for j, g in enumerate(grid):
            rows.append({"time": float(g), "quantity": name, "mean": float(mean[j]), "std": float(std[j]),
                         "q05": float(q[0, j]), "q50": float(q[1, j]), "q95": float(q[2, j])})
    return rows
