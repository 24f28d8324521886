"""`gspnr render`: the DOT text, its conventions, and the SVG/PNG route through Graphviz."""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from gspnr_cli.model import render as render_mod
from gspnr_cli.cli import app
from gspnr_cli.io import load_net
from gspnr_cli.model.net import ArcDef, PlaceDef, TransitionDef, build_net
from gspnr_cli.model.render import location_of, to_dot

ROOT = Path(__file__).resolve().parents[2]
MODELS = sorted(p for p in (ROOT / "models").glob("*.yaml")  # nets and missions, not policy rules
                if "\nkind: policy-rules" not in p.read_text(encoding="utf-8"))
HAVE_DOT = shutil.which("dot") is not None
needs_dot = pytest.mark.skipif(not HAVE_DOT, reason="Graphviz 'dot' is not installed "
                                                    "(scripts/system-deps.sh installs it)")
runner = CliRunner()

DEMO = """\
kind: net
name: demo
places:
  - {name: Idle, tokens: 5, class: worker}
  - {name: Busy, class: worker}
  - {name: Waiting, class: worker}
  - {name: Dock, tokens: 2, class: drone}
  - {name: Flying, class: drone}
  - {name: r.Jobs, tokens: 2}
  - {name: r.Lock}
transitions:
  - {name: Start, kind: action, in: {Idle: 1, r.Jobs: 2}, out: [Busy], inhibit: [r.Lock], priority: 2}
  - {name: Done, kind: timed, rate: 0.5, servers: 2, in: [Busy], out: {Idle: 1, r.Lock: 1}}
  - {name: Fail, kind: random, weight: 0.25, in: [Busy], out: [Waiting]}
  - {name: Ok, kind: random, weight: 3, in: [Waiting], out: [Idle]}
  - {name: Unlock, kind: timed, mean: 90, in: [r.Lock], out: {r.Jobs: 2}}
  - {name: Fly, kind: action, in: [Dock], out: [Flying]}
  - {name: Land, kind: timed, rate: 1, in: [Flying], out: [Dock]}
rewards:
  - {place: Busy, value: 2}
  - {place: Busy, value: 1, per_token: true}
  - {transition: Done, value: 10}
"""


@pytest.fixture
def demo_file(tmp_path: Path) -> Path:
    p = tmp_path / "demo.yaml"
    p.write_text(DEMO, encoding="utf-8")
    return p


@pytest.fixture
def demo_dot(demo_file: Path) -> str:
    return to_dot(load_net(str(demo_file)))


def node_attrs(dot: str, node_id: str) -> dict[str, str]:
    """The attributes of one node statement of the DOT text."""
    m = re.search(r'^\s*' + re.escape('"' + node_id + '"') + r' \[(.*)\];$', dot, re.M)
    assert m, f"no node {node_id} in the DOT text"
    return dict(re.findall(r'(\w+)="((?:[^"\\]|\\.)*)"', m.group(1)))


def edge_attrs(dot: str, tail: str, head: str) -> dict[str, str] | None:
    m = re.search(r'^\s*' + re.escape(f'"{tail}" -> "{head}"') + r'(?: \[(.*)\])?;$', dot, re.M)
    if m is None:
        return None
    return dict(re.findall(r'(\w+)="((?:[^"\\]|\\.)*)"', m.group(1) or ""))


