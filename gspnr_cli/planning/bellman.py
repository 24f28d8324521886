"""Bellman sweeps over a row-group CSR MDP, one fused loop each (see :mod:`gspnr_cli.jit`).

A sweep reads each non-zero once: per state ``s``, per choice ``c`` of its row group
``row_start[s] : row_start[s+1]``, ``q_c = r_c + sum_k (P_k scale_c) v[j_k]`` (entries with
``j_k == s`` skipped when ``skip_self``: the self-loop-free operator of
:func:`~gspnr_cli.planning.solvers.solve_discounted`), the optimum over the group, and the
running minimum and maximum of the change of value, from which the caller's stopping bound
follows. States keep the state space's breadth-first numbering (no renumbering, so the
matrix keeps its locality); each sum starts from ``r_c`` and adds the entries in CSR order,
as scipy's CSR product does. Callers pass index arrays through :func:`unsigned`.

For models too small to pay numba's start, :class:`Wavefront` runs the Gauss-Seidel sweeps by
numpy (one pass per dependency level of the states, :class:`Levels`; the same bits), and
:func:`self_loops_numpy`, :func:`row_self_loops_numpy` and :func:`largest_row_sum_numpy` the
one-pass helpers; :func:`pick` chooses how a solve's sweeps run (compiled, by numpy, or the loop).
"""

from __future__ import annotations

import math

import numpy as np

from typing import Callable

from gspnr_cli import jit

__all__ = ["CALL", "ENTRY", "SWEEPS", "Levels", "Wavefront", "average_sweeps", "dependency_levels", "gauss_seidel",
           "gauss_seidel_sweeps", "gs_compiles", "gs_loop_steps", "gs_wave_floor", "largest_row_sum",
           "largest_row_sum_numpy", "pick", "row_self_loops", "row_self_loops_numpy", "self_loops", "self_loops_numpy",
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


# --- the same sweeps by numpy, for models too small to pay numba's start (gspnr_cli.jit) -----------

def self_loops_numpy(indptr, indices, data, row_start, out):
    """:func:`self_loops` by numpy (the same values)."""
    row, state = _entry_rows(indptr, row_start)
    out[:] = 0.0
    hit = indices == state
    out[row[hit]] = data[hit]


def row_self_loops_numpy(indptr, indices, data, rows, states, out):
    """:func:`row_self_loops` by numpy (the same values)."""
    start = indptr[rows].astype(np.int64)
    length = indptr[rows + 1].astype(np.int64) - start
    which = np.repeat(np.arange(len(rows)), length)
    at = np.repeat(start - np.cumsum(length) + length, length) + np.arange(int(length.sum()))
    hit = indices[at] == states[which]
    out[:] = 0.0
    out[which[hit]] = data[at[hit]]


def largest_row_sum_numpy(indptr, indices, data, row_start, scale, skip_self) -> float:
    """:func:`largest_row_sum` by numpy, bit for bit: each row's sum is added in CSR order from
    0.0, one position of the rows at a time."""
    row, state = _entry_rows(indptr, row_start)
    keep = ~(indices == state) if skip_self else np.ones(len(indices), dtype=bool)
    acc = np.zeros(len(indptr) - 1)
    terms = np.abs(data * scale[row])
    ent, pos = np.flatnonzero(keep), _positions(row, keep)
    for p in range(int(pos.max(initial=-1)) + 1):
        at = ent[pos[ent] == p]
        acc[row[at]] += terms[at]  # (each row once per position)
    return float(np.fmax.reduce(acc, initial=0.0))


def _entry_rows(indptr, row_start) -> tuple[np.ndarray, np.ndarray]:
    """Per non-zero its row (choice) and the state (row group) of that row."""
    row = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr.astype(np.int64)))
    state = np.repeat(np.arange(len(row_start) - 1), np.diff(row_start.astype(np.int64)))
    return row, state[row]


