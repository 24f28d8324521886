"""GreatSPN (.PNPRO) and PNML (PIPE, Storm) importers: the reachable-marking counts of every
public model in ../shared/data/README.md, each format quirk on small inline files, bad input
(one located line, exit 2), and the loader / `gspnr import` wiring."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from gspnr_cli.cli import app
from gspnr_cli.errors import GspnrError

from conftest import ROOT
from gspnr_cli.io import load_document, load_net
from gspnr_cli.io.pnml import import_pnml
from gspnr_cli.io.imports import import_net
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, RESOURCE, ROBOT, TIMED
from gspnr_cli.planning.reachability import explore

runner = CliRunner()

# file, constants, places, transitions, markings, vanishing, tangible, dead: README.md's table
README_ROWS = [
    ("pnpro/Philosophers4.PNPRO", "", 16, 12, 34, 0, 33, 1),
    ("pnpro/Gluconeogenesi.PNPRO", "", 86, 113, 59, 0, 59, 0),
    ("pnpro/ReaderWriter.PNPRO", "(file's own)", 7, 7, 80, 49, 31, 0),
    ("pnpro/FlexibleManufacturingSystem.PNPRO", "N=2 t=1", 22, 18, 583, 324, 259, 0),
    ("pnpro/FlexibleManufacturingSystem.PNPRO", "N=4 t=1", 22, 18, 3874, 2414, 1460, 0),
    ("pnpro/test_toMDP_without_WAITS.PNPRO", "", 3, 5, 3, 2, 1, 0),
    ("pnpro/execution.PNPRO", "", 5, 4, 7, 3, 0, 4),
    ("pnml/gspn1.pnml", "", 5, 5, 9, 6, 3, 0),
    ("pnml/gspn2.pnml", "", 3, 5, 3, 1, 2, 0),
    ("pnml/fms.pnml", "", 22, 20, 108, 54, 54, 0),
    ("pnml/simple_vanishing.pnml", "", 8, 7, 8, 3, 1, 4),
    ("pnml/tiny01.pnml", "", 7, 5, 7, 3, 2, 2),
    ("pnml/gspnr_toolbox_PIPE_example.xml", "", 7, 8, 23, 13, 10, 0),
]


def _constants(cell: str) -> dict[str, str]:
    """'N=2 t=1' -> {'N': '2', 't': '1'}; '' and '(file's own)' -> {}."""
    return dict(item.split("=", 1) for item in cell.split() if "=" in item)


def _readme_table(text: str) -> list[tuple]:
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0] not in ("file", "") and not set(cells[0]) <= {"-"}:
            rows.append((cells[0], cells[1], *map(int, cells[2:])))
    return rows


def test_rows_are_the_readme_table(shared_data):
    # every row of the README is tested below (and nothing else is passed off as one)
    assert _readme_table((shared_data / "README.md").read_text(encoding="utf-8")) == README_ROWS


@pytest.mark.parametrize("row", README_ROWS, ids=[f"{r[0]}{'[' + r[1] + ']' if '=' in r[1] else ''}"
                                                  for r in README_ROWS])
def test_readme_counts(shared_data, row):
    path, consts, places, transitions, markings, vanishing, tangible, dead = row
    net = import_net(str(shared_data / path), constants=_constants(consts))
    assert (net.n_places, net.n_transitions) == (places, transitions)
    assert explore(net).counts() == {"markings": markings, "vanishing": vanishing, "tangible": tangible,
                                     "dead": dead}