def dot_check(text: str) -> bytes:
    proc = subprocess.run(["dot", "-Tsvg"], input=text.encode("utf-8"), capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    assert b"Warning" not in proc.stderr and b"Error" not in proc.stderr, proc.stderr.decode()
    return proc.stdout


# --- conventions of the DOT text ---------------------------------------------------------------

def test_transition_kinds_are_drawn_differently(demo_dot):
    action, rnd, timed = (node_attrs(demo_dot, f"t:{n}") for n in ("Start", "Fail", "Done"))
    assert action["fillcolor"] == "black" and action["fontcolor"] == "white"
    kinds = [(a["fillcolor"], a.get("penwidth")) for a in (action, rnd, timed)]
    assert len(set(kinds)) == 3, kinds
    # each kind's own annotation: weight, rate (and finite servers), priority
    assert "w=0.25" in rnd["label"]
    assert "λ=0.5" in timed["label"] and "servers=2" in timed["label"]
    assert "π=2" in action["label"]
    assert "λ=1/90" in node_attrs(demo_dot, "t:Unlock")["label"]  # mean 90: the rate as 1/90


def test_arc_weights_above_one_are_labelled(demo_dot):
    heavy_in = edge_attrs(demo_dot, "p:r.Jobs", "t:Start")
    heavy_out = edge_attrs(demo_dot, "t:Unlock", "p:r.Jobs")
    assert heavy_in is not None and heavy_in.get("headlabel") == "2"  # at the transition's end
    assert heavy_out is not None and heavy_out.get("taillabel") == "2"
    plain = edge_attrs(demo_dot, "p:Idle", "t:Start")
    assert plain is not None and not {"label", "headlabel", "taillabel"} & set(plain)


def test_inhibitor_arcs_have_their_own_arrowhead(demo_dot):
    inh = edge_attrs(demo_dot, "p:r.Lock", "t:Start")
    assert inh is not None and inh["arrowhead"] == "odot" and inh["style"] == "dashed"
    # ordinary arcs keep the default arrowhead
    for tail, head in (("p:Idle", "t:Start"), ("t:Start", "p:Busy")):
        attrs = edge_attrs(demo_dot, tail, head)
        assert attrs is not None and "arrowhead" not in attrs


def test_rewards_and_tokens_are_shown(demo_dot):
    busy = node_attrs(demo_dot, "p:Busy")["label"]
    assert "r=2/t" in busy and "r=1/t/token" in busy
    assert "r=10" in node_attrs(demo_dot, "t:Done")["label"]
    assert "r=" not in node_attrs(demo_dot, "t:Fail")["label"]
    assert node_attrs(demo_dot, "p:Dock")["label"] == "Dock\\n●●"  # up to three tokens as dots
    assert node_attrs(demo_dot, "p:Idle")["label"] == "Idle\\n5 ●"  # more as a number
    assert "●" not in node_attrs(demo_dot, "p:Busy")["label"]
    assert "●" in node_attrs(demo_dot, "p:r.Jobs")["label"]


def test_robot_classes_have_colours_and_a_legend(demo_dot):
    worker = {node_attrs(demo_dot, f"p:{n}")["color"] for n in ("Idle", "Busy", "Waiting")}
    drone = {node_attrs(demo_dot, f"p:{n}")["color"] for n in ("Dock", "Flying")}
    resource = node_attrs(demo_dot, "p:r.Lock")
    assert len(worker) == 1 and len(drone) == 1 and worker != drone
    assert resource["style"] == "dashed" and resource["color"] not in worker | drone
    legend = re.search(r"^\s*label=(<.*>);", demo_dot, re.M)
    assert legend, "no legend"
    for cls, colours in (("worker", worker), ("drone", drone)):
        assert f'color="{colours.pop()}" style="rounded">{cls}<' in legend.group(1)
    for text in ("action", "random", "timed", "inhibitor", "resource"):
        assert text in legend.group(1)
    assert "label=<" not in to_dot(load_net(str(ROOT / "models/navigation.yaml")), legend=False)


def test_dot_text_is_deterministic(demo_file):
    assert to_dot(load_net(str(demo_file))) == to_dot(load_net(str(demo_file)))


def test_names_are_quoted():
    net = build_net([PlaceDef('say "hi"\\'), PlaceDef("b")],
                    [TransitionDef("t -> u;", "action")],
                    [ArcDef('say "hi"\\', "t -> u;", "in"), ArcDef("b", "t -> u;", "out")])
    text = to_dot(net)
    assert '"p:say \\"hi\\"\\\\"' in text
    if HAVE_DOT:
        svg = dot_check(text)
        assert b"say &quot;hi&quot;\\" in svg or b'say "hi"\\' in svg


# --- clusters per map node ---------------------------------------------------------------------

@pytest.mark.parametrize("name, where", [
    ("L1", "L1"), ("Vacuum_L1", "L1"), ("GoL1-L2", None), ("NavigatingL1-L3", None),
    ("Center_InspectorHigh", "Center"), ("InspectorNav_Center_P1_High", None),
    ("r.Required_P1", "P1"), ("r.Inspected", None), ("P10_Charger", "P10"), ("XL1", None),
    ("L1a", None), ("L1B", "L1"), ("Hallway", None), ("Hall_2", "Hall"), ("HallB", "Hall"),
])
def test_location_of(name, where):
    assert location_of(name, ["L1", "L2", "L3", "Center", "P1", "P10", "Hall"]) == where


def test_solar_farm_is_boxed_by_map_node():
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    text = to_dot(net, ["Center", "P1", "P2", "P3", "P4"])
    clusters = re.findall(r'subgraph "cluster_\d+" \{\n    label="([^"]+)";.*?\n((?:    .*\n)*?)  \}', text)
    members = {label: body for label, body in clusters}
    assert sorted(members) == ["Center", "P1", "P2", "P3", "P4"]
    assert '"p:P1_InspectorHigh"' in members["P1"] and '"t:Inspect_P1_Low"' in members["P1"]
    assert '"p:Center_Charger"' in members["Center"]
    # moves between nodes stay outside every box
    assert all('"p:InspectorNav_Center_P1_High"' not in body for body in members.values())
    assert '  "p:InspectorNav_Center_P1_High" [' in text
    # without locations: no boxes
    assert "subgraph" not in to_dot(net)


def test_render_cli_clusters_by_the_missions_map(root):
    r = runner.invoke(app, ["render", str(root / "models/cleaning.yaml")])
    assert r.exit_code == 0, r.output
    assert r.stdout.count("subgraph") == 3 and 'label="L2"' in r.stdout
    r = runner.invoke(app, ["render", str(root / "models/cleaning.yaml"), "--no-clusters"])
    assert r.exit_code == 0 and "subgraph" not in r.stdout
    # a hand-written net has no map: no boxes
    r = runner.invoke(app, ["render", str(root / "models/navigation_manual.yaml")])
    assert r.exit_code == 0 and "subgraph" not in r.stdout


# --- Graphviz ----------------------------------------------------------------------------------

@needs_dot
@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_dot_accepts_every_example(model):
    text = runner.invoke(app, ["render", str(model), "--view", "full"]).stdout
    svg = dot_check(text)
    root = ET.fromstring(svg)
    titles = {t.text for t in root.iter("{http://www.w3.org/2000/svg}title")}
    net = load_net(str(model))
    assert {"p:" + p for p in net.places} <= titles
    assert {"t:" + t for t in net.transitions} <= titles


@needs_dot
def test_dot_accepts_the_demo_net(demo_dot):
    dot_check(demo_dot)


@needs_dot
@pytest.mark.parametrize("suffix, magic", [(".svg", b"<?xml"), (".png", b"\x89PNG"), (".pdf", b"%PDF")])
def test_render_binary_formats(tmp_path, demo_file, suffix, magic):
    out = tmp_path / f"net{suffix}"
    r = runner.invoke(app, ["render", str(demo_file), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes().startswith(magic)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


# --- the command line --------------------------------------------------------------------------

def test_dash_writes_dot_to_stdout(demo_file):
    r = runner.invoke(app, ["render", str(demo_file), "-o", "-"])
    assert r.exit_code == 0
    assert r.stdout.startswith('digraph "demo" {') and r.stdout.rstrip().endswith("}")
    assert r.stdout == runner.invoke(app, ["render", str(demo_file)]).stdout  # '-' is the default


def test_format_overrides_the_suffix(tmp_path, demo_file):
    out = tmp_path / "drawing.svg"
    r = runner.invoke(app, ["render", str(demo_file), "-o", str(out), "--format", "dot"])
    assert r.exit_code == 0, r.output
    assert out.read_text(encoding="utf-8").startswith("digraph")


def test_no_suffix_means_dot(tmp_path, demo_file):
    out = tmp_path / "drawing"
    assert runner.invoke(app, ["render", str(demo_file), "-o", str(out)]).exit_code == 0
    assert out.read_text(encoding="utf-8").startswith("digraph")


@pytest.mark.parametrize("args", [["--format", "jpeg"], ["-o", "{tmp}/x.jpeg"], ["-f", "gif", "-o", "-"]])
def test_unknown_format_is_one_line_exit_2(tmp_path, demo_file, args):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = runner.invoke(app, ["render", str(demo_file), *args])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "png" in lines[0]
    assert r.stdout == ""
    assert list(tmp_path.iterdir()) == [demo_file]


@pytest.mark.parametrize("fmt", ["svg", "png", "pdf"])
def test_missing_dot_is_one_line_exit_2(monkeypatch, tmp_path, demo_file, fmt):
    monkeypatch.setattr(render_mod.shutil, "which", lambda name, *a, **k: None)
    out = tmp_path / f"net.{fmt}"
    r = runner.invoke(app, ["render", str(demo_file), "-o", str(out)])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Graphviz" in lines[0] and lines[0].startswith("error: ")
    assert list(tmp_path.iterdir()) == [demo_file]
    # DOT needs no Graphviz
    r = runner.invoke(app, ["render", str(demo_file), "-o", str(tmp_path / "net.dot")])
    assert r.exit_code == 0 and (tmp_path / "net.dot").exists()


def test_missing_dot_on_path(monkeypatch, tmp_path, demo_file):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    r = runner.invoke(app, ["render", str(demo_file), "--format", "svg"])
    assert r.exit_code == 2 and "'dot' program" in r.stderr and r.stdout == ""


def test_render_reads_stdin(demo_file):
    r = runner.invoke(app, ["render", "-"], input=demo_file.read_text(encoding="utf-8"))
    assert r.exit_code == 0, r.output
    assert '"t:Start"' in r.stdout


@needs_dot
def test_binary_to_stdout_when_redirected(demo_file):
    r = runner.invoke(app, ["render", str(demo_file), "--format", "png", "-o", "-"])
    assert r.exit_code == 0
    assert r.stdout_bytes.startswith(b"\x89PNG")


def test_empty_net_draws():
    text = to_dot(build_net([], [], []))
    assert text.startswith('digraph "net" {') and "label=<" not in text
    if HAVE_DOT:
        dot_check(text)


# --- the grouped view and the map view (gspnr_cli.model.render_grouped, render_map, drawing) ----

from gspnr_cli.model.drawing import FULL_LIMIT, choose_view  # noqa: E402
from gspnr_cli.model.render_grouped import groups, to_dot_grouped  # noqa: E402
from gspnr_cli.model.render_map import map_layout  # noqa: E402


@pytest.fixture(scope="module")
def rooms():
    return load_net(str(ROOT / "models/cleaning_rooms.yaml"))


@pytest.fixture(scope="module")
def solar():
    return load_net(str(ROOT / "models/solar_farm.yaml"))


def test_groups_of_a_mission_by_hand(rooms):
    """models/cleaning_rooms.yaml: rooms L1..L3 (a room template per node: 7 places, 7
    transitions each, the node's own place among them) and 4 directed edges (navigation)."""
    pg, tg = groups(rooms, ["L1", "L2", "L3"])
    assert sorted(pg) == sorted(["<node>", "Navigating<from>-<to>", "Vacuuming_<node>", "Mopping_<node>",
                                 "r.Dirty_<node>", "r.NeedsMop_<node>", "r.Clean_<node>", "Resting_<node>"])
    assert {k: len(v) for k, v in pg.items()}["Navigating<from>-<to>"] == 4
    assert sorted(tg) == sorted(["Go<from>-<to>", "Arrived<from>-<to>", "Vacuum_<node>", "FinishedVacuum_<node>",
                                 "Mop_<node>", "FinishedMop_<node>", "GetsDirty_<node>", "Rest_<node>",
                                 "RestDone_<node>"])
    # a partition: every element in exactly one group
    assert sorted(i for v in pg.values() for i in v) == list(range(rooms.n_places))
    assert sorted(j for v in tg.values() for j in v) == list(range(rooms.n_transitions))


def test_grouped_dot_has_one_arc_per_pair_of_patterns(rooms):
    pg, tg = groups(rooms, ["L1", "L2", "L3"])
    p_of = {rooms.places[i]: k for k, v in pg.items() for i in v}
    t_of = {rooms.transitions[j]: k for k, v in tg.items() for j in v}
    expected = set()
    for a in rooms.arcs():
        p, t = f'"p:{p_of[a.place]}"', f'"t:{t_of[a.transition]}"'
        expected.add(f"{t} -> {p}" if a.direction == "out" else f"{p} -> {t}")
    text = to_dot_grouped(rooms, ["L1", "L2", "L3"])
    arcs = [ln.strip().split(" [")[0].rstrip(";") for ln in text.splitlines() if " -> " in ln]
    assert sorted(arcs) == sorted(expected) and len(arcs) == len(set(arcs))
    assert '"p:Navigating<from>-<to>" [shape="ellipse", label="Navigating<from>-<to> ×4' in text
    assert 'label="template navigation"' in text and 'label="template room"' in text
    assert "λ=1/45 r=15" in text           # FinishedMop_<node>: the same rate and reward for the three rooms
    if HAVE_DOT:
        dot_check(text)


def test_auto_view(rooms, solar):
    assert rooms.n_places + rooms.n_transitions <= FULL_LIMIT and choose_view(rooms, "auto") == "full"
    assert solar.n_places + solar.n_transitions > FULL_LIMIT
    assert choose_view(solar, "auto", list(solar.provenance["map"]["nodes"])) == "grouped"
    assert choose_view(solar, "map") == "map"
    with pytest.raises(Exception, match="unknown view 'x'"):
        choose_view(solar, "x")


def test_map_layout_of_the_solar_farm(solar):
    """maps/solar_farm.yaml: Center (0, 0), P1 (11, 0), P2 (0, 17), P3 (-23, 0), P4 (0, -29), an
    edge each way between Center and each panel (mean 11, 17, 23, 29); two inspectors and the
    charger start at Center; +200 per inspection at each panel."""
    lay = map_layout(solar)
    assert lay["nodes"] == {"Center": (0.0, 0.0), "P1": (11.0, 0.0), "P2": (0.0, 17.0), "P3": (-23.0, 0.0),
                            "P4": (0.0, -29.0)} and lay["placed"] == []
    means = {"P1": 11.0, "P2": 17.0, "P3": 23.0, "P4": 29.0}
    expected = {(a, b, c) for p in means for a, b in (("Center", p), (p, "Center")) for c in ("charger", "inspector")}
    assert set(lay["flows"]) == expected
    for (a, b, c), f in lay["flows"].items():
        p = b if a == "Center" else a
        assert f["mean"] == (means[p], means[p])
        assert len(f["places"]) == (2 if c == "inspector" else 1)   # an inspector travels with high or low battery
    assert lay["robots"] == {"Center": {"inspector": 2, "charger": 1}}
    assert lay["tasks"] == {p: [("FinishedInspect_<node>_<battery>", 200.0)] for p in means}
    assert lay["tags"]["P1"] == ["panel"] and lay["classes"] == ["charger", "inspector"]


def test_map_layout_places_nodes_without_coordinates(rooms):
    lay = map_layout(rooms)
    assert sorted(lay["placed"]) == ["L1", "L2", "L3"]
    assert lay == map_layout(rooms)                                     # seeded: the same layout
    assert len({xy for xy in lay["nodes"].values()}) == 3
    fixed = map_layout(rooms, {"L1": {"x": 0, "y": 0}, "L2": {"x": 5, "y": 0}, "L3": {}})
    assert fixed["nodes"]["L1"] == (0.0, 0.0) and fixed["nodes"]["L2"] == (5.0, 0.0) and fixed["placed"] == ["L3"]


def test_cli_views(tmp_path):
    big = str(ROOT / "models/solar_farm.yaml")
    r = runner.invoke(app, ["render", big])
    assert r.exit_code == 0 and '"p:Inspecting_<node>_<battery>"' in r.stdout and "drawn by pattern" in r.stderr
    r = runner.invoke(app, ["render", big, "--view", "full"])
    assert r.exit_code == 0 and '"p:Inspecting_P1_High"' in r.stdout
    out = tmp_path / "map.png"
    r = runner.invoke(app, ["render", big, "--view", "map", "-o", str(out)])
    assert r.exit_code == 0 and out.read_bytes().startswith(b"\x89PNG")
    again = tmp_path / "again.png"
    assert runner.invoke(app, ["render", big, "--view", "map", "-o", str(again)]).exit_code == 0
    assert out.read_bytes() == again.read_bytes()
    r = runner.invoke(app, ["render", big, "--view", "map"])
    assert r.exit_code == 2 and "png, svg or pdf" in r.output
    r = runner.invoke(app, ["render", str(ROOT / "models/navigation_manual.yaml"), "--view", "map",
                            "-o", str(tmp_path / "x.png")])
    assert r.exit_code == 2 and "needs the net's map" in r.output and not (tmp_path / "x.png").exists()


def test_grouped_rewards_say_when_only_some_instances_carry_them(solar):
    """models/solar_farm.yaml charges -1 per time unit per token on ``*Low*`` places: of the 8
    ``Inspecting_<node>_<battery>`` places (4 panels x 2 levels) only the 4 Low ones; +200 on
    every ``FinishedInspect_*`` (all 8 instances: no share said)."""
    import fnmatch

    inspecting = [p for p in solar.places if fnmatch.fnmatch(p, "Inspecting_*")]
    low = [p for p in inspecting if fnmatch.fnmatch(p, "*Low*")]
    assert (len(inspecting), len(low)) == (8, 4)
    text = to_dot_grouped(solar, list(solar.provenance["map"]["nodes"]))
    line = next(ln for ln in text.splitlines() if '"p:Inspecting_<node>_<battery>" [' in ln)
    assert f"r=-1/t/token (on {len(low)} of {len(inspecting)})" in line
    line = next(ln for ln in text.splitlines() if '"t:FinishedInspect_<node>_<battery>" [' in ln)
    assert "r=200" in line and "(on " not in line


def test_map_layout_without_coordinates_keeps_the_graph_shape():
    """models/large/cleaning_grid.yaml: a 4 x 4 grid map without coordinates, every edge mean 10.
    Kamada-Kawai puts every pair of neighbours (from the map file) closer than any two rooms
    that are not neighbours; every room has the same two tasks, said once."""
    import itertools
    import math

    grid = load_net(str(ROOT / "models/large/cleaning_grid.yaml"))
    lay = map_layout(grid)
    assert lay["layout"] == "Kamada-Kawai" and len(lay["placed"]) == 16
    spec = yaml.safe_load((ROOT / "maps/cleaning_grid.yaml").read_text(encoding="utf-8"))
    adj = {(e["from"], e["to"]) for e in spec["edges"]}
    adj |= {(b, a) for a, b in adj}
    pos = lay["nodes"]
    near = [math.dist(pos[a], pos[b]) for a, b in adj]
    far = [math.dist(pos[a], pos[b]) for a, b in itertools.combinations(pos, 2) if (a, b) not in adj]
    assert max(near) < min(far)
    rewarded = {n: v for n, v in zip(grid.transitions, grid.transition_reward.tolist()) if v}
    assert {n for n in rewarded if n.startswith("FinishedMop_")} == {f"FinishedMop_{r}" for r in spec["nodes"]}
    assert lay["shared_tasks"] == [("FinishedMop_<node>", rewarded["FinishedMop_R0_0"]),
                                   ("FinishedVacuum_<node>", rewarded["FinishedVacuum_R0_0"])]
    assert lay["shared_at"] == spec["nodes"]
    from gspnr_cli.model.render_map import one_travel_time

    durations = {float(e["duration"]) for e in spec["edges"]}
    assert len(durations) == 1 and one_travel_time(lay) == durations.pop()   # said once, not on 48 arrows
    assert one_travel_time(map_layout(load_net(str(ROOT / "models/solar_farm.yaml")))) is None   # 11..29


def test_map_layout_distances_follow_travel_times(rooms):
    """models/cleaning_rooms.yaml over maps/three_rooms.yaml: L1-L2 takes 10 and L1-L3 20 (read
    from the map file), so L3 is drawn twice as far from L1 as L2 is."""
    import math

    spec = yaml.safe_load((ROOT / "maps/three_rooms.yaml").read_text(encoding="utf-8"))
    mean = {frozenset((e["from"], e["to"])): float(e["duration"]) for e in spec["edges"]}
    pos = map_layout(rooms)["nodes"]
    ratio = math.dist(pos["L1"], pos["L3"]) / math.dist(pos["L1"], pos["L2"])
    assert ratio == pytest.approx(mean[frozenset(("L1", "L3"))] / mean[frozenset(("L1", "L2"))], rel=1e-3)


def test_map_tasks_sit_where_the_robots_are():
    """models/inspection_team.yaml: the cooperative Upload takes the rover at Base (its one robot
    input place) and refills both masts' tokens: it is a task at Base, not at a mast."""
    it = load_net(str(ROOT / "models/inspection_team.yaml"))
    t = it.transitions.index("Upload")
    robot_in = [it.places[p] for p in it.pre[t].indices.tolist() if not it.places[p].startswith("r.")]
    assert robot_in == ["Base_Rover"]
    tasks = map_layout(it)["tasks"]
    assert ("Upload", 100.0) in tasks["Base"]
    assert all(("Upload", 100.0) not in tasks.get(m, []) for m in ("MastA", "MastB"))


def test_map_node_circles_fit_their_names(solar):
    from gspnr_cli.model.render_map import node_radius

    assert node_radius("P1") == 18.0 and node_radius("Center") > 18.0
    assert node_radius("Center") * 2 >= 6.0 * len("Center")    # about 6 points a character at 9 pt bold


def test_map_tasks_name_the_move_they_reward():
    """models/navigation.yaml rewards GoL1-L3 only (5 per firing, read from the mission file): the
    map shows that move at L1, where the robot sets off, not every Go<from>-<to> from L1."""
    spec = yaml.safe_load((ROOT / "models/navigation.yaml").read_text(encoding="utf-8"))
    [paid] = [r for r in spec["rewards"] if "transition" in r]
    tasks = map_layout(load_net(str(ROOT / "models/navigation.yaml")))["tasks"]
    assert tasks == {"L1": [(paid["transition"], float(paid["value"]))]}
