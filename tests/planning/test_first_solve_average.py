"""The numpy twins of the long-run average and time-discounted sweeps (issue 25: mid-size models
solve without numba) give the bits of the loops they replace: ``average.AverageWave`` against
``bellman.average_sweeps`` / ``zero_time_greedy`` (the kernels' own source, itself checked
against the compiled kernels by test_jit.py) on random instances with ties, rewards on
zero-time rows or none, unit rows, reads of states not yet updated, several MECs; the whole
solves (average, ``--discount-rate``) the same whichever way their sweeps run, on shipped models."""

from __future__ import annotations

import numpy as np
import pytest

from gspnr_cli.planning import average as A
from gspnr_cli.planning import bellman as B


def _csr(rng, rows: int, n: int, most: int, unit: bool = False):
    """CSR rows over ``n`` columns (each column once a row, sorted), 0..``most`` entries (one of
    probability 1 with ``unit``), probabilities summing to at most 1."""
    indptr, indices, data = [0], [], []
    for _ in range(rows):
        k = 1 if unit else int(rng.integers(0 if most > 1 else 1, most + 1))
        cols = np.sort(rng.choice(n, size=k, replace=False))
        p = np.ones(1) if unit else rng.random(k) / max(k, 1) * rng.uniform(0.5, 1.0)
        indices += cols.tolist()
        data += p.tolist()
        indptr.append(len(indices))
    return np.array(indptr, dtype=np.int64), np.array(indices, dtype=np.int32), np.array(data)


