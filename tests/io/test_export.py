"""`gspnr export` (issue #13): lossless round trips through PNPRO, PNML (PIPE's and Storm's
dialects) and GreatSPN .net/.def with the rewards sidecar; Storm reading our PNPRO/PNML;
Storm's values on our JANI export equal ours; toolbox template pages as missions; bad input
(one line, exit 2, no output file)."""

from __future__ import annotations

import json
import math
import random
import re
from pathlib import Path

import pytest
import typer
from hypothesis import HealthCheck, given, settings
from typer.testing import CliRunner

from gspnr_cli.cli import export as export_cmd
from gspnr_cli.cli.common import CONTEXT_SETTINGS, GspnrCommand, GspnrGroup
from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_document, load_net
from gspnr_cli.io.greatspn_net import import_greatspn, net_text
from gspnr_cli.io.imports import import_net
from gspnr_cli.io.pnml_writer import pnml_text
from gspnr_cli.io.pnpro_writer import layout, pnpro_text
from gspnr_cli.io.sidecar import apply_sidecar, load_sidecar, parse_sidecar, sidecar_text
from gspnr_cli.io.source import parse
from gspnr_cli.io.templates import import_templates, templates_from_pnpro
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, RESOURCE, TIMED, ArcDef, PlaceDef, TransitionDef, build_net
from gspnr_cli.planning.reachability import DEAD, explore

from conftest import ROOT, SHARED_DATA
from strategies import explore_or_refused, random_nets

runner = CliRunner()
FORMATS = ("pnpro", "pnml", "pnml-storm", "net")
SUFFIX = {"pnpro": ".PNPRO", "pnml": ".pnml", "pnml-storm": ".pnml", "net": ".net", "jani": ".jani"}


def _app() -> typer.Typer:
    """A fresh app with only the export command (gspnr_cli.cli.app registers it for users)."""
    app = typer.Typer(cls=GspnrGroup, context_settings=CONTEXT_SETTINGS, add_completion=False,
                      pretty_exceptions_enable=False)

    @app.callback()
    def _main() -> None:
        """test app"""

    app.command("export", cls=GspnrCommand)(export_cmd.export)
    return app


APP = _app()


def shipped_models() -> list[str]:
    out = []
    for p in sorted((ROOT / "models").glob("*.yaml")):
        if load_document(str(p)).kind in ("net", "mission"):
            out.append(str(p.relative_to(ROOT)))
    return out


def shared_files() -> list[str]:
    """Every importable file of ../shared/data: single-page projects and all PNML files."""
    if not SHARED_DATA.is_dir():
        return []
    out = []
    for p in sorted((SHARED_DATA / "pnpro").glob("*.PNPRO")):
        if p.read_text(encoding="utf-8").count("<gspn ") == 1:
            out.append(f"pnpro/{p.name}")
    out += [f"pnml/{p.name}" for p in sorted((SHARED_DATA / "pnml").iterdir())]
    return out


MODELS = shipped_models()
SHARED = shared_files() or ["(absent)"]


def _shared(name: str) -> str:
    """The path of a file of ../shared/data; skips the test (with the reason) where it is absent."""
    if name == "(absent)":
        pytest.skip("../shared/data not present")
    if not (SHARED_DATA / name).is_file():
        pytest.skip(f"../shared/data/{name} not present")
    return str(SHARED_DATA / name)


def export_files(net, fmt: str, out: Path, rewards: bool = True) -> dict[str, str]:
    files = export_cmd.render_export(net, fmt, str(out), rewards=rewards)
    for path, text in files:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text, encoding="utf-8")
    return dict(files)


def reimport(fmt: str, out: Path, sidecar: bool = True):
    net = import_net(str(out))
    side = out.with_name(out.stem + ".rewards.yaml")
    if sidecar:
        net = apply_sidecar(net, load_sidecar(str(side)))
    return net


def round_trip(net, fmt: str, tmp_path: Path, sidecar: bool = True):
    out = tmp_path / fmt / f"net{SUFFIX[fmt]}"
    export_files(net, fmt, out)
    return reimport(fmt, out, sidecar)


# --- round trips ------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("model", MODELS)
def test_round_trip_shipped_models(model, fmt, tmp_path):
    net = load_net(str(ROOT / model))
    back = round_trip(net, fmt, tmp_path)
    assert back.net_id == net.net_id
    assert back.canonical() == net.canonical()


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("name", SHARED)
def test_round_trip_shared_data(name, fmt, tmp_path):
    net = import_net(_shared(name))
    assert round_trip(net, fmt, tmp_path).net_id == net.net_id


@pytest.mark.parametrize("fmt", ["pnml", "pnml-storm"])
@pytest.mark.parametrize("model", MODELS)
def test_pnml_keeps_everything_without_the_sidecar_file(model, fmt, tmp_path):
    # the sidecar is embedded in <toolspecific tool="gspnr">
    net = load_net(str(ROOT / model))
    assert round_trip(net, fmt, tmp_path, sidecar=False).net_id == net.net_id


def test_without_sidecar_roles_classes_and_rewards_are_lost(tmp_path):
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    back = round_trip(net, "pnpro", tmp_path, sidecar=False)
    assert back.net_id != net.net_id
    assert list(back.robot_classes) == ["robot"]  # what PNPRO alone gives
    assert not back.transition_reward.any()
    # the structure is the same: only rewards and classes differ
    a, b = net.canonical(), back.canonical()
    assert a["transitions"] == b["transitions"] and a["arcs"] == b["arcs"]
    assert [p["name"] for p in a["places"]] == [p["name"] for p in b["places"]]


