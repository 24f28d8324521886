"""Time-bounded reachability: the optimal probability of reaching a target within ``T`` time
units (``solve --objective probability --until PRED --within T``, docs/objectives.md), Storm's
``Pmax=? [F<=T goal]`` / ``Pmin`` on the Markov automaton of the MDP.

The MDP is a Markov automaton: *Markovian* states (tangible markings, wait copies, dead
markings) have one timed choice, the uniformized step of rate ``eta`` (``P[c]``, self-loop
included, so every sojourn is Exp(eta) and the process is the net's CTMC); *immediate* states
(vanishing markings) choose among immediate choices that take no time. Decisions are made in
immediate states only, so the optimum over all (history- and time-dependent) schedulers is
attained by **time-positional deterministic** schedulers: the choice depends on the state and
on the time left (Rabe & Schewe 2011; Neuhaeusser et al. 2009). We optimize over the
*piecewise-constant* ones: the time left ``(0, T]`` is cut into intervals, and each decision
state keeps one choice per interval (:class:`Schedule`: per state, the time-left breakpoints
where its choice changes).

Method (unif+ of Butkova, Hatefi, Hermanns & Krcal 2015, in the form of a sound two-sided
bound): working backwards from time left 0, per interval of length ``d``

- the *policy* is greedy for the current values (the choice best for the values at the
  interval's end, ties kept from the interval before), and its value over the interval is
  computed by uniformization (the number of jumps is Poisson(``eta d``)), exactly up to the
  Poisson tail, which is dropped (maximizing) or counted as success (minimizing), so the
  result is a sound bound on *that schedule's own* value;
- the *optimum's* other bound is the value of a clairvoyant scheduler that knows how many
  jumps remain in the interval (``sum_n Poisson(n) V_n``, ``V_n`` the optimal ``n``-step
  value), which is at least (maximizing; at most, minimizing) what any time-dependent
  scheduler achieves; the Poisson tail is counted the other way.

So after the last interval, for every state, ``pol <= optimum <= opt`` (maximizing) and the
stored schedule's value lies in ``[pol, opt]`` too. A sweep has a working budget ``B``: the gap
``max_s (opt - pol)`` may reach ``B ((t + d) / T) ** BUDGET_POWER`` once the time left ``t + d``
is done; an interval that would exceed it is halved and redone (unif+'s refinement), down to
:data:`MIN_STEP`; one well within it is followed by one twice as long. The gap contracts as the
time left grows (what is reached is reached under both bounds), so a sweep with a budget looser
than ``epsilon`` often ends within ``epsilon``: :func:`solve_bounded` tries budgets of 1000, 100,
10 and 1 times ``epsilon`` (at most :data:`MAX_WORKING`) and keeps the first sweep whose final
gap is at most ``epsilon`` (``converged``; else the last, with its gap). The values reported are
the midpoint, ``bound`` half the gap: the value is within ``bound`` of the optimum and of the
value of the stored schedule, and that schedule within the gap of the optimum.

The clairvoyant bound is loose where the best choice after ``n`` more uniformized jumps
changes with ``n`` at a fixed time left (one jump is a large step when exit rates are close to
``eta``): uniformizing at ``kappa * eta`` (more self-loops, the same CTMC) makes a jump a
smaller step, which narrows the gap per interval (longer intervals) at the cost of more jumps
per unit of time; :func:`solve_bounded` picks ``kappa`` by the MDP's size (:func:`auto_kappa`).

Immediate choices are resolved in zero time by levels (an immediate state's successors are
Markovian, target or of a lower level), which needs the immediate choices to be free of
cycles (true of every shipped model); a net whose immediate choices can return to a marking
in zero time is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy import stats
from scipy.sparse.csgraph import connected_components

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.solution import Solution

__all__ = ["Schedule", "BoundedSolution", "solve_bounded", "evaluate_bounded", "check_within", "poisson_weights",
           "auto_kappa"]

MIN_STEP = 1e-6  # the shortest interval (in jumps, eta d) the refinement goes down to
START_STEP = 2.0  # the first interval length, in expected jumps (eta d)
SMALL_NNZ = 50_000  # auto_kappa: an MDP this small is uniformized at 16 eta
MAX_WORKING = 1e-3  # the loosest working budget of a first sweep
BUDGET_POWER = 0.5  # the gap allowed at time left t: epsilon (t / T) ** BUDGET_POWER (all of it at T)
EVAL_TAIL = 1e-12  # the Poisson mass evaluate_bounded may leave out (in total)


def check_within(T: float, what: str = "within") -> float:
    """``T`` as a time bound: a finite number > 0, else a one-line
    :class:`~gspnr_cli.errors.ParameterError` naming the parameter ``what``."""
    try:
        t = float(T)
    except (TypeError, ValueError):
        raise ParameterError("{} " + literal(f"{T!r}: not a number (a time bound > 0)"), what) from None
    if not (math.isfinite(t) and t > 0):
        raise ParameterError("{} " + literal(f"{T}: the time bound must be a finite number > 0"), what)
    return t


@dataclass(frozen=True, eq=False)
class Schedule:
    """A time-dependent deterministic decision rule: state ``s`` takes choice ``choice[i]``
    (a global choice index) for ``ptr[s] <= i < ptr[s + 1]`` while the time left is in
    ``(left[i], left[i + 1]]`` (the last segment: above ``left[i]``); ``left[ptr[s]]`` is 0.
    ``deadline``: the time bound it was solved for (the time left is ``deadline - t``)."""

    ptr: np.ndarray
    left: np.ndarray
    choice: np.ndarray
    deadline: float

    def at(self, time_left: float) -> np.ndarray:
        """Per state, the choice for ``time_left`` (at or below 0: the first segment's)."""
        n = len(self.ptr) - 1
        owner = np.repeat(np.arange(n), np.diff(self.ptr))
        idx = np.arange(len(self.left))
        ok = (self.left < time_left) | (idx == self.ptr[:-1][owner])
        return self.choice[np.maximum.reduceat(np.where(ok, idx, -1), self.ptr[:-1])]

    def breakpoints(self) -> np.ndarray:
        """Every time left (> 0) at which some state's choice changes, ascending."""
        first = np.zeros(len(self.left), dtype=bool)
        first[self.ptr[:-1][np.diff(self.ptr) > 0]] = True
        return np.unique(self.left[~first])

    @classmethod
    def from_segments(cls, ptr: np.ndarray, left: np.ndarray, choice: np.ndarray, base: np.ndarray,
                      deadline: float) -> "Schedule":
        """A schedule from the segments of some states (``ptr``, ``left``, ``choice``, as a
        policy file stores them) and ``base``, the choice of every state without segments."""
        counts = np.diff(ptr)
        none = counts == 0
        n = len(counts)
        own = np.repeat(np.arange(n), counts)
        state = np.concatenate([own, np.flatnonzero(none)])
        order = np.argsort(state, kind="stable")
        full = np.concatenate([[0], np.cumsum(np.maximum(counts, 1))]).astype(np.int64)
        return cls(full, np.concatenate([left, np.zeros(int(none.sum()))])[order],
                   np.concatenate([choice, base[none]])[order].astype(np.int64), float(deadline))

    @property
    def switches(self) -> int:
        """How many choice changes the schedule holds (segments past each state's first)."""
        return int(len(self.left) - (len(self.ptr) - 1))


@dataclass(frozen=True, eq=False)
class BoundedSolution(Solution):
    """A :class:`Solution` with its :class:`Schedule` (``choice`` is the choice for the whole
    time bound, the schedule's at time left ``T``)."""

    schedule: Schedule | None = None


def poisson_weights(lam: float, tail: float) -> tuple[np.ndarray, np.ndarray]:
    """``(p, psi)`` for ``N ~ Poisson(lam)``: ``p[k] = P(N = k)`` for ``k <= K`` and ``psi[k] =
    P(N >= k)`` for ``k <= K + 1``, with ``K`` the least such that ``P(N > K) <= tail``."""
    guess = stats.poisson.isf(tail, lam) if lam > 0 else 0.0
    if not np.isfinite(guess):  # a tail below what isf resolves: start past it
        guess = lam + 40.0 * math.sqrt(lam) + 40.0
    K = int(guess)
    while K > 0 and stats.poisson.sf(K - 1, lam) <= tail:
        K -= 1
    while stats.poisson.sf(K, lam) > tail:
        K += 1
    k = np.arange(K + 2)
    p = stats.poisson.pmf(k[:-1], lam)
    psi = np.concatenate([[1.0], stats.poisson.sf(k[:-1], lam)])
    return p, psi


class _Automaton:
    """The Markov automaton of an MDP with a target: Markovian rows, immediate levels."""

    def __init__(self, mdp: MDP, target: np.ndarray, describe: Callable[[int], str] | None = None,
                 rate: float | None = None):
        n = mdp.n_states
        self.n, self.mdp = n, mdp
        self.target = np.asarray(target, dtype=bool)
        cs = mdp.choice_state
        timed = np.zeros(n, dtype=bool)
        timed[cs[mdp.timed]] = True
        if (np.diff(mdp.row_start)[timed] != 1).any():
            raise AssertionError("bounded: a state mixes timed and immediate choices")
        self.markov = np.flatnonzero(timed & ~self.target)
        self.PM = mdp.P[mdp.row_start[self.markov]].tocsr()
        self.rate = mdp.eta if rate is None else float(rate)
        if self.rate != mdp.eta:  # uniformized again at a higher rate: more self-loop, same CTMC
            q = mdp.eta / self.rate
            self.PM = (q * self.PM + sp.csr_matrix(((1.0 - q) * np.ones(len(self.markov)),
                                                    (np.arange(len(self.markov)), self.markov)),
                                                   shape=self.PM.shape)).tocsr()
        imm = ~timed & ~self.target
        self.levels = _levels(mdp, imm, describe)

    def closure(self, v: np.ndarray, maximize: bool | None, prob: np.ndarray | None = None,
                keep: np.ndarray | None = None, choice: np.ndarray | None = None) -> None:
        """Fill ``v`` on the immediate states, level by level: the optimum over their choices
        (``maximize`` True/False; ``choice``, if given, gets the first best choice, or the
        ``keep`` choice when within 1e-12 of the best) or, with ``prob`` (per choice), the mix."""
        f = np.maximum if maximize else np.minimum
        for states, rows, P, rs in self.levels:
            q = P @ v
            if prob is not None:
                v[states] = np.add.reduceat(prob[rows] * q, rs)
                continue
            best = f.reduceat(q, rs)
            v[states] = best
            if choice is not None:
                tol = 1e-12 * (1.0 + np.abs(best))
                owner = np.repeat(np.arange(len(states)), np.diff(np.append(rs, len(rows))))
                good = np.abs(q - best[owner]) <= tol[owner]
                first = np.minimum.reduceat(np.where(good, np.arange(len(q)), len(q)), rs)
                pick = rows[first]
                if keep is not None:  # the choice kept where it is still among the best
                    kept = np.logical_or.reduceat(good & (rows == keep[states][owner]), rs)
                    pick = np.where(kept, keep[states], pick)
                choice[states] = pick

    def fixed_interval(self, w: np.ndarray, lam: float, tail: float, prob: np.ndarray, upper: bool) -> np.ndarray:
        """The value, ``lam`` expected jumps before ``w`` (values at the interval's end), of the
        fixed controller ``prob``: backward over the jump count, ``u_k = p_k w + P u_{k+1}`` on
        Markovian states, ``psi_k`` on the target. The tail past ``K`` jumps counts 0, or 1
        with ``upper``: a lower (upper) bound on the exact value, within ``tail``."""
        p, psi = poisson_weights(lam, tail)
        K = len(p) - 1
        u = np.full(self.n, psi[K + 1] if upper else 0.0)
        wm = w[self.markov]
        for k in range(K, -1, -1):
            x = np.empty(self.n)
            x[self.markov] = p[k] * wm + self.PM @ u
            x[self.target] = psi[k]
            self.closure(x, None, prob)
            u = x
        return u

    def clairvoyant(self, w: np.ndarray, lam: float, tail: float, maximize: bool) -> np.ndarray:
        """``sum_n P(N = n) V_n`` with ``V_n`` the optimal value with exactly ``n`` jumps left in
        the interval (then ``w``): no time-dependent scheduler does better (maximizing) or
        worse (minimizing). The tail counts 1 (maximizing) or 0."""
        p, psi = poisson_weights(lam, tail)
        V = w.copy()
        V[self.target] = 1.0
        self.closure(V, maximize)
        acc = p[0] * V
        for k in range(1, len(p)):
            x = np.empty(self.n)
            x[self.markov] = self.PM @ V
            x[self.target] = 1.0
            self.closure(x, maximize)
            acc += p[k] * x
            V = x
        if maximize:
            acc += psi[len(p)]
        return acc


def _levels(mdp: MDP, imm: np.ndarray, describe: Callable[[int], str] | None):
    """The immediate states by level (level 0: every successor Markovian or target), each as
    ``(states, their choices, P of those choices, group starts)``; refused when immediate
    choices form a cycle."""
    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    e = imm[cs[coo.row]] & imm[coo.col]
    src, dst = cs[coo.row[e]], coo.col[e]
    n = mdp.n_states
    g = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n, n))
    _, label = connected_components(g, directed=True, connection="strong")
    cyclic = (np.bincount(label, minlength=n) > 1)[label] | (src == dst).any() & np.isin(np.arange(n), src[src == dst])
    if cyclic.any():
        s = int(np.flatnonzero(cyclic)[0])
        where = f"marking {describe(s)}" if describe else f"MDP state {s}"
        raise ParameterError("{}: immediate choices can return to " + literal(where) + " in zero time; "
                             "time-bounded reachability needs immediate choices without cycles", "within")
    level = np.zeros(n, dtype=np.int64)
    while True:  # longest path of immediate choices to a Markovian or target state (acyclic: ends)
        new = level.copy()
        np.maximum.at(new, src, level[dst] + 1)
        if np.array_equal(new, level):
            break
        level = new
    out = []
    for lv in range(int(level[imm].max(initial=-1)) + 1):
        states = np.flatnonzero(imm & (level == lv))
        starts, ends = mdp.row_start[states], mdp.row_start[states + 1]
        counts = ends - starts
        rows = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(counts.sum())
        rs = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        out.append((states, rows.astype(np.int64), mdp.P[rows].tocsr(), rs))
    return out


