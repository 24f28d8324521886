"""Reachability objectives: the probability of reaching a target, and the expected time or
reward until it is reached (``solve --until PRED``, docs/objectives.md).

The target is a set of MDP states (the markings where a predicate holds, and their wait
copies). Every objective is solved on the *goal MDP*: the MDP with the target states (and the
states whose value is already known, 0 or infinite) made absorbing by one ``STAY`` choice of
probability 1 and reward 0 (:func:`absorbing_mdp`). As Storm does, graph precomputations come
first (:func:`reach_sets`): the states where the optimal probability is 0 or 1, decided on the
graph of the MDP alone, then

- probability (``Pmax/Pmin=? [F goal]``): the expected total of the reward ``P[c, target]``
  (entering the target) on the goal MDP where the probability-0 states are absorbing;
- time (``Tmin/Tmax=? [F goal]``) and total (``Rmin/Rmax=? [F goal]``): the expected total of the
  choices' durations or rewards until the target, defined (finite) where the target is reached
  with probability 1: under some policy when minimizing (``Pmax = 1``), under every policy when
  maximizing (``Pmin = 1``); infinite elsewhere. ``solve`` refuses an initial marking whose
  value is infinite, naming a marking from which the target can be missed forever.

Each total is solved exactly (:func:`solve_absorbing`): the end components of zero-reward choices
are collapsed (they must be left: staying never reaches the target), the quotient is solved
by policy iteration with sparse LU solves from a proper policy (an attractor to the
absorbing states), and the quotient policy is expanded back by attractors inside the end
components. Policy iteration ends at an optimal policy; ``bound`` is the residual of the
optimality equations after the last exact solve, as for ``total`` (:func:`~gspnr_cli.planning.total.solve_total`).
End components whose internal choices earn reward of the sign that pays (positive when
maximizing, negative when minimizing) make the optimum unbounded: refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli import jit
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning import graphs
from gspnr_cli.planning.bellman import unsigned
from gspnr_cli.planning.mdp import MDP, STAY, maximal_end_components
from gspnr_cli.planning.options import GOAL_OBJECTIVES
from gspnr_cli.planning.linear import LinearSystem
from gspnr_cli.planning.quotient import expand, pi_transient, quotient
from gspnr_cli.planning.solution import Solution

__all__ = ["GOAL_OBJECTIVES", "target_states", "absorbing_mdp", "reach_sets", "ReachSets",
           "solve_probability", "solve_until", "solve_goal", "solve_absorbing", "chain_values"]



def target_states(markings: np.ndarray, mdp: MDP, holds: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Per MDP state, whether its marking satisfies ``holds`` (a vectorized predicate over
    ``markings``, the state space's array): wait copies share their marking's verdict."""
    return np.asarray(holds(markings), dtype=bool)[mdp.marking]


# --- the goal MDP ----------------------------------------------------------------------------------

def absorbing_mdp(mdp: MDP, absorbing: np.ndarray, keep: np.ndarray | None = None,
                  reward: np.ndarray | None = None) -> tuple[MDP, np.ndarray]:
    """``mdp`` with the ``absorbing`` states (a mask) given one ``STAY`` choice (probability 1 to
    itself, reward 0, no time) instead of theirs, and the other states only their ``keep``
    choices (default: all); ``reward`` per original choice (default: ``mdp.reward``).

    Returns ``(goal_mdp, origin)``: ``origin[c]`` is the original choice of the goal MDP's
    choice ``c`` (-1 for the added ``STAY`` choices). States keep their indices.
    """
    n = mdp.n_states
    cs = mdp.choice_state
    absorbing = np.asarray(absorbing, dtype=bool)
    live = ~absorbing[cs] if keep is None else (~absorbing[cs] & keep)
    kept = np.flatnonzero(live)
    ab = np.flatnonzero(absorbing)
    owner = np.concatenate([cs[kept], ab])
    origin = np.concatenate([kept, np.full(len(ab), -1, dtype=kept.dtype)])
    order = np.argsort(owner, kind="stable")
    owner, origin = owner[order], origin[order]
    counts = np.bincount(owner, minlength=n)
    if (counts == 0).any():
        s = int(np.flatnonzero(counts == 0)[0])
        raise AssertionError(f"absorbing_mdp: state {s} keeps no choice")
    loops = sp.csr_matrix((np.ones(len(ab)), (np.arange(len(ab)), ab)), shape=(len(ab), n))
    P = sp.vstack([mdp.P[kept], loops], format="csr")[order]
    P.sort_indices()
    row_start = np.concatenate([[0], np.cumsum(counts)]).astype(mdp.row_start.dtype)
    base = mdp.reward if reward is None else np.asarray(reward, dtype=np.float64)
    has = origin >= 0
    r = np.where(has, base[np.where(has, origin, 0)], 0.0)
    timed = np.where(has, mdp.timed[np.where(has, origin, 0)], False)
    code = np.where(has, mdp.code[np.where(has, origin, 0)], STAY).astype(mdp.code.dtype)
    goal = MDP(P=P, row_start=row_start, reward=r, timed=timed, code=code, state_kind=mdp.state_kind,
               marking=mdp.marking, eta=mdp.eta, n_markings=mdp.n_markings)
    return goal, origin


