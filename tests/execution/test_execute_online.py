"""`gspnr execute` on nets too large to enumerate: the executor decides marking by marking from
the net (``control/online.py``), with random, first, rules and planner files.

Checked against the table path (an enumerated state space) where both can run, and by replaying
every log against the net (:func:`test_execute.replay`: each firing enabled, robots moved along
their arcs, tracking equal to the marking), with the reward recomputed from the log.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gspnr_cli.execution.runlog import read_log

from conftest import ROOT, invoke
from test_execute import replay

GRID = ROOT / "models" / "large" / "cleaning_grid.yaml"
GRID_RULES = ROOT / "models" / "large" / "cleaning_grid_rules.yaml"
GRID_CFG = ROOT / "execution" / "cleaning_grid.yaml"
NAV_CFG = ROOT / "execution" / "navigation.yaml"


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    d = tmp_path_factory.mktemp("online")
    r = invoke("compose", GRID, "-o", d / "grid.json")
    assert r.exit_code == 0, r.output
    planner = d / "planner.yaml"  # a small budget: the test checks behaviour, not quality
    planner.write_text(f"kind: planner\nbase: {GRID_RULES}\nbudget_ms: 20\nseed: 1\nrollouts: 4\nhorizon: 20\n")
    return d / "grid.json", planner


def _execute(net, policy, config, log, *extra):
    r = invoke("execute", net, "-p", policy, "-c", config, "--backend", "sim", "--time-scale", "0",
               "--log", log, "--json", *extra)
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout), read_log(str(log)).events


def _trace(events):
    """What a run did, without wall-clock times or the start record's spec."""
    keep = ("event", "transition", "time", "marking", "robot", "status", "robots", "reward")
    return [{k: e.get(k) for k in keep} for e in events if e["event"] not in ("start", "end")]


def _reward(net, events, until):
    """The run's reward recomputed from its log: place rewards integrated between firings
    (per token or once while marked) plus transition rewards."""
    m = net.initial.astype(np.int64).copy()
    total, t = 0.0, 0.0
    for e in events:
        if e["event"] != "fired":
            continue
        total += _rate(net, m) * (e["time"] - t)
        k = net.transition_index[e["transition"]]
        total += float(net.transition_reward[k])
        m = m + (net.post.getrow(k).toarray().ravel() - net.pre.getrow(k).toarray().ravel())
        t = e["time"]
    return total + _rate(net, m) * (until - t)


def _rate(net, m):
    """Reward per unit of time in marking ``m`` (docs/semantics.md): ``place_reward`` once while
    a place is marked, ``place_reward_per_token`` per token."""
    return float(np.sum(net.place_reward * (m > 0)) + np.sum(net.place_reward_per_token * m))


@pytest.mark.parametrize("policy", ["first", str(ROOT / "examples" / "navigation_rules.yaml")])
def test_online_decisions_equal_the_tables_on_an_enumerable_net(tmp_path, policy):
    """--max-states 1 sends navigation (23 markings) down the net path: the same seed gives the
    same log as the enumerated path, event by event."""
    nav = tmp_path / "nav.json"
    assert invoke("compose", ROOT / "models" / "navigation.yaml", "-o", nav).exit_code == 0
    table, t_events = _execute(nav, policy, NAV_CFG, tmp_path / "t.jsonl", "--max-time", "200", "--seed", "4")
    online, o_events = _execute(nav, policy, NAV_CFG, tmp_path / "o.jsonl", "--max-time", "200", "--seed", "4",
                                "--max-states", "1")
    assert _trace(o_events) == _trace(t_events)
    assert online["firings"] == table["firings"] > 20 and online["reward"] == table["reward"]
    replay(nav, o_events)


@pytest.mark.parametrize("which", ["rules", "planner", "random"])
def test_cleaning_grid_runs_and_its_log_is_a_path_of_the_net(grid, tmp_path, which):
    """20 robots on the 4x4 grid (> 1e17 markings): every firing was enabled, the robots'
    places match the marking throughout, the reward is what the log's path earns."""
    net_path, planner = grid
    policy = {"rules": str(GRID_RULES), "planner": str(planner), "random": "random"}[which]
    summary, events = _execute(net_path, policy, GRID_CFG, tmp_path / "g.jsonl", "--max-time", "60", "--seed", "2")
    assert summary["exit_code"] == 0 and summary["reason"] == "max_time" and summary["time"] == 60.0
    net, m, where, _ = replay(net_path, events)
    assert summary["firings"] == sum(e["event"] == "fired" for e in events) > 40
    assert summary["reward"] == pytest.approx(_reward(net, events, 60.0), rel=1e-9, abs=1e-9)
    assert sorted(summary["robots"].values()) == sorted(where.values())
    sent = sum(e["event"] == "goal" and e["status"] == "sent" for e in events)
    assert summary["goals"]["sent"] == sent > 20


def test_cleaning_grid_resume_continues_on_the_net_path(grid, tmp_path):
    """A run cut mid-way (a torn last line) and resumed ends normally; the whole log replays."""
    net_path, _ = grid
    log = tmp_path / "full.jsonl"
    _execute(net_path, GRID_RULES, GRID_CFG, log, "--max-time", "60", "--seed", "3")
    lines = log.read_bytes().split(b"\n")
    cut = len(lines) // 2
    part = tmp_path / "part.jsonl"
    part.write_bytes(b"\n".join(lines[:cut]) + b"\n" + lines[cut][: len(lines[cut]) // 2])
    r = invoke("execute", net_path, "-p", GRID_RULES, "-c", GRID_CFG, "--backend", "sim", "--time-scale", "0",
               "--resume", part, "--max-time", "120")
    assert r.exit_code == 0, r.output
    rl = read_log(str(part))
    kinds = [e["event"] for e in rl.events]
    at = kinds.index("resume")
    assert at == cut and kinds[-1] == "end" and rl.events[-1]["reason"] == "max_time"
    assert rl.events[-1]["time"] == 120.0 and rl.events[at]["time"] == rl.events[at - 1]["time"]
    assert [e["seq"] for e in rl.events] == list(range(len(rl.events)))
    replay(net_path, rl.events)
    assert sum(e["event"] == "fired" for e in rl.events[at:]) > 20