def _tricky_net(k: int = 3):
    """Every feature in one small net: priorities, weights, k servers, inhibitors of weight 2,
    multiplicities, odd numbers, two classes, resources without the r. prefix, rewards."""
    places = [PlaceDef("A", 2, "robot", "rover"), PlaceDef("B", 0, "robot", "rover"),
              PlaceDef("C<1>", 1, "robot", "drone"), PlaceDef("flag", 1, "resource", None),
              PlaceDef("r.Looks_like_resource", 0, "robot", "drone")]
    trans = [TransitionDef("go-A", "action", priority=2), TransitionDef("pick", "random", weight=0.1 + 0.2, priority=1),
             TransitionDef("drop", "random", weight=2.5, priority=1),
             TransitionDef("back", "timed", rate=1e-05 * 3, servers=k),
             TransitionDef("fly", "timed", rate=2.0 / 3.0, servers=1),
             TransitionDef("land", "timed", rate=7.0, servers=INFINITE)]
    arcs = [ArcDef("A", "go-A", "in", 2), ArcDef("B", "go-A", "out", 2), ArcDef("flag", "go-A", "inhibitor", 2),
            ArcDef("B", "pick", "in"), ArcDef("C<1>", "pick", "out"), ArcDef("B", "drop", "in"),
            ArcDef("A", "drop", "out"), ArcDef("C<1>", "back", "in"), ArcDef("A", "back", "out"),
            ArcDef("C<1>", "fly", "in"), ArcDef("r.Looks_like_resource", "fly", "out"),
            ArcDef("r.Looks_like_resource", "land", "in", 3), ArcDef("A", "land", "out"),
            ArcDef("flag", "land", "inhibitor")]
    return build_net(places, trans, arcs, place_rewards={"B": -0.1}, place_rewards_per_token={"A": 1e-07, "B": 3.0},
                     transition_rewards={"pick": 1 / 3, "land": -2.0}, name="tricky")


@pytest.mark.parametrize("fmt", ["pnpro", "pnml-storm", "net"])
def test_round_trip_every_feature(fmt, tmp_path):
    net = _tricky_net(1 if fmt.startswith("pnml") else 3)  # PNML has no k-server transitions
    back = round_trip(net, fmt, tmp_path)
    assert back.canonical() == net.canonical()


def test_pnml_refuses_what_pipe_cannot_hold(tmp_path):
    net = _tricky_net()
    with pytest.raises(GspnrError, match=r"transition 'back' has 3 servers, which PNML cannot hold"):
        pnml_text(net, "storm")
    one = build_net([PlaceDef("A", 1), PlaceDef("B", 0)], [TransitionDef("t", "timed", rate=1.0)],
                    [ArcDef("A", "t", "in"), ArcDef("B", "t", "out"), ArcDef("B", "t", "inhibitor", 2)])
    with pytest.raises(GspnrError, match=r"inhibitor arc B -o t has weight 2, which PIPE's PNML cannot hold"):
        pnml_text(one, "pipe")
    assert import_net_text(pnml_text(one, "storm"), tmp_path / "x.pnml").net_id == one.net_id


def import_net_text(text: str, path: Path):
    path.write_text(text, encoding="utf-8")
    return import_net(str(path))


def test_exports_are_deterministic(tmp_path):
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    for fmt in ("pnpro", "pnml", "net", "jani"):
        a = export_files(net, fmt, tmp_path / "a" / f"n{SUFFIX[fmt]}")
        b = export_files(net, fmt, tmp_path / "b" / f"n{SUFFIX[fmt]}")
        assert [v for v in a.values()] == [v for v in b.values()], fmt


# --- layout ---------------------------------------------------------------------------------------

def test_layout_follows_the_map_coordinates():
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    pos = layout(net)
    assert set(pos) == set(net.places) | set(net.transitions)
    # map: P1 east of Center (x 11), P3 west (x -23), P2 north (y 17: drawn above, smaller y)
    assert pos["P1_InspectorHigh"][0] > pos["Center_InspectorHigh"][0] > pos["P3_InspectorHigh"][0]
    assert pos["P2_InspectorHigh"][1] < pos["Center_InspectorHigh"][1] < pos["P4_InspectorHigh"][1]
    # an edge's places sit between its two nodes
    assert pos["P3_InspectorHigh"][0] < pos["InspectorNav_Center_P3_High"][0] < pos["Center_InspectorHigh"][0]
    assert len({pos[p] for p in net.places}) == net.n_places  # no two places on one spot


def test_layout_without_map_is_deterministic_grid_or_dot():
    net = load_net(str(ROOT / "models/navigation.yaml"))  # its map has no coordinates
    grid = layout(net, "grid")
    assert len(set(grid.values())) == net.n_places + net.n_transitions
    assert layout(net, "grid") == grid
    auto = layout(net)
    assert set(auto) == set(grid) and layout(net) == auto
    with pytest.raises(GspnrError, match="unknown layout"):
        layout(net, "circle")


def test_pnpro_writes_nservers_and_toolbox_actions():
    text = pnpro_text(_tricky_net())
    assert 'name="back" nservers="3" type="EXP"' in text
    assert 'name="land" nservers="Infinite" type="EXP"' in text
    assert 'name="fly" nservers="1" type="EXP"' in text
    assert re.search(r'name="go-A" priority="2" type="IMM" weight="0"', text)
    assert 'delay="3.0000000000000004e-05"' in text  # exact repr, not rounded


# --- Storm reads our PNPRO and PNML -----------------------------------------------------------------