def test_file_constants_and_overrides(shared_data):
    fms = str(shared_data / "pnpro/FlexibleManufacturingSystem.PNPRO")
    default = import_net(fms)  # template N has last-binding 3
    assert default.initial[default.place_index["Pallets"]] == 3
    assert default.provenance["imported"]["constants"]["N"] == 3
    four = import_net(fms, constants={"N": 4, "t": 1})
    assert four.initial[four.place_index["Pallets"]] == 4
    assert four.provenance["imported"]["constants"] == {**default.provenance["imported"]["constants"],
                                                        "N": 4, "t": 1}
    assert four.rate[four.transition_index["ew1"]] == pytest.approx(1.2)  # <constant lambda1 value=1.2>
    rw = import_net(str(shared_data / "pnpro/ReaderWriter.PNPRO"))
    assert rw.pre[rw.transition_index["is_read"], rw.place_index["Choice"]] == 1  # template K last-binding 1
    assert rw.inhibit[rw.transition_index["startWrite"], rw.place_index["Reading"]] == 1
    assert rw.rate[rw.transition_index["arrival"]] == 1.0  # EXP without delay: GreatSPN's default rate
    k2 = import_net(str(shared_data / "pnpro/ReaderWriter.PNPRO"), constants={"K": "2"})
    assert k2.pre[k2.transition_index["is_read"], k2.place_index["Choice"]] == 2


def test_toolbox_conventions(shared_data):
    ex = import_net(str(shared_data / "pnpro/execution.PNPRO"))
    kinds = dict(zip(ex.transitions, ex.kind.tolist()))
    assert kinds == {"t0": RANDOM, "t1": ACTION, "t2": ACTION, "T0": TIMED}  # weight="0": action
    assert ex.rate[ex.transition_index["T0"]] == 10.0  # delay is the rate
    assert ex.servers[ex.transition_index["T0"]] == INFINITE  # nservers absent
    assert ex.pre[ex.transition_index["t2"], ex.place_index["P0"]] == 2  # mult="2"


def test_template_pages(shared_data):
    path = str(shared_data / "pnpro/cpr_solar_farm_withglobalcounter.PNPRO")
    with pytest.raises(GspnrError, match=r"2 GSPN pages \('navigation', 'inspection'\): choose one with page NAME "
                                         r"\(import_net\(FILE, page=NAME\)\)$") as info:
        import_net(path)  # the library names its parameter, the command line its option and command
    assert info.value.as_options().endswith(": choose one with --page NAME (gspnr import FILE --page NAME -o net.json)")
    nav = import_net(path, page="navigation")
    assert nav.name == "navigation"
    assert nav.places == ("<1>", "<2>", "Navigating_<1>_<2>")
    assert nav.transitions == ("Arrived_<1>_<2>", "Go_<1>_<2>")
    insp = import_net(path, page="inspection")
    roles = dict(zip(insp.places, insp.role.tolist()))
    assert roles == {"<1>": ROBOT, "Inspecting_<1>": ROBOT, "r.InspectionsGlobal": RESOURCE,
                     "r.RequiredInspection<1>": RESOURCE}
    assert insp.initial[insp.place_index["r.RequiredInspection<1>"]] == 1
    with pytest.raises(GspnrError, match=r": page mop: no such GSPN page \(pages: 'navigation', 'inspection'\)") as e:
        import_net(path, page="mop")
    assert ": --page mop: no such GSPN page" in e.value.as_options()  # the command line names its option


