"""Reward warnings (rewards a net can never pay, rewardless nets) and map checks, in
`validate`, `info` and `solve`; the structural verdicts checked against the reachable markings."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gspnr_cli import load_net
from gspnr_cli.cli import app
from gspnr_cli.errors import options_text
from gspnr_cli.model.warnings import possible, reward_warnings, zero_time_exits
from gspnr_cli.planning.reachability import TANGIBLE, explore

runner = CliRunner()

# a robot at A must decide at once (Go is always enabled there): the reward on A never accrues;
# Ghost is never marked, Never never fires (its input Ghost stays empty)
NET = """\
kind: net
places: [{name: A, tokens: 1}, B, Ghost]
transitions:
  - {name: Go, kind: action, in: [A], out: [B]}
  - {name: Back, kind: timed, rate: 1, in: [B], out: [A]}
  - {name: Never, kind: timed, rate: 1, in: [Ghost], out: [A]}
rewards:
  - {place: A, value: -0.5, per_token: true}
  - {transition: Never, value: 3}
  - {place: B, value: 1}
"""


def _write(tmp_path, text, name="net.yaml"):
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return str(f)


def test_rewards_that_cannot_accrue_are_reported_everywhere(tmp_path):
    f = _write(tmp_path, NET)
    expected_place = "place reward -0.5 per time unit per token on 'A' never accrues: robots leave it in zero time"
    expected_trans = "transition reward 3 per firing on 'Never' is never paid"
    for cmd in (["validate", f], ["info", f], ["solve", f]):
        r = runner.invoke(app, cmd)
        assert r.exit_code == 0, r.stderr
        lines = [x for x in r.stderr.splitlines() if x.startswith("warning:")]
        assert len(lines) == 2, (cmd, r.stderr)
        assert expected_place in lines[0] and expected_trans in lines[1], (cmd, lines)
    # B accrues (a robot waits there for Back): no warning names it
    assert "'B'" not in runner.invoke(app, ["info", f]).stderr
    j = json.loads(runner.invoke(app, ["solve", f, "--json"]).stdout)
    assert len(j["warnings"]) == 2 and expected_place in j["warnings"][0]
    j = json.loads(runner.invoke(app, ["info", f, "--json"]).stdout)
    assert len(j["warnings"]) == 2
    # with waiting allowed the robot may stay in A while... nothing timed is enabled there: still vanishing
    r = runner.invoke(app, ["solve", f, "--allow-wait"])
    assert expected_place in r.stderr


def test_a_rewardless_net_is_reported(root):
    f = str(root / "examples/picking.PNPRO")
    for cmd in (["validate", f], ["info", f], ["solve", f, "--objective", "average"]):
        r = runner.invoke(app, cmd)
        assert r.exit_code == 0
        # every command names the file first, as validate does
        assert f"warning: {f}: the net has no rewards" in r.stderr, cmd
    # and the value it solves to is indeed 0
    j = json.loads(runner.invoke(app, ["solve", f, "--objective", "average", "--json"]).stdout)
    assert j["value"] == 0


def _exact(net, allow_wait=False):
    """Independently of the warnings module: places marked in some marking where time passes,
    places marked at all, transitions enabled in some reachable marking (brute force)."""
    ss = explore(net, allow_wait=allow_wait)
    m = np.asarray(ss.markings, dtype=np.int64)
    time = ss.kind == TANGIBLE
    pre = net.pre.toarray()
    inh = net.inhibit.toarray()
    enabled = np.zeros(net.n_transitions, bool)
    for row in m:  # brute force over every marking
        ok = (row[None, :] >= pre).all(axis=1) & ~((inh > 0) & (row[None, :] >= np.where(inh > 0, inh, 1))).any(axis=1)
        enabled |= ok
    return (m[time] > 0).any(axis=0), (m > 0).any(axis=0), enabled


@pytest.mark.parametrize("model", ["models/navigation.yaml", "models/cleaning.yaml", "models/inspection_team.yaml",
                                   "models/cleaning_rooms.yaml", "examples/picking.pnml"])
def test_structural_verdicts_are_exact_where_they_speak(root, model):
    net = load_net(str(root / model))
    may_mark, may_fire = possible(net)
    accrues, marked, enabled = _exact(net)
    assert not (marked & ~may_mark).any()  # never-marked claims are true
    assert not (enabled & ~may_fire).any()  # never-fires claims are true
    exits = zero_time_exits(net)
    assert not (accrues & (exits >= 0)).any()  # zero-time claims are true


def test_the_shipped_inspection_team_reward_on_empty_drones_never_accrues(root):
    net = load_net(str(root / "models/inspection_team.yaml"))
    ws = reward_warnings(net)
    assert len(ws) == 1 and "DroneEmpty" in ws[0]
    # the library names the parameter that lets time pass there; the command line its option
    note = "time passes there only with {}, where an action and a timed transition are both enabled)"
    assert ws[0].endswith(note.format("allow_wait")) and "--allow-wait" not in ws[0]
    assert options_text(ws[0]) == ws[0].replace(note.format("allow_wait"), note.format("--allow-wait"))
    r = runner.invoke(app, ["validate", str(root / "models/inspection_team.yaml"), "--json"])
    assert json.loads(r.stdout)["files"][0]["warnings"] == [options_text(ws[0])]
    accrues, _, _ = _exact(net)
    empty = [i for i, p in enumerate(net.places) if p.endswith("_DroneEmpty")]
    assert empty and not accrues[empty].any()
    rewarded = net.place_reward_per_token != 0
    assert set(np.flatnonzero(rewarded & ~accrues)) == set(empty)


def test_a_broad_pattern_with_some_accruing_places_is_silent(root):
    assert reward_warnings(load_net(str(root / "models/solar_farm.yaml"))) == []


MAP = """\
kind: map
nodes: [A, B, C, D, E]
edges:
  - {from: A, to: B, duration: 1, two_way: true}
  - {from: B, to: C, duration: 1}
  - {from: D, to: E, duration: 1, two_way: true}
