"""Time-bounded reachability (gspnr_cli/planning/bounded.py, ``--within T``): hand-derived
values, brute force over piecewise-constant time-positional schedules, the [policy, optimum]
bracket, the policy file round trip, the command line (solve, evaluate and simulate agree) and
its refusals. Storm's Markov-automaton values: tests/interop/test_storm_goals.py."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from conftest import json_of
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.model.predicates import parse_predicate
from gspnr_cli.planning.bounded import Schedule, evaluate_bounded, solve_bounded
from gspnr_cli.planning.goals import solve_probability, target_states
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore

from strategies import random_nets

ONE = """\
kind: net
name: one
places: [{name: A, tokens: 1}, {name: Goal}]
transitions: [{name: go, kind: timed, rate: 0.7, in: [A], out: [Goal]}]
"""

# A timed warm-up (rate 1), then a decision: 'slow' reaches Goal in one Exp(1) step, 'fast' in two
# Exp(3) steps. With time left tau: slow succeeds w.p. 1 - e^-tau, fast 1 - e^-3tau (1 + 3 tau);
# fast is better iff e^(2 tau) > 1 + 3 tau, i.e. above tau* = 0.38134... The optimum from Start
# with T left is the integral over the warm-up's end x of e^-x max(slow, fast)(T - x).
DEADLINE = """\
kind: net
name: deadline
places:
  - {name: Start, tokens: 1}
  - {name: Decide}
  - {name: A}
  - {name: B1}
  - {name: B2}
  - {name: Goal}
transitions:
  - {name: warmup, kind: timed, rate: 1, in: [Start], out: [Decide]}
  - {name: slow, kind: action, in: [Decide], out: [A]}
  - {name: fast, kind: action, in: [Decide], out: [B1]}
  - {name: a, kind: timed, rate: 1, in: [A], out: [Goal]}
  - {name: b1, kind: timed, rate: 3, in: [B1], out: [B2]}
  - {name: b2, kind: timed, rate: 3, in: [B2], out: [Goal]}