def test_provenance_and_determinism(shared_data, tmp_path):
    path = shared_data / "pnml/gspn1.pnml"
    net = import_net(str(path))
    assert net.provenance["sources"] == [{"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}]
    assert net.provenance["imported"]["format"] == "PNML"
    assert net.places == ("P1", "P2", "P3", "P4", "P5")  # PIPE's <name>, not the ids P0..P4
    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    for out in (out1, out2):
        r = runner.invoke(app, ["import", str(path), "-o", str(out)])
        assert r.exit_code == 0, r.output
    assert out1.read_bytes() == out2.read_bytes()
    again = load_net(str(out1))
    assert again.net_id == net.net_id and explore(again).counts()["markings"] == 9


# --- inline snippets: PNPRO ----------------------------------------------------------------------

def pnpro(tmp_path: Path, nodes: str, edges: str = "", pages: str | None = None, name: str = "t.PNPRO") -> str:
    body = pages if pages is not None else f'<gspn name="G"><nodes>{nodes}</nodes><edges>{edges}</edges></gspn>'
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<project name="x" version="121">\n{body}\n</project>\n',
                 encoding="utf-8")
    return str(p)


def test_pnpro_immediate_weights_and_priority(tmp_path):
    net = import_net(pnpro(tmp_path, """
        <place name="P" marking="1"/><place name="Q"/>
        <transition name="act" type="IMM" weight="0" priority="2"/>
        <transition name="rnd" type="IMM" weight="2.5"/>
        <transition name="dflt" type="IMM"/>""", """
        <arc head="act" tail="P" kind="INPUT"/><arc head="Q" tail="act" kind="OUTPUT"/>
        <arc head="rnd" tail="P" kind="INPUT"/><arc head="dflt" tail="P" kind="INPUT"/>"""))
    t = net.transition_index
    assert net.kind[t["act"]] == ACTION and net.priority[t["act"]] == 2
    assert net.kind[t["rnd"]] == RANDOM and net.weight[t["rnd"]] == 2.5 and net.priority[t["rnd"]] == 1
    assert net.kind[t["dflt"]] == RANDOM and net.weight[t["dflt"]] == 1.0


def test_pnpro_rates_and_servers(tmp_path):
    net = import_net(pnpro(tmp_path, """
        <place name="P" marking="3"/>
        <transition name="inf" type="EXP" delay="4" nservers-x="0.5"/>
        <transition name="one" type="EXP" delay="2" nservers="Single"/>
        <transition name="three" type="EXP" nservers="3"/>
        <transition name="many" type="EXP" delay="0.5" nservers="Infinite"/>""",
        "".join(f'<arc head="{t}" tail="P" kind="INPUT"/>' for t in ("inf", "one", "three", "many"))))
    t = net.transition_index
    assert net.rate[t["inf"]] == 4.0 and net.servers[t["inf"]] == INFINITE
    assert net.servers[t["one"]] == 1
    assert net.servers[t["three"]] == 3 and net.rate[t["three"]] == 1.0  # GreatSPN's default delay
    assert net.rate[t["many"]] == 0.5 and net.servers[t["many"]] == INFINITE


def test_pnpro_constants_templates_and_expressions(tmp_path):
    path = pnpro(tmp_path, """
        <constant consttype="INTEGER" name="N" value="2"/>
        <constant consttype="REAL" name="lambda" value="N/4"/>
        <template name="K" type="INTEGER" last-binding="3"/>
        <place name="P" marking="N*(K+1)"/><place name="Q"/>
        <transition name="T" type="EXP" delay="lambda"/>""",
        '<arc head="T" tail="P" kind="INPUT" mult="K"/><arc head="Q" tail="T" kind="OUTPUT" mult="N - 1"/>')
    net = import_net(path)
    P, T = net.place_index["P"], net.transition_index["T"]
    assert net.initial[P] == 8 and net.rate[T] == 0.5  # 'lambda' is a name, not a keyword
    assert net.pre[T, P] == 3 and net.post[T, net.place_index["Q"]] == 1
    over = import_net(path, constants={"K": 1, "N": "4"})
    assert over.initial[P] == 8 and over.pre[T, P] == 1 and over.rate[T] == 1.0
    assert over.provenance["imported"]["constants"] == {"K": 1, "N": 4, "lambda": 1}


def test_pnpro_template_without_value(tmp_path):
    path = pnpro(tmp_path, '<template name="N" type="INTEGER"/><place name="P" marking="N"/>'
                           '<transition name="T" type="EXP"/>', '<arc head="T" tail="P" kind="INPUT"/>')
    with pytest.raises(GspnrError, match=r":3:\d+: template 'N' has no value .*: give one with const N=VALUE") as e:
        import_net(path)
    assert e.value.as_options().endswith("give one with --const N=VALUE")
    assert import_net(path, constants={"N": 5}).initial[0] == 5


def test_given_constant_errors_name_the_parameter(tmp_path):
    """A bad value given for a constant names the reader's parameter (``const N``); the command
    line shows it as its option (``--const N``), located in the file either way."""
    path = pnpro(tmp_path, '<template name="N" type="INTEGER"/><place name="P" marking="N"/>'
                           '<transition name="T" type="EXP"/>', '<arc head="T" tail="P" kind="INPUT"/>')
    for given, problem in (("2.5", "INTEGER constant 'N' has the value 2.5"), ("abc", "unknown constant 'abc'"),
                           ("N", "constants refer to each other in a cycle (N -> N)"),
                           ("1/0", "division by zero in '1/0'")):
        with pytest.raises(GspnrError) as e:
            import_net(path, constants={"N": given})
        assert str(e.value).startswith(f"{path}: const N: {problem}"), str(e.value)
        assert e.value.as_options().startswith(f"{path}: --const N: {problem}")


def test_pnpro_v100_arcs_and_inhibitors(tmp_path):
    # editor v.100: type=/multiplicity=; an arc outside <edges>; an inhibitor arc with a weight
    body = """<gspn name="old"><nodes>
        <place name="A" marking="2"/><place name="B"/><place name="C"/>
        <transition name="T" type="EXP" delay="1.0" nservers="Infinite"/>
        <arc head="T" tail="A" type="INPUT" multiplicity="2" broken="false"/></nodes>
        <edges><arc head="B" tail="T" type="OUTPUT" multiplicity="3"/>
        <arc head="T" tail="C" kind="INHIBITOR" mult="2"/></edges></gspn>"""
    net = import_net(pnpro(tmp_path, "", pages=body))
    p, t = net.place_index, net.transition_index["T"]
    assert net.pre[t, p["A"]] == 2 and net.post[t, p["B"]] == 3 and net.inhibit[t, p["C"]] == 2
    assert explore(net).counts() == {"markings": 2, "vanishing": 0, "tangible": 1, "dead": 1}


def test_pnpro_parallel_arcs(tmp_path):
    net = import_net(pnpro(tmp_path, '<place name="P" marking="3"/><place name="I"/><transition name="T" type="EXP"/>',
                           '<arc head="T" tail="P" kind="INPUT"/><arc head="T" tail="P" kind="INPUT" mult="2"/>'
                           '<arc head="T" tail="I" kind="INHIBITOR" mult="3"/><arc head="T" tail="I" kind="INHIBITOR"/>'))
    t, p = net.transition_index["T"], net.place_index
    assert net.pre[t, p["P"]] == 3 and net.inhibit[t, p["I"]] == 1


def test_pnpro_page_choice(tmp_path):
    pages = ('<gspn name="a"><nodes><place name="X" marking="1"/><transition name="T" type="EXP"/></nodes>'
             '<edges><arc head="T" tail="X" kind="INPUT"/></edges></gspn>'
             '<gspn name="b"><nodes><place name="Y" marking="2"/><transition name="U" type="IMM"/></nodes>'
             '<edges><arc head="U" tail="Y" kind="INPUT"/></edges></gspn>')
    path = pnpro(tmp_path, "", pages=pages)
    with pytest.raises(GspnrError, match=r"2 GSPN pages \('a', 'b'\)"):
        import_net(path)
    b = import_net(path, page="b")
    assert b.name == "b" and b.places == ("Y",) and b.provenance["imported"]["page"] == "b"
    assert import_net(path, page="a").places == ("X",)


# --- inline snippets: PNML -----------------------------------------------------------------------

def pnml(tmp_path: Path, body: str, name: str = "t.pnml") -> str:
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0" encoding="iso-8859-1"?>\n<pnml>\n<net id="N1">\n{body}\n</net>\n</pnml>\n',
                 encoding="latin-1")
    return str(p)


