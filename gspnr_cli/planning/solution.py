"""What a solver returns, and the Bellman pieces every solver shares.

:class:`Solution`: values per state, the chosen choice per state (deterministic, stationary),
iterations, and ``bound``, a sound bound on ``max_s |value(s) - optimum(s)|``. ``q_values``,
``best_values`` and ``greedy`` evaluate and improve a policy with sparse products and
``reduceat`` over the MDP's row groups.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from gspnr_cli.planning.mdp import MDP

__all__ = ["Solution", "best_values", "greedy", "policy_matrix", "q_values"]


@dataclass(frozen=True, eq=False)
class Solution:
    """An optimal (or, when not ``converged``, the best found) policy and its values.

    What every solver returns: values per MDP state and the chosen choice per state (a
    deterministic, stationary policy), with ``bound``, a sound bound on ``max_s |value(s) -
    optimum(s)|`` computed from the last Bellman residual. :func:`gspnr_cli.solve` returns it
    as ``result.solution``.

    Attributes
    ----------
    values : ndarray
        Per MDP state, the value of the objective (state 0: the initial marking).
    choice : ndarray
        Per MDP state, the index of the chosen row of ``P``.
    iterations : int
        Sweeps (value iteration) or policy improvements (policy iteration) done.
    bound : float
        The sound error bound reached (value iteration: the width of the value bounds;
        policy iteration: the residual of the optimality equations).
    objective, method : str
        What was solved, and how.
    maximize : bool
        Whether the objective was maximized.
    params : dict
        The settings solved with (``gamma``, ``epsilon``, ...).
    converged : bool
        True when the stopping criterion was met (``bound <= epsilon``, or a stable policy);
        False when the solver stopped at its iteration limit first.
    status : str
        ``"converged"`` or ``"iteration limit"`` (from ``converged``).

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net
    >>> from gspnr_cli.planning.solvers import solve_discounted
    >>> mdp = build_mdp(explore(load_net("models/navigation.yaml")))
    >>> sol = solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
    >>> sol.status, sol.bound <= 1e-6, sol.params
    ('converged', True, {'gamma': 0.99, 'epsilon': 1e-06})
    >>> int(sol.choice[0]) in range(mdp.row_start[0], mdp.row_start[1])  # a choice of state 0
    True
    >>> cut = solve_discounted(mdp, gamma=0.99, epsilon=1e-6, max_iterations=5)
    >>> cut.converged, cut.status, cut.bound > 1e-6
    (False, 'iteration limit', True)
    """

    values: np.ndarray
    choice: np.ndarray
    iterations: int
    bound: float
    objective: str
    method: str
    maximize: bool
    params: dict = field(default_factory=dict)
    converged: bool = True

    @property
    def status(self) -> str:
        """``"converged"`` or ``"iteration limit"``."""
        return "converged" if self.converged else "iteration limit"


def q_values(mdp: MDP, v: np.ndarray, gamma: float) -> np.ndarray:
    return mdp.reward + gamma * (mdp.P @ v)


def best_values(mdp: MDP, q: np.ndarray, maximize: bool) -> np.ndarray:
    """Per state, the optimal value over its choices."""
    f = np.maximum if maximize else np.minimum
    return f.reduceat(q, mdp.row_start[:-1])


def greedy(mdp: MDP, q: np.ndarray, maximize: bool, tol: float = 0.0) -> np.ndarray:
    """Per state, the first choice whose value is within ``tol`` of the best (deterministic ties)."""
    best = best_values(mdp, q, maximize)
    cs = mdp.choice_state
    good = q >= best[cs] - tol if maximize else q <= best[cs] + tol
    idx = np.where(good, np.arange(len(q)), len(q))
    return np.minimum.reduceat(idx, mdp.row_start[:-1])


def policy_matrix(mdp: MDP, choice: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Transition matrix (states x states) and reward vector of a deterministic policy."""
    return mdp.P[choice], mdp.reward[choice]
