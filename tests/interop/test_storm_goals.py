"""Reachability objectives (gspnr_cli/planning/goals.py) against Storm at the same precision:
``Pmax/Pmin=? [F "goal"]`` and ``R{"r"}min/max=? [F "goal"]`` on the MDP, ``Tmin/Tmax=? [F "goal"]``
on the Markov automaton (timed states Markovian with exit rate ``eta``); values per state, and
the exact value of our policy (``chain_values``) against Storm's optimum."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, HealthCheck, reject, settings
from hypothesis import strategies as st

stormpy = pytest.importorskip("stormpy")

from gspnr_cli.errors import GspnrError  # noqa: E402
from gspnr_cli.interop import storm as sb  # noqa: E402
from gspnr_cli.io import load_net  # noqa: E402
from gspnr_cli.model.predicates import parse_predicate  # noqa: E402
from gspnr_cli.planning.goals import chain_values, solve_goal, target_states  # noqa: E402
from gspnr_cli.planning.mdp import build_mdp  # noqa: E402
from gspnr_cli.planning.reachability import explore  # noqa: E402

from strategies import random_nets  # noqa: E402

RTOL, ATOL = 1e-6, 1e-9


def storm_model(mdp, target, ma: bool = False, reward=None):
    """The MDP (or Markov automaton) with labels ``init`` and ``goal`` and reward model ``r``."""
    from stormpy import datastructures as ds
    from stormpy import models

    labeling = models.StateLabeling(mdp.n_states)
    labeling.add_label("init")
    labeling.add_label_to_state("init", 0)
    labeling.add_label("goal")
    for s in np.flatnonzero(target):
        labeling.add_label_to_state("goal", int(s))
    r = mdp.reward if reward is None else reward
    rewards = models.SparseRewardModel[float](optional_state_action_reward_vector=np.asarray(r, float).tolist())
    comps = models.SparseModelComponents[float](transition_matrix=sb._matrix(mdp), state_labeling=labeling,
                                                reward_models={sb.REWARD_MODEL: rewards})
    if not ma:
        return models.SparseMdp[float](comps)
    timed = sb.markovian_states(mdp)
    comps.markovian_states = ds.BitVector(mdp.n_states, np.flatnonzero(timed).tolist())
    comps.exit_rates = np.where(timed, mdp.eta, 0.0).tolist()
    return models.SparseMA[float](comps)


FORMULA = {"probability": 'P{d}=? [F "goal"]', "time": 'T{d}=? [F "goal"]', "total": 'R{{"r"}}{d}=? [F "goal"]'}


def storm_values(mdp, target, what: str, maximize: bool):
    d = "max" if maximize else "min"
    reward, sign = mdp.reward, 1.0
    if what == "total" and not (mdp.reward >= 0).all():
        if not (mdp.reward <= 0).all():
            return None  # Storm's reachability rewards need one sign
        reward, sign, d = -mdp.reward, -1.0, ("min" if maximize else "max")
    model = storm_model(mdp, target, ma=(what == "time"), reward=reward)
    r = sb.check(model, FORMULA[what].format(d=d), mdp.n_states)
    return sign * r.values, r.seconds


def compare(mdp, target, what: str, maximize: bool, label: str):
    got = storm_values(mdp, target, what, maximize)
    if got is None:
        return None
    storm, _ = got
    try:
        sol = solve_goal(mdp, target, what, maximize, epsilon=1e-10)
    except GspnrError as e:
        if "unbounded" in str(e):
            return "unbounded"
        assert "infinite" in str(e), str(e)
        assert np.isinf(storm[0]), f"{label}: we refuse, Storm says {storm[0]}"
        return "infinite"
    fin = np.isfinite(storm)
    assert (np.isfinite(sol.values) == fin).all(), f"{label}: infinite values differ"
    err = np.abs(sol.values[fin] - storm[fin])
    assert (err <= RTOL * np.abs(storm[fin]) + ATOL).all(), f"{label}: max error {err.max()}"
    w = {"probability": None, "time": mdp.duration, "total": mdp.reward}[what]
    exact = chain_values(mdp.P[sol.choice], target, what, None if w is None else w[sol.choice])
    # our policy achieves Storm's optimum from the initial marking
    assert abs(exact[0] - storm[0]) <= RTOL * abs(storm[0]) + ATOL, f"{label}: our policy {exact[0]} vs {storm[0]}"
    return sol


SHIPPED = [("navigation", "L3", False), ("navigation", "L3", True), ("cleaning", "Mopping_L2 >= 1", False),
           ("inspection_team", "r.Photos >= 2", False), ("inspection_team", "Tanks_Rover and r.Photos >= 1", True)]


@pytest.mark.parametrize("name,pred,wait", SHIPPED)
@pytest.mark.parametrize("what", ["probability", "time", "total"])
@pytest.mark.parametrize("maximize", [True, False])
def test_shipped_models_match_storm(root, name, pred, wait, what, maximize):
    net = load_net(str(root / f"models/{name}.yaml"))
    ss = explore(net, allow_wait=wait)
    mdp = build_mdp(ss)
    target = target_states(ss.markings, mdp, parse_predicate(pred, net.places).holds)
    assert target.any()
    compare(mdp, target, what, maximize, f"{name} {pred} wait={wait} {what}")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.sampled_from(["probability", "time", "total"]), st.booleans(),
       st.integers(0, 20))
def test_random_nets_match_storm(net, wait, what, maximize, pick):
    try:
        ss = explore(net, allow_wait=wait, max_states=300, token_bound=8)
    except GspnrError:
        reject()  # unbounded, too large, or a timeless trap: not this test's subject
    mdp = build_mdp(ss)
    if what == "time" and sb.zeno_end_component(mdp):
        reject()  # Storm's Markov automata with Zeno loops are not reliable (interop/storm.py)
    preds = [f"{p} >= {k}" for p in net.places for k in (1, 2)] + [f"{net.places[0]} == 0"]
    pred = parse_predicate(preds[pick % len(preds)], net.places)
    target = target_states(ss.markings, mdp, pred.holds)
    compare(mdp, target, what, maximize, f"random {what}")


# --- JANI: the goal properties, checked by Storm on the exported model, equal our optima ----------

JANI_CASES = [("navigation", "L3 >= 1"), ("inspection_team", "r.Photos >= 2"),
              ("cleaning", "Mopping_L2 >= 1 or Vacuuming_L3 >= 1")]


def _jani_values(text: str, path, names):
    path.write_text(text, encoding="utf-8")
    model, props = stormpy.parse_jani_model(str(path))
    built = stormpy.build_model(model, props)
    env = sb.environment()
    out = {}
    for p in props:
        if p.get_name() not in names:
            continue
        r = stormpy.model_checking(built, p, environment=env)
        out[p.get_name()] = float(r.get_value_vector()[built.initial_states[0]])
    return built.nr_states, out


@pytest.mark.parametrize("name,pred", JANI_CASES)
def test_jani_goal_properties_match_ours(root, tmp_path, name, pred):
    from gspnr_cli.interop import jani

    net = load_net(str(root / f"models/{name}.yaml"))
    ss = explore(net)
    mdp = build_mdp(ss)
    text = jani.dumps(jani.to_jani(net, ss.markings.max(axis=0).tolist(), dead_reachable=False, until=pred))
    names = list(jani.GOAL_PROPERTIES)
    if (mdp.reward < 0).any():  # Storm's reachability rewards with negative rewards: it hung (stormpy 2.0)
        names = [p for p in names if not p.startswith("reward")]
    n, storm = _jani_values(text, tmp_path / "m.jani", names)
    assert n == ss.n_states
    target = target_states(ss.markings, mdp, parse_predicate(pred, net.places).holds)
    checked = 0
    for prop, what, maximize in [("reach_max", "probability", True), ("reach_min", "probability", False),
                                 ("time_to_goal_min", "time", False), ("time_to_goal_max", "time", True),
                                 ("reward_to_goal_min", "total", False), ("reward_to_goal_max", "total", True)]:
        if prop not in storm:
            continue
        try:
            ours = solve_goal(mdp, target, what, maximize, epsilon=1e-10).values[0]
        except GspnrError as e:
            assert ("infinite" in str(e) and storm[prop] == np.inf) or "unbounded" in str(e), (prop, str(e))
            continue
        assert abs(ours - storm[prop]) <= RTOL * abs(storm[prop]) + ATOL, (prop, ours, storm[prop])
        checked += 1
    assert checked >= 3


# --- time-bounded reachability: Storm's Pmax/Pmin=? [F<=T "goal"] on the Markov automaton ----------

TB_PRECISION = 1e-6  # Storm's unif+ (absolute) and our epsilon
_tb_set = []


def _timebounded_precision() -> None:
    """Storm's time-bounded precision is a process-wide setting (``--timebounded:*``), set once."""
    from stormpy import developer

    if _tb_set:
        return
    _tb_set.append(True)
    try:
        developer.set_from_exploded_string(["--timebounded:precision", repr(TB_PRECISION), "--timebounded:absolute"])
    except RuntimeError as e:  # already set in this process
        if "set multiple times" not in str(e):
            raise


