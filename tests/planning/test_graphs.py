"""Graph kernels over the MDP's CSR arrays (:mod:`gspnr_cli.planning.graphs`) against plain
references written from the definitions with scipy's graph routines and numpy fixpoints, on
random MDPs; compiled and interpreted forms give the same arrays."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from gspnr_cli.planning import graphs


def random_mdp(seed: int, n: int, forward: bool = False):
    """A random row-group MDP: 1-3 choices per state, 1-3 successors per choice (self-loops and
    repeated targets on purpose); ``forward``: successors only after their state (acyclic but
    for the last state's self-loops)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(1, 4, size=n)
    row_start = np.r_[0, np.cumsum(k)].astype(np.int64)
    m = int(row_start[-1])
    width = rng.integers(1, 4, size=m)
    rows = np.repeat(np.arange(m), width)
    cs = np.repeat(np.arange(n), k)
    near = cs[rows] + rng.integers(-2, 3, size=len(rows))  # mostly local: cycles and chains both
    far = rng.integers(0, n, size=len(rows))
    cols = np.where(rng.random(len(rows)) < 0.8, np.clip(near, 0, n - 1), far)
    if forward:
        cols = np.minimum(cs[rows] + 1 + rng.integers(0, 4, size=len(rows)), n - 1)
    P = sp.csr_matrix((rng.random(len(rows)) + 0.1, (rows, cols)), shape=(m, n))
    P.sum_duplicates()
    P.sort_indices()
    P = sp.csr_matrix(sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P)
    return P, row_start, cs, rng


def reference_mec(P, row_start, cs, allowed=None):
    """Maximal end components by iterated SCC decomposition with scipy (the definition)."""
    n, m = len(row_start) - 1, P.shape[0]
    coo = P.tocoo()
    alive_c = np.ones(m, dtype=bool) if allowed is None else allowed.copy()
    alive_s = np.zeros(n, dtype=bool)
    alive_s[cs[alive_c]] = True
    label = np.full(n, -1)
    while alive_c.any():
        keep = alive_c[coo.row]
        g = sp.csr_matrix((np.ones(int(keep.sum())), (cs[coo.row[keep]], coo.col[keep])), shape=(n, n))
        _, label = connected_components(g, directed=True, connection="strong")
        label = np.where(alive_s, label, -1)
        leaves = (label[coo.col] != label[cs[coo.row]]) | ~alive_s[coo.col]
        bad = np.zeros(m, dtype=bool)
        bad[coo.row[leaves]] = True
        bad &= alive_c
        if not bad.any():
            break
        alive_c &= ~bad
        has = np.zeros(n, dtype=bool)
        has[cs[alive_c]] = True
        alive_s &= has
    mec = np.where(alive_s, label, -1)
    out = np.full(n, -1)
    for new, old in enumerate(dict.fromkeys(mec[mec >= 0])):  # renumber by smallest state
        out[mec == old] = new
    return out, alive_c & (out[cs] >= 0)


def reference_reach(P, cs, n, seeds):
    seen = seeds.copy()
    coo = P.tocoo()
    while True:
        new = seen.copy()
        new[cs[coo.row[seen[coo.col]]]] = True
        if (new == seen).all():
            return seen
        seen = new


def reference_attractor(P, cs, n, keep, target, choice):
    coo = P.tocoo()
    k = keep[coo.row]
    e_c, e_d = coo.row[k], coo.col[k]
    done = target.copy()
    while True:
        hit = done[e_d] & ~done[cs[e_c]]
        if not hit.any():
            return
        best = np.full(n, np.iinfo(np.int64).max)
        np.minimum.at(best, cs[e_c[hit]], e_c[hit])
        new = best < np.iinfo(np.int64).max
        choice[new] = best[new]
        done |= new


def reference_levels(P, cs, n, rows, inner):
    sub = P[rows].tocoo()
    e_src, e_dst = cs[rows[sub.row]], sub.col
    keep = inner[e_dst]
    e_src, e_dst = e_src[keep], e_dst[keep]
    todo = np.zeros(n, dtype=bool)
    todo[cs[rows]] = True
    pending = np.bincount(e_src, minlength=n)
    level = np.full(n, -1)
    ready = todo & (pending == 0)
    k = 0
    while ready.any():
        level[ready] = k
        todo &= ~ready
        hit = ready[e_dst]
        pending -= np.bincount(e_src[hit], minlength=n)
        e_src, e_dst = e_src[~hit], e_dst[~hit]
        ready = todo & (pending == 0)
        k += 1
    return None if todo.any() else level


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_graph_kernels_match_references(seed, n):
    P, row_start, cs, rng = random_mdp(seed, n)
    m = P.shape[0]
    for allowed in (None, rng.random(m) < 0.7):
        mec, internal = graphs.end_components(P.indptr, P.indices, row_start, cs, allowed)
        ref_mec, ref_internal = reference_mec(P, row_start, cs, allowed)
        np.testing.assert_array_equal(mec, ref_mec)
        np.testing.assert_array_equal(internal, ref_internal)
    seeds = rng.random(n) < 0.1
    np.testing.assert_array_equal(graphs.can_reach(P.indptr, P.indices, cs, n, seeds), reference_reach(P, cs, n, seeds))
    keep = rng.random(m) < 0.8
    target = rng.random(n) < 0.2
    init = rng.integers(-1, m, size=n)
    got, want = init.copy(), init.copy()
    graphs.attractor(P.indptr, P.indices, cs, n, keep, target, got)
    reference_attractor(P, cs, n, keep, target, want)
    np.testing.assert_array_equal(got, want)
    inner = rng.random(n) < 0.5
    rows = np.flatnonzero(inner[cs] & (rng.random(m) < 0.9))
    got_l = graphs.topological_levels(P.indptr, P.indices, cs, n, rows, inner)
    want_l = reference_levels(P, cs, n, rows, inner)
    assert (got_l is None) == (want_l is None)
    if want_l is not None:
        np.testing.assert_array_equal(got_l, want_l)


@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_entry_queries_match_references(seed, n):
    """``enters``, ``reverse_entries`` restricted to some successors, ``flatnonzero`` in a
    narrow dtype, and backup levels of rows that enter no inner state (all on level 0)."""
    P, row_start, cs, rng = random_mdp(seed, n)
    m = P.shape[0]
    coo = P.tocoo()
    keep, into = rng.random(m) < 0.3, rng.random(n) < 0.2
    hit = keep[coo.row] & into[coo.col]
    assert graphs.enters(P.indptr, P.indices, keep, into) == bool(hit.any())
    rev_ptr, rev_choice = graphs.reverse_entries(P.indptr, P.indices, keep, n, into)
    for d in range(n):  # the kept choices entering d, once per entry, increasing; none unless into[d]
        want = np.sort(coo.row[hit & (coo.col == d)])
        np.testing.assert_array_equal(rev_choice[rev_ptr[d]:rev_ptr[d + 1]], want)
    np.testing.assert_array_equal(graphs.flatnonzero(keep, np.int32), np.flatnonzero(keep))
    assert graphs.flatnonzero(keep, np.int32).dtype == np.int32
    rows = np.flatnonzero(keep)
    outside = np.ones(n, dtype=bool)
    outside[coo.col[keep[coo.row]]] = False  # states no kept row enters
    got = graphs.topological_levels(P.indptr, P.indices, cs, n, rows, outside)
    want = reference_levels(P, cs, n, rows, outside)
    np.testing.assert_array_equal(got, want)
    assert set(np.unique(got)) <= {-1, 0}


@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.integers(2, 40))
def test_backup_levels_of_acyclic_rows(seed, n):
    P, row_start, cs, rng = random_mdp(seed, n, forward=True)
    inner = rng.random(n) < 0.7
    inner[-1] = False  # the last state's self-loops stay outside
    rows = np.flatnonzero(inner[cs])
    got = graphs.topological_levels(P.indptr, P.indices, cs, n, rows, inner)
    want = reference_levels(P, cs, n, rows, inner)
    assert want is not None and got is not None
    np.testing.assert_array_equal(got, want)
    for dtype in (np.int32, np.int64):  # the rows in backup order: a stable sort by level
        order = graphs.rows_by_level(rows.astype(dtype), got, cs)
        assert order.dtype == dtype
        np.testing.assert_array_equal(order, rows[np.argsort(got[cs[rows]], kind="stable")])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_compiled_and_interpreted_graph_kernels_agree(monkeypatch, seed):
    P, row_start, cs, rng = random_mdp(seed, 300)
    n, m = len(row_start) - 1, P.shape[0]
    target = rng.random(n) < 0.05
    inner = rng.random(n) < 0.3
    rows = np.flatnonzero(inner[cs])
    levels = rng.integers(0, 5, size=n)
    out = {}
    for mode in ("never", "always"):
        monkeypatch.setenv("GSPNR_JIT", mode)
        choice = np.full(n, -1, dtype=np.int64)
        graphs.attractor(P.indptr, P.indices, cs, n, np.ones(m, dtype=bool), target, choice)
        out[mode] = (*graphs.end_components(P.indptr, P.indices, row_start, cs),
                     graphs.can_reach(P.indptr, P.indices, cs, n, target), choice,
                     graphs.topological_levels(P.indptr, P.indices, cs, n, rows, inner),
                     graphs.rows_by_level(rows, levels, cs))
    for a, b in zip(out["never"], out["always"]):
        np.testing.assert_array_equal(a, b)
    assert (out["never"][0] >= 0).any()  # the random MDP does have end components
