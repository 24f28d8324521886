"""Optimal policies of an :class:`~gspnr_cli.mdp.MDP`, with a bound on their distance to the optimum.

Every solver returns a :class:`Solution`: values per state, the chosen choice per state
(deterministic, stationary), iterations, and ``bound``, a sound bound on
``max_s |value(s) - optimum(s)|`` computed from the last Bellman residual (not the paper's
heuristic ``max |dV| < 0.01``). All Bellman steps are sparse matrix-vector products with
``reduceat`` over row groups: linear in the non-zeros.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from gspnr_cli.errors import GspnrError
from gspnr_cli.mdp import MDP

METHODS = ("value-iteration", "policy-iteration")


@dataclass(frozen=True, eq=False)
class Solution:
    values: np.ndarray  # per MDP state
    choice: np.ndarray  # per MDP state: index of the chosen row of P
    iterations: int
    bound: float
    objective: str
    method: str
    maximize: bool
    params: dict = field(default_factory=dict)


def _q(mdp: MDP, v: np.ndarray, gamma: float) -> np.ndarray:
    return mdp.reward + gamma * (mdp.P @ v)


def _best(mdp: MDP, q: np.ndarray, maximize: bool) -> np.ndarray:
    """Per state, the optimal value over its choices."""
    f = np.maximum if maximize else np.minimum
    return f.reduceat(q, mdp.row_start[:-1])


def greedy(mdp: MDP, q: np.ndarray, maximize: bool, tol: float = 0.0) -> np.ndarray:
    """Per state, the first choice whose value is within ``tol`` of the best (deterministic ties)."""
    best = _best(mdp, q, maximize)
    cs = mdp.choice_state
    good = q >= best[cs] - tol if maximize else q <= best[cs] + tol
    idx = np.where(good, np.arange(len(q)), len(q))
    return np.minimum.reduceat(idx, mdp.row_start[:-1])


def policy_matrix(mdp: MDP, choice: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Transition matrix (states x states) and reward vector of a deterministic policy."""
    return mdp.P[choice], mdp.reward[choice]


def evaluate_discounted(mdp: MDP, choice: np.ndarray, gamma: float) -> np.ndarray:
    """Exact discounted values of a fixed policy: solve (I - gamma P_pi) v = r_pi."""
    Ppi, rpi = policy_matrix(mdp, choice)
    A = sp.identity(mdp.n_states, format="csc") - gamma * Ppi.tocsc()
    return spla.spsolve(A, rpi)


def solve_discounted(mdp: MDP, gamma: float = 0.99, epsilon: float = 1e-6, maximize: bool = True,
                     method: str = "value-iteration", max_iterations: int = 10_000_000,
                     progress: Callable[[int, float], None] | None = None) -> Solution:
    """Optimal discounted values; ``bound`` <= ``epsilon`` is guaranteed on return.

    Value iteration stops when the residual ``r = ||V_k+1 - V_k||`` satisfies
    ``gamma r / (1 - gamma) <= epsilon``, which bounds both ``V_k+1`` and the greedy policy's
    value away from the optimum by ``epsilon`` (for the policy: 2 gamma r/(1-gamma) is used).
    Policy iteration evaluates each policy exactly (sparse LU) until it is stable.
    """
    if not 0.0 < gamma < 1.0:
        raise GspnrError(f"--gamma must be in (0, 1), got {gamma:g}")
    if method == "policy-iteration":
        return _pi_discounted(mdp, gamma, epsilon, maximize, max_iterations, progress)
    if method != "value-iteration":
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    v = np.zeros(mdp.n_states)
    threshold = epsilon * (1.0 - gamma) / (2.0 * gamma)
    it = 0
    residual = np.inf
    while it < max_iterations:
        it += 1
        new = _best(mdp, _q(mdp, v, gamma), maximize)
        residual = float(np.max(np.abs(new - v))) if len(v) else 0.0
        v = new
        if progress is not None and it % 50 == 0:
            progress(it, residual)
        if residual <= threshold:
            break
    choice = greedy(mdp, _q(mdp, v, gamma), maximize)
    bound = 2.0 * gamma * residual / (1.0 - gamma)
    return Solution(v, choice, it, bound, "discounted", "value-iteration", maximize,
                    {"gamma": gamma, "epsilon": epsilon})


def _pi_discounted(mdp: MDP, gamma: float, epsilon: float, maximize: bool, max_iterations: int,
                   progress) -> Solution:
    choice = mdp.row_start[:-1].copy()  # first choice everywhere
    it = 0
    while it < max_iterations:
        it += 1
        v = evaluate_discounted(mdp, choice, gamma)
        q = _q(mdp, v, gamma)
        best = _best(mdp, q, maximize)
        current = q[choice]
        improve = (best > current + 1e-12 * (1 + np.abs(current))) if maximize else \
            (best < current - 1e-12 * (1 + np.abs(current)))
        if progress is not None:
            progress(it, float(np.max(np.abs(best - current))) if len(v) else 0.0)
        if not improve.any():
            break
        new_choice = greedy(mdp, q, maximize)
        choice = np.where(improve, new_choice, choice)
    residual = float(np.max(np.abs(_best(mdp, _q(mdp, v, gamma), maximize) - v))) if len(v) else 0.0
    bound = gamma * residual / (1.0 - gamma)
    return Solution(v, choice, it, bound, "discounted", "policy-iteration", maximize,
                    {"gamma": gamma, "epsilon": epsilon})