"""


def slow(tau):
    return 1.0 - math.exp(-tau) if tau > 0 else 0.0


def fast(tau):
    return 1.0 - math.exp(-3 * tau) * (1 + 3 * tau) if tau > 0 else 0.0


TAU_STAR = brentq(lambda t: math.exp(2 * t) - 1 - 3 * t, 0.1, 1.0)


def by_hand(T: float, rule) -> float:
    """P(Goal within T) from Start when the decision at time left tau takes rule(tau) (a function)."""
    pieces = sorted({0.0, T, *[T - b for b in (TAU_STAR,) if 0 < T - b < T]})
    return sum(quad(lambda x: math.exp(-x) * rule(T - x)(T - x), lo, hi, epsabs=1e-14, epsrel=1e-13)[0]
               for lo, hi in zip(pieces[:-1], pieces[1:]))


def optimum(tau):
    return fast if tau > TAU_STAR else slow


def model(tmp_path, text, pred):
    f = tmp_path / "net.yaml"
    f.write_text(text, encoding="utf-8")
    net = load_net(str(f))
    ss = explore(net)
    mdp = build_mdp(ss)
    return f, net, ss, mdp, target_states(ss.markings, mdp, parse_predicate(pred, net.places).holds)


def test_single_exponential(tmp_path):
    _, _, _, mdp, target = model(tmp_path, ONE, "Goal")
    for T in (0.1, 1.0, 7.5):
        exact = 1.0 - math.exp(-0.7 * T)
        sol = solve_bounded(mdp, target, T, epsilon=1e-9)
        assert sol.converged and sol.bound <= 1e-9
        assert abs(sol.values[0] - exact) <= sol.bound + 1e-15
        assert sol.params["policy_value"] <= exact + 1e-15 <= sol.params["optimum_bound"] + 2e-15
        v, tail = evaluate_bounded(mdp, target, T, np.ones(mdp.n_choices))
        assert exact - tail - 1e-15 <= v[0] <= exact + 1e-15


def test_switch_time_and_value_by_hand(tmp_path):
    _, net, ss, mdp, target = model(tmp_path, DEADLINE, "Goal")
    decide = int(np.flatnonzero(np.diff(mdp.row_start) > 1)[0])
    codes = {net.transitions[c]: i for i, c in enumerate(mdp.code[mdp.row_start[decide]:mdp.row_start[decide + 1]])}
    for T in (0.3, 2.0):
        sol = solve_bounded(mdp, target, T, epsilon=1e-6)
        best = by_hand(T, optimum)
        assert sol.converged and abs(sol.values[0] - best) <= sol.bound + 1e-12, (T, sol.values[0], best)
        sched = sol.schedule
        seg = slice(sched.ptr[decide], sched.ptr[decide + 1])
        names = [net.transitions[mdp.code[c]] for c in sched.choice[seg]]
        if T < TAU_STAR:  # the deadline is too close for 'fast' at any decision
            assert names == ["slow"]
        else:  # slow while the time left is short, fast above the switch time
            assert names == ["slow", "fast"]
            assert abs(sched.left[seg][1] - TAU_STAR) < 0.02, sched.left[seg]
        # the schedule's own value, exactly: within the bracket, and eps-optimal
        v, tail = evaluate_bounded(mdp, target, T, np.zeros(mdp.n_choices), sched)
        assert sol.params["policy_value"] - 1e-12 <= v[0] <= sol.params["optimum_bound"] + 1e-12
        assert best - 1e-6 <= v[0] <= best + 1e-12
        assert codes.keys() == {"slow", "fast"}
    # always fast / always slow (stationary), by hand
    for name, rule in (("fast", fast), ("slow", slow)):
        prob = np.zeros(mdp.n_choices)
        prob[mdp.row_start[:-1]] = 1.0
        prob[mdp.row_start[decide]:mdp.row_start[decide + 1]] = 0.0
        prob[mdp.row_start[decide] + codes[name]] = 1.0
        v, _ = evaluate_bounded(mdp, target, 2.0, prob)
        assert abs(v[0] - by_hand(2.0, lambda tau, r=rule: r)) <= 1e-11


def _piecewise(mdp, decide, choices, grid, T):
    """The schedule taking ``choices[j]`` at the decision state while the time left is in
    ``(grid[j], grid[j + 1]]``, every other state its only choice."""
    n = mdp.n_states
    counts = np.ones(n, dtype=np.int64)
    counts[decide] = len(choices)
    ptr = np.concatenate([[0], np.cumsum(counts)])
    left, choice = [], []
    for s in range(n):
        if s == decide:
            left += list(grid[:-1])
            choice += [int(mdp.row_start[s]) + c for c in choices]
        else:
            left.append(0.0)
            choice.append(int(mdp.row_start[s]))
    return Schedule(ptr, np.array(left), np.array(choice, dtype=np.int64), T)


@pytest.mark.parametrize("maximize", [True, False])
def test_brute_force_over_piecewise_schedules(tmp_path, maximize):
    """Every deterministic time-positional schedule constant on 8 pieces of the time left: the best
    is within the solver's bracket (none beats the optimum's bound) and the solver's policy is at
    least as good as the best of them, less epsilon."""
    _, _, _, mdp, target = model(tmp_path, DEADLINE, "Goal")
    decide = int(np.flatnonzero(np.diff(mdp.row_start) > 1)[0])
    T, M, eps = 1.6, 8, 1e-6
    grid = np.linspace(0.0, T, M + 1)
    values = [evaluate_bounded(mdp, target, T, np.zeros(mdp.n_choices), _piecewise(mdp, decide, c, grid, T))[0][0]
              for c in itertools.product((0, 1), repeat=M)]
    best = max(values) if maximize else min(values)
    sol = solve_bounded(mdp, target, T, maximize=maximize, epsilon=eps)
    pol, opt = sol.params["policy_value"], sol.params["optimum_bound"]
    ours = evaluate_bounded(mdp, target, T, np.zeros(mdp.n_choices), sol.schedule)[0][0]
    if maximize:
        assert best <= opt + 1e-12 and ours >= best - eps and pol - 1e-12 <= ours
    else:
        assert best >= opt - 1e-12 and ours <= best + eps and ours <= pol + 1e-12
    assert values.count(best) >= 1 and len(set(np.round(values, 9))) > 2  # the schedules do differ


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.booleans(), st.sampled_from([0.3, 1.0, 4.0]), st.integers(0, 20))
def test_random_nets_bracket(net, wait, maximize, T, pick):
    """On random nets: pol <= (the schedule's exact value) <= opt (maximizing; reversed
    minimizing), gap within epsilon, and the time-bounded optimum below the unbounded one."""
    try:
        ss = explore(net, allow_wait=wait, max_states=200, token_bound=6)
    except GspnrError:
        reject()
    mdp = build_mdp(ss)
    preds = [f"{p} >= {k}" for p in net.places for k in (1, 2)]
    target = target_states(ss.markings, mdp, parse_predicate(preds[pick % len(preds)], net.places).holds)
    try:
        sol = solve_bounded(mdp, target, T, maximize=maximize, epsilon=1e-5)
    except GspnrError as e:
        assert "zero time" in str(e)
        reject()
    assert sol.converged and sol.bound <= 1e-5
    v, tail = evaluate_bounded(mdp, target, T, np.zeros(mdp.n_choices), sol.schedule)
    pol, opt = sol.params["policy_value"], sol.params["optimum_bound"]
    lo, hi = (pol, opt) if maximize else (opt, pol)
    assert lo - 1e-10 <= v[0] + (tail if maximize else 0.0) and v[0] <= hi + 1e-10
    unbounded = solve_probability(mdp, target, maximize).values[0]
    assert sol.values[0] <= unbounded + sol.bound + 1e-9


# --- the policy file and the controllers ----------------------------------------------------------

def test_policy_file_round_trip_and_checks(tmp_path):
    from dataclasses import replace

    from gspnr_cli import solve
    from gspnr_cli.control.controllers import TimedController, from_policy
    from gspnr_cli.evaluation import evaluate
    from gspnr_cli.planning.policy import FORMAT_TIMED
    from gspnr_cli.planning.policy_file import load, to_bytes

    f, net, ss, mdp, target = model(tmp_path, DEADLINE, "Goal")
    result = solve(net, "probability", until="Goal", within=2.0)
    pol = result.policy
    assert pol.timed and pol.params["within"] == 2.0 and result.summary["switches"] == 1
    path = tmp_path / "p.npz"
    path.write_bytes(to_bytes(pol))
    back = load(str(path))
    import zipfile
    with zipfile.ZipFile(path) as z:
        assert str(np.load(z.open("format.npy"))) == FORMAT_TIMED
    for k in ("switch_ptr", "switch_left", "switch_action"):
        assert np.array_equal(getattr(back, k), getattr(pol, k))
    ctl = from_policy(back, result.states, result.mdp, "p")
    assert isinstance(ctl, TimedController) and ctl.deadline == 2.0
    ev = evaluate(result.states, result.mdp, ctl, "probability", until="Goal", within=2.0)
    own = evaluate_bounded(result.mdp, target, 2.0, np.zeros(mdp.n_choices), result.solution.schedule)[0][0]
    assert abs(ev.value - own) <= 1e-12 and abs(ev.value - by_hand(2.0, optimum)) <= 1e-6
    # the executor's question: the choice at model time t (time left 2 - t)
    decide = int(np.flatnonzero(np.diff(result.mdp.row_start) > 1)[0])
    lo, hi = int(result.mdp.row_start[decide]), int(result.mdp.row_start[decide + 1])
    for t, name in ((0.5, "fast"), (1.9, "slow")):
        p = ctl.decision(decide, lo, hi, t)
        assert net.transitions[int(result.mdp.code[lo + int(np.argmax(p))])] == name and p.sum() == 1.0
    with pytest.raises(GspnrError, match="time-dependent policy"):
        evaluate(result.states, result.mdp, ctl, "probability", until="Goal")
    # format /2 refused when damaged: no time bound, a first segment not at 0
    bad = replace(pol, params={k: v for k, v in pol.params.items() if k != "within"})
    (tmp_path / "b1.npz").write_bytes(to_bytes(bad))
    with pytest.raises(GspnrError, match="within"):
        load(str(tmp_path / "b1.npz"))
    bad = replace(pol, switch_left=pol.switch_left + 1.0)
    (tmp_path / "b2.npz").write_bytes(to_bytes(bad))
    with pytest.raises(GspnrError, match="switch_left"):
        load(str(tmp_path / "b2.npz"))


# --- the command line ----------------------------------------------------------------------------



def test_cli_solve_evaluate_simulate_agree(tmp_path):
    from conftest import invoke

    f = tmp_path / "deadline.yaml"
    f.write_text(DEADLINE, encoding="utf-8")
    npz = tmp_path / "p.npz"
    s = json_of(invoke("solve", f, "--objective", "probability", "--until", "Goal", "--within", 2, "-o", npz,
                     "--json"))
    best = by_hand(2.0, optimum)
    assert s["within"] == 2.0 and s["switches"] == 1 and abs(s["value"] - best) <= s["bound"] + 1e-12
    assert s["policy_value"] <= best + 1e-12 <= s["optimum_bound"] + 2e-12
    for T in (2.0, 1.0):  # the policy's clock is its own deadline: time left 2 - t
        d = json_of(invoke("evaluate", f, "-p", npz, "-p", "first", "--objective", "probability", "--until", "Goal",
                         "--within", T, "--json"))
        assert d["within"] == T
        v = d["policies"]["p"]
        # by hand: decisions at model time x take fast while 2 - x > tau*, slow after
        hand = sum(quad(lambda x: math.exp(-x) * (fast if 2.0 - x > TAU_STAR else slow)(T - x), lo, hi,
                        epsabs=1e-14)[0] for lo, hi in ((0.0, min(T, 2.0 - TAU_STAR)), (min(T, 2.0 - TAU_STAR), T)))
        assert v["timed"] and abs(v["value"] - hand) <= 1e-9, (T, v["value"], hand)
        assert abs(d["policies"]["first"]["value"] - by_hand(T, lambda tau: fast)) <= 1e-9
        sim = json_of(invoke("simulate", f, "-p", npz, "--until", "Goal", "--within", T, "--runs", 6000, "--seed", 2,
                           "--json"))
        lo, hi = sim["policies"]["p"]["until"]["probability"]["ci95"]
        assert sim["within"] == T and lo <= v["value"] <= hi, (T, lo, v["value"], hi)


def test_cli_simulate_takes_the_choice_for_the_time_left(tmp_path):
    """A policy solved for a short deadline takes 'slow' at once; simulated, its runs fire 'slow'
    and never 'fast' (and the long deadline's policy fires 'fast' in most runs)."""
    from conftest import invoke

    f = tmp_path / "deadline.yaml"
    f.write_text(DEADLINE, encoding="utf-8")
    for T, fired in ((0.3, "slow"), (6.0, "fast")):
        npz = tmp_path / f"p{T}.npz"
        json_of(invoke("solve", f, "--objective", "probability", "--until", "Goal", "--within", T, "-o", npz, "--json"))
        sim = json_of(invoke("simulate", f, "-p", npz, "--until", "Goal", "--within", T, "--runs", 400, "--json"))
        tr = sim["policies"][f"p{T}"]["transitions"]
        other = "fast" if fired == "slow" else "slow"
        assert tr[fired]["firings"] > 0 and tr[other]["firings"] < tr[fired]["firings"] / 5, tr


@pytest.mark.parametrize("args,needle", [
    (["solve", "--objective", "probability", "--until", "Goal", "--within", "0"], "--within must be > 0"),
    (["solve", "--objective", "probability", "--until", "Goal", "--within", "nan"], "--within must be a finite"),
    (["solve", "--objective", "probability", "--within", "2"], "--until"),
    (["solve", "--objective", "time", "--until", "Goal", "--within", "2"], "--objective probability"),
    (["evaluate", "-p", "first", "--objective", "probability", "--until", "Goal", "--within", "-1"], "--within"),
    (["evaluate", "-p", "first", "--objective", "total", "--until", "Goal", "--within", "1"], "--objective probability"),
    (["simulate", "--within", "2"], "--until"),
    (["simulate", "--until", "Goal", "--within", "2", "--horizon", "3"], "--horizon"),
])
def test_cli_refuses_bad_within(tmp_path, args, needle):
    from conftest import invoke

    f = tmp_path / "deadline.yaml"
    f.write_text(DEADLINE, encoding="utf-8")
    r = invoke(args[0], f, *args[1:])
    assert r.exit_code == 2, r.output
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.output


def test_cli_timed_policy_needs_within(tmp_path):
    from conftest import invoke

    f = tmp_path / "deadline.yaml"
    f.write_text(DEADLINE, encoding="utf-8")
    npz = tmp_path / "p.npz"
    json_of(invoke("solve", f, "--objective", "probability", "--until", "Goal", "--within", 1, "-o", npz, "--json"))
    r = invoke("evaluate", f, "-p", npz, "--objective", "probability", "--until", "Goal")
    assert r.exit_code == 2 and "--within T" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_execute_follows_the_time_left(tmp_path):
    """``execute`` runs a time-dependent policy by the run's model time: at the decision (after
    the Exp(1) warm-up) it takes 'fast' while more than tau* is left to the deadline, else
    'slow', run after run (the sim backend, one seed per run)."""
    from conftest import invoke
    from gspnr_cli.execution.runlog import read_log

    net = tmp_path / "deadline.yaml"
    net.write_text(DEADLINE)
    pol = tmp_path / "by2.npz"
    r = invoke("solve", net, "--objective", "probability", "--until", "Goal >= 1", "--within", "2", "-o", pol)
    assert r.exit_code == 0, r.output
    cfg = tmp_path / "exec.yaml"
    cfg.write_text("kind: execution\nrobots: [{id: r1, namespace: /r1, place: Start}]\nactivities:\n"
                   + "".join(f"  - {{place: {p}, server: {p.lower()}, type: test_msgs/action/Fibonacci, "
                             f"goal: {{order: 1}}}}\n" for p in ("Start", "A", "B1", "B2")))
    seen = {"fast": 0, "slow": 0}
    for seed in range(1, 31):
        log = tmp_path / f"run{seed}.jsonl"
        r = invoke("execute", net, "-p", pol, "-c", cfg, "--backend", "sim", "--time-scale", "0", "--seed", seed,
                   "--log", log)
        assert r.exit_code == 0, r.output
        fired = [e for e in read_log(str(log)).events if e["event"] == "fired"]
        assert [e["transition"] for e in fired][0] == "warmup" and fired[-1]["marking"] == "Goal=1"
        t, choice = fired[1]["time"], fired[1]["transition"]
        assert t == fired[0]["time"]  # decided at once, in zero time
        assert choice == ("fast" if 2.0 - t > TAU_STAR else "slow"), (seed, t, choice)
        seen[choice] += 1
    assert seen["fast"] > 0 and seen["slow"] > 0  # both sides of the switch were reached


def test_export_jani_within_writes_the_time_bounded_properties(tmp_path):
    """``export --format jani --until PRED --within T``: Pmax/Pmin of reaching PRED within T, as
    JANI's time-bounded until (``true U[0,T] goal``); --within alone or <= 0 is one line, exit 2."""
    from conftest import ROOT, invoke

    nav = ROOT / "models" / "navigation.yaml"
    out = tmp_path / "nav.jani"
    r = invoke("export", nav, "-o", out, "--until", "L3 >= 1", "--within", "10")
    assert r.exit_code == 0, r.output
    props = {p["name"]: p for p in json.loads(out.read_text())["properties"]}
    for name, op in (("reach_within_max", "Pmax"), ("reach_within_min", "Pmin")):
        expr = props[name]["expression"]["values"]
        assert expr["op"] == op and expr["exp"]["op"] == "U"
        assert expr["exp"]["time-bounds"]["upper"] == 10
    for args, message in ((["--within", "10"], "--within (a time bound) goes with --until PRED"),
                          (["--until", "L3 >= 1", "--within", "0"], "--within must be > 0, got 0")):
        r = invoke("export", nav, "-o", tmp_path / "bad.jani", *args)
        assert r.exit_code == 2 and r.stderr.strip() == f"error: {message}", r.stderr
        assert not (tmp_path / "bad.jani").exists()


def test_within_errors_name_the_parameter():
    """The library names ``within``; the command line shows ``--within``."""
    from gspnr_cli.planning.bounded import check_within

    assert check_within("2.5") == 2.5
    for bad, problem in (("x", "'x': not a number (a time bound > 0)"),
                         (0, "0: the time bound must be a finite number > 0"),
                         (float("inf"), "inf: the time bound must be a finite number > 0")):
        with pytest.raises(GspnrError) as e:
            check_within(bad)
        assert (str(e.value), e.value.as_options()) == (f"within {problem}", f"--within {problem}")