class _Switches:
    """The schedule as it is built, interval by interval (only the changes are kept)."""

    def __init__(self, n: int):
        self.state: list[np.ndarray] = []
        self.left: list[np.ndarray] = []
        self.choice: list[np.ndarray] = []
        self.current = np.full(n, -1, dtype=np.int64)

    def add(self, left: float, choice: np.ndarray) -> None:
        changed = np.flatnonzero(choice != self.current)
        self.state.append(changed)
        self.left.append(np.full(len(changed), left))
        self.choice.append(choice[changed])
        self.current = choice.copy()

    def schedule(self, deadline: float) -> Schedule:
        state = np.concatenate(self.state)
        order = np.argsort(state, kind="stable")  # within a state: by time left, as added
        counts = np.bincount(state, minlength=len(self.current))
        ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return Schedule(ptr, np.concatenate(self.left)[order], np.concatenate(self.choice)[order].astype(np.int64),
                        float(deadline))


def solve_bounded(mdp: MDP, target: np.ndarray, within: float, maximize: bool = True, epsilon: float = 1e-6,
                  describe: Callable[[int], str] | None = None,
                  progress: Callable[[int, float], None] | None = None,
                  kappa: float | None = None) -> BoundedSolution:
    """Optimal probability of reaching ``target`` within ``within`` time units, per state (the
    module docstring: a piecewise-constant time-positional schedule and a two-sided bound).

    The gap contracts as the time left grows (what is reached is reached under both bounds), so
    a sweep with a looser working budget often ends within ``epsilon``: sweeps are tried with
    budgets ``1000, 100, 10, 1`` times ``epsilon`` (those <= :data:`MAX_WORKING`), the first
    whose final gap is at most ``epsilon`` kept. ``kappa``: uniformize at ``kappa * eta``
    (default :func:`auto_kappa`)."""
    T = check_within(within)
    kappa = auto_kappa(mdp) if kappa is None else float(kappa)
    ma = _Automaton(mdp, target, describe, kappa * mdp.eta)
    work = [epsilon * f for f in (1000.0, 100.0, 10.0) if epsilon * f <= MAX_WORKING] + [epsilon]
    done = 0
    for budget in work:
        w_pol, w_opt, gap, sw, intervals = _sweep(ma, T, maximize, budget, epsilon, progress, done)
        done += intervals
        if gap <= epsilon:
            break
    sched = sw.schedule(T)
    values = 0.5 * (w_pol + w_opt)
    values[ma.target] = 1.0
    return BoundedSolution(np.clip(values, 0.0, 1.0), sched.at(T), intervals, 0.5 * gap, "probability", "unif+",
                           maximize, {"epsilon": epsilon, "within": T, "switches": sched.switches,
                                      "policy_value": float(w_pol[0]), "optimum_bound": float(w_opt[0]),
                                      "sweeps": work.index(budget) + 1, "kappa": kappa},
                           converged=gap <= epsilon, schedule=sched)


