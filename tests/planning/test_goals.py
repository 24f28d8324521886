"""Reachability objectives (gspnr_cli/planning/goals.py) against hand-derived values and a brute
force over every deterministic stationary policy of the independent reference MDP
(tests/reference.py), each policy's chain solved exactly with dense linear algebra."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import json_of
from hypothesis import event, given, HealthCheck, reject, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import TransitionDef
from gspnr_cli.model.predicates import parse_predicate
from gspnr_cli.planning.goals import absorbing_mdp, chain_values, reach_sets, solve_goal, target_states
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore

import reference
from strategies import net_of, random_nets


def _index(states: dict, n_markings: int) -> dict:
    waits = sorted(k[1] for k in states if isinstance(k, tuple))
    idx = {i: i for i in range(n_markings)}
    idx.update({("wait", w): n_markings + r for r, w in enumerate(waits)})
    return idx


def policy_values(states: dict, policy: dict, goal: set, what: str) -> np.ndarray:
    """One policy's probability of reaching ``goal``, or expected time / reward until it
    (inf where the goal is missed with positive probability), per reference state."""
    keys, P, r, tau = reference._chain(states, policy)
    n = len(keys)
    T = np.array([k in goal for k in keys])
    P = P.copy()
    P[T] = 0.0
    P[T, np.flatnonzero(T)] = 1.0  # target absorbing
    reach = T.copy()  # graph: can reach the target
    while True:
        new = reach | ((P[:, reach] > 0).any(axis=1))
        if (new == reach).all():
            break
        reach = new
    Q = reach & ~T
    prob = np.where(T, 1.0, 0.0)
    if Q.any():
        prob[Q] = np.linalg.solve(np.eye(int(Q.sum())) - P[np.ix_(Q, Q)], P[np.ix_(Q, T)].sum(axis=1))
    if what == "probability":
        return prob
    w = tau if what == "time" else r
    sure = prob > 1 - 1e-9
    val = np.full(n, np.inf)
    val[T] = 0.0
    F = sure & ~T
    if F.any():
        val[F] = np.linalg.solve(np.eye(int(F.sum())) - P[np.ix_(F, F)], w[F])
    return val


def brute_force(states: dict, goal: set, what: str, maximize: bool):
    pols = reference.policies(states, limit=64)
    if pols is None:
        return None
    vals = np.array([policy_values(states, p, goal, what) for p in pols])
    return (vals.max(axis=0) if maximize else vals.min(axis=0)), pols


def _predicates(net):
    return [f"{p} >= {k}" for p in net.places for k in (1, 2)] + [f"{net.places[0]} == 0"]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.sampled_from(["probability", "time", "total"]), st.booleans(),
       st.integers(0, 20))
def test_random_nets_match_brute_force(net, wait, what, maximize, pick):
    try:
        reference.explore(net, allow_wait=wait, token_bound=6, max_states=20)  # small ones only, fast
        markings, kinds, states, eta = reference.mdp(net, allow_wait=wait)
    except reference.TooBig:
        reject()  # beyond the reference: an invalid example, not a pass
    if len(markings) > 20:
        reject()  # beyond the reference: an invalid example, not a pass
    preds = _predicates(net)
    text = preds[pick % len(preds)]
    pred = parse_predicate(text, net.places)
    goal = {k for k in states if pred.holds(np.array(markings[k[1] if isinstance(k, tuple) else k]))}
    bf = brute_force(states, goal, what, maximize)
    if bf is None:
        reject()  # too many policies for the brute force
    best, pols = bf
    ss = explore(net, allow_wait=wait, check_traps=False)
    mdp = build_mdp(ss)
    assert mdp.eta == eta
    idx = _index(states, mdp.n_markings)
    keys = list(states)
    order = np.array([idx[k] for k in keys])
    target = target_states(ss.markings, mdp, pred.holds)
    try:
        sol = solve_goal(mdp, target, what, maximize)
    except GspnrError as e:
        if "unbounded" in str(e):  # some policy cycles through reward of the paying sign
            assert what == "total"
            assert _paying_cycle(states, pols, goal, maximize)
            event(f"{what}: unbounded")
            return
        assert "infinite" in str(e)
        assert best[keys.index(0)] == np.inf
        event(f"{what}: infinite")
        return
    event(f"{what}: {'decision' if len(mdp.decision_states) else 'no decision'}, "
          f"value {'in (0, 1)' if 0 < sol.values[0] < 1 else sol.values[0] if what == 'probability' else 'finite'}")
    assert what == "probability" or np.isfinite(best[keys.index(0)])
    ours = sol.values[order]
    finite = np.isfinite(best)
    assert (np.isfinite(ours) == finite).all(), (ours, best)
    assert np.allclose(ours[finite], best[finite], rtol=1e-9, atol=1e-9), (ours, best)
    # the returned policy achieves the values (the reference's chain of our choices)
    pol = {}
    for k in keys:
        row = int(sol.choice[idx[k]]) - int(mdp.row_start[idx[k]])
        pol[k] = row
    achieved = policy_values(states, pol, goal, what)
    reach = _reachable(states, pol, goal)
    assert np.allclose(achieved[reach], best[reach], rtol=1e-9, atol=1e-9), (achieved, best)


def _reachable(states: dict, policy: dict, goal: set) -> np.ndarray:
    """Reference states the policy reaches from the initial marking before the goal."""
    keys = list(states)
    seen, todo = {0}, [0]
    while todo:
        k = todo.pop()
        if k in goal:
            continue
        for s in states[k][policy[k]][3]:
            if s not in seen:
                seen.add(s)
                todo.append(s)
    return np.array([k in seen for k in keys])


def _paying_cycle(states, pols, goal, maximize) -> bool:
    """Whether some policy's chain has a recurrent non-goal state earning reward of the paying sign."""
    for p in pols:
        keys, P, r, _ = reference._chain(states, p)
        L = reference._limit(P)
        rec = (np.diag(L) > 1e-12) & np.array([k not in goal for k in keys])
        if ((r[rec] > 0) if maximize else (r[rec] < 0)).any():
            return True
    return False


