"""The simulator's event loop (gspnr_cli.simulation.engine._advance): its interpreted and
numba-compiled twins give the same bytes, and so do --jobs 1 and 2 (no wall-clock checks)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import ROOT

from gspnr_cli.io.policies import load_controllers
from gspnr_cli.simulation import SimConfig, simulate
from gspnr_cli.simulation.engine import _advance, choose_kernel, packed
from gspnr_cli.simulation.tables import build_tables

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


def test_packed_tables_hold_the_same_numbers(grid):
    net, sub = grid
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    srec_f, srec_i, orec_f, orec_i, treward = packed(tab)
    assert srec_f.ctypes.data % 64 == 0 and srec_f.strides[0] == 64
    assert srec_f[:, 0].tobytes() == tab.inv_rate.tobytes() and srec_f[:, 1].tobytes() == tab.rho.tobytes()
    assert np.array_equal(srec_i[:, 4], tab.flags) and np.array_equal(srec_i[:, 5], tab.marking)
    assert orec_f[:, 0].tobytes() == tab.key.tobytes() and np.array_equal(orec_i[:, 2], tab.dst)
    T = tab.n_transitions
    tidx = np.where(tab.trans >= 0, tab.trans, T)
    assert np.array_equal(orec_i[:, 3], tidx) and treward[tidx].tobytes() == tab.reward.tobytes()
    assert packed(tab) is packed(tab)  # built once per table