def _storm_view(path: str):
    """Storm's GSPN as plain data: places, timed and immediate transitions, arcs."""
    gspn_mod = pytest.importorskip("stormpy.gspn")
    g = gspn_mod.load_gspn_file(path)
    names = {p.get_id(): p.get_name() for p in g.get_places()}
    places = {p.get_name(): p.get_number_of_initial_tokens() for p in g.get_places()}
    caps = {p.get_name(): p.has_restricted_capacity() for p in g.get_places()}

    def arcs(t):
        out = {}
        for p in t.get_input_places():
            out[(names[p], "in")] = t.get_input_arc_multiplicity(g.get_place(p))
        for p in t.get_output_places():
            out[(names[p], "out")] = t.get_output_arc_multiplicity(g.get_place(p))
        for p in t.get_inhibition_places():
            out[(names[p], "inhibitor")] = t.get_inhibition_arc_multiplicity(g.get_place(p))
        return out

    timed = {t.get_name(): (t.get_rate(), 0 if t.has_infinite_server_semantics() else t.get_number_of_servers(),
                            arcs(t)) for t in g.get_timed_transitions()}
    imm = {t.get_name(): (t.get_weight(), t.get_priority(), arcs(t)) for t in g.get_immediate_transitions()}
    return places, caps, timed, imm


def _check_storm_reads(net, path: str, servers: bool):
    places, caps, timed, imm = _storm_view(path)
    assert places == {p: int(k) for p, k in zip(net.places, net.initial.tolist())}
    assert not any(caps.values())
    ours_arcs: dict[str, dict] = {t: {} for t in net.transitions}
    for a in net.arcs():
        ours_arcs[a.transition][(a.place, a.direction)] = a.weight
    kind = net.kind.tolist()
    assert set(timed) == {t for j, t in enumerate(net.transitions) if kind[j] == TIMED}
    assert set(imm) == {t for j, t in enumerate(net.transitions) if kind[j] != TIMED}
    for j, t in enumerate(net.transitions):
        if kind[j] == TIMED:
            rate, srv, arcs = timed[t]
            assert rate == pytest.approx(float(net.rate[j]), rel=1e-12)
            if servers:
                assert srv == int(net.servers[j])
        else:
            weight, prio, arcs = imm[t]
            assert prio == int(net.priority[j])
            if kind[j] == RANDOM:
                assert weight == pytest.approx(float(net.weight[j]), rel=1e-12)
            else:  # an action: weight 0 in the file; Storm has no actions (PNPRO: read as 1, PNML: 0)
                assert weight in (0.0, 1.0)
        assert arcs == ours_arcs[t], t


def _storm_nets():
    nets = [(m, load_net(str(ROOT / m))) for m in MODELS]
    nets += [(n, import_net(str(SHARED_DATA / n))) for n in shared_files()]
    nets.append(("tricky", _tricky_net()))
    return nets


@pytest.mark.parametrize("fmt", ["pnpro", "pnml-storm"])
def test_storm_reads_our_exports(fmt, tmp_path):
    pytest.importorskip("stormpy")
    for name, net in _storm_nets():
        if fmt == "pnml-storm" and (net.servers[net.kind == TIMED] > 1).any():
            continue  # PNML has no k-server transitions (refused on export)
        out = tmp_path / f"{len(list(tmp_path.iterdir()))}{SUFFIX[fmt]}"
        export_files(net, fmt, out)
        # Storm's PNML reader ignores <infiniteServer>: every timed transition is single-server to it
        _check_storm_reads(net, str(out), servers=fmt == "pnpro")


# --- JANI: Storm's values equal ours -------------------------------------------------------------------

def _storm_env():
    from gspnr_cli.interop import storm as sb
    sb._configure_lra()
    return sb.environment()


def storm_jani(text: str, path: Path):
    """Storm's state count and property values (at the initial state) on a JANI text."""
    stormpy = pytest.importorskip("stormpy")
    path.write_text(text, encoding="utf-8")
    model, props = stormpy.parse_jani_model(str(path))
    built = stormpy.build_model(model, props)
    env = _storm_env()
    values = {}
    for p in props:
        try:
            r = stormpy.model_checking(built, p, environment=env)
        except RuntimeError as e:  # Storm's total reward needs rewards of one sign
            assert "negative rewards" in str(e) and p.get_name().startswith("total")
            continue
        values[p.get_name()] = float(r.get_value_vector()[built.initial_states[0]])
    return built.nr_states, values, built


def close(a: float, b: float, rel: float = 1e-6, abs_: float = 1e-9) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_)


def _with_rewards(net, factor: float):
    from gspnr_cli.io.sidecar import net_defs
    p, t, a = net_defs(net)
    return build_net(p, t, a, dict(zip(net.places, (net.place_reward * factor).tolist())),
                     dict(zip(net.places, (net.place_reward_per_token * factor).tolist())),
                     dict(zip(net.transitions, (net.transition_reward * factor).tolist())), name=net.name)


def _clock(net):
    """The net plus a constant marked place earning 1 per unit of time: its total reward is
    the expected time until a dead marking (tangible markings only take time)."""
    from gspnr_cli.io.sidecar import net_defs
    p, t, a = net_defs(net)
    return build_net(p + [PlaceDef("__clock", 1, "resource", None)], t, a, {"__clock": 1.0}, name=net.name)


