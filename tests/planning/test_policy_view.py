"""`policy show --by-robot`: the robot-terms counts equal a brute-force count over the policy's
decision markings, made from the net's arcs as plain data (not from the view's sparse algebra)."""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gspnr_cli import load_net, solve
from gspnr_cli.cli import app
from gspnr_cli.planning.mdp import CODE_NAMES
from gspnr_cli.planning.policy_view import has_robots, robot_view

ROOT = Path(__file__).resolve().parents[2]


def _brute(policy, net):
    """Per decision state, the chosen transition's robot input places, counted one by one."""
    plain = net.canonical()
    robot = {p["name"]: p["class"] for p in plain["places"] if p["role"] == "robot"}
    inputs: dict[str, list[str]] = {}
    for a in plain["arcs"]:
        if a["direction"] == "in" and a["place"] in robot:
            inputs.setdefault(a["transition"], []).append(a["place"])
    pairs, of, present, team = Counter(), Counter(), Counter(), Counter()
    decisions = [s for s in range(policy.n_states) if policy.n_choices[s] > 1]
    for s in decisions:
        for i in policy.markings[s].nonzero()[0]:
            present[net.places[i]] += 1
        a = int(policy.action[s])
        if a < 0:
            team[f"({CODE_NAMES[a]})"] += 1
            continue
        name = net.transitions[a]
        if name not in inputs:
            team[name] += 1
        for p in inputs.get(name, []):
            pairs[(p, name)] += 1
            of[p] += 1
    return decisions, pairs, of, present, team


@pytest.mark.parametrize("model", ["cleaning_rooms", "inspection_team", "navigation", "solar_farm"])
def test_counts_match_brute_force(model):
    net = load_net(str(ROOT / "models" / f"{model}.yaml"))
    policy = solve(net).policy
    assert has_robots(net)
    view = robot_view(policy, net)
    decisions, pairs, of, present, team = _brute(policy, net)
    assert view.decision_states == len(decisions) > 0
    assert {(r.place, r.action): r.markings for r in view.rows} == dict(pairs)
    for r in view.rows:
        assert r.of == of[r.place] and r.present == present[r.place]
        assert r.robot_class == net.place_class[net.place_index[r.place]]
    assert view.team == dict(team)
    # every decision marking is counted once per robot place its action takes from, or for the team
    assert sum(pairs.values()) + sum(team.values()) >= len(decisions)


def test_solar_farm_situations_name_node_and_battery():
    """A location place ``<node>_Inspector<battery>`` reads 'inspector at <node>, battery <b>'; a
    cooperative action counts for both classes."""
    net = load_net(str(ROOT / "models" / "solar_farm.yaml"))
    view = robot_view(solve(net).policy, net)
    seen = set()
    for r in view.rows:
        m = re.fullmatch(r"(Center|P\d)_Inspector(High|Low)", r.place)
        if m:
            assert r.situation == f"inspector at {m.group(1)}, battery {m.group(2)}"
            assert (r.node, r.bindings) == (m.group(1), {"battery": m.group(2)})
            seen.add(r.place)
        m = re.fullmatch(r"(Center|P\d)_Charger", r.place)
        if m:
            assert r.situation == f"charger at {m.group(1)}"
    assert "P1_InspectorLow" in seen
    recharge = {r.robot_class for r in view.rows if r.action == "Recharge_P1"}
    assert recharge <= {"inspector", "charger"} and len(recharge) in (0, 2)


def test_cli_by_robot_json_and_hand_written_fallback(tmp_path):
    runner = CliRunner()
    pol = tmp_path / "p.npz"
    model = str(ROOT / "models" / "cleaning_rooms.yaml")
    assert runner.invoke(app, ["solve", model, "-o", str(pol)]).exit_code == 0
    r = runner.invoke(app, ["policy", "show", str(pol), "--by-robot", "--net", model, "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    net = load_net(model)
    from gspnr_cli.planning.policy_file import load as load_policy

    _, pairs, _, _, _ = _brute(load_policy(str(pol)), net)
    assert {(x["place"], x["action"]): x["markings"] for x in data["rows"]} == dict(pairs)
    assert all(x["situation"] == f"robot at {x['node']}" for x in data["rows"])
    r = runner.invoke(app, ["policy", "show", str(pol), "--by-robot", "--net", model])
    assert r.exit_code == 0 and "robot at L1" in r.stdout and "Vacuum_L1" in r.stdout
    # without the net: refused in one line
    r = runner.invoke(app, ["policy", "show", str(pol), "--by-robot"])
    assert r.exit_code == 2 and "--by-robot needs --net" in r.stderr
    # a hand-written net has no robots: one note, then the markings view
    manual = str(ROOT / "models" / "navigation_manual.yaml")
    assert not has_robots(load_net(manual))
    pol2 = tmp_path / "m.npz"
    assert runner.invoke(app, ["solve", manual, "-o", str(pol2)]).exit_code == 0
    r = runner.invoke(app, ["policy", "show", str(pol2), "--by-robot", "--net", manual])
    assert r.exit_code == 0
    notes = [x for x in r.stderr.splitlines() if not x.startswith("note: compiled")]  # a cold numba cache
    assert len(notes) == 1 and "not composed from a mission" in notes[0]
    assert "marking" in r.stdout and "L1=2" in r.stdout
