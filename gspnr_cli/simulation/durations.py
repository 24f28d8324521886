"""Non-exponential delays for simulation (``gspnr simulate --durations FILE``).

The planner assumes exponential delays; this module lets a simulation replace the delay of
chosen timed transitions by another distribution with the same mean ``1/rate`` (or by
empirical values), to see how a policy holds up when the assumption is wrong. Solving never
uses it.

Semantics (``docs/simulation.md``): each busy server of a timed transition with a
non-exponential delay has its own clock (remaining time). The number of busy servers is
``min(enabling degree, servers)`` in the current marking, counted on the arcs whether or not
immediate transitions pre-empt (vanishing markings take no time, so clocks keep their
remaining time through them). When the marking changes:

- more busy servers: new clocks start, each with a fresh sample;
- fewer busy servers: the *youngest* clocks (most recently started) are dropped;
- a transition disabled and enabled again restarts (its clocks were all dropped);
- when a clock expires its transition fires and that clock is removed.

Exponential transitions in the same run keep their memoryless race (exit rate = sum of their
effective rates).

:class:`Clocks` plugs into the vectorized simulator :func:`_vector_group` (all active runs
advance together, one numpy step per event; new clocks are sampled by inverse CDF from ``W``
uniforms per run per event of the run's batch stream). It uses only the per-batch random
streams, so ``--jobs`` does not change results. The tests hold a marking-level reference loop
of the same semantics (``tests/reference_durations.py``, one Python step per event) and
compare the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from gspnr_cli.planning.mdp import MDP, WAIT_COPY
from gspnr_cli.model.net import INFINITE, TIMED
from gspnr_cli.planning.reachability import TANGIBLE, WAIT_FIRE, StateSpace
from gspnr_cli.simulation.engine import _run_data
from gspnr_cli.simulation.tables import (BATCH, BLOCK, F_DEAD, F_HOPELESS, F_MISSING, F_TARGET, F_ZENO, RunData,
                                        _missing_error, _zeno_error, sample_outcomes, sampling_keys)

__all__ = ["Dist", "Durations", "DISTRIBUTIONS", "ClockTables", "build_clock_tables", "busy_servers",
           "run_group_clocks"]

DISTRIBUTIONS = ("exponential", "deterministic", "uniform", "lognormal", "gamma", "empirical")


@dataclass(frozen=True)
class Dist:
    """A delay distribution; all but ``empirical`` are scaled to the transition's mean."""

    name: str
    spread: float = 0.0
    cv: float = 0.0
    shape: float = 1.0
    values: tuple[float, ...] = ()

    def sample(self, rng: np.random.Generator, mean: float, size: int) -> list[float]:
        n = self.name
        if n == "deterministic":
            return [mean] * size
        if n == "uniform":
            return (mean * (1.0 + self.spread * (2.0 * rng.random(size) - 1.0))).tolist()
        if n == "lognormal":
            s2 = math.log1p(self.cv ** 2)
            return rng.lognormal(math.log(mean) - s2 / 2.0, math.sqrt(s2), size).tolist()
        if n == "gamma":
            return rng.gamma(self.shape, mean / self.shape, size).tolist()
        if n == "empirical":
            v = self.values
            return [v[i] for i in rng.integers(0, len(v), size).tolist()]
        return rng.exponential(mean, size).tolist()

    def mean(self, rate: float) -> float:
        return float(np.mean(self.values)) if self.name == "empirical" else 1.0 / rate


@dataclass(frozen=True)
class Durations:
    """Transition index -> distribution (as read from a durations file)."""

    dists: dict[int, Dist] = field(default_factory=dict)
    source: str = ""
    where: dict[int, str] = field(default_factory=dict)  # transition -> 'file:line'

    @property
    def active(self) -> bool:
        """Whether any transition has a non-exponential delay."""
        return any(d.name != "exponential" for d in self.dists.values())

    def describe(self, transitions: tuple[str, ...]) -> dict[str, str]:
        out = {}
        for i, d in sorted(self.dists.items()):
            p = {"uniform": f"spread {d.spread:g}", "lognormal": f"cv {d.cv:g}", "gamma": f"shape {d.shape:g}",
                 "empirical": f"{len(d.values)} values"}.get(d.name, "")
            out[transitions[i]] = d.name + (f" ({p})" if p else "")
        return out


