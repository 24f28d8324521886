"""Bellman sweeps over a row-group CSR MDP, one fused loop each (see :mod:`gspnr_cli.jit`).

A sweep reads each non-zero once: per state ``s``, per choice ``c`` of its row group
``row_start[s] : row_start[s+1]``, ``q_c = r_c + sum_k (P_k scale_c) v[j_k]`` (entries with
``j_k == s`` skipped when ``skip_self``: the self-loop-free operator of
:func:`~gspnr_cli.planning.solvers.solve_discounted`), the optimum over the group, and the
running minimum and maximum of the change of value, from which the caller's stopping bound
follows. States keep the state space's breadth-first numbering (no renumbering, so the
matrix keeps its locality); each sum starts from ``r_c`` and adds the entries in CSR order,
as scipy's CSR product does. Callers pass index arrays through :func:`unsigned`.
"""

from __future__ import annotations

import numpy as np

from gspnr_cli import jit

__all__ = ["average_sweeps", "gauss_seidel_sweeps", "largest_row_sum", "row_self_loops", "self_loops",
           "unit_successors", "unsigned", "zero_time_greedy"]


def unsigned(a: np.ndarray) -> np.ndarray:
    """A non-negative index array viewed as unsigned (same bytes): compiled loops over unsigned
    indices skip numba's negative-index wraparound, about a third of a sweep's time."""
    a = np.ascontiguousarray(a)
    return a.view(np.uint32 if a.dtype.itemsize == 4 else np.uint64)


@jit.kernel
def self_loops(indptr, indices, data, row_start, out):
    """Per choice ``c`` of state ``s``, its self-loop probability ``P[c, s]`` (0 without one;
    rows hold each column once)."""
    n = len(row_start) - 1
    for s in range(n):
        for c in range(row_start[s], row_start[s + 1]):
            d = 0.0
            for k in range(indptr[c], indptr[c + 1]):
                if indices[k] == s:
                    d = data[k]
            out[c] = d


@jit.kernel
def row_self_loops(indptr, indices, data, rows, states, out):
    """``out[i] = P[rows[i], states[i]]`` (0 without that entry; rows hold each column once)."""
    for i in range(len(rows)):
        c = rows[i]
        s = states[i]
        d = 0.0
        for k in range(indptr[c], indptr[c + 1]):
            if indices[k] == s:
                d = data[k]
        out[i] = d


@jit.kernel
def unit_successors(indptr, indices, data, rows, out):
    """``out[i]``: the successor of row ``rows[i]`` when every such row is one entry of
    probability 1; returns whether they all are (``out`` is partly written otherwise)."""
    for i in range(len(rows)):
        c = rows[i]
        k = indptr[c]
        if indptr[c + 1] - k != 1 or data[k] != 1.0:
            return False
        out[i] = indices[k]
    return True


@jit.kernel
def largest_row_sum(indptr, indices, data, row_start, scale, skip_self):
    """``max_c sum_k |P_k scale_c|`` over the choices (self-loops skipped when ``skip_self``)."""
    n = len(row_start) - 1
    top = 0.0
    for s in range(n):
        for c in range(row_start[s], row_start[s + 1]):
            acc = 0.0
            f = scale[c]
            for k in range(indptr[c], indptr[c + 1]):
                if skip_self and indices[k] == s:
                    continue
                acc += abs(data[k] * f)
            if acc > top:
                top = acc
    return top


@jit.kernel
def average_sweeps(indptr, indices, data, z_state, z_start, z_indptr, z_indices, z_data, z_unit, z_r, maximize,
                   t_state, t_row, t_mec, rt, scale, ref, v, new, lo, hi, sweeps, eta2, epsilon, out):
    """Up to ``sweeps`` sweeps of relative value iteration (see ``_lra_value_iteration``).

    Each sweep first solves the zero-time states ``z_state`` in their backup order (state
    ``z_state[i]`` takes the optimum over its rows ``z_start[i]:z_start[i+1]`` of ``(sum_k Z_k
    v[j_k]) + z_r``, in place; ``Z`` holds those states' rows of ``P`` in that order, so the
    sweep reads them sequentially; ``z_unit``: every row is one entry of probability 1, row
    ``p``'s successor ``z_indices[p]``, and ``z_indptr``, ``z_data`` are not read: the same
    bits, as ``0.0 + 1.0 x == 0.0 + x``; ``z_r`` empty: every such reward is 0, not added, the
    same bits again, as a sum started from ``0.0`` is never ``-0.0``), then backs up every
    timed state ``t_state[i]`` through its row ``t_row[i]`` (``new = rt + scale (sum_k P_k v[j_k]) + (1 - scale) x``,
    all from the values before this step), records per MEC ``t_mec[i]`` the min ``lo`` and max
    ``hi`` of ``new - x``, and makes the values relative to each MEC's reference state
    ``ref[m]``. Stops once ``eta2 * max(hi - lo) <= epsilon``; writes ``out = [sweeps, span]``.
    """
    nz = len(z_state)
    nt = len(t_state)
    nm = len(ref)
    has_r = len(z_r) > 0
    done = 0
    span = np.inf
    for _ in range(sweeps):
        for i in range(nz):
            best = 0.0
            for p in range(z_start[i], z_start[i + 1]):
                acc = 0.0
                if z_unit:
                    acc += v[z_indices[p]]
                else:
                    for k in range(z_indptr[p], z_indptr[p + 1]):
                        acc += z_data[k] * v[z_indices[k]]
                if has_r:
                    acc += z_r[p]
                if p == z_start[i] or (acc > best if maximize else acc < best):
                    best = acc
            v[z_state[i]] = best
        for m in range(nm):
            lo[m] = np.inf
            hi[m] = -np.inf
        for i in range(nt):
            c = t_row[i]
            acc = 0.0
            for k in range(indptr[c], indptr[c + 1]):
                acc += data[k] * v[indices[k]]
            x = v[t_state[i]]
            y = rt[i] + scale * acc + (1.0 - scale) * x
            new[i] = y
            d = y - x
            m = t_mec[i]
            if d < lo[m]:
                lo[m] = d
            if d > hi[m]:
                hi[m] = d
        for i in range(nt):
            v[t_state[i]] = new[i]
        span = 0.0
        for m in range(nm):
            new[m] = v[ref[m]]  # reuse: the reference values (nm <= nt)
            if hi[m] - lo[m] > span:
                span = hi[m] - lo[m]
        for i in range(nt):
            v[t_state[i]] -= new[t_mec[i]]
        span *= eta2
        done += 1
        if span <= epsilon:
            break
    out[0] = done
    out[1] = span