WITHIN = [("navigation", "L3", 2.0, False), ("navigation", "L3 and NavigatingL1-L3 == 0", 1.5, True),
          ("cleaning", "Mopping_L2 >= 1", 3.0, False), ("inspection_team", "r.Photos >= 2", 40.0, False)]


@pytest.mark.parametrize("name,pred,T,wait", WITHIN)
@pytest.mark.parametrize("maximize", [True, False])
def test_time_bounded_matches_storm(root, name, pred, T, wait, maximize):
    from gspnr_cli.planning.bounded import evaluate_bounded, solve_bounded

    _timebounded_precision()
    net = load_net(str(root / f"models/{name}.yaml"))
    ss = explore(net, allow_wait=wait)
    mdp = build_mdp(ss)
    target = target_states(ss.markings, mdp, parse_predicate(pred, net.places).holds)
    d = "max" if maximize else "min"
    storm = sb.check(storm_model(mdp, target, ma=True), f'P{d}=? [F<={T!r} "goal"]', mdp.n_states).values[0]
    sol = solve_bounded(mdp, target, T, maximize, epsilon=TB_PRECISION)
    assert sol.converged
    assert abs(sol.values[0] - storm) <= sol.bound + TB_PRECISION, (sol.values[0], storm, sol.bound)
    # the stored schedule, evaluated exactly, is epsilon-optimal against Storm's optimum
    v = evaluate_bounded(mdp, target, T, np.zeros(mdp.n_choices), sol.schedule)[0][0]
    if maximize:
        assert storm - 2 * TB_PRECISION <= v <= storm + TB_PRECISION
    else:
        assert storm - TB_PRECISION <= v <= storm + 2 * TB_PRECISION
    if name == "inspection_team" and maximize:
        assert storm > 0.05  # a deadline that matters


def test_jani_within_properties_match_ours(root, tmp_path):
    from gspnr_cli.interop import jani
    from gspnr_cli.planning.bounded import solve_bounded

    _timebounded_precision()
    net = load_net(str(root / "models/inspection_team.yaml"))
    ss = explore(net)
    mdp = build_mdp(ss)
    pred, T = "r.Photos >= 2", 40.0
    text = jani.dumps(jani.to_jani(net, ss.markings.max(axis=0).tolist(), dead_reachable=False, until=pred,
                                   within=T))
    n, storm = _jani_values(text, tmp_path / "m.jani", list(jani.WITHIN_PROPERTIES))
    assert n == ss.n_states and set(storm) == set(jani.WITHIN_PROPERTIES)
    target = target_states(ss.markings, mdp, parse_predicate(pred, net.places).holds)
    for prop, maximize in (("reach_within_max", True), ("reach_within_min", False)):
        ours = solve_bounded(mdp, target, T, maximize, epsilon=TB_PRECISION)
        assert abs(ours.values[0] - storm[prop]) <= ours.bound + TB_PRECISION, (prop, ours.values[0], storm[prop])
    assert storm["reach_within_max"] > storm["reach_within_min"]
