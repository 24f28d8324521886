"""The online planner: a rollout (one-step lookahead) over a base policy, decided marking by marking.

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

Determinism. The rollouts' numbers are keyed by ``(seed, marking)``, so without the budget cutting
a decision, the planner is a stationary deterministic policy: the same marking, the same
choice, in any run, process or command (``evaluate`` evaluates exactly the policy ``simulate``
runs). The work of a decision is fixed (``rollouts`` per choice, in rounds of ``batch``);
``budget_ms`` is a hard cap on its wall time, checked between kernel calls: a decision cut by
it uses the rounds completed (the base policy's choice if none), and is counted in
:attr:`Planner.stats` (``budget_hits``), since its outcome then depends on the machine's speed.
"""

from __future__ import annotations

import os
import time
from typing import Callable

import numpy as np

from gspnr_cli.control.net_policy import policy_for
from gspnr_cli.model.net import Net
from gspnr_cli.planning import net_step as ns

__all__ = ["Planner", "planner_controller"]

ROLLOUT_BLOCK = 256  # events per rollout and kernel call (the budget is checked between calls)


class Planner:
    """Decisions of a :class:`gspnr_cli.control.planner_file.PlannerSpec` on ``net``.

    ``clock`` (seconds, default ``time.perf_counter``) is what the budget is measured with;
    tests give a fake one."""

    def __init__(self, spec, net: Net, clock: Callable[[], float] | None = None, cache_size: int = 1_000_000):
        self.spec, self.net = spec, net
        self.tabs = ns.net_tables(net, spec.allow_wait)
        self.pol = policy_for(spec.base_kind, net, spec.base_rules)
        self.clock = clock or time.perf_counter
        self.kernel = ns.run_block.py if os.environ.get("GSPNR_JIT") == "never" else ns.run_block.compiled
        self.cache: dict[bytes, int] = {}
        self._luts: dict[str, np.ndarray] = {}
        self.cache_size = cache_size
        self.stats = {"decisions": 0, "planned": 0, "improved": 0, "budget_hits": 0, "rollouts": 0, "events": 0,
                      "seconds": 0.0}
        self.latencies: list[float] = []
        rng = np.random.default_rng(0x5EED)
        self._mult = rng.integers(1, 2**63, size=net.n_places, dtype=np.uint64) | np.uint64(1)
        self._round(np.asarray(net.initial, np.int64), [ns.WAIT], np.zeros(1, np.uint64), float("inf"), warm=True)

    def describe(self) -> dict:
        out = dict(self.spec.describe())
        out.update({k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.stats.items()})
        return out

    def salt(self, marking: np.ndarray) -> int:
        """The rollouts' key of a marking (a 64-bit hash of its token counts)."""
        with np.errstate(over="ignore"):
            return int((np.asarray(marking, np.int64).view(np.uint64) * self._mult).sum(dtype=np.uint64))

    def decide(self, marking: np.ndarray) -> int:
        """The choice code (a transition index, ``net_step.SWITCH`` or ``net_step.WAIT``) in a
        vanishing ``marking``; a marking seen before gets its earlier decision back."""
        m = np.ascontiguousarray(marking, dtype=np.int64)
        key = m.tobytes()
        hit = self.cache.get(key)
        self.stats["decisions"] += 1
        if hit is not None:
            return hit
        t0 = self.clock()
        code = self._plan(m, t0)
        dt = self.clock() - t0
        self.latencies.append(dt)
        self.stats["seconds"] += dt
        if len(self.cache) < self.cache_size:
            self.cache[key] = code
        return code

    def _plan(self, m: np.ndarray, t0: float) -> int:
        codes = ns.choices(self.tabs, m)
        if len(codes) <= 1:
            return codes[0] if codes else ns.DEFER
        self.stats["planned"] += 1
        spec = self.spec
        C, J, B = len(codes), spec.rollouts, spec.batch
        deadline = t0 + spec.budget_ms / 1000.0
        samples = np.zeros((C, J))
        done = 0
        keys = ns.run_keys(spec.seed, np.arange(J), self.salt(m))
        while done < J:
            b = min(B, J - done)
            rew, finished = self._round(m, codes, keys[done:done + b], deadline)
            if not finished:
                self.stats["budget_hits"] += 1
                break
            samples[:, done:done + b] = rew.reshape(C, b)
            done += b
            self.stats["rollouts"] += C * b
            if done < J and self.clock() > deadline:
                self.stats["budget_hits"] += 1
                break
        return self.select(codes, samples[:, :done], m)

    def select(self, codes: list[int], samples: np.ndarray, m: np.ndarray) -> int:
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
        self.stats["improved"] += 1
        return codes[best]

    def _round(self, m: np.ndarray, codes: list[int], keys: np.ndarray, deadline: float,
               warm: bool = False) -> tuple[np.ndarray, bool]:
        """One round: ``len(keys)`` rollouts of every choice (run ``i * b + j``: choice ``i``, key
        ``j``). Returns the rewards and whether the round finished within the deadline. ``warm``:
        one call on no active run (loads the compiled kernel before the first decision is timed)."""
        C, b = len(codes), len(keys)
        n = C * b
        M = np.tile(m, (n, 1))
        force = np.repeat(np.asarray(codes, np.int64), b)
        rk = np.tile(keys, C)
        s = {"wc": np.zeros(n, np.uint8), "t": np.zeros(n), "rew": np.zeros(n), "ev": np.zeros(n, np.int64),
             "zc": np.zeros(n, np.int64), "active": np.ones(n, np.uint8)}
        out = _scratch(n, self.net.n_transitions)
        width = ROLLOUT_BLOCK
        U, E = np.zeros((n, width)), np.zeros((n, width))
        err = np.array([ns.NO_ERROR, 0, 0, 0], dtype=np.int64)
        fixed = (float(self.spec.horizon), True, np.int64(np.iinfo(np.int64).max), True)
        if warm:
            s["active"][:] = ns.DONE
        while True:
            idx = np.flatnonzero(s["active"] == ns.RUNNING)
            if len(idx) == 0 and not warm:
                break
            warm = False
            Ui, Ei = U[idx], E[idx]
            ns.block_numbers(rk[idx], s["ev"][idx], width, Ui, Ei)
            U[idx], E[idx] = Ui, Ei
            with np.errstate(over="ignore"):
                ev = self.kernel(0, n, U, E, M, s["wc"], s["t"], s["rew"], s["ev"], s["zc"], s["active"], force,
                                 *fixed, *self.tabs.args, *self.pol.args(), *out, err, width)
            self.stats["events"] += int(ev)
            if err[0] != ns.NO_ERROR:  # a base policy stuck in immediate choices: that rollout ends there
                s["active"][int(err[0])] = ns.DONE
                err[0] = ns.NO_ERROR
            if self.clock() > deadline and (s["active"] == ns.RUNNING).any():
                return s["rew"], False
        return s["rew"], True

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
