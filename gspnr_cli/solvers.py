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
from gspnr_cli.mdp import MDP, maximal_end_components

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


def evaluate_discounted(mdp: MDP, choice: np.ndarray, gamma: float) -> np.ndarray:
    """Exact discounted values of a fixed policy: solve (I - gamma P_pi) v = r_pi."""
    Ppi, rpi = policy_matrix(mdp, choice)
    A = sp.identity(mdp.n_states, format="csc") - gamma * Ppi.tocsc()
    return _lu_solve(A, rpi)


def solve_discounted(mdp: MDP, gamma: float = 0.99, epsilon: float = 1e-6, maximize: bool = True,
                     method: str = "value-iteration", max_iterations: int = 10_000_000,
                     progress: Callable[[int, float], None] | None = None) -> Solution:
    """Optimal discounted values; ``bound`` <= ``epsilon`` is guaranteed on return.

    Value iteration ``V_k+1 = T V_k`` (``T`` the Bellman operator, ``(T v)_s = opt_c r_c +
    gamma P_c v``) stops on two-sided (McQueen) bounds rather than on the plain residual. Let
    ``D = V_k+1 - V_k`` with ``m = min D`` and ``M = max D``, and let ``b_lo <= gamma sum_j P_cj
    <= b_hi`` for every choice ``c`` (``b_lo = b_hi = gamma`` when, as built, every row of ``P``
    sums to 1; the row sums are measured, so rounding and substochastic rows are covered).
    ``T`` and every fixed-policy ``T_pi`` are monotone and satisfy ``T(v + D) - T(v) =
    gamma P_c D`` row-wise, which lies between ``b m`` and ``b M`` with ``b`` the factor of the
    right sign (``b_lo`` for ``m >= 0``, ``b_hi`` for ``m < 0``; the reverse for ``M``).
    Induction on ``T^(i+1) V_k - T^i V_k`` gives, for the optimum ``V*`` and for the policy
    ``pi`` greedy in the last step (``T_pi V_k = T V_k``; for ``pi``, only the bound on its own
    side is needed), with ``f(b) = b / (1 - b)``:

        L = V_k+1 + m f(b_m)  <=  V*, V_pi  <=  U = V_k+1 + M f(b_M)     (maximizing: V_pi >= L)

    (minimizing: ``V_pi <= U``). Iteration stops when ``width = max(U - L) <= epsilon``; the
    returned values are the midpoint ``(L + U) / 2``, within ``width / 2`` of ``V*``, and the
    greedy policy's value is within ``width`` of ``V*`` (both ``V*`` and ``V_pi`` lie in
    ``[L, U]``). ``bound = width``. The plain rule ``2 gamma r / (1 - gamma) <= epsilon``
    (``r = max |D|``) implies ``width <= epsilon``, so this never takes more iterations, and
    usually far fewer: the span of ``D`` contracts faster than its norm.

    Each iteration is one in-place CSR product into a preallocated ``Q = r + gamma P v`` (the
    matrix ``gamma P`` is scaled once) and one ``reduceat`` over the row groups.
    Policy iteration evaluates each policy exactly (sparse LU) until it is stable.
    """
    if not 0.0 < gamma < 1.0:
        raise GspnrError(f"--gamma must be in (0, 1), got {gamma:g}")
    if method == "policy-iteration":
        return _pi_discounted(mdp, gamma, epsilon, maximize, max_iterations, progress)
    if method != "value-iteration":
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    params = {"gamma": gamma, "epsilon": epsilon}
    n = mdp.n_states
    if n == 0:
        return Solution(np.zeros(0), np.zeros(0, dtype=np.int64), 0, 0.0, "discounted", "value-iteration",
                        maximize, params)
    values, q, it, width = _vi_discounted(mdp, gamma, epsilon, maximize, max_iterations, progress)
    choice = greedy(mdp, q, maximize)
    return Solution(values, choice, it, width, "discounted", "value-iteration", maximize, params)


def _matvec_into():
    """``f(A, x, y)``: ``y += A @ x`` in place (scipy's CSR kernel; a fallback otherwise)."""
    try:
        from scipy.sparse import _sparsetools

        kernel = _sparsetools.csr_matvec

        def f(A, x, y):
            kernel(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, y)
    except (ImportError, AttributeError):  # pragma: no cover - private scipy API moved
        def f(A, x, y):
            y += A @ x
    return f