def _compare_jani(net, tmp_path: Path, ss=None, objectives=("average", "total", "time")) -> dict:
    """Storm on our JANI export against gspnr's solvers: states, average, total, time to dead."""
    from gspnr_cli.interop import jani
    from gspnr_cli.interop.storm import zeno_end_component
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.solvers import solve_average, solve_total

    ss = ss if ss is not None else explore(net)
    mdp = build_mdp(ss)
    (tmp_path).mkdir(parents=True, exist_ok=True)
    if zeno_end_component(mdp):
        return {"skipped": "zeno"}
    bounds = ss.markings.max(axis=0).tolist()
    dead = bool((ss.kind == DEAD).any())
    text = jani.dumps(jani.to_jani(net, bounds, dead_reachable=dead))
    n, values, _ = storm_jani(text, tmp_path / "m.jani")
    assert n == ss.n_states  # Storm's Markov automaton has exactly our markings
    checked = {}
    if "average" in objectives:
        for mx in (True, False):
            ours = solve_average(mdp, maximize=mx, epsilon=1e-10).values[0]
            theirs = values["average_max" if mx else "average_min"]
            assert close(ours, theirs), (mx, ours, theirs)
        checked["average"] = True
    if "total" in objectives:
        r = mdp.reward
        sign = 1.0 if (r >= 0).all() else (-1.0 if (r <= 0).all() else 0.0)
        if sign:
            probe = net if sign > 0 else _with_rewards(net, -1.0)
            if sign < 0:
                _, values_neg, _ = storm_jani(jani.dumps(jani.to_jani(probe, bounds, dead_reachable=dead)),
                                              tmp_path / "neg.jani")
            for mx in (True, False):
                try:
                    ours = solve_total(mdp, maximize=mx).values[0]
                except GspnrError as e:
                    assert "unbounded" in str(e) or "end component" in str(e)
                    if sign > 0 and mx:
                        assert math.isinf(values["total_max"])
                    continue
                theirs = values["total_max" if mx else "total_min"] if sign > 0 else \
                    -values_neg["total_min" if mx else "total_max"]
                assert close(ours, theirs), (mx, ours, theirs)
                checked["total"] = True
    if "time" in objectives and dead:
        cmdp = build_mdp(explore(_clock(net)))
        for mx in (False, True):
            try:
                ours = solve_total(cmdp, maximize=mx).values[0]
            except GspnrError:
                continue  # some policy (or chance) cycles through timed markings forever
            theirs = values["time_to_dead_max" if mx else "time_to_dead_min"]
            assert close(ours, theirs), (mx, ours, theirs)
            checked["time"] = True
    return checked


# the solar farm (192,885 markings) and its finite variant inspect_once (136,373) are the two
# largest: the first has its own test below, which exercises the export at that size
@pytest.mark.parametrize("model", [m for m in MODELS if "solar_farm" not in m and "inspect_once" not in m])
def test_jani_shipped_models_match_ours(model, tmp_path):
    checked = _compare_jani(load_net(str(ROOT / model)), tmp_path)
    assert checked.get("average")


def test_jani_solar_farm_matches_ours(tmp_path):
    # 192,885 markings, the largest shipped model: the states and the average-optimal value
    # (about 15 s, mostly Storm's sound long-run average)
    stormpy = pytest.importorskip("stormpy")
    from gspnr_cli.interop import jani
    from gspnr_cli.planning.planner import solve
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    ours = solve(net, "average", epsilon=1e-9)
    text = jani.dumps(jani.to_jani(net, ours.states.markings.max(axis=0).tolist(), dead_reachable=False))
    path = tmp_path / "sf.jani"
    path.write_text(text, encoding="utf-8")
    model, props = stormpy.parse_jani_model(str(path))
    prop = [p for p in props if p.get_name() == "average_max"]
    built = stormpy.build_model(model, prop)
    assert built.nr_states == ours.states.n_states == 192_885
    r = stormpy.model_checking(built, prop[0], environment=_storm_env())
    assert close(ours.summary["value"], float(r.get_value_vector()[built.initial_states[0]]))


@pytest.mark.parametrize("name", SHARED)
def test_jani_shared_data_matches_ours(name, tmp_path):
    net = import_net(_shared(name))
    if net.n_places > 60:  # Gluconeogenesi: 86 places, no rewards
        pytest.skip("large net without rewards")
    # the imported nets have no rewards: give some, so the values say something
    from gspnr_cli.io.sidecar import net_defs
    p, t, a = net_defs(net)
    tr = {n: float(1 + i % 3) for i, n in enumerate(net.transitions)}
    pr = {n: 0.5 for n in net.places[::2]}
    rich = build_net(p, t, a, pr, {net.places[-1]: 2.0}, tr, name=net.name)
    _compare_jani(rich, tmp_path)


def test_jani_every_feature(tmp_path):
    checked = _compare_jani(_tricky_net(), tmp_path)
    assert checked.get("average")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(net=random_nets())
def test_jani_random_nets_match_ours(net, tmp_path_factory):
    pytest.importorskip("stormpy")
    ss = explore_or_refused(net, token_bound=6, max_states=2000)
    if ss is None:
        return  # unbounded, too big, or a timeless trap: recorded
    _compare_jani(net, tmp_path_factory.mktemp("jani"), ss)


