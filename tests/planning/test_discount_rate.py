"""A discount in time units (`--discount-rate R`, `--half-life H`): the value is the expected
continuous-time discounted reward, checked against values derived by hand and exact linear
solves of the CTMC's ``(R I - Q) v = rho + sum_t rate_t r_t``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from gspnr_cli import load_net, solve
from gspnr_cli.cli import app
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.options import SolveOptions, time_discount_rate
from gspnr_cli.planning.time_discount import step_gamma

runner = CliRunner()


def _write(tmp_path, name, doc) -> str:
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump({"kind": "net", "name": name, **doc}, sort_keys=False))
    return str(p)


def _repair(tmp_path, a=0.2, b=0.5, c=3.0) -> str:
    """Up -Fail(a)-> Down -Repair(b)-> Up; +1 per unit of time Up, -c per repair: a CTMC."""
    return _write(tmp_path, "repair", {
        "places": [{"name": "Up", "tokens": 1}, "Down"],
        "transitions": [{"name": "Fail", "kind": "timed", "rate": a}, {"name": "Repair", "kind": "timed", "rate": b}],
        "arcs": [{"from": "Up", "to": "Fail"}, {"from": "Fail", "to": "Down"},
                 {"from": "Down", "to": "Repair"}, {"from": "Repair", "to": "Up"}],
        "rewards": [{"place": "Up", "value": 1}, {"transition": "Repair", "value": -c}]})


def _choice(tmp_path) -> str:
    """A robot at A picks X (reward 2, then back after mean 1) or Y (3 per unit of time while
    away, back after mean 1/3). Always X: v = 2 (R + 1) / R; always Y: v = 3 / R."""
    return _write(tmp_path, "choice", {
        "places": [{"name": "A", "tokens": 1}, "B1", "B2"],
        "transitions": [{"name": "X", "kind": "action"}, {"name": "Y", "kind": "action"},
                        {"name": "T1", "kind": "timed", "rate": 1.0}, {"name": "T2", "kind": "timed", "rate": 3.0}],
        "arcs": [{"from": "A", "to": "X"}, {"from": "X", "to": "B1"}, {"from": "B1", "to": "T1"},
                 {"from": "T1", "to": "A"}, {"from": "A", "to": "Y"}, {"from": "Y", "to": "B2"},
                 {"from": "B2", "to": "T2"}, {"from": "T2", "to": "A"}],
        "rewards": [{"transition": "X", "value": 2}, {"place": "B2", "value": 3}]})


@pytest.mark.parametrize("R", [0.05, 1.0, 7.5])
def test_ctmc_value_by_hand_and_by_linear_solve(tmp_path, R):
    a, b, c = 0.2, 0.5, 3.0
    net = load_net(_repair(tmp_path, a, b, c))
    hand = ((R + b) - a * b * c) / (R * (R + a + b))
    Q = np.array([[-a, a], [b, -b]])
    exact = np.linalg.solve(R * np.eye(2) - Q, np.array([1.0, -c * b]))
    assert hand == pytest.approx(exact[0], rel=1e-12)
    for method in ("value-iteration", "policy-iteration"):
        res = solve(net, discount_rate=R, method=method, epsilon=1e-9)
        assert res.solution.converged
        assert res.summary["value"] == pytest.approx(hand, rel=1e-9, abs=1e-9)
        assert abs(res.summary["value"] - hand) <= res.solution.bound / 2 + 1e-12
        assert res.summary["gamma"] == pytest.approx(res.mdp.eta / (res.mdp.eta + R), rel=1e-15)
    # the half-life of the same rate gives the same value
    h = solve(net, half_life=math.log(2) / R, epsilon=1e-9)
    assert h.summary["value"] == pytest.approx(hand, rel=1e-9, abs=1e-9)
    # the per-step convention counts each step's reward at its start: exactly 1 / gamma times more here
    g = step_gamma(solve(net).mdp.eta, R)
    per_step = solve(net, gamma=g, epsilon=1e-9).summary["value"]
    assert per_step * g == pytest.approx(hand, rel=1e-8, abs=1e-8)


@pytest.mark.parametrize("R, best, action", [(0.3, 3 / 0.3, "Y"), (1.0, 2 * 2.0 / 1.0, "X")])
def test_immediate_steps_take_no_time(tmp_path, R, best, action):
    """The optimum switches with R exactly where the hand-derived values cross (R = 0.5); the
    immediate choice at A is not discounted (a per-step gamma would discount it)."""
    path = _choice(tmp_path)
    net = load_net(path)
    for method in ("value-iteration", "policy-iteration"):
        res = solve(net, discount_rate=R, method=method, epsilon=1e-9)
        assert res.summary["value"] == pytest.approx(best, rel=1e-9)
        assert res.policy.action_name(0) == action
    res = solve(net, discount_rate=R, epsilon=1e-3)  # a loose epsilon: the bound still holds
    assert abs(res.summary["value"] - best) <= res.solution.bound / 2 + 1e-12
    # per step with the same gamma: the immediate step is discounted too, a different value
    g = res.summary["gamma"]
    assert abs(solve(net, gamma=g, epsilon=1e-9).summary["value"] * g - best) > 1e-3 * best
    # evaluate: the fixed policy 'first' (X, the first action by name) has 2 (R + 1) / R
    r = runner.invoke(app, ["evaluate", path, "-p", "first", "--discount-rate", str(R), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["discount_rate"] == R
    assert out["policies"]["first"]["value"] == pytest.approx(2 * (R + 1) / R, rel=1e-10)


def test_shipped_model_matches_a_reduced_ctmc(tmp_path):
    """navigation.yaml under its solved policy, by an exact solve of the CTMC over tangible
    markings (vanishing ones eliminated along the policy's zero-time choices, their rewards
    added undiscounted at the firing that enters them)."""
    from gspnr_cli.planning.reachability import TANGIBLE, VANISHING

    R = 0.02
    net = load_net("models/navigation.yaml")
    res = solve(net, discount_rate=R, epsilon=1e-10)
    ss, pol = res.states, res.policy
    n = ss.n_states
    src, dst, trans = ss.src.astype(int), ss.dst.astype(int), ss.trans.astype(int)

    def settle(m):  # follow the policy's zero-time choices: (tangible marking, reward on the way)
        total = 0.0
        while ss.kind[m] == VANISHING:
            t = int(pol.action[m])
            assert t >= 0  # this net's vanishing markings only hold actions
            total += float(net.transition_reward[t])
            m = int(dst[(src == m) & (trans == t)][0])
        return m, total

    tang = [m for m in range(n) if ss.kind[m] == TANGIBLE]
    pos = {m: i for i, m in enumerate(tang)}
    A = R * np.eye(len(tang))
    rhs = np.zeros(len(tang))
    for m in tang:
        i = pos[m]
        mk = ss.markings[m].astype(float)
        rhs[i] += float(mk @ net.place_reward_per_token + (mk > 0) @ net.place_reward)
        for e in np.flatnonzero(src == m):
            lam = float(net.rate[trans[e]] * ss.mult[e])
            to, got = settle(int(dst[e]))
            A[i, i] += lam
            A[i, pos[to]] -= lam
            rhs[i] += lam * (float(net.transition_reward[trans[e]]) + got)
    v = np.linalg.solve(A, rhs)
    start, got = settle(0)
    assert res.summary["value"] == pytest.approx(got + v[pos[start]], rel=1e-9)


def test_zero_time_loop_refused(tmp_path):
    """A and B can hand the robot back and forth in zero time: no time-based discount applies."""
    path = _write(tmp_path, "loop", {
        "places": [{"name": "A", "tokens": 1}, "B", "C"],
        "transitions": [{"name": "X", "kind": "action"}, {"name": "Y", "kind": "action"},
                        {"name": "Z", "kind": "action"}, {"name": "T", "kind": "timed", "rate": 1.0}],
        "arcs": [{"from": "A", "to": "X"}, {"from": "X", "to": "B"}, {"from": "B", "to": "Y"},
                 {"from": "Y", "to": "A"}, {"from": "B", "to": "Z"}, {"from": "Z", "to": "C"},
                 {"from": "C", "to": "T"}, {"from": "T", "to": "A"}],
        "rewards": [{"place": "C", "value": 1}]})
    with pytest.raises(GspnrError, match="loop forever in zero time") as e:
        solve(load_net(path), discount_rate=0.1)
    assert str(e.value).endswith("; use gamma, a discount per step")  # the library's parameter
    r = runner.invoke(app, ["solve", path, "--half-life", "5"])
    assert r.exit_code == 2 and r.stderr.strip() == f"error: {e.value.as_options()}"
    assert r.stderr.strip().endswith("; use --gamma, a discount per step")  # the command line's option
    assert runner.invoke(app, ["solve", path]).exit_code == 0


def test_options_validated_and_stored(tmp_path):
    path = _repair(tmp_path)
    for args, message in [(["--gamma", "0.9", "--discount-rate", "1"], "give one"),
                          (["--discount-rate", "1", "--half-life", "2"], "give one"),
                          (["--half-life", "0"], "--half-life must be > 0"),
                          (["--discount-rate", "nan"], "--discount-rate must be a finite number"),
                          (["--discount-rate", "1", "--objective", "average"], "needs --objective discounted"),
                          (["--discount-rate", "1e-300"], "rounds to 1")]:
        for cmd in (["solve", path], ["evaluate", path, "-p", "first"]):
            r = runner.invoke(app, cmd + args)
            assert r.exit_code == 2 and message in r.stderr, (cmd, args, r.stderr)
    out = tmp_path / "p.npz"
    r = runner.invoke(app, ["solve", path, "--half-life", "10", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    from gspnr_cli.planning.policy_file import load

    params = load(str(out)).params
    for d in (summary, params):
        assert d["half_life"] == 10 and d["discount_rate"] == pytest.approx(math.log(2) / 10, rel=1e-15)
        assert d["gamma"] == pytest.approx(d["eta"] / (d["eta"] + d["discount_rate"]), rel=1e-15)
    assert time_discount_rate(half_life=10.0) == math.log(2) / 10
    with pytest.raises(GspnrError):
        SolveOptions(objective="total", discount_rate=1.0).check()
