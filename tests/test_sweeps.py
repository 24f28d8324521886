"""Value-iteration sweeps: each operator's bound is sound on its own, compiled and interpreted
kernels give the same bits, and the greedy policy of the last sweep is as good as the bound says.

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

from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
from gspnr_cli.planning.solvers import OPERATORS, _vi_discounted, evaluate_discounted, solve_average, solve_discounted

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from fms_family import fms_net  # noqa: E402
from grid_family import grid_net  # noqa: E402
from stress_family import stress_net  # noqa: E402
from test_reachability import random_nets  # noqa: E402


def _models(root: Path) -> dict:
    return {"navigation": lambda: load_net(str(root / "models" / "navigation.yaml")),
            "cleaning": lambda: load_net(str(root / "models" / "cleaning.yaml")),
            "grid3x2": lambda: grid_net(3, 2), "fms4": lambda: fms_net(4), "stress3x2": lambda: stress_net(3, 2)}


def _check_sound(mdp, values, choice, width, gamma, maximize, exact):
    tol = 1e-9 * (1.0 + np.abs(exact).max())
    assert width <= 1e-6
    assert np.abs(values - exact).max() <= width / 2 + tol  # midpoint within half the width
    policy = evaluate_discounted(mdp, choice, gamma)
    gap = (exact - policy) if maximize else (policy - exact)
    assert gap.min() >= -tol and gap.max() <= width + tol  # the policy is within the width of optimal


@pytest.mark.parametrize("model", ["navigation", "cleaning", "grid3x2", "fms4", "stress3x2"])
@pytest.mark.parametrize("operator", OPERATORS)
@pytest.mark.parametrize("maximize", [True, False])
def test_each_operator_is_sound(root, model, operator, maximize):
    mdp = build_mdp(explore(_models(root)[model]()))
    exact = solve_discounted(mdp, gamma=0.95, maximize=maximize, method="policy-iteration").values
    values, choice, width, it = _vi_discounted(mdp, 0.95, 1e-6, maximize, 100_000, None, (operator,))
    assert it > 0
    _check_sound(mdp, values, choice, width, 0.95, maximize, exact)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(random_nets(), st.sampled_from(OPERATORS), st.booleans(), st.sampled_from([0.5, 0.9, 0.99]))
def test_random_nets_each_operator_is_sound(net, operator, maximize, gamma):
    try:
        mdp = build_mdp(explore(net, token_bound=6, max_states=2000))
    except GspnrError:
        return
    exact = solve_discounted(mdp, gamma=gamma, maximize=maximize, method="policy-iteration").values
    values, choice, width, _ = _vi_discounted(mdp, gamma, 1e-6, maximize, 1_000_000, None, (operator,))
    _check_sound(mdp, values, choice, width, gamma, maximize, exact)


@pytest.mark.parametrize("objective", ["discounted", "average"])
def test_compiled_and_interpreted_sweeps_agree_bitwise(monkeypatch, objective):
    mdp = build_mdp(explore(fms_net(6)))
    solve = solve_discounted if objective == "discounted" else solve_average
    out = []
    for mode in ("never", "always"):
        monkeypatch.setenv("GSPNR_JIT", mode)
        sol = solve(mdp)
        out.append((sol.values.tobytes(), sol.choice.tobytes(), sol.iterations, sol.bound))
    assert out[0] == out[1]


def test_gauss_seidel_needs_fewer_sweeps_on_a_grid():
    """The reason the chain exists: on a cyclic map, Gauss-Seidel in reverse breadth-first order
    needs far fewer sweeps than Jacobi (counts, not seconds)."""
    mdp = build_mdp(explore(grid_net(3, 2)))
    its = {op: _vi_discounted(mdp, 0.99, 1e-6, True, 100_000, None, (op,))[3] for op in OPERATORS}
    assert its["gauss-seidel"] < 0.6 * min(its["jacobi"], its["jacobi-selfloop-free"])
