"""The large mission of docs/planner.md: cleaning robots on a G x G grid of rooms (the
``models/cleaning_rooms.yaml`` demo scaled up), far too large to enumerate, and its handcrafted
rules policy. ``python bench/cleaning_grid.py [G] [ROBOTS]`` writes ``maps/cleaning_grid.yaml``,
``models/large/cleaning_grid.yaml`` and ``models/large/cleaning_grid_rules.yaml`` (in a folder of
their own: the tests solve every model of ``models/*.yaml``) (defaults 4 and 20: the
shipped files) and prints a lower bound on the reachable markings.

Each room is Dirty, then NeedsMop once vacuumed, then Clean once mopped, and gets dirty again
after a while (mean 120); a robot vacuums (mean 30) or mops (mean 45) the room it stands in,
travels to a neighbouring room (mean 10) or rests (mean 15) and decides again. Rewards: +10 per
room vacuumed, +15 per room mopped, -0.1 per time unit per travelling robot, -0.05 per time unit
per room that is not clean.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rooms(g: int) -> list[str]:
    return [f"R{i}_{j}" for i in range(g) for j in range(g)]


def neighbours(g: int) -> list[tuple[str, str]]:
    out = []
    for i in range(g):
        for j in range(g):
            for a, b in ((i + 1, j), (i, j + 1)):
                if a < g and b < g:
                    out += [(f"R{i}_{j}", f"R{a}_{b}"), (f"R{a}_{b}", f"R{i}_{j}")]
    return out


def map_text(g: int) -> str:
    edges = [f"  - {{from: {a}, to: {b}, duration: 10}}" for a, b in neighbours(g)]
    return (f"# yaml-language-server: $schema=../schemas/map.schema.json\n"
            f"# A {g} x {g} grid of rooms (bench/cleaning_grid.py writes this file).\n"
            f"kind: map\nname: cleaning_grid\nnodes: [{', '.join(rooms(g))}]\nedges:\n" + "\n".join(edges) + "\n")


def mission_text(g: int, robots: int) -> str:
    return f"""# yaml-language-server: $schema=../../schemas/mission.schema.json
# {robots} cleaning robots keep a {g} x {g} grid of rooms clean (bench/cleaning_grid.py writes this
# file): models/cleaning_rooms.yaml scaled up, far beyond enumeration (docs/planner.md).
kind: mission
name: cleaning_grid
map: ../../maps/cleaning_grid.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {{name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}}
      - {{name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}}
  room:
    per: node
    places:
      - "<node>"
      - "Vacuuming_<node>"
      - "Mopping_<node>"
      - {{name: "r.Dirty_<node>", tokens: 1}}
      - "r.NeedsMop_<node>"
      - "r.Clean_<node>"
      - "Resting_<node>"
    transitions:
      - {{name: "Vacuum_<node>", kind: action, in: ["<node>", "r.Dirty_<node>"], out: ["Vacuuming_<node>"]}}
      - {{name: "FinishedVacuum_<node>", kind: timed, mean: 30,
         in: ["Vacuuming_<node>"], out: ["<node>", "r.NeedsMop_<node>"]}}
      - {{name: "Mop_<node>", kind: action, in: ["<node>", "r.NeedsMop_<node>"], out: ["Mopping_<node>"]}}
      - {{name: "FinishedMop_<node>", kind: timed, mean: 45,
         in: ["Mopping_<node>"], out: ["<node>", "r.Clean_<node>"]}}
      - {{name: "GetsDirty_<node>", kind: timed, mean: 120, in: ["r.Clean_<node>"], out: ["r.Dirty_<node>"]}}
      - {{name: "Rest_<node>", kind: action, in: ["<node>"], out: ["Resting_<node>"]}}
      - {{name: "RestDone_<node>", kind: timed, mean: 15, in: ["Resting_<node>"], out: ["<node>"]}}
apply:
  - {{template: navigation, edges: all}}
  - {{template: room, nodes: all}}
robots:
  - {{at: R0_0, count: {robots}}}
rewards:
  - {{transition: "FinishedVacuum_*", value: 10}}
  - {{transition: "FinishedMop_*", value: 15}}
  - {{place: "Navigating*", value: -0.1, per_token: true}}
  - {{place: "r.Dirty_*", value: -0.05}}
  - {{place: "r.NeedsMop_*", value: -0.05}}
"""


def rules_text(g: int) -> str:
    lines = ["# yaml-language-server: $schema=../../schemas/rules.schema.json",
             "# The handcrafted greedy policy of models/large/cleaning_grid.yaml (bench/cleaning_grid.py writes",
             "# this file): a robot mops or vacuums the room it stands in when it needs it; otherwise it",
             "# walks to a neighbouring room that needs work (the first in this file's order); otherwise",
             "# it rests and looks again.",
             "kind: policy-rules", "name: greedy", "fallback: random", "rules:",
             "  - prefer: [\"Mop_*\"]", "  - prefer: [\"Vacuum_*\"]"]
    for a, b in neighbours(g):
        lines.append(f"  - {{when: \"(r.Dirty_{b} or r.NeedsMop_{b}) and Vacuuming_{b} + Mopping_{b} == 0\", "
                     f"prefer: [\"Go{a}-{b}\"]}}")
    lines.append("  - prefer: [\"Rest_*\"]")
    return "\n".join(lines) + "\n"


def markings_lower_bound(g: int, robots: int) -> float:
    """Room states (3 per room, all reachable) times the ways to place the robots in the rooms'
    locations alone (a multiset of ``robots`` among ``g*g`` places): a lower bound."""
    n = g * g
    return 3.0 ** n * math.comb(n + robots - 1, robots)


if __name__ == "__main__":
    g, r = (int(x) for x in sys.argv[1:3]) if len(sys.argv) > 2 else (4, 20)
    (ROOT / "maps" / "cleaning_grid.yaml").write_text(map_text(g))
    (ROOT / "models" / "large").mkdir(exist_ok=True)
    (ROOT / "models" / "large" / "cleaning_grid.yaml").write_text(mission_text(g, r))
    (ROOT / "models" / "large" / "cleaning_grid_rules.yaml").write_text(rules_text(g))
    print(f"cleaning_grid {g}x{g}, {r} robots: at least {markings_lower_bound(g, r):.3g} reachable markings")