# --- hand-derived ----------------------------------------------------------------------------------

def dock_or_explore():
    """A robot at A picks 'safe' (to S, timed rate 1 to Goal) or 'risky' (to R: rate 3 to Goal,
    rate 1 to Fail, dead)."""
    return net_of([("A", 1), ("S", 0), ("R", 0), ("Goal", 0), ("Fail", 0)],
                  [("safe", "action"), ("risky", "action"), TransitionDef("s", "timed", rate=1.0),
                   TransitionDef("r", "timed", rate=3.0), TransitionDef("f", "timed", rate=1.0)],
                  [("A", "safe", "in"), ("S", "safe", "out"), ("A", "risky", "in"), ("R", "risky", "out"),
                   ("S", "s", "in"), ("Goal", "s", "out"), ("R", "r", "in"), ("Goal", "r", "out"),
                   ("R", "f", "in"), ("Fail", "f", "out")],
                  transition_rewards={"safe": 2.0, "risky": 1.0})


def _solve(net, what, maximize=True, text="Goal"):
    ss = explore(net)
    mdp = build_mdp(ss)
    target = target_states(ss.markings, mdp, parse_predicate(text, net.places).holds)
    describe = lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])])}]"  # noqa: E731
    return mdp, solve_goal(mdp, target, what, maximize, describe=describe)


def test_hand_derived_probability_and_time():
    net = dock_or_explore()
    mdp, sol = _solve(net, "probability")
    assert sol.values[0] == pytest.approx(1.0, abs=1e-15)
    assert net.transitions[mdp.code[sol.choice[0]]] == "safe"
    mdp, sol = _solve(net, "probability", maximize=False)
    assert sol.values[0] == pytest.approx(0.75, abs=1e-12)  # risky: 3 / (3 + 1)
    assert net.transitions[mdp.code[sol.choice[0]]] == "risky"
    # only 'safe' reaches Goal surely: expected time 1 (rate 1), the only finite choice
    mdp, sol = _solve(net, "time", maximize=False)
    assert sol.values[0] == pytest.approx(1.0, abs=1e-12)
    assert net.transitions[mdp.code[sol.choice[0]]] == "safe"
    mdp, sol = _solve(net, "total", maximize=False)
    assert sol.values[0] == pytest.approx(2.0, abs=1e-12)
    # maximal time: 'risky' misses Goal with probability 1/4: infinite, refused
    with pytest.raises(GspnrError, match=r"maximal expected time until the target is infinite.*marking") as e:
        _solve(net, "time", maximize=True)
    # what to do instead: in the library's parameters, on the command line as its options
    assert str(e.value).endswith("; use minimize or objective probability minimize")
    assert e.value.as_options().endswith("; use --minimize or --objective probability --minimize")
    # the target never reached: refused, naming a marking
    with pytest.raises(GspnrError, match=r"expected time until the target is infinite.*marking \[A=1\]") as e:
        _solve(net, "time", maximize=False, text="Fail >= 2")
    assert e.value.as_options().endswith("; use --objective probability")


