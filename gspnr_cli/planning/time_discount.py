"""A discount in units of model time (``--discount-rate R`` or ``--half-life H``), exactly.

The value of a policy is its expected continuous-time discounted reward

    V(s) = E_s[ integral_0^inf e^{-R t} rho(t) dt  +  sum_k e^{-R t_k} r_k ]

with ``rho`` the place-reward rate of the marking at time ``t`` and ``r_k`` the reward of the
``k``-th firing at its time ``t_k``; a half-life ``H`` is the rate ``R = ln 2 / H`` (a reward
``H`` time units ahead counts half). In the uniformized MDP (docs/semantics.md section 5) a
timed step lasts ``tau ~ Exp(eta)``: ``E[e^{-R tau}] = eta / (eta + R) = gamma`` and
``E[integral_0^tau e^{-R t} dt] = 1 / (eta + R) = gamma / eta``. Its reward
``r_c = rho / eta + sum_t (rate_t / eta) r_t`` is earned over the step (place rewards) or at
its end (firings), so a timed choice is worth ``Q_c = gamma (r_c + P_c V)``: the per-step
discount is ``gamma = eta / (eta + R)``, and the step's own reward is discounted once too.
An immediate choice (an action, a random switch, the wait action of a vanishing marking) takes
no time: ``Q_c = r_c + P_c V``, undiscounted. ``--gamma`` instead discounts every step, timed
or immediate, by gamma, and counts each step's reward at its start.

Soundness. Immediate choices have discount 1, so the Bellman operator is no contraction by
itself. When no loop of immediate choices exists (every chain of zero-time steps ends after at
most ``K`` steps; :func:`zero_time_depth`, else refused), ``K + 1`` consecutive steps hold a
timed one, and ``T'`` (the Bellman operator with self-loops solved out, as in
:func:`~gspnr_cli.planning.solvers.solve_discounted`: ``Q'_c = (g_c r_c + g_c sum_{j != s}
P_cj v_j) / (1 - g_c P_cs)``) satisfies ``|T'^{K+1} u - T'^{K+1} w| <= b |u - w|``, ``b < 1``
the largest row sum of a timed row of ``T'`` (immediate rows have none above 1 and no self
loop). ``T'`` is non-expansive, so for any ``v`` with residual ``res = |T' v - v|_inf``:
``|v - V*| <= (K + 1) res / (1 - b)``, and the same for the value of the greedy policy of
``v``. Iteration (Gauss-Seidel sweeps, run as ``solve_discounted`` runs them: compiled, by
numpy or the loop, :func:`~gspnr_cli.planning.bellman.gauss_seidel`) stops when
twice that is <= epsilon; ``bound`` is ``2 (K + 1) res / (1 - b)`` (values within half of it).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning import graphs
from gspnr_cli.planning.bellman import (gauss_seidel, gs_compiles, largest_row_sum, largest_row_sum_numpy, self_loops,
                                        self_loops_numpy, unsigned)
from gspnr_cli.planning.linear import LinearSystem
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.options import time_discount_rate
from gspnr_cli.planning.solvers import Solution

__all__ = ["time_discount_rate", "step_gamma", "zero_time_depth", "solve_time_discounted", "evaluate_time_discounted"]


def step_gamma(eta: float, rate: float) -> float:
    """The discount of one uniformized timed step, ``eta / (eta + rate)``; refused when it
    rounds to 1 (a rate too small beside ``eta`` to discount anything in double precision).

    >>> step_gamma(1.0, 1.0)
    0.5
    """
    gamma = eta / (eta + rate)
    if not 0.0 < gamma < 1.0:
        raise ParameterError("{} " + f"{rate:g} is too small beside the uniformization rate eta = {eta:g}: "
                             "the discount per step rounds to 1", "discount_rate")
    return gamma


def zero_time_depth(P: sp.csr_matrix, row_start: np.ndarray, immediate: np.ndarray,
                    describe: Callable[[int], str] | None = None) -> int:
    """The most consecutive zero-time steps a path can take (rows of ``P`` grouped by state
    as in :class:`~gspnr_cli.planning.mdp.MDP`, ``immediate`` a mask of the zero-time rows).
    Refused (:class:`GspnrError`, naming a marking) when they can loop forever."""
    rows = np.flatnonzero(immediate)
    if not len(rows):
        return 0
    n = len(row_start) - 1
    cs = graphs.choice_states(row_start)
    owns = np.zeros(n, dtype=bool)
    owns[cs[rows]] = True
    level = graphs.topological_levels(P.indptr, P.indices, cs, n, rows, owns)
    if level is None:
        bad = _on_loop(P, cs, rows, owns)
        where = describe(bad) if describe is not None else f"state {bad}"
        raise ParameterError("a discount in time units needs every loop to take time, but from marking "
                             + literal(where) + " immediate choices can loop forever in zero time (never "
                             "discounted); use {}, a discount per step", "gamma")
    return int(level[owns].max()) + 1


def _on_loop(P: sp.csr_matrix, cs: np.ndarray, rows: np.ndarray, owns: np.ndarray) -> int:
    """A state on a loop of zero-time rows (the first left after removing, repeatedly, the
    states whose zero-time rows lead only out of the remaining ones)."""
    sub = P[rows]
    src = np.repeat(cs[rows], np.diff(sub.indptr))
    dst = sub.indices.astype(np.int64)
    alive = owns.copy()
    while True:
        inner = alive[src] & alive[dst]
        keep = np.zeros(len(alive), dtype=bool)
        keep[src[inner]] = True
        if (keep == alive).all():
            return int(np.flatnonzero(alive)[0])
        alive = keep


def _discounts(mdp: MDP, gamma: float) -> np.ndarray:
    """Per choice: ``gamma`` for a timed step, 1 for an immediate one."""
    return np.where(mdp.timed, gamma, 1.0)


def solve_time_discounted(mdp: MDP, rate: float, epsilon: float = 1e-6, maximize: bool = True,
                          method: str = "value-iteration", max_iterations: int = 10_000_000,
                          progress: Callable[[int, float], None] | None = None,
                          describe: Callable[[int], str] | None = None) -> Solution:
    """Optimal continuous-time discounted values for the rate ``rate`` (see the module
    docstring); ``bound <= epsilon`` is guaranteed when ``converged``."""
    gamma = step_gamma(mdp.eta, rate)
    depth = zero_time_depth(mdp.P, mdp.row_start, ~np.asarray(mdp.timed, dtype=bool), describe)
    params = {"gamma": gamma, "discount_rate": rate, "epsilon": epsilon, "zero_time_depth": depth}
    if mdp.n_states == 0:
        return Solution(np.zeros(0), np.zeros(0, dtype=np.int64), 0, 0.0, "discounted", method, maximize, params)
    g = _discounts(mdp, gamma)
    if method == "policy-iteration":
        values, choice, res, it, stable = _policy_iteration(mdp, g, maximize, max_iterations, progress)
        b = _timed_row_bound(mdp, g)[3]
        bound = 2.0 * (depth + 1) * res / (1.0 - b) * (1.0 + 1e-12)
        return Solution(values, choice, it, bound, "discounted", "policy-iteration", maximize, params, stable)
    values, choice, bound, it = _value_iteration(mdp, g, depth, epsilon, maximize, max_iterations, progress)
    return Solution(values, choice, it, bound, "discounted", "value-iteration", maximize, params,
                    converged=bool(bound <= epsilon))


def _timed_row_bound(mdp: MDP, g: np.ndarray) -> tuple[tuple, np.ndarray, np.ndarray, float, np.ndarray]:
    """``(idx, r', scale, b, d)`` of ``T'``: the MDP's CSR arrays ``idx`` (as the sweeps take
    them), per choice ``r'_c = g_c r_c / (1 - g_c d_c)`` and ``scale_c = g_c / (1 - g_c d_c)``
    (``d_c`` its self loop, ``d``), and ``b`` the largest row sum of a timed row (self loops
    left out), < 1. The one-pass helpers run compiled when the sweeps will
    (:func:`~gspnr_cli.planning.bellman.gs_compiles`), else by numpy: the same values."""
    P = mdp.P
    idx = (unsigned(P.indptr), unsigned(P.indices), P.data, unsigned(mdp.row_start))
    compiled = gs_compiles(idx)
    d = np.empty(P.shape[0])
    (self_loops.compiled if compiled else self_loops_numpy)(*idx, d)
    denom = 1.0 - g * d
    scale = g / denom
    r = g * np.asarray(mdp.reward, dtype=np.float64) / denom
    timed_scale = np.where(mdp.timed, scale, 0.0)
    b = float((largest_row_sum.compiled if compiled else largest_row_sum_numpy)(*idx, timed_scale, True)) \
        if len(r) else 0.0
    if not b < 1.0:
        raise GspnrError(f"internal: discounted timed rows sum to {b:g} >= 1")
    return idx, r, scale, b, d


def _backup(mdp: MDP, r: np.ndarray, scale: np.ndarray, d_v: np.ndarray, v: np.ndarray,
            maximize: bool) -> tuple[np.ndarray, np.ndarray]:
    """One Jacobi application of ``T'``: ``(T' v, greedy choice per state)``."""
    cs = mdp.choice_state
    q = r + scale * (mdp.P @ v - d_v * v[cs])
    starts = mdp.row_start[:-1]
    best = (np.maximum if maximize else np.minimum).reduceat(q, starts)
    hit = np.flatnonzero(q == best[cs])
    first = np.full(mdp.n_states, len(q), dtype=np.int64)
    np.minimum.at(first, cs[hit], hit)
    return best, first


def _value_iteration(mdp: MDP, g: np.ndarray, depth: int, epsilon: float, maximize: bool, max_iterations: int,
                     progress) -> tuple[np.ndarray, np.ndarray, float, int]:
    idx, r, scale, b, d = _timed_row_bound(mdp, g)
    factor = 2.0 * (depth + 1) / (1.0 - b) * (1.0 + 1e-12)
    sweep, _ = gauss_seidel(idx, scale, True)
    v, choice, out = np.zeros(mdp.n_states), np.zeros(mdp.n_states, dtype=np.int64), np.zeros(3)
    it, batch, bound = 0, 10, math.inf
    while True:
        new, choice = _backup(mdp, r, scale, d, v, maximize)
        bound = factor * float(np.max(np.abs(new - v), initial=0.0))
        if bound <= epsilon or it >= max_iterations:
            return v, choice, bound, it
        if progress is not None:
            progress(it, bound)
        n = min(batch, max_iterations - it)
        # epsilon -1: the kernel never stops early; the sound test is the residual above
        sweep(r, maximize, v, choice, False, n, 1.0, -1.0, out)
        it += int(out[0])
        batch = min(2 * batch, 100)


def _policy_iteration(mdp: MDP, g: np.ndarray, maximize: bool, max_iterations: int,
                      progress) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    """Howard's policy iteration on ``Q_c = g_c (r_c + P_c v)`` (timed) / ``r_c + P_c v``
    (immediate), each policy evaluated by sparse LU; ``(values, choice, residual of T', steps, stable)``."""
    n = mdp.n_states
    cs = mdp.choice_state
    rg = g * np.where(mdp.timed, mdp.reward, 0.0) + np.where(mdp.timed, 0.0, mdp.reward)
    choice = mdp.row_start[:-1].astype(np.int64)
    it, stable = 0, False
    v = np.zeros(n)
    while it < max_iterations:
        it += 1
        A = sp.identity(n, format="csr") - sp.diags(g[choice]) @ mdp.P[choice]
        v = LinearSystem(A, "auto", {}, what="policy values").solve(rg[choice])
        q = rg + g * (mdp.P @ v)
        best = (np.maximum if maximize else np.minimum).reduceat(q, mdp.row_start[:-1])
        current = q[choice]
        tol = 1e-12 * (1 + np.abs(current))
        improve = best > current + tol if maximize else best < current - tol
        if progress is not None:
            progress(it, float(np.max(np.abs(best - current), initial=0.0)))
        if not improve.any():
            stable = True
            break
        hit = np.flatnonzero(np.abs(q - best[cs]) <= 1e-12 * (1 + np.abs(best[cs])))
        first = np.full(n, len(q), dtype=np.int64)
        np.minimum.at(first, cs[hit], hit)
        choice = np.where(improve, first, choice)
    _, r, scale, _, d = _timed_row_bound(mdp, g)
    new, _ = _backup(mdp, r, scale, d, v, maximize)
    return v, choice, float(np.max(np.abs(new - v), initial=0.0)), it, stable


def evaluate_time_discounted(mdp: MDP, prob: np.ndarray, rate: float, solver: str = "auto",
                             stats: dict | None = None, progress=None,
                             describe: Callable[[int], str] | None = None) -> tuple[np.ndarray, float, float]:
    """The continuous-time discounted values of a randomized controller (``prob`` per choice):
    the solution of ``(I - M) v = r'`` with ``M = sum_c prob_c g_c P_c`` and ``r' = sum_c prob_c
    g_c r_c`` (``g_c``: ``gamma`` timed, 1 immediate). Returns ``(values, gamma, bound)``,
    ``bound`` a sound bound on the values' error from the residual: ``(K + 1) |res| / (1 -
    gamma)`` with ``K`` the chain's longest zero-time path."""
    gamma = step_gamma(mdp.eta, rate)
    cs = mdp.choice_state
    prob = np.asarray(prob, dtype=np.float64)
    g = _discounts(mdp, gamma)
    keep = np.flatnonzero(prob > 0)
    W = sp.csr_matrix((prob[keep] * g[keep], (cs[keep], keep)), shape=(mdp.n_states, mdp.n_choices))
    M = (W @ sp.csr_matrix(mdp.P)).tocsr()
    r = np.bincount(cs, weights=prob * g * mdp.reward, minlength=mdp.n_states)
    # a state with any zero-time mass is a zero-time state here (the MDP's states are all timed or all
    # immediate; this keeps the bound sound for any mix): K+1 steps then hold a step of row sum <= gamma
    zero = np.bincount(cs[keep], weights=(~mdp.timed[keep]).astype(float), minlength=mdp.n_states) > 0
    chain_rows = np.arange(mdp.n_states + 1)
    depth = zero_time_depth(M, chain_rows, zero, describe)
    v = LinearSystem(sp.identity(mdp.n_states, format="csr") - M, solver, stats if stats is not None else {},
                     progress, "values").solve(r)
    res = float(np.max(np.abs(r + M @ v - v), initial=0.0))
    return v, gamma, (depth + 1) * res / (1.0 - gamma)
