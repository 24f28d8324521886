"""The online planner: a rollout (one-step lookahead) over a base policy, decided marking by marking,
optionally nested (a rollout over the rollout policy).

At a decision marking ``m`` (a vanishing marking with two choices or more) the planner scores
every choice ``c`` by ``rollouts`` simulated runs of the net from ``m`` that take ``c`` and then
follow the base policy (``random``, ``first`` or a rules file) for ``horizon`` units of model time;
a choice's score is the mean reward those runs earn. It takes the best score (ties: the earlier
choice in the MDP's order) when it beats the base policy's own choice by ``margin_se`` standard
errors of the paired differences, and otherwise lets the base decide (:data:`net_step.DEFER`).
This is Bertsekas' rollout algorithm: with exact scores the rollout policy is never worse than
its base (policy improvement); with sampled ones, common random numbers (the ``j``-th rollout of
every choice uses the same numbers) make the comparison of choices less noisy than their
scores, and the margin keeps the base where the evidence is thin. It needs only the net (:mod:`gspnr_cli.planning.net_step`): memory
does not depend on the number of reachable markings.

Depth (nested rollout). With ``depth`` d > 1 the rollouts of a decision follow, for their first
``inner_steps`` decisions, the depth-(d-1) planner (``inner_rollouts`` rollouts per choice), then
the base: the depth-d planner is a rollout over the depth-(d-1) one, so (exact scores) never
worse than it, and it sees past one-step traps (a choice that pays only after a second one).

Determinism. The rollouts' numbers are keyed by ``(seed, depth level, marking)``, so without the
budget cutting a decision, the planner is a stationary deterministic policy: the same marking, the
same choice, in any run, process or command (``evaluate`` evaluates exactly the policy ``simulate``
runs); the inner levels' decisions are deterministic functions of the marking too (cached per
level, never when cut). The work of a decision is fixed (``rollouts`` per choice, in rounds of
``batch``); ``budget_ms`` is a hard cap on its wall time, checked between kernel calls, each sized
from the measured event rate to take at most :data:`SLICE_S` of the time left: a decision cut by
it uses the rounds completed (the base policy's choice if none), and is counted in
:attr:`Planner.stats` (``budget_hits``), since its outcome then depends on the machine's speed.
How the events are split among kernel calls does not change any result (a run's ``k``-th event
always draws the same numbers).
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from gspnr_cli.control.net_policy import policy_for
from gspnr_cli.model.net import Net
from gspnr_cli.planning import net_step as ns

__all__ = ["Planner", "planner_controller"]

ROLLOUT_BLOCK = 256  # the most events per rollout and kernel call (the budget is checked between calls)
SLICE_S = 0.002  # a kernel call is sized to take about this long (or half the time left, if less)
RATE0 = 1e5  # the event rate assumed before the first measured call (a slow net's, so as not to overrun)
PARKED = 3  # active[r] of a rollout past its inner decisions, waiting for the base-only phase


class Planner:
    """Decisions of a :class:`gspnr_cli.control.planner_file.PlannerSpec` on ``net``.

    ``clock`` (seconds, default ``time.perf_counter``) is what the budget is measured with;
    tests give a fake one."""

    def __init__(self, spec, net: Net, clock: Callable[[], float] | None = None, cache_size: int = 1_000_000):
        self.spec, self.net = spec, net
        self.depth = int(getattr(spec, "depth", 1))
        self.tabs = ns.net_tables(net, spec.allow_wait)
        self.pol = policy_for(spec.base_kind, net, spec.base_rules)
        self.pol_ext = replace(self.pol, external=True)  # rollouts pausing at decisions (inner levels)
        self.clock = clock or time.perf_counter
        self.kernel = ns.run_block.py if os.environ.get("GSPNR_JIT") == "never" else ns.run_block.compiled
        self.cache: dict[bytes, int] = {}  # the decisions (top level)
        self.inner: list[dict[bytes, int]] = [{} for _ in range(self.depth - 1)]  # level l + 1's decisions
        self._luts: dict[str, np.ndarray] = {}
        self.cache_size = cache_size
        self.stats = {"decisions": 0, "planned": 0, "improved": 0, "budget_hits": 0, "rollouts": 0, "events": 0,
                      "seconds": 0.0}
        if self.depth > 1:
            self.stats["inner_planned"] = 0
        self.latencies: list[float] = []
        self.rate = RATE0  # events per second of recent kernel calls (sizes the calls; never in results)
        rng = np.random.default_rng(0x5EED)
        self._mult = rng.integers(1, 2**63, size=net.n_places, dtype=np.uint64) | np.uint64(1)
        self._round(1, np.asarray(net.initial, np.int64), [ns.WAIT], np.zeros(1, np.uint64), float("inf"),
                    warm=True)

    def describe(self) -> dict:
        out = dict(self.spec.describe())
        out.update({k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.stats.items()})
        return out

    def salt(self, marking: np.ndarray, level: int = 1) -> int:
        """The rollouts' key of a marking at a depth level (a 64-bit hash of its token counts;
        level 1's is the same for every depth)."""
        with np.errstate(over="ignore"):
            h = int((np.asarray(marking, np.int64).view(np.uint64) * self._mult).sum(dtype=np.uint64))
        return h if level == 1 else h ^ int(ns.run_keys(level, np.zeros(1))[0])

    def decide(self, marking: np.ndarray) -> int:
        """The choice code (a transition index, ``net_step.SWITCH`` or ``net_step.WAIT``) in a
        vanishing ``marking``, or ``net_step.DEFER`` (the base decides); a marking seen before
        gets its earlier decision back."""
        m = np.ascontiguousarray(marking, dtype=np.int64)
        key = m.tobytes()
        hit = self.cache.get(key)
        self.stats["decisions"] += 1
        if hit is not None:
            return hit
        t0 = self.clock()
        code, _ = self._plan(self.depth, m, t0 + self.spec.budget_ms / 1000.0)
        dt = self.clock() - t0
        self.latencies.append(dt)
        self.stats["seconds"] += dt
        if len(self.cache) < self.cache_size:
            self.cache[key] = code
        return code

    def _inner_decide(self, level: int, m: np.ndarray, deadline: float) -> int:
        """The depth-``level`` planner's decision in ``m`` inside a rollout (cached unless cut)."""
        cache = self.inner[level - 1]
        key = m.tobytes()
        hit = cache.get(key)
        if hit is not None:
            return hit
        code, complete = self._plan(level, m, deadline)
        if complete and len(cache) < self.cache_size:
            cache[key] = code
        return code

    def _plan(self, level: int, m: np.ndarray, deadline: float) -> tuple[int, bool]:
        """The depth-``level`` decision in ``m`` and whether every round finished in time."""
        codes = ns.choices(self.tabs, m)
        if len(codes) <= 1:
            return (codes[0] if codes else ns.DEFER), True
        top = level == self.depth
        self.stats["planned" if top else "inner_planned"] += 1
        spec = self.spec
        C = len(codes)
        J = spec.rollouts if top else spec.inner_rollouts
        B = min(spec.batch, J)
        samples = np.zeros((C, J))
        done = 0
        keys = ns.run_keys(spec.seed, np.arange(J), self.salt(m, level))
        while done < J:
            b = min(B, J - done)
            rew, finished = self._round(level, m, codes, keys[done:done + b], deadline)
            if not finished:
                break
            samples[:, done:done + b] = rew.reshape(C, b)
            done += b
            self.stats["rollouts"] += C * b
            if done < J and self.clock() > deadline:
                break
        if done < J and top:
            self.stats["budget_hits"] += 1
        return self.select(codes, samples[:, :done], m, top), done == J

    def select(self, codes: list[int], samples: np.ndarray, m: np.ndarray, top: bool = True) -> int:
        """The best-scoring choice when it beats the base policy by ``margin_se`` standard errors
        of the paired differences (rollout ``j`` of every choice shares its random numbers), else
        :data:`net_step.DEFER` (the base decides, as it would have). ``random``'s score is the
        mean over the choices (it takes each with equal probability)."""
        J = samples.shape[1]
        if J == 0:
            return ns.DEFER
        if self.spec.base_kind == "random":
            base = samples.mean(axis=0)
        else:
            base = samples[codes.index(self.base_choice(m, codes))]
        best = int(np.argmax(samples.mean(axis=1)))  # the first of the best
        d = samples[best] - base
        gain = float(d.mean())
        if gain <= 0.0:
            return ns.DEFER
        se = float(d.std(ddof=1)) / np.sqrt(J) if J > 1 else np.inf
        if self.spec.margin_se > 0 and not gain > self.spec.margin_se * se:
            return ns.DEFER
        if top:
            self.stats["improved"] += 1
        return codes[best]

    def _round(self, level: int, m: np.ndarray, codes: list[int], keys: np.ndarray, deadline: float,
               warm: bool = False) -> tuple[np.ndarray, bool]:
        """One round of a depth-``level`` decision: ``len(keys)`` rollouts of every choice (run
        ``i * b + j``: choice ``i``, key ``j``); at level > 1 a rollout's first ``inner_steps``
        decisions are the depth-(level - 1) planner's, the rest the base's. Returns the rewards
        and whether the round finished within the deadline. ``warm``: one call on no active run
        (loads the compiled kernel before the first decision is timed)."""
        C, b = len(codes), len(keys)
        n = C * b
        r = _Rollouts(m, np.repeat(np.asarray(codes, np.int64), b), np.tile(keys, C), self.net.n_transitions)
        if warm:
            r.s["active"][:] = ns.DONE
            self._call(r, self.pol, np.zeros(0, np.int64), deadline)
            return r.s["rew"], True
        fixed = (float(self.spec.horizon), True, np.int64(np.iinfo(np.int64).max), True)
        active = r.s["active"]
        if level > 1:  # phase 1: the inner planner decides, paused run by paused run
            made = np.zeros(n, np.int64)
            while True:
                idx = np.flatnonzero(active == ns.RUNNING)
                if len(idx) == 0:
                    break
                self._call(r, self.pol_ext, idx, deadline, fixed)
                if self.clock() > deadline:
                    return r.s["rew"], False
                for k in np.flatnonzero(active == ns.PAUSED).tolist():
                    if made[k] >= self.spec.inner_steps:
                        r.s["force"][k] = ns.DEFER
                        active[k] = PARKED
                        continue
                    r.s["force"][k] = self._inner_decide(level - 1, r.M[k].copy(), deadline)
                    made[k] += 1
                    active[k] = ns.RUNNING
                    if self.clock() > deadline:
                        return r.s["rew"], False
            active[active == PARKED] = ns.RUNNING
        while True:  # the base decides (everything at level 1)
            idx = np.flatnonzero(active == ns.RUNNING)
            if len(idx) == 0:
                break
            self._call(r, self.pol, idx, deadline, fixed)
            if self.clock() > deadline and (active == ns.RUNNING).any():
                return r.s["rew"], False
        return r.s["rew"], True

    def _call(self, r: "_Rollouts", pol: ns.PolicyTables, idx: np.ndarray, deadline: float,
              fixed: tuple = (0.0, True, np.int64(0), True)) -> None:
        """One kernel call on the rollouts ``idx``: as many events each as fit in about
        :data:`SLICE_S` (or half the time left) at the measured rate, at most :data:`ROLLOUT_BLOCK`."""
        left = max(deadline - self.clock(), 0.0)
        width = int(min(SLICE_S, left / 2) * self.rate / max(len(idx), 1))
        width = min(max(width, 1), ROLLOUT_BLOCK)
        if len(idx):
            Ui, Ei = r.U[idx], r.E[idx]
            ns.block_numbers(r.rk[idx], r.s["ev"][idx], width, Ui, Ei)
            r.U[idx], r.E[idx] = Ui, Ei
        s = r.s
        t0 = self.clock()
        with np.errstate(over="ignore"):
            ev = int(self.kernel(0, len(s["t"]), r.U, r.E, r.M, s["wc"], s["t"], s["rew"], s["ev"], s["zc"],
                                 s["active"], s["force"], *fixed, *self.tabs.args, *pol.args(), *r.out, r.err, width))
        dt = self.clock() - t0
        if ev >= 32 and dt > 0:  # the rate sizing the next call: down at once, up slowly (events vary in cost)
            self.rate = min(ev / dt, 0.75 * self.rate + 0.25 * ev / dt)
        self.stats["events"] += ev
        if r.err[0] != ns.NO_ERROR:  # a base policy stuck in immediate choices: that rollout ends there
            s["active"][int(r.err[0])] = ns.DONE
            r.err[0] = ns.NO_ERROR

    def base_choice(self, m: np.ndarray, codes: list[int]) -> int:
        """The base policy's choice among ``codes`` (its first choice for random: deterministic)."""
        if self.spec.base_kind != "rules":
            return codes[0]
        from gspnr_cli.control.rules import _lookup

        for rule in self.spec.base_rules.rules:
            for pat in rule.prefer:
                lut = self._luts.get(pat)
                if lut is None:
                    lut = self._luts[pat] = _lookup(pat, self.net)
                hits = [c for c in codes if lut[c + 3]]
                if hits:
                    if rule.when is None or bool(rule.when.holds(m)):
                        return hits[0]
                    break
        return codes[0]