def live_net(seed: int):
    """A small random net whose transitions move tokens (so it is bounded and mostly live):
    every kind, priorities, weights, 1/2/infinite servers, weights 1-2, inhibitors, rewards
    of both signs."""
    rng = random.Random(seed)
    P, T = rng.randint(3, 6), rng.randint(3, 8)
    tokens = [0] * P
    for _ in range(rng.randint(2, 4)):
        tokens[rng.randrange(P)] += 1
    places = [PlaceDef(f"p{i}", tokens[i]) for i in range(P)]
    trans, arcs = [], []
    for j in range(T):
        name = f"t{j}"
        kind = rng.choice(["action", "random", "timed", "timed"])
        if kind == "timed":
            trans.append(TransitionDef(name, "timed", rate=rng.choice([0.5, 1.0, 2.0, 3.5]),
                                       servers=rng.choice([INFINITE, 1, 2])))
        else:
            trans.append(TransitionDef(name, kind, weight=rng.choice([0.5, 1.0, 3.0]) if kind == "random" else None,
                                       priority=rng.choice([1, 1, 2])))
        ins = rng.sample(range(P), rng.choice([1, 1, 2]))
        w_in = [rng.choice([1, 1, 1, 2]) for _ in ins]
        for p, w in zip(ins, w_in):
            arcs.append(ArcDef(f"p{p}", name, "in", w))
        left, outs = sum(w_in), {}
        while left:
            p = rng.randrange(P)
            k = rng.randint(1, left)
            outs[p] = outs.get(p, 0) + k
            left -= k
        for p, w in outs.items():
            arcs.append(ArcDef(f"p{p}", name, "out", w))
        if rng.random() < 0.2:
            arcs.append(ArcDef(f"p{rng.randrange(P)}", name, "inhibitor", rng.choice([1, 2])))
    drained = {a.place for a in arcs if a.direction == "in" and a.weight == 1}
    for i in range(P):  # mostly live: every place can be left one token at a time
        if f"p{i}" not in drained and rng.random() < 0.9:
            name = f"d{i}"
            trans.append(TransitionDef(name, "timed", rate=rng.choice([0.5, 1.0, 2.0]), servers=rng.choice([INFINITE, 1])))
            arcs += [ArcDef(f"p{i}", name, "in"), ArcDef(f"p{(i + rng.randint(1, P - 1)) % P}", name, "out")]
    pr = {f"p{rng.randrange(P)}": rng.choice([-1.0, 0.5, 2.0])}
    prt = {f"p{rng.randrange(P)}": rng.choice([-0.5, 1.0])} if rng.random() < 0.5 else {}
    tr = {f"t{rng.randrange(T)}": rng.choice([-3.0, 1.0, 5.0]) for _ in range(rng.randint(0, 2))}
    return build_net(places, trans, arcs, pr, prt, tr, name=f"live{seed}")


def test_jani_few_dozen_random_live_nets_match_ours(tmp_path):
    pytest.importorskip("stormpy")
    seen = {"average": 0, "total": 0, "time": 0, "mixed": 0}
    for seed in range(48):
        net = live_net(seed)
        try:
            ss = explore(net)
        except GspnrError:
            continue  # a timeless trap
        try:
            checked = _compare_jani(net, tmp_path / str(seed), ss)
        except AssertionError as e:
            raise AssertionError(f"seed {seed}: {e}") from None
        for k in checked:
            if k in seen:
                seen[k] += 1
        c = ss.counts()
        seen["mixed"] += bool(checked.get("average") and c["vanishing"] and c["tangible"])
    # the sample is not trivial: most nets are checked, with vanishing and tangible markings
    assert seen["average"] >= 30 and seen["mixed"] >= 12 and seen["total"] >= 5 and seen["time"] >= 3, seen


def test_jani_structure():
    from gspnr_cli.interop import jani
    net = _tricky_net()
    model = jani.to_jani(net)
    assert model["type"] == "ma"
    var = {v["name"]: v for v in model["variables"]}
    names = jani.variable_names(net)
    assert names["C<1>"] == "p_C_1_" and names["r.Looks_like_resource"] == "p_r_Looks_like_resource"
    ss = explore(net)
    for i, p in enumerate(net.places):
        v = var[names[p]]
        assert v["type"]["kind"] == "bounded" and v["type"]["upper-bound"] == int(ss.markings[:, i].max())
        assert v["initial-value"] == int(net.initial[i])
    assert [a["name"] for a in model["actions"]] == ["go-A"]
    props = [p["name"] for p in model["properties"]]
    assert props[:4] == ["average_max", "average_min", "total_max", "total_min"]
    assert json.loads(jani.dumps(model)) == model


# --- sidecar -----------------------------------------------------------------------------------------

def test_sidecar_text_reads_back_exactly():
    net = _tricky_net()
    text = sidecar_text(net)
    assert "value: 1.0e-07, per_token: true" in text  # not '1e-07', which YAML 1.1 reads as a string
    side = parse_sidecar(parse("s.yaml", text))
    assert side.net_id == net.net_id
    assert apply_sidecar(net, side).net_id == net.net_id


def test_sidecar_globs_and_defaults(tmp_path):
    net = import_net(str(ROOT / "examples/picking.PNPRO"))
    src = parse("s.yaml", "rewards:\n  - {place: 'P*', value: 1}\n  - {transition: Delivered, value: 5}\n")
    got = apply_sidecar(net, parse_sidecar(src))
    assert got.place_reward[got.place_index["Picking"]] == 1.0
    assert got.transition_reward[got.transition_index["Delivered"]] == 5.0
    assert got.role[got.place_index["r.DropFree"]] == RESOURCE  # the r. reading stays without resources:
    src = parse("s.yaml", "resources: [Resting]\nclasses: {picker: [Dock, Picking, Carrying, r.DropFree]}\n")
    got = apply_sidecar(net, parse_sidecar(src))
    assert got.role[got.place_index["Resting"]] == RESOURCE
    assert got.place_class[got.place_index["r.DropFree"]] == "picker"


@pytest.mark.parametrize("text, message", [
    ("rewards:\n  - {place: Nowhere, value: 1}\n", r"s.yaml:2:5: reward place 'Nowhere' matches no place"),
    ("rewards:\n  - {place: StartPick, value: 1}\n", r"reward place 'StartPick' is a transition"),
    ("classes: {a: [Dock, Ghost]}\n", r"classes: a: 'Ghost' is no place of the net"),
    ("classes: {a: [Dock], b: [Dock]}\n", r"'Dock' is in two classes \('a' and 'b'\)"),
    ("classes: {a: [Dock, r.DropFree]}\n", r"'r.DropFree' is a resource place"),
    ("classes: {a: [Dock]}\n", r"robot place '(Carrying|Picking|Resting)' is in no class"),
    ("resources: [StartPick]\n", r"resources: 'StartPick' is a transition"),
    ("kind: mission\n", r"kind: expected 'rewards'"),
    ("rewards: 3\n", r"rewards"),
    ("- a\n", r"not a rewards sidecar"),
])
def test_sidecar_errors(text, message):
    net = import_net(str(ROOT / "examples/picking.PNPRO"))
    with pytest.raises(GspnrError, match=message):
        apply_sidecar(net, parse_sidecar(parse("s.yaml", text)))


