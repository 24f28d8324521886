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
from typing import Any, Callable

import numpy as np

from gspnr_cli.simulation.tables import (BATCH, BLOCK, F_DEAD, F_HOPELESS, F_MISSING, F_TARGET, F_ZENO, RunData, SimConfig, Tables, _missing_error, _zeno_error, sample_outcomes)



def _run_group(tab: Tables, cfg: SimConfig, batches: list[int], places: tuple[str, ...] | None = None,
               progress: Callable[[int], None] | None = None, clock: Any = None) -> RunData:
    """Simulate the runs of ``batches`` together (one numpy step per event of all active runs).

    ``clock``: the per-server clocks of non-exponential delays
    (:class:`gspnr_cli.simulation.durations.Clocks`), which then decide the timed events.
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
            _draw_block(rngs, sizes, batch_of, row_in_batch, U, E, clock)
        kk = sample_outcomes(key, guide, s, U[k])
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

    return _run_data(tab, cfg, batches, o_time, o_reward, o_events, o_state, o_hit, o_missing, o_trunc,
                     firings.reshape(n, T), ftime.reshape(n, T), g_state, g_reward, hist, K, trace_parts)


def _draw_block(rngs: list, sizes: list[int], batch_of: np.ndarray, row_in_batch: np.ndarray,
                U: np.ndarray, E: np.ndarray, clock: Any) -> None:
    """Fill ``U`` (uniforms) and ``E`` (standard exponentials), ``BLOCK`` events x active runs,
    from each batch's own stream: row ``i`` of batch ``j`` always reads the same numbers, however
    the batch's runs were compacted."""
    for j in np.unique(batch_of):
        draw_u = rngs[j].random((sizes[j], BLOCK))
        draw_e = rngs[j].standard_exponential((sizes[j], BLOCK))
        cols = np.flatnonzero(batch_of == j)
        U[:, cols] = draw_u[row_in_batch[cols]].T
        E[:, cols] = draw_e[row_in_batch[cols]].T
        if clock is not None:
            clock.refill(rngs[j], sizes[j], cols, row_in_batch[cols])


def _run_data(tab: Tables, cfg: SimConfig, batches: list[int], o_time, o_reward, o_events, o_state, o_hit,
              o_missing, o_trunc, firings, ftime, g_state, g_reward, hist, K: int, trace_parts) -> RunData:
    """The per-run outputs of one group as :class:`RunData` (tracked firings cumulated on the
    grid, traces sorted by run)."""
    n, G = len(o_time), g_state.shape[1]
    otr = tab.trans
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
                  "marking": tab.marking[tab.dst[bk]], "state": tab.dst[bk], "code": tab.code[bk].astype(np.int64)}
    final = tab.markings[tab.marking[o_state]].astype(np.int64)
    return RunData(end_time=o_time, reward=o_reward, events=o_events, firings=firings,
                   firing_time=ftime, final_marking=final, hit_time=o_hit,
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