def _vi_discounted(mdp: MDP, gamma: float, epsilon: float, maximize: bool, max_iterations: int,
                   progress) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Value iteration with McQueen bounds (see :func:`solve_discounted`):
    ``(values, Q of the last iterate, iterations, width)``."""
    P = mdp.P
    A = sp.csr_matrix((gamma * np.asarray(P.data, dtype=np.float64), P.indices, P.indptr), shape=P.shape)
    rowsum = abs(A) @ np.ones(A.shape[1])  # gamma * (row sums of P): the per-choice factors
    b_lo, b_hi = float(rowsum.min()), float(rowsum.max())
    if b_hi >= 1.0:
        raise GspnrError(f"internal: discounted rows sum to {b_hi:g} >= 1")
    f_lo, f_hi = b_lo / (1.0 - b_lo), b_hi / (1.0 - b_hi)
    # a safety margin for the rounding of the bounds themselves
    f_lo *= 1.0 - 1e-12
    f_hi *= 1.0 + 1e-12
    r = np.ascontiguousarray(mdp.reward, dtype=np.float64)
    starts = mdp.row_start[:-1]
    best = np.maximum if maximize else np.minimum
    matvec = _matvec_into()
    n = mdp.n_states
    v = np.zeros(n)
    new = np.empty(n)
    d = np.empty(n)
    q = np.empty(len(r))
    it = 0
    width = np.inf
    lo_off = hi_off = 0.0
    while it < max_iterations:
        it += 1
        np.copyto(q, r)
        matvec(A, v, q)
        best.reduceat(q, starts, out=new)
        np.subtract(new, v, out=d)
        m, M = float(d.min()), float(d.max())
        lo_off = m * (f_lo if m >= 0 else f_hi)
        hi_off = M * (f_hi if M >= 0 else f_lo)
        width = hi_off - lo_off
        v, new = new, v
        if progress is not None and it % 50 == 0:
            progress(it, width)
        if width <= epsilon:
            break
    v += 0.5 * (lo_off + hi_off)
    return v, q, it, float(width)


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


# --- end components, quotient, total and long-run average ----------------------------------------

def _attractor(mdp: MDP, internal: np.ndarray, target: np.ndarray, choice: np.ndarray) -> None:
    """Within end components, make every state of ``~target`` (in an EC) pick an internal choice
    that reaches ``target`` with probability 1 (positive progress each layer). In place."""
    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    keep = internal[coo.row]
    e_c, e_d = coo.row[keep], coo.col[keep]
    done = target.copy()
    n = mdp.n_states
    while True:
        hit = done[e_d] & ~done[cs[e_c]]
        if not hit.any():
            break
        cand = e_c[hit]
        best = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(best, cs[cand], cand)
        new = best < np.iinfo(np.int64).max
        choice[new] = best[new]
        done |= new


def _quotient(mdp: MDP, mec: np.ndarray, internal: np.ndarray, leave_reward: np.ndarray,
              stay_reward: np.ndarray):
    """MECs collapsed: (Q, row_start, reward, origin choice (-1 = stay), node_of_state)."""
    n = mdp.n_states
    transient = mec < 0
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    n_tr = int(transient.sum())
    node = np.empty(n, dtype=np.int64)
    node[transient] = np.arange(n_tr)
    node[~transient] = n_tr + mec[~transient]
    n_nodes = n_tr + k
    cs = mdp.choice_state
    leaving = np.flatnonzero(~internal)
    lnode = node[cs[leaving]]
    rows_node = np.concatenate([lnode, n_tr + np.arange(k)])
    origin = np.concatenate([leaving, np.full(k, -1)])
    reward = np.concatenate([leave_reward[leaving], stay_reward])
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
    cs = mdp.choice_state
    choice[cs[picked[leave]]] = picked[leave]
    target[cs[picked[leave]]] = True
    stay_nodes = np.flatnonzero(~leave)
    in_stay = np.isin(node, stay_nodes) & (mec >= 0)
    if inner is not None:  # the recurrent support of each MEC's optimal inner policy
        sup = in_stay & (inner >= 0)
        choice[sup] = inner[sup]
        target |= sup
    else:  # any internal choice keeps a stay-MEC inside forever
        first_internal = np.minimum.reduceat(np.where(internal, np.arange(mdp.n_choices), mdp.n_choices),
                                             mdp.row_start[:-1])
        choice[in_stay] = first_internal[in_stay]
        target |= in_stay
    _attractor(mdp, internal, target, choice)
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
    n = mdp.n_states
    timed = mdp.duration > 0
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
    r, tau = mdp.reward[choice], mdp.duration[choice]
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


def solve_average(mdp: MDP, maximize: bool = True, epsilon: float = 1e-6,
                  max_iterations: int = 10_000) -> Solution:
    """Optimal long-run average reward per unit of time, multichain MDPs included.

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
    return Solution(g, choice, it, residual, "average", "policy-iteration", maximize, {"epsilon": epsilon})


def _stay_or_first(origin: np.ndarray, row_start: np.ndarray) -> np.ndarray:
    n = len(row_start) - 1
    node_of_row = np.repeat(np.arange(n), np.diff(row_start))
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


def _gain(mdp: MDP, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gain per state, SCC label per state, recurrent mask) of a fixed policy."""
    from scipy.sparse.csgraph import connected_components

    Ppi = mdp.P[choice].tocsr()
    r, tau = mdp.reward[choice], mdp.duration[choice]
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
        _, first = np.unique(lab, return_index=True)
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
