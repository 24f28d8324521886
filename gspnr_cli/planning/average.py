"""Long-run average reward per unit of time: optimal policies (relative value iteration per end
component with sound bounds, or Howard's multichain policy iteration in semi-Markov form) over
the time-divergent policies, and the exact gain and bias of a fixed policy."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli import jit
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning import graphs
from gspnr_cli.planning.bellman import (CALL, ENTRY, Levels, average_sweeps, pick, row_self_loops, row_self_loops_numpy,
                                        unit_successors, unsigned, zero_time_greedy)
from gspnr_cli.planning.chain import gain, heavy_states
from gspnr_cli.planning.graphs import index_dtype
from gspnr_cli.planning.linear import lu_solve
from gspnr_cli.planning.mdp import MDP, maximal_end_components
from gspnr_cli.planning.options import METHODS
from gspnr_cli.planning.quotient import attractor, expand, leave_states, pi_transient, quotient, stay_or_first
from gspnr_cli.planning.solution import Solution

__all__ = ["AVERAGE_APERIODICITY", "AverageWave", "evaluate_average", "evaluate_average_bias", "heavy_states",
           "solve_average"]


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
    in_leave = internal & leave_states(mec, leave)[mdp.choice_state]
    if in_leave.any():
        mdp = replace(mdp, reward=np.where(in_leave, 0.0, mdp.reward))
    return _pi_average(mdp, maximize, epsilon, max_iterations or 10_000)


def evaluate_average(mdp: MDP, choice: np.ndarray) -> np.ndarray:
    """Exact long-run reward per unit of time of a fixed policy, per state (multichain).

    Bottom SCCs of the policy's chain are its recurrent classes; each has gain
    (pi . r) / (pi . tau) with pi its stationary distribution; a transient state's gain is the
    absorption-weighted mix, from one sparse solve.
    """
    return _gain(mdp, choice)[0]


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
        h[R] = np.atleast_1d(lu_solve(A.tocsc(), rhs))
    T = np.flatnonzero(~recurrent)
    if len(T):
        A = sp.identity(len(T), format="csc") - Ppi[T][:, T].tocsc()
        rhs = r[T] - tau[T] * g[T] + (Ppi[T][:, R] @ h[R] if len(R) else 0.0)
        h[T] = np.atleast_1d(lu_solve(A, rhs))
    return g, h


def _time_attractor(mdp: MDP) -> np.ndarray:
    """A starting policy whose every recurrent class lets time pass: states with a timed
    choice take it; the others move towards them."""
    timed = mdp.timed
    first_timed = np.minimum.reduceat(np.where(timed, np.arange(mdp.n_choices), mdp.n_choices),
                                      mdp.row_start[:-1])
    target = first_timed < mdp.n_choices
    choice = np.where(target, first_timed, -1).astype(np.int64)
    attractor(mdp, np.ones(mdp.n_choices, dtype=bool), target, choice)
    if (choice < 0).any():
        s = int(np.flatnonzero(choice < 0)[0])
        raise GspnrError(f"long-run average is undefined: from MDP state {s} time can never pass "
                         f"(a timeless trap)")
    return choice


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
    in_leave = leave_states(mec, leave)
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
            raise ParameterError(literal(
                f"long-run average is unbounded: from {_state_text(int(states[i]), describe)} the robots can "
                f"loop through immediate choices that earn {'positive' if maximize else 'negative'} reward "
                f"({mean[i]:.6g} per choice on average) without time passing, as often as they like between timed "
                f"steps; ") + "use {} discounted", "objective")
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
    in_leave = leave_states(mec, leave)
    zero = ~mdp.timed[mdp.row_start[:-1]] if n else np.zeros(0, dtype=bool)
    z_rows = _zero_time_levels(mdp, internal & ~in_leave[cs], zero, cs)
    if z_rows is None:
        return None
    timed = np.flatnonzero((mec >= 0) & ~zero).astype(index_dtype(n))
    t_rows = mdp.row_start[timed].astype(index_dtype(mdp.n_choices))  # one choice, internal when in a MEC
    P = mdp.P
    order = np.argsort(mec[timed], kind="stable")
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    m_starts = _group_starts(mec[timed][order])
    ref = timed[order][m_starts]
    slot = np.full(k, -1, dtype=index_dtype(n))  # MEC id -> its reference state's position in ref
    slot[mec[timed][order][m_starts]] = np.arange(len(m_starts))
    z_first = np.r_[_group_starts(cs[z_rows]), len(z_rows)].astype(index_dtype(len(z_rows) + 1))  # whole row groups
    z_state = cs[z_rows[z_first[:-1]]]
    del cs, order, m_starts, in_leave, zero  # the iteration holds only what it reads
    run, greedy, compiled = _sweepers(P, z_state, z_first, _compact_rows(P, z_rows), z_rows, timed, t_rows,
                                      slot[mec[timed]], n)
    stay = np.empty(len(t_rows))
    (row_self_loops.compiled if compiled else row_self_loops_numpy)(unsigned(P.indptr), unsigned(P.indices), P.data,
                                                                   unsigned(t_rows), unsigned(timed), stay)
    top = float(np.max(mdp.eta * (1.0 - stay), initial=0.0))
    del stay
    eta2 = min(mdp.eta, (1.0 + AVERAGE_APERIODICITY) * top) if top > 0 else mdp.eta
    scale = mdp.eta / eta2
    rt = scale * mdp.reward[t_rows]
    v = np.zeros(n)
    lo, hi = np.empty(len(ref)), np.empty(len(ref))
    z_r = np.asarray(mdp.reward[z_rows], dtype=np.float64)
    if not z_r.any():  # no reward on zero-time choices: none to add (the same bits)
        z_r = np.zeros(0)
    out = np.zeros(2)
    it, span = 0, np.inf
    while True:
        run(z_r, maximize, rt, float(scale), ref, v, lo, hi, min(50, max_iterations - it), eta2, epsilon, out)
        it, span = it + int(out[0]), float(out[1])
        if progress is not None and span > epsilon:
            progress(it, span)
        if span <= epsilon or it >= max_iterations:
            break
    # greedy zero-time choices for the final values (first best row), in backup order
    inner = np.full(n, -1, dtype=np.int64)
    inner[timed] = t_rows
    greedy(z_r, maximize, v, inner)
    del run, greedy, z_r, z_rows, z_state, z_first, v, rt, slot, timed, t_rows
    gain = np.zeros(k)
    if len(ref):
        gain[mec[ref]] = eta2 * (lo + hi) / 2.0
    Q, row_start, reward, origin, node = quotient(mdp, mec, internal, None, gain, ~leave)
    start = stay_or_first(origin, row_start)
    val, qchoice, _, _ = pi_transient(Q, row_start, reward, maximize, start)
    choice = expand(mdp, mec, internal, node, origin, qchoice, inner)
    return Solution(val[node], choice, it, span, "average", "value-iteration", maximize,
                    {"epsilon": epsilon, "eta_vi": eta2}, converged=bool(span <= epsilon))


def _sweepers(P: sp.csr_matrix, z_state, z_first, zero_rows: tuple, z_rows, timed, t_rows, t_mec, n: int):
    """How :func:`_lra_value_iteration`'s sweeps run (:func:`~gspnr_cli.planning.bellman.pick`:
    the compiled kernels, their numpy twin :class:`AverageWave`, or the interpreted loops; the
    same bits every way): ``(run, greedy, compiled)``, ``run(z_r, maximize, rt, scale, ref, v,
    lo, hi, sweeps, eta2, epsilon, out)`` as :func:`~gspnr_cli.planning.bellman.average_sweeps`
    and ``greedy(z_r, maximize, v, inner)`` as :func:`~gspnr_cli.planning.bellman.zero_time_greedy`
    with the other arguments bound (``zero_rows``: :func:`_compact_rows` of the zero-time rows)."""
    u = unsigned
    t_nnz = int((P.indptr[t_rows + 1].astype(np.int64) - P.indptr[t_rows]).sum())
    z_nnz = len(zero_rows[1])
    loop = len(z_state) + len(z_rows) + z_nnz + 3.0 * len(timed) + t_nnz + 3.0 * (int(t_mec.max(initial=-1)) + 1)
    floor = (z_nnz + 2.0 * len(z_rows) + t_nnz + 12.0 * len(timed)) * ENTRY
    sweep = pick(average_sweeps, loop, floor, lambda: AverageWave(P.indptr, P.indices, P.data, z_state, z_first,
                                                                  *zero_rows, z_rows, timed, t_rows, t_mec, n))
    if isinstance(sweep, AverageWave):
        return sweep.sweeps, sweep.greedy, False
    z_args, z_state, z_first = (u(zero_rows[0]), u(zero_rows[1]), *zero_rows[2:]), u(z_state), u(z_first)
    head = (u(P.indptr), u(P.indices), P.data, z_state, z_first, *z_args)
    tail, scratch = (u(timed), u(t_rows), u(t_mec)), np.empty(len(timed))
    compiled = sweep is not average_sweeps.py
    greedy_kernel = zero_time_greedy.compiled if compiled else zero_time_greedy.py
    widest = int(np.diff(z_first.astype(np.int64)).max(initial=0))

    def run(z_r, maximize, rt, scale, ref, v, lo, hi, sweeps, eta2, epsilon, out):
        sweep(*head, z_r, maximize, *tail, np.ascontiguousarray(rt, dtype=np.float64), scale, u(ref), v, scratch, lo,
              hi, sweeps, eta2, epsilon, out)

    def greedy(z_r, maximize, v, inner):
        greedy_kernel(*z_args, z_r, u(z_rows), z_state, z_first, maximize, v, inner, np.empty(widest))

    return run, greedy, compiled


class AverageWave:
    """:func:`~gspnr_cli.planning.bellman.average_sweeps` by numpy, bit for bit (the same ``v``,
    ``lo``, ``hi`` and ``out``), and :func:`~gspnr_cli.planning.bellman.zero_time_greedy`
    (:meth:`greedy`: the same ``v`` and ``inner``), for models too small to pay numba's start.
    The zero-time states are one :class:`~gspnr_cli.planning.bellman.Levels` pass in backup
    order; the timed states' sums go by position of their rows (longest first), as ``0.0 +
    P_1 v_1 + ...`` in CSR order; each MEC's least and largest change is one reduction.
    Arguments as the kernels' (``z_rows``: the zero-time rows' choices); a sweep costs about
    :meth:`cost` interpreted loop steps."""

    def __init__(self, indptr, indices, data, z_state, z_start, z_indptr, z_indices, z_data, z_unit: bool, z_rows,
                 t_state, t_row, t_mec, n: int):
        if z_unit:  # one entry of probability 1 a row: 0.0 + 1.0 v == 0.0 + v
            z_indptr, z_data = np.arange(len(z_indices) + 1), np.ones(len(z_indices))
        self.n = n
        self.zero = Levels(z_indptr, z_indices, z_data, None, z_start, z_state, n, False, False, z_rows)
        start = indptr[t_row].astype(np.int64)
        length = indptr[t_row + 1].astype(np.int64) - start
        rank = np.empty(len(t_row), dtype=np.int64)
        rank[np.argsort(-length, kind="stable")] = np.arange(len(t_row))  # rows longest first
        e_row = np.repeat(np.arange(len(t_row)), length)
        e_pos = np.arange(len(e_row)) - np.repeat(np.cumsum(length) - length, length)
        order = np.lexsort((rank[e_row], e_pos))
        at = start[e_row[order]] + e_pos[order]
        self.t_read, self.t_coef = indices[at].astype(np.int64), data[at]
        self.t_counts = [int(x) for x in np.bincount(e_pos)]
        self.t_rank, self.t_state, self.t_mec = rank, np.asarray(t_state).astype(np.int64), t_mec.astype(np.int64)
        self.m_order = np.argsort(self.t_mec, kind="stable")
        self.m_starts = np.flatnonzero(np.r_[True, np.diff(self.t_mec[self.m_order]) != 0]) if len(t_row) else \
            np.zeros(0, dtype=np.int64)
        self.calls = self.zero.calls + 20 + len(self.t_counts)
        self.elements = self.zero.nnz + 2 * len(z_rows) + len(self.t_read) + 12 * len(t_row)

    def cost(self) -> float:
        """Interpreted loop steps a sweep costs, about (as
        :meth:`~gspnr_cli.planning.bellman.Wavefront.cost`)."""
        return self.calls * CALL + self.elements * ENTRY

    def _values(self, v) -> np.ndarray:
        w = np.empty(2 * self.n if self.zero.old else self.n)
        w[:self.n] = v
        return w

    def sweeps(self, z_r, maximize: bool, rt, scale: float, ref, v, lo, hi, sweeps: int, eta2: float,
               epsilon: float, out) -> None:
        """As :func:`~gspnr_cli.planning.bellman.average_sweeps` with this plan's arrays, in place
        on ``v``, ``lo``, ``hi`` and ``out``."""
        n, w = self.n, self._values(v)
        better = np.greater if maximize else np.less
        ts, rest = self.t_state, 1.0 - scale
        done, span = 0, np.inf
        for _ in range(sweeps):
            if self.zero.old:
                w[n:] = w[:n]
            self.zero.run(w, z_r, False, better)
            x = w[ts]
            acc = np.zeros(len(ts))
            if len(self.t_read):
                terms = self.t_coef * w[self.t_read]
                k = 0
                for c in self.t_counts:
                    acc[:c] += terms[k:k + c]
                    k += c
            y = rt + scale * acc[self.t_rank] + rest * x
            # never -0.0 (y is not: acc starts from 0.0, scale > 0), so the least and largest
            # change of a MEC are the same bits in any order
            d = (y - x)[self.m_order]
            if len(d):
                lo[:] = np.fmin.reduceat(d, self.m_starts)
                hi[:] = np.fmax.reduceat(d, self.m_starts)
            w[ts] = y
            top = float(np.fmax.reduce(hi - lo, initial=0.0))
            w[ts] = y - w[ref][self.t_mec]
            span = (top if top > 0 else 0.0) * eta2
            done += 1
            if span <= epsilon:
                break
        v[:] = w[:n]
        out[0], out[1] = done, span

    def greedy(self, z_r, maximize: bool, v, inner) -> None:
        """As :func:`~gspnr_cli.planning.bellman.zero_time_greedy` with this plan's arrays, in
        place on ``v`` and ``inner``."""
        w = self._values(v)
        if self.zero.old:
            w[self.n:] = w[:self.n]
        self.zero.run(w, z_r, False, np.greater if maximize else np.less, inner, near=True)
        v[:] = w[:self.n]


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


def _gain(mdp: MDP, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gain per state, recurrent class per state (-1: transient), recurrent mask) of a fixed
    policy (:func:`gspnr_cli.planning.chain.gain`)."""
    g, cls, den = gain(mdp.P[choice].tocsr(), mdp.reward[choice], mdp.durations(choice))
    if (den <= 0).any():
        raise GspnrError("long-run average is undefined: the policy loops through immediate "
                         "choices forever without time passing")
    return g, cls.label, cls.label >= 0
