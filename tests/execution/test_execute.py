"""`gspnr execute` on the sim backend: the executor core against the net's semantics.

Every log is checked by replaying it against the net: each fired transition was enabled, the
robots it moved were in its input places and went to its output places, and after every firing
the robots' places add up to the marking of robot places.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gspnr_cli.control.controllers import uniform
from gspnr_cli.execution.executor import ExecuteOptions, Executor
from gspnr_cli.execution.report import summarize
from gspnr_cli.execution.resume import state_from_events
from gspnr_cli.execution.sim import SimBackend
from gspnr_cli.io import load_net
from gspnr_cli.execution.config import load_execution
from gspnr_cli.control.specs import load_controllers
from gspnr_cli.execution.runlog import read_log
from gspnr_cli.model.net import ROBOT

from conftest import ROOT, invoke



gspnr = invoke


@pytest.fixture(scope="module")
def nets(tmp_path_factory):
    d = tmp_path_factory.mktemp("execute")
    out = {}
    for name in ("navigation", "solar_farm"):
        r = gspnr("compose", ROOT / "models" / f"{name}.yaml", "-o", d / f"{name}.json")
        assert r.exit_code == 0, r.output
        out[name] = d / f"{name}.json"
    r = gspnr("solve", out["solar_farm"], "--objective", "average", "-o", d / "sf_avg.npz")
    assert r.exit_code == 0, r.output
    out["sf_avg"] = d / "sf_avg.npz"
    r = gspnr("solve", out["navigation"], "-o", d / "nav.npz")
    assert r.exit_code == 0, r.output
    out["nav_policy"] = d / "nav.npz"
    return out


def run(net, policy, config, log, *extra, code=0):
    r = gspnr("execute", net, "-p", policy, "--config", config, "--backend", "sim", "--time-scale", "0",
              "--log", log, *extra)
    assert r.exit_code == code, r.output
    return read_log(str(log)).events


def one_robot(tmp_path, net_body: str, activity: str):
    """A net file (``kind: net`` + ``net_body``) and an execution config: robot r1 at A, one
    activity (the inside of its flow mapping)."""
    net_yaml, cfg = tmp_path / "net.yaml", tmp_path / "exec.yaml"
    net_yaml.write_text("kind: net\n" + net_body)
    cfg.write_text("kind: execution\nrobots: [{id: r1, namespace: /r1, place: A}]\n"
                   "activities: [{" + activity + "}]\n")
    return net_yaml, cfg


def replay(net_path, events, config=None):
    """Check the log against the net; return the markings after each firing and the robot places."""
    net = load_net(str(net_path))
    start = events[0]
    m = net.initial.astype(np.int64).copy()
    where = {r["id"]: r["place"] for r in start["robots"]}
    cls = {r["id"]: r["class"] for r in start["robots"]}
    robot_places = np.flatnonzero(net.role == ROBOT)
    markings = []
    for e in events:
        if e["event"] != "fired":
            continue
        t = net.transition_index[e["transition"]]
        pre, post, inh = (x.getrow(t).toarray().ravel() for x in (net.pre, net.post, net.inhibit))
        assert np.all(m >= pre), f"{e['transition']} fired while not enabled at seq {e['seq']}"
        assert not np.any((inh > 0) & (m >= inh)), f"{e['transition']} fired while inhibited"
        moved_from = {}
        for mv in e["robots"]:
            assert where[mv["robot"]] == mv["from"], f"robot {mv['robot']} was not in {mv['from']}"
            p_from, p_to = net.place_index[mv["from"]], net.place_index[mv["to"]]
            assert pre[p_from] > 0 and post[p_to] > 0
            assert net.place_class[p_to] == cls[mv["robot"]]
            moved_from[p_from] = moved_from.get(p_from, 0) + 1
            where[mv["robot"]] = mv["to"]
        # exactly the input robot tokens moved
        assert moved_from == {int(p): int(pre[p]) for p in robot_places if pre[p] > 0}, e
        m = m - pre + post
        counts = np.zeros(net.n_places, dtype=np.int64)
        for place in where.values():
            counts[net.place_index[place]] += 1
        assert np.array_equal(counts[robot_places], m[robot_places]), f"tracking broken at seq {e['seq']}"
        markings.append(m.copy())
    return net, m, where, markings


def test_navigation_log_is_a_path_of_the_net(nets, tmp_path):
    events = run(nets["navigation"], nets["nav_policy"], ROOT / "execution/navigation.yaml", tmp_path / "run.jsonl",
                 "--max-time", "2000", "--seed", "3")
    net, m, where, _ = replay(nets["navigation"], events)
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "max_time"
    assert end["marking"] == ", ".join(f"{p}={v}" for p, v in zip(net.places, m) if v)
    sent = [e for e in events if e["event"] == "goal" and e["status"] == "sent"]
    assert len(sent) > 50
    robots = {r["id"]: r["namespace"] for r in events[0]["robots"]}
    for g in sent:  # each goal on its robot's own server, for the place it is in
        assert g["server"] == robots[g["robot"]] + "/navigate"
        assert g["place"].startswith("Navigating")
        assert g["goal"] == {"order": round(1 / net.rate[net.transition_index[g["transition"]]])}
    # every timed firing follows a succeeded goal of the robot it moves
    ok = {}
    for e in events:
        if e["event"] == "goal" and e["status"] == "succeeded":
            ok[e["robot"]] = e["transition"]
        if e["event"] == "fired" and e["kind"] == "timed":
            (mv,) = e["robots"]
            assert ok.pop(mv["robot"]) == e["transition"]


def test_same_seed_same_log(nets, tmp_path):
    logs = []
    for i in range(2):
        events = run(nets["solar_farm"], "random", ROOT / "execution/solar_farm.yaml", tmp_path / f"r{i}.jsonl",
                     "--max-time", "3000", "--seed", "11")
        logs.append([{k: v for k, v in e.items() if k not in ("wall", "latency_ms")} for e in events])
    assert logs[0] == logs[1]
    other = run(nets["solar_farm"], "random", ROOT / "execution/solar_farm.yaml", tmp_path / "r3.jsonl",
                "--max-time", "3000", "--seed", "12")
    assert [e.get("transition") for e in other] != [e.get("transition") for e in logs[0]]


def test_cooperative_recharge_moves_inspector_and_charger(nets, tmp_path):
    events = run(nets["solar_farm"], nets["sf_avg"], ROOT / "execution/solar_farm.yaml", tmp_path / "run.jsonl",
                 "--max-time", "20000", "--seed", "5")
    replay(nets["solar_farm"], events)
    done: dict[str, tuple[str, float]] = {}
    recharges = 0
    for e in events:
        if e["event"] == "goal" and e["status"] == "succeeded":
            done[e["robot"]] = (e["transition"], e["time"])
        if e["event"] == "fired" and e["transition"].startswith("FinishedRecharge_"):
            recharges += 1
            movers = sorted(mv["robot"] for mv in e["robots"])
            assert len(movers) == 2 and movers[0] == "charger" and movers[1].startswith("inspector")
            for r in movers:  # both goals of this firing succeeded, the later one at the firing
                assert done[r][0] == e["transition"]
            assert max(done[r][1] for r in movers) == e["time"]
            # the two goals were sent together and share one duration (the sim backend's group)
            assert done[movers[0]][1] == done[movers[1]][1]
    assert recharges >= 3


def test_stops_until_max_decisions_dead(nets, tmp_path):
    events = run(nets["solar_farm"], nets["sf_avg"], ROOT / "execution/solar_farm.yaml", tmp_path / "u.jsonl",
                 "--until", "r.Inspected >= 3", "--seed", "1")
    assert events[-1]["reason"] == "until"
    net, m, _, _ = replay(nets["solar_farm"], events)
    assert m[net.place_index["r.Inspected"]] >= 3
    events = run(nets["solar_farm"], "random", ROOT / "execution/solar_farm.yaml", tmp_path / "d.jsonl",
                 "--max-decisions", "7", "--seed", "1")
    assert events[-1]["reason"] == "max_decisions"
    assert sum(e["event"] == "decision" for e in events) == 7
    # a net that ends: one robot goes A -> B and stops
    net_yaml = tmp_path / "oneway.yaml"
    net_yaml.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B, Moving]\ntransitions:\n"
                        "  - {name: Go, kind: action, in: [A], out: [Moving]}\n"
                        "  - {name: Arrive, kind: timed, rate: 0.5, in: [Moving], out: [B]}\n"
                        "rewards: [{place: Moving, value: 2}]\n")
    cfg = tmp_path / "oneway_exec.yaml"
    cfg.write_text("kind: execution\nrobots: [{id: r1, namespace: /r1, place: A}]\n"
                   "activities: [{place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: 1}}]\n")
    events = run(net_yaml, "first", cfg, tmp_path / "dead.jsonl", "--seed", "2")
    end = events[-1]
    assert end["reason"] == "dead" and end["marking"] == "B=1" and end["firings"] == 2
    arrive = [e for e in events if e["event"] == "fired" and e["transition"] == "Arrive"][0]
    assert end["reward"] == pytest.approx(2 * arrive["time"])  # place reward while Moving


def test_on_missing_modes(nets, tmp_path):
    rules = tmp_path / "rules.yaml"  # covers only the start: everything else is missing
    rules.write_text("kind: policy-rules\nfallback: error\nrules:\n  - when: 'L1 == 2'\n    prefer: ['GoL1-L2']\n")
    cfg = ROOT / "execution/navigation.yaml"
    events = run(nets["navigation"], rules, cfg, tmp_path / "e.jsonl", "--seed", "1", code=3)
    assert events[-1]["reason"] == "missing"
    err = [e for e in events if e["event"] == "error"]
    assert "no decision for marking" in err[0]["message"]
    events = run(nets["navigation"], rules, cfg, tmp_path / "r.jsonl", "--seed", "1", "--on-missing", "random",
                 "--max-time", "500")
    assert events[-1]["reason"] == "max_time"
    assert any(e["event"] == "decision" and e["missing"] for e in events)
    replay(nets["navigation"], events)
    # wait: the team does nothing where the policy is silent; here time passes until max-time
    events = run(nets["navigation"], rules, cfg, tmp_path / "w.jsonl", "--seed", "1", "--on-missing", "wait",
                 "--max-time", "500")
    waits = [e for e in events if e["event"] == "decision" and e["choice"] == "wait"]
    assert waits and events[-1]["reason"] == "max_time"


def test_faults_on_the_sim_backend(nets, tmp_path):
    cfg = ROOT / "execution/navigation.yaml"  # retries: 1, timeout: 200
    events = run(nets["navigation"], nets["nav_policy"], cfg, tmp_path / "rej.jsonl", "--reject", "1", code=3)
    goals = [e for e in events if e["event"] == "goal"]
    assert "succeeded" not in [g["status"] for g in goals]
    assert events[-1]["reason"] == "failure"
    (err,) = [e for e in events if e["event"] == "error"]
    robot = err["message"].split()[1]  # 'robot robot_1 (/robot_1) at ...: goal rejected after 2 attempt(s)'
    assert "goal rejected after 2 attempt(s)" in err["message"]
    mine = [(g["status"], g["attempt"]) for g in goals if g["robot"] == robot]
    assert mine == [("sent", 1), ("rejected", 1), ("sent", 2), ("rejected", 2)]
    events = run(nets["navigation"], nets["nav_policy"], cfg, tmp_path / "hang.jsonl", "--hang", "navigate", code=3)
    (err,) = [e for e in events if e["event"] == "error"]
    assert "goal timeout after 2 attempt(s)" in err["message"]
    robot = err["message"].split()[1]
    assert [e["attempt"] for e in events if e["event"] == "goal" and e["status"] == "timeout"
            and e["robot"] == robot] == [1, 2]
    timeouts = [e for e in events if e["event"] == "goal" and e["status"] == "timeout"]
    sent = {e["goal_id"]: e["time"] for e in events if e["event"] == "goal" and e["status"] == "sent"}
    assert all(t["time"] == pytest.approx(sent[t["goal_id"]] + 200) for t in timeouts)
    # no goal left active at the end: every sent goal has exactly one terminal event
    term = [e["goal_id"] for e in events if e["event"] == "goal"
            and e["status"] in ("succeeded", "aborted", "rejected", "cancelled", "timeout", "lost")]
    assert sorted(term) == sorted(sent) and len(set(term)) == len(term)


def test_on_failure_fires_a_transition(tmp_path):
    net_yaml, cfg = one_robot(
        tmp_path, "places: [{name: A, tokens: 1}, Moving, B, Failed]\ntransitions:\n"
                  "  - {name: Go, kind: action, in: [A], out: [Moving]}\n"
                  "  - {name: Arrive, kind: timed, rate: 1, in: [Moving], out: [B]}\n"
                  "  - {name: GiveUp, kind: timed, rate: 0.01, in: [Moving], out: [Failed]}\n",
        "place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: 1},\n"
        "              success: Arrive, on_failure: {fire: GiveUp}")
    rules = tmp_path / "rules.yaml"
    rules.write_text("kind: policy-rules\nrules:\n  - prefer: ['Go']\n")
    events = run(net_yaml, rules, cfg, tmp_path / "run.jsonl", "--abort", "1", "--seed", "4")
    fired = [e["transition"] for e in events if e["event"] == "fired"]
    assert fired == ["Go", "GiveUp"]
    assert events[-1]["reason"] == "dead" and events[-1]["marking"] == "Failed=1"


def test_resume_rebuilds_the_state_of_the_uninterrupted_run(nets, tmp_path):
    cfg = ROOT / "execution/solar_farm.yaml"
    log = tmp_path / "full.jsonl"
    events = run(nets["solar_farm"], nets["sf_avg"], cfg, log, "--max-time", "4000", "--seed", "9")
    lines = log.read_bytes().split(b"\n")
    net = load_net(str(nets["solar_farm"]))
    sub = load_controllers([str(nets["sf_avg"])], net)[0]
    plan = load_execution(str(cfg), net, sub.states)
    for cut in (len(lines) // 3, len(lines) // 2, 2 * len(lines) // 3):
        part = tmp_path / f"cut{cut}.jsonl"
        part.write_bytes(b"\n".join(lines[:cut]) + b"\n" + lines[cut][: len(lines[cut]) // 2])  # a torn line
        rl = read_log(str(part))
        assert rl.torn and len(rl.events) == cut
        state = state_from_events(rl.events, net, sub.states, plan, str(part))
        _, m, where, _ = replay(nets["solar_farm"], events[:cut])
        assert np.array_equal(state.marking, m)
        assert [net.places[p] for p in state.robot_place] == [where[r.id] for r in plan.robots]
        fired = [e for e in events[:cut] if e["event"] == "fired"]
        assert state.firings == len(fired)
        assert state.time == events[cut - 1]["time"]
        # the reward: the last firing's, plus the place rewards since (the marking has not changed)
        if events[cut - 1]["event"] == "fired":
            assert state.reward == pytest.approx(fired[-1]["reward"])
    # --resume continues the torn log: drops the torn line, appends, ends normally
    part = tmp_path / f"cut{len(lines) // 2}.jsonl"
    r = gspnr("execute", nets["solar_farm"], "-p", nets["sf_avg"], "--config", cfg, "--backend", "sim",
              "--time-scale", "0", "--resume", part, "--max-time", "6000")
    assert r.exit_code == 0, r.output
    rl = read_log(str(part))
    assert not rl.torn
    kinds = [e["event"] for e in rl.events]
    at = kinds.index("resume")
    assert at == len(lines) // 2 and kinds[-1] == "end" and rl.events[-1]["reason"] == "max_time"
    assert [e["seq"] for e in rl.events] == list(range(len(rl.events)))
    replay(nets["solar_farm"], rl.events)
    resent = [e for e in rl.events[at:] if e["event"] == "goal" and e["status"] == "sent"]
    busy_before = {e["robot"] for e in rl.events[:at] if e["event"] == "goal" and e["status"] == "sent"}
    assert resent and {g["robot"] for g in resent[:2]} <= busy_before


def test_resume_refuses_another_config_or_policy(nets, tmp_path):
    log = tmp_path / "run.jsonl"
    run(nets["navigation"], "random", ROOT / "execution/navigation.yaml", log, "--max-time", "100", "--seed", "1")
    size = log.stat().st_size
    cfg2 = tmp_path / "nav2.yaml"
    cfg2.write_text((ROOT / "execution/navigation.yaml").read_text().replace("retries: 1", "retries: 2"))
    for policy, cfg, what in (("random", cfg2, "another execution config"),
                              (nets["nav_policy"], ROOT / "execution/navigation.yaml", "another policy")):
        r = gspnr("execute", nets["navigation"], "-p", policy, "--config", cfg, "--backend", "sim",
                  "--resume", log)
        assert r.exit_code == 2 and what in r.stderr, r.output
    assert log.stat().st_size == size


BAD_CONFIGS = [
    ("unknown-place", "activities:\n  - {place: 'Flying<from>-<to>', server: fly, type: test_msgs/action/Fibonacci}\n",
     "matches no robot place"),
    ("unknown-class", "robots:\n  - {id: a, namespace: /a, class: drone, place: L1}\n", "unknown robot class 'drone'"),
    ("goal-placeholder", "activities:\n  - {place: 'Navigating<from>-<to>', server: navigate, "
                         "type: test_msgs/action/Fibonacci, goal: {order: '<speed>'}}\n", "<speed> cannot be filled"),
    ("node-attribute", "activities:\n  - {place: 'Navigating<from>-<to>', server: navigate, "
                       "type: test_msgs/action/Fibonacci, goal: {x: '<to.x>'}}\n", "has no attribute 'x'"),
    ("initial-marking", "robots:\n  - {id: a, namespace: /a, place: L1}\n",
     "the robots put 1 in place 'L1', the net's initial marking has 2"),
    ("same-namespace", "robots:\n  - {id: a, namespace: /a, place: L1}\n  - {id: b, namespace: /a, place: L1}\n",
     "namespace '/a' is already robot 1's"),
    ("bad-type", "activities:\n  - {place: 'Navigating<from>-<to>', server: navigate, type: Fibonacci}\n",
     "is not an action type name"),
    ("uncovered", "activities: []\n", "no activity or timer covers the place"),
    ("unknown-field", "activities:\n  - {place: 'Navigating<from>-<to>', server: navigate, "
                      "type: test_msgs/action/Fibonacci, retry: 2}\n", "unknown field 'retry'"),
]


@pytest.mark.parametrize("name,patch,message", BAD_CONFIGS, ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_is_one_line_exit_2_no_log(nets, tmp_path, name, patch, message):
    base = (ROOT / "execution/navigation.yaml").read_text()
    head, _, rest = base.partition("robots:")
    robots = "robots:" + rest.split("activities:")[0]
    acts = "activities:" + rest.split("activities:")[1]
    if patch.startswith("robots:"):
        text = head + patch + acts
    else:
        text = head + robots + patch
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    log = tmp_path / "run.jsonl"
    r = gspnr("execute", nets["navigation"], "-p", "random", "--config", cfg, "--backend", "sim", "--log", log)
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {cfg}:") and message in lines[0], r.stderr
    assert not log.exists()
    v = gspnr("validate", ROOT / "models/navigation.yaml", cfg)
    assert v.exit_code == 2 and message in v.stderr


def test_policy_for_another_net_is_refused(nets, tmp_path):
    log = tmp_path / "run.jsonl"
    r = gspnr("execute", nets["navigation"], "-p", nets["sf_avg"], "--config", ROOT / "execution/navigation.yaml",
              "--backend", "sim", "--log", log)
    assert r.exit_code == 2 and "another net" in r.stderr or "net" in r.stderr, r.output
    assert len(r.stderr.strip().splitlines()) == 1 and not log.exists()


def test_existing_log_is_not_replaced(nets, tmp_path):
    log = tmp_path / "run.jsonl"
    log.write_text("keep\n")
    r = gspnr("execute", nets["navigation"], "-p", "random", "--config", ROOT / "execution/navigation.yaml",
              "--backend", "sim", "--log", log)
    assert r.exit_code == 2 and "exists already" in r.stderr
    assert log.read_text() == "keep\n"
    from gspnr_cli.errors import GspnrError
    from gspnr_cli.execution.runlog import LogWriter

    with pytest.raises(GspnrError) as e:  # the library names its parameters, the command line its options
        LogWriter(str(log))
    assert str(e.value) == f"{log}: the run log exists already: give a new log file, or resume it"
    assert e.value.as_options() == f"{log}: the run log exists already: give a new --log file, or --resume it"
    assert r.stderr.strip() == f"error: {e.value.as_options()}"
    assert log.read_text() == "keep\n"


def test_ctrl_c_cancels_goals_and_exits_130(nets, tmp_path):
    log = tmp_path / "run.jsonl"
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "gspnr_cli", "execute", str(nets["navigation"]), "-p", "random",
                             "--config", str(ROOT / "execution/navigation.yaml"), "--backend", "sim",
                             "--time-scale", "5", "--log", str(log)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not log.exists() or b'"sent"' not in log.read_bytes()):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, proc.stderr.read()
    events = read_log(str(log)).events
    assert events[-1]["event"] == "end" and events[-1]["reason"] == "interrupted"
    sent = {e["goal_id"] for e in events if e["event"] == "goal" and e["status"] == "sent"}
    ended = {e["goal_id"] for e in events if e["event"] == "goal" and e["status"] in ("succeeded", "cancelled")}
    assert sent and sent == ended
    cancelled = [e for e in events if e["event"] == "goal" and e["status"] == "cancelled"]
    assert cancelled and all(e["cause"] == "stop" for e in cancelled)
    assert all(r["failures"] == 0 for r in summarize(events)["robots"].values())  # stopping is no failure


def test_preempted_goal_is_cancelled_not_failed(tmp_path):
    """An alarm (a clocked timer) lets the policy abort a robot's long move: its goal is
    cancelled with cause 'preempted', and the report counts no failure."""
    net_yaml, cfg = one_robot(
        tmp_path, "places: [{name: A, tokens: 1}, Moving, B, {name: Clock, tokens: 1, role: resource},\n"
                  "         {name: Alarm, role: resource}]\ntransitions:\n"
                  "  - {name: Go, kind: action, in: [A], out: [Moving]}\n"
                  "  - {name: Arrive, kind: timed, rate: 0.001, in: [Moving], out: [B]}\n"
                  "  - {name: Ring, kind: timed, rate: 1, in: [Clock], out: [Alarm]}\n"
                  "  - {name: Abort, kind: action, in: [Moving, Alarm], out: [B]}\n",
        "place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: 1}, success: Arrive")
    rules = tmp_path / "rules.yaml"
    rules.write_text("kind: policy-rules\nrules:\n  - prefer: ['Go', 'Abort']\n")
    events = run(net_yaml, rules, cfg, tmp_path / "run.jsonl", "--seed", "3")
    assert [e["transition"] for e in events if e["event"] == "fired"] == ["Go", "Ring", "Abort"]
    ends = [e for e in events if e["event"] == "goal" and e["status"] not in ("sent", "accepted", "feedback")]
    assert [(e["status"], e["cause"]) for e in ends] == [("cancelled", "preempted")]
    s = summarize(events)
    assert s["goals"]["cancelled"] == 1 and s["robots"]["r1"]["failures"] == 0
    assert s["activities"]["Moving"]["failures"] == 0


def test_sim_backend_agrees_with_exact_evaluation(nets):
    """The solar-farm average-optimal policy executed on the sim backend earns, in the long run,
    the reward rate `gspnr evaluate` computes exactly (within the run's batch-means CI)."""
    from scipy import stats

    net = load_net(str(nets["solar_farm"]))
    sub = load_controllers([str(nets["sf_avg"])], net)[0]
    plan = load_execution(str(ROOT / "execution/solar_farm.yaml"), net, sub.states)
    ev = gspnr("evaluate", nets["solar_farm"], "-p", nets["sf_avg"], "--objective", "average", "--json")
    exact = json.loads(ev.stdout)["policies"]["sf_avg"]["reward_rate"]
    H, burn, B = 300_000.0, 10_000.0, 20
    edges = burn + (H - burn) * np.arange(B + 1) / B
    fired: list[tuple[float, float]] = []

    def log(e):
        if e["event"] in ("fired", "end"):
            fired.append((e["time"], e["reward"]))
        return e

    be = SimBackend(seed=21, transition_index=net.transition_index)
    ex = Executor(net, sub.states, sub.mdp, sub.controller, plan, be, log, ExecuteOptions(seed=21, max_time=H))
    res = ex.run()
    assert res.reason == "max_time"
    # the cumulative reward at the batch edges (between firings it grows at the marking's place-reward
    # rate, which the executor accrued exactly; at the edges we take the next firing's accounting)
    t = np.array([0.0] + [x[0] for x in fired])
    r = np.array([0.0] + [x[1] for x in fired])
    at = np.interp(edges, t, r)
    rates = np.diff(at) / np.diff(edges)
    mean, half = rates.mean(), stats.t.ppf(0.975, B - 1) * rates.std(ddof=1) / np.sqrt(B)
    print(f"executed {mean:.4f} +- {half:.4f} (95% CI, {B} batches), exact {exact:.4f}")
    assert abs(mean - exact) <= half, (mean, half, exact)
    assert half < 0.1 * abs(exact)  # the check has teeth: the 95% CI is within 10% of the value


def test_controller_mismatch_outside_model_is_not_silent(nets):
    """A random controller on the navigation net never leaves the model's state space."""
    net = load_net(str(nets["navigation"]))
    sub = load_controllers(["random"], net)[0]
    plan = load_execution(str(ROOT / "execution/navigation.yaml"), net, sub.states)
    events = []
    ex = Executor(net, sub.states, sub.mdp, uniform(sub.mdp), plan, SimBackend(seed=1), events.append,
                  ExecuteOptions(seed=1, max_time=3000))
    ex.run()
    assert all(e["state"] >= 0 for e in events if e["event"] == "decision")


class _ResultBackend(SimBackend):
    """Sim robots whose navigation results report a battery level: low on every second goal."""

    def send_goal(self, request):
        super().send_goal(request)
        for i, (at, seq, ev) in enumerate(self._heap):
            if ev.goal_id == request.goal_id and ev.kind == "succeeded":
                level = "low" if request.goal_id % 2 == 0 else "high"
                self._heap[i] = (at, seq, type(ev)(ev.goal_id, ev.kind, ev.time, result={"battery": {"level": level}}))


def test_outcome_picks_the_switch_branch_from_the_result(nets, tmp_path):
    cfg = tmp_path / "sf_outcome.yaml"
    text = (ROOT / "execution/solar_farm.yaml").read_text()
    text = text.replace("""    timeout: 300
    retries: 1
  - place: "Inspecting_<node>_<battery>\"""", """    timeout: 300
    retries: 1
    outcome: {field: battery.level, cases: {low: "BatteryDrop_*", high: "BatteryKeep_*"}}
  - place: "Inspecting_<node>_<battery>\"""", 1)
    cfg.write_text(text)
    net = load_net(str(nets["solar_farm"]))
    sub = load_controllers([str(nets["sf_avg"])], net)[0]
    plan = load_execution(str(cfg), net, sub.states)
    events: list[dict] = []
    ex = Executor(net, sub.states, sub.mdp, sub.controller, plan, _ResultBackend(seed=3), events.append,
                  ExecuteOptions(seed=3, max_time=20000))
    ex.run()
    replay(nets["solar_farm"], [{"seq": 0, "event": "start", "robots": [
        {"id": r.id, "class": r.cls, "place": net.places[r.place]} for r in plan.robots]}] + events)
    level: dict[str, str] = {}
    checked, seen = 0, set()
    for e in events:
        if e["event"] == "goal" and e["status"] == "succeeded" and e["place"].startswith("InspectorNav_"):
            level[e["robot"]] = e["result"]["battery"]["level"]
        if e["event"] == "goal" and e["status"] == "succeeded" and not e["place"].startswith("InspectorNav_"):
            level.pop(e["robot"], None)  # an inspection's result says nothing of the battery
        if e["event"] == "fired" and e["transition"].startswith("Battery"):
            (mv,) = e["robots"]
            lv = level.pop(mv["robot"], None)
            if lv is not None and e["transition"].endswith("_High"):  # a Low battery has no Drop branch
                want = "BatteryDrop" if lv == "low" else "BatteryKeep"
                assert e["transition"].startswith(want), e
                checked += 1
                seen.add(want)
    assert checked >= 10 and seen == {"BatteryDrop", "BatteryKeep"}


def test_sim_durations_file_sets_activity_times(tmp_path):
    net_yaml, cfg = one_robot(
        tmp_path, "places: [{name: A, tokens: 1}, Moving]\ntransitions:\n"
                  "  - {name: Go, kind: action, in: [A], out: [Moving]}\n"
                  "  - {name: Arrive, kind: timed, rate: 0.25, in: [Moving], out: [A]}\n",
        "place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: '<mean>'}")
    dur = tmp_path / "d.yaml"
    dur.write_text("kind: durations\ndurations:\n  Arrive: {dist: deterministic}\n")
    events = run(net_yaml, "first", cfg, tmp_path / "run.jsonl", "--durations", dur, "--max-time", "20", "--seed", "1")
    times = [e["time"] for e in events if e["event"] == "fired" and e["transition"] == "Arrive"]
    assert times == [4.0, 8.0, 12.0, 16.0, 20.0]  # deterministic: exactly the mean, 1/rate
    sent = [e for e in events if e["event"] == "goal" and e["status"] == "sent"]
    assert all(g["goal"] == {"order": 4} for g in sent)


def test_feedback_is_asked_for_per_activity(nets, tmp_path):
    """``feedback: true`` on an activity is what makes the ROS 2 backend subscribe to (and log)
    its goals' feedback; the others default to false, and the servers asked for are theirs."""
    from gspnr_cli.execution.ros2 import feedback_servers

    net = load_net(str(nets["solar_farm"]))
    sub = load_controllers([str(nets["sf_avg"])], net)[0]
    text = (ROOT / "execution/solar_farm.yaml").read_text(encoding="utf-8")
    plain = load_execution(str(ROOT / "execution/solar_farm.yaml"), net, sub.states)
    assert not any(a.feedback for a in plain.activities.values()) and not feedback_servers(plain)
    cfg = tmp_path / "feedback.yaml"
    cfg.write_text(text.replace("server: inspect\n", "server: inspect\n    feedback: true\n", 1),
                   encoding="utf-8")
    plan = load_execution(str(cfg), net, sub.states)
    asked = {p for p, a in plan.activities.items() if a.feedback}
    assert asked and {net.places[p] for p in asked} == {net.places[p] for p, a in plan.activities.items()
                                                         if a.server == "inspect"}
    assert feedback_servers(plan) and all(str(s).endswith("/inspect") for s in feedback_servers(plan))