class _Rollouts:
    """The state of ``len(force)`` rollouts from one marking (the kernel's arrays)."""

    def __init__(self, m: np.ndarray, force: np.ndarray, rk: np.ndarray, T: int):
        n = len(force)
        self.M = np.tile(m, (n, 1))
        self.rk = rk
        self.s = {"wc": np.zeros(n, np.uint8), "t": np.zeros(n), "rew": np.zeros(n), "ev": np.zeros(n, np.int64),
                  "zc": np.zeros(n, np.int64), "active": np.ones(n, np.uint8), "force": force}
        self.out = _scratch(n, T)
        self.U, self.E = np.zeros((n, ROLLOUT_BLOCK)), np.zeros((n, ROLLOUT_BLOCK))
        self.err = np.array([ns.NO_ERROR, 0, 0, 0], dtype=np.int64)


def _scratch(n: int, T: int) -> tuple:
    """The kernel's output arrays for rollouts (no grid, nothing tracked, per-transition outputs skipped)."""
    return (np.zeros(0), np.zeros(n, np.int64), np.zeros((n, 0, 0), np.int64), np.zeros((n, 0)),
            np.zeros(0, np.int64), np.full(T + 1, -1, np.int64), np.zeros((n, 0, 1), np.int32),
            np.zeros(n), np.zeros(n), np.zeros(n, np.int64), np.full(n, np.nan), np.zeros(n, np.int64),
            np.zeros(n, bool), np.zeros((1, T + 1), np.int64), np.zeros((1, T + 1)))


