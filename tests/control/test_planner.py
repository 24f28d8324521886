"""The online planner (``kind: planner``): only enabled choices, deterministic with a seed, the
budget counted and capped, the optimum's choice where it wins clearly, and never below its base
policy on random nets (exact values from ``gspnr_cli.evaluation``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gspnr_cli.control.controllers import uniform
from gspnr_cli.control.planner import Planner, planner_controller
from gspnr_cli.control.planner_file import load_planner
from gspnr_cli.errors import GspnrError
from gspnr_cli.evaluation import evaluate
from gspnr_cli.io import load_net
from gspnr_cli.planning import net_step as ns
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
from conftest import invoke
from strategies import explore_or_refused, net_of, random_nets


def _planner_file(tmp_path, name="pl", **kw):
    body = {"kind": "planner", "base": "random", "budget_ms": 60000, "seed": 3, "rollouts": 32, "batch": 8}
    body.update(kw)
    path = tmp_path / f"{name}.yaml"
    path.write_text("".join(f"{k}: {v}\n" for k, v in body.items()))
    return path


def _spec(tmp_path, net, **kw):
    return load_planner(str(_planner_file(tmp_path, **kw)), net)


def _decision_markings(ss, mdp):
    counts = np.diff(mdp.row_start)
    s = np.flatnonzero((counts > 1) & (mdp.state_kind == 1))
    return [ss.markings[mdp.marking[i]].astype(np.int64) for i in s.tolist()]


def _choice_net():
    """A robot at A picks one of three jobs worth 1, 5 and 2 (on completion), then comes back."""
    places = [("A", 1), ("J1", 0), ("J2", 0), ("J3", 0)]
    trans = [("do1", "action"), ("do2", "action"), ("do3", "action"),
             ("end1", "timed", 1.0), ("end2", "timed", 1.0), ("end3", "timed", 1.0)]
    arcs = [("A", "do1", "in"), ("J1", "do1", "out"), ("A", "do2", "in"), ("J2", "do2", "out"),
            ("A", "do3", "in"), ("J3", "do3", "out"), ("J1", "end1", "in"), ("A", "end1", "out"),
            ("J2", "end2", "in"), ("A", "end2", "out"), ("J3", "end3", "in"), ("A", "end3", "out")]
    return net_of(places, trans, arcs, transition_rewards={"end1": 1.0, "end2": 5.0, "end3": 2.0})


@settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(random_nets())
def test_never_a_disabled_choice(tmp_path_factory, net):
    ss = explore_or_refused(net, max_states=500)
    if ss is None:
        return  # an expected refusal, recorded
    mdp = build_mdp(ss)
    pl = Planner(_spec(tmp_path_factory.mktemp("p"), net, rollouts=8, batch=4, horizon=3, margin_se=0), net)
    for m in _decision_markings(ss, mdp):
        code = pl.decide(m)
        assert code == ns.DEFER or code in ns.choices(pl.tabs, m)


def test_same_seed_same_decisions_other_seed_other_samples(tmp_path, root):
    net = load_net(str(root / "models" / "cleaning_rooms.yaml"))
    ss = explore(net)
    mdp = build_mdp(ss)
    ms = _decision_markings(ss, mdp)[:60]
    a = Planner(_spec(tmp_path, net, margin_se=0, horizon=60), net)
    b = Planner(_spec(tmp_path, net, margin_se=0, horizon=60), net)
    assert [a.decide(m) for m in ms] == [b.decide(m) for m in ms]
    assert a.stats["budget_hits"] == 0 and a.stats["rollouts"] == b.stats["rollouts"] > 0
    keys3 = ns.run_keys(3, np.arange(4), a.salt(ms[0]))
    keys4 = ns.run_keys(4, np.arange(4), a.salt(ms[0]))
    assert not np.array_equal(keys3, keys4)


def test_same_seed_same_bytes_in_simulate(tmp_path, root):
    model = root / "models" / "cleaning_rooms.yaml"
    pl = _planner_file(tmp_path, rollouts=16, horizon=60)
    outs = []
    for k in range(2):
        o = tmp_path / f"o{k}"
        r = invoke("simulate", model, "-p", pl, "--runs", 20, "--horizon", 200, "--seed", 1, "--no-plots",
                   "-o", o)
        assert r.exit_code == 0, r.output
        outs.append((o / "summary.json").read_bytes())
    s0 = json.loads(outs[0])["policies"]["pl"]
    assert s0["engine"] == "net" and s0["planner"]["planned"] > 0 and s0["planner"]["budget_hits"] == 0
    assert outs[0] == outs[1]  # no budget hit: the same bytes (wall times are not in the summary)


class _FakeClock:
    """Each reading advances the time by ``step`` seconds."""

    def __init__(self, step: float):
        self.now, self.step, self.reads = 0.0, step, 0

    def __call__(self) -> float:
        self.reads += 1
        self.now += self.step
        return self.now


def test_budget_is_a_counted_hard_cap(tmp_path):
    net = _choice_net()
    m = np.asarray(net.initial, np.int64)
    spec = _spec(tmp_path, net, budget_ms=10, rollouts=64, batch=8, horizon=5)
    # every clock reading takes 20 ms: the budget is over at the first reading after the first
    # kernel call: nothing scored, the base decides
    slow = Planner(spec, net, clock=_FakeClock(0.020))
    assert slow.decide(m) == ns.DEFER
    assert slow.stats["budget_hits"] == 1 and slow.stats["rollouts"] == 0
    # 1 ms a reading: a round fits (each call sized from the measured rate), then the cap
    mid = Planner(spec, net, clock=_FakeClock(0.001))
    code = mid.decide(m)
    assert mid.stats["budget_hits"] == 1 and 3 * 8 <= mid.stats["rollouts"] < 3 * 64
    assert code in (ns.DEFER, net.transition_index["do2"])
    # a real clock with a generous budget: all rounds, no hit
    fast = Planner(_spec(tmp_path, net, budget_ms=60000, rollouts=64, batch=8, horizon=5), net)
    assert fast.decide(m) == net.transition_index["do2"]
    assert fast.stats["budget_hits"] == 0 and fast.stats["rollouts"] == 3 * 64


def test_kernel_call_sizes_change_no_result(tmp_path, root, monkeypatch):
    """Calls sized for the budget (one event each, or full blocks) give the same rollouts: a
    run's k-th event draws the same numbers however the events are split."""
    import gspnr_cli.control.planner as pm

    net = load_net(str(root / "models" / "cleaning_rooms.yaml"))
    ss = explore(net)
    ms = _decision_markings(ss, build_mdp(ss))[:10]
    out = []
    for slice_s in (1e-9, 10.0):
        monkeypatch.setattr(pm, "SLICE_S", slice_s)
        pl = Planner(_spec(tmp_path, net, margin_se=0, horizon=30, rollouts=8, batch=4), net)
        samples = []
        orig = pl.select
        pl.select = lambda codes, s, m, top=True: samples.append(s.copy()) or orig(codes, s, m, top)
        out.append(([pl.decide(m) for m in ms], samples, pl.stats["events"], pl.stats["rollouts"]))
    assert out[0][0] == out[1][0] and out[0][2:] == out[1][2:]
    assert all(np.array_equal(a, b) for a, b in zip(out[0][1], out[1][1]))


