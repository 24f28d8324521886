"""Folding deterministic immediate states (:mod:`gspnr_cli.planning.folding`): the kernel's
folded matrix equals scipy's (``sum_duplicates``) bit for bit, compiled and interpreted, long
rows with repeated columns included (there scipy's way is taken); and the folded chain has
the full chain's values (exact linear solves of both)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gspnr_cli.planning import folding
from gspnr_cli.planning.mdp import MDP


def chain_mdp(seed: int, n: int, wide: int = 0) -> MDP:
    """A random MDP where about half the states are deterministic immediate ones (one choice,
    no duration, one successor a few states on, chains of them included); the others have 1-3 choices of 1-4
    entries, often into folded states that lead to the same kept state (repeated columns after
    folding). ``wide``: the last state's one choice gets that many entries, into folded states."""
    rng = np.random.default_rng(seed)
    det = rng.random(n) < 0.5
    det[0], det[-1] = True, False
    det[1:wide + 1] = True
    k = np.where(det, 1, rng.integers(1, 4, size=n))
    row_start = np.r_[0, np.cumsum(k)].astype(np.int64)
    if wide:
        row_start[-1] = row_start[-2] + 1
    m = int(row_start[-1])
    cs = np.repeat(np.arange(n), np.diff(row_start))
    width = np.where(det[cs], 1, rng.integers(1, 5, size=m))
    if wide:
        width[-1] = wide
    rows = np.repeat(np.arange(m), width)
    cols = np.clip(cs[rows] + rng.integers(-3, 6, size=len(rows)), 0, n - 1)
    det_rows = det[cs[rows]]
    cols[det_rows] = np.minimum(cs[rows][det_rows] + rng.integers(1, 4, size=int(det_rows.sum())), n - 1)  # no loop
    if wide:  # states 1..wide fold into the last state; the wide row enters each of them
        cols[np.isin(rows, row_start[1:wide + 1])] = n - 1
        cols[rows == m - 1] = np.arange(1, wide + 1)
    P = sp.csr_matrix((rng.random(len(rows)) + 0.1, (rows, cols)), shape=(m, n))
    P.sum_duplicates()
    P = sp.csr_matrix(sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P)
    timed = (rng.random(m) < 0.5) | np.isin(np.arange(m), row_start[:-1])  # other states: first choice timed
    return MDP(P=P, row_start=row_start, reward=rng.normal(size=m), timed=~det[cs] & timed,
               code=np.zeros(m, dtype=np.int32), state_kind=np.zeros(n, dtype=np.uint8),
               marking=np.arange(n), eta=4.0, n_markings=n)


def same_bits(a: folding.Fold, b: folding.Fold) -> None:
    for name in ("keep", "rows", "row_start", "reward", "gone", "target", "R", "G"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y) and x.astype(np.float64).tobytes() == \
            y.astype(np.float64).tobytes(), name
    for name in ("indptr", "indices"):
        assert np.array_equal(getattr(a.P, name), getattr(b.P, name)), name
    assert a.P.data.tobytes() == b.P.data.tobytes()
    assert a.P.shape == b.P.shape


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 60), gamma=st.sampled_from([0.5, 0.95, 0.999]))
def test_kernel_matches_scipy(seed, n, gamma):
    mdp = chain_mdp(seed, n)
    ref = folding.fold_deterministic(mdp, gamma, merge=False)
    old = os.environ.get("GSPNR_JIT")
    os.environ["GSPNR_JIT"] = "always"  # the kernel, not scipy's way, however small the MDP
    try:
        got = folding.fold_deterministic(mdp, gamma)
    finally:
        os.environ.pop("GSPNR_JIT") if old is None else os.environ.__setitem__("GSPNR_JIT", old)
    assert ref is not None and got is not None  # deterministic chains end (they lead forward)
    same_bits(got, ref)


@pytest.mark.parametrize("seed", range(4))
def test_interpreted_kernel_matches_compiled(monkeypatch, seed):
    """The kernel's Python source, run by the interpreter, writes what its compiled twin does."""
    monkeypatch.setenv("GSPNR_JIT", "always")
    mdp = chain_mdp(seed, 120)
    compiled = folding.fold_deterministic(mdp, 0.9)
    monkeypatch.setattr(folding._fold_rows, "for_work", lambda units: folding._fold_rows.py)
    same_bits(folding.fold_deterministic(mdp, 0.9), compiled)


@pytest.mark.parametrize("wide", [17, 40])
@pytest.mark.parametrize("mode", ["never", "always"])
def test_long_rows_and_compiled(monkeypatch, wide, mode):
    """A row of more than 16 entries with several entries into one column takes scipy's path;
    shorter ones and the compiled kernel give the same bits as scipy."""
    monkeypatch.setenv("GSPNR_JIT", mode)
    for seed in range(5):
        mdp = chain_mdp(seed, 80, wide=wide)
        ref = folding.fold_deterministic(mdp, 0.9, merge=False)
        got = folding.fold_deterministic(mdp, 0.9)
        same_bits(got, ref)
        assert np.diff(got.P.indptr)[-1] < wide  # the wide row's repeated columns were merged


def test_kernel_refuses_long_row_with_three_repeats():
    mdp = chain_mdp(3, 80, wide=30)
    fold = folding.fold_deterministic(mdp, 0.9, merge=False)
    n_keep = int(fold.keep.sum())
    args = folding._fold_kernel(mdp, 0.9, ~fold.keep, (np.cumsum(fold.keep) - 1).astype(np.int32),
                                *_full(fold, mdp.n_states), fold.rows)
    assert args is None and n_keep > 0


def _full(fold: folding.Fold, n: int):
    target, R, G = np.arange(n), np.zeros(n), np.ones(n)
    target[fold.gone], R[fold.gone], G[fold.gone] = fold.target, fold.R, fold.G
    return target, R, G


@pytest.mark.parametrize("seed", range(6))
def test_folded_chain_has_the_same_values(seed):
    """One choice per state (a Markov chain): v = r + gamma P v solved exactly on the full chain
    and on the folded one, recovered by :meth:`Fold.values`."""
    gamma = 0.97
    mdp = chain_mdp(seed, 50)
    first = mdp.row_start[:-1]
    chain = MDP(P=sp.csr_matrix(mdp.P[first]), row_start=np.arange(mdp.n_states + 1), reward=mdp.reward[first],
                timed=mdp.timed[first], code=mdp.code[first], state_kind=mdp.state_kind, marking=mdp.marking,
                eta=mdp.eta, n_markings=mdp.n_markings)
    n = chain.n_states
    full = spla.spsolve(sp.csc_matrix(sp.identity(n) - gamma * chain.P), chain.reward)
    fold = folding.fold_deterministic(chain, gamma)
    assert fold is not None and len(fold.gone) > 0
    kept = spla.spsolve(sp.csc_matrix(sp.identity(fold.P.shape[0]) - gamma * fold.P), fold.reward)
    np.testing.assert_allclose(fold.values(np.atleast_1d(kept)), full, rtol=1e-10, atol=1e-10)