def test_pnml_toolspecific_errors_are_located(tmp_path):
    text = pnml_text(load_net(str(ROOT / "models/navigation.yaml")), "pipe")
    bad = text.replace('{place: "NavigatingL1-L3"', '{place: "Nowhere"')
    path = tmp_path / "bad.pnml"
    path.write_text(bad, encoding="utf-8")
    line = next(i + 1 for i, s in enumerate(bad.splitlines()) if "Nowhere" in s)
    with pytest.raises(GspnrError) as e:
        import_net(str(path))
    assert str(e.value) == (f"{path}:{line}: <toolspecific tool=\"gspnr\">: reward place 'Nowhere' matches no "
                            f"place of the net")


# --- GreatSPN .net/.def reader ---------------------------------------------------------------------------

NET = """|0|
a comment line (GreatSPN keeps the net's description here)
|
f 1 3 1 3 2 0 0
N 2 1.0 1.0 0
P1 -1 1.0 1.0 1.2 1.2 0
P2 0 2.0 1.0 2.2 1.2 0
P3 0 3.0 1.0 3.2 1.2 0
lam 0.25 1.0 3.0 0
G1 0.0 0.0 1
G2 0.0 0.0 3
t1 -1 0 0 1 0 1.5 2.0 1.5 2.5 1.5 1.5 0
   2 1 1 0
1.2 2.2
   1
   1 2 0 0
   1
   1 3 0 0
i1 0.0 1 2 1 0 2.5 2.0 2.5 2.5 2.5 1.5 0
   1 2 0 0
   1
   1 3 0 0
   0
i2 1.5 1 1 1 0 2.5 2.0 2.5 2.5 2.5 1.5 0
   -1 3 0 0
   1
   1 1 0 0
   0
"""


def _write(tmp_path: Path, text: str, defs: str | None = "|256\n%\n|\n") -> Path:
    p = tmp_path / "m.net"
    p.write_text(text, encoding="utf-8")
    if defs is not None:
        (tmp_path / "m.def").write_text(defs, encoding="utf-8")
    return p


def test_greatspn_reader(tmp_path):
    net = import_net(str(_write(tmp_path, NET)))
    assert net.name == "m"
    assert dict(zip(net.places, net.initial.tolist())) == {"P1": 2, "P2": 0, "P3": 0}  # marking parameter N
    t1, i1, i2 = (net.transition_index[n] for n in ("t1", "i1", "i2"))
    assert net.kind[t1] == TIMED and net.rate[t1] == 0.25 and net.servers[t1] == INFINITE  # rate parameter lam
    assert net.pre[t1, net.place_index["P1"]] == 2 and net.inhibit[t1, net.place_index["P3"]] == 1
    assert net.kind[i1] == ACTION and net.priority[i1] == 3  # weight 0 in group G2 (priority 3)
    assert net.kind[i2] == RANDOM and net.weight[i2] == 1.5 and net.priority[i2] == 1
    assert net.pre[i2, net.place_index["P3"]] == 1  # a negative multiplicity: a 'broken' arc
    over = import_net(str(tmp_path / "m.def"), constants={"N": 4, "lam": 2})  # the .def names the pair too
    assert over.initial[over.place_index["P1"]] == 4 and over.rate[over.transition_index["t1"]] == 2.0
    with pytest.raises(GspnrError, match=r"m.net: const K: the file declares no parameter 'K' \(declared: N, lam\)") as e:
        import_net(str(tmp_path / "m.net"), constants={"K": 1})
    assert "m.net: --const K: the file declares" in e.value.as_options()  # the command line's words
    assert import_net(str(_write(tmp_path, NET, defs=None))).net_id == net.net_id  # no .def: fine


def test_greatspn_writer_layout(tmp_path):
    net = _tricky_net()
    text = net_text(net)
    lines = text.splitlines()
    assert lines[:3] == ["|0|", "|", "f 0 5 0 6 2 0 0"]
    names = [line.split()[0] for line in lines[3 + 5 + 2:] if line and not line.startswith(" ")]
    assert names == ["back", "fly", "land", "drop", "pick", "go-A"]  # timed, then by priority
    assert import_greatspn(str(_write(tmp_path, text))).canonical()["transitions"] == net.canonical()["transitions"]


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("   1 2 0 0\n   1\n   1 3 0 0\n   0\ni2", "   1 9 0 0\n   1\n   1 3 0 0\n   0\ni2"),
     r"m.net:20: transition 'i1': arc to unknown place #9 \(the file has 3 places\)"),
    (lambda s: s.replace("P3 0 3.0", "P2 0 3.0"), r"m.net:8: place 'P2': the name is already used by a place"),
    (lambda s: s.replace("i2 1.5", "P1 1.5"), r"m.net:\d+: transition 'P1': the name is already used by a place"),
    (lambda s: s.replace("P2 0 2.0 1.0 2.2 1.2 0", "P2 0 2.0 1.0 2.2 1.2 0 2.0 2.0 C"),
     r"place 'P2': coloured places"),
    (lambda s: s.replace("t1 -1 0 0", "t1 -5.100000e+02 1 0"), r"transition 't1': a marking-dependent delay"),
    (lambda s: s.replace("t1 -1 0 0", "t1 1.0 0 127"), r"deterministic or general transitions"),
    (lambda s: s.replace("t1 -1 0 0", "t1 -7 0 0"), r"names rate parameter #7, but the file has 1"),
    (lambda s: s.replace("t1 -1 0 0", "t1 1.0 -2 0"), r"load-dependent rates"),
    (lambda s: s.replace("i1 0.0 1 2", "i1 0.0 1 5"), r"priority group 5 does not exist"),
    (lambda s: s.replace("t1 -1 0 0 1 0 1.5 2.0 1.5 2.5 1.5 1.5 0", "t1 -1 0 0 1 0 1.5 2.0 1.5 2.5 1.5 1.5 0 1 1 [x]"),
     r"guards \(coloured nets\)"),
    (lambda s: s.replace("|0|", "|1|"), r"not a GreatSPN .net file"),
    (lambda s: s.rsplit("i2", 1)[0], r"unexpected end of file: expected a transition"),
    (lambda s: s + "junk\n", r"unexpected content after the last transition"),
    (lambda s: s.replace("P1 -1", "P1 -3"), r"marking -3 names marking parameter #3, but the file has 1"),
])
def test_greatspn_reader_refuses(tmp_path, edit, message):
    with pytest.raises(GspnrError, match=message):
        import_net(str(_write(tmp_path, edit(NET))))