def test_zero_time_cycle_must_be_left():
    """Two actions toggle A <-> B in no time; 'go' from B takes rate 2 to Goal: a minimizing policy
    must not stay in the timeless cycle (it would never reach Goal)."""
    net = net_of([("A", 1), ("B", 0), ("C", 0), ("Goal", 0)],
                 [("ab", "action"), ("ba", "action"), ("go", "action"), TransitionDef("t", "timed", rate=2.0)],
                 [("A", "ab", "in"), ("B", "ab", "out"), ("B", "ba", "in"), ("A", "ba", "out"),
                  ("B", "go", "in"), ("C", "go", "out"), ("C", "t", "in"), ("Goal", "t", "out")])
    ss = explore(net, check_traps=False)
    mdp = build_mdp(ss)
    target = target_states(ss.markings, mdp, parse_predicate("Goal", net.places).holds)
    sol = solve_goal(mdp, target, "time", False)
    assert sol.values[0] == pytest.approx(0.5, abs=1e-12)
    sol = solve_goal(mdp, target, "probability", False)
    assert sol.values[0] == 0.0  # toggling forever avoids it
    sol = solve_goal(mdp, target, "probability", True)
    assert sol.values[0] == 1.0


def test_reach_sets_by_hand():
    net = dock_or_explore()
    ss = explore(net)
    mdp = build_mdp(ss)
    target = target_states(ss.markings, mdp, parse_predicate("Goal", net.places).holds)
    g, origin = absorbing_mdp(mdp, target)
    assert (origin[g.row_start[:-1][target]] == -1).all()
    sets = reach_sets(g, target)
    name = {net.marking_str(ss.markings[int(mdp.marking[s])]): s for s in range(mdp.n_states)}
    a, fail = name["A=1"], name["Fail=1"]
    assert sets.max_one[a] and not sets.min_one[a] and sets.min_pos[a]
    assert not sets.max_pos[fail] and not sets.min_pos[fail]


# --- random MDPs: decisions, end components and probabilities strictly between 0 and 1 -------------

@st.composite
def random_mdps(draw):
    """A small MDP drawn directly (row groups of 1-3 choices, 1-3 successors each, rewards of
    both signs, timed and immediate choices) and a target set, as plain lists."""
    n = draw(st.integers(2, 6))
    groups = []
    for s in range(n):
        choices = []
        for _ in range(draw(st.integers(1, 3))):
            succ = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3, unique=True))
            w = [draw(st.sampled_from([1, 2, 3])) for _ in succ]
            choices.append((dict(zip(succ, (np.array(w) / sum(w)).tolist())),
                            draw(st.sampled_from([-1.0, 0.0, 0.0, 1.0, 2.0])), draw(st.booleans())))
        groups.append(choices)
    target = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    return groups, np.array(target)


def _as_mdp(groups, eta=2.0):
    import scipy.sparse as sp
    from gspnr_cli.planning.mdp import MDP
    rows, cols, vals, reward, timed = [], [], [], [], []
    for choices in groups:
        for succ, r, t in choices:
            c = len(reward)
            rows += [c] * len(succ)
            cols += list(succ)
            vals += list(succ.values())
            reward.append(r)
            timed.append(t)
    n = len(groups)
    P = sp.csr_matrix((vals, (rows, cols)), shape=(len(reward), n))
    row_start = np.concatenate([[0], np.cumsum([len(c) for c in groups])]).astype(np.int32)
    return MDP(P=P, row_start=row_start, reward=np.array(reward), timed=np.array(timed),
               code=np.arange(len(reward), dtype=np.int32), state_kind=np.zeros(n, dtype=np.uint8),
               marking=np.arange(n, dtype=np.int32), eta=eta, n_markings=n)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_mdps(), st.sampled_from(["probability", "time", "total"]), st.booleans())
