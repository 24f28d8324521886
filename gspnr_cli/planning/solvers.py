"""Optimal policies of an :class:`~gspnr_cli.planning.mdp.MDP`, with a bound on their distance to the optimum.

Every solver returns a :class:`Solution`: values per state, the chosen choice per state
(deterministic, stationary), iterations, and ``bound``, a sound bound on
``max_s |value(s) - optimum(s)|`` computed from the last Bellman residual (not the paper's
heuristic ``max |dV| < 0.01``). Value iterations run their Bellman sweeps as fused loops over
the MDP's CSR arrays (:mod:`~gspnr_cli.planning.bellman`, compiled for large models); policy
iteration and the exact evaluations use sparse products, ``reduceat`` over row groups and
sparse LU. Everything is linear in the non-zeros per sweep or step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from gspnr_cli import jit
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.bellman import (average_sweeps, gauss_seidel_sweeps, largest_row_sum, row_self_loops,
                                      self_loops, unit_successors, unsigned, zero_time_greedy)
from gspnr_cli.planning import graphs
from gspnr_cli.planning.folding import fold_deterministic
from gspnr_cli.planning.graphs import index_dtype
from gspnr_cli.planning.linear import LinearSystem
from gspnr_cli.planning.mdp import MDP, maximal_end_components
from gspnr_cli.planning.options import METHODS, check_gamma



@dataclass(frozen=True, eq=False)
class Solution:
    """An optimal (or, when not ``converged``, the best found) policy and its values.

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


