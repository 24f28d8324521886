"""The simulator's event loop (gspnr_cli.simulation.engine._advance): its interpreted and
numba-compiled twins, and its grouped (``ahead``) and plain modes, give the same bytes, and so
do --jobs 1 and 2; every way it finds an outcome (in the state record, by the guide, by binary
search) picks the first key > state + u (no wall-clock checks)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import ROOT

from gspnr_cli.control.specs import load_controllers
from gspnr_cli.simulation import SimConfig, simulate
from gspnr_cli.simulation.engine import F_GUIDE, _advance, _Group, _run_group, choose_kernel, packed
from gspnr_cli.simulation.tables import SimConfig as Cfg, build_tables

FIELDS = ("end_time", "reward", "events", "firings", "firing_time", "final_marking", "hit_time",
          "missing_visits", "truncated", "grid_state", "grid_reward", "grid_tracked")


def same(a, b) -> bool:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            return False
    if (a.traces is None) != (b.traces is None):
        return False
    return a.traces is None or all(a.traces[k].tobytes() == b.traces[k].tobytes() for k in a.traces)


@pytest.fixture(scope="module")
def grid():
    """A medium model: the grid family's 3x3 map with 2 robots (bench/grid_family.py)."""
    bench = str(ROOT / "bench")
    sys.path.insert(0, bench)
    try:
        from grid_family import grid_net
    finally:
        sys.path.remove(bench)
    net = grid_net(3, 2)
    return net, load_controllers(["random"], net)[0]


