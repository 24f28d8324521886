"""Our solvers against the Storm model checker (an independent implementation).

Values must agree within ``RTOL`` relative plus ``ATOL`` absolute, per MDP state; so must the
exact value of our returned policy (it is as good as Storm's optimum), and the exact value,
by our evaluators, of Storm's scheduler (it is as good as our optimum). Long-run averages
are checked on the matching Markov automaton (see ``gspnr_cli/interop/storm.py``).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, HealthCheck, reject, settings
from hypothesis import strategies as st

stormpy = pytest.importorskip("stormpy")

from gspnr_cli.interop import storm as sb  # noqa: E402
from gspnr_cli.errors import GspnrError  # noqa: E402
from gspnr_cli.io import load_net  # noqa: E402
from gspnr_cli.planning.mdp import build_mdp, maximal_end_components  # noqa: E402
from gspnr_cli.model.net import TransitionDef  # noqa: E402
from gspnr_cli.planning.reachability import explore  # noqa: E402
from gspnr_cli.planning.solvers import (  # noqa: E402
    evaluate_average, evaluate_discounted, solve_average, solve_discounted, solve_total)

from strategies import net_of, random_nets  # noqa: E402

RTOL, ATOL = 1e-6, 1e-9
EPSILON = 1e-10  # our value-iteration bound, well inside the tolerance


def assert_agree(ours, storm, what: str) -> None:
    ours, storm = np.asarray(ours, dtype=float), np.asarray(storm, dtype=float)
    assert ours.shape == storm.shape, what
    assert np.isfinite(storm).all(), f"{what}: Storm reports non-finite values"
    err = np.abs(ours - storm)
    tol = RTOL * np.abs(storm) + ATOL
    if not (err <= tol).all():
        s = int(np.argmax(err - tol))
        raise AssertionError(f"{what}: state {s}: ours {ours[s]!r} vs Storm {storm[s]!r} "
                             f"({int((err > tol).sum())} of {len(err)} states disagree)")


def _mdp(root, name: str, wait: bool = False):
    return build_mdp(explore(load_net(str(root / f"models/{name}.yaml")), allow_wait=wait))


def unbounded_states(mdp) -> np.ndarray:
    """States of end components with a non-zero-reward internal choice (why ours refuses total)."""
    _, internal = maximal_end_components(mdp)
    return np.unique(mdp.choice_state[internal & (mdp.reward != 0)])


# --- the bridge itself -----------------------------------------------------------------------------

def test_bridge_imports_without_stormpy():
    code = ("import sys; sys.modules['stormpy'] = None; import gspnr_cli.interop.storm as b; "
            "assert 'stormpy' not in [m for m in sys.modules if sys.modules[m] is not None]; print(b.REWARD_MODEL)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "r"


@pytest.mark.parametrize("wait", [False, True])
def test_to_storm_copies_the_mdp(root, wait):
    mdp = _mdp(root, "navigation", wait)
    m = sb.to_storm(mdp)
    assert (m.nr_states, m.nr_choices, m.nr_transitions) == (mdp.n_states, mdp.n_choices, mdp.P.nnz)
    assert list(m.initial_states) == [0] and list(m.labeling.get_states("init")) == [0]
    M = m.transition_matrix
    for s in range(mdp.n_states):
        assert (M.get_row_group_start(s), M.get_row_group_end(s)) == (mdp.row_start[s], mdp.row_start[s + 1])
    for c in range(mdp.n_choices):
        row = mdp.P[c]
        assert [(e.column, e.value) for e in M.get_row(c)] == list(zip(row.indices.tolist(), row.data.tolist()))
    assert list(m.get_reward_model("r").state_action_rewards) == mdp.reward.tolist()
    ma = sb.to_storm_ma(mdp)
    timed = sb.markovian_states(mdp)
    assert list(ma.markovian_states) == np.flatnonzero(timed).tolist()
    assert list(ma.exit_rates) == np.where(timed, mdp.eta, 0.0).tolist()
    assert (ma.nr_states, ma.nr_choices, ma.nr_transitions) == (mdp.n_states, mdp.n_choices, mdp.P.nnz)


# --- shipped examples ------------------------------------------------------------------------------

SHIPPED = [("navigation", False), ("navigation", True), ("cleaning", False), ("cleaning", True)]


def _check_discounted(mdp, gamma, maximize, method="value-iteration", what=""):
    model = sb.to_storm(mdp)
    storm = sb.check(model, sb.discounted_formula(gamma, maximize), mdp.n_states, mdp.row_start)
    assert storm.seconds >= 0
    sol = solve_discounted(mdp, gamma=gamma, epsilon=EPSILON, maximize=maximize, method=method)
    assert_agree(sol.values, storm.values, f"{what} discounted values")
    assert_agree(evaluate_discounted(mdp, sol.choice, gamma), storm.values, f"{what} our policy")
    assert_agree(evaluate_discounted(mdp, storm.choice, gamma), sol.values, f"{what} Storm's scheduler")
    values, _ = sb.storm_discounted(mdp, gamma, maximize)
    assert_agree(values, storm.values, f"{what} storm_discounted")
    return sol, storm


@pytest.mark.parametrize("name,wait", SHIPPED)
@pytest.mark.parametrize("gamma", [0.9, 0.99])
@pytest.mark.parametrize("maximize", [True, False])
def test_shipped_discounted(root, name, wait, gamma, maximize):
    mdp = _mdp(root, name, wait)
    for method in ("value-iteration", "policy-iteration"):
        _check_discounted(mdp, gamma, maximize, method, f"{name} wait={wait} {method}")


@pytest.mark.parametrize("maximize", [True, False])
def test_solar_farm_discounted(root, maximize):
    mdp = _mdp(root, "solar_farm")
    assert mdp.n_states > 50_000
    sol, storm = _check_discounted(mdp, 0.99, maximize, what="solar_farm")
    print(f"solar_farm discounted {'max' if maximize else 'min'}: {mdp.n_states} states, "
          f"Storm {storm.seconds:.2f} s, ours {sol.iterations} iterations")


def _check_average(mdp, maximize, what=""):
    storm = sb.check(sb.to_storm_ma(mdp), sb.average_formula(maximize), mdp.n_states, mdp.row_start)
    sol = solve_average(mdp, maximize=maximize, epsilon=1e-10)
    assert_agree(sol.values, storm.values, f"{what} average values")
    assert_agree(evaluate_average(mdp, sol.choice), storm.values, f"{what} our policy")
    assert_agree(evaluate_average(mdp, storm.choice), sol.values, f"{what} Storm's scheduler")
    values, seconds = sb.storm_average(mdp, maximize)
    assert_agree(values, storm.values, f"{what} storm_average")
    return sol, storm


@pytest.mark.parametrize("name,wait", SHIPPED)
@pytest.mark.parametrize("maximize", [True, False])
def test_shipped_average(root, name, wait, maximize):
    _check_average(_mdp(root, name, wait), maximize, f"{name} wait={wait}")


def test_cleaning_average_is_per_unit_of_time(root):
    # hand-derived in test_solvers: 2/3 per time unit; Storm's per-STEP LRA of the MDP differs
    mdp = _mdp(root, "cleaning")
    values, _ = sb.storm_average(mdp, True)
    assert values[0] == pytest.approx(2 / 3, rel=1e-9)
    per_step = sb.check(sb.to_storm(mdp), sb.average_formula(True), mdp.n_states).values
    assert abs(per_step[0] - 2 / 3) > 1e-3


def _loop_net(with_back: bool):
    """A -go-> B; B -back-> A (reward 1; a loop of immediate choices) and B -leave-> C;
    C -t (rate 1)-> A, place reward 2 on C."""
    trans = [("go", "action"), ("leave", "action"), TransitionDef("t", "timed", rate=1.0)]
    arcs = [("A", "go", "in"), ("B", "go", "out"), ("B", "leave", "in"), ("C", "leave", "out"),
            ("C", "t", "in"), ("A", "t", "out")]
    if with_back:
        trans.append(("back", "action"))
        arcs += [("B", "back", "in"), ("A", "back", "out")]
    return net_of([("A", 1), ("B", 0), ("C", 0)], trans, arcs, place_rewards={"C": 2.0},
                  transition_rewards={"back": 1.0} if with_back else {"leave": 0.5})


def test_zeno_loop_gets_no_markov_automaton():
    mdp = build_mdp(explore(_loop_net(True)))
    assert sb.zeno_end_component(mdp)
    with pytest.raises(ValueError, match="Zeno"):
        sb.storm_average(mdp, False)
    # without the loop: go, leave (0.5), then 1 time unit in C earning 2: 2.5 per unit of time
    mdp = build_mdp(explore(_loop_net(False)))
    assert not sb.zeno_end_component(mdp)
    values, _ = sb.storm_average(mdp, True)
    assert values == pytest.approx(np.full(mdp.n_states, 2.5), rel=1e-9)
    assert_agree(solve_average(mdp, epsilon=1e-10).values, values, "average")


@pytest.mark.parametrize("wait", [False, True])
def test_navigation_total_unbounded(root, wait):
    mdp = _mdp(root, "navigation", wait)
    assert (mdp.reward >= 0).all()
    with pytest.raises(GspnrError, match="total reward is unbounded"):
        solve_total(mdp)
    values, _ = sb.storm_total(mdp, maximize=True)
    bad = unbounded_states(mdp)
    assert len(bad) and np.isposinf(values[bad]).all() and np.isposinf(values[0])


def _go_or_skip(sign: float):
    """test_solvers.test_total_hand_derived (max 5 + 1/2, min 1), rewards times ``sign``."""
    return net_of([("A", 1), ("B", 0), ("C", 0)],
                  [("go", "action"), ("skip", "action"), TransitionDef("t", "timed", rate=2.0)],
                  [("A", "go", "in"), ("B", "go", "out"), ("A", "skip", "in"), ("C", "skip", "out"),
                   ("B", "t", "in"), ("C", "t", "out")],
                  place_rewards={"B": sign * 1.0}, transition_rewards={"go": sign * 5.0, "skip": sign * 1.0})


@pytest.mark.parametrize("maximize,expected", [(True, 5.5), (False, 1.0)])
def test_total_hand_derived_net(maximize, expected):
    mdp = build_mdp(explore(_go_or_skip(1.0)))
    values, _ = sb.storm_total(mdp, maximize)
    assert values[0] == pytest.approx(expected, rel=1e-9)
    assert_agree(solve_total(mdp, maximize).values, values, "total")
    # rewards all <= 0: storm_total asks Storm the opposite direction on -r
    neg = build_mdp(explore(_go_or_skip(-1.0)))
    nvalues, _ = sb.storm_total(neg, not maximize)
    assert nvalues[0] == pytest.approx(-expected, rel=1e-9)
    assert_agree(solve_total(neg, not maximize).values, nvalues, "total, negative rewards")


# --- random nets -----------------------------------------------------------------------------------

@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.booleans(), st.sampled_from(["value-iteration", "policy-iteration"]))
def test_random_nets_match_storm(net, wait, maximize, method):
    try:
        ss = explore(net, allow_wait=wait, token_bound=6, max_states=3000, check_traps=False)
    except GspnrError:
        reject()  # beyond the reference: an invalid example, not a pass
    mdp = build_mdp(ss)
    for gamma in (0.9, 0.99):
        _check_discounted(mdp, gamma, maximize, method, f"gamma={gamma}")

    # long-run average per unit of time (not defined for Storm under Zeno behaviour)
    if sb.zeno_end_component(mdp):
        with pytest.raises(ValueError, match="Zeno"):
            sb.to_storm_ma(mdp)
    else:
        sol = solve_average(mdp, maximize=maximize, epsilon=1e-10)  # time can pass: ours must not refuse
        storm = sb.check(sb.to_storm_ma(mdp), sb.average_formula(maximize), mdp.n_states, mdp.row_start)
        assert_agree(sol.values, storm.values, "average values")
        assert_agree(evaluate_average(mdp, sol.choice), storm.values, "average: our policy")
        assert_agree(evaluate_average(mdp, storm.choice), sol.values, "average: Storm's scheduler")

    # total reward (Storm needs rewards of one sign)
    positive, negative = (mdp.reward > 0).any(), (mdp.reward < 0).any()
    try:
        sol = solve_total(mdp, maximize=maximize)
    except GspnrError as e:
        assert "unbounded" in str(e)
        bad = unbounded_states(mdp)
        assert len(bad)
        if not negative:  # a positive-reward end component: Storm's max is +inf there
            assert np.isposinf(sb.storm_total(mdp, True)[0][bad]).all()
        elif not positive:
            assert np.isneginf(sb.storm_total(mdp, False)[0][bad]).all()
        return
    if positive and negative:
        with pytest.raises(NotImplementedError):
            sb.storm_total(mdp, maximize)
        return
    values, _ = sb.storm_total(mdp, maximize)
    assert_agree(sol.values, values, "total values")
