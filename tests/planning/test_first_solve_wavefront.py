"""The numpy Gauss-Seidel sweeps (bellman.Wavefront) and one-pass helpers give the bits of the
loop they replace for models too small to pay numba's start (issue 25): checked against the
interpreted loop (the kernel's own source, itself checked against the compiled kernel by
test_jit.py) on random MDPs with ties, self-loops, empty and long rows, and on shipped models;
the dependency levels against a direct sequential computation."""

from __future__ import annotations

import numpy as np
import pytest

from gspnr_cli.planning import bellman as B


def _random_mdp(seed: int, n: int = 60):
    """A row-group CSR MDP: 1-4 choices per state, rows of 0-7 entries (each column once; self
    entries often), rewards on a coarse grid (many exact ties between choices)."""
    rng = np.random.default_rng(seed)
    n_ch = rng.integers(1, 5, n)
    row_start = np.r_[0, np.cumsum(n_ch)].astype(np.int64)
    state = np.repeat(np.arange(n), n_ch)
    indptr, indices, data = [0], [], []
    for s in state:
        k = int(rng.integers(0, 8))
        cols = rng.choice(n, size=min(k, n), replace=False)
        if rng.random() < 0.5 and s not in cols and len(cols):
            cols[0] = s
        cols.sort()
        p = rng.random(len(cols))
        p = p / p.sum() * rng.uniform(0.5, 1.0) if len(cols) else p
        indices += cols.tolist()
        data += p.tolist()
        indptr.append(len(indices))
    r = rng.integers(-2, 3, len(state)).astype(np.float64)  # ties
    idx = (B.unsigned(np.array(indptr, dtype=np.int64)), B.unsigned(np.array(indices, dtype=np.int32)),
           np.array(data), B.unsigned(row_start))
    return idx, r


def _both(idx, r, scale, skip_self, maximize, record, sweeps, f_hi=9.0, epsilon=1e-9, v0=None):
    n = len(idx[3]) - 1
    res = []
    for run in ("loop", "wave"):
        v = np.zeros(n) if v0 is None else v0.copy()
        choice, out = np.full(n, -1, dtype=np.int64), np.zeros(3)
        if run == "loop":
            B.gauss_seidel_sweeps.py(*idx, r, scale, skip_self, maximize, v, choice, record, sweeps, f_hi, epsilon, out)
        else:
            B.Wavefront(*idx, scale, skip_self).sweeps(r, maximize, v, choice, record, sweeps, f_hi, epsilon, out)
        res.append((v.tobytes(), choice.tobytes(), out.tobytes()))
    return res


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("maximize", [True, False])
@pytest.mark.parametrize("skip_self", [True, False])
def test_wavefront_sweeps_match_the_loop_bit_for_bit(seed, maximize, skip_self):
    idx, r = _random_mdp(seed)
    scale = np.random.default_rng(seed + 100).uniform(0.5, 0.99, len(r))
    v0 = np.random.default_rng(seed + 200).normal(size=len(idx[3]) - 1)
    for record, sweeps in ((False, 7), (True, 1)):
        loop, wave = _both(idx, r, scale, skip_self, maximize, record, sweeps, v0=v0)
        assert loop == wave


def test_wavefront_stops_where_the_loop_does():
    """The stopping rule (width <= epsilon) ends both after the same number of sweeps."""
    idx, r = _random_mdp(11)
    scale = np.full(len(r), 0.9)
    loop, wave = _both(idx, r, scale, True, True, False, 10_000, f_hi=0.9 / 0.1, epsilon=1e-6)
    assert loop == wave
    assert 1 < np.frombuffer(loop[2])[0] < 10_000  # it stopped on the bound, not on the sweep count


@pytest.mark.parametrize("seed", range(4))
def test_one_pass_helpers_match_their_kernels(seed):
    idx, r = _random_mdp(seed)
    a, b = np.full(len(r), np.nan), np.full(len(r), np.nan)
    B.self_loops.py(*idx, a)
    B.self_loops_numpy(*idx, b)
    assert a.tobytes() == b.tobytes()
    scale = np.random.default_rng(seed).uniform(0.1, 1.0, len(r))
    for skip in (True, False):
        assert B.largest_row_sum.py(*idx, scale, skip) == B.largest_row_sum_numpy(*idx, scale, skip)


def test_dependency_levels_are_the_longest_paths_over_later_states():
    rng = np.random.default_rng(3)
    n = 200
    src = rng.integers(0, n, 900)
    dst = rng.integers(0, n, 900)
    fwd = dst > src
    src, dst = src[fwd], dst[fwd]
    level = [0] * n
    for s in range(n - 1, -1, -1):  # the definition, state by state (successors are later states)
        level[s] = max([level[j] + 1 for j in dst[src == s]], default=0)
    assert B.dependency_levels(n, src, dst).tolist() == level
    assert B.dependency_levels(5, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)).tolist() == [0] * 5