def _place(pid: str, marking: str | None = None, name: str | None = None) -> str:
    m = f"<initialMarking><value>{marking}</value></initialMarking>" if marking is not None else ""
    n = f"<name><value>{name}</value></name>" if name is not None else ""
    return f'<place id="{pid}">{n}{m}</place>'


def _trans(tid: str, timed: bool, rate: str | None = "1.0", extra: str = "") -> str:
    r = f"<rate><value>{rate}</value></rate>" if rate is not None else ""
    return f'<transition id="{tid}">{r}<timed><value>{"true" if timed else "false"}</value></timed>{extra}</transition>'


def _arc(src: str, dst: str, weight: str | None = "Default,1", kind: str | None = "normal") -> str:
    w = f"<inscription><value>{weight}</value></inscription>" if weight is not None else ""
    k = f'<type value="{kind}"/>' if kind is not None else ""
    return f'<arc id="{src} to {dst}" source="{src}" target="{dst}">{w}{k}</arc>'


def test_pnml_values_and_kinds(tmp_path):
    net = import_pnml(pnml(tmp_path, "".join([
        _place("a", "Default,3"), _place("b", "2"), _place("c", ""), _place("d"),
        _trans("imm", False, "4.0", "<priority><value>2</value></priority>"),
        _trans("ctl", False, "0"),
        _trans("tim", True, "0.25", "<infiniteServer><value>true</value></infiniteServer>"),
        _trans("one", True, "3", "<infiniteServer><value>false</value></infiniteServer>"),
        _trans("dflt", True, "2"),
        _arc("a", "imm", "Default,2"), _arc("imm", "c", "3", kind=None), _arc("b", "ctl", None),
        _arc("d", "tim"), _arc("a", "one"), _arc("b", "dflt")])))
    p, t = net.place_index, net.transition_index
    assert net.initial.tolist() == [3, 2, 0, 0]  # Default,N / N / empty / absent
    assert net.kind[t["imm"]] == RANDOM and net.weight[t["imm"]] == 4.0 and net.priority[t["imm"]] == 2
    assert net.kind[t["ctl"]] == ACTION
    assert net.kind[t["tim"]] == TIMED and net.rate[t["tim"]] == 0.25 and net.servers[t["tim"]] == INFINITE
    assert net.servers[t["one"]] == 1 and net.servers[t["dflt"]] == 1  # PIPE's / Storm's default
    assert net.pre[t["imm"], p["a"]] == 2 and net.post[t["imm"], p["c"]] == 3 and net.pre[t["ctl"], p["b"]] == 1