def _lu_solve(A: sp.spmatrix, b: np.ndarray) -> np.ndarray:
    """Solve a sparse system by LU (SuperLU, COLAMD ordering): exact up to rounding."""
    if A.shape[0] == 0:
        return np.zeros(0)
    return spla.splu(sp.csc_matrix(A)).solve(np.asarray(b, dtype=np.float64))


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
    (:func:`~gspnr_cli.planning.bellman.gauss_seidel_sweeps`; compiled for large models).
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
    state, width, sweeps)``."""
    n = len(row_start) - 1
    idx = (unsigned(P.indptr), unsigned(P.indices), P.data, unsigned(row_start))
    work = 100.0 * P.nnz
    d = np.empty(P.shape[0])
    self_loops.for_work(work)(*idx, d)
    loops = bool((d > 0).any())
    d *= gamma
    np.subtract(1.0, d, out=d)  # 1 - gamma d_c
    r = np.asarray(reward, dtype=np.float64) / d
    scale = np.divide(gamma, d, out=d)
    args = (*idx, r, scale, loops)
    b = largest_row_sum.for_work(work)(*idx, scale, loops) if len(r) else 0.0
    if not b < 1.0:
        raise GspnrError(f"internal: discounted rows sum to {b:g} >= 1")
    f = b / (1.0 - b) * (1.0 + 1e-12)
    v, choice, out = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(3)
    sweep = gauss_seidel_sweeps.for_work(work)
    it, width, lo, hi = 0, np.inf, 0.0, 0.0
    while it < max_iterations:
        sweep(*args, maximize, v, choice, False, min(50, max_iterations - it), f, epsilon, out)
        it, lo, hi = it + int(out[0]), float(out[1]), float(out[2])
        width = hi - lo
        if width <= epsilon:
            break
        if progress is not None:
            progress(it, width)
    # one more sweep records its greedy choices; its width is at most b times the last one's
    sweep(*args, maximize, v, choice, True, 1, f, epsilon, out)
    it, lo, hi = it + 1, float(out[1]), float(out[2])
    return v + 0.5 * (lo + hi), choice, hi - lo, it


def _pi_discounted(mdp: MDP, gamma: float, epsilon: float, maximize: bool, max_iterations: int,
                   progress) -> Solution:
    choice = mdp.row_start[:-1].astype(np.int64)  # first choice everywhere
    it, stable = 0, False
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
            stable = True
            break
        new_choice = greedy(mdp, q, maximize)
        choice = np.where(improve, new_choice, choice)
    residual = float(np.max(np.abs(_best(mdp, _q(mdp, v, gamma), maximize) - v))) if len(v) else 0.0
    bound = gamma * residual / (1.0 - gamma)
    return Solution(v, choice, it, bound, "discounted", "policy-iteration", maximize,
                    {"gamma": gamma, "epsilon": epsilon}, converged=stable)


# --- end components, quotient, total and long-run average ----------------------------------------

def _attractor(mdp: MDP, internal: np.ndarray, target: np.ndarray, choice: np.ndarray,
               cs: np.ndarray | None = None) -> None:
    """Within end components, make every state of ``~target`` (in an EC) pick an internal choice
    that reaches ``target`` with probability 1 (positive progress each layer; the smallest
    choice of the first layer a state joins). In place (:func:`graphs.attractor`); ``cs``:
    ``mdp.choice_state`` when the caller has it."""
    cs = mdp.choice_state if cs is None else cs
    graphs.attractor(mdp.P.indptr, mdp.P.indices, cs, mdp.n_states, internal, target, choice)


def _quotient(mdp: MDP, mec: np.ndarray, internal: np.ndarray, leave_reward: np.ndarray | None,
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
    lnode = node[_owner(mdp, leaving)]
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


def _pi_transient(Q: sp.csr_matrix, row_start: np.ndarray, reward: np.ndarray, maximize: bool,
                  start: np.ndarray, max_iterations: int = 10_000):
    """Policy iteration for total reward when every policy terminates (Q substochastic, proper)."""
    n = len(row_start) - 1
    cs = np.repeat(np.arange(n), np.diff(row_start))
    choice = start.copy()
    f = np.maximum if maximize else np.minimum
    it = 0
    while True:
        it += 1
        A = sp.identity(n, format="csc") - Q[choice].tocsc()
        v = _lu_solve(A, reward[choice]) if n else np.zeros(0)
        v = np.atleast_1d(v)
        q = reward + Q @ v
        best = f.reduceat(q, row_start[:-1]) if n else q
        cur = q[choice]
        scale = 1e-12 * (1 + np.abs(cur))
        improve = best > cur + scale if maximize else best < cur - scale
        if not improve.any() or it >= max_iterations:
            residual = float(np.max(np.abs(best - v))) if n else 0.0
            return v, choice, it, residual
        good = q >= best[cs] - scale[cs] if maximize else q <= best[cs] + scale[cs]
        first = np.minimum.reduceat(np.where(good, np.arange(len(q)), len(q)), row_start[:-1])
        choice = np.where(improve, first, choice)


def _expand(mdp: MDP, mec: np.ndarray, internal: np.ndarray, node: np.ndarray, origin: np.ndarray,
            qchoice: np.ndarray, inner: np.ndarray | None) -> np.ndarray:
    """Per original state, a choice realizing the quotient policy (attractors inside MECs)."""
    n = mdp.n_states
    choice = np.full(n, -1, dtype=np.int64)
    target = np.zeros(n, dtype=bool)
    picked = origin[qchoice]  # per node: an original choice, or -1 (stay)
    leave = picked >= 0
    owner = _owner(mdp, picked[leave])
    choice[owner] = picked[leave]
    target[owner] = True
    del owner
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
        _attractor(mdp, internal, target, choice, graphs.choice_states(mdp.row_start))
    assert (choice >= 0).all(), "internal: quotient policy does not cover every state"
    return choice


def solve_total(mdp: MDP, maximize: bool = True, epsilon: float = 1e-6) -> Solution:
    """Expected total reward until a dead marking (or forever in a zero-reward end component).

    Refused when an end component carries non-zero reward (the total is unbounded or
    undefined). Otherwise every end component is collapsed (it may be left by any of its
    choices, or stayed in with reward 0) and the quotient, where every policy terminates, is
    solved exactly by policy iteration.
    """
    mec, internal = maximal_end_components(mdp)
    bad = internal & (mdp.reward != 0)
    if bad.any():
        c = int(np.flatnonzero(bad)[0])
        raise GspnrError(_unbounded_message(mdp, c))
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    Q, row_start, reward, origin, node = _quotient(mdp, mec, internal, mdp.reward, np.zeros(k))
    start = _stay_or_first(origin, row_start)
    v, qchoice, it, residual = _pi_transient(Q, row_start, reward, maximize, start)
    choice = _expand(mdp, mec, internal, node, origin, qchoice, None)
    values = v[node]
    return Solution(values, choice, it, residual, "total", "policy-iteration", maximize, {"epsilon": epsilon})


def _unbounded_message(mdp: MDP, c: int) -> str:
    return ("total reward is unbounded or undefined: the robots can cycle forever through an end "
            f"component that earns non-zero reward (e.g. choice {int(mdp.code[c])} in MDP state "
            f"{int(mdp.choice_state[c])}); use --objective discounted or --objective average")


def _time_attractor(mdp: MDP) -> np.ndarray:
    """A starting policy whose every recurrent class lets time pass: states with a timed
    choice take it; the others move towards them."""
    timed = mdp.timed
    first_timed = np.minimum.reduceat(np.where(timed, np.arange(mdp.n_choices), mdp.n_choices),
                                      mdp.row_start[:-1])
    target = first_timed < mdp.n_choices
    choice = np.where(target, first_timed, -1).astype(np.int64)
    _attractor(mdp, np.ones(mdp.n_choices, dtype=bool), target, choice)
    if (choice < 0).any():
        s = int(np.flatnonzero(choice < 0)[0])
        raise GspnrError(f"long-run average is undefined: from MDP state {s} time can never pass "
                         f"(a timeless trap)")
    return choice


def evaluate_average_bias(mdp: MDP, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gain and bias of a fixed policy: g = P g and tau*g + (I - P) h = r, with h = 0 at the
    first state of each recurrent class (Puterman's multichain evaluation, semi-Markov form)."""
    g, label, recurrent = _gain(mdp, choice)
    Ppi = mdp.P[choice].tocsr()
    r, tau = mdp.reward[choice], mdp.durations(choice)
    n = mdp.n_states
    h = np.zeros(n)
    R = np.flatnonzero(recurrent)
    if len(R):
        lab = label[R]
        _, first = np.unique(lab, return_index=True)
        A = (sp.identity(len(R), format="csr") - Ppi[R][:, R]).tolil()
        for row in first:
            A.rows[row] = [int(row)]
            A.data[row] = [1.0]
        rhs = r[R] - tau[R] * g[R]
        rhs[first] = 0.0
        h[R] = np.atleast_1d(_lu_solve(A.tocsc(), rhs))
    T = np.flatnonzero(~recurrent)
    if len(T):
        A = sp.identity(len(T), format="csc") - Ppi[T][:, T].tocsc()
        rhs = r[T] - tau[T] * g[T] + (Ppi[T][:, R] @ h[R] if len(R) else 0.0)
        h[T] = np.atleast_1d(_lu_solve(A, rhs))
    return g, h


