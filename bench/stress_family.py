"""The seed paper's stress family: a linear map of n locations, each with two actions
(Action A and Action B, of different rates), and r robots starting at the first location.

Markings grow roughly like C(k + r - 1, r) with k = 5n - 2 robot places (locations, travel
places both ways, and two action places per location), so (n, r) sweeps go from 1e3 to
several million markings.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from gspnr_cli.io import load_net
from gspnr_cli.model.net import Net

MISSION = """\
kind: mission
name: stress_n{n}_r{r}
templates:
  navigation:
    per: edge
    places: ["<from>", "Nav_<from>_<to>", "<to>"]
    transitions:
      - {{name: "Go_<from>_<to>", kind: action, in: ["<from>"], out: ["Nav_<from>_<to>"]}}
      - {{name: "Arrive_<from>_<to>", kind: timed, in: ["Nav_<from>_<to>"], out: ["<to>"]}}
  actions:
    per: node
    places: ["<node>", "DoingA_<node>", "DoingB_<node>"]
    transitions:
      - {{name: "StartA_<node>", kind: action, in: ["<node>"], out: ["DoingA_<node>"]}}
      - {{name: "EndA_<node>", kind: timed, rate: 0.5, in: ["DoingA_<node>"], out: ["<node>"]}}
      - {{name: "StartB_<node>", kind: action, in: ["<node>"], out: ["DoingB_<node>"]}}
      - {{name: "EndB_<node>", kind: timed, rate: 0.2, in: ["DoingB_<node>"], out: ["<node>"]}}
apply:
  - {{template: navigation, edges: all}}
  - {{template: actions, nodes: all}}
robots:
  - {{at: L0, count: {r}}}
rewards:
  - {{transition: "EndA_*", value: 1}}
  - {{transition: "EndB_*", value: 3}}
  - {{place: "Nav_*", value: -0.1, per_token: true}}
"""


def map_text(n: int) -> str:
    nodes = ", ".join(f"L{i}" for i in range(n))
    edges = "\n".join(f"  - {{from: L{i}, to: L{i + 1}, duration: {5 + i % 7}, two_way: true}}"
                      for i in range(n - 1))
    return f"kind: map\nnodes: [{nodes}]\nedges:\n{edges}\n"


def stress_net(n: int, r: int) -> Net:
    """The stress net with n locations and r robots."""
    with tempfile.TemporaryDirectory() as d:
        mission = Path(d) / "mission.yaml"
        mp = Path(d) / "map.yaml"
        mission.write_text(MISSION.format(n=n, r=r))
        mp.write_text(map_text(n))
        return load_net(str(mission), str(mp))