@pytest.mark.parametrize("model", ["navigation", "cleaning_rooms", "inspection_team"])
def test_discounted_solve_is_the_same_whichever_way_the_sweeps_run(root, monkeypatch, model):
    """``pick``'s three ways (compiled kernel, Wavefront, loop) give the same solution."""
    from gspnr_cli.io import load_net
    from gspnr_cli.planning import discounted as D
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore

    mdp = build_mdp(explore(load_net(str(root / f"models/{model}.yaml"))))
    results = []
    for way in ("compiled", "wave", "loop"):
        if way == "compiled":
            monkeypatch.setenv("GSPNR_JIT", "always")
        else:
            monkeypatch.setenv("GSPNR_JIT", "never")
            wave = way == "wave"
            monkeypatch.setattr(B, "pick", lambda kernel, loop, floor, build, wave=wave: build() if wave else kernel.py)
        sol = D.solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
        results.append((sol.values.tobytes(), sol.choice.tobytes(), sol.iterations, sol.bound))
    assert results[0] == results[1] == results[2]


def test_the_sweeper_prefers_the_cheapest_way(monkeypatch):
    """Compiled once ``SWEEPS`` sweeps of the cheaper numpy way reach the compile threshold;
    below it, the Wavefront when it costs fewer steps than the loop, else the loop."""
    from gspnr_cli import jit

    idx, r = _random_mdp(0, n=400)
    scale = np.full(len(r), 0.9)
    wave = B.Wavefront(*idx, scale, True)
    loop = B.gs_loop_steps(idx) * jit.LOOP_STEP  # (work units)
    assert B.gs_wave_floor(idx) <= wave.cost()
    cheaper = min(loop, wave.cost()) * B.SWEEPS
    monkeypatch.setattr(jit, "compiles_from", lambda: cheaper)
    steps = B.gs_loop_steps(idx)
    assert B.pick(B.gauss_seidel_sweeps, steps, B.gs_wave_floor(idx), lambda: wave) is B.gauss_seidel_sweeps.compiled
    monkeypatch.setattr(jit, "compiles_from", lambda: cheaper * 1.01)
    chosen = B.pick(B.gauss_seidel_sweeps, steps, B.gs_wave_floor(idx), lambda: wave)
    assert chosen is (wave if wave.cost() < loop else B.gauss_seidel_sweeps.py)
    waves = []
    monkeypatch.setattr(B.Wavefront, "sweeps", lambda self, *a: waves.append(a) or a[-1].__setitem__(0, a[5]))
    run, compiled = B.gauss_seidel(idx, scale, True)
    run(r, True, np.zeros(len(idx[3]) - 1), np.zeros(len(idx[3]) - 1, dtype=np.int64), False, 3, 1.0, 1e-9,
        np.zeros(3))
    assert not compiled and bool(waves) == (wave.cost() < loop)


def test_a_solve_that_outgrows_the_interpreter_goes_compiled_with_the_same_bits(root, monkeypatch):
    """A solve that starts interpreted (``SWEEPS`` expected) and needs more sweeps goes compiled
    once the sweeps it still needs (from how fast its bound shrinks) would cost numba's start,
    and stays compiled: the same values, choices, sweeps and bound as a solve compiled
    throughout."""
    from gspnr_cli import jit
    from gspnr_cli.io import load_net
    from gspnr_cli.planning import discounted as D
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore

    mdp = build_mdp(explore(load_net(str(root / "models/cleaning_rooms.yaml"))))
    monkeypatch.setenv("GSPNR_JIT", "always")
    whole = D.solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
    assert whole.iterations > 100  # (more than two calls of 50 sweeps)
    monkeypatch.setenv("GSPNR_JIT", "auto")
    monkeypatch.setattr(B, "gs_compiles", lambda idx: False)
    monkeypatch.setattr(B, "gs_wave_floor", lambda idx: 0.0)
    monkeypatch.setattr(B, "SWEEPS", 1)  # (expected: 1 sweep; it needs over 100)
    monkeypatch.setattr(B.Wavefront, "cost", lambda self: 1.0)  # one unit a sweep: compiled when 20 sweeps are left
    monkeypatch.setattr(jit, "compiles_from", lambda: 20.0)
    ways = []
    wave_sweeps = B.Wavefront.sweeps
    monkeypatch.setattr(B.Wavefront, "sweeps", lambda self, *a: ways.append("wave") or wave_sweeps(self, *a))
    real = B.gauss_seidel_sweeps.compiled
    monkeypatch.setattr(B.gauss_seidel_sweeps, "_compiled", lambda *a: ways.append("compiled") or real(*a))
    mixed = D.solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
    assert ways[:2] == ["wave", "wave"] and ways[2:] == ["compiled"] * (len(ways) - 2) and len(ways) > 2
    assert (mixed.values.tobytes(), mixed.choice.tobytes(), mixed.iterations, mixed.bound) == \
        (whole.values.tobytes(), whole.choice.tobytes(), whole.iterations, whole.bound)
    # nearly done: the rest is cheaper interpreted
    monkeypatch.setattr(jit, "compiles_from", lambda: 10.0 * whole.iterations)
    ways.clear()
    again = D.solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
    assert set(ways) == {"wave"} and again.values.tobytes() == whole.values.tobytes()


def test_the_sweeps_left_follow_the_shrinking_width():
    assert B._sweeps_left(None, 1.0, 50, 1e-6) == 0.0  # one call: nothing known yet
    assert B._sweeps_left(1.0, 1e-7, 50, 1e-6) == 0.0  # done
    assert B._sweeps_left(1.0, 1.0, 50, 1e-6) == float("inf")  # not shrinking
    assert B._sweeps_left(1.0, 0.5, 10, 1e-6) == pytest.approx(10 * np.log2(0.5 / 1e-6))  # halving every 10