def planner_controller(planner: Planner, ss, mdp, name: str):
    """The planner as a :class:`gspnr_cli.control.controllers.Controller` on an enumerated MDP: its
    decision at every state with two choices or more, the base controller's probabilities where it
    defers (single-choice states and wait copies take their only choice). This is the policy
    :func:`Planner.decide` follows in every run (decisions are keyed by the marking), so
    ``evaluate`` computes its exact value (as long as no decision hit the budget)."""
    from gspnr_cli.control import controllers as cm

    spec = planner.spec
    if spec.base_kind == "rules":
        from gspnr_cli.control.rules import controller_from_rules

        base = controller_from_rules(spec.base_rules, ss, mdp)
    else:
        base = cm.uniform(mdp) if spec.base_kind == "random" else cm.first(mdp)
    prob = np.array(base.prob, dtype=np.float64)
    counts = np.diff(mdp.row_start)
    codes = mdp.code
    for s in np.flatnonzero((counts > 1) & (mdp.state_kind == 1)).tolist():
        code = planner.decide(ss.markings[mdp.marking[s]])
        if code == ns.DEFER:
            continue
        lo, hi = int(mdp.row_start[s]), int(mdp.row_start[s + 1])
        hit = np.flatnonzero(codes[lo:hi] == code)
        prob[lo:hi] = 0.0
        prob[lo + int(hit[0])] = 1.0
    return cm.Controller(name, prob, np.zeros(mdp.n_states, dtype=bool))