def _instance(seed: int, unit: bool, rewarded: bool, n: int = 90):
    """An instance of average_sweeps' arguments: zero-time states in a random backup order
    (their rows read any state, later ones too), timed states with one row each among extra
    rows, in 1..4 MECs; rewards on a coarse grid (ties)."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    z_state, t_state = perm[: n // 2], np.sort(perm[n // 2:])
    counts = rng.integers(1, 4, len(z_state))
    z_first = np.r_[0, np.cumsum(counts)].astype(np.int64)
    z_ptr, z_idx, z_data = _csr(rng, int(z_first[-1]), n, 4, unit)
    if unit:
        z_ptr, z_data = np.zeros(0, dtype=np.int64), np.zeros(0)
    z_r = rng.integers(-2, 3, int(z_first[-1])).astype(np.float64) if rewarded else np.zeros(0)
    z_rows = np.sort(rng.choice(5 * n, size=int(z_first[-1]), replace=False)).astype(np.int64)
    indptr, indices, data = _csr(rng, len(t_state) + 7, n, 5)
    t_row = rng.permutation(len(t_state) + 7)[: len(t_state)].astype(np.int64)
    nm = int(rng.integers(1, 5))
    t_mec = np.r_[np.arange(nm), rng.integers(0, nm, len(t_state) - nm)].astype(np.int64)
    rng.shuffle(t_mec)
    ref = np.array([t_state[np.flatnonzero(t_mec == m)[0]] for m in range(nm)], dtype=np.int64)
    rt = rng.integers(-2, 3, len(t_state)) * 0.25
    u = B.unsigned
    return dict(P=(u(indptr), u(indices), data), z=(u(z_state), u(z_first), u(z_ptr), u(z_idx), z_data, unit),
                z_r=z_r, z_rows=z_rows, t=(u(t_state), u(t_row), u(t_mec)), rt=rt, ref=u(ref), n=n,
                v0=rng.integers(-3, 4, n) * 0.5)


def _wave(inst) -> A.AverageWave:
    P, (z_state, z_first, z_ptr, z_idx, z_data, unit) = inst["P"], inst["z"]
    return A.AverageWave(*P, z_state, z_first, z_ptr, z_idx, z_data, unit, inst["z_rows"], *inst["t"], inst["n"])


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("unit", [True, False])
@pytest.mark.parametrize("rewarded", [True, False])
@pytest.mark.parametrize("maximize", [True, False])
def test_average_wave_sweeps_match_the_loop_bit_for_bit(seed, unit, rewarded, maximize):
    inst = _instance(seed, unit, rewarded)
    nm = len(inst["ref"])
    results = []
    for way in ("loop", "wave"):
        v, lo, hi, out = inst["v0"].copy(), np.full(nm, np.nan), np.full(nm, np.nan), np.zeros(2)
        if way == "loop":
            B.average_sweeps.py(*inst["P"], *inst["z"][:2], *inst["z"][2:], inst["z_r"], maximize, *inst["t"],
                                inst["rt"], 1.25, inst["ref"], v, np.empty(len(inst["rt"])), lo, hi, 6, 0.8, 1e-9, out)
        else:
            _wave(inst).sweeps(inst["z_r"], maximize, inst["rt"], 1.25, inst["ref"], v, lo, hi, 6, 0.8, 1e-9, out)
        results.append((v.tobytes(), lo.tobytes(), hi.tobytes(), out.tobytes()))
    assert results[0] == results[1]
    assert np.frombuffer(results[0][3])[0] == 6  # (random instances do not converge: every sweep compared)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("unit", [True, False])
@pytest.mark.parametrize("rewarded", [True, False])
def test_average_wave_greedy_matches_the_loop(seed, unit, rewarded):
    """The zero-time greedy choices (first row within 1e-12 (1 + |best|) of the best: the coarse
    rewards make ties) and values."""
    inst = _instance(seed, unit, rewarded)
    z_state, z_first, z_ptr, z_idx, z_data, _ = inst["z"]
    for maximize in (True, False):
        results = []
        for way in ("loop", "wave"):
            v, inner = inst["v0"].copy(), np.full(inst["n"], -1, dtype=np.int64)
            if way == "loop":
                B.zero_time_greedy.py(z_ptr, z_idx, z_data, unit, inst["z_r"], inst["z_rows"], z_state, z_first,
                                      maximize, v, inner, np.empty(4))
            else:
                _wave(inst).greedy(inst["z_r"], maximize, v, inner)
            results.append((v.tobytes(), inner.tobytes()))
        assert results[0] == results[1]
        assert (np.frombuffer(results[0][1], dtype=np.int64)[z_state.astype(np.int64)] >= 0).all()


def test_the_instances_read_states_not_yet_updated():
    """The random instances exercise the copy of the values from before a pass (reads of
    zero-time states later in the backup order)."""
    assert all(_wave(_instance(seed, unit, True)).zero.old for seed in range(5) for unit in (True, False))


@pytest.mark.parametrize("seed", range(4))
def test_row_self_loops_numpy_matches_its_kernel(seed):
    rng = np.random.default_rng(seed)
    n = 50
    indptr, indices, data = _csr(rng, 70, n, 6)
    rows = rng.choice(70, size=40, replace=False).astype(np.int64)
    states = rng.integers(0, n, 40)
    for i in range(0, 40, 3):  # every third row's state one of its columns, when it has any
        if indptr[rows[i] + 1] > indptr[rows[i]]:
            states[i] = indices[indptr[rows[i] + 1] - 1]
    a, b = np.full(40, np.nan), np.full(40, np.nan)
    u = B.unsigned
    B.row_self_loops.py(u(indptr), u(indices), data, u(rows), u(states), a)
    B.row_self_loops_numpy(u(indptr), u(indices), data, u(rows), u(states), b)
    assert a.tobytes() == b.tobytes() and (a > 0).any()


def _mdp(root, model: str):
    from gspnr_cli.io import load_net
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore

    return build_mdp(explore(load_net(str(root / f"models/{model}.yaml"))))


def _three_ways(monkeypatch, solve) -> list:
    """``solve()`` with its sweeps compiled, by their numpy twin and as the interpreted loop."""
    results = []
    for way in ("compiled", "twin", "loop"):
        monkeypatch.setenv("GSPNR_JIT", "always" if way == "compiled" else "never")
        if way != "compiled":
            twin = way == "twin"
            fake = (lambda kernel, loop, floor, build, twin=twin: build() if twin else kernel.py)
            monkeypatch.setattr(B, "pick", fake)
            monkeypatch.setattr(A, "pick", fake)
        sol = solve()
        results.append((sol.values.tobytes(), sol.choice.tobytes(), sol.iterations, sol.bound, sol.method))
    return results


@pytest.mark.parametrize("model", ["navigation", "cleaning_rooms", "inspection_team"])
def test_average_solve_is_the_same_whichever_way_the_sweeps_run(root, monkeypatch, model):
    mdp = _mdp(root, model)
    results = _three_ways(monkeypatch, lambda: A.solve_average(mdp))
    assert results[0] == results[1] == results[2]
    assert results[0][4] == "value-iteration" and results[0][2] > 50  # the sweeps ran, and stopped on their bound


@pytest.mark.parametrize("model", ["navigation", "cleaning_rooms", "inspection_team"])
def test_time_discounted_solve_is_the_same_whichever_way_the_sweeps_run(root, monkeypatch, model):
    from gspnr_cli.planning.time_discount import solve_time_discounted

    mdp = _mdp(root, model)
    results = _three_ways(monkeypatch, lambda: solve_time_discounted(mdp, 0.01))
    assert results[0] == results[1] == results[2]
    assert results[0][2] > 10


def test_mid_size_models_pick_the_numpy_twins(root, monkeypatch):
    """Without numba loaded (the default's threshold), cleaning_rooms' average sweeps run by
    AverageWave and its time-discounted sweeps by the Wavefront (cheaper than the loop, and
    100 sweeps of them cost less than numba's start)."""
    from gspnr_cli import jit

    monkeypatch.setattr(jit, "compiles_from", lambda: float(jit.THRESHOLD))
    chosen = []
    real = B.pick

    def spy(kernel, loop, floor, build):
        chosen.append(real(kernel, loop, floor, build))
        return chosen[-1]

    monkeypatch.setattr(B, "pick", spy)
    monkeypatch.setattr(A, "pick", spy)
    mdp = _mdp(root, "cleaning_rooms")
    A.solve_average(mdp)
    from gspnr_cli.planning.time_discount import solve_time_discounted

    solve_time_discounted(mdp, 0.01)
    assert [type(c).__name__ for c in chosen] == ["AverageWave", "Wavefront"]
