"""Deterministic immediate states folded into their predecessors, for discounted value iteration.

A deterministic immediate state has one choice, no duration and one successor ``j != s`` (an
action or a lone immediate firing): its discounted value is ``r + gamma p v[j]``. Followed
along chains (pointer doubling), ``v[s] = R[s] + G[s] v[t[s]]`` with ``t[s]`` the first kept
state and ``G[s]`` the chain's ``gamma^k`` times its probabilities. Every entry ``(c, j, p)``
of a kept choice into a folded ``j`` becomes ``(c, t[j], p G[j])`` and adds ``gamma p R[j]``
to ``r_c``: the same values, each hop still discounted by ``gamma``, rows summing to at most 1.

The folded matrix is written by one pass over the kept rows (:func:`_fold_rows`, compiled for
large models), each row's entries merged as ``scipy.sparse``'s ``sum_duplicates`` does, so
the result is the same, bit for bit, as building it with scipy (:func:`_fold_scipy`, the
reference, also taken for the rare long row that scipy's unstable sort might sum in another
order); it holds the folded matrix and a few arrays per state, where scipy's way held
several copies of every non-zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gspnr_cli import jit
from gspnr_cli.planning.graphs import choice_states, index_dtype
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.bellman import unsigned

__all__ = ["Fold", "fold_deterministic"]


@dataclass(frozen=True, eq=False)
class Fold:
    """The MDP with its deterministic immediate states folded away (kept states renumbered in
    their order): ``keep[state]``, ``rows`` (kept choice -> original choice), ``P``,
    ``row_start``, ``reward`` of the kept choices; per folded state ``gone[i]`` its first kept
    state ``target[i]`` and ``v[gone[i]] = R[i] + G[i] v[target[i]]``."""

    keep: np.ndarray
    rows: np.ndarray
    P: sp.csr_matrix
    row_start: np.ndarray
    reward: np.ndarray
    gone: np.ndarray
    target: np.ndarray
    R: np.ndarray
    G: np.ndarray

    def values(self, kept_values: np.ndarray) -> np.ndarray:
        """Every original state's value from the kept states' values (exact)."""
        values = np.empty(len(self.keep))
        values[self.keep] = kept_values
        values[self.gone] = self.R + self.G * values[self.target]
        return values


def fold_deterministic(mdp: MDP, gamma: float, merge: bool = True) -> Fold | None:
    """:class:`Fold` of ``mdp`` for discount ``gamma``, or ``None`` when nothing folds (or the
    chains do not end: a timeless trap). The folded matrix is written by :func:`_fold_rows`
    when it runs compiled, by scipy otherwise or without ``merge`` (the same bits; the tests
    compare the two)."""
    P, n = mdp.P, mdp.n_states
    first = mdp.row_start[:-1]
    cnt = np.diff(mdp.row_start)
    fold = (cnt == 1) & ~mdp.timed[first] & (np.diff(P.indptr)[first] == 1)
    succ = np.asarray(P.indices[P.indptr[first]], dtype=np.int64)
    fold &= succ != np.arange(n)
    if not fold.any():
        return None
    target = np.where(fold, succ, np.arange(n))
    del succ
    R = np.where(fold, mdp.reward[first], 0.0)
    G = np.where(fold, gamma * P.data[P.indptr[first]], 1.0)
    for _ in range(64):  # pointer doubling: chains of length up to 2^64
        e = np.flatnonzero(fold & fold[target])
        if not len(e):
            break
        te = target[e]
        R[e], G[e], target[e] = R[e] + G[e] * R[te], G[e] * G[te], target[te]
    else:
        return None
    keep = ~fold
    new = (np.cumsum(keep) - 1).astype(index_dtype(n))
    rows = np.flatnonzero(keep[choice_states(mdp.row_start)]).astype(index_dtype(len(mdp.reward)))
    row_start = np.r_[0, np.cumsum(cnt[keep])].astype(np.int64)
    compiled = 4.0 * mdp.P.nnz >= jit.compiles_from()  # interpreted, scipy's vector passes are faster
    built = _fold_kernel(mdp, gamma, fold, new, target, R, G, rows) if merge and compiled else None
    if built is None:
        built = _fold_scipy(mdp, gamma, fold, new, target, R, G, rows)
    Pf, reward = built
    gone = np.flatnonzero(fold).astype(index_dtype(n))
    return Fold(keep, rows, Pf, row_start, reward, gone, target[gone].astype(gone.dtype), R[gone], G[gone])


def _fold_scipy(mdp: MDP, gamma: float, fold, new, target, R, G, rows) -> tuple[sp.csr_matrix, np.ndarray]:
    """The folded rows and rewards by scipy: each entry mapped, then ``sum_duplicates``."""
    sub = mdp.P[rows]
    col = sub.indices
    folded = fold[col]
    entry_row = np.repeat(np.arange(len(rows)), np.diff(sub.indptr))
    reward = mdp.reward[rows] + gamma * np.bincount(entry_row, weights=np.where(folded, sub.data * R[col], 0.0),
                                                    minlength=len(rows))
    data = np.where(folded, sub.data * G[col], sub.data)
    Pf = sp.csr_matrix((data, new[target[col]].astype(col.dtype), sub.indptr), shape=(len(rows), int(new[-1]) + 1))
    Pf.sum_duplicates()
    return Pf, reward


def _fold_kernel(mdp: MDP, gamma: float, fold, new, target, R, G, rows) -> tuple[sp.csr_matrix, np.ndarray] | None:
    """The folded rows and rewards by :func:`_fold_rows`; ``None`` for a row it cannot merge
    as scipy does (the caller asks scipy)."""
    P = mdp.P
    nnz = P.nnz
    dt = index_dtype(max(nnz, len(new)) + 1)
    indptr, indices, data = np.empty(len(rows) + 1, dtype=dt), np.empty(nnz, dtype=dt), np.empty(nnz)
    reward = np.empty(len(rows))
    col = np.ascontiguousarray(new[target])  # each state's column in the folded matrix
    end = _fold_rows.for_work(4.0 * nnz)(unsigned(P.indptr), unsigned(P.indices), P.data, unsigned(rows), fold, col,
                                         R, G, np.asarray(mdp.reward, dtype=np.float64), gamma, indptr, indices,
                                         data, reward)
    if end < 0:
        return None
    indices.resize(end, refcheck=False)
    data.resize(end, refcheck=False)
    Pf = sp.csr_matrix((data, indices, indptr), shape=(len(rows), int(new[-1]) + 1))
    Pf.has_canonical_format = True  # rows sorted, columns unique: as sum_duplicates leaves them
    return Pf, reward


@jit.kernel
def _fold_rows(indptr, indices, data, rows, fold, col, R, G, reward, gamma, out_ptr, out_idx, out_data, out_reward):
    """Write the folded row of each kept choice ``rows[i]``: entry ``(j, p)`` becomes ``(col[j],
    p G[j])`` when ``j`` is folded, ``(col[j], p)`` otherwise; ``out_reward[i] = reward[c] +
    gamma sum p R[j]`` over the folded entries in CSR order (as ``np.bincount`` sums). Each row
    is then sorted by column, stably, and equal columns summed in that order (zeros kept), as
    ``sum_duplicates`` does for rows of up to 16 entries; returns the entries written, or -1 for
    a longer row with 3 or more entries in one column (scipy's sort may reorder those)."""
    pos = 0
    for i in range(len(rows)):
        c = rows[i]
        start = pos
        out_ptr[i] = pos
        acc = 0.0
        for k in range(indptr[c], indptr[c + 1]):
            j = indices[k]
            p = data[k]
            out_idx[pos] = col[j]
            if fold[j]:
                acc += p * R[j]
                out_data[pos] = p * G[j]
            else:
                out_data[pos] = p
            pos += 1
        out_reward[i] = reward[c] + gamma * acc
        for a in range(start + 1, pos):  # stable insertion sort by column
            x_col = out_idx[a]
            x = out_data[a]
            b = a - 1
            while b >= start and out_idx[b] > x_col:
                out_idx[b + 1] = out_idx[b]
                out_data[b + 1] = out_data[b]
                b -= 1
            out_idx[b + 1] = x_col
            out_data[b + 1] = x
        out = start
        a = start
        while a < pos:
            x_col = out_idx[a]
            x = out_data[a]
            g = a
            a += 1
            while a < pos and out_idx[a] == x_col:
                x += out_data[a]
                a += 1
            if a - g >= 3 and pos - start > 16:
                return -1
            out_idx[out] = x_col
            out_data[out] = x
            out += 1
        pos = out
    out_ptr[len(rows)] = pos
    return pos
