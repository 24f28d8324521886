"""Monte Carlo runs on the net itself (``simulate --engine net``): no state space, any size.

Each run holds its marking; every event computes the enabled transitions, the choices and the
race of the timed transitions from the net's arrays (:func:`gspnr_cli.planning.net_step.run_block`,
a compiled kernel), with the semantics of the table-driven engine (:mod:`gspnr_cli.simulation.engine`,
``docs/simulation.md``): the same results in distribution (tested), not the same random numbers.

Controllers: ``random``, ``first`` and rules files run inside the kernel
(:func:`gspnr_cli.control.net_policy.policy_for`); a planner pauses the kernel at each decision
(a vanishing marking with two choices or more) and decides in Python
(:class:`gspnr_cli.control.planner.Planner`). Without a state space, a controller that loops
through immediate choices forever is found after :data:`net_step.ZENO_STEPS` immediate steps in
a row, and runs with ``--until`` but no horizon that can no longer reach the predicate are only
stopped by ``--max-events``.

Reproducibility: run ``i``'s ``k``-th event draws its two numbers from a counter-based
generator keyed by ``(seed, i)`` (:func:`net_step.block_numbers`), so results do not depend on
``jobs`` nor on how runs are grouped; same seed, same bytes.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any, Callable

import numpy as np

from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.planning import net_step as ns
from gspnr_cli.simulation.tables import BATCH, MissingStateError, RunData, SimConfig

__all__ = ["EVENT_UNITS", "NET_BLOCK", "PILOT_RUNS", "choose_kernel", "simulate_net", "simulate_subject"]

NET_BLOCK = 256  # events per kernel call and run
PILOT_RUNS = 4
EVENT_UNITS = 40  # jit work units per net-level event (a scan of the marked places and their transitions)


class _Runs:
    """The state and outputs of runs ``run0 .. run0 + n - 1`` and the kernel calls that advance them."""

    def __init__(self, tabs: ns.NetTables, pol: ns.PolicyTables, cfg: SimConfig, run0: int, n: int,
                 token_places: tuple[int, ...]):
        net = tabs.net
        T = net.n_transitions
        self.tabs, self.pol, self.cfg, self.n = tabs, pol, cfg, n
        self.keys = ns.run_keys(cfg.seed, np.arange(run0, run0 + n))
        self.M = np.tile(np.asarray(net.initial, np.int64), (n, 1))
        grid = cfg.grid_times
        G, K = len(grid), len(cfg.track)
        tmap = np.full(T + 1, -1, dtype=np.int64)
        tmap[np.asarray(cfg.track, dtype=np.int64)] = np.arange(K)
        self.s = {"wc": np.zeros(n, np.uint8), "t": np.zeros(n), "rew": np.zeros(n), "ev": np.zeros(n, np.int64),
                  "zc": np.zeros(n, np.int64), "active": np.ones(n, np.uint8), "force": np.full(n, ns.NO_FORCE, np.int64)}
        tok = np.asarray(token_places, dtype=np.int64)
        self.o = {"grid": grid, "gi": np.zeros(n, np.int64), "g_tok": np.zeros((n, G, len(tok)), np.int64),
                  "g_reward": np.zeros((n, G)), "tok": tok, "tmap": tmap,
                  "hist": np.zeros((n, K if G else 0, G + 1), np.int32),
                  "o_time": np.zeros(n), "o_reward": np.zeros(n), "o_events": np.zeros(n, np.int64),
                  "o_hit": np.full(n, np.nan), "o_missing": np.zeros(n, np.int64), "o_trunc": np.zeros(n, bool),
                  "firings": np.zeros((n, T + 1), np.int64), "ftime": np.zeros((n, T + 1))}
        self.err = np.array([ns.NO_ERROR, 0, 0, 0], dtype=np.int64)
        self.U, self.E = np.zeros((n, NET_BLOCK)), np.zeros((n, NET_BLOCK))
        H = float(cfg.horizon)
        me = cfg.max_events if cfg.max_events is not None else np.iinfo(np.int64).max
        self.fixed = (H, math.isfinite(H), np.int64(me), False)

    def enter_initial(self, target0: bool) -> None:
        """A run that starts at the target stops at time 0."""
        if target0:
            o, s = self.o, self.s
            o["o_hit"][:] = 0.0
            o["g_tok"][:] = self.M[:, o["tok"]][:, None, :]
            o["gi"][:] = len(o["grid"])
            s["active"][:] = 0

    def step(self, kernel: Callable, lo: int = 0, hi: int | None = None) -> int:
        """One kernel call on the running runs of ``lo .. hi``: their next block of events."""
        hi = self.n if hi is None else hi
        s, o = self.s, self.o
        idx = np.flatnonzero(s["active"][lo:hi] == ns.RUNNING) + lo
        if len(idx) == 0:
            return 0
        U, E = self.U[idx], self.E[idx]
        ns.block_numbers(self.keys[idx], s["ev"][idx], NET_BLOCK, U, E)
        self.U[idx], self.E[idx] = U, E
        with np.errstate(over="ignore"):
            return int(kernel(lo, hi, self.U, self.E, self.M, s["wc"], s["t"], s["rew"], s["ev"], s["zc"],
                              s["active"], s["force"], *self.fixed, *self.tabs.args, *self.pol.args(),
                              o["grid"], o["gi"], o["g_tok"], o["g_reward"], o["tok"], o["tmap"], o["hist"],
                              o["o_time"], o["o_reward"], o["o_events"], o["o_hit"], o["o_missing"],
                              o["o_trunc"], o["firings"], o["ftime"], self.err, NET_BLOCK))

    def check_error(self, label: str) -> None:
        if self.err[0] == ns.NO_ERROR:
            return
        r, kind = int(self.err[0]), int(self.err[1])
        text = self.tabs.net.marking_str(self.M[r]) or "empty"
        if kind == ns.ZENO:
            raise GspnrError(f"policy '{label}' loops through immediate choices forever (time stops) from the "
                             f"marking [{text}] reached in a run ({ns.ZENO_STEPS:,} immediate steps in a row)")
        if kind == ns.MISSING:
            raise MissingStateError.reached(label, text)
        raise GspnrError(f"policy '{label}' chose an action that is not enabled in the marking [{text}]")

    def result(self) -> RunData:
        o = self.o
        n, G = self.n, len(o["grid"])
        K = len(self.cfg.track)
        tracked = np.zeros((n, K, G), np.int32)
        if o["hist"].size:
            tracked = np.cumsum(o["hist"][:, :, :G], axis=2, dtype=np.int32)
        return RunData(end_time=o["o_time"], reward=o["o_reward"], events=o["o_events"],
                       firings=o["firings"][:, :-1].copy(), firing_time=o["ftime"][:, :-1].copy(),
                       final_marking=self.M.copy(), hit_time=o["o_hit"], missing_visits=o["o_missing"],
                       truncated=o["o_trunc"], grid_state=o["g_tok"].reshape(n, -1),
                       grid_reward=o["g_reward"], grid_tracked=tracked, traces=None)


def choose_kernel(tabs: ns.NetTables, pol: ns.PolicyTables, cfg: SimConfig, token_places: tuple[int, ...],
                  target0: bool) -> Callable:
    """Compiled when a short interpreted pilot predicts enough events (``GSPNR_JIT`` overrides)."""
    mode = os.environ.get("GSPNR_JIT", "auto")
    if mode != "auto":
        return ns.run_block.compiled if mode == "always" else ns.run_block.py
    if pol.external:
        return ns.run_block.compiled  # decisions are the cost: the events between them never interpreted
    pilot = _Runs(tabs, pol, cfg, 0, min(PILOT_RUNS, cfg.runs), token_places)
    pilot.enter_initial(target0)
    ev = pilot.step(ns.run_block.py)
    if ev == 0:
        return ns.run_block.py
    done = pilot.s["active"] == 0
    H = float(cfg.horizon)
    if math.isfinite(H):
        frac = float(np.where(done, 1.0, np.minimum(pilot.s["t"], H) / H).mean())
        est = ev / pilot.n / max(frac, 1e-12) * cfg.runs
    else:
        est = float("inf") if not done.all() else ev / pilot.n * cfg.runs
    if cfg.max_events is not None:
        est = min(est, float(cfg.max_events) * cfg.runs)
    per = EVENT_UNITS * (10 if "numba" in sys.modules else 1)
    return ns.run_block.for_work(per * est)


def _engine(kernel: Callable, pol: ns.PolicyTables, token_places: tuple[int, ...], target0: bool, label: str,
            decide: Callable | None):
    """``engine(tabs, cfg, batches, places, progress)`` for :func:`engine.run_batches`."""

    def run(tabs: ns.NetTables, cfg: SimConfig, batches: list[int], places: Any, progress: Any) -> RunData:
        if not batches:
            return _empty(tabs, cfg, token_places)
        run0 = batches[0] * BATCH
        n = min(cfg.runs, (batches[-1] + 1) * BATCH) - run0
        g = _Runs(tabs, pol, cfg, run0, n, token_places)
        g.enter_initial(target0)
        active = g.s["active"]
        left = int(np.count_nonzero(active))
        if progress is not None and left < n:
            progress(n - left)
        while left:
            g.step(kernel)
            g.check_error(label)
            paused = np.flatnonzero(active == ns.PAUSED)
            for r in paused.tolist():  # a planner's decisions (external)
                g.s["force"][r] = decide(g.M[r], run0 + r, int(g.s["ev"][r]))
                active[r] = ns.RUNNING
            now = int(np.count_nonzero(active))
            if progress is not None and now < left:
                progress(left - now)
            left = now
        return g.result()
    return run


def _empty(tabs: ns.NetTables, cfg: SimConfig, token_places: tuple[int, ...]) -> RunData:
    g = _Runs(tabs, ns.policy_tables(ns.FIRST_MODE, tabs.n_transitions), cfg, 0, 0, token_places)
    return g.result()


def simulate_net(tabs: ns.NetTables, pol: ns.PolicyTables, cfg: SimConfig, *, token_places: tuple[int, ...] = (),
                 target0: bool = False, jobs: int = 1, decide: Callable | None = None,
                 progress: Callable[[int], None] | None = None) -> tuple[RunData, np.ndarray]:
    """Simulate ``cfg.runs`` runs under ``pol`` (``decide(marking, run, event) -> code`` for a
    planner). Returns the run data, whose ``grid_state`` indexes the returned markings (``(U, P)``,
    the distinct token counts of ``token_places`` seen on the grid, other places 0). ``target0``:
    the ``--until`` predicate holds in the initial marking."""
    from gspnr_cli.simulation.engine import run_batches

    if cfg.runs < 1:
        raise ParameterError("{} must be >= 1, got " + str(cfg.runs), "runs")
    if not cfg.horizon > 0:
        raise ParameterError("{} must be > 0, got " + f"{cfg.horizon:g}", "horizon")
    if math.isinf(cfg.horizon) and not pol.has_target:
        raise ParameterError("give {} (or {} to stop each run when a condition holds)", "horizon", "until")
    if cfg.traces:
        raise ParameterError("{} needs the state space: use {} table", "traces", "engine")
    kernel = choose_kernel(tabs, pol, cfg, token_places, target0)
    if pol.external:
        jobs = 1  # the planner decides in this process
    engine = _engine(kernel, pol, token_places, target0, cfg.label, decide)
    data = run_batches(engine, tabs, cfg, jobs, tabs.net.places, progress)
    return _grid_markings(data, tabs.net.n_places, token_places, len(cfg.grid_times))


def _grid_markings(data: RunData, P: int, token_places: tuple[int, ...], G: int) -> tuple[RunData, np.ndarray]:
    R, K = len(data.end_time), len(token_places)
    tok = data.grid_state.reshape(R * G, K) if G else np.zeros((0, K), np.int64)
    if K and len(tok):
        uniq, inv = np.unique(tok, axis=0, return_inverse=True)
    else:
        uniq, inv = np.zeros((1, K), np.int64), np.zeros(R * G, np.int64)
    markings = np.zeros((len(uniq), P), dtype=np.int64)
    markings[:, list(token_places)] = uniq
    data.grid_state = np.asarray(inv, np.int64).reshape(R, G).astype(np.int32)
    return data, markings


def simulate_subject(net, sub: Any, cfg: SimConfig, predicate: Any = None, token_places: tuple[int, ...] = (),
                     jobs: int = 1, durations: Any = None,
                     progress: Callable[[int], None] | None = None) -> tuple[RunData, np.ndarray, dict[str, Any]]:
    """Simulate one :class:`gspnr_cli.control.net_policy.NetSubject` on the net-level engine:
    ``(run data, grid markings, the summary's extra fields)``. A planner's wall times (which the
    seed does not fix) go to ``sub.extra['timing']``, not into the summary."""
    from gspnr_cli.control.net_policy import policy_for

    if durations is not None and getattr(durations, "active", False):
        raise ParameterError("{} needs the state space: use {} table", "durations", "engine")
    tabs = ns.net_tables(net, sub.allow_wait)
    extra: dict[str, Any] = {"engine": "net", "mdp_states": None, "markings": None}
    decide = None
    planner = None
    if sub.kind == "planner":
        from gspnr_cli.control.planner import Planner

        planner = Planner(sub.planner, net)
        decide = lambda m, run, event: planner.decide(m)  # noqa: E731 - keyed by the marking
    if planner is not None:
        from dataclasses import replace

        pol = replace(policy_for(planner.spec.base_kind, net, planner.spec.base_rules, until=predicate), external=True)
    else:
        pol = policy_for(sub.kind, net, sub.rules, sub.missing_mode, until=predicate)
    target0 = bool(predicate.holds(np.asarray(net.initial))) if predicate is not None else False
    data, markings = simulate_net(tabs, pol, cfg, token_places=token_places, target0=target0, jobs=jobs,
                                  decide=decide, progress=progress)
    if planner is not None:  # the summary keeps what the seed fixes; wall times go to sub.extra
        extra["planner"] = {k: v for k, v in planner.describe().items() if k != "seconds"}
        lat = np.asarray(planner.latencies) * 1000.0
        sub.extra["timing"] = {"seconds": planner.stats["seconds"], "latency_ms": (
            {"median": float(np.median(lat)), "p99": float(np.quantile(lat, 0.99)), "max": float(lat.max())}
            if len(lat) else None)}
    return data, markings, extra
