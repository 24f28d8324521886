"""Composition tests against figures counted by hand from the YAML files.

Each expected number below is derived in a comment from the mission/map text, not copied
from the program's output.
"""

from __future__ import annotations

import hashlib
import json
import random
import subprocess
import textwrap
from pathlib import Path

import pytest

from gspnr_cli import __version__
from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net, netjson
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, RESOURCE, ROBOT, TIMED, Net

from conftest import ROOT, invoke, run_gspnr



# --- helpers ------------------------------------------------------------------------------

def _write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
    return str(path)


def _kinds(net: Net) -> dict[str, int]:
    return {k: int((net.kind == v).sum()) for k, v in (("action", ACTION), ("random", RANDOM), ("timed", TIMED))}


def _arcs(net: Net) -> set[tuple[str, str, str, int]]:
    return {(a.place, a.transition, a.direction, a.weight) for a in net.arcs()}


def _rates(net: Net) -> dict[str, float]:
    return {t: r for t, r, k in zip(net.transitions, net.rate.tolist(), net.kind.tolist()) if k == TIMED}


def _marking(net: Net) -> dict[str, int]:
    return {p: v for p, v in zip(net.places, net.initial.tolist()) if v}


def _nonzero(names, values) -> dict[str, float]:
    return {n: v for n, v in zip(names, values.tolist()) if v != 0}


