"""The untimed (MOPN) baseline: the untimed net, the projection, hand-derived policies."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from typer.testing import CliRunner

from gspnr_cli.cli import app
from gspnr_cli.control.controllers import from_policy
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.policy_file import load as load_policy, to_bytes
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.model.net import RANDOM, TIMED, TransitionDef
from gspnr_cli.planning.planner import solve
from gspnr_cli.planning.reachability import explore
from gspnr_cli.planning.solvers import solve_discounted
from gspnr_cli.planning.untimed import untimed

from strategies import explore_or_refused, net_of, random_nets

G = 0.99


def slow_or_fast():
    """A robot in A picks goX (doneX: rate 0.01, reward 10) or goY (doneY: rate 1, reward 5).

    Untimed, every firing is one discounted step, so X's larger reward wins:
    V(A) = g V(X), V(X) = 10 + g V(A)  ->  V(A) = 10 g / (1 - g^2), V(X) = 10 / (1 - g^2).
    Timed (eta = 2), X is 100 times slower: V(X) = 0.05 / (1 - 0.995 g - 0.005 g^2) = 4.975...
    against V(Y) = 2.5 / (1 - 0.5 g - 0.5 g^2) = 167.2...: the optimum is goY.
    """
    return net_of([("A", 1), ("X", 0), ("Y", 0)],
                  [("goX", "action"), ("goY", "action"), TransitionDef("doneX", "timed", rate=0.01),
                   TransitionDef("doneY", "timed", rate=1.0, servers=1)],
                  [("A", "goX", "in"), ("X", "goX", "out"), ("X", "doneX", "in"), ("A", "doneX", "out"),
                   ("A", "goY", "in"), ("Y", "goY", "out"), ("Y", "doneY", "in"), ("A", "doneY", "out")],
                  transition_rewards={"doneX": 10.0, "doneY": 5.0}, place_rewards={"Y": 3.0},
                  name="slow_or_fast")


def test_untimed_net():
    net = slow_or_fast()
    u = untimed(net)
    j = {t: i for i, t in enumerate(u.transitions)}
    assert u.kind[j["doneX"]] == RANDOM and u.kind[j["doneY"]] == RANDOM
    assert u.weight[j["doneX"]] == 0.01 and u.weight[j["doneY"]] == 1.0
    assert u.priority[j["doneX"]] == 1 and u.priority[j["goX"]] == 2  # originals stay above
    assert not (u.kind == TIMED).any() and np.isnan(u.rate).all()
    assert not u.place_reward.any() and not u.place_reward_per_token.any()
    assert np.array_equal(u.transition_reward, net.transition_reward)
    assert u.net_id != net.net_id
    assert u.provenance["untimed_of"] == net.net_id
    assert (net.pre != u.pre).nnz == 0 and (net.post != u.post).nnz == 0


def test_hand_derived_policies_differ():
    net = slow_or_fast()
    timed = solve(net, gamma=G, epsilon=1e-10)
    base = solve(net, gamma=G, epsilon=1e-10, untimed=True)
    ss = timed.states
    A = next(i for i in range(ss.n_states) if net.marking_str(ss.markings[i]) == "A=1")
    X = next(i for i in range(ss.n_states) if net.marking_str(ss.markings[i]) == "X=1")
    assert timed.policy.action_name(A) == "goY"
    assert base.policy.action_name(A) == "goX"
    # the timed optimum's values, hand-derived (place reward 3 on Y: 3/eta per step in Y)
    vy = (2.5 + 1.5) / (1 - 0.5 * G - 0.5 * G * G)
    assert timed.policy.values[A] == pytest.approx(G * vy, rel=1e-8)
    # the untimed policy carries the untimed MDP's values
    assert base.policy.values[A] == pytest.approx(10 * G / (1 - G * G), rel=1e-8)
    assert base.policy.values[X] == pytest.approx(10 / (1 - G * G), rel=1e-8)
    assert base.policy.net_id == net.net_id and base.policy.params["untimed"] is True
    assert "untimed" not in timed.policy.params
    assert base.summary["untimed"] is True
    # it acts on the timed MDP: a controller for the timed net's states
    ctl = from_policy(base.policy, timed.states, timed.mdp)
    assert ctl.prob[timed.mdp.row_start[A]:timed.mdp.row_start[A + 1]].tolist() == [1.0, 0.0]  # goX, goY


def test_average_and_wait_refused():
    with pytest.raises(GspnrError, match="^untimed.*'objective average'") as exc:
        solve(slow_or_fast(), "average", untimed=True)
    assert exc.value.as_options().startswith("--untimed: ")  # the command line names its options
    with pytest.raises(GspnrError, match="^untimed with allow_wait") as exc:
        solve(slow_or_fast(), untimed=True, allow_wait=True)
    assert exc.value.as_options().startswith("--untimed with --allow-wait: ")


def test_total_objective_hand_derived():
    # a robot in A picks 'a' (timed fa, reward 1, to dead D) or 'b' (timed fb, reward 2, to dead D)
    net = net_of([("A", 1), ("Ba", 0), ("Bb", 0), ("D", 0)],
                 [("a", "action"), ("b", "action"), TransitionDef("fa", "timed", rate=5.0),
                  TransitionDef("fb", "timed", rate=0.1)],
                 [("A", "a", "in"), ("Ba", "a", "out"), ("Ba", "fa", "in"), ("D", "fa", "out"),
                  ("A", "b", "in"), ("Bb", "b", "out"), ("Bb", "fb", "in"), ("D", "fb", "out")],
                 transition_rewards={"fa": 1.0, "fb": 2.0}, place_rewards={"Bb": -1.0})
    # timed total: b earns 2 - 1 x (mean 10 time units in Bb) = -8 < 1: the optimum is a;
    # untimed (no place rewards): b earns 2 > 1
    timed = solve(net, "total", epsilon=1e-10)
    base = solve(net, "total", epsilon=1e-10, untimed=True)
    assert timed.policy.action_name(0) == "a" and timed.policy.values[0] == pytest.approx(1.0)
    assert base.policy.action_name(0) == "b" and base.policy.values[0] == pytest.approx(2.0)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets())
def test_projection_covers_every_decision_state(net):
    """Same reachable markings; every timed decision state gets the untimed policy's action."""
    ss = explore_or_refused(net, token_bound=6, max_states=3000, check_traps=False)
    if ss is None:
        return  # an expected refusal, recorded
    uss = explore(untimed(net), token_bound=6, max_states=3000, check_traps=False)
    as_set = lambda m: {tuple(int(x) for x in row) for row in m}  # noqa: E731
    assert as_set(ss.markings) == as_set(uss.markings)
    mdp, umdp = build_mdp(ss), build_mdp(uss)
    usol = solve_discounted(umdp, gamma=0.9, epsilon=1e-8)
    from gspnr_cli.planning.untimed import project
    sol = project(ss, mdp, uss, umdp, usol)
    upos = {tuple(int(x) for x in row): i for i, row in enumerate(uss.markings)}
    counts = np.diff(mdp.row_start)
    for s in range(mdp.n_states):
        c = int(sol.choice[s])
        assert mdp.row_start[s] <= c < mdp.row_start[s + 1]
        u = upos[tuple(int(x) for x in ss.markings[mdp.marking[s]])]
        assert sol.values[s] == usol.values[u]
        if counts[s] > 1:
            # the same action the untimed policy takes, among the same choices
            assert mdp.code[c] == umdp.code[usol.choice[u]]
            timed_codes = set(mdp.code[mdp.row_start[s]:mdp.row_start[s + 1]].tolist())
            assert timed_codes == set(umdp.code[umdp.row_start[u]:umdp.row_start[u + 1]].tolist())


def test_cli_untimed_byte_identical(root, tmp_path):
    runner = CliRunner()
    nav = str(root / "models" / "navigation.yaml")
    outs = []
    for k in range(2):
        out = tmp_path / f"p{k}.npz"
        r = runner.invoke(app, ["solve", nav, "--untimed", "-o", str(out), "--json"])
        assert r.exit_code == 0, r.output
        outs.append(out.read_bytes())
        summary = json.loads(r.stdout)
        assert summary["untimed"] is True
    assert outs[0] == outs[1]
    pol = load_policy(str(tmp_path / "p0.npz"))
    assert pol.params["untimed"] is True
    from gspnr_cli.io import load_net
    net = load_net(nav)
    assert pol.net_id == net.net_id
    again = solve(net, untimed=True)
    assert to_bytes(again.policy) == outs[0]
    r = runner.invoke(app, ["solve", nav, "--untimed", "--objective", "average"])
    assert r.exit_code == 2 and "average" in r.output