def busy_servers(net, markings: np.ndarray, ne: list[int]) -> np.ndarray:
    """(markings, len(ne)): min(enabling degree, servers) of each ne transition, by the arcs."""
    M = markings.astype(np.int64)
    out = np.zeros((len(M), len(ne)), dtype=np.int64)
    pre, inh = net.pre.tocsr(), net.inhibit.tocsr()
    for k, j in enumerate(ne):
        p, w = pre.indices[pre.indptr[j]:pre.indptr[j + 1]], pre.data[pre.indptr[j]:pre.indptr[j + 1]]
        deg = (M[:, p] // w).min(axis=1) if len(p) else np.full(len(M), 1 << 30)
        ip, iw = inh.indices[inh.indptr[j]:inh.indptr[j + 1]], inh.data[inh.indptr[j]:inh.indptr[j + 1]]
        if len(ip):
            deg = np.where((M[:, ip] >= iw).any(axis=1), 0, deg)
        srv = int(net.servers[j])
        out[:, k] = deg if srv == INFINITE else np.minimum(deg, srv)
    return out


# ------------------------------------------------------------------ vectorized over runs

_DET, _UNI, _LOGN, _GAMMA, _EMP = range(5)
_CODES = {"deterministic": _DET, "uniform": _UNI, "lognormal": _LOGN, "gamma": _GAMMA, "empirical": _EMP}


@dataclass
class ClockTables:
    """What :class:`Clocks` needs: the extended outcome tables and per-transition clock data.

    ``tab`` is the exponential simulator's table with outcomes appended: first the exponential
    timed outcomes of timed states (``exp_base + i``, keys ``exp_key``), then one outcome per
    timed edge of a non-exponential transition (``ne_base + i``, looked up by ``ne_keys =
    state * NE + j``).
    """

    tab: Any
    ne: np.ndarray  # (NE,) transition indices
    code: np.ndarray  # (NE,) distribution codes
    mean: np.ndarray  # (NE,)
    par: np.ndarray  # (NE,) spread | lognormal sigma | gamma shape
    emp: np.ndarray  # (NE, L) empirical values (padded)
    emp_n: np.ndarray  # (NE,)
    busy: np.ndarray  # (markings, NE) int32: busy servers by the arcs
    C: int  # clock slots per transition (max busy)
    W: int  # max clocks started by one event
    timed: np.ndarray  # (S,) bool: time passes (tangible, wait copy)
    inv_exp: np.ndarray  # (S,) 1 / sum of exponential effective rates (inf: none)
    exp_key: np.ndarray
    exp_guide: np.ndarray
    exp_base: int
    ne_keys: np.ndarray
    ne_base: int

    @property
    def max_group_runs(self) -> int:
        """Runs simulated together: clock arrays and uniform blocks within about 256 MB."""

        per_run = 8 * (2 * len(self.ne) * self.C + BLOCK * self.W) + 4 * len(self.ne) + 1
        return max(BATCH, (256_000_000 // per_run) // BATCH * BATCH)


def build_clock_tables(tab: Any, ss: StateSpace, mdp: MDP, durations: Durations) -> ClockTables:
    from dataclasses import replace


    net = ss.net
    ne = np.array(sorted(i for i, d in durations.dists.items() if d.name != "exponential" and net.kind[i] == TIMED),
                  dtype=np.int64)
    NE = len(ne)
    N, S = ss.n_states, mdp.n_states
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[mdp.marking[N:]] = np.arange(N, S)
    src, trans, dst = ss.src.astype(np.int64), ss.trans.astype(np.int64), ss.dst.astype(np.int64)
    flag = ss.flag
    timed_edge = (flag == WAIT_FIRE) | (ss.kind[src] == TANGIBLE)
    state = np.where(flag == WAIT_FIRE, copy_of[src], src)[timed_edge]
    tr, ds = trans[timed_edge], dst[timed_edge]
    rate = net.rate[tr] * ss.mult[timed_edge]
    jpos = np.full(net.n_transitions, -1, dtype=np.int64)
    jpos[ne] = np.arange(NE)
    is_ne = jpos[tr] >= 0
    # exponential outcomes of timed states
    e_state, e_tr, e_dst, e_rate = state[~is_ne], tr[~is_ne], ds[~is_ne], rate[~is_ne]
    order = np.argsort(e_state, kind="stable")
    e_state, e_tr, e_dst, e_rate = e_state[order], e_tr[order], e_dst[order], e_rate[order]
    exp_total = np.bincount(e_state, weights=e_rate, minlength=S)
    exp_key, exp_guide = sampling_keys(e_state, e_rate, S)
    # non-exponential edges
    n_state, n_j, n_dst = state[is_ne], jpos[tr[is_ne]], ds[is_ne]
    nk = n_state * max(NE, 1) + n_j
    order = np.argsort(nk, kind="stable")
    nk, n_j, n_dst = nk[order], n_j[order], n_dst[order]
    K = len(tab.key)
    ext = replace(tab,
                  dst=np.concatenate([tab.dst, e_dst, n_dst]).astype(np.int32),
                  trans=np.concatenate([tab.trans, e_tr, ne[n_j]]).astype(np.int32),
                  reward=np.concatenate([tab.reward, net.transition_reward[e_tr], net.transition_reward[ne[n_j]]]),
                  code=np.concatenate([tab.code, np.full(len(e_tr) + len(n_j), -2)]).astype(np.int32))
    busy = busy_servers(net, ss.markings, list(ne.tolist())).astype(np.int32)
    C = int(busy.max()) if busy.size else 0
    W = _max_new_clocks(ss, busy, jpos)
    dists = [durations.dists[int(j)] for j in ne]
    L = max([len(d.values) for d in dists] + [1])
    emp = np.zeros((NE, L))
    for k, d in enumerate(dists):
        emp[k, :len(d.values)] = d.values
    par = np.array([{"uniform": d.spread, "lognormal": math.sqrt(math.log1p(d.cv ** 2)),
                     "gamma": d.shape}.get(d.name, 0.0) for d in dists])
    kinds = mdp.state_kind
    timed = (kinds == TANGIBLE) | (kinds == WAIT_COPY)
    with np.errstate(divide="ignore"):
        inv_exp = np.where(exp_total > 0, 1.0 / np.where(exp_total > 0, exp_total, 1.0), np.inf)
    return ClockTables(tab=ext, ne=ne, code=np.array([_CODES[d.name] for d in dists], dtype=np.int64),
                       mean=1.0 / net.rate[ne], par=par, emp=emp,
                       emp_n=np.array([len(d.values) for d in dists], dtype=np.int64), busy=busy, C=max(C, 1),
                       W=max(W, 1), timed=timed, inv_exp=inv_exp, exp_key=exp_key, exp_guide=exp_guide,
                       exp_base=K, ne_keys=nk, ne_base=K + len(e_tr))


def _max_new_clocks(ss: StateSpace, busy: np.ndarray, jpos: np.ndarray) -> int:
    """Most clocks one firing can start: sum_j max(0, busy' - (busy - [j fired])) over edges."""
    if busy.shape[1] == 0 or len(ss.src) == 0:
        return 0
    top = 0
    step = max(1, 2_000_000 // busy.shape[1])
    for a in range(0, len(ss.src), step):
        b0 = busy[ss.src[a:a + step]].astype(np.int64)
        j = jpos[ss.trans[a:a + step]]
        rows = np.flatnonzero(j >= 0)
        b0[rows, j[rows]] -= 1
        new = np.maximum(busy[ss.dst[a:a + step]] - b0, 0).sum(axis=1)
        top = max(top, int(new.max()))
    return top


class Clocks:
    """Per-server clocks of all active runs: absolute expiry times ``X`` and start order ``A``
    (runs x NE x C; empty slots inf / -inf). Hooks called by :func:`_vector_group`."""

    def __init__(self, ct: ClockTables):
        self.ct = ct
        self.NE, self.C, self.W = len(ct.ne), ct.C, ct.W

    # random numbers: W uniforms per run per event, from the run's batch stream
    def start(self, n: int, batches: list, s: np.ndarray) -> None:

        ct = self.ct
        self.X = np.full((n, self.NE, self.C), np.inf)
        self.A = np.full((n, self.NE, self.C), -np.inf)
        self.cnt = np.zeros((n, self.NE), dtype=np.int32)
        self.Wb = np.zeros((BLOCK, n, self.W))
        winit = int(ct.busy[ct.tab.marking[0]].sum()) if self.NE else 0
        u0 = np.zeros((n, max(winit, 1)))
        for rng, size, rows in batches:
            u0[rows] = rng.random((size, max(winit, 1)))
        self.base = max(self.W, winit) + 1
        self._sync(np.arange(n), s, np.zeros(n), u0, np.zeros(n, dtype=np.int64))

    def refill(self, rng: np.random.Generator, size: int, cols: np.ndarray, rows_in_batch: np.ndarray) -> None:

        draw = rng.random((size, BLOCK, self.W))
        self.Wb[:, cols, :] = draw[rows_in_batch].transpose(1, 0, 2)

    def compact(self, keep: np.ndarray) -> None:
        self.X, self.A, self.cnt, self.Wb = self.X[keep], self.A[keep], self.cnt[keep], self.Wb[:, keep]

    def choose(self, s: np.ndarray, t: np.ndarray, u: np.ndarray, e: np.ndarray, kk: np.ndarray):
        """The next event of runs in timed states: the earliest clock or the exponential race."""

        ct = self.ct
        tau = np.zeros(len(s))
        self._fired = None
        rows = np.flatnonzero(ct.timed[s])
        if not len(rows):
            return kk, tau
        st = s[rows]
        with np.errstate(invalid="ignore"):
            tau_e = e[rows] * ct.inv_exp[st]  # inf without exponential transitions
        kk = kk.copy()
        if self.NE:
            flat = self.X[rows].reshape(len(rows), -1)
            am = flat.argmin(axis=1)
            tau_c = flat[np.arange(len(rows)), am] - t[rows]
        else:
            am = np.zeros(len(rows), dtype=np.int64)
            tau_c = np.full(len(rows), np.inf)
        exp_w = ~(tau_c < tau_e)
        tau[rows] = np.where(exp_w, tau_e, tau_c)
        ke = ct.exp_base + sample_outcomes(ct.exp_key, ct.exp_guide, st, u[rows]) if exp_w.any() else 0
        kc = 0
        if (~exp_w).any():
            j = am // self.C
            pos = np.searchsorted(ct.ne_keys, st * max(self.NE, 1) + j)
            kc = ct.ne_base + np.minimum(pos, max(len(ct.ne_keys) - 1, 0))
            cr = np.flatnonzero(~exp_w)
            self._fired = (rows[cr], j[cr], (am % self.C)[cr])
        kk[rows] = np.where(exp_w, ke, kc)
        return kk, tau

    def after(self, s: np.ndarray, over: np.ndarray, t: np.ndarray, k: int, ev: np.ndarray) -> None:
        """Remove the clock that fired, then match the clocks to the new marking."""
        if self._fired is not None:
            r, j, slot = self._fired
            ok = ~over[r]
            r, j, slot = r[ok], j[ok], slot[ok]
            self.X[r, j, slot] = np.inf
            self.A[r, j, slot] = -np.inf
            self.cnt[r, j] -= 1
        if not self.NE:
            return
        rows = np.flatnonzero(~over)
        self._sync(rows, s[rows], t[rows], self.Wb[k, rows], ev[rows])

    def _sync(self, rows: np.ndarray, st: np.ndarray, now: np.ndarray, w: np.ndarray, ev: np.ndarray) -> None:
        ct = self.ct
        if not self.NE or not len(rows):
            return
        diff = ct.busy[ct.tab.marking[st]] - self.cnt[rows]
        pr, pj = np.nonzero(diff)
        if not len(pr):
            return
        d = diff[pr, pj]
        r = rows[pr]
        C = self.C
        drop = d < 0
        if drop.any():  # the youngest clocks go
            dr, dj, dn = r[drop], pj[drop], -d[drop]
            order = np.argsort(-self.A[dr, dj], axis=1, kind="stable")
            sel = np.arange(C)[None, :] < dn[:, None]
            rr, cc = np.nonzero(sel)
            slots = order[rr, cc]
            self.X[dr[rr], dj[rr], slots] = np.inf
            self.A[dr[rr], dj[rr], slots] = -np.inf
            self.cnt[dr, dj] += d[drop]
        add = d > 0
        if add.any():  # new clocks in empty slots, one uniform each (in (run, transition, slot) order)
            ar, aj, an, ap = r[add], pj[add], d[add], pr[add]
            empty = ~np.isfinite(self.X[ar, aj])
            sel = empty & (np.cumsum(empty, axis=1) <= an[:, None])
            rr, slots = np.nonzero(sel)
            runs = ap[rr]  # position within `rows`
            first = np.searchsorted(runs, runs, side="left")
            idx = np.arange(len(runs)) - first
            jj = aj[rr]
            sample = self._sample(jj, w[runs, idx])
            self.X[ar[rr], jj, slots] = now[runs] + sample
            self.A[ar[rr], jj, slots] = ev[runs] * self.base + idx
            self.cnt[ar, aj] += an

    def _sample(self, j: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Inverse-CDF samples of the delays of transitions ``j`` (NE positions) from uniforms ``u``."""
        ct = self.ct
        code, mean, par = ct.code[j], ct.mean[j], ct.par[j]
        out = mean.copy()  # deterministic
        m = code == _UNI
        if m.any():
            out[m] = mean[m] * (1.0 + par[m] * (2.0 * u[m] - 1.0))
        m = code == _LOGN
        if m.any():
            from scipy.special import ndtri

            sig = par[m]
            out[m] = np.exp(np.log(mean[m]) - sig * sig / 2.0 + sig * ndtri(u[m]))
        m = code == _GAMMA
        if m.any():
            from scipy.special import gammaincinv

            out[m] = gammaincinv(par[m], u[m]) * mean[m] / par[m]
        m = code == _EMP
        if m.any():
            i = np.minimum((u[m] * ct.emp_n[j[m]]).astype(np.int64), ct.emp_n[j[m]] - 1)
            out[m] = ct.emp[j[m], i]
        return out


def run_group_clocks(ct: ClockTables, cfg: Any, batches: list[int], places: tuple[str, ...] | None = None,
                     progress: Callable[[int], None] | None = None):
    """The vectorized simulator with per-server clocks (all runs of ``batches`` together)."""

    return _vector_group(ct.tab, cfg, batches, places, progress, Clocks(ct))


def _vector_group(tab: Any, cfg: Any, batches: list[int], places: tuple[str, ...] | None,
                  progress: Callable[[int], None] | None, clock: "Clocks") -> RunData:
    """Simulate the runs of ``batches`` together (one numpy step per event of all active runs),
    the per-server clocks ``clock`` deciding the timed events."""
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

    clock.start(n, [(rngs[j], sizes[j], np.flatnonzero(batch_of == j)) for j in range(len(batches))], s)
    stop0 = check_entered(s, np.ones(n, bool))
    if stop0 is not None and stop0.any():
        finish(stop0)
    step = 0
    while len(gid):
        k = step % BLOCK
        if k == 0:
            flush()
            _draw_block(rngs, sizes, batch_of, row_in_batch, U, E, clock)
        kk = sample_outcomes(key, guide, s, U[k])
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

    hist3 = hist.reshape(n, K, G + 1) if len(hist) else np.zeros((n, 0, G + 1), np.int64)
    return _run_data(tab, cfg, batches, o_time, o_reward, o_events, o_state, o_hit, o_missing, o_trunc,
                     firings.reshape(n, T), ftime.reshape(n, T), g_state, g_reward, hist3, trace_parts)


def _draw_block(rngs: list, sizes: list[int], batch_of: np.ndarray, row_in_batch: np.ndarray,
                U: np.ndarray, E: np.ndarray, clock: "Clocks") -> None:
    """Fill ``U`` (uniforms) and ``E`` (standard exponentials), ``BLOCK`` events x active runs,
    from each batch's own stream: row ``i`` of batch ``j`` always reads the same numbers, however
    the batch's runs were compacted."""
    for j in np.unique(batch_of):
        draw_u = rngs[j].random((sizes[j], BLOCK))
        draw_e = rngs[j].standard_exponential((sizes[j], BLOCK))
        cols = np.flatnonzero(batch_of == j)
        U[:, cols] = draw_u[row_in_batch[cols]].T
        E[:, cols] = draw_e[row_in_batch[cols]].T
        clock.refill(rngs[j], sizes[j], cols, row_in_batch[cols])
