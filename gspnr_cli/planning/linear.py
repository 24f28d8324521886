"""Sparse linear systems solved with a measured guarantee: SuperLU or Krylov, backward error checked.

One implementation for every fixed-policy value in the project (``gspnr evaluate``'s values,
transient systems and stationary distributions; the discounted value of a policy in
``gspnr solve``'s policy iteration and in the checks against Storm): :class:`LinearSystem`
solves ``A x = b`` exactly by sparse LU up to :data:`DIRECT_MAX_STATES` unknowns and by
Jacobi-scaled BiCGSTAB (GMRES when it breaks down) above, where LU fill-in makes a direct
solve take minutes (a 192,885-state discounted system: 83 s by LU). Every solution's normwise
backward error is measured; an iterative one worse than :data:`ACCEPT_ERROR` is refused.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError

__all__ = ["ACCEPT_ERROR", "DIRECT_MAX_STATES", "SOLVERS", "TARGET_ERROR", "LinearSystem", "Progress",
           "backward_error", "krylov", "lu_solve", "quiet"]

DIRECT_MAX_STATES = 20_000  # larger systems are solved iteratively (LU fill-in grows too fast)
TARGET_ERROR = 1e-14  # normwise backward error the Krylov solver iterates to
ACCEPT_ERROR = 1e-10  # the largest it may return
KRYLOV_ROUND, KRYLOV_ROUNDS, KRYLOV_CHECK = 1000, 20, 10  # iterations per round, rounds, check period
SOLVERS = ("auto", "direct", "iterative")

#: ``progress(phase, iteration, residual)``: what an evaluation is doing. ``phase`` names the step
#: (``"markov chain"``, ``"transient values: sparse LU"``, ``"stationary distribution: BiCGSTAB"``,
#: ...); ``iteration`` and ``residual`` (the normwise backward error of the current iterate) are
#: given by the iterative solvers every :data:`KRYLOV_CHECK` iterations, ``None`` otherwise.
Progress = Callable[[str, int | None, float | None], None]


def _spla():
    """``scipy.sparse.linalg``, imported on first use (0.1 s, with ``scipy.linalg``: a first solve
    of a small model needs no linear system)."""
    import scipy.sparse.linalg

    return scipy.sparse.linalg


def quiet(phase: str, iteration: int | None = None, residual: float | None = None) -> None:
    pass


class LinearSystem:
    """One sparse linear system ``A x = b`` (or ``A^T x = b``), solved exactly by SuperLU
    (factorized once, COLAMD ordering) or, past :data:`DIRECT_MAX_STATES` unknowns (or when
    asked), by Jacobi-scaled BiCGSTAB (:func:`krylov`). Every solution's normwise
    backward error ``|A x - b|_inf / (|A|_inf |x|_inf + |b|_inf)`` is measured and kept in
    :attr:`error` (the largest so far); an iterative solution worse than
    :data:`ACCEPT_ERROR` is refused."""

    def __init__(self, A: sp.spmatrix, solver: str, stats: dict, progress: Progress | None = None,
                 what: str = "linear system"):
        self.A = sp.csr_matrix(A, dtype=np.float64)
        self.progress = progress or quiet
        self.what = what
        n = self.A.shape[0]
        self.direct = solver == "direct" or (solver == "auto" and n <= DIRECT_MAX_STATES)
        self.stats = stats
        self._lu = None
        self._norm = float(abs(self.A).sum(axis=1).max()) if n else 0.0  # |A|_inf
        self._norm_t = float(abs(self.A).sum(axis=0).max()) if n else 0.0  # |A^T|_inf

    def solve(self, b: np.ndarray, trans: bool = False) -> np.ndarray:
        b = np.asarray(b, dtype=np.float64)
        if len(b) == 0:
            return b.copy()
        A = self.A.T.tocsr() if trans else self.A
        if self.direct:
            if self._lu is None:
                self.progress(f"{self.what}: sparse LU factorization ({len(b):,} unknowns)", None, None)
                self._lu = _spla().splu(self.A.tocsc())
            self.progress(f"{self.what}: sparse LU solve ({len(b):,} unknowns)", None, None)
            x = self._lu.solve(b, trans="T" if trans else "N")
        else:
            x = krylov(A, b, self._norm if not trans else self._norm_t, self.progress, self.what)
        err = backward_error(A, x, b, self._norm_t if trans else self._norm)
        self.stats["backward_error"] = max(self.stats.get("backward_error", 0.0), err)
        self.stats.setdefault("methods", [])
        if (m := "direct" if self.direct else "iterative") not in self.stats["methods"]:
            self.stats["methods"].append(m)
        if not self.direct and not err <= ACCEPT_ERROR:
            raise GspnrError(f"the iterative linear solve did not converge (backward error {err:.1e} > "
                             f"{ACCEPT_ERROR:g} on {len(b):,} unknowns)")
        return x


def krylov(A: sp.csr_matrix, b: np.ndarray, norm: float, progress: Progress | None = None,
            what: str = "linear system") -> np.ndarray:
    """BiCGSTAB on the Jacobi-scaled system, in rounds of :data:`KRYLOV_ROUND` iterations until
    the backward error reaches :data:`TARGET_ERROR` (a round that breaks down restarts from its
    iterate, slightly perturbed; the first starts from ones: a sparse right-hand side, like that
    of a stationary distribution, makes BiCGSTAB break down at once). ``progress`` gets the
    iteration count and the backward error every :data:`KRYLOV_CHECK` iterations."""
    if not np.any(b):
        return np.zeros(len(b))
    d = A.diagonal()
    if np.any(d == 0):
        raise GspnrError("internal: zero on the diagonal of an evaluation system")
    As = (sp.diags(1.0 / d) @ A).tocsr()
    bs = b / d
    rng = np.random.default_rng(0)
    x = np.ones(len(b))
    best = {"x": x, "err": backward_error(A, x, b, norm)}
    count = [0]
    report = progress or quiet
    method = ["BiCGSTAB"]
    report(f"{what}: {method[0]} ({len(b):,} unknowns)", 0, best["err"])

    def check(xk: np.ndarray) -> None:
        count[0] += 1
        if count[0] % KRYLOV_CHECK == 0:
            err = backward_error(A, xk, b, norm)
            report(f"{what}: {method[0]} ({len(b):,} unknowns)", count[0], err)
            if err < best["err"]:
                best.update(x=xk.copy(), err=err)
            if err <= TARGET_ERROR:
                raise _Converged

    for _ in range(KRYLOV_ROUNDS):
        try:
            with np.errstate(invalid="ignore", divide="ignore"):  # a breakdown is handled below
                x, info = _spla().bicgstab(As, bs, x0=x, rtol=0.0, atol=0.0, maxiter=KRYLOV_ROUND, callback=check)
        except _Converged:
            break
        if np.all(np.isfinite(x)):
            err = backward_error(A, x, b, norm)
            if err < best["err"]:
                best.update(x=x.copy(), err=err)
            if err <= TARGET_ERROR:
                break
        # breakdown or stagnation: restart from the best iterate, slightly perturbed
        x = best["x"] * (1.0 + 1e-9 * rng.standard_normal(len(b)))
        if _ >= 1 and best["err"] > ACCEPT_ERROR:
            break  # BiCGSTAB keeps breaking down: GMRES below (its residual never grows)
    if best["err"] > TARGET_ERROR:
        method[0] = "GMRES"
        try:
            x, _info = _spla().gmres(As, bs, x0=best["x"], rtol=0.0, atol=0.0, restart=min(len(b), 100),
                                  maxiter=KRYLOV_ROUNDS, callback=check, callback_type="x")
            if np.all(np.isfinite(x)):
                err = backward_error(A, x, b, norm)
                if err < best["err"]:
                    best.update(x=x.copy(), err=err)
        except _Converged:
            pass
    return best["x"]


class _Converged(Exception):
    pass


def backward_error(A: sp.csr_matrix, x: np.ndarray, b: np.ndarray, norm: float) -> float:
    """Normwise backward error ``|A x - b|_inf / (|A|_inf |x|_inf + |b|_inf)``."""
    return float(np.max(np.abs(A @ x - b))) / (norm * float(np.max(np.abs(x))) + float(np.max(np.abs(b))) + 1e-300)


def lu_solve(A: sp.spmatrix, b: np.ndarray) -> np.ndarray:
    """Solve a sparse system by LU (SuperLU, COLAMD ordering): exact up to rounding."""
    if A.shape[0] == 0:
        return np.zeros(0)
    return _spla().splu(sp.csc_matrix(A)).solve(np.asarray(b, dtype=np.float64))