def auto_kappa(mdp: MDP) -> float:
    """The uniformization factor of :func:`solve_bounded`: on small MDPs an interval's cost is
    mostly fixed overhead, so fewer, longer intervals (16: a jump a sixteenth of a step) pay; on
    large ones (past :data:`SMALL_NNZ` non-zeros) each jump's sparse product dominates (1)."""
    return 16.0 if mdp.P.nnz <= SMALL_NNZ else 1.0


def _sweep(ma: _Automaton, T: float, maximize: bool, budget: float, epsilon: float,
           progress: Callable[[int, float], None] | None, done: int):
    """One backward sweep over the time left ``0 .. T`` with the working ``budget`` (the module
    docstring); returns ``(pol, opt, gap, switches, intervals)``."""
    mdp, eta, n = ma.mdp, ma.rate, ma.n
    w_pol = np.zeros(n)
    w_pol[ma.target] = 1.0
    w_opt = w_pol.copy()
    choice = mdp.row_start[:-1].astype(np.int64).copy()
    prob = np.zeros(mdp.n_choices)
    sw = _Switches(n)
    t, d, intervals, gap0 = 0.0, min(T, START_STEP / eta), 0, 0.0
    d_min = MIN_STEP / eta
    sign = 1.0 if maximize else -1.0
    while t < T * (1 - 1e-15):
        d = min(d, T - t)
        tail = 1e-3 * epsilon * d / T  # the Poisson tails: a small part of the final guarantee
        opt = ma.clairvoyant(w_opt, eta * d, tail, maximize)
        v = 0.5 * (w_pol + opt)  # about the values at the interval's middle: greedy for them
        ma.closure(v, maximize, keep=choice, choice=choice)
        prob[:] = 0.0
        prob[choice] = 1.0
        pol = ma.fixed_interval(w_pol, eta * d, tail, prob, upper=not maximize)
        gap = float(np.max(sign * (opt - pol)))
        if gap > budget * ((t + d) / T) ** BUDGET_POWER and d > d_min:  # over the budget of time left t + d
            d /= 2.0  # unif+'s refinement: a shorter interval, a finer schedule
            continue
        sw.add(t, choice)
        w_pol, w_opt, gap0 = pol, opt, gap
        t += d
        intervals += 1
        if progress is not None:
            progress(done + intervals, gap)
        if gap < 0.5 * budget * (t / T) ** BUDGET_POWER:
            d *= 2.0  # well within the budget: longer intervals
    return w_pol, w_opt, gap0, sw, intervals