def _trap_net():
    """One robot on a line of four sites N0-N1-N2-N3 (moves take 1 on average) inspecting where it
    stands (each inspection takes 1 on average and earns 1, 8, 3, 10): from N1, one step only
    finds worse sites, two steps find the best one (a one-step trap)."""
    worth = [1.0, 8.0, 3.0, 10.0]
    places = [("N0", 1), ("N1", 0), ("N2", 0), ("N3", 0)] + [(f"I{i}", 0) for i in range(4)]
    trans, arcs, trew = [], [], {}
    for i in range(4):
        trans += [(f"Inspect_{i}", "action"), (f"End_{i}", "timed", 1.0)]
        arcs += [(f"N{i}", f"Inspect_{i}", "in"), (f"I{i}", f"Inspect_{i}", "out"), (f"I{i}", f"End_{i}", "in"),
                 (f"N{i}", f"End_{i}", "out")]
        trew[f"End_{i}"] = worth[i]
        for j in (i - 1, i + 1):
            if 0 <= j < 4:
                places.append((f"G{i}{j}", 0))
                trans += [(f"Go_{i}{j}", "action"), (f"Arrive_{i}{j}", "timed", 1.0)]
                arcs += [(f"N{i}", f"Go_{i}{j}", "in"), (f"G{i}{j}", f"Go_{i}{j}", "out"),
                         (f"G{i}{j}", f"Arrive_{i}{j}", "in"), (f"N{j}", f"Arrive_{i}{j}", "out")]
    return net_of(places, trans, arcs, transition_rewards=trew)


