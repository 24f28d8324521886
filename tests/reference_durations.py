"""A marking-level reference loop for non-exponential delays (docs/simulation.md), one Python
step per event, for the tests to check the vectorized clock simulator of
:mod:`gspnr_cli.simulation.durations` against. Not on any user's path.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gspnr_cli.model.net import TIMED
from gspnr_cli.planning.mdp import MDP, WAIT_COPY
from gspnr_cli.planning.reachability import TANGIBLE, WAIT_FIRE, StateSpace
from gspnr_cli.simulation.durations import Dist, Durations, busy_servers
from gspnr_cli.simulation.tables import (BATCH, F_DEAD, F_HOPELESS, F_MISSING, F_TARGET, F_ZENO, RunData,
                                        _missing_error, _zeno_error)


@dataclass
class DurationTables:
    tab: Any  # simulate.Tables (immediate choices, flags, rewards, markings)
    ne: list[int]  # non-exponential timed transitions
    dists: list[Dist]
    means: list[float]
    busy: list[list[int]]  # per marking: busy servers per ne transition
    exp_out: list[tuple[list[float], list[int], list[int], float]]  # per timed state: cum rates, trans, dst, total
    ne_dst: list[dict[int, int]]  # per timed state: ne transition -> dst state
    key: list[float]
    start: list[int]
    treward: list[float]


def build_duration_tables(tab: Any, ss: StateSpace, mdp: MDP, durations: Durations) -> DurationTables:
    """Per-state Python tables for the marking-level reference loop (``durations_engine='loop'``,
    used by the tests to check the vectorized clock simulator); not on the default path."""
    net = ss.net
    ne = sorted(i for i, d in durations.dists.items() if d.name != "exponential" and net.kind[i] == TIMED)
    busy = busy_servers(net, ss.markings, ne).tolist()
    N, S = ss.n_states, mdp.n_states
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[mdp.marking[N:]] = np.arange(N, S)
    src, trans, dst, mult, flag = (ss.src.astype(np.int64), ss.trans.astype(np.int64), ss.dst.astype(np.int64),
                                   ss.mult.astype(np.float64), ss.flag)
    timed_edge = (flag == WAIT_FIRE) | (ss.kind[src] == TANGIBLE)
    state = np.where(flag == WAIT_FIRE, copy_of[src], src)
    ne_set = set(ne)
    exp_out: list[Any] = [None] * S
    ne_dst: list[dict[int, int]] = [dict() for _ in range(S)]
    sel = np.flatnonzero(timed_edge)
    st_l, tr_l, ds_l = state[sel].tolist(), trans[sel].tolist(), dst[sel].tolist()
    rt_l = (net.rate[trans[sel]] * mult[sel]).tolist()
    acc: dict[int, tuple[list[float], list[int], list[int]]] = {}
    for s_, t_, d_, r_ in zip(st_l, tr_l, ds_l, rt_l):
        if t_ in ne_set:
            ne_dst[s_][t_] = d_
        else:
            a = acc.setdefault(s_, ([], [], []))
            a[0].append(r_); a[1].append(t_); a[2].append(d_)
    kinds = mdp.state_kind.tolist()
    for s_ in range(S):
        if kinds[s_] in (TANGIBLE, WAIT_COPY):
            r, t_, d_ = acc.get(s_, ([], [], []))
            cum = np.cumsum(r).tolist() if r else []
            exp_out[s_] = (cum, t_, d_, cum[-1] if cum else 0.0)
    counts = np.bincount(tab.outcome_state, minlength=S)
    start = np.concatenate([[0], np.cumsum(counts)]).tolist()
    return DurationTables(tab=tab, ne=ne, dists=[durations.dists[j] for j in ne],
                          means=[1.0 / float(net.rate[j]) for j in ne], busy=busy, exp_out=exp_out,
                          ne_dst=ne_dst, key=tab.key.tolist(), start=start,
                          treward=net.transition_reward.tolist())


def run_group_durations(dt: DurationTables, cfg: Any, batches: list[int], places: tuple[str, ...] | None = None,
                        progress: Callable[[int], None] | None = None):
    """The runs of ``batches``, one at a time; same outputs as the vectorized simulator."""

    tab = dt.tab
    R, H = cfg.runs, float(cfg.horizon)
    grid = cfg.grid_times.tolist()
    G = len(grid)
    T = tab.n_transitions
    track = list(cfg.track)
    tmap = {t: k for k, t in enumerate(track)}
    K = len(track)
    max_events = cfg.max_events if cfg.max_events is not None else (1 << 62)
    flags, inv_rate, rho = tab.flags.tolist(), tab.inv_rate.tolist(), tab.rho.tolist()
    marking = tab.marking.tolist()
    odst, otr, ocode = tab.dst.tolist(), tab.trans.tolist(), tab.code.tolist()
    key, start, treward = dt.key, dt.start, dt.treward
    ne, means, dists, busy = dt.ne, dt.means, dt.dists, dt.busy
    nne = len(ne)
    runs = [(b, i) for b in batches for i in range(min(BATCH, R - b * BATCH))]
    n = len(runs)
    o_time = np.zeros(n); o_reward = np.zeros(n); o_events = np.zeros(n, np.int64)
    o_state = np.zeros(n, np.int64); o_hit = np.full(n, np.nan); o_missing = np.zeros(n, np.int64)
    o_trunc = np.zeros(n, bool)
    firings = np.zeros((n, T), np.int64); ftime = np.zeros((n, T))
    g_state = np.zeros((n, G), np.int32); g_reward = np.zeros((n, G)); tracked = np.zeros((n, K, G), np.int32)
    traces: dict[str, list] = {k: [] for k in ("run", "time", "trans", "marking", "state", "code")}
    rng = None
    cur_batch = -1
    for g, (b, i_run) in enumerate(runs):
        if b != cur_batch:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(cfg.seed, spawn_key=(b,))))
            cur_batch = b
        s, t, rew, ev, gi, miss = 0, 0.0, 0.0, 0, 0, 0
        clocks: list[list[float]] = [[] for _ in range(nne)]
        fired_t: list[int] = []
        fired_at: list[float] = []

        def sync(state: int) -> None:
            bz = busy[marking[state]]
            for k in range(nne):
                L, want = clocks[k], bz[k]
                if len(L) > want:
                    del L[want:]  # drop the youngest
                elif len(L) < want:
                    L.extend(dists[k].sample(rng, means[k], want - len(L)))

        def fill(upto: float, inclusive: bool, state: int, r0: float, t0: float, accrue: bool) -> int:
            nonlocal gi
            while gi < G and (grid[gi] < upto or (inclusive and grid[gi] <= upto)):
                g_state[g, gi] = marking[state]
                g_reward[g, gi] = r0 + (rho[state] * (grid[gi] - t0) if accrue else 0.0)
                gi += 1
            return gi

        def entered(state: int) -> bool:
            """Flags of a state just entered; True when the run stops there."""
            nonlocal miss, t
            f = flags[state]
            if not f:
                return False
            if f & F_ZENO:
                raise _zeno_error(cfg, tab, state, places)
            if f & F_MISSING:
                if cfg.on_missing == "error":
                    raise _missing_error(cfg, tab, state, places)
                miss += 1
            if f & F_TARGET:
                o_hit[g] = t
                return True
            if f & F_DEAD:
                if math.isfinite(H):
                    t = H
                return True
            return bool(f & F_HOPELESS)

        sync(s)
        stopped = entered(s)
        while not stopped:
            if ev >= max_events:
                o_trunc[g] = True
                break
            ir = inv_rate[s]
            if ir == 0.0:  # vanishing: the controller's choice, no time
                lo, hi = start[s], start[s + 1]
                k = min(bisect.bisect_right(key, s + rng.random(), lo, hi), hi - 1)
                tr, nxt, code = otr[k], odst[k], ocode[k]
                if tr >= 0:
                    rew += treward[tr]
            else:
                cum, ets, eds, total = dt.exp_out[s]
                dt_e = rng.exponential(1.0 / total) if total > 0 else math.inf
                best, bk, bi = math.inf, -1, -1
                nd = dt.ne_dst[s]
                for k in range(nne):
                    if ne[k] in nd:
                        for i, c in enumerate(clocks[k]):
                            if c < best:
                                best, bk, bi = c, k, i
                step = min(dt_e, best)
                if t + step > H:
                    fill(H, True, s, rew, t, True)
                    rew += rho[s] * (H - t)
                    t = H
                    break
                fill(t + step, False, s, rew, t, True)
                rew += rho[s] * step
                t += step
                for L in clocks:
                    for i in range(len(L)):
                        L[i] -= step
                if dt_e <= best:
                    u = rng.random() * total
                    j = min(bisect.bisect_right(cum, u), len(cum) - 1)
                    tr, nxt = ets[j], eds[j]
                else:
                    tr = ne[bk]
                    del clocks[bk][bi]
                    nxt = nd[tr]
                code = -2  # wait
                rew += treward[tr]
            ev += 1
            if tr >= 0:
                fired_t.append(tr)
                fired_at.append(t)
            if cfg.traces:
                traces["run"].append(b * BATCH + i_run)
                traces["time"].append(t); traces["trans"].append(tr); traces["marking"].append(marking[nxt])
                traces["state"].append(nxt); traces["code"].append(code)
            s = nxt
            sync(s)
            stopped = entered(s)
        fill(math.inf, True, s, rew, t, False)
        o_time[g], o_reward[g], o_events[g], o_state[g], o_missing[g] = t, rew, ev, s, miss
        if fired_t:
            ft = np.asarray(fired_t, dtype=np.int64)
            fa = np.asarray(fired_at)
            np.add.at(firings[g], ft, 1)
            np.add.at(ftime[g], ft, fa)
            if K and G:
                sel = [i for i, x in enumerate(fired_t) if x in tmap]
                if sel:
                    m = np.asarray([tmap[fired_t[i]] for i in sel])
                    bins = np.searchsorted(np.asarray(grid), fa[sel], side="left")
                    h = np.zeros((K, G + 1), np.int64)
                    np.add.at(h, (m, bins), 1)
                    tracked[g] = np.cumsum(h[:, :G], axis=1)
        if progress is not None:
            progress(1)
    tr_out = None
    if cfg.traces:
        tr_out = {k: np.asarray(v, dtype=np.float64 if k == "time" else np.int64) for k, v in traces.items()}
    final = tab.markings[tab.marking[o_state]].astype(np.int64)
    return RunData(end_time=o_time, reward=o_reward, events=o_events, firings=firings, firing_time=ftime,
                   final_marking=final, hit_time=o_hit, missing_visits=o_missing, truncated=o_trunc,
                   grid_state=g_state, grid_reward=g_reward, grid_tracked=tracked, traces=tr_out)
