"""Value-iteration sweeps: the Gauss-Seidel bound is sound, compiled and interpreted kernels
give the same bits, and the greedy policy of the last sweep is as good as the bound says.

The reference is exact: policy iteration (a sparse LU solve per policy) for the optimum, and
``evaluate_discounted`` (one LU solve) for the value of the returned policy.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gspnr_cli.io import load_net
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
from gspnr_cli.planning.solvers import evaluate_discounted, solve_average, solve_discounted

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from explore_families import fms_net  # noqa: E402
from grid_family import grid_net  # noqa: E402
from stress_family import stress_net  # noqa: E402
from strategies import explore_or_refused, random_nets  # noqa: E402


def _models(root: Path) -> dict:
    return {"navigation": lambda: load_net(str(root / "models" / "navigation.yaml")),
            "cleaning": lambda: load_net(str(root / "models" / "cleaning.yaml")),
            "grid3x2": lambda: grid_net(3, 2), "fms2": lambda: fms_net(2), "stress3x2": lambda: stress_net(3, 2)}


def _check_sound(mdp, values, choice, width, gamma, maximize, exact):
    tol = 1e-9 * (1.0 + np.abs(exact).max())
    assert width <= 1e-6
    assert np.abs(values - exact).max() <= width / 2 + tol  # midpoint within half the width
    policy = evaluate_discounted(mdp, choice, gamma)
    gap = (exact - policy) if maximize else (policy - exact)
    assert gap.min() >= -tol and gap.max() <= width + tol  # the policy is within the width of optimal


@pytest.mark.parametrize("model", ["navigation", "cleaning", "grid3x2", "fms2", "stress3x2"])
@pytest.mark.parametrize("maximize", [True, False])
@pytest.mark.parametrize("gamma", [0.95, 0.999])
def test_gauss_seidel_bound_is_sound(root, model, maximize, gamma):
    mdp = build_mdp(explore(_models(root)[model]()))
    exact = solve_discounted(mdp, gamma=gamma, maximize=maximize, method="policy-iteration").values
    sol = solve_discounted(mdp, gamma=gamma, maximize=maximize)
    assert sol.iterations > 0
    _check_sound(mdp, sol.values, sol.choice, sol.bound, gamma, maximize, exact)


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(random_nets(), st.booleans(), st.sampled_from([0.5, 0.9, 0.99]))
def test_random_nets_bound_is_sound(net, maximize, gamma):
    ss = explore_or_refused(net, token_bound=6, max_states=2000)
    if ss is None:
        return  # an expected refusal, recorded
    mdp = build_mdp(ss)
    exact = solve_discounted(mdp, gamma=gamma, maximize=maximize, method="policy-iteration").values
    sol = solve_discounted(mdp, gamma=gamma, maximize=maximize)
    _check_sound(mdp, sol.values, sol.choice, sol.bound, gamma, maximize, exact)


@pytest.mark.parametrize("objective", ["discounted", "average"])
def test_compiled_and_interpreted_sweeps_agree_bitwise(monkeypatch, objective):
    mdp = build_mdp(explore(fms_net(3)))
    solve = solve_discounted if objective == "discounted" else solve_average
    out = []
    for mode in ("never", "always"):
        monkeypatch.setenv("GSPNR_JIT", mode)
        sol = solve(mdp)
        out.append((sol.values.tobytes(), sol.choice.tobytes(), sol.iterations, sol.bound))
    assert out[0] == out[1]


def _plain_vi_sweeps(mdp, gamma: float, epsilon: float) -> int:
    """Sweeps of plain (Jacobi) value iteration until the sup-norm rule guarantees ``epsilon``."""
    v, it = np.zeros(mdp.n_states), 0
    while True:
        it += 1
        new = np.maximum.reduceat(mdp.reward + gamma * (mdp.P @ v), mdp.row_start[:-1])
        res, v = float(np.abs(new - v).max()), new
        if 2 * gamma * res / (1 - gamma) <= epsilon:
            return it


def test_gauss_seidel_needs_fewer_sweeps_on_a_grid():
    """Why Gauss-Seidel: on a cyclic map it needs several times fewer sweeps than plain value
    iteration at the same guarantee (counts, not seconds)."""
    mdp = build_mdp(explore(grid_net(3, 2)))
    assert solve_discounted(mdp).iterations < 0.3 * _plain_vi_sweeps(mdp, 0.99, 1e-6)
