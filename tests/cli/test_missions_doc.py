"""docs/missions.md and its example (models/inspection_team.yaml over maps/inspection_site.yaml).

The example composes and solves, and its optimal policy beats the random one; every ```sh
command in the page runs as printed (in a copy of the files it needs) and a ```text block right
after a command's block shows lines of its output; the ``actions:`` shorthand's errors are
one located line that says which fields it takes and what to write instead.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import textwrap
import time
from pathlib import Path

import pytest

from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net

from conftest import BIN, ROOT, invoke, run_gspnr

DOC = ROOT / "docs" / "missions.md"
MISSION = ROOT / "models" / "inspection_team.yaml"
TAKES = "an action takes name, nodes, class, mean or rate"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("COLUMNS", "120")
    return env


def _gspnr(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return run_gspnr(*args, cwd=cwd, env=_env(), installed=True)


def _blocks(text: str) -> list[tuple[str, list[str], int]]:
    """(language, lines, first line number) of every fenced block."""
    out, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        s = lines[i].strip()
        if s.startswith("```") and len(s) > 3:
            j = i + 1
            while lines[j].strip() != "```":
                j += 1
            out.append((s[3:], lines[i + 1:j], i + 2))
            i = j
        i += 1
    return out


def _sh_blocks() -> list[tuple[list[str], int, list[str] | None]]:
    """Each ```sh block with the ```text block right after it (its expected output), if any."""
    blocks = _blocks(DOC.read_text(encoding="utf-8"))
    out = []
    for k, (lang, lines, at) in enumerate(blocks):
        if lang == "sh":
            nxt = blocks[k + 1] if k + 1 < len(blocks) else None
            expected = nxt[1] if nxt is not None and nxt[0] == "text" else None
            out.append((lines, at, expected))
    return out


# --- the example ---------------------------------------------------------------------------------

def test_example_composes_with_every_part():
    net = load_net(str(MISSION))
    assert len(net.places) == 50 and len(net.transitions) == 67
    assert sorted(set(net.place_class) - {None, ""}) == ["drone", "rover"]
    names = set(net.transitions)
    # over + <battery+1>: no photo on an empty battery; <battery-1>: no charging when full
    assert {"Photo_MastA_Full", "Photo_MastA_Half"} <= names and "Photo_MastA_Empty" not in names
    assert {"Charge_Base_Empty", "Charge_Base_Half"} <= names and "Charge_Base_Full" not in names
    # tags: photo only at the masts, charge only at the dock; the drive template on two edges
    assert not any(t.startswith(("Photo_Base", "Photo_Tanks", "Charge_Mast")) for t in names)
    assert sorted(t for t in names if t.startswith("Drive_")) == ["Drive_Base_Tanks", "Drive_Tanks_Base"]
    # the actions: shorthand at the rover's location place
    assert {"GasReading_Tanks", "FinishedGasReading_Tanks"} <= names and "DoingGasReading_Tanks" in net.places
    data = json.loads(_gspnr("compose", str(MISSION), "-o", "-").stdout)
    assert data["initial_marking"] == {"Base_DroneFull": 1, "Base_Rover": 1, "r.Due_MastA": 1, "r.Due_MastB": 1}
    upload = sorted((a["direction"], a["place"], a["weight"]) for a in data["arcs"] if a["transition"] == "Upload")
    assert upload == [("in", "Base_Rover", 1), ("in", "r.Photos", 2), ("out", "Base_Rover", 1),
                      ("out", "r.Due_MastA", 1), ("out", "r.Due_MastB", 1)]


def test_example_solves_and_beats_random(tmp_path):
    start = time.monotonic()
    solved = _gspnr("solve", str(MISSION), "--objective", "average", "-o", str(tmp_path / "p.npz"), "--json")
    assert solved.returncode == 0, solved.stderr
    assert time.monotonic() - start < 30
    summary = json.loads(solved.stdout)
    assert (summary["markings"], summary["tangible"]) == (705, 336)  # as docs/missions.md says
    ev = _gspnr("evaluate", str(MISSION), "-p", str(tmp_path / "p.npz"), "-p", "random",
                "--objective", "average", "--json")
    assert ev.returncode == 0, ev.stderr
    rates = {k: v["reward_rate"] for k, v in json.loads(ev.stdout)["policies"].items()}
    assert set(rates) == {"p", "random"}
    assert rates["p"] > rates["random"] + 0.1
    assert 0.85 < rates["p"] < 0.95 and 0.25 < rates["random"] < 0.4  # "about 0.90" and "about 0.32"


# --- every command in docs/missions.md ---------------------------------------------------------------

def test_doc_has_commands():
    blocks = _sh_blocks()
    assert len(blocks) >= 5
    assert any(expected for _, _, expected in blocks)


@pytest.mark.parametrize("lines, at, expected", _sh_blocks(), ids=lambda v: str(v) if isinstance(v, int) else "")
def test_doc_commands_run(tmp_path, lines, at, expected):
    for d in ("models", "maps", "schemas"):
        shutil.copytree(ROOT / d, tmp_path / d)
    for line in lines:
        cmd = line.strip()
        if not cmd or cmd.startswith("#"):
            continue
        r = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=tmp_path, env=_env(),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"docs/missions.md:{at}: {cmd!r} exited {r.returncode}: {r.stderr}"
        if expected is not None and len(lines) == 1:
            out = r.stdout.splitlines()
            for want in expected:
                assert want in out, f"docs/missions.md:{at}: {want!r} not in the output of {cmd!r}"


def test_doc_yaml_blocks_are_the_files():
    # the blocks quoting the example are the files' own lines (comments included)
    files = MISSION.read_text(encoding="utf-8") + (ROOT / "maps/inspection_site.yaml").read_text(encoding="utf-8")
    for lang, lines, at in _blocks(DOC.read_text(encoding="utf-8")):
        if lang == "yaml":
            for line in lines:
                assert line in files.splitlines(), f"docs/missions.md:{at}: {line!r} is not in the example"


# --- the actions: shorthand's limits ----------------------------------------------------------------

MAP = """\
kind: map
nodes: [A, B]
edges: [{from: A, to: B, duration: 5, two_way: true}]
"""


def _shorthand_error(tmp_path: Path, entry: str, head: str = "") -> str:
    (tmp_path / "site.yaml").write_text(MAP, encoding="utf-8")
    (tmp_path / "m.yaml").write_text(textwrap.dedent(head) + "map: site.yaml\nactions:\n  - " + entry
                                     + "\nrobots: [{at: A}]\n", encoding="utf-8")
    with contextlib.chdir(tmp_path):  # in this process: the CLI's exit code and error line, no start-up
        r = invoke("validate", tmp_path / "m.yaml")
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    with pytest.raises(GspnrError) as err:
        load_net(str(tmp_path / "m.yaml"))
    assert str(err.value).splitlines() == [lines[0].removeprefix("error: ")]
    return lines[0]


@pytest.mark.parametrize("field, value, hint", [
    ("over", "[battery]", "use a template for actions over sets"),
    ("in", "[A]", "use a template for actions with arcs of your own"),
    ("out", "[B]", "use a template for actions with arcs of your own"),
    ("inhibit", "{A: 1}", "use a template for actions with arcs of your own"),
    ("places", "[X]", "use a template for actions with several places"),
    ("tags", "[dock]", "use a template for actions at tagged nodes"),
    ("kind", "timed", "use a template for other kinds"),
    ("weight", "2", "use a template for random transitions with weights"),
    ("priority", "2", "use a template for actions with a priority"),
    ("servers", "1", "use a template for actions with servers"),
    ("reward", "10", "give rewards under the mission's rewards:, e.g. {transition: \"FinishedScan_*\", value: 1}"),
])
def test_shorthand_unknown_field(tmp_path, field, value, hint):
    line = _shorthand_error(tmp_path, f"{{name: Scan, mean: 3, {field}: {value}}}")
    col = len("  - {name: Scan, mean: 3, ") + 1
    assert line.startswith(f"error: {tmp_path / 'm.yaml'}:3:{col}: action 'Scan': {field}: "
                           f"unknown field of an action ({TAKES}; "), line
    assert hint in line and "use a template for" in line


def test_shorthand_typo_suggests_the_field(tmp_path):
    line = _shorthand_error(tmp_path, "{name: Scan, meen: 3}")
    assert f":3:18: action 'Scan': meen: unknown field of an action (did you mean 'mean'? {TAKES}; " \
           "use a template for actions over sets, with several places or with arcs of your own)" in line


def test_shorthand_several_unknown_fields_one_line(tmp_path):
    line = _shorthand_error(tmp_path, "{name: Scan, in: [A], reward: 3}")
    assert ":3:18: action 'Scan': in: unknown field of an action (" in line
    assert "also unknown here: 'reward'" in line


def test_shorthand_name_takes_no_placeholders(tmp_path):
    line = _shorthand_error(tmp_path, '{name: "Scan<node>"}')
    assert ":3:6: action 'Scan<node>': name: an action's name takes no placeholders" in line
    assert TAKES in line and "use a template for" in line


def test_shorthand_class_located_over_a_set(tmp_path):
    head = """\
        sets: {battery: [High, Low]}
        classes: {drone: {location: "<node>_Drone<battery>"}}
        templates:
          hover:
            class: drone
            over: [battery]
            places: ["<node>_Drone<battery>", "Hover_<node>_<battery>"]
            transitions:
              - {name: "Up_<node>_<battery>", kind: action,
                 in: ["<node>_Drone<battery>"], out: ["Hover_<node>_<battery>"]}
              - {name: "Down_<node>_<battery>", kind: timed, mean: 1,
                 in: ["Hover_<node>_<battery>"], out: ["<node>_Drone<battery>"]}
        apply: [{template: hover, nodes: all}]
    """
    (tmp_path / "site.yaml").write_text(MAP, encoding="utf-8")
    text = textwrap.dedent(head) + ("map: site.yaml\nactions:\n  - {name: Photo, class: drone}\n"
                                    "robots: [{class: drone, at: A, state: {battery: High}}]\n")
    (tmp_path / "m.yaml").write_text(text, encoding="utf-8")
    with contextlib.chdir(tmp_path):
        r = invoke("validate", "m.yaml")
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    row = text.splitlines().index("  - {name: Photo, class: drone}") + 1
    assert lines[0].startswith(f"error: m.yaml:{row}:19: action 'Photo': class 'drone' is located by "
                               f"'<node>_Drone<battery>', which uses set 'battery'"), lines[0]
    assert TAKES in lines[0] and "use a template for actions over sets, with over: [battery]" in lines[0]


def test_shorthand_fields_it_takes_still_work(tmp_path):
    (tmp_path / "site.yaml").write_text(MAP, encoding="utf-8")
    (tmp_path / "m.yaml").write_text("map: site.yaml\nactions:\n  - {name: Scan, nodes: [B], class: robot, rate: 2}\n"
                                     "  - {name: Wave, mean: 4}\n  - Rest\nrobots: [{at: A}]\n", encoding="utf-8")
    net = load_net(str(tmp_path / "m.yaml"))
    assert {"Scan_B", "FinishedScan_B", "Wave_A", "Wave_B", "Rest_A"} <= set(net.transitions)


# --- the "Modelling pitfalls" section: each pitfall and the warning that catches it -------------------

PITFALL_NET = """\
kind: net
places: [{name: L1, tokens: 1}, L2, NavigatingL1-L2, NavigatingL2-L1, X_in]
transitions:
  - {name: GoL1-L2, kind: action, in: [L1], out: [NavigatingL1-L2]}
  - {name: ArrivedL1-L2, kind: timed, rate: 0.1, in: [NavigatingL1-L2], out: [L2]}
  - {name: GoL2-L1, kind: action, in: [L2], out: [NavigatingL2-L1]}
  - {name: ArrivedL2-L1, kind: timed, rate: 0.1, in: [NavigatingL2-L1], out: [L1]}
  - {name: X, kind: action, in: [X_in, L2], out: [L2]}