CONFIGS = {
    "grid+track+traces": dict(runs=150, horizon=400.0, seed=5, track=(0, 3, 7), traces=True),
    "no grid, max events": dict(runs=70, horizon=1e6, seed=9, grid=0, max_events=250),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_interpreted_and_compiled_kernels_agree(grid, monkeypatch, name):
    net, sub = grid
    cfg = SimConfig(**CONFIGS[name])
    out = {}
    for mode in ("never", "always"):
        monkeypatch.setenv("GSPNR_JIT", mode)
        tab = build_tables(sub.states, sub.mdp, sub.controller)
        assert (choose_kernel(tab, cfg) is _advance.py) == (mode == "never")
        out[mode] = simulate(sub.states, sub.mdp, sub.controller, cfg, tables=tab)
    assert int(out["never"].events.sum()) > 5000
    assert same(out["never"], out["always"])


@pytest.mark.parametrize("mode", ["never", "always"])
def test_jobs_do_not_change_bytes(grid, monkeypatch, mode):
    net, sub = grid
    monkeypatch.setenv("GSPNR_JIT", mode)
    cfg = SimConfig(runs=200, horizon=300.0, seed=2, track=(1,), traces=True)
    one = simulate(sub.states, sub.mdp, sub.controller, cfg, jobs=1)
    two = simulate(sub.states, sub.mdp, sub.controller, cfg, jobs=2)
    three = simulate(sub.states, sub.mdp, sub.controller, cfg, jobs=3)
    assert same(one, two) and same(one, three)


def test_grouped_mode_interpreted_gives_the_same_bytes(grid, monkeypatch):
    """The compiled kernel's grouped mode (``ahead``), run by the interpreter, against the plain one."""
    net, sub = grid
    monkeypatch.setenv("GSPNR_JIT", "never")
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    for cfg in (SimConfig(runs=150, horizon=200.0, seed=4, track=(0, 3)),
                SimConfig(runs=70, horizon=200.0, seed=8, track=(2,), traces=True)):
        batches = list(range(-(-cfg.runs // 64)))
        plain = _run_group(tab, cfg, batches, kernel=_advance.py)
        grouped = _run_group(tab, cfg, batches, kernel=lambda *a: _advance.py(*a))  # not _advance.py: ahead
        assert int(plain.events.sum()) > 2000
        assert same(plain, grouped)


def _first_outcomes(tab, kernel, ahead, states, u, traces):
    """The outcome index each run's first event picks (one run per (state, u)), read from the
    traces or from the state and transition the event left."""
    n = len(states)
    cfg = Cfg(runs=n, horizon=1e300, grid=0, max_events=1, traces=traces)
    g = _Group(tab, cfg, list(range(-(-n // 64))))
    g.st["s"][:] = states
    g.U[:, 0] = u
    g.E[:] = 0.0
    g.step(kernel, 0, n, ahead=ahead)
    assert not g.st["active"].any() and g.err[0] == np.iinfo(np.int64).max
    if traces:
        (run, k, _), = g.trace_parts
        out = np.full(n, -1)
        out[run] = k
        return out, None, None
    return None, g.out["o_state"].copy(), np.argmax(g.out["firings"], axis=1)


@pytest.mark.parametrize("compiled", [False, True])
def test_every_lookup_picks_the_first_key_above(grid, compiled):
    net, sub = grid
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    srec_f, srec_i, *_ = packed(tab)
    counts = np.bincount(tab.outcome_state, minlength=tab.n_states)
    inline = (srec_i[:, 4] & F_GUIDE) == 0
    assert inline.any() and (~inline & (counts > 0)).any()  # both kinds of records are exercised
    rng = np.random.default_rng(3)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    cand = [rng.random(tab.n_states), np.zeros(tab.n_states), np.full(tab.n_states, 1 - 2.0 ** -53),
            np.full(tab.n_states, 1 - 2.0 ** -40), np.full(tab.n_states, 0.5)]
    for j in range(3):  # u on and just beside each key of the state
        k = np.minimum(start + j, len(tab.key) - 1)
        x = tab.key[k] - np.arange(tab.n_states)
        cand += [x, np.nextafter(x, 0.0), np.nextafter(x, 1.0)]
    states = np.tile(np.arange(tab.n_states), len(cand))
    u = np.concatenate(cand)
    ok = (counts[states] > 0) & (u >= 0) & (u < 1)
    states, u = states[ok], u[ok]
    want = np.minimum(np.searchsorted(tab.key, states + u, side="right"), len(tab.key) - 1)
    assert ((states + u) == states + 1.0).sum() > 100  # u rounding up to the next state
    kernel = _advance.compiled if compiled else _advance.py
    for ahead in (False, True):
        k, _, _ = _first_outcomes(tab, kernel, ahead, states, u, traces=True)
        assert np.array_equal(k, want)
        _, dst, trans = _first_outcomes(tab, kernel, ahead, states, u, traces=False)
        fl = tab.flags[tab.dst[want]]
        assert np.array_equal(dst[fl == 0], tab.dst[want][fl == 0])
        T = tab.n_transitions
        assert np.array_equal(trans[fl == 0], np.where(tab.trans[want] >= 0, tab.trans[want], T)[fl == 0])


def test_packed_tables_hold_the_same_numbers(grid):
    net, sub = grid
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    srec_f, srec_i, orec_f, orec_i, treward, guide = packed(tab)
    assert guide.tobytes() == tab.guide.tobytes() and guide.shape == (tab.n_states, 8)
    assert srec_f.ctypes.data % 64 == 0 and srec_f.strides[0] == 64
    assert srec_f[:, 0].tobytes() == tab.inv_rate.tobytes() and srec_f[:, 1].tobytes() == tab.rho.tobytes()
    assert np.array_equal(srec_i[:, 4] & 255, tab.flags) and np.array_equal(srec_i[:, 5], tab.marking)
    assert orec_f[:, 0].tobytes() == tab.key.tobytes() and np.array_equal(orec_i[:, 2], tab.dst)
    T = tab.n_transitions
    tidx = np.where(tab.trans >= 0, tab.trans, T)
    assert np.array_equal(orec_i[:, 3], tidx) and treward[tidx].tobytes() == tab.reward.tobytes()
    counts = np.bincount(tab.outcome_state, minlength=tab.n_states)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for st in range(tab.n_states):
        n, k0 = counts[st], start[st]
        if srec_i[st, 4] & F_GUIDE:
            assert not 1 <= n <= 3 and np.array_equal(srec_i[st, 8:16], tab.guide[8 * st:8 * st + 8])
            continue
        assert 1 <= n <= 3
        keys = [srec_f[st, 3], srec_f[st, 4]]
        assert keys[:n - 1] == list(tab.key[k0:k0 + n - 1]) and all(np.isinf(keys[n - 1:]))
        assert tab.key[k0 + n - 1] == st + 1
        for j in range(n):
            assert (srec_i[st, 10 + 2 * j], srec_i[st, 11 + 2 * j]) == (tab.dst[k0 + j], tidx[k0 + j])
    assert packed(tab) is packed(tab)  # built once per table