def test_depth_two_sees_past_a_one_step_trap(tmp_path):
    """Exact values: over "inspect where you stand", depth 1 climbs to the local best site (8),
    depth 2 (a rollout over the depth-1 planner) reaches the optimum (10); same seed, same decisions."""
    from gspnr_cli.control.rules import controller_from_rules
    from gspnr_cli.control.rules_file import load_rules
    from gspnr_cli.planning.planner import solve

    net = _trap_net()
    (tmp_path / "inspect.yaml").write_text("kind: policy-rules\nname: inspect\nrules:\n  - prefer: ['Inspect_*']\n")
    res = solve(net, "average")
    ss, mdp, opt = res.states, res.mdp, float(res.summary["value"])
    assert abs(opt - 10.0) < 1e-5  # a robot inspecting at N3 forever: 10 per unit of time
    base = _rate(ss, mdp, controller_from_rules(load_rules(str(tmp_path / "inspect.yaml"), net), ss, mdp))
    values, pls = [], []
    for depth in (1, 2, 2):
        pl = Planner(_spec(tmp_path, net, base="inspect.yaml", depth=depth, rollouts=64, batch=16, horizon=40,
                           inner_rollouts=32, inner_steps=2), net)
        values.append(_rate(ss, mdp, planner_controller(pl, ss, mdp, "pl")))
        pls.append(pl)
    assert abs(base - 1.0) < 1e-6 and abs(values[0] - 8.0) < 1e-6  # stays at N1 (8)
    assert abs(values[1] - 10.0) < 1e-6 and pls[1].stats["inner_planned"] > 0
    assert pls[1].cache == pls[2].cache and pls[1].stats == pls[2].stats | {"seconds": pls[1].stats["seconds"]}


def test_agrees_with_the_optimum_where_it_wins_clearly(tmp_path):
    from gspnr_cli.planning.planner import solve

    net = _choice_net()
    res = solve(net, "average")
    opt = res.policy
    pl = Planner(_spec(tmp_path, net, horizon=5), net)
    m = np.asarray(net.initial, np.int64)
    s0 = int(np.flatnonzero((res.states.markings.astype(np.int64) == m).all(axis=1))[0])
    assert int(opt.action[s0]) == net.transition_index["do2"]
    assert pl.decide(m) == int(opt.action[s0])


def _rate(ss, mdp, ctl):
    return evaluate(ss, mdp, ctl, "average").value


@st.composite
def job_nets(draw):
    """Random nets with real decisions: robots pick among jobs (each an action, then a timed
    completion with its own rate, a reward on completion and a reward rate while busy), some
    jobs needing a shared resource; with a random switch after some jobs (a robot may fail)."""
    robots = draw(st.integers(1, 3))
    J = draw(st.integers(2, 4))
    places = [("A", robots), ("R", draw(st.integers(1, 2)))]
    trans, arcs, trew, prew = [], [], {}, {}
    for j in range(J):
        places.append((f"J{j}", 0))
        trans += [(f"do{j}", "action"), (f"end{j}", "timed", draw(st.sampled_from([0.5, 1.0, 2.0, 4.0])))]
        arcs += [("A", f"do{j}", "in"), (f"J{j}", f"do{j}", "out"), (f"J{j}", f"end{j}", "in")]
        res = draw(st.booleans())
        if res:
            arcs += [("R", f"do{j}", "in"), ("R", f"end{j}", "out")]
        if draw(st.booleans()):  # a random switch after the job: done, or back to a repair place
            places.append((f"C{j}", 0))
            places.append((f"F{j}", 0))
            arcs += [(f"C{j}", f"end{j}", "out"), (f"C{j}", f"ok{j}", "in"), ("A", f"ok{j}", "out"),
                     (f"C{j}", f"fail{j}", "in"), (f"F{j}", f"fail{j}", "out"), (f"F{j}", f"fix{j}", "in"),
                     ("A", f"fix{j}", "out")]
            trans += [(f"ok{j}", "random"), (f"fail{j}", "random"), (f"fix{j}", "timed", 1.0)]
        else:
            arcs.append(("A", f"end{j}", "out"))
        trew[f"end{j}"] = draw(st.sampled_from([0.0, 1.0, 3.0, 6.0]))
        prew[f"J{j}"] = draw(st.sampled_from([-1.0, 0.0, 0.5]))
    return net_of(places, trans, arcs, transition_rewards=trew, place_rewards=prew)