@pytest.mark.parametrize("spelling", ["inhibitor", "inhibition"])
def test_pnml_inhibitor(tmp_path, spelling):
    net = import_pnml(pnml(tmp_path, "".join([
        _place("p", "1"), _place("q", "Default,2"), _place("r"), _trans("t", True),
        _arc("p", "t"), _arc("t", "r"), _arc("q", "t", "Default,2", spelling)])))
    t, p = net.transition_index["t"], net.place_index
    assert net.inhibit[t, p["q"]] == 2 and net.pre[t, p["q"]] == 0
    assert explore(net).counts() == {"markings": 1, "vanishing": 0, "tangible": 0, "dead": 1}


def test_pnml_storm_dialect(tmp_path):
    # ids only (the net's name is the file's stem), no XML declaration, priority as <text>, tabs
    p = tmp_path / "storm.pnml"
    p.write_text('<pnml>\n\t<net id="s">\n\t\t<place id="p1"><initialMarking><value>Default,1</value>'
                 '</initialMarking></place>\n\t\t<place id="p2"/>\n' + _trans("t1", False, "2", "<priority>"
                 "<text>3</text></priority>") + "\n" + _arc("p1", "t1") + _arc("t1", "p2") + "\n\t</net>\n</pnml>",
                 encoding="utf-8")
    net = import_pnml(str(p))
    assert net.name == "storm" and net.places == ("p1", "p2")
    assert net.priority[net.transition_index["t1"]] == 3 and net.weight[0] == 2.0