# --- graph precomputations -------------------------------------------------------------------------

@jit.kernel
def _forall_closure(rev_ptr, rev_choice, choice_state, pending, hit, seen, queue, n_queue):
    """Extend ``seen`` (the ``queue[:n_queue]`` states) by every state all of whose
    ``pending[s]`` choices have an entry into a seen state, breadth-first."""
    head = 0
    while head < n_queue:
        d = queue[head]
        head += 1
        for e in range(rev_ptr[d], rev_ptr[d + 1]):
            c = rev_choice[e]
            if not hit[c]:
                hit[c] = True
                s = choice_state[c]
                if not seen[s]:
                    pending[s] -= 1
                    if pending[s] == 0:
                        seen[s] = True
                        queue[n_queue] = s
                        n_queue += 1
    return n_queue


def _exists_reach(mdp: MDP, keep: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """States with a path of ``keep`` choices (a mask) to a ``seeds`` state (seeds included)."""
    n = mdp.n_states
    rev_ptr, rev_choice = graphs.reverse_entries(mdp.P.indptr, mdp.P.indices, keep, n)
    seen = np.asarray(seeds, dtype=bool).copy()
    queue = np.empty(n, dtype=graphs.index_dtype(n))
    start = np.flatnonzero(seen)
    queue[:len(start)] = start
    cs = graphs.choice_states(mdp.row_start)
    graphs._backward_closure.for_work(4.0 * len(rev_choice) + n)(rev_ptr, unsigned(rev_choice), unsigned(cs), seen,
                                                                queue, len(start))
    return seen


def _forall_reach(mdp: MDP, seeds: np.ndarray) -> np.ndarray:
    """States from which every policy reaches a ``seeds`` state with positive probability."""
    n = mdp.n_states
    rev_ptr, rev_choice = graphs.reverse_entries(mdp.P.indptr, mdp.P.indices, np.ones(mdp.n_choices, dtype=bool), n)
    seen = np.asarray(seeds, dtype=bool).copy()
    queue = np.empty(n, dtype=graphs.index_dtype(n))
    start = np.flatnonzero(seen)
    queue[:len(start)] = start
    pending = np.diff(mdp.row_start).astype(np.int64)
    hit = np.zeros(mdp.n_choices, dtype=bool)
    cs = graphs.choice_states(mdp.row_start)
    _forall_closure.for_work(4.0 * len(rev_choice) + n)(rev_ptr, unsigned(rev_choice), unsigned(cs), pending, hit,
                                                       seen, queue, len(start))
    return seen


def _leaving(mdp: MDP, inside: np.ndarray) -> np.ndarray:
    """Per choice, whether it has an entry outside the ``inside`` states."""
    return (mdp.P @ (~inside).astype(np.float64)) > 0


@dataclass(frozen=True)
class ReachSets:
    """Per state of the goal MDP, the sets the graph decides (masks): ``max_pos`` (Pmax > 0),
    ``min_pos`` (Pmin > 0), ``max_one`` (Pmax = 1), ``min_one`` (Pmin = 1)."""

    max_pos: np.ndarray
    min_pos: np.ndarray
    max_one: np.ndarray
    min_one: np.ndarray


def reach_sets(goal: MDP, target: np.ndarray) -> ReachSets:
    """The qualitative reachability sets of ``target`` on a goal MDP whose target states are
    absorbing (Baier & Katoen, Principles of Model Checking, algorithms 45-47)."""
    every = np.ones(goal.n_choices, dtype=bool)
    max_pos = _exists_reach(goal, every, target)
    min_pos = _forall_reach(goal, target)
    cs = goal.choice_state
    u = max_pos.copy()
    while True:  # Pmax = 1: the greatest set that reaches the target while never leaving it
        inner = u[cs] & ~_leaving(goal, u)
        r = _exists_reach(goal, inner, target) & u
        if (r == u).all():
            break
        u = r
    min_one = ~_exists_reach(goal, every, ~min_pos)
    return ReachSets(max_pos, min_pos, u, min_one)


# --- totals on a goal MDP --------------------------------------------------------------------------

def solve_absorbing(goal: MDP, absorbing: np.ndarray, maximize: bool,
                    describe: Callable[[int], str] | None = None, solver: str = "auto") -> tuple[np.ndarray, np.ndarray, int, float]:
    """Optimal expected total reward until an ``absorbing`` state, from states where the
    absorbing states can be reached with probability 1 (every other state must be absorbing).

    Returns ``(values, choice, iterations, residual)`` per state of ``goal``. Zero-reward end
    components are collapsed without a way to stay, so every quotient policy that never
    reaches the absorbing states cycles through reward of the losing sign: from a proper start,
    policy iteration only meets proper policies (Bertsekas & Tsitsiklis' stochastic shortest
    paths).
    """
    cs = goal.choice_state
    _, internal_all = maximal_end_components(goal, None, cs)
    bad = internal_all & ((goal.reward > 0) if maximize else (goal.reward < 0))
    if bad.any():
        c = int(np.flatnonzero(bad)[0])
        where = _where(int(cs[c]), describe)
        raise GspnrError(f"the {'maximal' if maximize else 'minimal'} reward until the target is unbounded: the "
                         f"robots can cycle forever, away from the target, through an end component at {where} "
                         f"that earns reward of that sign")
    mec, internal = maximal_end_components(goal, goal.reward == 0, cs)
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    if (mec[absorbing] < 0).any():
        raise AssertionError("solve_absorbing: an absorbing state outside every end component")
    stay = np.zeros(k, dtype=bool)
    stay[mec[absorbing]] = True
    Q, row_start, reward, origin, node = quotient(goal, mec, internal, goal.reward, np.zeros(k), stay)
    n_nodes = len(row_start) - 1
    start = np.full(n_nodes, -1, dtype=np.int64)
    end = np.zeros(n_nodes, dtype=bool)
    end[node[absorbing]] = True
    stays = np.flatnonzero(origin < 0)
    start[np.searchsorted(row_start, stays, side="right") - 1] = stays
    Q.sort_indices()
    graphs.attractor(Q.indptr, Q.indices, graphs.choice_states(row_start), n_nodes,
                     np.ones(len(origin), dtype=bool), end, start)
    if (start < 0).any():
        raise AssertionError("solve_absorbing: a state that cannot reach the absorbing states")
    v, qchoice, it, residual = _policy_iteration(Q, row_start, reward, maximize, start, solver)
    choice = expand(goal, mec, internal, node, origin, qchoice, None)
    return v[node], choice, it, residual


def _policy_iteration(Q: sp.csr_matrix, row_start: np.ndarray, reward: np.ndarray, maximize: bool,
                      start: np.ndarray, solver: str = "auto", max_iterations: int = 10_000):
    """:func:`~gspnr_cli.planning.quotient.pi_transient` with each policy's values by one
    :class:`LinearSystem` (sparse LU up to its size limit, checked BiCGSTAB above)."""
    def values(Qpi: sp.csr_matrix, r: np.ndarray) -> np.ndarray:
        A = sp.identity(Qpi.shape[0], format="csr") - Qpi
        return LinearSystem(A, solver, {}, what="policy values").solve(r)

    return pi_transient(Q, row_start, reward, maximize, start, max_iterations, values)


def _to_original(mdp: MDP, origin: np.ndarray, gchoice: np.ndarray) -> np.ndarray:
    """Goal-MDP choices as choices of ``mdp`` (an added ``STAY``: the state's first choice)."""
    picked = origin[gchoice]
    return np.where(picked >= 0, picked, mdp.row_start[:-1]).astype(np.int64)


def _first_inside(mdp: MDP, inside: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Per state, its first choice whose successors are all ``inside`` (else ``fallback``)."""
    ok = ~_leaving(mdp, inside)
    first = np.minimum.reduceat(np.where(ok, np.arange(mdp.n_choices), mdp.n_choices), mdp.row_start[:-1])
    return np.where(first < mdp.n_choices, first, fallback).astype(np.int64)


def solve_probability(mdp: MDP, target: np.ndarray, maximize: bool = True, epsilon: float = 1e-6,
                      describe: Callable[[int], str] | None = None) -> Solution:
    """Optimal probability of ever reaching ``target`` (``Pmax/Pmin=? [F goal]``), per state.

    A minimizing policy, where the probability is 0, keeps to the states of probability 0;
    a maximizing one, where it is 0, takes the first choice (nothing helps).
    """
    target = np.asarray(target, dtype=bool)
    g0, _ = absorbing_mdp(mdp, target)
    sets = reach_sets(g0, target)
    pos = sets.max_pos if maximize else sets.min_pos
    one = sets.max_one if maximize else sets.min_one
    absorbing = target | ~pos
    enter = np.asarray(mdp.P[:, np.flatnonzero(target)].sum(axis=1)).ravel()
    goal, origin = absorbing_mdp(mdp, absorbing, None, enter)
    values, gchoice, it, residual = solve_absorbing(goal, absorbing, maximize, describe)
    values = np.clip(values, 0.0, 1.0)
    values[~pos] = 0.0
    values[one] = 1.0
    choice = _to_original(mdp, origin, gchoice)
    if not maximize:
        zero = ~pos & ~target
        choice[zero] = _first_inside(mdp, ~pos, choice)[zero]
    return Solution(values, choice, it, residual, "probability", "policy-iteration", maximize,
                    {"epsilon": epsilon})


def solve_until(mdp: MDP, target: np.ndarray, reward: np.ndarray | None = None, maximize: bool = False,
                epsilon: float = 1e-6, objective: str = "total",
                describe: Callable[[int], str] | None = None) -> Solution:
    """Optimal expected total of ``reward`` (per choice; default ``mdp.reward``) until ``target``
    (``Rmin/Rmax=? [F goal]``): infinite where the target is not reached with probability 1 under
    some policy (minimizing) or under every policy (maximizing).

    Raises :class:`GspnrError` when the initial state's value is infinite, naming a marking
    from which the robots (minimizing) or a policy (maximizing) miss the target forever.
    """
    target = np.asarray(target, dtype=bool)
    g0, _ = absorbing_mdp(mdp, target)
    sets = reach_sets(g0, target)
    finite = sets.min_one if maximize else sets.max_one
    if not finite[0]:
        raise ParameterError(*_infinite_message(g0, sets, maximize, objective, describe))
    absorbing = target | ~finite
    keep = ~_leaving(mdp, finite)
    goal, origin = absorbing_mdp(mdp, absorbing, keep, reward)
    values, gchoice, it, residual = solve_absorbing(goal, absorbing, maximize, describe)
    values[~finite] = np.inf
    values[target] = 0.0
    return Solution(values, _to_original(mdp, origin, gchoice), it, residual, objective, "policy-iteration",
                    maximize, {"epsilon": epsilon})


def _infinite_message(g0: MDP, sets: ReachSets, maximize: bool, objective: str,
                      describe: Callable[[int], str] | None) -> tuple[str, ...]:
    """Why the value at the initial marking is infinite, naming a marking it shows at: a
    :class:`~gspnr_cli.errors.ParameterError` template and the parameters it names."""
    from scipy.sparse.csgraph import breadth_first_order

    reach = breadth_first_order(_state_graph(g0), 0, return_predecessors=False)
    bad = ~sets.min_pos if maximize else ~sets.max_pos
    hits = np.sort(reach[bad[reach]])
    s = int(hits[0]) if len(hits) else 0
    where = _where(s, describe)
    what = "time" if objective == "time" else "reward"
    if maximize:
        return (literal(f"the maximal expected {what} until the target is infinite: some policy misses the "
                        f"target forever (from {where} it can avoid it with probability 1)")
                + "; use {} or {} probability {}", "minimize", "objective", "minimize")
    how = "can never reach it" if len(hits) else "reach it with probability < 1 under every policy"
    return (literal(f"the expected {what} until the target is infinite: the target is not reached with "
                    f"probability 1 under any policy (from {where} the robots {how})")
            + "; use {} probability", "objective")


def _where(s: int, describe: Callable[[int], str] | None) -> str:
    return f"marking {describe(s)}" if describe else f"MDP state {s}"


def _state_graph(mdp: MDP) -> sp.csr_matrix:
    """State-to-state adjacency of an MDP (an edge where some choice has an entry)."""
    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    return sp.csr_matrix((np.ones(len(coo.row)), (cs[coo.row], coo.col)), shape=(mdp.n_states, mdp.n_states))


def solve_goal(mdp: MDP, target: np.ndarray, objective: str, maximize: bool, epsilon: float = 1e-6,
               describe: Callable[[int], str] | None = None) -> Solution:
    """Dispatch on ``objective`` (:data:`GOAL_OBJECTIVES`): probability, time (the choices'
    durations, ``tau`` per timed step) or total (``mdp.reward``) until ``target``."""
    if objective == "probability":
        return solve_probability(mdp, target, maximize, epsilon, describe)
    if objective == "time":
        return solve_until(mdp, target, mdp.duration, maximize, epsilon, "time", describe)
    if objective == "total":
        return solve_until(mdp, target, mdp.reward, maximize, epsilon, "total", describe)
    raise ParameterError("unknown objective with {} " + literal(f"'{objective}' (use {', '.join(GOAL_OBJECTIVES)})"),
                         "until")


# --- a fixed controller's values -------------------------------------------------------------------

def chain_values(P: sp.csr_matrix, target: np.ndarray, objective: str, reward: np.ndarray | None = None,
                 solver: str = "auto", stats: dict | None = None) -> np.ndarray:
    """Per state of a Markov chain ``P`` (states x states, a controller's chain), the exact
    probability of reaching ``target``, or the expected total of ``reward`` per step (the
    step's duration for ``time``) until it, infinite where the target is missed with positive
    probability. The target's own value: 1 (probability) or 0. Graph first (which states
    reach the target, which reach it surely), then one sparse linear system on the rest
    (:class:`~gspnr_cli.planning.linear.LinearSystem`)."""
    stats = {} if stats is None else stats
    target = np.asarray(target, dtype=bool)
    P = sp.csr_matrix(P)
    P.sort_indices()
    keep = ~target  # target rows dropped: paths stop there
    reach = _can_reach_kept(P, keep, target)
    values = np.where(target, 1.0 if objective == "probability" else 0.0, 0.0 if objective == "probability" else np.inf)
    sure = ~_can_reach_kept(P, keep, ~reach)  # no path, before the target, to a state that misses it
    if objective == "probability":
        Q = np.flatnonzero(reach & ~sure)
        if len(Q):
            A = sp.identity(len(Q), format="csr") - P[Q][:, Q]
            b = np.asarray(P[Q][:, np.flatnonzero(sure)].sum(axis=1)).ravel()
            values[Q] = np.clip(LinearSystem(A, solver, stats, what="reach probability").solve(b), 0.0, 1.0)
        values[sure] = 1.0
        return values
    F = np.flatnonzero(sure & ~target)
    if len(F):
        A = sp.identity(len(F), format="csr") - P[F][:, F]
        values[F] = LinearSystem(A, solver, stats, what=f"{objective} until the target").solve(reward[F])
    return values


def _can_reach_kept(P: sp.csr_matrix, keep: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """States with a path to ``seeds`` through the rows of ``keep`` states only."""
    n = P.shape[0]
    rev_ptr, rev_choice = graphs.reverse_entries(P.indptr, P.indices, keep, n)
    seen = np.asarray(seeds, dtype=bool).copy()
    queue = np.empty(n, dtype=graphs.index_dtype(n))
    start = np.flatnonzero(seen)
    queue[:len(start)] = start
    cs = np.arange(n, dtype=graphs.index_dtype(n))
    graphs._backward_closure.for_work(4.0 * len(rev_choice) + n)(rev_ptr, unsigned(rev_choice), unsigned(cs), seen,
                                                                queue, len(start))
    return seen