def _gspnr(*args: str, stdin: bytes | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return run_gspnr(*args, input=stdin, cwd=cwd, text=False)  # bytes: artifacts piped byte for byte


def _navigation_arcs(a: str, b: str) -> set[tuple[str, str, str, int]]:
    """The 4 arcs of one navigation edge instance a->b (Go: a -> Navigating; Arrived: -> b)."""
    nav = f"Navigating{a}-{b}"
    return {(a, f"Go{a}-{b}", "in", 1), (nav, f"Go{a}-{b}", "out", 1),
            (nav, f"Arrived{a}-{b}", "in", 1), (b, f"Arrived{a}-{b}", "out", 1)}


# --- models/cleaning.yaml over maps/three_rooms.yaml --------------------------------------------

@pytest.fixture(scope="module")
def cleaning() -> Net:
    return load_net(str(ROOT / "models/cleaning.yaml"), str(ROOT / "maps/three_rooms.yaml"))


def test_cleaning_places(cleaning):
    # map: nodes L1, L2, L3; edges L1<->L2, L1<->L3 two-way -> 4 directed edges.
    # navigation (per edge): <from>, <to> (the 3 nodes) + Navigating<from>-<to> (4)
    # vacuum (per node): Vacuuming_<node> (3); mop (per node): Mopping_<node> (3)
    # 3 + 4 + 3 + 3 = 13 places, all robot places of the single class 'robot'
    assert cleaning.places == ("L1", "L2", "L3", "Mopping_L1", "Mopping_L2", "Mopping_L3",
                               "NavigatingL1-L2", "NavigatingL1-L3", "NavigatingL2-L1", "NavigatingL3-L1",
                               "Vacuuming_L1", "Vacuuming_L2", "Vacuuming_L3")
    assert (cleaning.role == ROBOT).all()
    assert set(cleaning.place_class) == {"robot"}
    assert list(cleaning.robot_classes) == ["robot"]


def test_cleaning_transitions(cleaning):
    # per directed edge: Go (action) + Arrived (timed) -> 4 + 4
    # per node: Vacuum_, Mop_ (action) + FinishedVacuum_, FinishedMop_ (timed) -> 3 + 3 each
    # action: 4 + 3 + 3 = 10; timed: 4 + 3 + 3 = 10; random: 0
    assert _kinds(cleaning) == {"action": 10, "random": 0, "timed": 10}
    edges = ["L1-L2", "L1-L3", "L2-L1", "L3-L1"]
    nodes = ["L1", "L2", "L3"]
    expected = ({f"Go{e}" for e in edges} | {f"Arrived{e}" for e in edges}
                | {f"{x}_{n}" for x in ("Vacuum", "Mop", "FinishedVacuum", "FinishedMop") for n in nodes})
    assert set(cleaning.transitions) == expected and len(cleaning.transitions) == 20
    kind = dict(zip(cleaning.transitions, cleaning.kind.tolist()))
    assert all(kind[f"Go{e}"] == ACTION and kind[f"Arrived{e}"] == TIMED for e in edges)
    assert all(kind[f"Vacuum_{n}"] == ACTION and kind[f"FinishedMop_{n}"] == TIMED for n in nodes)
    # immediate transitions default to priority 1; timed ones carry infinite servers
    assert set(cleaning.priority[cleaning.kind != TIMED].tolist()) == {1}
    assert set(cleaning.servers[cleaning.kind == TIMED].tolist()) == {INFINITE}


def test_cleaning_arcs(cleaning):
    # every transition has one input and one output arc of weight 1: 20 in + 20 out
    expected: set = set()
    for a, b in (("L1", "L2"), ("L2", "L1"), ("L1", "L3"), ("L3", "L1")):
        expected |= _navigation_arcs(a, b)
    for n in ("L1", "L2", "L3"):
        expected |= {(n, f"Vacuum_{n}", "in", 1), (f"Vacuuming_{n}", f"Vacuum_{n}", "out", 1),
                     (f"Vacuuming_{n}", f"FinishedVacuum_{n}", "in", 1), (n, f"FinishedVacuum_{n}", "out", 1),
                     (n, f"Mop_{n}", "in", 1), (f"Mopping_{n}", f"Mop_{n}", "out", 1),
                     (f"Mopping_{n}", f"FinishedMop_{n}", "in", 1), (n, f"FinishedMop_{n}", "out", 1)}
    assert len(expected) == 40
    assert _arcs(cleaning) == expected
    assert (cleaning.pre.nnz, cleaning.post.nnz, cleaning.inhibit.nnz) == (20, 20, 0)


def test_cleaning_marking_rates_rewards(cleaning):
    # robots: {at: L1, count: 2}
    assert _marking(cleaning) == {"L1": 2}
    # L1<->L2 duration 10 -> rate 0.1; L1<->L3 duration 20 -> 0.05; vacuum mean 30, mop mean 45
    rates = _rates(cleaning)
    assert rates == {"ArrivedL1-L2": 0.1, "ArrivedL2-L1": 0.1, "ArrivedL1-L3": 0.05, "ArrivedL3-L1": 0.05,
                     **{f"FinishedVacuum_{n}": 1 / 30 for n in ("L1", "L2", "L3")},
                     **{f"FinishedMop_{n}": 1 / 45 for n in ("L1", "L2", "L3")}}
    # FinishedVacuum_* +10 (3 transitions), FinishedMop_* +15 (3), Navigating* -0.1 per token (4 places)
    assert _nonzero(cleaning.transitions, cleaning.transition_reward) == {
        **{f"FinishedVacuum_{n}": 10.0 for n in ("L1", "L2", "L3")},
        **{f"FinishedMop_{n}": 15.0 for n in ("L1", "L2", "L3")}}
    assert _nonzero(cleaning.places, cleaning.place_reward_per_token) == {
        f"Navigating{e}": -0.1 for e in ("L1-L2", "L1-L3", "L2-L1", "L3-L1")}
    assert _nonzero(cleaning.places, cleaning.place_reward) == {}


def test_cleaning_own_map_equals_explicit_map(cleaning):
    # the mission's `map: ../maps/three_rooms.yaml` is the same map as --map
    assert load_net(str(ROOT / "models/cleaning.yaml")).net_id == cleaning.net_id


# --- models/solar_farm.yaml over maps/solar_farm.yaml ---------------------------------------------

NODES = ["Center", "P1", "P2", "P3", "P4"]
PANELS = ["P1", "P2", "P3", "P4"]
EDGES = [(a, b) for p in PANELS for a, b in (("Center", p), (p, "Center"))]  # 4 two-way -> 8 directed
LEVELS = ["High", "Low"]


@pytest.fixture(scope="module")
def solar() -> Net:
    return load_net(str(ROOT / "models/solar_farm.yaml"))


def test_solar_places_by_class(solar):
    cls = dict(zip(solar.places, solar.place_class))
    role = dict(zip(solar.places, solar.role.tolist()))
    # inspector places:
    #   <node>_Inspector<battery>: 5 nodes x 2 levels = 10
    #   InspectorNav_<from>_<to>_<battery>: 8 edges x 2 = 16
    #   BatteryCheck_<node>_<battery>: 5 x 2 = 10
    #   Inspecting_<node>_<battery>: 4 panels x 2 = 8
    #   Recharging_<node>_InspectorLow: 5, WaitingCharge_<node>_Low: 5
    #   -> 10 + 16 + 10 + 8 + 5 + 5 = 54
    inspector = ({f"{n}_Inspector{b}" for n in NODES for b in LEVELS}
                 | {f"InspectorNav_{a}_{c}_{b}" for a, c in EDGES for b in LEVELS}
                 | {f"BatteryCheck_{n}_{b}" for n in NODES for b in LEVELS}
                 | {f"Inspecting_{p}_{b}" for p in PANELS for b in LEVELS}
                 | {f"Recharging_{n}_InspectorLow" for n in NODES}
                 | {f"WaitingCharge_{n}_Low" for n in NODES})
    # charger places: <node>_Charger 5 + ChargerNav_<from>_<to> 8 + Recharging_<node>_Charger 5
    #   + ChargerIdle_<node> 5 = 23
    charger = ({f"{n}_Charger" for n in NODES} | {f"ChargerNav_{a}_{c}" for a, c in EDGES}
               | {f"Recharging_{n}_Charger" for n in NODES} | {f"ChargerIdle_{n}" for n in NODES})
    # resources: r.Required_<panel> (4) + r.Inspected (1) = 5
    resources = {f"r.Required_{p}" for p in PANELS} | {"r.Inspected"}
    assert (len(inspector), len(charger), len(resources)) == (54, 23, 5)
    assert solar.n_places == 82
    assert {p for p in solar.places if role[p] == ROBOT and cls[p] == "inspector"} == inspector
    assert {p for p in solar.places if role[p] == ROBOT and cls[p] == "charger"} == charger
    assert {p for p in solar.places if role[p] == RESOURCE} == resources
    assert all(cls[p] == "" for p in resources)
    assert list(solar.robot_classes) == ["charger", "inspector"]


def test_solar_transitions_by_kind(solar):
    kind = dict(zip(solar.transitions, solar.kind.tolist()))
    # action: InspectorGo 8 edges x 2 = 16, Inspect 4 x 2 = 8, ChargerGo 8, and per node (5):
    #   Recharge, RechargeIdle, CallCharger, ChargerRest -> 16 + 8 + 8 + 20 = 52
    action = ({f"InspectorGo_{a}_{c}_{b}" for a, c in EDGES for b in LEVELS}
              | {f"Inspect_{p}_{b}" for p in PANELS for b in LEVELS}
              | {f"ChargerGo_{a}_{c}" for a, c in EDGES}
              | {f"{t}_{n}" for t in ("Recharge", "RechargeIdle", "CallCharger", "ChargerRest") for n in NODES})
    # random: BatteryKeep 5 x 2 = 10, BatteryDrop only for High (Low+1 is past the end) 5,
    #         InspectedAll once (its 8 instances are identical and merge) -> 16
    rnd = ({f"BatteryKeep_{n}_{b}" for n in NODES for b in LEVELS}
           | {f"BatteryDrop_{n}_High" for n in NODES} | {"InspectedAll"})
    # timed: InspectorArrived 16, FinishedInspect 8, ChargerArrived 8, FinishedRecharge 5,
    #   ChargerIdleEnd 5 -> 42
    timed = ({f"InspectorArrived_{a}_{c}_{b}" for a, c in EDGES for b in LEVELS}
             | {f"FinishedInspect_{p}_{b}" for p in PANELS for b in LEVELS}
             | {f"ChargerArrived_{a}_{c}" for a, c in EDGES} | {f"FinishedRecharge_{n}" for n in NODES}
             | {f"ChargerIdleEnd_{n}" for n in NODES})
    assert (len(action), len(rnd), len(timed)) == (52, 16, 42)
    assert _kinds(solar) == {"action": 52, "random": 16, "timed": 42}
    assert {t for t, k in kind.items() if k == ACTION} == action
    assert {t for t, k in kind.items() if k == RANDOM} == rnd
    assert {t for t, k in kind.items() if k == TIMED} == timed


def test_solar_set_index_past_the_end_is_left_out(solar):
    for n in NODES:
        assert f"BatteryDrop_{n}_High" in solar.transition_index
        assert f"BatteryDrop_{n}_Low" not in solar.transition_index
        # BatteryDrop_<node>_High: BatteryCheck_<node>_High -> <node>_Inspector<High+1> = ..._InspectorLow
        t = solar.transition_index[f"BatteryDrop_{n}_High"]
        assert solar.pre[t].toarray().ravel().tolist() == \
            [1 if p == f"BatteryCheck_{n}_High" else 0 for p in solar.places]
        assert solar.post[t].toarray().ravel().tolist() == \
            [1 if p == f"{n}_InspectorLow" else 0 for p in solar.places]
    # no place <node>_Inspector<Low+1> either (the template's third place for Low is left out)
    assert not any(p.endswith("_Inspector") for p in solar.places)


def test_solar_arcs(solar):
    # input arcs: InspectorGo 16 + InspectorArrived 16 + BatteryKeep 10 + BatteryDrop 5
    #   + Inspect 2 x 8 + FinishedInspect 8 + InspectedAll 1 + ChargerGo 8 + ChargerArrived 8
    #   + Recharge 2 x 5 + FinishedRecharge 2 x 5 = 108
    #   + per node (5): CallCharger 1, ChargerRest 1, ChargerIdleEnd 1, RechargeIdle 2 -> + 25 = 133
    # output arcs: 16 + 16 + 10 + 5 + Inspect 8 + FinishedInspect 2 x 8 + InspectedAll 4
    #   + 8 + 8 + 10 + 10 = 111, + per node: 1 + 1 + 1 + 2 -> + 25 = 136
    assert (solar.pre.nnz, solar.post.nnz, solar.inhibit.nnz) == (133, 136, 0)
    arcs = _arcs(solar)
    assert len(arcs) == 269
    # InspectedAll: input weight 4 from r.Inspected (the mission's net: section), one output arc
    # to each panel's r.Required_<panel> (one per panel instance of the inspection template)
    assert {a for a in arcs if a[1] == "InspectedAll"} == \
        {("r.Inspected", "InspectedAll", "in", 4)} | {(f"r.Required_{p}", "InspectedAll", "out", 1) for p in PANELS}
    # a cooperative recharge takes a Low inspector waiting for the charger, and the charger
    assert {a for a in arcs if a[1] == "Recharge_P2"} == {
        ("WaitingCharge_P2_Low", "Recharge_P2", "in", 1), ("P2_Charger", "Recharge_P2", "in", 1),
        ("Recharging_P2_InspectorLow", "Recharge_P2", "out", 1), ("Recharging_P2_Charger", "Recharge_P2", "out", 1)}
    # inspecting needs the panel's Required token; finishing goes to the battery check
    assert {a for a in arcs if a[1] == "FinishedInspect_P3_Low"} == {
        ("Inspecting_P3_Low", "FinishedInspect_P3_Low", "in", 1),
        ("BatteryCheck_P3_Low", "FinishedInspect_P3_Low", "out", 1),
        ("r.Inspected", "FinishedInspect_P3_Low", "out", 1)}
    assert ("r.Required_P3", "Inspect_P3_High", "in", 1) in arcs
    assert ("BatteryCheck_P1_High", "InspectorArrived_Center_P1_High", "out", 1) in arcs


def test_solar_marking_rates_weights(solar):
    # 2 inspectors with battery High at Center; 1 charger at Center; each r.Required_<panel> 1
    assert _marking(solar) == {"Center_InspectorHigh": 2, "Center_Charger": 1,
                               **{f"r.Required_{p}": 1 for p in PANELS}}
    rates = _rates(solar)
    durations = {"P1": 11, "P2": 17, "P3": 23, "P4": 29}
    for p, d in durations.items():
        for b in LEVELS:
            assert rates[f"InspectorArrived_Center_{p}_{b}"] == 1 / d
            assert rates[f"InspectorArrived_{p}_Center_{b}"] == 1 / d
            assert rates[f"FinishedInspect_{p}_{b}"] == 1 / 90
        assert rates[f"ChargerArrived_{p}_Center"] == 1 / d
    assert all(rates[f"FinishedRecharge_{n}"] == 1 / 180 for n in NODES)
    servers = dict(zip(solar.transitions, solar.servers.tolist()))
    assert all(servers[f"FinishedRecharge_{n}"] == 1 for n in NODES)
    assert servers["FinishedInspect_P1_High"] == INFINITE
    weight = dict(zip(solar.transitions, solar.weight.tolist()))
    priority = dict(zip(solar.transitions, solar.priority.tolist()))
    assert weight["BatteryKeep_P1_High"] == 3.0 and weight["BatteryDrop_P1_High"] == 1.0
    assert priority["BatteryKeep_P1_Low"] == 2 and priority["InspectedAll"] == 3
    assert weight["InspectedAll"] == 1.0  # default weight of a random transition
    assert priority["Inspect_P1_High"] == 1


def test_solar_rewards(solar):
    # +200 on FinishedInspect_* (4 panels x 2 levels)
    assert _nonzero(solar.transitions, solar.transition_reward) == {
        f"FinishedInspect_{p}_{b}": 200.0 for p in PANELS for b in LEVELS}
    # -1 per token on every place whose name contains 'Low':
    #   <node>_InspectorLow 5, InspectorNav_*_Low 8, BatteryCheck_*_Low 5, Inspecting_*_Low 4,
    #   Recharging_*_InspectorLow 5, WaitingCharge_*_Low 5 -> 32
    low = ({f"{n}_InspectorLow" for n in NODES} | {f"InspectorNav_{a}_{c}_Low" for a, c in EDGES}
           | {f"BatteryCheck_{n}_Low" for n in NODES} | {f"Inspecting_{p}_Low" for p in PANELS}
           | {f"Recharging_{n}_InspectorLow" for n in NODES} | {f"WaitingCharge_{n}_Low" for n in NODES})
    assert len(low) == 32
    assert _nonzero(solar.places, solar.place_reward_per_token) == {p: -1.0 for p in low}
    assert _nonzero(solar.places, solar.place_reward) == {}


# --- template features on small inline fixtures ---------------------------------------------

LINE_MAP = """
    kind: map
    nodes:
      - {name: A, tags: [dock]}
      - {name: B, tags: [dock, room]}
      - {name: C, tags: [room]}
    edges:
      - {from: A, to: B, duration: 4, two_way: true}
      - {from: B, to: C, duration: 5}
"""


def _nav(f: str, t: str) -> str:
    """A navigation edge template entry (under ``templates:``) with the given placeholders."""
    return (f'  nav:\n'
            f'    per: edge\n'
            f'    places: ["{f}", "Nav{f}_{t}", "{t}"]\n'
            f'    transitions:\n'
            f'      - {{name: "Go{f}_{t}", kind: action, in: ["{f}"], out: ["Nav{f}_{t}"]}}\n'
            f'      - {{name: "At{f}_{t}", kind: timed, in: ["Nav{f}_{t}"], out: ["{t}"]}}\n')


def _mission(tmp_path: Path, name: str, body: str, map_file: str | None = "map.yaml") -> str:
    header = "kind: mission\n" + (f"map: {map_file}\n" if map_file else "")
    return _write(tmp_path, name, header + textwrap.dedent(body).lstrip())


@pytest.fixture
def line_map(tmp_path) -> str:
    return _write(tmp_path, "map.yaml", LINE_MAP)


def test_numbered_placeholders_equal_named_ones_on_figure1(tmp_path):
    # models/navigation.yaml with <from>/<to> written as the paper's <1>/<2>
    text = (ROOT / "models/navigation.yaml").read_text(encoding="utf-8")
    assert "<from>" in text and "<to>" in text
    numbered = text.replace("<from>", "<1>").replace("<to>", "<2>").replace(
        "../maps/three_locations.yaml", str(ROOT / "maps/three_locations.yaml"))
    path = _write(tmp_path, "numbered.yaml", numbered)
    assert load_net(path).net_id == load_net(str(ROOT / "models/navigation.yaml")).net_id


def test_numbered_placeholders_edge_and_node(tmp_path, line_map):
    def body(f: str, t: str, n: str) -> str:
        return ("templates:\n" + _nav(f, t) +
                "  work:\n"
                "    per: node\n"
                f'    places: ["{n}", "Working_{n}"]\n'
                "    transitions:\n"
                f'      - {{name: "Work_{n}", kind: action, in: ["{n}"], out: ["Working_{n}"]}}\n'
                f'      - {{name: "Done_{n}", kind: timed, mean: 2, in: ["Working_{n}"], out: ["{n}"]}}\n'
                "apply:\n"
                "  - {template: nav, edges: all}\n"
                "  - {template: work, nodes: all}\n"
                "robots: [{at: A}]\n")

    named = body("<from>", "<to>", "<node>")
    numbered = body("<1>", "<2>", "<1>")
    assert "<1>" in numbered and "<node>" not in numbered and "<from>" not in numbered
    a = load_net(_mission(tmp_path, "named.yaml", named))
    b = load_net(_mission(tmp_path, "numbered.yaml", numbered))
    assert a.net_id == b.net_id
    # edges A->B, B->A, B->C: 3 Go, 3 At; nodes A, B, C: 3 Work, 3 Done
    assert _kinds(a) == {"action": 6, "random": 0, "timed": 6}
    assert "GoA_B" in a.transition_index and "GoC_B" not in a.transition_index
    assert _rates(a)["AtB_C"] == 1 / 5 and _rates(a)["Done_C"] == 0.5


def test_per_once_template(tmp_path, line_map):
    path = _mission(tmp_path, "once.yaml", """
        templates:
          work:
            per: node
            places: ["<node>", "Working_<node>", "r.Done"]
            transitions:
              - {name: "Work_<node>", kind: action, in: ["<node>"], out: ["Working_<node>"]}
              - {name: "Done_<node>", kind: timed, mean: 3, in: ["Working_<node>"], out: ["<node>", "r.Done"]}
          bookkeeping:           # global elements, instantiated once
            per: once
            places: ["r.Done", {name: r.Rounds, tokens: 0}]
            transitions:
              - {name: NewRound, kind: random, weight: 2, in: {r.Done: 3}, out: [r.Rounds]}
        apply:
          - {template: work, nodes: all}
          - {template: bookkeeping}
        robots: [{at: A}]
    """)
    net = load_net(path)
    # one NewRound, not one per node; its input weight 3 from r.Done
    assert [t for t in net.transitions if "Round" in t] == ["NewRound"]
    assert {a for a in _arcs(net) if a[1] == "NewRound"} == {("r.Done", "NewRound", "in", 3),
                                                             ("r.Rounds", "NewRound", "out", 1)}
    assert dict(zip(net.transitions, net.weight.tolist()))["NewRound"] == 2.0
    assert dict(zip(net.places, net.role.tolist()))["r.Rounds"] == RESOURCE
    # 3 nodes: A, B, C, Working_* 3, r.Done, r.Rounds
    assert net.n_places == 8

    bad = _mission(tmp_path, "once_bad.yaml", """
        templates:
          g:
            per: once
            places: [r.X]
            transitions: [{name: T, kind: action, in: [r.X]}]
        apply:
          - {template: g, nodes: all}
    """)
    with pytest.raises(GspnrError, match="per: once"):
        load_net(bad)


def test_apply_by_tags(tmp_path, line_map):
    body = """
        templates:
          charge:
            per: node
            places: ["<node>", "Charging_<node>"]
            transitions:
              - {name: "Charge_<node>", kind: action, in: ["<node>"], out: ["Charging_<node>"]}
              - {name: "Charged_<node>", kind: timed, rate: 0.5, in: ["Charging_<node>"], out: ["<node>"]}
        apply:
          - {template: charge, tags: [TAGS]}
        robots: [{at: B}]
    """
    dock = load_net(_mission(tmp_path, "dock.yaml", body.replace("TAGS", "dock")))
    # nodes tagged dock: A, B (not C)
    assert [t for t in dock.transitions if t.startswith("Charge_")] == ["Charge_A", "Charge_B"]
    assert "C" not in dock.place_index
    # tags: [room] -> B, C; tags [dock, room] (any of) -> A, B, C
    room = load_net(_mission(tmp_path, "room.yaml", body.replace("TAGS", "room")))
    assert [t for t in room.transitions if t.startswith("Charge_")] == ["Charge_B", "Charge_C"]
    both = load_net(_mission(tmp_path, "both.yaml", body.replace("TAGS", "dock, room")))
    assert [t for t in both.transitions if t.startswith("Charge_")] == ["Charge_A", "Charge_B", "Charge_C"]
    with pytest.raises(GspnrError, match="no map node has tag"):
        load_net(_mission(tmp_path, "none.yaml", body.replace("TAGS", "roof")))


def test_sets_over_with_next_and_previous(tmp_path, line_map):
    path = _mission(tmp_path, "sets.yaml", """
        sets:
          level: [L0, L1, L2]
        classes:
          lift: {location: "<node>_<level>"}
        templates:
          floors:
            per: node
            over: [level]
            places: ["<node>_<level>"]
            transitions:
              - {name: "Up_<node>_<level>", kind: action, in: ["<node>_<level>"], out: ["<node>_<level+1>"]}
              - {name: "Down_<node>_<level>", kind: timed, rate: 2, in: ["<node>_<level>"], out: ["<node>_<level-1>"]}
        apply:
          - {template: floors, tags: [dock]}
        robots: [{class: lift, at: A, state: {level: L1}}]
    """)
    net = load_net(path)
    # nodes A, B x 3 levels = 6 places; Up for L0, L1 (L2+1 is past the end), Down for L1, L2
    assert net.places == ("A_L0", "A_L1", "A_L2", "B_L0", "B_L1", "B_L2")
    assert net.transitions == ("Down_A_L1", "Down_A_L2", "Down_B_L1", "Down_B_L2",
                               "Up_A_L0", "Up_A_L1", "Up_B_L0", "Up_B_L1")
    arcs = _arcs(net)
    assert ("A_L2", "Up_A_L1", "out", 1) in arcs and ("A_L1", "Up_A_L1", "in", 1) in arcs
    assert ("B_L0", "Down_B_L1", "out", 1) in arcs and ("B_L1", "Down_B_L2", "out", 1) in arcs
    assert len(arcs) == 16
    assert _marking(net) == {"A_L1": 1}
    assert set(net.place_class) == {"lift"}


def test_actions_shorthand(tmp_path, line_map):
    path = _mission(tmp_path, "actions.yaml", """
        actions:
          - {name: Scan, mean: 4}
          - {name: Pick, rate: 0.5, nodes: [B]}
          - Wave
        robots: [{at: A, count: 2}]
    """)
    net = load_net(path)
    # NameTopoActions: action A_N: N -> Doing<A>_N; timed Finished<A>_N: Doing<A>_N -> N
    # Scan at A, B, C; Pick at B; Wave (a bare name) at A, B, C -> 7 actions, 7 timed
    assert _kinds(net) == {"action": 7, "random": 0, "timed": 7}
    assert set(net.places) == {"A", "B", "C", "DoingScan_A", "DoingScan_B", "DoingScan_C", "DoingPick_B",
                               "DoingWave_A", "DoingWave_B", "DoingWave_C"}
    assert {a for a in _arcs(net) if a[1] in ("Scan_B", "FinishedScan_B")} == {
        ("B", "Scan_B", "in", 1), ("DoingScan_B", "Scan_B", "out", 1),
        ("DoingScan_B", "FinishedScan_B", "in", 1), ("B", "FinishedScan_B", "out", 1)}
    kind = dict(zip(net.transitions, net.kind.tolist()))
    assert kind["Scan_A"] == ACTION and kind["FinishedScan_A"] == TIMED
    rates = _rates(net)
    # rate from mean 4 -> 0.25; explicit rate 0.5; default mean 1 -> 1.0
    assert rates["FinishedScan_A"] == 0.25 and rates["FinishedScan_C"] == 0.25
    assert rates == {**{f"FinishedScan_{n}": 0.25 for n in "ABC"}, "FinishedPick_B": 0.5,
                     **{f"FinishedWave_{n}": 1.0 for n in "ABC"}}
    assert "Pick_A" not in net.transition_index
    assert _marking(net) == {"A": 2}


def test_actions_use_the_class_location_pattern(tmp_path, line_map):
    path = _mission(tmp_path, "actions_cls.yaml", """
        classes:
          drone: {location: "<node>_Drone"}
        actions:
          - {name: Photo, class: drone, nodes: [A, C]}
        robots: [{class: drone, at: C}]
    """)
    net = load_net(path)
    assert net.places == ("A_Drone", "C_Drone", "DoingPhoto_A", "DoingPhoto_C")
    assert ("C_Drone", "Photo_C", "in", 1) in _arcs(net)
    assert ("C_Drone", "FinishedPhoto_C", "out", 1) in _arcs(net)
    assert set(net.place_class) == {"drone"}
    assert _marking(net) == {"C_Drone": 1}


def test_glob_rewards_add_up(tmp_path):
    # on Figure 1: Go* (4 transitions) +1, *L1-L3 (GoL1-L3, ArrivedL1-L3) +2, exact GoL1-L3 +0.5
    text = (ROOT / "models/navigation_manual.yaml").read_text(encoding="utf-8")
    head = text[: text.index("rewards:")]
    path = _write(tmp_path, "globs.yaml", head + textwrap.dedent("""
        rewards:
          - {transition: "Go*", value: 1}
          - {transition: "*L1-L3", value: 2}
          - {transition: GoL1-L3, value: 0.5}
          - {place: "Navigating*", value: -1, per_token: true}
          - {place: "NavigatingL?-L1", value: -2, per_token: true}
          - {place: "L[23]", value: 3}
    """))
    net = load_net(path)
    assert _nonzero(net.transitions, net.transition_reward) == {
        "GoL1-L3": 3.5, "GoL1-L2": 1.0, "GoL2-L1": 1.0, "GoL3-L1": 1.0, "ArrivedL1-L3": 2.0}
    assert _nonzero(net.places, net.place_reward_per_token) == {
        "NavigatingL1-L2": -1.0, "NavigatingL1-L3": -1.0, "NavigatingL2-L1": -3.0, "NavigatingL3-L1": -3.0}
    # per_token and while-marked rewards are kept apart
    assert _nonzero(net.places, net.place_reward) == {"L2": 3.0, "L3": 3.0}
    # a pattern that matches nothing is an error
    bad = _write(tmp_path, "globs_bad.yaml", head + "rewards:\n  - {transition: 'Fly*', value: 1}\n")
    with pytest.raises(GspnrError, match="matches no transition"):
        load_net(bad)


MERGE = """
    templates:
      a:
        per: node
        places: ["<node>", "Busy_<node>"]
        transitions:
          - {name: "Start_<node>", kind: action, in: ["<node>"], out: ["Busy_<node>"]}
          - {name: "Stop_<node>", kind: timed, rate: 1, in: ["Busy_<node>"], out: ["<node>"]}
      b:
        per: node
        places: ["<node>", "Busy_<node>", "r.Log"]
        transitions:
          - {name: "Start_<node>", kind: action, in: ["<node>"], out: [r.Log]}
          - {name: "Stop_<node>", kind: timed, rate: RATE, in: ["Busy_<node>"]}
    apply:
      - {template: a, nodes: [A, B]}
      - {template: b, nodes: [B]}
    robots: [{at: A}]
"""


def test_identical_definitions_from_two_templates_merge(tmp_path, line_map):
    net = load_net(_mission(tmp_path, "merge.yaml", MERGE.replace("RATE", "1")))
    # places: A, B, Busy_A, Busy_B, r.Log -- B and Busy_B defined by both templates, kept once
    assert net.places == ("A", "B", "Busy_A", "Busy_B", "r.Log")
    assert net.transitions == ("Start_A", "Start_B", "Stop_A", "Stop_B")
    # arcs merge as a union: Start_B gets its out arc to r.Log from b as well
    assert {a for a in _arcs(net) if a[1] == "Start_B"} == {
        ("B", "Start_B", "in", 1), ("Busy_B", "Start_B", "out", 1), ("r.Log", "Start_B", "out", 1)}
    assert {a for a in _arcs(net) if a[1] == "Start_A"} == {
        ("A", "Start_A", "in", 1), ("Busy_A", "Start_A", "out", 1)}
    # the same arc given twice is one arc of weight 1, not 2
    assert ("Busy_B", "Stop_B", "in", 1) in _arcs(net)


def test_different_definitions_of_one_name_are_an_error(tmp_path, line_map):
    with pytest.raises(GspnrError, match=r"'Stop_B'.*(twice|different).*rate"):
        load_net(_mission(tmp_path, "merge_bad.yaml", MERGE.replace("RATE", "2")))


def test_robots_with_count_and_state(tmp_path, line_map):
    path = _mission(tmp_path, "robots.yaml", """
        sets:
          battery: [Full, Empty]
        classes:
          bot: {location: "<node>_Bot<battery>"}
          cart: {}
        templates:
          bot:
            per: node
            over: [battery]
            class: bot
            places: ["<node>_Bot<battery>"]
            transitions:
              - {name: "Drain_<node>_<battery>", kind: timed, mean: 100, in: ["<node>_Bot<battery>"], out: ["<node>_Bot<battery+1>"]}
          cart:
            per: node
            class: cart
            places: ["<node>", "Rolling_<node>"]
            transitions:
              - {name: "Roll_<node>", kind: action, in: ["<node>"], out: ["Rolling_<node>"]}
              - {name: "Stop_<node>", kind: timed, rate: 1, in: ["Rolling_<node>"], out: ["<node>"]}
        apply:
          - {template: bot, nodes: all}
          - {template: cart, nodes: all}
        robots:
          - {class: bot, at: A, count: 3, state: {battery: Full}}
          - {class: bot, at: A, state: {battery: Full}}
          - {class: bot, at: C, count: 2, state: {battery: Empty}}
          - {class: cart, at: B, count: 4}
    """)
    net = load_net(path)
    # two robot entries at A_BotFull add up: 3 + 1
    assert _marking(net) == {"A_BotFull": 4, "C_BotEmpty": 2, "B": 4}
    tokens = {c: int(net.initial[idx].sum()) for c, idx in net.robot_classes.items()}
    assert tokens == {"bot": 6, "cart": 4}
    # Drain_<node>_Empty is left out (Empty+1 is past the end)
    assert sorted(t for t in net.transitions if t.startswith("Drain")) == ["Drain_A_Full", "Drain_B_Full",
                                                                           "Drain_C_Full"]
    # a state value outside the set is an error
    bad = Path(path).read_text().replace("battery: Empty}", "battery: Half}")
    with pytest.raises(GspnrError, match="not a value of set 'battery'"):
        load_net(_write(tmp_path, "robots_bad.yaml", bad))


def test_mission_without_map_key_uses_map_option(tmp_path, line_map):
    body = ("templates:\n" + _nav("<from>", "<to>") +
            "apply:\n  - {template: nav, edges: all}\nrobots: [{at: C}]\n")
    path = _mission(tmp_path, "nomap.yaml", body, map_file=None)
    assert "map:" not in Path(path).read_text()
    with pytest.raises(GspnrError, match="give map MAP") as caught:
        load_net(path)
    assert "give --map MAP" in caught.value.as_options()  # the command line names its option
    net = load_net(path, line_map)
    # map edges A->B, B->A (duration 4), B->C (duration 5): 3 Go + 3 At
    assert _rates(net) == {"AtA_B": 0.25, "AtB_A": 0.25, "AtB_C": 0.2}
    assert _marking(net) == {"C": 1}
    # the same through the CLI: gspnr compose MISSION --map MAP
    r = _gspnr("compose", path, "--map", line_map)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["net_id"] == net.net_id
    # with both a map: key and --map, --map wins
    other = _write(tmp_path, "other_map.yaml", "kind: map\nnodes: [A, B, C]\n"
                   "edges: [{from: A, to: B, duration: 8, two_way: true}, {from: B, to: C, duration: 5}]\n")
    with_key = _mission(tmp_path, "withmap.yaml", body, map_file="map.yaml")
    assert _rates(load_net(with_key, other))["AtA_B"] == 0.125
    assert load_net(with_key).net_id == net.net_id


def test_toml_net_equals_yaml_net(tmp_path):
    # the shipped TOML version of Figure 1
    toml_net = load_net(str(ROOT / "models/navigation_manual.toml"))
    assert toml_net.net_id == load_net(str(ROOT / "models/navigation.yaml")).net_id
    assert toml_net.net_id == load_net(str(ROOT / "models/navigation_manual.yaml")).net_id
    assert toml_net.name == "navigation_manual"
    # an inline net using inline arcs, weights, inhibitors, servers and roles
    yaml_path = _write(tmp_path, "small.yaml", """
        kind: net
        places:
          - {name: Idle, tokens: 2}
          - Busy
          - {name: r.Slots, tokens: 1}
          - {name: r.Alarm, role: resource}
        transitions:
          - {name: Start, kind: action, in: {Idle: 1, r.Slots: 1}, out: [Busy], inhibit: {r.Alarm: 1}}
          - {name: Finish, kind: timed, mean: 4, servers: 2, in: [Busy], out: [Idle, r.Slots]}
          - {name: Raise, kind: random, weight: 0.5, priority: 2, in: {Idle: 2}, out: {Idle: 2, r.Alarm: 1}}
        rewards:
          - {transition: Finish, value: 3}
          - {place: "Bu*", value: -1, per_token: true}
    """)
    toml_path = _write(tmp_path, "small.toml", """
        kind = "net"

        [[places]]
        name = "Idle"
        tokens = 2

        [[places]]
        name = "Busy"

        [[places]]
        name = "r.Slots"
        tokens = 1

        [[places]]
        name = "r.Alarm"
        role = "resource"

        [[transitions]]
        name = "Start"
        kind = "action"
        in = {Idle = 1, "r.Slots" = 1}
        out = ["Busy"]
        inhibit = {"r.Alarm" = 1}

        [[transitions]]
        name = "Finish"
        kind = "timed"
        mean = 4
        servers = 2
        in = ["Busy"]
        out = ["Idle", "r.Slots"]

        [[transitions]]
        name = "Raise"
        kind = "random"
        weight = 0.5
        priority = 2
        in = {Idle = 2}
        out = {Idle = 2, "r.Alarm" = 1}

        [[rewards]]
        transition = "Finish"
        value = 3

        [[rewards]]
        place = "Bu*"
        value = -1
        per_token = true
    """)
    a, b = load_net(yaml_path), load_net(toml_path)
    assert a.net_id == b.net_id
    assert a.name == "small" and b.name == "small"  # default name: the file stem
    assert _arcs(b) == {("Idle", "Start", "in", 1), ("r.Slots", "Start", "in", 1), ("Busy", "Start", "out", 1),
                        ("r.Alarm", "Start", "inhibitor", 1), ("Busy", "Finish", "in", 1),
                        ("Idle", "Finish", "out", 1), ("r.Slots", "Finish", "out", 1),
                        ("Idle", "Raise", "in", 2), ("Idle", "Raise", "out", 2), ("r.Alarm", "Raise", "out", 1)}
    assert _rates(b) == {"Finish": 0.25}
    assert dict(zip(b.transitions, b.servers.tolist()))["Finish"] == 2
    # a changed TOML value changes the net
    changed = _write(tmp_path, "changed.toml", Path(toml_path).read_text().replace("mean = 4", "mean = 5"))
    assert load_net(changed).net_id != a.net_id


# --- net.json --------------------------------------------------------------------------------

def test_compose_is_byte_identical_across_runs_and_round_trip(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    for model in ("models/cleaning.yaml", "models/solar_farm.yaml", "models/navigation_manual.toml"):
        out1, out2, out3 = (tmp_path / f"{i}.json" for i in (1, 2, 3))
        for out in (out1, out2):  # two processes (each its own hash seed)
            r = _gspnr("compose", model, "-o", str(out))
            assert r.returncode == 0, r.stderr
        assert out1.read_bytes() == out2.read_bytes()
        # in this process (a third run): compose of the net.json itself, load -> dump, gives the same bytes
        r = invoke("compose", out1, "-o", out3)
        assert r.exit_code == 0, r.output
        assert out3.read_bytes() == out1.read_bytes()
        # stdout output is the same text as the file
        r = invoke("compose", model)
        assert r.exit_code == 0 and r.stdout_bytes == out1.read_bytes()
        # in-process: loads -> dumps is the identity on the text
        text = out1.read_text(encoding="utf-8")
        assert netjson.dumps(netjson.loads(text, str(out1))) == text
        assert text.endswith("}\n") and json.loads(text)["format"] == "gspnr-net/1"


def test_netjson_lists_are_sorted(tmp_path):
    data = json.loads(netjson.dumps(load_net(str(ROOT / "models/solar_farm.yaml"))))
    names = [p["name"] for p in data["places"]]
    assert names == sorted(names) and len(names) == 82
    tnames = [t["name"] for t in data["transitions"]]
    assert tnames == sorted(tnames) and len(tnames) == 110
    order = {"in": 0, "out": 1, "inhibitor": 2}
    keys = [(tnames.index(a["transition"]), order[a["direction"]], names.index(a["place"])) for a in data["arcs"]]
    assert keys == sorted(keys) and len(keys) == 269
    assert data["initial_marking"]["Center_InspectorHigh"] == 2
    assert data["classes"]["inspector"]["tokens"] == 2 and len(data["classes"]["charger"]["places"]) == 23


def _shuffled_manual(seed: int, name: str) -> str:
    """models/navigation_manual.yaml with places, transitions and arcs in another order."""
    import yaml
    data = yaml.safe_load((ROOT / "models/navigation_manual.yaml").read_text(encoding="utf-8"))
    rng = random.Random(seed)
    for key in ("places", "transitions", "arcs", "rewards"):
        rng.shuffle(data[key])
    data["name"] = name
    return yaml.safe_dump(data, sort_keys=False)


def test_net_id_independent_of_order_and_name(tmp_path):
    base = load_net(str(ROOT / "models/navigation_manual.yaml"))
    texts = [_shuffled_manual(seed, f"shuffled_{seed}") for seed in range(3)]
    assert len(set(texts)) == 3
    nets = [load_net(_write(tmp_path, f"s{i}.yaml", t)) for i, t in enumerate(texts)]
    assert {n.net_id for n in nets} == {base.net_id}
    assert [n.name for n in nets] == ["shuffled_0", "shuffled_1", "shuffled_2"]
    # the name and provenance are in net.json, but not hashed: same arrays, different text
    assert netjson.dumps(nets[0]) != netjson.dumps(base)
    strip = lambda d: {k: v for k, v in d.items() if k not in ("name", "provenance")}  # noqa: E731
    assert strip(json.loads(netjson.dumps(nets[0]))) == strip(json.loads(netjson.dumps(base)))
    # but a change of content changes the id
    changed = texts[0].replace("rate: 0.05", "rate: 0.06")
    assert changed != texts[0]
    assert load_net(_write(tmp_path, "changed.yaml", changed)).net_id != base.net_id


def test_netjson_rejects_edited_content(tmp_path):
    text = netjson.dumps(load_net(str(ROOT / "models/navigation.yaml")))
    edited = text.replace('"tokens": 2', '"tokens": 3')
    assert edited != text
    with pytest.raises(GspnrError, match="does not match its net_id"):
        netjson.loads(edited)


def test_provenance(tmp_path):
    mission, map_ = "models/cleaning.yaml", "maps/three_rooms.yaml"
    r = _gspnr("compose", mission, "--map", map_)
    assert r.returncode == 0, r.stderr
    prov = json.loads(r.stdout)["provenance"]
    assert prov["tool"] == f"gspnr {__version__}"
    assert prov["sources"] == [
        {"path": mission, "sha256": hashlib.sha256((ROOT / mission).read_bytes()).hexdigest()},
        {"path": map_, "sha256": hashlib.sha256((ROOT / map_).read_bytes()).hexdigest()}]
    # the mission's own map is recorded under the path it was found at
    own = load_net(str(ROOT / mission)).provenance["sources"]
    assert [Path(s["path"]).resolve() for s in own] == [(ROOT / mission).resolve(), (ROOT / map_).resolve()]
    assert own[1]["sha256"] == prov["sources"][1]["sha256"]
    # a hand-written net has one source
    net = load_net(str(ROOT / "models/navigation_manual.toml"))
    assert [s["sha256"] for s in net.provenance["sources"]] == \
        [hashlib.sha256((ROOT / "models/navigation_manual.toml").read_bytes()).hexdigest()]


def test_pipe_compose_into_info():
    # gspnr compose models/navigation.yaml | gspnr info - --json
    composed = _gspnr("compose", "models/navigation.yaml")
    assert composed.returncode == 0, composed.stderr
    info = _gspnr("info", "-", "--json", stdin=composed.stdout)
    assert info.returncode == 0, info.stderr
    s = json.loads(info.stdout)
    assert s["net_id"] == load_net(str(ROOT / "models/navigation.yaml")).net_id
    assert s["name"] == "navigation"
    assert (s["places"], s["transitions"]) == (7, 8)
    assert s["transitions_by_kind"] == {"action": 4, "random": 0, "timed": 4}
    assert s["arcs"] == {"input": 8, "output": 8, "inhibitor": 0}
    assert s["initial_marking"] == {"L1": 2}


def test_compose_stdin_to_stdout(tmp_path):
    expected = load_net(str(ROOT / "models/navigation.yaml")).net_id
    # a net.json on stdin is passed through unchanged
    composed = _gspnr("compose", "models/navigation.yaml").stdout
    r = _gspnr("compose", "-", "-o", "-", stdin=composed)
    assert r.returncode == 0, r.stderr
    assert r.stdout == composed
    # hand-written nets on stdin, YAML and TOML (sniffed: no file suffix)
    for model in ("models/navigation_manual.yaml", "models/navigation_manual.toml"):
        r = _gspnr("compose", "-", "-o", "-", stdin=(ROOT / model).read_bytes())
        assert r.returncode == 0, r.stderr
        data = json.loads(r.stdout)
        assert data["net_id"] == expected
        assert data["provenance"]["sources"][0]["path"] == "<stdin>"
    # a mission on stdin with --map
    text = (ROOT / "models/navigation.yaml").read_text().replace("map: ../maps/three_locations.yaml\n", "")
    r = _gspnr("compose", "-", "--map", "maps/three_locations.yaml", "-o", "-", stdin=text.encode())
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["net_id"] == expected
    # stdin piped through two compose runs into a file
    out = tmp_path / "net.json"
    first = _gspnr("compose", "-", "-o", "-", stdin=(ROOT / "models/navigation_manual.toml").read_bytes())
    r = _gspnr("compose", "-", "-o", str(out), stdin=first.stdout)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == first.stdout


def test_timed_transition_without_rate_is_an_input_error(tmp_path, line_map):
    # no rate, no mean and no edge duration: a located input error (exit 2), not a crash (exit 1)
    bad = _write(tmp_path, "bad.yaml", "kind: net\nplaces: [A]\ntransitions:\n"
                 "  - {name: T, kind: timed, in: [A]}\n")
    r = _gspnr("compose", bad)
    assert r.returncode == 2, r.stderr
    assert b"bad.yaml:4" in r.stderr and b"'T'" in r.stderr and b"rate" in r.stderr
    assert b"internal error" not in r.stderr
    assert r.stdout == b""
    node = _mission(tmp_path, "norate.yaml", """
        templates:
          t:
            places: ["<node>", "W_<node>"]
            transitions:
              - {name: "Go_<node>", kind: action, in: ["<node>"], out: ["W_<node>"]}
              - {name: "Back_<node>", kind: timed, in: ["W_<node>"], out: ["<node>"]}
        apply: [{template: t}]
    """)
    with pytest.raises(GspnrError, match="'Back_A'.*rate"):
        load_net(node)
    # an edge without a duration leaves the template's own (missing) rate
    _write(tmp_path, "nodur_map.yaml", "kind: map\nnodes: [A, B]\nedges: [{from: A, to: B}]\n")
    edge = _mission(tmp_path, "nodur.yaml", "templates:\n" + _nav("<from>", "<to>") +
                    "apply:\n  - {template: nav, edges: all}\n", map_file="nodur_map.yaml")
    with pytest.raises(GspnrError, match="'AtA_B'.*rate"):
        load_net(edge)


def test_fast_paths_match_the_reference(tmp_path):
    # Net.arcs() walks the canonical CSR rows; the sort it replaced must give the same order
    solar = load_net(str(ROOT / "models/solar_farm.yaml"))
    assert solar._arc_rows() == solar._arc_rows_sorted()
    assert [(a.place, a.transition, a.direction, a.weight) for a in solar.arcs()] == solar._arc_rows_sorted()
    # net.json records are written with one shared encoder: same text as json.dumps per record
    text = netjson.dumps(solar)
    first_arc = json.dumps(json.loads(text)["arcs"][0], sort_keys=True, ensure_ascii=False)
    assert "\n    " + first_arc + ",\n" in text
    # compose and dumps pause the garbage collector, and always switch it back on
    import gc
    assert gc.isenabled()
    bad = _write(tmp_path, "bad.yaml", "kind: net\nplaces: [A]\ntransitions: [{name: T, kind: timed, in: [A]}]\n")
    with pytest.raises(GspnrError):
        load_net(bad)
    assert gc.isenabled()
    gc.disable()
    try:
        load_net(str(ROOT / "models/navigation.yaml"))
        assert not gc.isenabled()  # a caller's disabled collector stays disabled
    finally:
        gc.enable()