def _positions(row: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Per non-zero kept, its position among the kept non-zeros of its row (0, 1, ...; CSR order)."""
    k = np.cumsum(keep) - keep  # kept before this entry, overall
    first = np.searchsorted(row, row)  # the row's first entry (rows are sorted)
    return k - k[first]


def dependency_levels(n: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Per node its level for the edges ``src -> dst`` (acyclic: in :class:`Wavefront`
    ``dst > src``): 0 without an edge, else one more than the highest level of its ``dst``
    (the longest path from it)."""
    level = np.zeros(n, dtype=np.int64)
    if len(src) == 0:
        return level
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    starts = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
    heads = src[starts]
    while True:
        up = np.maximum.reduceat(level[dst] + 1, starts)
        if np.array_equal(up, level[heads]):
            return level
        level[heads] = up


class Levels:
    """One in-place pass over row groups by numpy, a dependency level at a time: the engine of
    :class:`Wavefront` and :class:`~gspnr_cli.planning.average.AverageWave`.

    Group ``g`` owns the rows ``row_start[g] : row_start[g + 1]`` of the CSR ``indptr``,
    ``indices`` (entry ``k`` of row ``c`` weighted ``data[k] scale[c]``, or ``data[k]`` without
    ``scale``; with ``skip_self``, entries on the group's own state left out) and writes state
    ``target[g]``. A pass takes the groups in order (``backward``: last to first), as the loops
    do: a group reads the states written by the groups before it as they are now, and the
    others as they were before the pass. Values live in ``w``: ``w[:n]`` now, ``w[n:]`` a copy
    from before the pass (read only when :attr:`old`). The groups of one level
    (:func:`dependency_levels` over the reads of earlier groups' states) read none of each
    other's states, so each level is one numpy pass, lowest first. A row's sum adds the terms
    in CSR order (one position of the rows at a time) to ``r_c`` (``r_first``), or to 0.0 and
    then ``r_c``; a group's value is that of its first best row, 0.0 without rows. ``ids[c]``:
    what a pass records for row ``c`` (default ``c``)."""

    def __init__(self, indptr, indices, data, scale, row_start, target, n: int, backward: bool, skip_self: bool,
                 ids=None):
        G = len(row_start) - 1
        row, grp = _entry_rows(indptr, row_start)
        target = np.asarray(target).astype(np.int64)
        j = indices.astype(np.int64)
        keep = ~(j == target[grp]) if skip_self else np.ones(len(j), dtype=bool)
        writer = np.full(n, -1, dtype=np.int64)
        writer[target] = np.arange(G)
        by = writer[j]
        now = (by > grp) if backward else ((by >= 0) & (by < grp))  # written earlier in the pass
        level = dependency_levels(G, grp[keep & now], by[keep & now])
        self.levels = int(level.max(initial=-1)) + 1
        n_ch = np.diff(row_start.astype(np.int64))
        c_grp = np.repeat(np.arange(G), n_ch)
        length = np.bincount(row[keep], minlength=len(indptr) - 1)
        # rows by level, longest first; groups by level, most rows first (prefixes per position)
        c_order = np.lexsort((-length, level[c_grp]))
        rank = np.empty(len(c_order), dtype=np.int64)
        c_lv = level[c_grp[c_order]]
        c_bounds = np.searchsorted(c_lv, np.arange(self.levels + 1))
        rank[c_order] = np.arange(len(c_order)) - c_bounds[c_lv]
        g_order = np.lexsort((-n_ch, level))
        g_bounds = np.searchsorted(level[g_order], np.arange(self.levels + 1))
        ent = np.flatnonzero(keep)
        pos = _positions(row, keep)[ent]
        e_lv = level[grp[ent]]
        e_order = np.lexsort((rank[row[ent]], pos, e_lv))
        ent, pos, e_lv = ent[e_order], pos[e_order], e_lv[e_order]
        e_bounds = np.searchsorted(e_lv, np.arange(self.levels + 1))
        read = np.where(now[ent] | (by[ent] < 0), j[ent], j[ent] + n)  # now, or before the pass
        self.old = bool((read >= n).any())
        coef = data[ent] * scale[row[ent]] if scale is not None else data[ent]
        ids = np.arange(len(indptr) - 1) if ids is None else np.asarray(ids).astype(np.int64)
        rs = row_start.astype(np.int64)
        self.plan = [self._level(rs, n_ch, rank, ids, target, read[e_bounds[L]:e_bounds[L + 1]],
                                 coef[e_bounds[L]:e_bounds[L + 1]], pos[e_bounds[L]:e_bounds[L + 1]],
                                 c_order[c_bounds[L]:c_bounds[L + 1]], g_order[g_bounds[L]:g_bounds[L + 1]])
                     for L in range(self.levels)]
        self.calls = sum(5 + len(p[3]) + 3 * len(p[6]) for p in self.plan)  # numpy calls of a pass
        self.nnz = len(ent)

    @staticmethod
    def _level(row_start, n_ch, rank, ids, target, read, coef, pos, cs, groups) -> tuple:
        """One level's plan: its entries' reads and coefficients (by position, then row), its
        rows ``cs`` (longest first), the entries per position, its groups' states (most rows
        first), their first rows' ids, and per row position ``q`` the groups having one: how
        many, where their ``q``-th row is among ``cs``, and its id."""
        ch = n_ch[groups]
        picks = [(int((ch > q).sum()), rank[row_start[groups[ch > q]] + q], ids[row_start[groups[ch > q]] + q])
                 for q in range(int(ch.max(initial=0)))]
        return (read, coef, cs, [int(x) for x in np.bincount(pos)], target[groups], ids[row_start[groups]], picks)

    def run(self, w, r, r_first: bool, better, choice=None, near: bool = False) -> None:
        """One pass on ``w`` (see the class) with the rows' rewards ``r`` (not added when empty
        and not ``r_first``); with ``choice``, each group's row id is written to
        ``choice[state]``: its first best row, or with ``near`` its first row within
        ``1e-12 (1 + |best|)`` of the best (:func:`zero_time_greedy`'s rule)."""
        for read, coef, cs, counts, states, first, picks in self.plan:
            acc = r[cs] if r_first else np.zeros(len(cs))
            if len(read):
                terms = coef * w[read]
                k = 0
                for c in counts:
                    acc[:c] += terms[k:k + c]
                    k += c
            if not r_first and len(r):
                acc += r[cs]
            best, arg = _first_best(acc, first, picks, better, choice is not None and not near)
            w[states] = best
            if choice is not None:
                choice[states] = _first_near(acc, best, first, picks) if near else arg


def _first_best(acc, first, picks, better, record: bool):
    """Per group of a level, its first best row's value (0.0 without rows) and, with
    ``record``, that row: the rows in order, each replacing the best so far only when strictly
    better, as the loops do."""
    if not picks:
        return np.zeros(len(first)), first
    m0, where0, orig0 = picks[0]
    if m0 == len(first):
        best, arg = acc[where0], orig0
    else:
        best, arg = np.zeros(len(first)), first.copy()
        best[:m0], arg[:m0] = acc[where0], orig0
    for m, where, orig in picks[1:]:
        cand = acc[where]
        up = better(cand, best[:m])
        np.copyto(best[:m], cand, where=up)
        if record:
            arg = arg.copy() if arg is orig0 else arg
            np.copyto(arg[:m], orig, where=up)
    return best, arg


def _first_near(acc, best, first, picks):
    """Per group of a level, its first row within ``1e-12 (1 + |best|)`` of ``best``."""
    tol = 1e-12 * (1.0 + np.abs(best))
    arg, found = first.copy(), np.zeros(len(first), dtype=bool)
    for m, where, orig in picks:
        hit = ~found[:m] & (np.abs(acc[where] - best[:m]) <= tol[:m])
        arg[:m][hit] = orig[hit]
        found[:m] |= hit
    return arg


class Wavefront:
    """:func:`gauss_seidel_sweeps` by numpy, bit for bit: the same values, choices and ``out``.

    A sweep updates the states last to first; state ``s`` reads this sweep's values of the
    states after it and the last sweep's of the others. So the states of one *level* (see
    :func:`dependency_levels`: a state's level is above those of the states after it that it
    reads) do not read each other, and a sweep is one numpy pass per level, lowest first
    (:class:`Levels`), reading a copy of the last sweep's values for ``j <= s``. Each choice's
    sum starts from ``r_c`` and adds ``(P_k scale_c) v[j_k]`` in CSR order (one position of the
    rows at a time), each state keeps the first of its best choices, as the loop does. Built
    once per matrix (a few sorts); a sweep costs about :meth:`cost` interpreted loop steps."""

    def __init__(self, indptr, indices, data, row_start, scale, skip_self: bool):
        self.n = len(row_start) - 1
        self.pass_ = Levels(indptr, indices, data, scale, row_start, np.arange(self.n), self.n, True, skip_self)
        self.levels, self.nnz = self.pass_.levels, self.pass_.nnz
        self.calls = self.pass_.calls + 4

    def cost(self) -> float:
        """The work units (:mod:`gspnr_cli.jit`'s) a sweep costs, about (a numpy call ~
        :data:`CALL` units, a non-zero ~ :data:`ENTRY`)."""
        return self.calls * CALL + (self.nnz + 2 * self.n) * ENTRY

    def sweeps(self, r, maximize: bool, v, choice, record: bool, sweeps: int, f_hi: float, epsilon: float,
               out) -> None:
        """As :func:`gauss_seidel_sweeps` with this matrix's ``r``, in place on ``v``, ``choice``, ``out``."""
        n = self.n
        w = np.empty(2 * n)  # this sweep's values, then the last sweep's
        w[:n] = v
        better = np.greater if maximize else np.less
        done, lo, hi = 0, 0.0, 0.0
        for _ in range(sweeps):
            w[n:] = w[:n]
            self.pass_.run(w, r, True, better, choice if record else None)
            done += 1
            d = w[:n] - w[n:]  # each state's change (every state is updated once a sweep)
            m, big = float(np.fmin.reduce(d, initial=np.inf)), float(np.fmax.reduce(d, initial=-np.inf))
            lo = m * f_hi if m < 0 else 0.0
            hi = big * f_hi if big > 0 else 0.0
            if hi - lo <= epsilon:
                break
        v[:] = w[:n]
        out[0], out[1], out[2] = done, lo, hi


# --- how to run a solve's sweeps: compiled, by numpy or the loop, whichever costs least -----------

SWEEPS = 300  # the sweeps a solve is expected to take, for the choice of how to run them (96-420 on the
# shipped models and bench/families.py's at gamma 0.99: solve's --json "iterations")
CALL = 4.5  # work units (jit's, ~0.2 us) a small numpy call costs (measured ~0.9 us a call)
ENTRY = 0.03  # ... and one element of a numpy pass (measured 3.7-6 ns an element in Wavefront's passes)


def pick(kernel: jit.Kernel, loop: float, floor: float, build: Callable):
    """How to run a solve's sweeps: ``kernel`` compiled once ``SWEEPS`` sweeps of the cheaper of
    the interpreted loop (``loop`` steps a sweep, :data:`gspnr_cli.jit.LOOP_STEP` units each)
    and its numpy twin (``build()``, costing ``cost()`` units a sweep, at least ``floor``) reach
    :func:`gspnr_cli.jit.compiles_from` (numba's start is then worth paying), else the twin or
    ``kernel.py``, whichever costs less."""
    edge, loop = jit.compiles_from(), loop * jit.LOOP_STEP
    if min(loop, floor) * SWEEPS >= edge:
        return kernel.compiled
    twin = build()
    if min(loop, twin.cost()) * SWEEPS >= edge:
        return kernel.compiled
    return twin if twin.cost() < loop else kernel.py


def gs_loop_steps(idx: tuple) -> float:
    """Interpreted loop steps of one sweep of :func:`gauss_seidel_sweeps` on ``idx = (indptr,
    indices, data, row_start)`` (per non-zero, choice and state)."""
    return float(len(idx[1]) + len(idx[0]) + len(idx[3]))


def gs_wave_floor(idx: tuple) -> float:
    """A lower bound of :meth:`Wavefront.cost` (its per-element part), known before building it."""
    return (len(idx[1]) + 2.0 * (len(idx[3]) - 1)) * ENTRY


def gs_compiles(idx: tuple) -> bool:
    """Whether :func:`gauss_seidel` will run compiled whatever the scale (known before it: the
    one-pass helpers then run compiled too)."""
    return min(gs_loop_steps(idx) * jit.LOOP_STEP, gs_wave_floor(idx)) * SWEEPS >= jit.compiles_from()


def gauss_seidel(idx: tuple, scale: np.ndarray, skip_self: bool) -> tuple[Callable, bool]:
    """:func:`gauss_seidel_sweeps` on the matrix ``idx`` with ``scale`` and ``skip_self``, run as
    :func:`pick` says: ``(run, compiled)``, ``run(r, maximize, v, choice, record, sweeps, f_hi,
    epsilon, out)`` the kernel's call with those arguments bound (the same bits every way). A
    run that starts interpreted goes compiled once the sweeps it still needs, expected from how
    fast its bound's width shrank over the last call (:func:`_sweeps_left`), would cost the
    interpreter :func:`gspnr_cli.jit.compiles_from` units (a solve that needs many more sweeps
    than :data:`SWEEPS` pays numba's start then, and one that is nearly done does not)."""
    sweep = pick(gauss_seidel_sweeps, gs_loop_steps(idx), gs_wave_floor(idx),
                 lambda: Wavefront(*idx, scale, skip_self))

    def run_compiled(r, maximize, *rest):
        gauss_seidel_sweeps.compiled(*idx, r, scale, skip_self, maximize, *rest)

    wave = isinstance(sweep, Wavefront)
    if not wave and sweep is not gauss_seidel_sweeps.py:
        return run_compiled, True
    cost = sweep.cost() if wave else gs_loop_steps(idx) * jit.LOOP_STEP
    seen = {"width": None, "left": 0.0, "compiled": False}  # the last call's width, the sweeps still expected

    def run(r, maximize, v, choice, record, sweeps, f_hi, epsilon, out):
        seen["compiled"] = seen["compiled"] or seen["left"] * cost >= jit.compiles_from()
        if seen["compiled"]:
            run_compiled(r, maximize, v, choice, record, sweeps, f_hi, epsilon, out)
        elif wave:
            sweep.sweeps(r, maximize, v, choice, record, sweeps, f_hi, epsilon, out)
        else:
            sweep(*idx, r, scale, skip_self, maximize, v, choice, record, sweeps, f_hi, epsilon, out)
        width = float(out[2] - out[1])
        seen["left"] = _sweeps_left(seen["width"], width, int(out[0]), epsilon)
        seen["width"] = width

    return run, False


def _sweeps_left(before: float | None, after: float, sweeps: int, epsilon: float) -> float:
    """The sweeps a solve still needs, expected from its bound's width ``before`` and ``after``
    its last ``sweeps`` (the width shrinks geometrically): 0 once within ``epsilon``, and when
    nothing is known (before two calls, or no ``epsilon`` to reach: the caller stops the sweeps
    itself), infinite when the width does not shrink."""
    if not epsilon > 0 or after <= epsilon or before is None or sweeps <= 0 or not before > 0:
        return 0.0
    if not after < before:
        return math.inf
    rate = (after / before) ** (1.0 / sweeps)
    return math.log(epsilon / after) / math.log(rate) if rate > 0 else 0.0
