"""`gspnr info`: the summary, grouped rewards in the table, and the modelling warnings."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gspnr_cli.model.analysis import reward_groups, summary, warnings
from gspnr_cli.cli import app
from gspnr_cli.io import load_net
from gspnr_cli.model.net import ArcDef, PlaceDef, TransitionDef, build_net

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()

SUMMARY_KEYS = {"name", "net_id", "places", "robot_places", "resource_places", "transitions",
                "transitions_by_kind", "arcs", "classes", "resources", "initial_marking", "rewards",
                "immediate_priorities", "warnings"}


def flat(text: str) -> str:
    """The table's text without box drawing and line wrapping."""
    return " ".join(re.sub(r"[│┃┌┐└┘─━┬┴┼├┤]", " ", text).split())


def net_of(places, transitions, arcs):
    return build_net([PlaceDef(*p) for p in places], [TransitionDef(*t) for t in transitions],
                     [ArcDef(*a) for a in arcs])


# --- rewards -----------------------------------------------------------------------------------

def test_reward_groups_by_target_value_and_per_token():
    rewards = [{"place": "A", "value": -1.0, "per_token": True},
               {"place": "B", "value": -1.0, "per_token": True},
               {"place": "C", "value": -1.0, "per_token": False},
               {"place": "D", "value": 2.0, "per_token": True},
               {"transition": "T1", "value": -1.0},
               {"transition": "T2", "value": -1.0}]
    assert reward_groups(rewards) == [
        {"target": "place", "value": -1.0, "per_token": True, "names": ["A", "B"]},
        {"target": "place", "value": -1.0, "per_token": False, "names": ["C"]},
        {"target": "place", "value": 2.0, "per_token": True, "names": ["D"]},
        {"target": "transition", "value": -1.0, "names": ["T1", "T2"]},
    ]
    assert reward_groups([]) == []


def test_solar_farm_table_groups_rewards(root):
    net = load_net(str(root / "models/solar_farm.yaml"))
    per_token = sorted(n for n, v in zip(net.places, net.place_reward_per_token) if v == -1)
    inspected = sorted(n for n, v in zip(net.transitions, net.transition_reward) if v == 200)
    assert len(per_token) > 20 and len(inspected) == 8

    r = runner.invoke(app, ["info", str(root / "models/solar_farm.yaml")])
    assert r.exit_code == 0, r.output
    text = flat(r.stdout)
    assert (f"{len(per_token)} places, -1 per time unit per token: "
            f"{per_token[0]}, {per_token[1]}, {per_token[2]}, … (+{len(per_token) - 3} more)") in text
    assert (f"8 transitions, 200 per firing: {inspected[0]}, {inspected[1]}, {inspected[2]}, "
            f"… (+5 more)") in text
    assert per_token[-1] not in text and inspected[-1] not in text
    assert text.count("per time unit") == 1  # one row per group, not per element
    # the JSON keeps every rewarded element, one by one
    s = json.loads(runner.invoke(app, ["info", str(root / "models/solar_farm.yaml"), "--json"]).stdout)
    assert sorted(x["place"] for x in s["rewards"] if "place" in x) == per_token
    assert sorted(x["transition"] for x in s["rewards"] if "transition" in x) == inspected


def test_single_and_small_groups_are_listed_in_full(root):
    text = flat(runner.invoke(app, ["info", str(root / "models/navigation.yaml")]).stdout)
    assert "place NavigatingL1-L3: 1 per time unit while marked" in text
    assert "transition GoL1-L3: 5 per firing" in text
    text = flat(runner.invoke(app, ["info", str(root / "models/cleaning.yaml")]).stdout)
    # four places: all listed (no "… (+1 more)")
    assert ("4 places, -0.1 per time unit per token: NavigatingL1-L2, NavigatingL1-L3, "
            "NavigatingL2-L1, NavigatingL3-L1") in text
    assert "3 transitions, 10 per firing: FinishedVacuum_L1, FinishedVacuum_L2, FinishedVacuum_L3" in text
    assert "more" not in text


def test_info_table_counts(root):
    text = flat(runner.invoke(app, ["info", str(root / "models/solar_farm.yaml")]).stdout)
    assert "places 82 (77 robot, 5 resource)" in text
    assert "transitions 110 (52 action, 16 random, 42 timed)" in text
    assert "class inspector 2 robot(s)" in text and "class charger 1 robot(s)" in text
    assert "priorities 1, 2, 3 (immediate)" in text


# --- JSON --------------------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["navigation", "cleaning", "solar_farm", "navigation_manual"])
def test_info_json_is_complete_and_stable(root, model):
    path = str(root / f"models/{model}.yaml")
    r1 = runner.invoke(app, ["info", path, "--json"])
    r2 = runner.invoke(app, ["info", path, "--json"])
    assert r1.exit_code == 0 and r1.stdout == r2.stdout
    s = json.loads(r1.stdout)
    assert set(s) == SUMMARY_KEYS
    net = load_net(path)
    assert s["net_id"] == net.net_id and s["places"] == net.n_places
    canon = net.canonical()["rewards"]
    assert len(s["rewards"]) == len(canon["places"]) + len(canon["transitions"])
    assert s == summary(net)
    assert r1.stdout == json.dumps(s, indent=2, sort_keys=True) + "\n"