rewards:
  - {place: NavigatingL1-L2, value: 1}
  - {transition: X, value: 5}
"""

PITFALL_MAP = """\
kind: map
nodes: [A, B, C, D, E]
edges:
  - {from: A, to: B, duration: 10, two_way: true}
  - {from: B, to: C, duration: 10}
  - {from: D, to: E, duration: 10, two_way: true}
"""

PITFALL_MISSION = """\
kind: mission
map: map.yaml
templates:
  nav:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
apply: [{template: nav, edges: all}]
robots: [{at: A}]
rewards: [{place: "NavigatingA-B", value: 1}]
"""


def _pitfalls() -> str:
    """The section's text, its lines joined (a quoted warning may be wrapped)."""
    text = DOC.read_text(encoding="utf-8")
    return " ".join(text.split("## Modelling pitfalls", 1)[1].split("\n## ", 1)[0].split())


def _quoted(section: str, start: str) -> str:
    """The backticked text of the section that starts with ``start`` (up to ``...`` if it ends so)."""
    import re

    prose = re.sub(r"```.*?```", " ", section)  # fenced blocks out: their backticks pair with nothing
    hits = [q for q in re.findall(r"`([^`]+)`", prose) if q.startswith(start)]
    assert hits, f"docs/missions.md's pitfalls quote no warning starting {start!r}"
    return hits[0].split("(...)")[0].split("...")[0].rstrip()