@jit.kernel
def gauss_seidel_sweeps(indptr, indices, data, row_start, r, scale, skip_self, maximize, v, choice, record,
                        sweeps, f_hi, epsilon, out):
    """Up to ``sweeps`` Gauss-Seidel sweeps in place, states from last to first (breadth-first
    numbering puts most successors after their predecessors, so most reads see this sweep's
    values); with ``record``, each state's optimal choice is written to ``choice``.

    With ``m``/``M`` the min/max over states of (value after - value before) in one sweep, the
    offsets are ``lo = m f_hi`` if ``m < 0`` else 0 and ``hi = M f_hi`` if ``M > 0`` else 0
    (``f_hi = b / (1 - b)``, ``b`` the largest row sum: see ``solve_discounted``). Stops once
    ``hi - lo <= epsilon``; writes ``out = [sweeps done, lo, hi]``.
    """
    n = len(row_start) - 1
    done = 0
    lo = 0.0
    hi = 0.0
    for _ in range(sweeps):
        m = np.inf
        big = -np.inf
        for s in range(n - 1, -1, -1):
            best = 0.0
            arg = row_start[s]
            for c in range(row_start[s], row_start[s + 1]):
                acc = r[c]
                f = scale[c]
                for k in range(indptr[c], indptr[c + 1]):
                    j = indices[k]
                    if skip_self and j == s:
                        continue
                    acc += (data[k] * f) * v[j]
                if c == row_start[s] or (acc > best if maximize else acc < best):
                    best = acc
                    arg = c
            d = best - v[s]
            v[s] = best
            if record:
                choice[s] = arg
            if d < m:
                m = d
            if d > big:
                big = d
        done += 1
        lo = m * f_hi if m < 0 else 0.0
        hi = big * f_hi if big > 0 else 0.0
        if hi - lo <= epsilon:
            break
    out[0] = done
    out[1] = lo
    out[2] = hi


@jit.kernel
def zero_time_greedy(z_ptr, z_idx, z_data, z_unit, z_r, z_rows, z_state, z_first, maximize, v, inner, q):
    """The zero-time states' greedy choices for the values ``v`` of the timed states, in backup
    order: state ``z_state[g]`` owns the rows ``z_first[g] : z_first[g + 1]`` of the compact
    copy ``z_ptr``/``z_idx``/``z_data`` (rewards ``z_r``, original choice indices ``z_rows``;
    ``z_unit`` and an empty ``z_r`` as in :func:`average_sweeps`).
    Per row ``q = r + (sum of P_k v[j_k] in CSR order from 0.0)`` (scipy's product, the same
    bits; ``q``: scratch for the most rows a state has); the state's ``best`` is the optimum
    of its rows (the first of equals), its choice the first row within ``1e-12 (1 + |best|)``
    of it, written to ``inner[state]``, and ``v[state] = best``. States read the values of
    states before them in backup order only."""
    has_r = len(z_r) > 0
    for g in range(len(z_state)):
        s = z_state[g]
        a = z_first[g]
        b = z_first[g + 1]
        best = 0.0
        for i in range(a, b):
            acc = 0.0
            if z_unit:
                acc += v[z_idx[i]]
            else:
                for k in range(z_ptr[i], z_ptr[i + 1]):
                    acc += z_data[k] * v[z_idx[k]]
            q[i - a] = z_r[i] + acc if has_r else acc
            if i == a or (q[i - a] > best if maximize else q[i - a] < best):
                best = q[i - a]
        tol = 1e-12 * (1.0 + abs(best))
        for i in range(a, b):
            if abs(q[i - a] - best) <= tol:
                inner[s] = z_rows[i]
                break
        v[s] = best