def solve_average(mdp: MDP, maximize: bool = True, epsilon: float = 1e-6, method: str = "value-iteration",
                  max_iterations: int | None = None,
                  progress: Callable[[int, float], None] | None = None,
                  describe: Callable[[int], str] | None = None) -> Solution:
    """Optimal long-run average reward per unit of time, multichain MDPs included.

    The optimum is over the policies under which time diverges (non-Zeno: no end component
    the policy stays in is made of immediate choices only); see :func:`_time_divergence` for
    how the MDP is restricted to them, and when it refuses (``describe(state)``, if given,
    names a state's marking in the messages).

    ``value-iteration`` (default): relative value iteration per MEC with sound bounds (see
    :func:`_lra_value_iteration`); it needs the zero-time choices inside the end components
    that may be stayed in to be acyclic and falls back to policy iteration otherwise
    (``Solution.method`` says which ran). ``policy-iteration``: exact, see :func:`_pi_average`.
    """
    if method not in METHODS:
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    mec, internal, leave = _time_divergence(mdp, maximize, describe)
    if method == "value-iteration":
        sol = _lra_value_iteration(mdp, maximize, epsilon, max_iterations or 1_000_000, progress,
                                   (mec, internal, leave))
        if sol is not None:
            return sol
    # rewards inside zero-time MECs (left by every time-divergent policy, so transient) change
    # no gain; zeroed, no zero-time loop looks profitable to the bias step
    in_leave = internal & _leave_states(mec, leave)[mdp.choice_state]
    if in_leave.any():
        mdp = replace(mdp, reward=np.where(in_leave, 0.0, mdp.reward))
    return _pi_average(mdp, maximize, epsilon, max_iterations or 10_000)