def test_pitfalls_section_names_each_pitfall():
    section = _pitfalls()
    for heading in ("Waiting needs `--allow-wait`", "Rewards on places robots never wait in", "Rewardless nets",
                    "Cooperative actions"):
        assert f"**{heading}.**" in section, heading


def test_pitfall_warnings_are_the_programs_words(tmp_path):
    """Every warning the pitfalls section quotes is printed, word for word, for the mistake it
    describes (nets and maps written here; the shipped examples where the page names them)."""
    section = _pitfalls()
    net = tmp_path / "net.yaml"
    net.write_text(PITFALL_NET, encoding="utf-8")
    (tmp_path / "map.yaml").write_text(PITFALL_MAP, encoding="utf-8")
    (tmp_path / "mission.yaml").write_text(PITFALL_MISSION, encoding="utf-8")

    def stderr(*args: str) -> str:
        r = _gspnr(*args, cwd=tmp_path)
        assert r.returncode in (0, 2), r.stderr
        return r.stderr

    # a transition that can never fire (its input X_in is never marked), from validate and from solve
    never = _quoted(section, "transition reward 5 per firing on 'X' is never paid: no firing sequence")
    assert never in stderr("validate", str(net))
    assert "transition reward 5 per firing on 'X' is never paid: no reachable marking enables it" in \
        stderr("solve", str(net), "-o", str(tmp_path / "p.npz"))
    assert "no reachable marking enables it" in section
    # a rewardless import
    rewardless = _quoted(section, "the net has no rewards: every policy is worth 0")
    assert rewardless in stderr("info", str(ROOT / "examples/picking.PNPRO"))
    # maps robots cannot cross
    mission = stderr("validate", str(tmp_path / "mission.yaml"))
    for start in ("the map falls into 2 disconnected parts", "no edge leaves map node 'C'",
                  "no robot can reach map nodes 'D', 'E'"):
        assert _quoted(section, start) in mission, start
    # unknown names with a "did you mean" (the navigation mission with a typo)
    nav = (ROOT / "models/navigation.yaml").read_text(encoding="utf-8").replace("../maps/", str(ROOT / "maps") + "/")
    (tmp_path / "typo_node.yaml").write_text(nav.replace("at: L1", "at: L11"), encoding="utf-8")
    (tmp_path / "typo_reward.yaml").write_text(nav.replace("place: NavigatingL1-L3", 'place: "navigating*"'),
                                               encoding="utf-8")
    assert _quoted(section, "unknown node 'L11'") in stderr("validate", str(tmp_path / "typo_node.yaml"))
    assert _quoted(section, "reward place 'navigating*' matches no place") in \
        stderr("validate", str(tmp_path / "typo_reward.yaml"))
    # the example's cost on empty drones: warned without --allow-wait, not with it (the drone may wait)
    assert "never accrues" in stderr("solve", str(MISSION), "-o", str(tmp_path / "a.npz"))
    assert "warning" not in stderr("solve", str(MISSION), "--allow-wait", "-o", str(tmp_path / "w.npz"))