# --- warnings ----------------------------------------------------------------------------------

CLASSES = [("A1", 1, "robot", "a"), ("A2", 0, "robot", "a"), ("B1", 0, "robot", "b"),
           ("B2", 0, "robot", "b"), ("r.K", 1, "resource", None)]


def test_balanced_nets_have_no_warnings(root):
    for m in ("navigation", "cleaning", "solar_farm", "navigation_manual"):
        assert warnings(load_net(str(root / f"models/{m}.yaml"))) == [], m
    # a cooperative transition (one robot of each class in, one of each out) is balanced
    net = net_of(CLASSES, [("Meet", "action"), ("Part", "timed", 1.0)],
                 [("A1", "Meet", "in"), ("B1", "Meet", "in"), ("A2", "Meet", "out"), ("B2", "Meet", "out"),
                  ("A2", "Part", "in"), ("B2", "Part", "in"), ("A1", "Part", "out"), ("B1", "Part", "out")])
    assert warnings(net) == []


def test_a_robot_changing_class_is_reported():
    net = net_of(CLASSES, [("Morph", "action"), ("Back", "timed", 1.0)],
                 [("A1", "Morph", "in"), ("B1", "Morph", "out"), ("B1", "Back", "in"), ("A1", "Back", "out"),
                  ("A2", "Back", "in"), ("B2", "Back", "in"), ("A2", "Back", "out"), ("B2", "Back", "out"),
                  ("r.K", "Back", "in"), ("r.K", "Back", "out")])
    ws = warnings(net)
    assert len(ws) == 2
    assert ("transition 'Morph' turns 1 robot token of class 'a' into 1 robot token of class 'b'" in ws[1])
    assert ("transition 'Back' turns 1 robot token of class 'b' into 1 robot token of class 'a'" in ws[0])


def test_creating_and_destroying_robots_is_reported():
    net = net_of(CLASSES, [("Spawn", "action"), ("Kill", "timed", 1.0), ("Loop", "action")],
                 [("r.K", "Spawn", "in"), ("A2", "Spawn", "out"),
                  ("A2", "Kill", "in", 2), ("r.K", "Kill", "out"),
                  ("A1", "Loop", "in"), ("A1", "Loop", "out"), ("B1", "Loop", "in"), ("B1", "Loop", "out"),
                  ("B2", "Loop", "in"), ("B2", "Loop", "out")])
    assert warnings(net) == [
        "transition 'Kill' destroys 2 robot tokens of class 'a': class 'a' is not conserved",
        "transition 'Spawn' creates 1 robot token of class 'a': class 'a' is not conserved",
    ]


def test_a_robot_place_nothing_leaves_is_reported():
    net = net_of([("Home", 1), ("Dead", 0), ("r.Flag", 0, "resource", None)],
                 [("Crash", "action"), ("Flag", "action")],
                 [("Home", "Crash", "in"), ("Dead", "Crash", "out"),
                  ("Home", "Flag", "in"), ("Home", "Flag", "out"), ("r.Flag", "Flag", "out")])
    # r.Flag is a resource: nothing needs to leave it
    assert warnings(net) == ["robot place 'Dead' has no output transition: a robot there is stuck"]


NOT_CONSERVED = """\
kind: net
name: leaky
places:
  - {name: A1, tokens: 1, class: a}
  - {name: B1, class: b}
  - {name: Stuck, class: b}
transitions:
  - {name: Morph, kind: action, in: [A1], out: [B1]}
  - {name: Jam, kind: action, in: [B1], out: [Stuck]}
rewards: [{transition: Jam, value: 1}]
"""


def test_warnings_go_to_stderr(tmp_path):
    f = tmp_path / "leaky.yaml"
    f.write_text(NOT_CONSERVED, encoding="utf-8")
    expected = [f"warning: {f}: transition 'Morph' turns 1 robot token of class 'a' into 1 robot token of "
                "class 'b': a robot cannot change class (classes are not conserved)",
                f"warning: {f}: robot place 'Stuck' has no output transition: a robot there is stuck"]
    r = runner.invoke(app, ["info", str(f)])
    assert r.exit_code == 0  # warnings are not errors
    assert r.stderr.splitlines() == expected
    assert "warning" not in r.stdout
    r = runner.invoke(app, ["info", str(f), "--json"])
    assert r.exit_code == 0 and r.stderr.splitlines() == expected
    assert json.loads(r.stdout)["warnings"] == [w.removeprefix(f"warning: {f}: ") for w in expected]
    # the same lines as validate prints for the file
    v = runner.invoke(app, ["validate", str(f)])
    assert [ln for ln in v.stderr.splitlines() if ln.startswith("warning: ")] == expected


def test_clean_net_prints_nothing_on_stderr(root):
    r = runner.invoke(app, ["info", str(root / "models/solar_farm.yaml")])
    assert r.exit_code == 0 and r.stderr == ""
