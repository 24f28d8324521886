"""Solver results against hand-derived values, a brute-force reference, and exact evaluation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, HealthCheck, reject, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.planning.mdp import RANDOM_SWITCH, WAIT, build_mdp
from gspnr_cli.model.net import TransitionDef
from gspnr_cli.planning.reachability import explore
from gspnr_cli.planning.solvers import (METHODS, evaluate_average, evaluate_discounted, solve_average, solve_discounted,
                               solve_total)

import reference
from strategies import net_of, random_nets


def work_or_rest():
    """One robot in A chooses 'work' (W: reward 2/time, rate 1 back) or 'rest' (R: 1/time, rate 2)."""
    return net_of([("A", 1), ("W", 0), ("R", 0)],
                  [("work", "action"), ("rest", "action"), TransitionDef("doneW", "timed", rate=1.0),
                   TransitionDef("doneR", "timed", rate=2.0)],
                  [("A", "work", "in"), ("W", "work", "out"), ("W", "doneW", "in"), ("A", "doneW", "out"),
                   ("A", "rest", "in"), ("R", "rest", "out"), ("R", "doneR", "in"), ("A", "doneR", "out")],
                  place_rewards={"W": 2.0, "R": 1.0})


@pytest.mark.parametrize("method", ["value-iteration", "policy-iteration"])
def test_hand_derived_discounted(method):
    g = 0.99
    net = work_or_rest()
    mdp = build_mdp(explore(net))
    assert mdp.eta == 3.0  # max exit rate 2 + 1
    sol = solve_discounted(mdp, gamma=g, epsilon=1e-9, method=method)
    # always work: V(W) = 2/3 + g(1/3 V(A) + 2/3 V(W)), V(A) = g V(W)
    vw = (2 / 3) / (1 - 2 * g / 3 - g * g / 3)
    va = g * vw
    s = {net.marking_str(explore(net).markings[i]): i for i in range(mdp.n_markings)}
    assert sol.values[s["A=1"]] == pytest.approx(va, abs=1e-8)
    assert sol.values[s["W=1"]] == pytest.approx(vw, abs=1e-8)
    assert net.transitions[mdp.code[sol.choice[s["A=1"]]]] == "work"
    assert sol.bound <= 1e-9


def test_minimize_picks_rest():
    net = work_or_rest()
    mdp = build_mdp(explore(net))
    sol = solve_discounted(mdp, gamma=0.9, epsilon=1e-9, maximize=False)
    assert net.transitions[mdp.code[sol.choice[0]]] == "rest"


def test_gamma_out_of_range():
    mdp = build_mdp(explore(work_or_rest()))
    for g in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(GspnrError, match=r"^gamma must be in \(0, 1\)"):
            solve_discounted(mdp, gamma=g)


@pytest.mark.parametrize("method", ["value-iteration", "policy-iteration"])
def test_solution_says_whether_it_converged(method):
    # the same MDP solved to the end and stopped after one iteration: only the first converged,
    # and the stopped one's bound is above epsilon (value iteration) or its policy was not stable
    mdp = build_mdp(explore(work_or_rest()))
    full = solve_discounted(mdp, gamma=0.99, epsilon=1e-9, method=method)
    assert full.converged and full.status == "converged"
    cut = solve_discounted(mdp, gamma=0.99, epsilon=1e-9, method=method, max_iterations=1)
    assert not cut.converged and cut.status == "iteration limit"
    if method == "value-iteration":
        assert cut.bound > 1e-9 >= full.bound


@pytest.mark.parametrize("method", ["value-iteration", "policy-iteration"])
def test_average_solution_says_whether_it_converged(method):
    mdp = build_mdp(explore(work_or_rest()))
    assert solve_average(mdp, epsilon=1e-9, method=method).converged
    assert not solve_average(mdp, epsilon=1e-9, method=method, max_iterations=1).converged


def _compare_with_reference(net, wait, gamma, method):
    markings, kinds, states, eta = reference.mdp(net, allow_wait=wait)
    ref = reference.discounted_values(states, gamma)
    ss = explore(net, allow_wait=wait, check_traps=False)
    mdp = build_mdp(ss)
    assert mdp.eta == pytest.approx(eta)
    assert mdp.n_states == len(states)
    assert mdp.n_choices == sum(len(c) for c in states.values())
    sol = solve_discounted(mdp, gamma=gamma, epsilon=1e-7, method=method)
    index = {tuple(int(x) for x in m): i for i, m in enumerate(ss.markings)}
    for k, m in enumerate(markings):
        assert sol.values[index[m]] == pytest.approx(ref[k], abs=1e-6, rel=1e-9)
    # exact evaluation of the returned policy is within the reported bound of the optimum
    exact = evaluate_discounted(mdp, sol.choice, gamma)
    opt = np.array([ref[k] for k in range(len(markings))])
    order = np.array([index[m] for m in markings])
    assert np.max(np.abs(exact[order] - opt)) <= max(sol.bound, 1e-9) + 1e-7
    return mdp, sol


@pytest.mark.parametrize("method", ["value-iteration", "policy-iteration"])
def test_shipped_navigation_matches_reference(root, method):
    net = load_net(str(root / "models/navigation.yaml"))
    for wait in (False, True):
        _compare_with_reference(net, wait, 0.99, method)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.sampled_from([0.5, 0.9, 0.99]),
       st.sampled_from(["value-iteration", "policy-iteration"]))
def test_random_nets_discounted_match_reference(net, wait, gamma, method):
    try:
        reference.explore(net, allow_wait=wait, token_bound=6, max_states=400)
    except reference.TooBig:
        reject()  # beyond the reference: an invalid example, not a pass
    mdp, sol = _compare_with_reference(net, wait, gamma, method)
    codes = set(mdp.code.tolist())
    assert codes <= set(range(net.n_transitions)) | {RANDOM_SWITCH, WAIT, -3}


def _our_index(states: dict, n_markings: int) -> dict:
    waits = sorted(k[1] for k in states if isinstance(k, tuple))
    idx = {i: i for i in range(n_markings)}
    idx.update({("wait", w): n_markings + r for r, w in enumerate(waits)})
    return idx


def _brute_force(states, evaluate, maximize):
    pols = reference.policies(states)
    if pols is None:
        return None
    results = [evaluate(states, p) for p in pols]
    return pols, results


AVG_TOL = {"policy-iteration": 1e-9, "value-iteration": 1e-6}  # PI exact; VI within epsilon


@pytest.mark.parametrize("method", METHODS)
def test_hand_derived_average(method):
    # always work: the robot is in W all the time (A takes no time): 2 per time unit
    sol = solve_average(build_mdp(explore(work_or_rest())), method=method)
    assert sol.method == method
    assert sol.values[0] == pytest.approx(2.0, abs=AVG_TOL[method])
    sol = solve_average(build_mdp(explore(work_or_rest())), maximize=False, method=method)
    assert sol.values[0] == pytest.approx(1.0, abs=AVG_TOL[method])


@pytest.mark.parametrize("method", METHODS)
def test_cleaning_average_hand_derived(root, method):
    # each robot earns 10 per 30 time units vacuuming or 15 per 45 mopping: 1/3 per robot;
    # travelling costs, so staying in L1 is optimal: 2/3 for the team
    net = load_net(str(root / "models/cleaning.yaml"))
    mdp = build_mdp(explore(net))
    sol = solve_average(mdp, method=method)
    assert sol.method == method
    assert sol.values[0] == pytest.approx(2 / 3, abs=AVG_TOL[method])
    assert sol.bound <= 1e-6
    # the returned policy is as good as the values say (independent stationary evaluation)
    assert evaluate_average(mdp, sol.choice)[0] == pytest.approx(2 / 3, abs=AVG_TOL[method])


def test_total_hand_derived():
    # A -(go, reward 5)-> B -(timed rate 2, place reward 1 on B)-> C dead: 5 + 1/2
    net = net_of([("A", 1), ("B", 0), ("C", 0)],
                 [("go", "action"), ("skip", "action"), TransitionDef("t", "timed", rate=2.0)],
                 [("A", "go", "in"), ("B", "go", "out"), ("A", "skip", "in"), ("C", "skip", "out"),
                  ("B", "t", "in"), ("C", "t", "out")],
                 place_rewards={"B": 1.0}, transition_rewards={"go": 5.0, "skip": 1.0})
    mdp = build_mdp(explore(net))
    sol = solve_total(mdp)
    assert sol.values[0] == pytest.approx(5.5, abs=1e-12)
    assert net.transitions[mdp.code[sol.choice[0]]] == "go"
    assert solve_total(mdp, maximize=False).values[0] == pytest.approx(1.0, abs=1e-12)


def test_total_unbounded_is_refused(root):
    mdp = build_mdp(explore(load_net(str(root / "models/navigation.yaml"))))
    with pytest.raises(GspnrError, match="total reward is unbounded.*; use objective discounted or objective "
                                         "average$") as info:  # the library names its parameter
        solve_total(mdp)
    assert info.value.as_options().endswith("; use --objective discounted or --objective average")  # the CLI's


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.booleans())
def test_random_nets_average_and_total_match_brute_force(net, wait, maximize):
    try:
        # more than 40 markings: rejected below; TooBig here stops exploring at the 41st
        # (the full exploration of a net rejected anyway took most of this test's time)
        reference.explore(net, allow_wait=wait, max_states=40)
        markings, kinds, states, eta = reference.mdp(net, allow_wait=wait)
    except reference.TooBig:
        reject()  # beyond the reference: an invalid example, not a pass
    if len(markings) > 40:
        reject()  # beyond the reference: an invalid example, not a pass
    bf_avg = _brute_force(states, reference.average_of_policy, maximize)
    if bf_avg is None:
        reject()  # beyond the reference: an invalid example, not a pass
    mdp = build_mdp(explore(net, allow_wait=wait, check_traps=False))
    idx = _our_index(states, mdp.n_markings)
    pick = max if maximize else min
    pols, results = bf_avg
    if all(r is not None for r in results):
        for method in METHODS:
            sol = solve_average(mdp, maximize=maximize, method=method)
            for k in states:
                assert sol.values[idx[k]] == pytest.approx(pick(r[k] for r in results), abs=1e-6)
            assert sol.bound <= 1e-6
            achieved = evaluate_average(mdp, sol.choice)
            assert np.allclose(achieved, sol.values, atol=2e-6)
    totals = [reference.total_of_policy(states, p) for p in pols]
    try:
        sol = solve_total(mdp, maximize=maximize)
    except GspnrError as e:
        assert "unbounded" in str(e)
        assert any(t is None for t in totals)  # some policy cycles through reward forever
        return
    assert all(t is not None for t in totals)
    for k in states:
        assert sol.values[idx[k]] == pytest.approx(pick(t[k] for t in totals), abs=1e-8)