def test_pnml_names_fall_back_to_ids_on_collision(tmp_path):
    net = import_pnml(pnml(tmp_path, _place("P0", "1", "X") + _place("P1", "0", "X") + _trans("T0", True)
                           + _arc("P0", "T0") + _arc("T0", "P1")))
    assert net.places == ("P0", "P1") and net.transitions == ("T0",)


def test_pnml_constants(tmp_path):
    path = pnml(tmp_path, _place("p", "Default,N") + _trans("t", True, "mu*2") + _arc("p", "t"))
    net = import_pnml(path, constants={"N": 4, "mu": "0.5"})
    assert net.initial.tolist() == [4] and net.rate[0] == 1.0
    with pytest.raises(GspnrError, match=r": const k: no value in this file uses the constant 'k'") as e:
        import_pnml(path, constants={"N": 4, "mu": 1, "k": 2})
    assert ": --const k: no value" in e.value.as_options()


def test_loader_dispatch(shared_data, tmp_path):
    # every command loads through load_document / load_net: by suffix (any case) or by content
    src = (shared_data / "pnml/tiny01.pnml").read_bytes()
    for name in ("a.pnml", "b.XML", "c.net"):
        (tmp_path / name).write_bytes(src)
        doc = load_document(str(tmp_path / name))
        assert doc.kind == "pnml" and doc.model.n_places == 7
    pro = tmp_path / "d.pnpro"
    pro.write_bytes((shared_data / "pnpro/execution.PNPRO").read_bytes())
    assert load_net(str(pro)).n_transitions == 4
    with pytest.raises(GspnrError, match="expected a map file, got a pnpro file"):
        load_document(str(pro), expect="map")
    r = runner.invoke(app, ["info", "-", "--json"], input=src.decode())
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["places"] == 7


