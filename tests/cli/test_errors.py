"""Bad input is reported as one located line per problem, never as a traceback.

The contract: malformed YAML/TOML, wrong types, bad values, unknown references, unresolved
placeholders, missing files and the composition checks each print
``error: <file>:<line>:<col>: <message>`` on stderr (just ``<file>: <message>`` when there is
no position, e.g. a file that does not exist), exit with code 2, and create no output file,
nor touch one that exists. Line and column are those of the offending element; the message
names it.

Most cases run the CLI in-process (``CliRunner``); a few run ``python -m gspnr_cli`` as a
user would.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest


from conftest import ROOT

LOCATED = re.compile(r"^error: (?P<file>.+?):(?P<line>\d+):(?P<col>\d+): (?P<msg>.+)$")
SENTINEL = b"an earlier net.json, to be left alone\n"


def doc(text: str) -> str:
    """A fixture file: dedented, line 1 is the first line after the opening quotes."""
    return textwrap.dedent(text).lstrip("\n")


def edit(text: str, **lines: str) -> str:
    """``text`` with whole lines replaced: ``edit(t, l7="...")`` replaces line 7 (1-based)."""
    out = text.splitlines()
    for key, new in lines.items():
        n = int(key[1:])
        assert 1 <= n <= len(out), key
        out[n - 1] = new
    return "\n".join(out) + "\n"


def write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def check(result, expected: list[tuple]) -> None:
    """Exit 2, nothing on stdout, and exactly the ``expected`` error lines on stderr.

    Each expected line is ``(file, line, col, fragment, ...)`` (``line=None``: no position);
    every fragment must appear in the message.
    """
    stdout, stderr = result.stdout, result.stderr
    assert "Traceback" not in stdout + stderr
    assert "internal error" not in stderr
    if getattr(result, "exception", None) is not None:
        assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, stderr
    assert stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == len(expected), stderr
    for got, (file, line, col, *fragments) in zip(lines, expected):
        if line is None:
            assert got.startswith(f"error: {file}: "), got
            assert not re.match(rf"^error: {re.escape(file)}:\d", got), got
            message = got[len(f"error: {file}: "):]
        else:
            m = LOCATED.match(got)
            assert m, got
            assert (m["file"], int(m["line"]), int(m["col"])) == (file, line, col), got
            message = m["msg"]
        for fragment in fragments:
            assert fragment in message, f"{fragment!r} not in {got!r}"


@pytest.fixture
def gspnr(gspnr_in):
    """Run the CLI in ``tmp_path`` (so messages show the short relative names)."""
    return gspnr_in


# --- fixtures ----------------------------------------------------------------------------

NET = doc("""
    kind: net
    places:
      - {name: A, tokens: 1}
      - B
    transitions:
      - {name: Go, kind: action, in: [A], out: [B]}
      - {name: Back, kind: timed, rate: 2, in: [B], out: [A]}
    """)

NET_TOML = doc("""
    kind = "net"
    places = [{ name = "A", tokens = 1 }, "B"]

    [[transitions]]
    name = "Go"
    kind = "action"
    in = ["A"]
    out = ["B"]

    [[transitions]]
    name = "Back"
    kind = "timed"
    rate = 2
    in = ["B"]
    out = ["A"]
    """)

MAP = doc("""
    kind: map
    nodes: [L1, L2, L3]
    edges:
      - {from: L1, to: L2, duration: 10, two_way: true}
      - {from: L1, to: L3, duration: 20}
    """)

MISSION = doc("""
    kind: mission
    map: map.yaml
    templates:
      nav:
        per: edge
        places: ["<from>", "Nav<from><to>", "<to>"]
        transitions:
          - {name: "Go<from><to>", kind: action, in: ["<from>"], out: ["Nav<from><to>"]}
          - {name: "At<from><to>", kind: timed, in: ["Nav<from><to>"], out: ["<to>"]}
      work:
        per: node
        places: ["<node>", "Working<node>"]
        transitions:
          - {name: "Work<node>", kind: action, in: ["<node>"], out: ["Working<node>"]}
          - {name: "Done<node>", kind: timed, rate: 1, in: ["Working<node>"], out: ["<node>"]}
    apply:
      - {template: nav, edges: all}
      - {template: work, nodes: all}
    robots:
      - {at: L1, count: 2}
    rewards:
      - {transition: "Done*", value: 1}
    """)

MISSION_TOML = doc("""
    kind = "mission"
    map = "map.yaml"

    [templates.nav]
    per = "edge"
    places = ["<from>", "Nav<from><to>", "<to>"]

    [[templates.nav.transitions]]
    name = "Go<from><to>"
    kind = "action"
    in = ["<from>"]
    out = ["Nav<from><to>"]

    [[templates.nav.transitions]]
    name = "At<from><to>"
    kind = "timed"
    in = ["Nav<from><to>"]
    out = ["<to>"]

    [[apply]]
    template = "nav"
    edges = "all"

    [[robots]]
    at = "L1"
    count = 2
    """)


@pytest.mark.parametrize("files", [{"net.yaml": NET}, {"net.toml": NET_TOML},
                                   {"mission.yaml": MISSION, "map.yaml": MAP},
                                   {"mission.toml": MISSION_TOML, "map.yaml": MAP}],
                         ids=["net-yaml", "net-toml", "mission-yaml", "mission-toml"])
def test_fixtures_are_valid(gspnr, tmp_path, files):
    """The cases below break these files in one spot each; unbroken they compose."""
    write(tmp_path, files)
    r = gspnr("compose", next(iter(files)), "-o", "out.json")
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "out.json").read_text().startswith("{")


# --- compose: one broken spot, its error lines -------------------------------------------
#
# (files, extra CLI args, expected lines). The first file is the one composed.

def _case(id: str, files: dict[str, str], expected: list[tuple], *extra: str):
    return pytest.param(files, list(extra), expected, id=id)


COMPOSE_CASES = [
    # -- YAML syntax
    _case("yaml-unclosed-flow-sequence",
          {"net.yaml": "kind: net\nplaces: [A, B\ntransitions: []\n"},
          [("net.yaml", 3, 12, "invalid YAML", "expected ',' or ']'",
            "flow sequence started at line 2, column 9")]),
    _case("yaml-unclosed-at-end",
          {"net.yaml": "kind: net\nplaces: [A, B\n"},
          [("net.yaml", 3, 1, "invalid YAML", "the end of the file", "started at line 2, column 9")]),
    _case("yaml-bad-indentation",
          {"net.yaml": "kind: net\nplaces:\n  - A\n bad: 1\n"},
          [("net.yaml", 4, 2, "invalid YAML", "check the indentation")]),
    _case("yaml-tab",
          {"net.yaml": "kind: net\nplaces:\n\t- A\n"},
          [("net.yaml", 3, 1, "invalid YAML", "'\\t'")]),
    _case("yaml-unterminated-string",
          {"net.yaml": 'kind: net\nplaces: ["A]\n'},
          [("net.yaml", 3, 1, "invalid YAML", "quoted scalar started at line 2, column 10")]),
    _case("yaml-duplicate-key",
          {"net.yaml": NET + "places: [C]\n"},
          [("net.yaml", 8, 1, "duplicate key 'places'", "first at line 2, column 1")]),
    _case("yaml-duplicate-key-nested",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, rate: 3, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "duplicate key 'rate'", "first at line 7, column 31")]),
    _case("yaml-two-documents",
          {"net.yaml": NET + "---\nkind: net\n"},
          [("net.yaml", 8, 1, "invalid YAML", "single document")]),
    _case("yaml-python-tag",
          {"net.yaml": edit(NET, l4="  - !!python/object:os.system B")},
          [("net.yaml", 4, 5, "invalid YAML", "constructor")]),

    # -- TOML syntax
    _case("toml-missing-value",
          {"net.toml": edit(NET_TOML, l13="rate = ")},
          [("net.toml", 13, 8, "invalid TOML", "Invalid value")]),
    _case("toml-bare-string",
          {"net.toml": edit(NET_TOML, l12="kind = timed")},
          [("net.toml", 12, 8, "invalid TOML", "Invalid value")]),
    _case("toml-unclosed-array-at-end",
          {"net.toml": 'kind = "net"\nplaces = ["A"\n'},
          [("net.toml", 3, 1, "invalid TOML", "at end of file")]),
    _case("toml-bad-table-header",
          {"net.toml": edit(NET_TOML, l10="[[transitions]")},
          [("net.toml", 10, 14, "invalid TOML", "']]'")]),
    _case("toml-duplicate-key",
          {"net.toml": edit(NET_TOML, l14='name = "Again"')},
          [("net.toml", 14, 1, "invalid TOML", "duplicate key 'name'")]),

    # -- not a gspnr file
    _case("empty-file", {"net.yaml": ""},
          [("net.yaml", 1, 1, "empty file", "kind: net")]),
    _case("top-level-list", {"net.yaml": "- A\n- B\n"},
          [("net.yaml", 1, 1, "not a gspnr file", "got a list")]),
    _case("no-kind-no-known-keys", {"net.yaml": "name: x\nfoo: 1\n"},
          [("net.yaml", 1, 1, "not a gspnr file", "kind: net")]),
    _case("file-kind-foo", {"net.yaml": edit(NET, l1="kind: foo")},
          [("net.yaml", 1, 1, "unknown kind 'foo'", "net, map, mission, policy-rules or execution")]),
    _case("file-kind-foo-toml", {"net.toml": edit(NET_TOML, l1='kind = "foo"')},
          [("net.toml", 1, 1, "unknown kind 'foo'")]),
    _case("file-kind-number", {"net.yaml": edit(NET, l1="kind: 5")},
          [("net.yaml", 1, 1, "kind: must be net, map or mission (got 5)")]),

    # -- unknown and missing fields
    _case("unknown-top-level-field",
          {"net.yaml": edit(NET, l5="transitons:")},
          [("net.yaml", 5, 1, "unknown field 'transitons'", "did you mean 'transitions'?")]),
    _case("unknown-top-level-field-toml",
          {"net.toml": edit(NET_TOML, l2='placs = ["A", "B"]')},
          [("net.toml", 2, 1, "unknown field 'placs'", "did you mean 'places'?")]),
    _case("unknown-array-of-tables-toml",
          {"net.toml": edit(NET_TOML, l10="[[transitons]]")},
          [("net.toml", 10, 1, "unknown field 'transitons'", "did you mean 'transitions'?")]),
    _case("unknown-transition-field",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rat: 2, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': unknown field 'rat'", "did you mean 'rate'?")]),
    _case("missing-kind",
          {"net.yaml": edit(NET, l7="  - {name: Back, rate: 2, in: [B], out: [A]}")},
          [("net.yaml", 7, 5, "transition 'Back': missing field 'kind'")]),
    _case("missing-kind-toml",
          {"net.toml": edit(NET_TOML, l12="# kind forgotten")},
          [("net.toml", 10, 1, "transition 'Back': missing field 'kind'")]),

    # -- wrong types and values, YAML
    _case("rate-negative",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: -1, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be > 0 (got -1)")]),
    _case("rate-zero",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 0, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be > 0 (got 0)")]),
    _case("rate-string",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: fast, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be a number", "'fast'")]),
    _case("rate-quoted-number",
          {"net.yaml": edit(NET, l7='  - {name: Back, kind: timed, rate: "2", in: [B], out: [A]}')},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be a number, not a string")]),
    _case("rate-boolean",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: true, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be a number, not true")]),
    _case("rate-infinite",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: .inf, in: [B], out: [A]}")},
          [("net.yaml", 7, 31, "transition 'Back': rate: must be a finite number")]),
    _case("rate-and-mean",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, mean: 3, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "transition 'Back': mean: give rate or mean, not both")]),
    _case("rate-on-action",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: action, rate: 2, in: [B], out: [A]}")},
          [("net.yaml", 7, 32, "transition 'Back': rate:", "an action transition is immediate")]),
    _case("rate-on-random",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: random, rate: 2, in: [B], out: [A]}")},
          [("net.yaml", 7, 32, "transition 'Back': rate:", "a random transition is immediate")]),
    _case("weight-zero-on-random",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: random, weight: 0, in: [B], out: [A]}")},
          [("net.yaml", 7, 32, "transition 'Back': weight: must be > 0 (got 0)")]),
    _case("weight-on-action",
          {"net.yaml": edit(NET, l6="  - {name: Go, kind: action, weight: 2, in: [A], out: [B]}")},
          [("net.yaml", 6, 30, "transition 'Go': weight:", "chosen by the policy")]),
    _case("weight-on-timed",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, weight: 1, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "transition 'Back': weight:", "takes a rate, not a weight")]),
    _case("priority-on-timed",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, priority: 2, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "transition 'Back': priority:", "no priority")]),
    _case("servers-zero",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, servers: 0, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "transition 'Back': servers: must be an integer >= 1 or 'infinite' (got 0)")]),
    _case("servers-word",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, servers: many, in: [B], out: [A]}")},
          [("net.yaml", 7, 40, "transition 'Back': servers: must be an integer >= 1 or 'infinite' (got 'many')")]),
    _case("servers-on-action",
          {"net.yaml": edit(NET, l6="  - {name: Go, kind: action, servers: 2, in: [A], out: [B]}")},
          [("net.yaml", 6, 30, "transition 'Go': servers:", "immediate")]),
    _case("transition-kind-foo",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: foo, in: [B], out: [A]}")},
          [("net.yaml", 7, 18, "transition 'Back': kind: must be 'action', 'random' or 'timed' (got 'foo')")]),
    _case("tokens-negative",
          {"net.yaml": edit(NET, l3="  - {name: A, tokens: -1}")},
          [("net.yaml", 3, 15, "place 'A': tokens: must be >= 0 (got -1)")]),
    _case("tokens-fraction",
          {"net.yaml": edit(NET, l3="  - {name: A, tokens: 1.5}")},
          [("net.yaml", 3, 15, "place 'A': tokens: must be an integer (got 1.5)")]),
    _case("tokens-huge",
          {"net.yaml": edit(NET, l3="  - {name: A, tokens: 99999999999999999999999}")},
          [("net.yaml", 3, 15, "place 'A': tokens: must be at most 2147483647")]),
    _case("arc-weight-zero",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, in: {B: 0}, out: [A]}")},
          [("net.yaml", 7, 45, "transition 'Back': in: weight of place 'B' must be >= 1 (got 0)")]),
    _case("arc-list-with-number",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, in: [B, 3], out: [A]}")},
          [("net.yaml", 7, 48, "transition 'Back': in: must be a place name, a list of place names",
            "item 2 is 3")]),
    _case("places-not-a-list",
          {"net.yaml": edit(NET, l2="places: 3", l3="# -", l4="# -")},
          [("net.yaml", 2, 1, "places: must be a list (got 3)")]),
    _case("place-is-a-list",
          {"net.yaml": edit(NET, l4="  - [B]")},
          [("net.yaml", 4, 5, "place #2: must be a place name or a mapping")]),
    _case("place-name-boolean",
          {"net.yaml": edit(NET, l4="  - yes")},
          [("net.yaml", 4, 5, "place #2:", "got true", "quotes")]),
    _case("place-name-empty",
          {"net.yaml": edit(NET, l4='  - {name: ""}')},
          [("net.yaml", 4, 6, "place #2: name: must not be empty")]),
    _case("non-string-key",
          {"net.yaml": NET + "1: 2\n"},
          [("net.yaml", 8, 1, "key 1 must be a string")]),
    _case("reward-both-targets",
          {"net.yaml": NET + "rewards:\n  - {place: A, transition: Go, value: 1}\n"},
          [("net.yaml", 9, 5, "reward #1: a reward names exactly one of 'place' or 'transition'")]),
    _case("several-errors-one-file",
          {"net.yaml": edit(NET, l3="  - {name: A, tokens: -1}",
                            l7="  - {name: Back, kind: timed, rate: -1, in: [B], out: [A]}")},
          [("net.yaml", 3, 15, "place 'A': tokens: must be >= 0"),
           ("net.yaml", 7, 31, "transition 'Back': rate: must be > 0")]),

    # -- wrong types and values, TOML (array of tables, inline tables, multi-line arrays)
    _case("toml-rate-negative",
          {"net.toml": edit(NET_TOML, l13="rate = -1")},
          [("net.toml", 13, 1, "transition 'Back': rate: must be > 0 (got -1)")]),
    _case("toml-rate-string",
          {"net.toml": edit(NET_TOML, l13='rate = "fast"')},
          [("net.toml", 13, 1, "transition 'Back': rate: must be a number, not a string")]),
    _case("toml-weight-zero-on-random",
          {"net.toml": edit(NET_TOML, l12='kind = "random"', l13="weight = 0")},
          [("net.toml", 13, 1, "transition 'Back': weight: must be > 0 (got 0)")]),
    _case("toml-rate-on-action",
          {"net.toml": edit(NET_TOML, l12='kind = "action"')},
          [("net.toml", 13, 1, "transition 'Back': rate:", "an action transition is immediate")]),
    _case("toml-servers-zero",
          {"net.toml": edit(NET_TOML, l14="servers = 0")},
          [("net.toml", 14, 1, "transition 'Back': servers: must be an integer >= 1 or 'infinite'")]),
    _case("toml-transition-kind-foo",
          {"net.toml": edit(NET_TOML, l12='kind = "foo"')},
          [("net.toml", 12, 1, "transition 'Back': kind: must be 'action', 'random' or 'timed'")]),
    _case("toml-inline-table-tokens",
          {"net.toml": edit(NET_TOML, l2='places = [{ name = "A", tokens = -1 }, "B"]')},
          [("net.toml", 2, 25, "place 'A': tokens: must be >= 0 (got -1)")]),
    _case("toml-inline-table-arc-weight",
          {"net.toml": edit(NET_TOML, l14="in = { B = 0 }")},
          [("net.toml", 14, 8, "transition 'Back': in: weight of place 'B' must be >= 1 (got 0)")]),
    _case("toml-place-bad-type-in-array",
          {"net.toml": edit(NET_TOML, l2='places = [{ name = "A", tokens = 1 }, 7]')},
          [("net.toml", 2, 39, "place #2: must be a place name or a mapping (got 7")]),
    _case("toml-multiline-array-of-inline-tables",
          {"net.toml": doc("""
              kind = "net"
              places = ["A", "B"]
              transitions = [
                { name = "Go", kind = "action", in = ["A"], out = ["B"] },
                { name = "Back", kind = "random", weight = 0, in = ["B"], out = ["A"] },
              ]
              """)},
          [("net.toml", 5, 37, "transition 'Back': weight: must be > 0 (got 0)")]),
    _case("toml-string-with-brackets-and-multiline-string",
          {"net.toml": doc('''
              kind = "net"
              description = """a [note] with = signs
              rate = 5
              [[transitions]]"""
              places = ["A]", "B"]
              transitions = [
                { name = "Go", kind = "action", in = ["A]"], out = ["B"] },  # ] in a comment
                { name = "Back", kind = "timed", rate = -3, in = ["B"], out = ["A]"] },
              ]
              ''')},
          [("net.toml", 8, 36, "transition 'Back': rate: must be > 0 (got -3)")]),

    # -- map files
    _case("map-negative-duration",
          {"mission.yaml": MISSION,
           "map.yaml": edit(MAP, l4="  - {from: L1, to: L2, duration: -10, two_way: true}")},
          [("map.yaml", 4, 24, "edge L1->L2: duration: must be > 0 (got -10)")]),
    _case("map-edge-unknown-node",
          {"mission.yaml": MISSION, "map.yaml": edit(MAP, l5="  - {from: L1, to: L9, duration: 20}")},
          [("map.yaml", 5, 16, "edge L1->L9: unknown node 'L9'")]),
    _case("map-self-loop",
          {"mission.yaml": MISSION, "map.yaml": edit(MAP, l5="  - {from: L1, to: L1, duration: 20}")},
          [("map.yaml", 5, 16, "edge L1->L1: to:", "self-loop")]),
    _case("map-node-listed-twice",
          {"mission.yaml": MISSION, "map.yaml": edit(MAP, l2="nodes: [L1, L2, L3, L2]")},
          [("map.yaml", 2, 21, "node 'L2' listed twice")]),

    # -- files
    _case("missing-file", {}, [("nope.yaml", None, None, "no such file")]),
    _case("missing-map-option", {"mission.yaml": MISSION},
          [("nomap.yaml", None, None, "no such file")], "--map", "nomap.yaml"),
    _case("mission-map-points-nowhere", {"mission.yaml": edit(MISSION, l2="map: maps/none.yaml")},
          [("mission.yaml", 2, 1, "map file 'maps/none.yaml' not found")]),
    _case("mission-map-is-a-directory",
          {"mission.yaml": edit(MISSION, l2="map: maps"), "maps/keep.txt": ""},
          [("mission.yaml", 2, 1, "map 'maps' is not a file")]),
    _case("map-option-is-a-net", {"mission.yaml": MISSION, "net.yaml": NET},
          [("net.yaml", 1, 1, "expected a map file, got a net file")], "--map", "net.yaml"),
    _case("mission-without-map", {"mission.yaml": edit(MISSION, l2="name: nomap")},
          [("mission.yaml", 16, 1, "applies templates to a map", "--map")]),

    # -- composition checks
    _case("unknown-template",
          {"mission.yaml": edit(MISSION, l18="  - {template: wrok, nodes: all}"), "map.yaml": MAP},
          [("mission.yaml", 18, 6, "unknown template 'wrok'", "templates: nav, work")]),
    _case("apply-unknown-node",
          {"mission.yaml": edit(MISSION, l18="  - {template: work, nodes: [L1, L9]}"), "map.yaml": MAP},
          [("mission.yaml", 18, 34, "unknown node 'L9'", "template 'work'")]),
    _case("apply-unknown-edge",
          {"mission.yaml": edit(MISSION, l17='  - {template: nav, edges: ["L1->L2", "L3->L1"]}'),
           "map.yaml": MAP},
          [("mission.yaml", 17, 39, "unknown edge L3->L1", "not in the map")]),
    _case("apply-malformed-edge",
          {"mission.yaml": edit(MISSION, l17="  - {template: nav, edges: [[L1, L2], [L1]]}"),
           "map.yaml": MAP},
          [("mission.yaml", 17, 39, "edge [L1]: write 'A->B' or [A, B]")]),
    _case("node-template-applied-to-edges",
          {"mission.yaml": edit(MISSION, l18="  - {template: work, edges: all}"), "map.yaml": MAP},
          [("mission.yaml", 18, 22, "template 'work' is a node template", "not edges")]),
    _case("edge-template-applied-to-nodes",
          {"mission.yaml": edit(MISSION, l17="  - {template: nav, nodes: all}"), "map.yaml": MAP},
          [("mission.yaml", 17, 21, "template 'nav' is an edge template", "not nodes")]),
    _case("apply-rule-two-targets",
          {"mission.yaml": edit(MISSION, l18="  - {template: work, nodes: all, tags: [x]}"), "map.yaml": MAP},
          [("mission.yaml", 18, 5, "apply rule #2:", "one of nodes, edges or tags")]),
    _case("edge-template-no-timed-transition",
          {"mission.yaml": edit(MISSION, l9='      - {name: "At<from><to>", kind: action, in: ["Nav<from><to>"], '
                                            'out: ["<to>"]}'), "map.yaml": MAP},
          [("mission.yaml", 17, 5, "template 'nav' makes 0 timed transitions (none) at edge L1->L2",
            "(and 2 more)", "needs exactly one")]),
    _case("edge-template-two-timed-transitions",
          {"mission.yaml": edit(MISSION, l8='      - {name: "Go<from><to>", kind: timed, in: ["<from>"], '
                                            'out: ["Nav<from><to>"]}'), "map.yaml": MAP},
          [("mission.yaml", 17, 5, "template 'nav' makes 2 timed transitions (GoL1L2, AtL1L2) at edge L1->L2",
            "needs exactly one")]),
    _case("robot-at-unknown-node",
          {"mission.yaml": edit(MISSION, l20="  - {at: L7, count: 2}"), "map.yaml": MAP},
          [("mission.yaml", 20, 6, "robot of class 'robot' starts at unknown node 'L7'")]),
    _case("robot-at-node-without-place",
          {"mission.yaml": edit(MISSION, l18="  - {template: work, nodes: [L1, L2, L3]}", l20="  - {at: L4}"),
           "map.yaml": edit(MAP, l2="nodes: [L1, L2, L3, L4]")},
          [("mission.yaml", 20, 6, "starts at node 'L4'", "no place 'L4'")]),
    _case("robot-class-not-declared",
          {"mission.yaml": edit(MISSION, l20="  - {class: flyer, at: L1}", l21="classes:", l22="  robot: {}"),
           "map.yaml": MAP},
          [("mission.yaml", 20, 6, "robot class 'flyer' is not declared under classes (robot)")]),
    _case("robot-count-zero",
          {"mission.yaml": edit(MISSION, l20="  - {at: L1, count: 0}"), "map.yaml": MAP},
          [("mission.yaml", 20, 14, "robot #1: count: must be >= 1 (got 0)")]),
    _case("unresolved-placeholder",
          {"mission.yaml": edit(MISSION, l14='      - {name: "Work<node>", kind: action, in: ["<node>"], '
                                             'out: ["Working<nod>"]}'), "map.yaml": MAP},
          [("mission.yaml", 14, 66, "placeholder '<nod>' left unresolved", "'Working<nod>'")]),
    _case("unresolved-placeholder-in-place-list",
          {"mission.yaml": edit(MISSION, l12='    places: ["<node>", "Working<node>", "Idle<nod>"]'),
           "map.yaml": MAP},
          [("mission.yaml", 12, 41, "placeholder '<nod>' left unresolved in place name 'Idle<nod>'")]),
    _case("place-defined-twice-differently",
          {"mission.yaml": edit(MISSION, l12='    places: [{name: "<node>", tokens: 1}, "Working<node>"]'),
           "map.yaml": MAP},
          # one written element wrong in each of the template's 3 instances: one line, counted
          [("mission.yaml", 12, 14, "place 'L1' defined twice", "tokens 0 vs 1", "first at mission.yaml:6:14",
            "(and 2 more instances of template 'work')")]),
    _case("transition-defined-twice-other-rate",
          {"mission.yaml": edit(MISSION, l21="net:", l22="  transitions: [{name: DoneL1, kind: timed, rate: 2, "
                                                        "in: [WorkingL1], out: [L1]}]"), "map.yaml": MAP},
          [("mission.yaml", 22, 17, "transition 'DoneL1' defined twice", "rate 1 vs 2",
            "first at mission.yaml:15:9")]),
    _case("transition-defined-twice-other-kind",
          {"mission.yaml": edit(MISSION, l21="net:", l22="  transitions: [{name: DoneL1, kind: action, "
                                                        "in: [WorkingL1], out: [L1]}]"), "map.yaml": MAP},
          [("mission.yaml", 22, 17, "transition 'DoneL1' defined twice", "kind 'timed' vs 'action'")]),
    _case("reward-glob-matches-nothing",
          {"mission.yaml": edit(MISSION, l22='  - {transition: "Dnoe*", value: 1}'), "map.yaml": MAP},
          [("mission.yaml", 22, 5, "reward transition 'Dnoe*' matches no transition")]),
    _case("reward-place-unknown",
          {"net.yaml": NET + "rewards:\n  - {place: C, value: 1}\n"},
          [("net.yaml", 9, 5, "reward place 'C' matches no place")]),
    _case("template-unknown-set",
          {"mission.yaml": edit(MISSION, l11="    over: [battery]"), "map.yaml": MAP},
          [("mission.yaml", 11, 5, "template 'work': unknown set 'battery'")]),
    _case("set-repeats-a-value",
          {"mission.yaml": edit(MISSION, l21="sets:", l22="  battery: [High, Low, High]"), "map.yaml": MAP},
          [("mission.yaml", 22, 24, "set 'battery': repeats the value 'High'")]),
    _case("template-typo-in-place-field",
          {"mission.yaml": edit(MISSION, l12='    places: ["<node>", {name: "Working<node>", tokns: 1}]'),
           "map.yaml": MAP},
          [("mission.yaml", 12, 48, "template 'work', place 'Working<node>': unknown field 'tokns'",
            "did you mean 'tokens'?")]),
    _case("toml-mission-unresolved-placeholder",
          {"mission.toml": edit(MISSION_TOML, l18='out = ["<too>"]'), "map.yaml": MAP},
          [("mission.toml", 18, 8, "placeholder '<too>' left unresolved")]),
    _case("toml-mission-robot-count",
          {"mission.toml": edit(MISSION_TOML, l26="count = 0"), "map.yaml": MAP},
          [("mission.toml", 26, 1, "robot #1: count: must be >= 1 (got 0)")]),
    _case("toml-mission-template-field",
          {"mission.toml": edit(MISSION_TOML, l16='kind = "timd"'), "map.yaml": MAP},
          [("mission.toml", 16, 1, "template 'nav', transition 'At<from><to>': kind: must be")]),

    # -- hand-written net checks
    _case("place-touched-by-no-arc-and-transition-without-input",
          {"net.yaml": NET.replace("  - B\n", "  - B\n  - Lonely\n")
           + "  - {name: Spawn, kind: timed, rate: 1, out: [A]}\n"},
          [("net.yaml", 5, 5, "place 'Lonely' is touched by no arc"),
           ("net.yaml", 9, 5, "transition 'Spawn' has no input place")]),
    _case("arc-to-unknown-place",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: 2, in: [B], out: [Nowhere]}")},
          [("net.yaml", 7, 55, "transition 'Back': unknown place 'Nowhere'")]),
    _case("separate-arc-to-unknown",
          {"net.yaml": NET + "arcs:\n  - {from: A, to: Nope}\n"},
          [("net.yaml", 9, 5, "arc A -> Nope", "unknown place or transition 'Nope'")]),
    _case("timed-without-rate",
          {"net.yaml": edit(NET, l7="  - {name: Back, kind: timed, in: [B], out: [A]}")},
          [("net.yaml", 7, 5, "timed transition 'Back' needs a rate")]),
    _case("place-and-transition-same-name",
          {"net.yaml": NET.replace("  - B\n", "  - B\n  - Go\n")},
          [("net.yaml", 7, 5, "transition 'Go' has the name of a place", "net.yaml:5:5")]),
]


@pytest.mark.parametrize("files, extra, expected", COMPOSE_CASES)
def test_compose_rejects(gspnr, tmp_path, files, extra, expected):
    write(tmp_path, files)
    main = next(iter(files), "nope.yaml")
    before = sorted(p.name for p in tmp_path.iterdir())

    r = gspnr("compose", main, *extra, "-o", "out.json")
    check(r, expected)
    assert not (tmp_path / "out.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no temporary files left either

    (tmp_path / "out.json").write_bytes(SENTINEL)  # an existing output is not truncated
    r = gspnr("compose", main, *extra, "-o", "out.json")
    check(r, expected)
    assert (tmp_path / "out.json").read_bytes() == SENTINEL
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before + ["out.json"])


@pytest.mark.parametrize("files, extra, expected",
                         [c for c in COMPOSE_CASES if c.id in {
                             "yaml-unclosed-flow-sequence", "toml-duplicate-key", "rate-negative",
                             "toml-weight-zero-on-random", "unknown-top-level-field", "unknown-template",
                             "robot-at-node-without-place", "place-defined-twice-differently",
                             "missing-file", "mission-map-points-nowhere"}])
def test_validate_info_render_report_the_same(gspnr, tmp_path, files, extra, expected):
    """Every command loading the input reports its problems the same way."""
    write(tmp_path, files)
    main = next(iter(files), "nope.yaml")
    check(gspnr("validate", main, *extra), expected)
    check(gspnr("info", main, *extra), expected)
    check(gspnr("render", main, *extra, "-o", "out.dot"), expected)
    assert not (tmp_path / "out.dot").exists()


def test_directory_as_input(gspnr, tmp_path):
    (tmp_path / "models").mkdir()
    check(gspnr("compose", "models", "-o", "out.json"), [("models", None, None, "is a directory")])
    assert not (tmp_path / "out.json").exists()


def test_not_utf8(gspnr, tmp_path):
    (tmp_path / "net.yaml").write_bytes(b"kind: net\nplaces: [\xff]\n")
    check(gspnr("compose", "net.yaml"), [("net.yaml", None, None, "not UTF-8")])


def test_a_policy_file_given_as_the_net_is_named(gspnr, tmp_path):
    # a policy.npz where the net goes: said in model terms, not as a decoding error
    assert gspnr("solve", str(ROOT / "models/navigation.yaml"), "-o", "p.npz").exit_code == 0
    check(gspnr("solve", "p.npz"), [("p.npz", None, None, "this is a policy file (policy.npz), not a net")])
    (tmp_path / "other.zip").write_bytes(b"PK\x03\x04" + bytes(40))
    check(gspnr("info", "other.zip"), [("other.zip", None, None, "a zip archive, not a YAML, TOML or JSON file")])


def test_import_of_jani_says_it_is_export_only(gspnr, tmp_path):
    assert gspnr("export", str(ROOT / "models/navigation.yaml"), "--format", "jani", "-o", "nav.jani").exit_code == 0
    check(gspnr("import", "nav.jani"), [("nav.jani", None, None, "JANI is export-only")])
    # the library says which of its writers makes JANI; the command line its command
    from gspnr_cli.errors import ParameterError
    from gspnr_cli.io.imports import import_net

    with pytest.raises(ParameterError) as info:
        import_net(str(tmp_path / "nav.jani"))
    lead = f"{tmp_path / 'nav.jani'}: JANI is export-only"
    rest = ": import reads GreatSPN (.PNPRO, .net/.def) and PNML files"
    assert str(info.value) == f"{lead} (gspnr_cli.interop.jani.to_jani(net)){rest}"
    assert info.value.as_options() == f"{lead} (gspnr export --format jani){rest}"
    assert gspnr("import", str(tmp_path / "nav.jani")).stderr == f"error: {info.value.as_options()}\n"
    # a net.json is not taken for JANI
    assert gspnr("compose", str(ROOT / "models/navigation.yaml"), "-o", "net.json").exit_code == 0
    check(gspnr("import", "net.json"), [("net.json", 1, 1, "not an XML file")])


def test_event_limit_beyond_a_machine_integer_is_refused(gspnr):
    r = gspnr("simulate", str(ROOT / "models/navigation.yaml"), "--runs", "2", "--horizon", "10",
              "--max-events", str(10**30))
    assert r.exit_code == 2 and r.stderr.strip() == \
        f"error: --max-events must be in [1, 9223372036854775807], got {10**30}", r.stderr


def test_stdin_bad_yaml(gspnr):
    check(gspnr("compose", "-", "-o", "out.json", input="kind: net\nplaces: [A\n"),
          [("<stdin>", 3, 1, "invalid YAML", "started at line 2, column 9")])
    assert not Path("out.json").exists()


def test_stdin_bad_values(gspnr):
    check(gspnr("compose", "-", input=NET.replace("rate: 2", "rate: -2")),
          [("<stdin>", 7, 31, "transition 'Back': rate: must be > 0 (got -2)")])


def test_stdin_toml_is_sniffed(gspnr):
    check(gspnr("compose", "-", input=edit(NET_TOML, l13="rate = -1")),
          [("<stdin>", 13, 1, "transition 'Back': rate: must be > 0 (got -1)")])


def test_validate_several_files_reports_each(gspnr, tmp_path):
    write(tmp_path, {"a.yaml": edit(NET, l7="  - {name: Back, kind: timed, rate: -1, in: [B], out: [A]}"),
                     "b.toml": edit(NET_TOML, l12='kind = "random"', l13="weight = 0"),
                     "ok.yaml": NET})
    r = gspnr("validate", "a.yaml", "b.toml", "ok.yaml")
    assert r.exit_code == 2
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert errors == ["error: a.yaml:7:31: transition 'Back': rate: must be > 0 (got -1)",
                      "error: b.toml:13:1: transition 'Back': weight: must be > 0 (got 0)"]
    assert "ok: ok.yaml: net" in r.stdout
    assert "Traceback" not in r.stderr + r.stdout


_JUNK = ["-1", "0", "[", "]", "{", "}", ",", ":", "=", '"', "'", "true", "null", "~", "1e999", ".nan",
         "<x>", "*", "&a", "*a", "!!str", "#", "\t", "\n", " ", "- ", "99999999999999999999", "[[x]]",
         "[x]", "a.b = 1", "<node+1>", "<from>", "<<: *a", "?", "|", "%", "@", "\\", "\x00", "é", "L1", "B"]


def _mutate(text: str, rng) -> str:
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.3:
            text = text[:i] + text[i + rng.randint(1, 6):]
        elif op < 0.8:
            text = text[:i] + rng.choice(_JUNK) + text[i:]
        else:
            lines = text.splitlines(True) or [""]
            lines.insert(rng.randrange(len(lines) + 1), rng.choice(lines))
            text = "".join(lines)
    return text


def test_random_damage_never_crashes(gspnr, tmp_path):
    """Seeded random edits of the fixtures: always exit 0 or 2, never an internal error, and
    every error line located."""
    import random

    rng = random.Random(20240611)
    sources = [("net.yaml", NET), ("net.toml", NET_TOML), ("mission.yaml", MISSION),
               ("mission.toml", MISSION_TOML), ("map.yaml", MAP)]
    codes = set()
    for _ in range(150):
        name, text = rng.choice(sources)
        damaged = _mutate(text, rng)
        write(tmp_path, {"map.yaml": MAP, "mission.yaml": MISSION, name: damaged})
        target = "mission.yaml" if name == "map.yaml" else name
        out = tmp_path / "out.json"
        out.unlink(missing_ok=True)
        r = gspnr("compose", target, "-o", "out.json")
        context = f"{name}:\n{damaged}\n{r.stderr}"
        assert r.exit_code in (0, 2), context
        assert "Traceback" not in r.stderr + r.stdout and "internal error" not in r.stderr, context
        codes.add(r.exit_code)
        if r.exit_code == 2:
            assert not out.exists(), context
            for line in r.stderr.splitlines():
                assert LOCATED.match(line), context
    assert codes == {0, 2}  # the damage is sometimes harmless (a comment, a blank)


# --- net.json ------------------------------------------------------------------------------

@pytest.fixture
def netjson_text(gspnr, tmp_path) -> str:
    write(tmp_path, {"net.yaml": NET})
    r = gspnr("compose", "net.yaml", "-o", "good.json")
    assert r.exit_code == 0, r.stderr
    return (tmp_path / "good.json").read_text()


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def test_netjson_round_trips(gspnr, netjson_text):
    r = gspnr("compose", "good.json", "-o", "again.json")
    assert r.exit_code == 0, r.stderr
    assert Path("again.json").read_text() == netjson_text


def test_netjson_unknown_format_version(gspnr, tmp_path, netjson_text):
    text = netjson_text.replace('"gspnr-net/1"', '"gspnr-net/99"')
    assert text != netjson_text
    (tmp_path / "v99.json").write_text(text)
    expected = [("v99.json", _line_of(text, '"format"'), 3, "unsupported net.json format 'gspnr-net/99'",
                 "gspnr-net/1")]
    for command in (["info", "v99.json"], ["validate", "v99.json"]):
        check(gspnr(*command), expected)
    (tmp_path / "out.json").write_bytes(SENTINEL)
    check(gspnr("compose", "v99.json", "-o", "out.json"), expected)
    assert (tmp_path / "out.json").read_bytes() == SENTINEL


def test_netjson_edited_content_mismatches_net_id(gspnr, tmp_path, netjson_text):
    text = netjson_text.replace('"rate": 2.0', '"rate": 3.0')
    assert text != netjson_text
    (tmp_path / "edited.json").write_text(text)
    check(gspnr("compose", "edited.json", "-o", "out.json"),
          [("edited.json", _line_of(text, '"net_id"'), 3, "does not match its net_id", "edited or corrupted")])
    assert not (tmp_path / "out.json").exists()


def test_netjson_edited_initial_marking(gspnr, tmp_path, netjson_text):
    """The places carry the marking the net_id covers; a hand-edited copy of it is refused."""
    text = netjson_text.replace('"initial_marking": {\n    "A": 1', '"initial_marking": {\n    "A": 5')
    assert text != netjson_text
    (tmp_path / "marking.json").write_text(text)
    check(gspnr("info", "marking.json"),
          [("marking.json", _line_of(text, '"initial_marking"'), 3, "corrupted net.json",
            "'initial_marking' does not match")])


def test_netjson_without_format(gspnr, tmp_path, netjson_text):
    text = "\n".join(line for line in netjson_text.splitlines() if '"format"' not in line) + "\n"
    (tmp_path / "noformat.json").write_text(text)
    check(gspnr("info", "noformat.json"), [("noformat.json", 1, 1, "not a gspnr net.json", "'format'")])


def test_netjson_corrupted_number(gspnr, tmp_path, netjson_text):
    text = netjson_text.replace('"role": "robot", "tokens": 1}', '"role": "robot", "tokens": 99999999999999999999999}', 1)
    assert text != netjson_text
    (tmp_path / "big.json").write_text(text)
    check(gspnr("info", "big.json"), [("big.json", 1, 1, "corrupted net.json")])


def test_netjson_truncated(gspnr, tmp_path, netjson_text):
    (tmp_path / "cut.json").write_text(netjson_text[:200])
    r = gspnr("info", "cut.json")
    assert r.exit_code == 2 and "Traceback" not in r.stderr
    assert LOCATED.match(r.stderr.splitlines()[0])
    assert "invalid JSON" in r.stderr


# --- as a user runs it ---------------------------------------------------------------------

def _run(args: list[str], cwd: Path, input: str | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("GSPNR_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "gspnr_cli", *args], cwd=cwd, input=input,
                          capture_output=True, text=True, env=env, timeout=60)


def test_subprocess_bad_input(tmp_path):
    """Exit 2 and exactly one line per problem on stderr, from a real process."""
    write(tmp_path, {"net.yaml": edit(NET, l7="  - {name: Back, kind: random, weight: 0, in: [B], out: [A]}"),
                     "net.toml": edit(NET_TOML, l13="rate = -1"),
                     "out.json": SENTINEL.decode()})
    p = _run(["compose", "net.yaml", "-o", "out.json"], tmp_path)
    assert (p.returncode, p.stdout) == (2, "")
    assert p.stderr == "error: net.yaml:7:32: transition 'Back': weight: must be > 0 (got 0)\n"
    p = _run(["compose", "net.toml", "-o", "out.json"], tmp_path)
    assert (p.returncode, p.stdout) == (2, "")
    assert p.stderr == "error: net.toml:13:1: transition 'Back': rate: must be > 0 (got -1)\n"
    assert (tmp_path / "out.json").read_bytes() == SENTINEL
    p = _run(["compose", "missing.yaml", "-o", "new.json"], tmp_path)
    assert (p.returncode, p.stdout, p.stderr) == (2, "", "error: missing.yaml: no such file\n")
    assert not (tmp_path / "new.json").exists()


def test_subprocess_stdin(tmp_path):
    p = _run(["compose", "-"], tmp_path, input="kind: net\nplaces: [A\n")
    assert (p.returncode, p.stdout) == (2, "")
    assert p.stderr == ("error: <stdin>:3:1: invalid YAML: expected ',' or ']', but got the end of the file "
                        "(while parsing a flow sequence started at line 2, column 9)\n")


# --- first lines in model terms (issue 25) ------------------------------------------------------

def _errors(r) -> list[str]:
    return [x for x in r.stderr.splitlines() if x.startswith("error:")]


def test_a_misspelt_execution_field_comes_first_and_alone(tmp_path):
    from conftest import invoke

    text = (ROOT / "execution/navigation.yaml").read_text().replace("server:", "sever:")
    f = tmp_path / "exec.yaml"
    f.write_text(text)
    r = invoke("validate", ROOT / "models/navigation.yaml", f)
    assert r.exit_code == 2
    errs = _errors(r)
    line = 1 + next(i for i, x in enumerate(text.splitlines()) if x.strip().startswith("sever:"))
    assert errs == [f"error: {f}:{line}:5: unknown field 'sever' (did you mean 'server'?)"]


@pytest.mark.parametrize("body, expected", [
    ('  "Arrived*": {distribution: deterministic}\n', "unknown key 'distribution' (did you mean 'dist'?)"),
    ('  "Arrived*": {shape: 3}\n', "missing key 'dist'"),
    ('  "Arrived*": {mean: 3}\n', "unknown key 'mean'"),
])
def test_a_durations_entry_with_a_wrong_key_names_the_key(tmp_path, body, expected):
    from conftest import invoke

    f = tmp_path / "d.yaml"
    f.write_text("kind: durations\ndurations:\n" + body)
    r = invoke("simulate", ROOT / "models/navigation.yaml", "--policy", "random", "--durations", f,
               "--runs", 2, "--horizon", 5)
    assert r.exit_code == 2
    errs = _errors(r)
    assert len(errs) == 1 and expected in errs[0] and "got None" not in errs[0], errs
    f.write_text("kind: durations\nduration:\n" + body)
    r = invoke("simulate", ROOT / "models/navigation.yaml", "--policy", "random", "--durations", f,
               "--runs", 2, "--horizon", 5)
    assert _errors(r) == [f"error: {f}:2:1: unknown key 'duration' (did you mean 'durations'?)"]


def test_a_template_error_is_reported_once_with_its_instances_counted(tmp_path):
    from conftest import invoke

    text = (ROOT / "models/solar_farm.yaml").read_text().replace(
        'out: ["InspectorNav_<from>_<to>_<battery>"]', 'out: ["InspectorNav_<from>_<to>_<battery>", "Ghost_<from>"]')
    text = text.replace("map: ../maps/", f"map: {ROOT}/maps/")
    f = tmp_path / "m.yaml"
    f.write_text(text)
    r = invoke("validate", f)
    assert r.exit_code == 2
    errs = _errors(r)
    # the solar farm's map: 8 edges two ways, 2 battery levels -> 32 instances of the template line
    from gspnr_cli.io import load_document

    mp = load_document(str(ROOT / "maps/solar_farm.yaml")).model
    n_edges = sum(2 if e.two_way else 1 for e in mp.edges)
    assert len(errs) == 1, errs
    assert "unknown place 'Ghost_" in errs[0]
    assert errs[0].endswith(f"(and {2 * n_edges - 1} more instances of template 'inspector_navigation')")


@pytest.mark.parametrize("field, value", [("rate", "1e308"), ("mean", "1e-308")])
def test_rates_whose_sums_overflow_are_refused_at_compose(tmp_path, field, value):
    import math

    from conftest import invoke

    assert math.isinf(1e308 + 1e308)  # why: two such rates summed are infinite
    f = tmp_path / "n.yaml"
    f.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B]\ntransitions:\n"
                 f"  - {{name: T, kind: timed, {field}: {value}, in: [A], out: [B]}}\n"
                 "  - {name: U, kind: timed, rate: 1, in: [B], out: [A]}\n")
    r = invoke("compose", f, "-o", tmp_path / "out.json")
    assert r.exit_code == 2 and not (tmp_path / "out.json").exists()
    errs = _errors(r)
    assert len(errs) == 1 and errs[0].startswith(f"error: {f}:4:5: timed transition 'T': rate 1e+308 is too large")


def test_an_error_naming_a_very_long_path_shortens_it_in_the_middle(tmp_path):
    from conftest import invoke

    path = "d/" * 2000 + "x.yaml"
    r = invoke("validate", path)
    assert r.exit_code == 2
    (line,) = _errors(r)
    assert len(line) < 200
    assert line.startswith("error: d/d/") and line.endswith("d/x.yaml: no such file")
    assert f"({len(path):,} characters)" in line


def test_a_parameter_error_without_a_file_is_one_line_as_its_library_message():
    from gspnr_cli.errors import ParameterError, literal, shorten_path

    path = "d/" * 2000 + "x.yaml"
    e = ParameterError("{} " + literal(f"'{path}' cannot be read\n(it is a directory)"), "log")
    assert str(e) == f"log '{shorten_path(path)}' cannot be read (it is a directory)"
    assert e.as_options() == "--" + str(e)  # the same line, the parameter named as its option
    assert len(e.as_options()) < 200 and "\n" not in e.as_options()


def test_a_text_or_a_hint_spelled_for_the_library_and_for_the_command_line():
    import json
    import pickle

    from gspnr_cli.errors import ParameterError, ParameterText, Spelled, literal, options_text

    w = ParameterText(literal("{odd} place: ") + "time passes only with {}", "allow_wait")
    assert (w, w.as_options()) == ("{odd} place: time passes only with allow_wait",
                                   "{odd} place: time passes only with --allow-wait")
    assert options_text(w) == w.as_options() and options_text("plain text") == "plain text"
    back = pickle.loads(pickle.dumps(w))  # a warning crosses process boundaries intact
    assert (back, back.as_options()) == (w, w.as_options())
    assert json.loads(json.dumps([w])) == [str(w)]
    e = ParameterError("compose a mission over it ({})", Spelled("compose_mission", "gspnr compose MISSION --map MAP"),
                       file="m.yaml", line=3, col=1)
    assert str(e) == "m.yaml:3:1: compose a mission over it (compose_mission)"
    assert e.as_options() == "m.yaml:3:1: compose a mission over it (gspnr compose MISSION --map MAP)"


def test_a_map_or_a_rules_file_given_as_a_net_says_how_to_use_it():
    from conftest import invoke
    from gspnr_cli import load_net
    from gspnr_cli.errors import ParameterError

    for rel, library, command_line in [
            ("maps/three_rooms.yaml", "compose a mission over it (load_net(MISSION, map_path=MAP))",
             "compose a mission over it (gspnr compose MISSION --map MAP)"),
            ("models/solar_farm_handcrafted.yaml",
             "not a net: use it with gspnr_cli.control.rules_file.load_rules(FILE, net)",
             "not a net: use it with gspnr simulate/evaluate NET --policy FILE")]:
        path = str(ROOT / rel)
        with pytest.raises(ParameterError) as info:
            load_net(path)
        assert str(info.value).startswith(f"{path}:") and str(info.value).endswith(library)
        assert info.value.as_options() == str(info.value).replace(library, command_line)
        r = invoke("info", path)
        assert r.exit_code == 2 and _errors(r) == [f"error: {info.value.as_options()}"]


def test_reward_patterns_and_node_names_that_match_nothing_say_what_was_meant(tmp_path):
    from conftest import invoke

    text = (ROOT / "models/navigation.yaml").read_text().replace("map: ../maps/", f"map: {ROOT}/maps/")
    f = tmp_path / "m.yaml"
    f.write_text(text.replace("{at: L1, count: 2}", "{at: L11, count: 2}"))
    errs = _errors(invoke("validate", f))
    assert len(errs) == 1 and errs[0].endswith("unknown node 'L11' (did you mean 'L1'?)"), errs
    f.write_text(text.replace("{place: NavigatingL1-L3,", "{place: \"navigating*\",")
                 .replace("{transition: GoL1-L3,", "{transition: GoL1-L4,"))
    errs = _errors(invoke("validate", f))
    assert len(errs) == 2, errs
    assert errs[0].endswith("reward place 'navigating*' matches no place (names are case-sensitive: "
                            "it would match 'NavigatingL1-L3')")
    assert errs[1].endswith("reward transition 'GoL1-L4' matches no transition (did you mean 'GoL1-L3'?)")


def test_total_refusal_names_a_marking_and_the_reason():
    import re as _re

    import numpy as np

    from conftest import invoke
    from gspnr_cli import load_net
    from gspnr_cli.planning.reachability import explore

    r = invoke("solve", ROOT / "models/navigation.yaml", "--objective", "total")
    assert r.exit_code == 2
    (line,) = _errors(r)
    assert "MDP state" not in line and "choice -" not in line
    m = _re.search(r"in marking \[([^\]]*)\] the robots can fire '([^']+)' \(reward ([^)]+)\) and come back", line)
    assert m, line
    net = load_net(str(ROOT / "models/navigation.yaml"))
    marking = np.zeros(net.n_places, dtype=np.int64)
    for part in m.group(1).split(", "):
        name, _, n = part.partition("=")
        marking[net.place_index[name]] = int(n)
    ss = explore(net)
    assert (np.asarray(ss.markings, dtype=np.int64) == marking).all(axis=1).any()  # a reachable marking
    t = net.transition_index[m.group(2)]
    assert float(m.group(3)) == net.transition_reward[t] != 0  # a rewarded firing
    assert (marking >= net.pre.toarray()[t]).all()  # enabled there


def test_parameter_error_crosses_processes_with_braces_and_location():
    """A ParameterError pickled (as from a --jobs worker) keeps its text, its options text and its
    location, also when the text holds braces (a file named ``p{0}.yaml``)."""
    import pickle

    from gspnr_cli.errors import ParameterError, Spelled, literal

    e = ParameterError(literal("p{0}.yaml: ") + "{} and {} disagree", "on_missing",
                       Spelled("map_path", "--map"), file="study.yaml", line=3, col=4)
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is ParameterError
    assert (str(back), back.as_options()) == (str(e), e.as_options())
    assert back.as_options() == "study.yaml:3:4: p{0}.yaml: --on-missing and --map disagree"