def evaluate_bounded(mdp: MDP, target: np.ndarray, within: float, prob: np.ndarray,
                     schedule: Schedule | None = None, tail: float = EVAL_TAIL) -> tuple[np.ndarray, float]:
    """Per state, the probability of reaching ``target`` within ``within`` under a fixed
    controller: the stationary ``prob`` (per choice), or the time-dependent ``schedule`` (its
    time left: ``schedule.deadline - t``). Returns ``(values, bound)``: the values (Poisson
    tails dropped) are within ``bound`` (at most ``tail``) below the exact ones."""
    T = check_within(within)
    ma = _Automaton(mdp, target)
    cuts = [0.0, T]
    if schedule is not None:  # time left of the schedule at elapsed time t: deadline - t
        shift = schedule.deadline - T
        b = schedule.breakpoints() - shift
        cuts = np.unique(np.concatenate([[0.0, T], b[(b > 0) & (b < T)]])).tolist()
    v = np.zeros(mdp.n_states)
    v[ma.target] = 1.0
    k = max(len(cuts) - 1, 1)
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        p = prob
        if schedule is not None:
            p = np.zeros(mdp.n_choices)
            p[schedule.at(0.5 * (lo + hi) + schedule.deadline - T)] = 1.0
        v = ma.fixed_interval(v, mdp.eta * (hi - lo), tail / k, p, upper=False)
    return np.clip(v, 0.0, 1.0), tail