def test_greatspn_def_with_colours_is_refused(tmp_path):
    with pytest.raises(GspnrError, match=r"m.def:4: colour or measure definition 'C' is not supported"):
        import_net(str(_write(tmp_path, NET, defs="|256\n%\n|\n(C c 1.0 1.0 (@c\nu a,b\n))\n")))


def test_greatspn_import_cli_errors_write_nothing(tmp_path):
    from gspnr_cli.cli import app
    bad = _write(tmp_path, NET.replace("   1 2 0 0\n   1\n   1 3 0 0\n   0\ni2", "   1 9 0 0\n   1\n   1 3 0 0\n   0\ni2"))
    out = tmp_path / "net.json"
    r = runner.invoke(app, ["import", str(bad), "-o", str(out)])
    assert r.exit_code == 2
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "arc to unknown place #9" in lines[0]
    assert not out.exists()
    ok = runner.invoke(app, ["import", str(_write(tmp_path, NET)), "-o", str(out)])
    assert ok.exit_code == 0, ok.output
    assert load_net(str(out)).net_id == import_net(str(tmp_path / "m.net")).net_id


# --- toolbox templates -----------------------------------------------------------------------------------

MAP = """kind: map
nodes:
  - {name: A, x: 0, y: 0}
  - {name: B, x: 10, y: 0}
  - C
edges:
  - {from: A, to: B, duration: 10, two_way: true}
  - {from: B, to: C, duration: 4}
"""


@pytest.mark.parametrize("project, pages", [
    ("homeclean_notimeouts.PNPRO", ["navigation", "mopping", "vacuuming"]),
    ("cpr_solar_farm_withglobalcounter.PNPRO", ["navigation", "inspection"]),
])
def test_toolbox_templates_compose(project, pages, tmp_path):
    from gspnr_cli.io import net_from_documents
    path = _shared(f"pnpro/{project}")
    result = import_templates(path)
    assert result.templates == pages
    assert templates_from_pnpro(path) == result.text
    mission = tmp_path / "templates.yaml"
    mission.write_text(result.text.replace("robots: []", "robots:\n  - {at: A, count: 2}"), encoding="utf-8")
    (tmp_path / "map.yaml").write_text(MAP, encoding="utf-8")
    doc = load_document(str(mission))
    assert doc.kind == "mission"
    net = net_from_documents(doc, load_document(str(tmp_path / "map.yaml"), expect="map"))
    # navigation per directed edge (A->B, B->A, B->C): Go_ actions, Arrived_ timed at 1/duration
    go = [t for t in net.transitions if t.startswith("Go_")]
    assert sorted(go) == ["Go_A_B", "Go_B_A", "Go_B_C"]
    assert all(net.kind[net.transition_index[t]] == ACTION for t in go)
    assert net.rate[net.transition_index["Arrived_A_B"]] == pytest.approx(0.1)
    assert net.rate[net.transition_index["Arrived_B_C"]] == pytest.approx(0.25)
    assert net.initial[net.place_index["A"]] == 2
    if "cpr" in project:
        assert all(net.initial[net.place_index[f"r.RequiredInspection{n}"]] == 1 for n in "ABC")
        assert net.role[net.place_index["r.InspectionsGlobal"]] == RESOURCE
        assert result.notes == ["page 'inspection': transition 'InspectedAll' has no input arc on its page (it "
                                "could fire forever): left out; add it under 'net:' with its arcs"]
        assert "# page 'inspection': transition 'InspectedAll'" in result.text
    else:
        assert net.kind[net.transition_index["Mop_C"]] == ACTION
        assert result.notes == []
    assert explore(net).n_states > 1


def test_templates_refuse_other_placeholders(tmp_path):
    p = tmp_path / "t.PNPRO"
    p.write_text('<project name="x"><gspn name="g"><nodes><place name="&lt;3&gt;"/>'
                 '<transition name="t" type="EXP"/></nodes><edges><arc head="t" kind="INPUT" tail="&lt;3&gt;"/>'
                 '</edges></gspn></project>', encoding="utf-8")
    with pytest.raises(GspnrError, match=r"page 'g': '<3>' has the placeholder <3>: only <1>"):
        import_templates(str(p))
    p.write_text('<pnml><net id="n"/></pnml>', encoding="utf-8")
    with pytest.raises(GspnrError, match=r"t.PNPRO:1:1: templates needs a GreatSPN project") as e:
        import_templates(str(p))
    assert "t.PNPRO:1:1: --templates needs a GreatSPN project" in e.value.as_options()


# --- the command -------------------------------------------------------------------------------------

