"""Hashes of markings for the exploration's hash table: linear, so a successor's hash is its
parent's plus its transition's."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["HashCollision", "MarkingHasher"]


class HashCollision(Exception):
    pass


class MarkingHasher:
    """Two independent linear 64-bit hashes of markings, so successor hashes are parent hash
    plus transition hash (no pass over the places per successor). ``h1`` (mixed) is the
    lookup key; ``h2`` tells apart markings whose ``h1`` collide (a collision of both, below
    1e-20 for a billion markings, is the only way two markings could be merged)."""

    def __init__(self, n_places: int, seed: int):
        rng = np.random.default_rng(seed)
        self.m1 = rng.integers(1, 2**63, size=n_places, dtype=np.uint64) * np.uint64(2) + np.uint64(1)
        self.m2 = rng.integers(1, 2**63, size=n_places, dtype=np.uint64) * np.uint64(2) + np.uint64(1)

    def linear(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear hashes of rows of M (wrapping uint64 arithmetic; negative entries allowed)."""
        with np.errstate(over="ignore"):
            X = M.astype(np.int64).view(np.uint64)
            return (X * self.m1).sum(axis=1, dtype=np.uint64), (X * self.m2).sum(axis=1, dtype=np.uint64)

    def linear_rows(self, A: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`linear` of the rows of a sparse integer matrix (e.g. the incidence matrix)."""
        rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        X = A.data.astype(np.int64).view(np.uint64)
        out = []
        with np.errstate(over="ignore"):
            for m in (self.m1, self.m2):
                h = np.zeros(A.shape[0], dtype=np.uint64)
                np.add.at(h, rows, X * m[A.indices])
                out.append(h)
        return out[0], out[1]