def test_random_mdps_match_brute_force(drawn, what, maximize):
    groups, target = drawn
    states = {s: [("c", r, 0.5 if t else 0.0, succ) for succ, r, t in ch] for s, ch in enumerate(groups)}
    goal = {s for s in range(len(groups)) if target[s]}
    bf = brute_force(states, goal, what, maximize)
    if bf is None:
        reject()  # too many policies for the brute force
    best, pols = bf
    mdp = _as_mdp(groups)
    try:
        sol = solve_goal(mdp, target, what, maximize)
    except GspnrError as e:
        if "unbounded" in str(e):
            assert what == "total"
            assert _paying_cycle(states, pols, goal, maximize)
            event(f"{what}: unbounded")
            return
        assert "infinite" in str(e) and best[0] == np.inf
        event(f"{what}: infinite")
        return
    event(f"{what}: {'in (0, 1)' if 0 < sol.values[0] < 1 else 'finite'}")
    finite = np.isfinite(best)
    assert (np.isfinite(sol.values) == finite).all(), (sol.values, best)
    assert np.allclose(sol.values[finite], best[finite], rtol=1e-9, atol=1e-9), (sol.values, best)
    pol = {s: int(sol.choice[s] - mdp.row_start[s]) for s in states}
    achieved = policy_values(states, pol, goal, what)
    reach = _reachable(states, pol, goal)
    assert np.allclose(achieved[reach], best[reach], rtol=1e-9, atol=1e-9), (achieved, best)
    # the exact evaluation of a fixed policy (evaluate --until) against the dense one
    w = {"probability": None, "time": mdp.duration, "total": mdp.reward}[what]
    exact = chain_values(mdp.P[sol.choice], target, what, None if w is None else w[sol.choice])
    assert (np.isfinite(exact) == np.isfinite(achieved)).all(), (exact, achieved)
    fin = np.isfinite(achieved)
    assert np.allclose(exact[fin], achieved[fin], rtol=1e-9, atol=1e-9), (exact, achieved)


# --- the command line: solve, evaluate and simulate agree ------------------------------------------

DOCK = """\
kind: net
name: dock
places:
  - {name: A, tokens: 1}
  - {name: S}
  - {name: R}
  - {name: Goal}
  - {name: Fail}
  - {name: Spare, tokens: 1}
transitions:
  - {name: safe, kind: action, in: [A], out: [S]}
  - {name: risky, kind: action, in: [A], out: [R]}
  - {name: s, kind: timed, rate: 1, in: [S], out: [Goal]}
  - {name: r, kind: timed, rate: 3, in: [R], out: [Goal]}
  - {name: f, kind: timed, rate: 1, in: [R], out: [Fail]}
  - {name: retry, kind: action, in: [Fail, Spare], out: [A]}
rewards: [{transition: safe, value: 2}, {transition: risky, value: 1}, {place: R, value: 1}]
"""
# By hand: 'risky' reaches Goal w.p. 3/4 after 1/4 on average; one retry. Pmin = 1 - (1/4)^2;
# Tmin: risky, then safe after the retry: 1/4 + 1/4 * 1 = 1/2; its reward until Goal:
# 1 + 1/4 (R's place reward) + 1/4 * 2 = 7/4. Pmax = 1 (safe).