def _leave_states(mec: np.ndarray, leave: np.ndarray) -> np.ndarray:
    """Per state: whether it is in a MEC that must be left."""
    return (mec >= 0) & leave[np.maximum(mec, 0)] if len(leave) else np.zeros(len(mec), dtype=bool)


def _state_text(s: int, describe: Callable[[int], str] | None) -> str:
    return f"marking {describe(s)}" if describe is not None else f"MDP state {s}"


def _end_components(mdp: MDP, allowed: np.ndarray, cs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal end components of the sub-MDP of the ``allowed`` choices: ``(label[state]`` (-1
    outside), ``internal[choice])`` (:func:`~gspnr_cli.planning.mdp.maximal_end_components`)."""
    return maximal_end_components(mdp, allowed, cs)


def _zero_time_end_components(mdp: MDP, allowed: np.ndarray, cs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_end_components` of the ``allowed`` (zero-time) choices, skipped when none of
    them has an entry into a state owning one (then they form no cycle, so no end component:
    the usual case, checked in one pass over their entries)."""
    owns = np.logical_or.reduceat(allowed, mdp.row_start[:-1]) if mdp.n_states else np.zeros(0, dtype=bool)
    if not graphs.enters(mdp.P.indptr, mdp.P.indices, allowed, owns):
        return np.full(mdp.n_states, -1, dtype=index_dtype(mdp.n_states)), np.zeros(len(allowed), dtype=bool)
    del owns
    return _end_components(mdp, allowed, cs)


def _time_divergence(mdp: MDP, maximize: bool, describe: Callable[[int], str] | None = None):
    """The MECs of ``mdp`` and which of them time-divergent policies must leave:
    ``(mec[state], internal[choice], leave[mec])``; refuses where no optimum exists.

    A policy is time-divergent (non-Zeno) when every end component it stays in holds a timed
    step (positive duration); the long-run average per unit of time is optimized over those.

    1. States from which no timed step can ever be reached (a timeless trap: every policy loops
       through immediate choices forever) have no such policy: refused, naming the first.
       Otherwise every state has one (the optimal probability of reaching timed steps is 1
       everywhere: a policy missing them with positive probability would end in a closed set of
       states without timed steps, a trap).
    2. A MEC without a timed step inside must be left: ``leave[m]`` (the quotient gives it no
       "stay" option; its states are transient under every time-divergent policy, so rewards
       earned there change no gain).
    3. Inside a MEC that holds timed steps, immediate choices may still form end components of
       their own (loops that take no time). If one of them can earn reward in the optimizer's
       favour per step (its best mean reward per step, from an exact solve, is > 0 when
       maximizing, < 0 when minimizing), a time-divergent policy can loop there as often as it
       likes before each timed step: the optimum is unbounded, refused (naming a marking). If
       not, Howard's policy iteration started from a time-divergent policy only ever switches
       to time-divergent policies (a new zero-time loop would need a positive mean reward in
       the optimizer's favour), and its fixed point bounds every time-divergent policy.
    """
    n = mdp.n_states
    cs = graphs.choice_states(mdp.row_start)
    timed = mdp.timed
    if n:
        # 1. the states from which a timed choice can be reached
        has_timed = np.zeros(n, dtype=bool)
        has_timed[cs[timed]] = True
        seen = graphs.can_reach(mdp.P.indptr, mdp.P.indices, cs, n, has_timed)
        del has_timed
        if not seen[:n].all():
            s = int(np.flatnonzero(~seen[:n])[0])
            raise GspnrError(f"long-run average is undefined: from {_state_text(s, describe)} time can "
                             f"never pass (every policy loops through immediate choices forever, a "
                             f"timeless trap)")
    mec, internal = maximal_end_components(mdp, cs=cs)
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    has_timed = np.zeros(k, dtype=bool)
    has_timed[mec[cs[internal & timed]]] = True
    leave = ~has_timed
    # 3. zero-time end components inside MECs with timed steps
    in_leave = _leave_states(mec, leave)
    zlabel, zinternal = _zero_time_end_components(mdp, internal & ~timed & ~in_leave[cs], cs)
    rows = np.flatnonzero(zinternal)
    r = mdp.reward[rows]
    if len(rows) and ((r > 0).any() if maximize else (r < 0).any()):
        states = np.flatnonzero(zlabel >= 0)
        pos = np.full(n, -1, dtype=np.int64)
        pos[states] = np.arange(len(states))
        counts = np.bincount(pos[cs[rows]], minlength=len(states))
        sub = MDP(P=sp.csr_matrix(mdp.P[rows][:, states]), row_start=np.r_[0, np.cumsum(counts)].astype(np.int64),
                  reward=r, timed=np.ones(len(rows), dtype=bool), code=mdp.code[rows], state_kind=mdp.state_kind[states],
                  marking=mdp.marking[states], eta=1.0, n_markings=len(states))
        mean = _pi_average(sub, maximize, 0.0, 10_000).values  # best mean reward per immediate step
        tol = 1e-9 * (1.0 + float(np.max(np.abs(r))))
        bad = mean > tol if maximize else mean < -tol
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise GspnrError(
                f"long-run average is unbounded: from {_state_text(int(states[i]), describe)} the robots can "
                f"loop through immediate choices that earn {'positive' if maximize else 'negative'} reward "
                f"({mean[i]:.6g} per choice on average) without time passing, as often as they like between timed "
                f"steps; use --objective discounted")
    return mec, internal, leave


def _pi_average(mdp: MDP, maximize: bool, epsilon: float, max_iterations: int) -> Solution:
    """Optimal long-run average reward per unit of time by exact policy iteration.

    Howard's multichain policy iteration in semi-Markov form (choices take ``duration`` model
    time; immediate ones take none): evaluate the policy exactly (gain and bias by sparse LU),
    improve the gain (``P g``) first, then the bias (``r - tau g + P h``) among the
    gain-optimal choices, keeping the current choice unless another is strictly better. It
    stops at an optimal policy; ``bound`` is the largest residual of the two optimality equations.
    """
    f = np.maximum if maximize else np.minimum
    sign = 1.0 if maximize else -1.0
    choice = _time_attractor(mdp)
    cs = mdp.choice_state
    starts = mdp.row_start[:-1]
    idx = np.arange(mdp.n_choices)
    it = 0
    while True:
        it += 1
        g, h = evaluate_average_bias(mdp, choice)
        scale = 1e-10 * (1.0 + float(np.max(np.abs(g), initial=0.0)))
        pg = mdp.P @ g
        best = f.reduceat(pg, starts)
        gain_up = sign * (best - pg[choice]) > scale
        if gain_up.any() and it < max_iterations:
            good = sign * (pg - best[cs]) >= -scale
            first = np.minimum.reduceat(np.where(good, idx, mdp.n_choices), starts)
            choice = np.where(gain_up, first, choice)
            continue
        gain_ok = sign * (pg - best[cs]) >= -scale
        val = mdp.reward - mdp.duration * g[cs] + mdp.P @ h
        masked = np.where(gain_ok, val, -np.inf if maximize else np.inf)
        vbest = f.reduceat(masked, starts)
        hscale = 1e-10 * (1.0 + np.abs(val[choice]))
        bias_up = sign * (vbest - val[choice]) > hscale
        if not bias_up.any() or it >= max_iterations:
            break
        good = gain_ok & (sign * (val - vbest[cs]) >= -hscale[cs])
        first = np.minimum.reduceat(np.where(good, idx, mdp.n_choices), starts)
        choice = np.where(bias_up, first, choice)
    residual = max(float(np.max(np.abs(best - g), initial=0.0)), float(np.max(np.abs(vbest - h), initial=0.0)))
    return Solution(g, choice, it, residual, "average", "policy-iteration", maximize, {"epsilon": epsilon},
                    converged=not (gain_up.any() or bias_up.any()))


# --- long-run average by value iteration (large models) -----------------------------------------

AVERAGE_APERIODICITY = 0.1  # timed steps re-uniformized at (1 + this) x the largest exit rate


def _zero_time_levels(mdp: MDP, internal: np.ndarray, zero: np.ndarray, cs: np.ndarray) -> np.ndarray | None:
    """Internal choice rows of the zero-time (vanishing) MEC states in backup order.

    Level k holds the rows of the states whose internal choices lead only to timed states and
    to states of earlier levels, so one sweep over the levels solves the zero-time part
    exactly. The rows of level 0, then those of level 1, ..., each level's in increasing
    order (whole row groups); ``None`` when the internal zero-time choices form a cycle.
    ``cs``: ``mdp.choice_state``.
    """
    rows = graphs.flatnonzero(internal & zero[cs], index_dtype(mdp.n_choices))
    level = graphs.topological_levels(mdp.P.indptr, mdp.P.indices, cs, mdp.n_states, rows, zero)
    if level is None:
        return None
    return graphs.rows_by_level(rows, level, cs)


def _group_starts(states: np.ndarray) -> np.ndarray:
    """Start offsets of the runs of equal values in a sorted array."""
    return np.flatnonzero(np.r_[True, states[1:] != states[:-1]]) if len(states) else np.zeros(0, dtype=np.int64)


def _lra_value_iteration(mdp: MDP, maximize: bool, epsilon: float, max_iterations: int,
                         progress: Callable[[int, float], None] | None,
                         decomposition: tuple | None = None) -> Solution | None:
    """Long-run average per unit of time by relative value iteration inside each MEC.

    Inside a MEC the optimal gain is one number. Timed steps are re-uniformized at
    ``eta' = (1 + AVERAGE_APERIODICITY) x`` the largest exit rate (the gain per unit of time
    does not depend on it; a smaller rate mixes faster, the self loops left keep the chain
    aperiodic); each sweep backs up the timed states once and solves the zero-time states
    exactly (reverse topological order). With ``d = x_{k+1} - x_k`` over a MEC's timed states,
    ``eta' min d <= g* <= eta' max d``, and the greedy policy's gain is at least ``eta' min d``:
    iteration stops when ``eta' (max d - min d) <= epsilon`` in every MEC. The MEC gains are
    then combined by an exact stochastic-shortest-path solve on the MEC quotient (stay in a
    MEC for its gain, or leave it); a MEC without timed steps (``leave`` of
    :func:`_time_divergence`, the default ``decomposition``) has no stay option and takes no
    part in the iteration. Returns ``None`` when the zero-time choices inside the other MECs
    form cycles (the caller falls back to policy iteration).
    """
    n = mdp.n_states
    cs = graphs.choice_states(mdp.row_start)
    mec, internal, leave = decomposition if decomposition is not None else _time_divergence(mdp, maximize)
    in_leave = _leave_states(mec, leave)
    zero = ~mdp.timed[mdp.row_start[:-1]] if n else np.zeros(0, dtype=bool)
    z_rows = _zero_time_levels(mdp, internal & ~in_leave[cs], zero, cs)
    if z_rows is None:
        return None
    timed = np.flatnonzero((mec >= 0) & ~zero).astype(index_dtype(n))
    t_rows = mdp.row_start[timed].astype(index_dtype(mdp.n_choices))  # one choice, internal when in a MEC
    P = mdp.P
    stay = np.empty(len(t_rows))
    row_self_loops.for_work(10.0 * len(t_rows))(unsigned(P.indptr), unsigned(P.indices), P.data,
                                                unsigned(t_rows), unsigned(timed), stay)
    top = float(np.max(mdp.eta * (1.0 - stay), initial=0.0))
    del stay
    eta2 = min(mdp.eta, (1.0 + AVERAGE_APERIODICITY) * top) if top > 0 else mdp.eta
    scale = mdp.eta / eta2
    rt = scale * mdp.reward[t_rows]
    order = np.argsort(mec[timed], kind="stable")
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    m_starts = _group_starts(mec[timed][order])
    ref = timed[order][m_starts]
    slot = np.full(k, -1, dtype=index_dtype(n))  # MEC id -> its reference state's position in ref
    slot[mec[timed][order][m_starts]] = np.arange(len(m_starts))
    z_first = np.r_[_group_starts(cs[z_rows]), len(z_rows)].astype(index_dtype(len(z_rows) + 1))  # whole row groups
    z_state = cs[z_rows[z_first[:-1]]]
    del cs, order, m_starts, in_leave, zero  # the iteration holds only what it reads
    v = np.zeros(n)
    lo, hi = np.empty(len(ref)), np.empty(len(ref))
    u = unsigned
    z_ptr, z_idx, z_data, z_unit = _compact_rows(P, z_rows)  # read sequentially by each sweep
    z_r = np.asarray(mdp.reward[z_rows], dtype=np.float64)
    if not z_r.any():  # no reward on zero-time choices: none to add (the same bits)
        z_r = np.zeros(0)
    z_state, z_first = u(z_state), u(z_first)
    zero_args = (u(z_ptr), u(z_idx), z_data, z_unit)
    args = (u(P.indptr), u(P.indices), P.data, z_state, z_first, *zero_args, z_r, maximize,
            u(timed), u(t_rows), u(slot[mec[timed]]), np.ascontiguousarray(rt, dtype=np.float64), float(scale),
            u(ref), v, np.empty(len(timed)), lo, hi)
    work = 200.0 * (len(z_rows) + len(timed) + P.nnz)
    kernel = average_sweeps.for_work(work)
    out = np.zeros(2)
    it, span = 0, np.inf
    while True:
        kernel(*args, min(50, max_iterations - it), eta2, epsilon, out)
        it, span = it + int(out[0]), float(out[1])
        if progress is not None and span > epsilon:
            progress(it, span)
        if span <= epsilon or it >= max_iterations:
            break
    del args
    # greedy zero-time choices for the final values (first best row), in backup order
    inner = np.full(n, -1, dtype=np.int64)
    inner[timed] = t_rows
    widest = int(np.diff(z_first).max(initial=0))
    zero_time_greedy.for_work(work / 100.0)(*zero_args, z_r, u(z_rows), z_state, z_first, maximize, v, inner,
                                            np.empty(widest))
    del zero_args, z_ptr, z_idx, z_data, z_r, z_rows, z_state, z_first, v, rt, slot, timed, t_rows
    gain = np.zeros(k)
    if len(ref):
        gain[mec[ref]] = eta2 * (lo + hi) / 2.0
    Q, row_start, reward, origin, node = _quotient(mdp, mec, internal, None, gain, ~leave)
    start = _stay_or_first(origin, row_start)
    val, qchoice, _, _ = _pi_transient(Q, row_start, reward, maximize, start)
    choice = _expand(mdp, mec, internal, node, origin, qchoice, inner)
    return Solution(val[node], choice, it, span, "average", "value-iteration", maximize,
                    {"epsilon": epsilon, "eta_vi": eta2}, converged=bool(span <= epsilon))


def _compact_rows(P: sp.csr_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The ``rows`` of ``P`` in their order: ``(indptr, indices, data, unit)``; when every row is
    one entry of probability 1 (``unit``: actions and lone immediate firings), only the
    successors, one per row (indptr and data empty)."""
    if 2.0 * len(rows) < jit.compiles_from():  # interpreted: numpy's passes are faster
        first = P.indptr[rows]
        if len(rows) and (P.indptr[rows + 1] - first == 1).all() and (P.data[first] == 1.0).all():
            return np.zeros(0, dtype=P.indptr.dtype), P.indices[first], np.zeros(0), True
    else:
        succ = np.empty(len(rows), dtype=P.indices.dtype)
        if len(rows) and unit_successors.for_work(2.0 * len(rows))(unsigned(P.indptr), unsigned(P.indices), P.data,
                                                                   unsigned(rows), unsigned(succ)):
            return np.zeros(0, dtype=P.indptr.dtype), succ, np.zeros(0), True
        del succ
    Z = P[rows]
    return Z.indptr, Z.indices, Z.data, False


def _owner(mdp: MDP, choices: np.ndarray) -> np.ndarray:
    """The state of each of ``choices`` (a few of them: no per-choice array is built)."""
    return np.searchsorted(mdp.row_start, choices, side="right") - 1


def _stay_or_first(origin: np.ndarray, row_start: np.ndarray) -> np.ndarray:
    n = len(row_start) - 1
    stay = np.where(origin < 0, np.arange(len(origin)), len(origin))
    s = np.minimum.reduceat(stay, row_start[:-1]) if n else np.zeros(0, dtype=np.int64)
    return np.where(s < len(origin), s, row_start[:-1]).astype(np.int64)


def evaluate_average(mdp: MDP, choice: np.ndarray) -> np.ndarray:
    """Exact long-run reward per unit of time of a fixed policy, per state (multichain).

    Bottom SCCs of the policy's chain are its recurrent classes; each has gain
    (pi . r) / (pi . tau) with pi its stationary distribution; a transient state's gain is the
    absorption-weighted mix, from one sparse solve.
    """
    return _gain(mdp, choice)[0]


def heavy_states(PRR: sp.csr_matrix, lab: np.ndarray, sweeps: int = 300) -> np.ndarray:
    """Per recurrent class (labels ``lab``, any order), a state with a large stationary mass.

    Pinning the stationary equations at such a state keeps the solve well conditioned: in
    large classes the first state may carry 1e-20 of the mass (a rare marking), and pinning
    it to 1 makes the other masses overflow. Estimated by a few lazy power-iteration sweeps.
    """
    x = np.full(len(lab), 1.0)
    A = PRR.T.tocsr()
    for _ in range(sweeps):
        x = 0.5 * (x + A @ x)
    order = np.lexsort((-x, lab))
    starts = np.flatnonzero(np.r_[True, lab[order][1:] != lab[order][:-1]])
    return order[starts]


def _gain(mdp: MDP, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gain per state, SCC label per state, recurrent mask) of a fixed policy."""
    from scipy.sparse.csgraph import connected_components

    Ppi = mdp.P[choice].tocsr()
    r, tau = mdp.reward[choice], mdp.durations(choice)
    n = mdp.n_states
    _, label = connected_components(Ppi, directed=True, connection="strong")
    coo = Ppi.tocoo()
    leaves = np.zeros(label.max() + 1 if n else 0, dtype=bool)
    leaves[label[coo.row[label[coo.row] != label[coo.col]]]] = True
    recurrent = ~leaves[label]
    R = np.flatnonzero(recurrent)
    g = np.zeros(n)
    if len(R):
        PRR = Ppi[R][:, R]
        M = (PRR - sp.identity(len(R), format="csr")).T.tolil()
        lab = label[R]
        first = heavy_states(PRR, lab)
        for row in first:  # pin pi = 1 at one state per class (sparse); ratios need no normalization
            M.rows[row] = [int(row)]
            M.data[row] = [1.0]
        rhs = np.zeros(len(R))
        rhs[first] = 1.0
        pi = np.atleast_1d(_lu_solve(M.tocsc(), rhs))
        classes, inv = np.unique(lab, return_inverse=True)
        num = np.bincount(inv, weights=pi * r[R])
        den = np.bincount(inv, weights=pi * tau[R])
        if (den <= 0).any():
            raise GspnrError("long-run average is undefined: the policy loops through immediate "
                             "choices forever without time passing")
        g[R] = (num / den)[inv]
    T = np.flatnonzero(~recurrent)
    if len(T):
        A = sp.identity(len(T), format="csc") - Ppi[T][:, T].tocsc()
        b = Ppi[T][:, R] @ g[R] if len(R) else np.zeros(len(T))
        g[T] = np.atleast_1d(_lu_solve(A, b))
    return g, label, recurrent
