"""Discounted reward: optimal policies by Gauss-Seidel value iteration with sound bounds, or
policy iteration; the exact value of a fixed policy."""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.bellman import (gauss_seidel, gs_compiles, largest_row_sum, largest_row_sum_numpy, self_loops,
                                        self_loops_numpy, unsigned)
from gspnr_cli.planning.folding import fold_deterministic
from gspnr_cli.planning.linear import LinearSystem
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.options import METHODS, check_gamma
from gspnr_cli.planning.solution import Solution, best_values, greedy, policy_matrix, q_values

__all__ = ["evaluate_discounted", "solve_discounted"]


def evaluate_discounted(mdp: MDP, choice: np.ndarray, gamma: float, solver: str = "auto") -> np.ndarray:
    """Discounted values of a fixed policy: the solution of ``(I - gamma P_pi) v = r_pi``.

    Solved by :class:`~gspnr_cli.planning.linear.LinearSystem` (sparse LU up to its
    ``DIRECT_MAX_STATES`` unknowns, a Krylov method with normwise backward error <= 1e-10
    above). Since ``|(I - gamma P_pi)^-1|_inf <= 1 / (1 - gamma)``, the values' error is at most
    ``(1 + gamma) / (1 - gamma)`` times that backward error, relative to ``|v|_inf + |r|_inf``."""
    Ppi, rpi = policy_matrix(mdp, choice)
    A = sp.identity(mdp.n_states, format="csr") - gamma * Ppi
    return LinearSystem(A, solver, {}, what="policy values").solve(rpi)


def solve_discounted(mdp: MDP, gamma: float = 0.99, epsilon: float = 1e-6, maximize: bool = True,
                     method: str = "value-iteration", max_iterations: int = 10_000_000,
                     progress: Callable[[int, float], None] | None = None) -> Solution:
    """Optimal discounted values; ``bound`` <= ``epsilon`` is guaranteed on return.

    Value iteration runs Gauss-Seidel sweeps of ``T'``, the Bellman operator ``T`` (``(T v)_s =
    opt_c Q_c``, ``Q_c = r_c + gamma P_c v``) with self-loops solved out (uniformization gives
    tangible states a large self-loop probability ``d_c = P_cs``): ``Q'_c = (r_c + gamma
    sum_{j != s} P_cj v_j) / (1 - gamma d_c)``. ``V*`` is a fixed point of ``T'``: for the
    optimal ``c``, ``V*_s = r_c + gamma d_c V*_s + ...`` rearranges to ``V*_s = Q'_c(V*)``, and
    for every other ``c``, ``V*_s >= Q_c(V*)`` rearranges (``1 - gamma d_c > 0``) to ``V*_s >=
    Q'_c(V*)``; likewise ``V_pi`` is the fixed point of ``T'_pi`` for a fixed policy ``pi``.
    Each row ``A_c`` of ``T'``'s matrix is non-negative with row sum at most ``b`` (measured;
    ``b <= gamma (1 - d_c) / (1 - gamma d_c) <= gamma < 1``).

    A Gauss-Seidel sweep ``G`` updates the states one by one in place (last to first: the
    breadth-first numbering puts most successors after their predecessors, so most reads see
    this sweep's values). ``G`` is monotone, and for a constant ``c >= 0`` every state's
    update moves by at most ``b c`` (its inputs moved by ``c`` or, updated before it, by at
    most ``b c``): ``G(v + c) <= G v + b c``; and ``G(v + c) >= G v + b c`` for ``c < 0``. With
    ``D = v_k - v_{k-1}`` over one sweep, ``m = min D``, ``M = max D``, induction gives
    ``v_{k+j+1} - v_{k+j} <= b^j M`` (and ``>= b^j m`` when ``m < 0``, ``>= 0`` when ``m >=
    0``, as ``G`` is monotone), so with ``f = b / (1 - b)``, for ``V*`` and for the policy
    ``pi`` of the sweep's greedy choices (``G_pi v = G v``, and ``G_pi`` has the same
    properties with fixed point ``V_pi``):

        L = v_k + min(m, 0) f  <=  V*, V_pi  <=  U = v_k + max(M, 0) f

    (for ``V_pi`` only the side towards the optimum is needed). Iteration stops when ``width =
    max(U - L) <= epsilon``; the values returned are ``(L + U) / 2``, within ``width / 2`` of
    ``V*``, and the policy is within ``width`` of ``V*``; ``bound = width``. The plain rule
    ``2 gamma r / (1 - gamma) <= epsilon``, ``r = max |D|``, implies ``width <= epsilon``. A
    relative margin of 1e-12 on ``f`` covers the rounding of the bounds.

    Compared with Jacobi sweeps of ``T`` with McQueen's two-sided bounds (the previous
    method), this needs 2-5x fewer sweeps on every model family of ``bench/families.py`` and
    within 4% as many on the one where McQueen's bounds shine (the stress family), so no race
    between operators is run. Each sweep is one fused loop over the MDP's CSR arrays
    (:func:`~gspnr_cli.planning.bellman.gauss_seidel_sweeps`; compiled for large models; for
    models too small to pay numba's start, the same sweep by numpy, one pass per dependency
    level: :class:`~gspnr_cli.planning.bellman.Wavefront`, the same bits).
    Deterministic immediate states (one choice, one successor) are first folded into their
    predecessors with their discount (:func:`~gspnr_cli.planning.folding.fold_deterministic`),
    which makes each sweep cheaper where they are many (FMS-like nets, parallel rings) and
    changes no value; the matrix is copied only then.

    Policy iteration evaluates each policy exactly (sparse LU) until it is stable.
    """
    check_gamma(gamma)
    if method == "policy-iteration":
        return _pi_discounted(mdp, gamma, epsilon, maximize, max_iterations, progress)
    if method != "value-iteration":
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    params = {"gamma": gamma, "epsilon": epsilon}
    n = mdp.n_states
    if n == 0:
        return Solution(np.zeros(0), np.zeros(0, dtype=np.int64), 0, 0.0, "discounted", "value-iteration",
                        maximize, params)
    values, choice, width, it = _vi_discounted(mdp, gamma, epsilon, maximize, max_iterations, progress)
    return Solution(values, choice, it, width, "discounted", "value-iteration", maximize, params,
                    converged=bool(width <= epsilon))


