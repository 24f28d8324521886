"""The Markov chain of a fixed policy: its recurrent classes, their stationary vectors and the
long-run reward per unit of time (gain) of every state.

One implementation for ``solve``'s policy evaluation (:func:`gspnr_cli.planning.average.evaluate_average`,
policy iteration) and for ``evaluate`` (:mod:`gspnr_cli.evaluation`, which adds throughputs,
tokens and the checks for zeno loops). A chain here is a states x states CSR matrix ``P``
(rows sum to 1), a reward ``r`` and a model time ``tau`` per step (semi-Markov form: a class's
gain is ``(pi . r) / (pi . tau)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gspnr_cli.planning.linear import LinearSystem, Progress

__all__ = ["Classes", "recurrent_classes", "heavy_states", "stationary", "transient_system", "gain"]


@dataclass(frozen=True, eq=False)
class Classes:
    """The recurrent classes of a chain: ``label`` per state (its class, -1 when transient),
    their number ``k``, and ``first``: each class's smallest state."""

    label: np.ndarray
    k: int
    first: np.ndarray


def recurrent_classes(P: sp.csr_matrix) -> Classes:
    """Bottom strongly connected components of ``P`` (numbered by their smallest state)."""
    from scipy.sparse.csgraph import connected_components

    n = P.shape[0]
    if n == 0:
        return Classes(np.zeros(0, dtype=np.int64), 0, np.zeros(0, dtype=np.int64))
    n_scc, scc = connected_components(P, directed=True, connection="strong")
    coo = P.tocoo()
    out = scc[coo.row] != scc[coo.col]
    leaks = np.zeros(n_scc, dtype=bool)
    leaks[scc[coo.row[out]]] = True
    rec = ~leaks[scc]
    ids = np.unique(scc[rec])
    first = np.full(n_scc, n, dtype=np.int64)
    np.minimum.at(first, scc, np.arange(n))
    ids = ids[np.argsort(first[ids], kind="stable")]
    remap = np.full(n_scc, -1, dtype=np.int64)
    remap[ids] = np.arange(len(ids))
    return Classes(remap[scc], len(ids), first[ids])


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


def stationary(P: sp.csr_matrix, R: np.ndarray, label_R: np.ndarray, first_R: np.ndarray, solver: str = "auto",
               stats: dict | None = None, progress: Progress | None = None) -> np.ndarray:
    """Stationary vectors of all recurrent classes at once (``R``: their states; ``label_R``:
    each one's class), scaled to 1 at one state ``f`` of each class (``first_R``, positions in
    ``R``): the others ``U`` satisfy ``pi_U = pi_F P_FU + pi_U P_UU`` (classes are closed), i.e.
    ``(I - P_UU)^T pi_U = P_FU^T 1``, non-singular since every class returns to ``f`` for sure
    (``pi_U`` is the expected number of visits between two visits to ``f``)."""
    nR = len(R)
    pi = np.ones(nR)
    is_first = np.zeros(nR, dtype=bool)
    is_first[first_R] = True
    U = np.flatnonzero(~is_first)
    if len(U):
        PR = P[R][:, R].tocsr()
        rhs = np.asarray(PR[first_R][:, U].sum(axis=0)).ravel()
        sys_ = LinearSystem(sp.identity(len(U), format="csr") - PR[U][:, U], solver, {} if stats is None else stats,
                            progress, "stationary distribution")
        pi[U] = np.maximum(sys_.solve(rhs, trans=True), 0.0)  # rounding can leave tiny negatives
    return pi


def transient_system(P: sp.csr_matrix, T: np.ndarray, solver: str = "auto", stats: dict | None = None,
                     progress: Progress | None = None, what: str = "transient states") -> LinearSystem:
    """``I - P_TT`` (non-singular: the chain leaves the transient states ``T`` for sure)."""
    return LinearSystem(sp.identity(len(T), format="csr") - P[T][:, T], solver, {} if stats is None else stats,
                        progress, what)


def gain(P: sp.csr_matrix, r: np.ndarray, tau: np.ndarray, solver: str = "auto"
         ) -> tuple[np.ndarray, Classes, np.ndarray]:
    """``(g, classes, den)``: the gain of every state, the chain's recurrent classes and, per
    class, ``pi . tau`` (time per visit to its pinned state; a class where it is 0 loops
    without time passing: its gain is left 0 here, the callers refuse it). A recurrent state's
    gain is its class's ``(pi . r) / (pi . tau)``; a transient state's the absorption-weighted
    mix, ``(I - P_TT) g_T = P_TR g_R``."""
    cls = recurrent_classes(P)
    g = np.zeros(P.shape[0])
    rec = cls.label >= 0
    R, T = np.flatnonzero(rec), np.flatnonzero(~rec)
    den = np.zeros(cls.k)
    if len(R):
        lab = cls.label[R]
        pi = stationary(P, R, lab, heavy_states(P[R][:, R].tocsr(), lab), solver)
        num = np.bincount(lab, weights=pi * r[R], minlength=cls.k)
        den = np.bincount(lab, weights=pi * tau[R], minlength=cls.k)
        g[R] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)[lab]
    if len(T):
        g[T] = transient_system(P, T, solver, what="absorption").solve(P[T][:, R] @ g[R] if len(R) else np.zeros(len(T)))
    return g, cls, den