def test_export_command_writes_the_net_and_its_sidecar(tmp_path):
    for fmt in ("pnpro", "pnml", "net", "jani"):
        out = tmp_path / f"nav{SUFFIX[fmt]}"
        r = runner.invoke(APP, ["export", str(ROOT / "models/navigation.yaml"), "-o", str(out)])
        assert r.exit_code == 0, r.output
        assert out.exists()
        assert (tmp_path / "nav.rewards.yaml").exists()  # written with the first (PNPRO) export
        assert "wrote" in r.output and ("rewards.yaml" in r.output) == (fmt != "jani")
    assert (tmp_path / "nav.def").read_text() == "|256\n%\n|\n"
    net = load_net(str(ROOT / "models/navigation.yaml"))
    back = apply_sidecar(import_net(str(tmp_path / "nav.PNPRO")), load_sidecar(str(tmp_path / "nav.rewards.yaml")))
    assert back.net_id == net.net_id
    # --format wins over the suffix; --no-rewards: no sidecar
    out = tmp_path / "x" / "n.xml"
    r = runner.invoke(APP, ["export", str(ROOT / "models/navigation.yaml"), "-o", str(out), "--format", "pnml-storm",
                            "--no-rewards"])
    assert r.exit_code == 0, r.output
    assert "inhibition" not in out.read_text() and "<text>1</text>" in out.read_text()
    assert not (tmp_path / "x" / "n.rewards.yaml").exists()
    assert "--no-rewards" in r.output
    # standard output
    r = runner.invoke(APP, ["export", str(ROOT / "models/navigation.yaml"), "-o", "-", "--format", "jani"])
    assert r.exit_code == 0 and json.loads(r.stdout)["type"] == "ma"


def test_export_command_accepts_imported_files(tmp_path):
    out = tmp_path / "p.net"
    r = runner.invoke(APP, ["export", str(ROOT / "examples/picking.PNPRO"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert import_net(str(out)).net_id == import_net(str(ROOT / "examples/picking.PNPRO")).net_id


def _hand_net(tmp_path: Path, body: str) -> str:
    p = tmp_path / "hand.yaml"
    p.write_text("kind: net\n" + body, encoding="utf-8")
    return str(p)


@pytest.mark.parametrize("suffix, fmt, body, message", [
    (".pnml", None, "places: [{name: A, tokens: 1}, B]\ntransitions:\n  - {name: t, kind: timed, rate: 1, servers: 2, "
                    "in: [A], out: [B]}\n  - {name: u, kind: timed, rate: 1, in: [B], out: [A]}\n",
     "error: transition 't' has 2 servers, which PNML cannot hold"),
    (".pnml", None, "places: [{name: A, tokens: 1}, B]\ntransitions:\n  - {name: t, kind: timed, rate: 1, in: [A], "
                    "out: [B], inhibit: {B: 2}}\n  - {name: u, kind: timed, rate: 1, in: [B], out: [A]}\n",
     "error: inhibitor arc B -o t has weight 2, which PIPE's PNML cannot hold"),
    (".net", None, "places: [{name: 'A place', tokens: 1}, B]\ntransitions:\n  - {name: t, kind: timed, rate: 1, "
                   "in: ['A place'], out: [B]}\n  - {name: u, kind: timed, rate: 1, in: [B], out: ['A place']}\n",
     "error: place 'A place': its name has a blank, which a GreatSPN .net file cannot hold"),
    (".net", None, "places: [{name: 'A|x', tokens: 1}, B]\ntransitions:\n  - {name: t, kind: timed, rate: 1, "
                   "in: ['A|x'], out: [B]}\n  - {name: u, kind: timed, rate: 1, in: [B], out: ['A|x']}\n",
     "error: place 'A|x': its name has '|'"),
    (".txt", None, "places: [{name: A, tokens: 1}]\ntransitions:\n  - {name: t, kind: timed, rate: 1, in: [A], out: [A]}\n",
     "error: cannot tell the format from"),
    (".PNPRO", "gspn", "places: [{name: A, tokens: 1}]\ntransitions:\n  - {name: t, kind: timed, rate: 1, in: [A], "
                       "out: [A]}\n", "error: --format gspn: unknown format (use pnpro, pnml, pnml-storm, net, jani)"),
    (".PNPRO", None, "places: [{name: A, tokens: 1}]\ntransitions:\n  - {name: t, kind: timed, rate: -1, in: [A], "
                     "out: [A]}\n", "rate"),
])
def test_export_bad_input_one_line_exit_2_no_file(tmp_path, suffix, fmt, body, message):
    src = _hand_net(tmp_path, body)
    out = tmp_path / "out" / f"n{suffix}"
    args = ["export", src, "-o", str(out)] + (["--format", fmt] if fmt else [])
    r = runner.invoke(APP, args)
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_import_options_when_registered(tmp_path):
    """`gspnr import --rewards/--templates` (registered by cli/model.py): skipped until it is."""
    from gspnr_cli.cli import app
    help_text = runner.invoke(app, ["import", "--help"]).output
    if "--rewards" not in help_text or "--templates" not in help_text:
        pytest.skip("gspnr import has no --rewards/--templates yet")
    net = load_net(str(ROOT / "models/solar_farm.yaml"))
    out = tmp_path / "sf.PNPRO"
    export_files(net, "pnpro", out)
    r = runner.invoke(app, ["import", str(out), "--rewards", str(tmp_path / "sf.rewards.yaml"),
                            "-o", str(tmp_path / "back.json")])
    assert r.exit_code == 0, r.output
    assert load_net(str(tmp_path / "back.json")).net_id == net.net_id
    if SHARED_DATA.is_dir():
        r = runner.invoke(app, ["import", str(SHARED_DATA / "pnpro/homeclean_notimeouts.PNPRO"), "--templates",
                                "-o", str(tmp_path / "t.yaml")])
        assert r.exit_code == 0, r.output
        assert load_document(str(tmp_path / "t.yaml")).kind == "mission"
