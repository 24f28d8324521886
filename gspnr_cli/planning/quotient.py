"""End components collapsed: the quotient MDP, its exact solution, and policies expanded back.

Total reward and long-run average both collapse every maximal end component (MEC) into one
node that may be left by any of its leaving choices or, where allowed, stayed in for a fixed
reward (:func:`quotient`); on the quotient every policy terminates, so policy iteration with
exact sparse solves (:func:`pi_transient`) finds the optimum; :func:`expand` turns the
quotient's policy into one choice per original state (attractor choices inside MECs).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli.planning import graphs
from gspnr_cli.planning.linear import lu_solve
from gspnr_cli.planning.mdp import MDP

__all__ = ["attractor", "expand", "leave_states", "owner", "pi_transient", "quotient", "stay_or_first"]


def attractor(mdp: MDP, internal: np.ndarray, target: np.ndarray, choice: np.ndarray,
              cs: np.ndarray | None = None) -> None:
    """Within end components, make every state of ``~target`` (in an EC) pick an internal choice
    that reaches ``target`` with probability 1 (positive progress each layer; the smallest
    choice of the first layer a state joins). In place (:func:`graphs.attractor`); ``cs``:
    ``mdp.choice_state`` when the caller has it."""
    cs = mdp.choice_state if cs is None else cs
    graphs.attractor(mdp.P.indptr, mdp.P.indices, cs, mdp.n_states, internal, target, choice)


def quotient(mdp: MDP, mec: np.ndarray, internal: np.ndarray, leave_reward: np.ndarray | None,
             stay_reward: np.ndarray, stay: np.ndarray | None = None):
    """MECs collapsed: (Q, row_start, reward, origin choice (-1 = stay), node_of_state).

    ``leave_reward[c]``: the reward of leaving choice ``c`` (``None``: 0 for every choice).
    ``stay[m]`` (default: every MEC) says whether MEC ``m`` gets a stay row; a MEC without
    one must be left (its node has only its leaving choices)."""
    n = mdp.n_states
    transient = mec < 0
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    stays = np.arange(k) if stay is None else np.flatnonzero(stay)
    n_tr = int(transient.sum())
    node = np.empty(n, dtype=np.int64)
    node[transient] = np.arange(n_tr)
    node[~transient] = n_tr + mec[~transient]
    n_nodes = n_tr + k
    leaving = np.flatnonzero(~internal)
    lnode = node[owner(mdp, leaving)]
    rows_node = np.concatenate([lnode, n_tr + stays])
    origin = np.concatenate([leaving, np.full(len(stays), -1)])
    left = leave_reward[leaving] if leave_reward is not None else np.zeros(len(leaving))
    reward = np.concatenate([left, stay_reward[stays]])
    order = np.argsort(rows_node, kind="stable")
    rows_node, origin, reward = rows_node[order], origin[order], reward[order]
    sub = mdp.P[origin[origin >= 0]].tocoo()
    # row r of sub is origin row r among the leaving ones, in the new order
    new_row = np.flatnonzero(origin >= 0)[sub.row]
    Q = sp.csr_matrix((sub.data, (new_row, node[sub.col])), shape=(len(origin), n_nodes))
    Q.sum_duplicates()
    counts = np.bincount(rows_node, minlength=n_nodes)
    row_start = np.concatenate([[0], np.cumsum(counts)])
    return Q, row_start, reward, origin, node


def pi_transient(Q: sp.csr_matrix, row_start: np.ndarray, reward: np.ndarray, maximize: bool,
                 start: np.ndarray, max_iterations: int = 10_000,
                 values: Callable[[sp.csr_matrix, np.ndarray], np.ndarray] | None = None):
    """Policy iteration for the expected total reward when every policy met from ``start``
    terminates (``Q`` substochastic, every policy proper): each policy's values ``v`` solve
    ``(I - Q_pi) v = r_pi``, by ``values(Q_pi, r_pi)`` (default: sparse LU), then each state
    switches to its first choice better by more than 1e-12 relative, until none is (or
    ``max_iterations``). Returns ``(values, choice, iterations, residual)``, the residual the
    largest one-step improvement left."""
    n = len(row_start) - 1
    if n == 0:
        return np.zeros(0), start, 0, 0.0
    solve = values or _lu_values
    cs = np.repeat(np.arange(n), np.diff(row_start))
    choice = start.copy()
    f = np.maximum if maximize else np.minimum
    it = 0
    while True:
        it += 1
        v = np.atleast_1d(solve(Q[choice], reward[choice]))
        q = reward + Q @ v
        best = f.reduceat(q, row_start[:-1])
        cur = q[choice]
        scale = 1e-12 * (1 + np.abs(cur))
        improve = best > cur + scale if maximize else best < cur - scale
        if not improve.any() or it >= max_iterations:
            return v, choice, it, float(np.max(np.abs(best - v)))
        good = q >= best[cs] - scale[cs] if maximize else q <= best[cs] + scale[cs]
        first = np.minimum.reduceat(np.where(good, np.arange(len(q)), len(q)), row_start[:-1])
        choice = np.where(improve, first, choice)


def _lu_values(Qpi: sp.csr_matrix, r: np.ndarray) -> np.ndarray:
    """``(I - Q_pi)^-1 r`` by sparse LU."""
    return lu_solve(sp.identity(Qpi.shape[0], format="csc") - Qpi.tocsc(), r)


def expand(mdp: MDP, mec: np.ndarray, internal: np.ndarray, node: np.ndarray, origin: np.ndarray,
           qchoice: np.ndarray, inner: np.ndarray | None) -> np.ndarray:
    """Per original state, a choice realizing the quotient policy (attractors inside MECs)."""
    n = mdp.n_states
    choice = np.full(n, -1, dtype=np.int64)
    target = np.zeros(n, dtype=bool)
    picked = origin[qchoice]  # per node: an original choice, or -1 (stay)
    leave = picked >= 0
    states = owner(mdp, picked[leave])
    choice[states] = picked[leave]
    target[states] = True
    del states
    in_stay = ~leave[node] & (mec >= 0)
    if inner is not None:  # the recurrent support of each MEC's optimal inner policy
        sup = in_stay & (inner >= 0)
        choice[sup] = inner[sup]
        target |= sup
    else:  # any internal choice keeps a stay-MEC inside forever
        first_internal = np.minimum.reduceat(np.where(internal, np.arange(mdp.n_choices), mdp.n_choices),
                                             mdp.row_start[:-1])
        choice[in_stay] = first_internal[in_stay]
        target |= in_stay
    del in_stay
    if not (target | (mec < 0)).all():  # only MEC states have internal choices to attract by
        attractor(mdp, internal, target, choice, graphs.choice_states(mdp.row_start))
    assert (choice >= 0).all(), "internal: quotient policy does not cover every state"
    return choice


def leave_states(mec: np.ndarray, leave: np.ndarray) -> np.ndarray:
    """Per state: whether it is in a MEC that must be left."""
    return (mec >= 0) & leave[np.maximum(mec, 0)] if len(leave) else np.zeros(len(mec), dtype=bool)


def owner(mdp: MDP, choices: np.ndarray) -> np.ndarray:
    """The state of each of ``choices`` (a few of them: no per-choice array is built)."""
    return np.searchsorted(mdp.row_start, choices, side="right") - 1


def stay_or_first(origin: np.ndarray, row_start: np.ndarray) -> np.ndarray:
    n = len(row_start) - 1
    stay = np.where(origin < 0, np.arange(len(origin)), len(origin))
    s = np.minimum.reduceat(stay, row_start[:-1]) if n else np.zeros(0, dtype=np.int64)
    return np.where(s < len(origin), s, row_start[:-1]).astype(np.int64)
