"""The MDP of a small state space is built by numpy (issue 25: ``mdp._layout_numpy``,
``mdp._fill_numpy``, ``mdp._reward_rates_numpy``; the interpreted loops took 28 ms of a
mid-size model's first solve): the same arrays and returns as the kernels' own loops (checked
against the compiled kernels by test_jit.py), on shipped models and random nets (hypothesis),
rows merged or raw, a long row left to scipy included; and the same MDP, every array, as with
every kernel compiled; with and without wait actions. (tests/planning/test_reachability.py
checks the merged rows against scipy's own merge.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import TransitionDef
from gspnr_cli.planning import graphs
from gspnr_cli.planning import mdp as M
from gspnr_cli.planning.reachability import explore
from strategies import net_of, random_nets

MODELS = ["navigation", "cleaning", "cleaning_rooms", "inspection_team"]


def _space(root, model: str, allow_wait: bool):
    from gspnr_cli.io import load_net
    from gspnr_cli.planning.reachability import explore

    return explore(load_net(str(root / f"models/{model}.yaml")), allow_wait=allow_wait)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("allow_wait", [False, True])
def test_layout_numpy_matches_the_loop(root, model, allow_wait):
    ss = _space(root, model, allow_wait)
    N, E = ss.n_states, len(ss.src)
    kinds, rate = np.asarray(ss.net.kind, dtype=np.int64), np.asarray(ss.net.rate, dtype=np.float64)
    results = []
    for layout in (M._layout.py, M._layout_numpy):
        row_start, wait_edge = np.zeros(N + 1, dtype=graphs.index_dtype(E + 2 * N + 2)), np.full(N, -7)
        n_wait, nnz, top = layout(ss.kind, ss.src, ss.trans, ss.mult, ss.flag, kinds, rate, row_start, wait_edge)
        results.append((int(n_wait), int(nnz), float(top), row_start.tobytes(), wait_edge[:int(n_wait)].tobytes()))
    assert results[0] == results[1]
    assert (results[0][0] > 0) == allow_wait or model == "navigation"  # wait copies where the models offer them


@pytest.mark.parametrize("model", MODELS)
def test_reward_rates_numpy_matches_the_loop(root, model):
    ss = _space(root, model, False)
    net = ss.net
    cols = np.flatnonzero((net.place_reward != 0) | (net.place_reward_per_token != 0))
    rng = np.random.default_rng(len(cols))
    token, marked = rng.choice([-3, -1, 2], len(cols)) * 0.3, rng.choice([-2, 1, 3], len(cols)) * 0.7  # non-zero
    for use_token, use_marked in ((True, True), (True, False), (False, True)):
        a, b = np.full(ss.n_states, np.nan), np.full(ss.n_states, np.nan)
        M._reward_rates.py(ss.markings, cols, token, marked, use_token, use_marked, a)
        M._reward_rates_numpy(ss.markings, cols, token, marked, use_token, use_marked, b)
        assert a.tobytes() == b.tobytes()
    assert len(cols) and (a != 0).any()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("allow_wait", [False, True])
def test_the_mdp_is_the_same_with_every_kernel_compiled(root, monkeypatch, model, allow_wait):
    from gspnr_cli import jit

    ss = _space(root, model, allow_wait)
    mdps = []
    for edge in (float("inf"), 0.0):  # numpy (and the interpreted _fill), then every kernel compiled
        monkeypatch.setattr(jit, "compiles_from", lambda edge=edge: edge)
        m = M.build_mdp(ss)
        mdps.append([(a.dtype.str, a.tobytes()) for a in (m.P.indptr, m.P.indices, m.P.data, m.row_start, m.reward,
                                                           m.timed, m.code, m.state_kind, m.marking)] + [m.eta])
    assert mdps[0] == mdps[1]


def _fill_both(ss) -> list:
    """``_fill``'s loop and ``_fill_numpy`` on the state space's arguments, rows merged and raw:
    per way, the return and every array written."""
    net, captured = ss.net, {}
    real = M._fill_choices

    def spy(*args, **kw):
        captured["args"] = args
        return real(*args, **kw)

    M._fill_choices = spy
    try:
        M.build_mdp(ss)
    finally:
        M._fill_choices = real
    _, kinds, rate, place_rate, eta, row_start, wait_edge, n_choices, n_states, nnz = captured["args"][:10]
    results = []
    for fill in (M._fill.py, M._fill_numpy):
        for merge in (True, False):
            code = np.full(n_choices, M.WAIT, dtype=M.code_dtype(net.n_transitions))
            reward, timed = np.zeros(n_choices), np.zeros(n_choices, dtype=bool)
            indptr, indices, data = np.full(n_choices + 1, -5), np.full(nnz, -5), np.full(nnz, np.nan)
            end = int(fill(ss.kind, ss.src, ss.trans, ss.dst, ss.mult, ss.flag, kinds, rate,
                           np.asarray(net.weight, dtype=np.float64), np.asarray(net.transition_reward, dtype=np.float64),
                           place_rate, eta, row_start, wait_edge, code, reward, timed, indptr, indices, data, merge))
            written = max(end, 0)
            results.append((end, code.tobytes(), reward.tobytes(), timed.tobytes(),
                            indptr.tobytes() if end >= 0 else b"", indices[:written].tobytes(), data[:written].tobytes()))
    return results


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("allow_wait", [False, True])
def test_fill_numpy_matches_the_loop(root, model, allow_wait):
    loop_merged, loop_raw, numpy_merged, numpy_raw = _fill_both(_space(root, model, allow_wait))
    assert loop_merged == numpy_merged and loop_raw == numpy_raw and loop_merged[0] > 0


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans())
def test_fill_numpy_matches_the_loop_on_random_nets(net, wait):
    try:
        ss = explore(net, allow_wait=wait, check_traps=False, token_bound=6, max_states=3000)
    except GspnrError:
        reject()  # beyond the reference: an invalid example, not a pass
    loop_merged, loop_raw, numpy_merged, numpy_raw = _fill_both(ss)
    assert loop_merged == numpy_merged and loop_raw == numpy_raw


def _loops_net(k: int):
    """A tangible marking with ``k + 2`` timed firings, ``k`` of them back to itself (rates 1/3
    + i, so the order of the sums shows)."""
    loops = [TransitionDef(f"s{i}", "timed", rate=1.0 / 3.0 + i) for i in range(k)]
    return net_of([("p", 1), ("q", 0)], loops + [TransitionDef("go", "timed", rate=0.7),
                                                 TransitionDef("back", "timed", rate=0.1)],
                  [("p", f"s{i}", "in") for i in range(k)] + [("p", f"s{i}", "out") for i in range(k)]
                  + [("p", "go", "in"), ("q", "go", "out"), ("q", "back", "in"), ("p", "back", "out")])


def test_fill_numpy_merges_many_firings_to_one_marking_as_the_loop():
    """A row of 12 entries, 11 of them in one column: summed in the loop's order."""
    loop_merged, loop_raw, numpy_merged, numpy_raw = _fill_both(explore(_loops_net(10)))
    assert loop_merged == numpy_merged and loop_raw == numpy_raw
    assert loop_merged[0] < loop_raw[0]  # merged


def test_fill_numpy_leaves_a_long_row_with_many_firings_to_one_marking_to_scipy():
    """A row of more than 16 entries with one column 19 times: both ways return -1 (the caller
    then asks for the raw rows, which scipy merges), and give the same raw rows."""
    loop_merged, loop_raw, numpy_merged, numpy_raw = _fill_both(explore(_loops_net(18)))
    assert loop_merged[0] == numpy_merged[0] == -1
    assert loop_raw == numpy_raw
