"""gspnr sweep: parameter studies (docs/sweep.md): values equal independent solves, the same
results.csv bytes with any --jobs and on a Dask cluster, --resume, located study errors."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from conftest import run_gspnr

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable

STUDY = """\
kind: sweep
name: nav
base: {base}
seed: 3
vary:
  product:
    robots[0].count: [1, 2]
    edges.scale: [1.0, 2.0]
do:
  solve: {{objective: average}}
  evaluate: {{policies: [solved, random]}}
  simulate: {{policies: [solved], runs: 50, horizon: 200}}
"""


def gspnr_sweep(*args: str, cwd: Path = ROOT, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``gspnr sweep ARGS`` in a child process (conftest's runner: the cells run in processes of their own)."""
    return run_gspnr("sweep", *args, cwd=cwd, env=env)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("study")
    p = d / "nav.yaml"
    p.write_text(STUDY.format(base=ROOT / "models" / "navigation.yaml"))
    return p


@pytest.fixture(scope="module")
def run1(study, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "jobs1"
    r = gspnr_sweep(str(study), "-o", str(out), "--jobs", "1")
    assert r.returncode == 0, r.stderr
    return out


def test_values_equal_independent_solves(run1, tmp_path):
    res = json.loads((run1 / "results.json").read_text())
    assert [c["params"] for c in res["cells"]] == [
        {"robots[0].count": n, "edges.scale": s} for n in (1, 2) for s in (1.0, 2.0)]
    mission = yaml.safe_load((ROOT / "models" / "navigation.yaml").read_text())
    the_map = yaml.safe_load((ROOT / "maps" / "three_locations.yaml").read_text())
    for cell in res["cells"]:
        assert cell["status"] == "ok"
        n, scale = cell["params"]["robots[0].count"], cell["params"]["edges.scale"]
        m = json.loads(json.dumps(the_map))
        for e in m["edges"]:
            e["duration"] = e["duration"] * scale
        mi = json.loads(json.dumps(mission))
        mi["robots"][0]["count"] = n
        mi["map"] = f"map_{cell['cell']}.yaml"
        (tmp_path / mi["map"]).write_text(yaml.safe_dump(m))
        (tmp_path / f"mission_{cell['cell']}.yaml").write_text(yaml.safe_dump(mi))
        r = subprocess.run([PY, "-m", "gspnr_cli", "solve", f"mission_{cell['cell']}.yaml", "--objective", "average",
                            "--json"], check=False, cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        solved = json.loads(r.stdout)
        assert solved["net_id"] == cell["net_id"]
        assert solved["value"] == cell["metrics"]["solve.value"]  # exactly
        d = run1 / "cells" / cell["id"]
        assert {p.name for p in d.iterdir()} == {"net.json", "policy.npz", "summary.json"}
        assert json.loads((d / "summary.json").read_text())["net_id"] == cell["net_id"]
    csv_lines = (run1 / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("cell,id,robots[0].count,edges.scale,seed,status,")
    # the metrics in results.csv are results.json's rounded to 12 significant digits (no float noise)
    header, *rows = [line.split(",") for line in csv_lines]
    col = header.index("solve.value")
    for row, cell in zip(rows, res["cells"]):
        assert row[col] == repr(float(f"{cell['metrics']['solve.value']:.12g}"))
        assert abs(float(row[col]) - cell["metrics"]["solve.value"]) <= 1e-11 * max(1.0, abs(float(row[col])))


def test_jobs_give_identical_results_and_resume(study, run1, tmp_path):
    out = tmp_path / "jobs2"
    r = gspnr_sweep(str(study), "-o", str(out), "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert (out / "results.csv").read_bytes() == (run1 / "results.csv").read_bytes()
    assert (out / "results.json").read_bytes() == (run1 / "results.json").read_bytes()
    cells = json.loads((out / "results.json").read_text())["cells"]
    gone = out / "cells" / cells[2]["id"]
    shutil.rmtree(gone)
    before = {c["id"]: (out / "cells" / c["id"] / "summary.json").stat().st_mtime_ns
              for c in cells if c["id"] != cells[2]["id"]}
    r = gspnr_sweep(str(study), "-o", str(out), "--jobs", "2", "--resume")
    assert r.returncode == 0, r.stderr
    after = {i: (out / "cells" / i / "summary.json").stat().st_mtime_ns for i in before}
    assert after == before  # the other cells were not run again
    assert (gone / "summary.json").is_file() and (gone / "policy.npz").is_file()
    assert (out / "results.csv").read_bytes() == (run1 / "results.csv").read_bytes()


def test_unknown_target_is_one_located_error(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(STUDY.format(base=ROOT / "models" / "navigation.yaml").replace("edges.scale", "rate[Nope*]"))
    out = tmp_path / "out"
    r = gspnr_sweep(str(p), "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines == [f"error: {p}:8:5: parameter 'rate[Nope*]': 'Nope*' matches no timed transition of the net"]
    assert not out.exists()


def test_failing_cell_recorded_exit_3_and_toml(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(f"""\
        kind = "sweep"
        base = "{ROOT / 'models' / 'navigation.yaml'}"
        [vary.zip]
        objective = ["average", "total"]
        "rate[Arrived*]" = [0.1, 0.2]
        [do.solve]
        """))
    out = tmp_path / "out"
    r = gspnr_sweep(str(p), "-o", str(out), "--jobs", "1")
    assert r.returncode == 3, r.stderr
    res = json.loads((out / "results.json").read_text())
    assert [c["status"] for c in res["cells"]] == ["ok", "failed"]
    assert "total reward is unbounded" in res["cells"][1]["error"] and "\n" not in res["cells"][1]["error"]
    net = json.loads((out / "cells" / res["cells"][0]["id"] / "net.json").read_text())
    rates = {t["name"]: t["rate"] for t in net["transitions"] if t["kind"] == "timed"}
    assert rates and set(rates.values()) == {0.1}


def test_dask_cluster_same_results(study, run1, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None)
    try:
        out = tmp_path / "dask"
        r = gspnr_sweep(str(study), "-o", str(out), "--scheduler", cluster.scheduler_address)
        assert r.returncode == 0, r.stderr
        assert (out / "results.csv").read_bytes() == (run1 / "results.csv").read_bytes()
    finally:
        cluster.close(timeout=20)


def test_shipped_navigation_study_loads():
    from gspnr_cli.sweep.cells import prepare
    from gspnr_cli.sweep.study import load_study

    s = load_study(os.path.join(ROOT, "studies", "navigation_team.yaml"))
    cells = prepare(s)
    assert len(cells) == 6 and len({c.id for c in cells}) == 6
    s = load_study(os.path.join(ROOT, "studies", "solar_farm_team.yaml"))
    assert len(s.cells()) == 4
    s = load_study(os.path.join(ROOT, "studies", "planner_tuning.yaml"))  # 20 robots: composed, not run
    cells = prepare(s)
    assert [c.values for c in cells][:2] == [{"planner.rollouts": 4, "planner.horizon": 15},
                                             {"planner.rollouts": 4, "planner.horizon": 30}]
    assert len({c.id for c in cells}) == 6 and cells[0].do["simulate"]["engine"] == "net"


def test_grid_order_and_edge_split():
    from gspnr_cli.sweep.study import Param, Study, apply_to_map, cell_seed

    p = [Param("robots[0].count", "robots", 0, (1, 2), ()), Param("edges.scale", "edges_scale", None, (1.0, 2.0), ())]
    z = [Param("objective", "solver", "objective", ("average", "total"), ()),
         Param("gamma", "solver", "gamma", (0.9, 0.5), ())]
    s = Study("s", "s.yaml", "b.yaml", None, 0, p, z, {})
    cells = s.cells()
    assert len(cells) == 8
    assert cells[:3] == [{"robots[0].count": 1, "edges.scale": 1.0, "objective": "average", "gamma": 0.9},
                         {"robots[0].count": 1, "edges.scale": 1.0, "objective": "total", "gamma": 0.5},
                         {"robots[0].count": 1, "edges.scale": 2.0, "objective": "average", "gamma": 0.9}]
    assert cell_seed(0, cells[0]) == cell_seed(0, dict(reversed(list(cells[0].items()))))
    assert cell_seed(0, cells[0]) != cell_seed(1, cells[0])
    the_map = {"edges": [{"from": "A", "to": "B", "duration": 10, "two_way": True}]}
    params = {"edges.scale": Param("edges.scale", "edges_scale", None, (2.0,), ()),
              "edge[B->A].duration": Param("edge[B->A].duration", "edge", ("B", "A"), (3,), ())}
    out = apply_to_map(the_map, params, {"edges.scale": 2.0, "edge[B->A].duration": 3})
    assert sorted((e["from"], e["to"], e["duration"], e["two_way"]) for e in out["edges"]) == [
        ("A", "B", 20.0, False), ("B", "A", 3, False)]
    assert the_map["edges"][0]["duration"] == 10  # the parsed data is not changed


def _table_rows(text: str) -> list[list[str]]:
    """The body rows of rich's boxed tables in ``text`` (cells stripped; continuation lines kept)."""
    return [[c.strip() for c in line.strip("│").split("│")] for line in text.splitlines() if line.startswith("│")]


@pytest.mark.parametrize("columns", [250, 80])
def test_results_table_shows_every_cell_and_metric(study, run1, columns):
    """The table on stdout (``--resume``: every cell reused) holds, for each cell, each metric of
    results.json, exact ones to 10 significant digits and simulated ones to 6: one table of a
    row per cell when it fits (250 columns), else one table per stage and policy (80)."""
    env = {**os.environ, "COLUMNS": str(columns)}
    r = gspnr_sweep(str(study), "-o", str(run1), "--resume", env=env)
    assert r.returncode == 0, r.stderr
    assert max(len(line) for line in r.stdout.splitlines()) <= columns
    res = json.loads((run1 / "results.json").read_text())
    titles = [line for line in r.stdout.splitlines() if line.startswith("sweep nav: 4 cells")]
    metrics = sorted({m for c in res["cells"] for m in c["metrics"]})
    assert len(metrics) == 10
    if columns == 250:
        assert titles == ["sweep nav: 4 cells"]
    else:
        assert titles == [f"sweep nav: 4 cells: {s}" for s in
                          ("solve", "evaluate.solved", "evaluate.random", "simulate.solved")]
    shown = {c for row in _table_rows(r.stdout) for c in row}
    for cell in res["cells"]:
        for m, v in cell["metrics"].items():
            text = f"{v:.{6 if m.startswith('simulate.') else 10}g}"
            assert text in shown, (m, v, text)