@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(job_nets())
def test_never_below_its_random_base_on_random_nets(tmp_path_factory, net):
    ss = explore(net)
    mdp = build_mdp(ss)
    base = _rate(ss, mdp, uniform(mdp))
    pl = Planner(_spec(tmp_path_factory.mktemp("p"), net, rollouts=64, batch=16, horizon=4), net)
    value = _rate(ss, mdp, planner_controller(pl, ss, mdp, "pl"))
    assert pl.stats["planned"] > 0
    assert value >= base - 1e-9 * max(1.0, abs(base)), (value, base)
    _GAINS.append(value - base)


_GAINS: list[float] = []


def test_improves_on_random_nets_overall():
    """Over the random nets above, the planner improves on its base (not only ties it)."""
    if not _GAINS:
        pytest.skip("runs after test_never_below_its_random_base_on_random_nets")
    assert sum(g > 1e-9 for g in _GAINS) >= len(_GAINS) // 2, _GAINS


def test_planner_file_errors(tmp_path):
    net = _choice_net()
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: planner\nbase: random\nseed: 1\nbudget_ms: -3\nrolouts: 4\n")
    with pytest.raises(GspnrError) as e:
        load_planner(str(bad), net)
    text = str(e.value)
    assert "bad.yaml:4" in text and "budget_ms" in text and "rolouts" in text and "rollouts" in text
    missing = tmp_path / "missing.yaml"
    missing.write_text("kind: planner\nbase: random\n")
    with pytest.raises(GspnrError, match="budget_ms"):
        load_planner(str(missing), net)
    nobase = tmp_path / "nobase.yaml"
    nobase.write_text("kind: planner\nbase: nothere.yaml\nseed: 1\nbudget_ms: 5\n")
    with pytest.raises(GspnrError, match="nobase.yaml:2.*not found"):
        load_planner(str(nobase), net)
    deep = tmp_path / "deep.yaml"
    deep.write_text("kind: planner\nbase: random\nseed: 1\nbudget_ms: 5\ndepth: 4\ninner_steps: 0\n")
    with pytest.raises(GspnrError) as e:
        load_planner(str(deep), net)
    text = str(e.value)
    assert "deep.yaml:5" in text and "depth" in text and "deep.yaml:6" in text and "inner_steps" in text


def test_evaluate_execute_and_solve_take_the_planner(tmp_path, root):
    nav = root / "models" / "navigation.yaml"
    pl = _planner_file(tmp_path, rollouts=64, batch=16, horizon=20)
    r = invoke("evaluate", nav, "-p", pl, "-p", "random", "--objective", "average", "--json")
    assert r.exit_code == 0, r.output
    pols = json.loads(r.stdout)["policies"]
    from gspnr_cli.planning.planner import solve

    opt = solve(load_net(str(nav)), "average").summary["value"]
    assert pols["random"]["value"] < pols["pl"]["value"] <= opt + 1e-9
    net = tmp_path / "nav.json"
    assert invoke("compose", nav, "-o", net).exit_code == 0
    r = invoke("execute", net, "-p", pl, "--config", root / "execution" / "navigation.yaml", "--backend", "sim",
               "--time-scale", "0", "--log", tmp_path / "run.jsonl", "--max-time", "50", "--seed", "1")
    assert r.exit_code == 0, r.output
    r = invoke("solve", nav, "--max-states", "5")
    assert r.exit_code == 2 and "-p planner.yaml" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sweep_takes_the_planner(tmp_path, root):
    pl = _planner_file(tmp_path, rollouts=32, batch=16, horizon=20)
    study = tmp_path / "study.yaml"
    study.write_text(f"kind: sweep\nname: nav_planner\nbase: {root / 'models' / 'navigation.yaml'}\nseed: 1\n"
                     "vary:\n  product:\n    robots[0].count: [1]\n"
                     "do:\n  solve: {objective: average}\n"
                     f"  evaluate: {{policies: [solved, random, {pl.name}], objective: average}}\n"
                     "  metrics: [value]\n")
    r = invoke("sweep", study, "-o", tmp_path / "out", "--jobs", 1, "--json")
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)["cells"][0]["metrics"]
    assert m["evaluate.random.value"] < m["evaluate.pl.value"] <= m["solve.value"] + 1e-9