def test_cli_solve_evaluate_simulate_agree(tmp_path):
    from conftest import invoke

    net = tmp_path / "dock.yaml"
    net.write_text(DOCK, encoding="utf-8")
    pols = {}
    for name, args, expected in [("pmin", ["probability", "--minimize"], 15 / 16), ("pmax", ["probability"], 1.0),
                                 ("tmin", ["time"], 0.5), ("rmin", ["total", "--minimize"], 1.75)]:
        pols[name] = tmp_path / f"{name}.npz"
        s = json_of(invoke("solve", net, "--objective", *args, "--until", "Goal", "-o", pols[name], "--json"))
        assert s["value"] == pytest.approx(expected, abs=1e-12), name
        assert s["until"] == "Goal" and s["objective"] == args[0]
        assert s["maximize"] == (name == "pmax")
    # time maximized: a policy misses Goal forever (risky twice): refused, naming the marking
    r = invoke("solve", net, "--objective", "time", "--maximize", "--until", "Goal")
    assert r.exit_code == 2 and "infinite" in r.stderr and "[Fail=1]" in r.stderr
    assert "Traceback" not in r.output
    r = invoke("solve", net, "--objective", "time")
    assert r.exit_code == 2 and "--until" in r.stderr
    r = invoke("solve", net, "--objective", "time", "--until", "Nowhere")
    assert r.exit_code == 2 and "Nowhere" in r.stderr
    # evaluate: the exact values of the stored policies
    ev = {}
    for what in ("probability", "time", "total"):
        d = json_of(invoke("evaluate", net, "-p", pols["pmin"], "-p", pols["tmin"], "--objective", what,
                         "--until", "Goal", "--json"))
        assert d["until"] == "Goal"
        ev[what] = {k: v["value"] for k, v in d["policies"].items()}
    assert ev["probability"]["pmin"] == pytest.approx(15 / 16, abs=1e-12)
    assert ev["probability"]["tmin"] == 1.0
    assert ev["time"]["pmin"] is None  # infinite: Goal missed with probability 1/16
    assert ev["time"]["tmin"] == pytest.approx(0.5, abs=1e-12)
    assert ev["total"]["tmin"] == pytest.approx(1.75, abs=1e-12)
    # simulate: the same quantities within their 95% confidence intervals
    d = json_of(invoke("simulate", net, "-p", pols["pmin"], "-p", pols["tmin"], "--runs", 4000, "--until", "Goal",
                     "--seed", 3, "-o", tmp_path / "sim", "--json"))
    pm, tm = d["policies"]["pmin"], d["policies"]["tmin"]
    lo, hi = pm["until"]["probability"]["ci95"]
    assert lo <= ev["probability"]["pmin"] <= hi
    lo, hi = tm["until"]["time_to_reach"]["ci95"]
    assert lo <= ev["time"]["tmin"] <= hi
    lo, hi = tm["reward"]["total"]["ci95"]
    assert lo <= ev["total"]["tmin"] <= hi


def test_library_solve_stores_the_target(tmp_path):
    from gspnr_cli import solve
    from gspnr_cli.io import load_net
    from gspnr_cli.planning.policy_file import load, to_bytes

    f = tmp_path / "dock.yaml"
    f.write_text(DOCK, encoding="utf-8")
    result = solve(load_net(str(f)), "time", maximize=False, until="Goal")
    assert result.summary["value"] == pytest.approx(0.5, abs=1e-12)
    (tmp_path / "p.npz").write_bytes(to_bytes(result.policy))
    p = load(str(tmp_path / "p.npz"))
    assert p.objective == "time" and p.params["until"] == "Goal" and p.params["maximize"] is False
    with pytest.raises(GspnrError, match="until"):
        solve(load_net(str(f)), "average", until="Goal")


def test_cli_export_jani_goal_properties(tmp_path):
    import json

    from conftest import invoke

    net = tmp_path / "dock.yaml"
    net.write_text(DOCK, encoding="utf-8")
    out = tmp_path / "dock.jani"
    r = invoke("export", net, "-o", out, "--until", "Goal and not Fail")
    assert r.exit_code == 0, r.output
    props = {p["name"]: p["expression"]["values"] for p in json.loads(out.read_text())["properties"]}
    assert props["reach_max"] == {"op": "Pmax", "exp": {"op": "F", "exp": {
        "op": "∧", "left": {"op": "≥", "left": "p_Goal", "right": 1},
        "right": {"op": "¬", "exp": {"op": "≥", "left": "p_Fail", "right": 1}}}}}
    assert props["time_to_goal_min"]["accumulate"] == ["time"]
    r = invoke("export", net, "-o", tmp_path / "dock.pnml", "--until", "Goal")
    assert r.exit_code == 2 and "only JANI" in r.stderr