"""

MISSION = """\
kind: mission
map: map.yaml
templates:
  nav:
    per: edge
    places: ["<from>", "Nav<from><to>", "<to>"]
    transitions:
      - {name: "Go<from><to>", kind: action, in: ["<from>"], out: ["Nav<from><to>"]}
      - {name: "At<from><to>", kind: timed, in: ["Nav<from><to>"], out: ["<to>"]}
apply: [{template: nav, edges: all}]
robots: [{at: A}]
rewards: [{place: "Nav*", value: 1}]
"""


def test_map_checks(tmp_path):
    m = _write(tmp_path, MAP, "map.yaml")
    r = runner.invoke(app, ["validate", m])
    assert r.exit_code == 0
    w = [x for x in r.stderr.splitlines() if x.startswith("warning:")]
    assert len(w) == 2
    assert "the map falls into 2 disconnected parts ({A, B, C}; {D, E})" in w[0]
    assert "no edge leaves map node 'C'" in w[1]
    f = _write(tmp_path, MISSION, "mission.yaml")
    for cmd in (["validate", f], ["info", f]):
        r = runner.invoke(app, cmd)
        assert r.exit_code == 0
        assert "no robot can reach map nodes 'D', 'E'" in r.stderr, r.stderr
    # the robot is indeed stuck once in C: no action leaves it (the net agrees with the map check)
    net = load_net(f)
    t_from_c = [t for t in net.transitions if t.startswith("GoC")]
    assert t_from_c == []


# A is left in zero time (Go is always enabled there), B is where the robot waits: two reward
# entries of the same value, one on each
SAME_VALUE = NET.split("rewards:")[0] + """rewards:
  - {place: A, value: 1}
  - {place: B, value: 1}
"""


def test_reward_entries_of_the_same_value_are_judged_apart_when_the_net_lists_them(tmp_path):
    """By value alone, A's entry hides behind B's (the same group: B accrues, so no warning);
    with the entries in the net's provenance (``provenance["rewards"]``), A's entry warns. The
    verdict is checked by brute force over the reachable markings."""
    import dataclasses

    composed = load_net(_write(tmp_path, SAME_VALUE))
    accrues, _, _ = _exact(composed)
    a, b = composed.place_index["A"], composed.place_index["B"]
    assert not accrues[a] and accrues[b]
    bare = {k: v for k, v in (composed.provenance or {}).items() if k != "rewards"}
    net = dataclasses.replace(composed, provenance=bare)
    assert reward_warnings(net) == []                       # grouped by value: B accrues
    entries = [{"target": "place", "pattern": p, "value": 1.0, "per_token": False, "members": [p]} for p in "AB"]
    listed = dataclasses.replace(net, provenance={**bare, "rewards": entries})
    ws = reward_warnings(listed)
    assert len(ws) == 1 and ws[0].startswith("place reward 1 per time unit while marked on 'A' never accrues")
    # compose records the entries itself (one per entry of ``rewards:``, the names it matched)
    assert composed.provenance["rewards"] == entries
    assert reward_warnings(composed) == ws
    # an entry naming a place the net lacks, or of value 0, is left out
    odd = [*entries, {"target": "place", "value": 2.0, "members": ["Nowhere"]},
           {"target": "transition", "value": 0, "members": ["Go"]}]
    assert reward_warnings(dataclasses.replace(net, provenance={"rewards": odd})) == ws