def test_cli_import(shared_data, tmp_path):
    out = tmp_path / "fms.json"
    r = runner.invoke(app, ["import", str(shared_data / "pnpro/FlexibleManufacturingSystem.PNPRO"),
                            "--const", "N=4", "--const", "t=1", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["places"] == 22 and summary["transitions"] == 18
    net = load_net(str(out))
    assert net.net_id == summary["net_id"] and explore(net).counts()["markings"] == 3874
    nav = runner.invoke(app, ["import", str(shared_data / "pnpro/homeclean_notimeouts.PNPRO"), "--page", "mopping"])
    assert nav.exit_code == 0, nav.output
    assert [p["name"] for p in json.loads(nav.stdout)["places"]] == ["<1>", "Mopping_<1>"]


# --- bad input: one located line, exit 2 -----------------------------------------------------------

def _one_line(r) -> str:
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


BAD_PNPRO = {
    "unknown constant": ('<place name="P" marking="M"/><transition name="T" type="EXP"/>',
                         '<arc head="T" tail="P" kind="INPUT"/>', r":4:\d+: place 'P': marking: unknown constant 'M'"),
    "arc to unknown node": ('<place name="P"/><transition name="T" type="EXP"/>',
                            '<arc head="T" tail="P" kind="INPUT"/>\n<arc head="Nope" tail="T" kind="OUTPUT"/>',
                            r":6:\d+: arc T->Nope: unknown place 'Nope'"),
    "arc between places": ('<place name="P"/><place name="Q"/>', '<arc head="Q" tail="P" kind="INPUT"/>',
                           r"arc P->Q: the head of an INPUT arc must be a transition, 'Q' is a place"),
    "empty delay": ('<place name="P"/><transition name="T" type="EXP" delay=""/>', "",
                    r":4:\d+: transition 'T': missing rate"),
    "zero rate": ('<place name="P"/><transition name="T" type="EXP" delay="0"/>', "",
                  r"transition 'T': delay \(rate\) must be > 0"),
    "negative weight": ('<place name="P"/><transition name="T" type="IMM" weight="-1"/>', "",
                        r"transition 'T': weight must be >= 0"),
    "fractional marking": ('<place name="P" marking="1.5"/>', "", r"place 'P': marking: must be an integer >= 0"),
    "zero multiplicity": ('<place name="P"/><transition name="T" type="EXP"/>',
                          '<arc head="T" tail="P" kind="INPUT" mult="0"/>', r"multiplicity: must be an integer >= 1"),
    "deterministic": ('<place name="P"/><transition name="T" type="DET" delay="1"/>', "",
                      r"transition type 'DET' is not supported"),
    "marking dependent": ('<place name="P"/><transition name="T" type="EXP" delay="#P*2"/>', "",
                          r"marking-dependent expression '#P\*2' is not supported"),
    "bad expression": ('<place name="P" marking="2 +"/>', "", r"incomplete expression '2 \+'"),
    "duplicate name": ('<place name="X"/><transition name="X" type="EXP"/>', "",
                       r"transition 'X': the name is already used by a place \(line 4\)"),
    "constant cycle": ('<constant name="A" value="B"/><constant name="B" value="A+1"/><place name="P" marking="A"/>',
                       "", r"cycle \(A -> B -> A\)"),
    "unknown arc kind": ('<place name="P"/><transition name="T" type="EXP"/>', '<arc head="T" tail="P" kind="READ"/>',
                         r"unknown arc kind 'READ'"),
}


@pytest.mark.parametrize("case", sorted(BAD_PNPRO))
def test_bad_pnpro(tmp_path, case):
    nodes, edges, pattern = BAD_PNPRO[case]
    path = pnpro(tmp_path, "\n" + nodes, "\n" + edges if edges else "")
    with pytest.raises(GspnrError) as exc:
        import_net(path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(path + ":"), msg
    assert re.search(pattern, msg), msg
    assert re.search(pattern, _one_line(runner.invoke(app, ["import", path])))
    assert re.search(pattern, _one_line(runner.invoke(app, ["info", path])))


BAD_PNML = {
    "missing rate": (_place("p", "1") + "\n" + _trans("t", True, None) + _arc("p", "t"),
                     r":5:\d+: transition 't': missing rate"),
    "empty rate": (_place("p", "1") + "\n" + _trans("t", True, "") + _arc("p", "t"), r"transition 't': missing rate"),
    "unknown node": (_place("p", "1") + _trans("t", True) + "\n" + _arc("p", "u"),
                     r":5:\d+: arc 'p to u': unknown place or transition 'u'"),
    "unknown constant": ("\n" + _place("p", "Default,K"), r":5:\d+: place 'p': initial marking: unknown constant 'K'"),
    "coloured tokens": (_place("p", "Default,1,Red,2"), r"tokens of several classes \(Default, Red\)"),
    "capacity": ('<place id="p"><capacity><value>2</value></capacity></place>', r"capacity 2 is not supported"),
    "no timed element": ('<place id="p"/><transition id="t"><rate><value>1</value></rate></transition>',
                         r"transition 't': no <timed> element"),
    "arc between places": (_place("p") + _place("q") + _arc("p", "q"), r"connects two places"),
    "reset arc": (_place("p") + _trans("t", True) + _arc("p", "t", kind="reset"), r"arc type 'reset' is not supported"),
    "inhibitor from transition": (_place("p") + _trans("t", True) + _arc("t", "p", kind="inhibitor"),
                                  r"an inhibitor arc goes from a place to a transition"),
}


@pytest.mark.parametrize("case", sorted(BAD_PNML))
def test_bad_pnml(tmp_path, case):
    body, pattern = BAD_PNML[case]
    path = pnml(tmp_path, body)
    with pytest.raises(GspnrError) as exc:
        import_net(path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(path + ":"), msg
    assert re.search(pattern, msg), msg
    assert re.search(pattern, _one_line(runner.invoke(app, ["import", path])))


@pytest.mark.parametrize("text,pattern", [
    ("kind: net\nplaces: []\n", r"t\.pnml:1:1: not an XML file"),
    ("hello", r"t\.pnml:1:1: not an XML file"),
    ("<pnml>\n<net id='a'>\n<place id='p'>\n</net>", r"t\.pnml:4:3: invalid XML: mismatched tag"),
    ("<pnml><net>", r"t\.pnml:1:12: invalid XML: no element found"),
    ('<?xml version="1.0"?>\n<!DOCTYPE pnml [<!ENTITY a "aaaa">]>\n<pnml/>', r"t\.pnml:2:\d+: DOCTYPE declarations are "
                                                                            r"not accepted"),
    ("<petrinet/>", r"t\.pnml:1:1: not a GreatSPN project or a PNML file: the root element is <petrinet>"),
    ("<pnml/>", r"the PNML file has no <net>"),
    ("<project><gspn name='a'/><gspn name='b'/></project>", r"2 GSPN pages \('a', 'b'\)"),
])
def test_bad_files(tmp_path, text, pattern):
    path = tmp_path / "t.pnml"
    path.write_text(text, encoding="utf-8")
    for cmd in (["import", str(path)], ["info", str(path)], ["validate", str(path)]):
        line = _one_line(runner.invoke(app, cmd))
        assert re.search(pattern, line), (cmd, line)


def test_bad_options(shared_data, tmp_path):
    fms = str(shared_data / "pnpro/FlexibleManufacturingSystem.PNPRO")
    cases = [(["--const", "N"], r"--const N: expected NAME=VALUE"),
             (["--const", "N=2", "--const", "N=3"], r"--const N: given twice"),
             (["--const", "Q=2"], r"--const Q: page 'FMS' declares no constant 'Q' \(declared: N, lambda1,"),
             (["--const", "N=2.5"], r"INTEGER constant 'N' has the value 2.5"),
             (["--page", "X"], r"--page X: no such GSPN page \(pages: 'FMS'\)"),
             (["--json"], r"--json prints a summary on stdout")]
    for args, pattern in cases:
        line = _one_line(runner.invoke(app, ["import", fms, *args]))
        assert re.search(pattern, line), (args, line)
    assert re.search(r"no such file", _one_line(runner.invoke(app, ["import", str(tmp_path / "nope.pnml")])))
    assert not list(tmp_path.iterdir())  # nothing written on errors


def test_counts_of_timed_servers_do_not_matter_but_rates_do(tmp_path):
    # the semantics the importer feeds to the MDP: infinite servers double the rate with 2 tokens
    from gspnr_cli.planning.reachability import explore as ex
    path = pnpro(tmp_path, '<place name="P" marking="2"/><place name="Q"/>'
                           '<transition name="T" type="EXP" delay="3"/>'
                           '<transition name="S" type="EXP" delay="3" nservers="1"/>',
                 '<arc head="T" tail="P" kind="INPUT"/><arc head="Q" tail="T" kind="OUTPUT"/>'
                 '<arc head="S" tail="P" kind="INPUT"/><arc head="Q" tail="S" kind="OUTPUT"/>')
    net = import_net(path)
    ss = ex(net)
    first = ss.src == 0
    mult = dict(zip((net.transitions[i] for i in ss.trans[first]), ss.mult[first].tolist()))
    assert mult == {"S": 1, "T": 2}
    assert np.isclose(net.rate[net.transition_index["T"]], 3.0)


def test_readme_picking_example_is_one_net_in_two_formats():
    """The README's import example: the GreatSPN project (its constant N = 2) and the PNML file
    are the same net (one net_id); setting N = 3 makes another net."""
    from gspnr_cli.io import load_net
    from gspnr_cli.io.imports import import_net

    pnpro = import_net(str(ROOT / "examples/picking.PNPRO"))
    pnml = load_net(str(ROOT / "examples/picking.pnml"))
    assert pnpro.net_id == pnml.net_id
    assert import_net(str(ROOT / "examples/picking.PNPRO"), constants={"N": "3"}).net_id != pnml.net_id
