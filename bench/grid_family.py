"""A plain robotics workload for benchmarks (issue: speed on every family): a G x G grid map of
two-way edges with varied durations, an ``Inspect`` action at every node whose end earns a
node-dependent reward, a travel cost per robot in motion, and R robots starting at the corner.

Unlike the stress family, many places carry rewards, the map has cycles, and edge durations
differ, so exploration, the MDP build (place-reward rates) and value iteration meet other
shapes than the ones they were tuned on.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from gspnr_cli.io import load_net
from gspnr_cli.model.net import Net


def grid_texts(g: int, r: int) -> tuple[str, str]:
    """(map YAML, mission YAML) of the grid family's (g, r) member."""
    nodes = [f"N{i}_{j}" for i in range(g) for j in range(g)]
    edges = []
    for i in range(g):
        for j in range(g):
            for di, dj in ((0, 1), (1, 0)):
                a, b = i + di, j + dj
                if a < g and b < g:
                    duration = 5 + (7 * i + 3 * j + 2 * di) % 11  # 5..15, varied, deterministic
                    edges.append(f"  - {{from: N{i}_{j}, to: N{a}_{b}, duration: {duration}, two_way: true}}")
    map_text = "kind: map\nname: grid\nnodes:\n" + "\n".join(
        f"  - {{name: {n}, x: {n.split('_')[0][1:]}, y: {n.split('_')[1]}}}" for n in nodes) + "\nedges:\n" + \
        "\n".join(edges) + "\n"
    rewards = "\n".join(f"  - {{transition: EndInspect_{n}, value: {1 + (k * 7) % 10}}}" for k, n in enumerate(nodes))
    mission = f"""kind: mission
name: grid_g{g}_r{r}
map: grid_map.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Nav_<from>_<to>", "<to>"]
    transitions:
      - {{name: "Go_<from>_<to>", kind: action, in: ["<from>"], out: ["Nav_<from>_<to>"]}}
      - {{name: "Arrive_<from>_<to>", kind: timed, in: ["Nav_<from>_<to>"], out: ["<to>"]}}
  inspect:
    per: node
    places: ["<node>", "Inspecting_<node>"]
    transitions:
      - {{name: "Inspect_<node>", kind: action, in: ["<node>"], out: ["Inspecting_<node>"]}}
      - {{name: "EndInspect_<node>", kind: timed, mean: 8, in: ["Inspecting_<node>"], out: ["<node>"]}}
apply:
  - {{template: navigation, edges: all}}
  - {{template: inspect, nodes: all}}
robots:
  - {{at: N0_0, count: {r}}}
rewards:
  - {{place: "Nav_*", value: -0.2, per_token: true}}
{rewards}
"""
    return map_text, mission


def grid_net(g: int, r: int) -> Net:
    """The composed net of the grid family's (g, r) member."""
    map_text, mission = grid_texts(g, r)
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "grid_map.yaml").write_text(map_text)
        (Path(d) / "grid.yaml").write_text(mission)
        return load_net(str(Path(d) / "grid.yaml"))


if __name__ == "__main__":
    import sys

    from gspnr_cli.planning.reachability import explore

    g, r = (int(x) for x in sys.argv[1:3]) if len(sys.argv) > 2 else (3, 2)
    net = grid_net(g, r)
    ss = explore(net)
    print(f"grid g={g} r={r}: {net.n_places} places, {net.n_transitions} transitions, {ss.n_states:,} markings")