def _vi_discounted(mdp: MDP, gamma: float, epsilon: float, maximize: bool, max_iterations: int,
                   progress) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Value iteration on the MDP with its deterministic immediate states folded away
    (:func:`~gspnr_cli.planning.folding.fold_deterministic`), then their values recovered:
    ``(values, choice, width, sweeps)``. Folding changes no value: a folded state's value is
    ``R + G v[t]`` exactly, and its error is ``G <= gamma`` times that of ``t``, so the bound
    holds for every state."""
    fold = fold_deterministic(mdp, gamma)
    if fold is None:
        return _gauss_seidel(mdp.P, mdp.row_start, mdp.reward, gamma, epsilon, maximize, max_iterations, progress)
    values_k, choice_k, width, it = _gauss_seidel(fold.P, fold.row_start, fold.reward, gamma, epsilon, maximize,
                                                  max_iterations, progress)
    values = fold.values(values_k)
    choice = mdp.row_start[:-1].astype(np.int64)  # a folded state's only choice
    choice[fold.keep] = fold.rows[choice_k]
    return values, choice, width, it


def _gauss_seidel(P: sp.csr_matrix, row_start: np.ndarray, reward: np.ndarray, gamma: float, epsilon: float,
                  maximize: bool, max_iterations: int, progress) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Gauss-Seidel value iteration on ``T'`` with sound bounds (see :func:`solve_discounted`)
    for ``v = opt(reward + gamma P v)`` (rows of ``P`` sum to at most 1): ``(values, choice per
    state, width, sweeps)``. The sweeps run compiled, by numpy level by level
    (:class:`~gspnr_cli.planning.bellman.Wavefront`) or as the plain loop, whichever
    :func:`~gspnr_cli.planning.bellman.pick` expects to cost least: the same bits either way."""
    n = len(row_start) - 1
    idx = (unsigned(P.indptr), unsigned(P.indices), P.data, unsigned(row_start))
    compiled = gs_compiles(idx)  # (known before the scale)
    d = np.empty(P.shape[0])
    (self_loops.compiled if compiled else self_loops_numpy)(*idx, d)
    loops = bool((d > 0).any())
    d *= gamma
    np.subtract(1.0, d, out=d)  # 1 - gamma d_c
    r = np.asarray(reward, dtype=np.float64) / d
    scale = np.divide(gamma, d, out=d)
    run, compiled = gauss_seidel(idx, scale, loops)
    b = (largest_row_sum.compiled if compiled else largest_row_sum_numpy)(*idx, scale, loops) if len(r) else 0.0
    if not b < 1.0:
        raise GspnrError(f"internal: discounted rows sum to {b:g} >= 1")
    f = b / (1.0 - b) * (1.0 + 1e-12)
    v, choice, out = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(3)
    it, width, lo, hi = 0, np.inf, 0.0, 0.0
    while it < max_iterations:
        run(r, maximize, v, choice, False, min(50, max_iterations - it), f, epsilon, out)
        it, lo, hi = it + int(out[0]), float(out[1]), float(out[2])
        width = hi - lo
        if width <= epsilon:
            break
        if progress is not None:
            progress(it, width)
    # one more sweep records its greedy choices; its width is at most b times the last one's
    run(r, maximize, v, choice, True, 1, f, epsilon, out)
    it, lo, hi = it + 1, float(out[1]), float(out[2])
    return v + 0.5 * (lo + hi), choice, hi - lo, it


def _pi_discounted(mdp: MDP, gamma: float, epsilon: float, maximize: bool, max_iterations: int,
                   progress) -> Solution:
    choice = mdp.row_start[:-1].astype(np.int64)  # first choice everywhere
    it, stable = 0, False
    while it < max_iterations:
        it += 1
        v = evaluate_discounted(mdp, choice, gamma)
        q = q_values(mdp, v, gamma)
        best = best_values(mdp, q, maximize)
        current = q[choice]
        improve = (best > current + 1e-12 * (1 + np.abs(current))) if maximize else \
            (best < current - 1e-12 * (1 + np.abs(current)))
        if progress is not None:
            progress(it, float(np.max(np.abs(best - current))) if len(v) else 0.0)
        if not improve.any():
            stable = True
            break
        new_choice = greedy(mdp, q, maximize)
        choice = np.where(improve, new_choice, choice)
    residual = float(np.max(np.abs(best_values(mdp, q_values(mdp, v, gamma), maximize) - v))) if len(v) else 0.0
    bound = gamma * residual / (1.0 - gamma)
    return Solution(v, choice, it, bound, "discounted", "policy-iteration", maximize,
                    {"gamma": gamma, "epsilon": epsilon}, converged=stable)
