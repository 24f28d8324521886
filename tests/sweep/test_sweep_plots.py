"""The plots of ``gspnr sweep`` (gspnr_cli.sweep.plots): what is drawn, from hand-made cells and
from a real sweep (its results.json and its cells' summaries)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from gspnr_cli.sweep.plots import metric_ci, plot_name, sweep_plots, sweep_series

ROOT = Path(__file__).resolve().parents[2]


def _sim(lo: float, hi: float) -> dict:
    return {"simulate": {"p": {"reward": {"total": {"ci95": [lo, hi]}, "per_time": {"ci95": [lo / 10, hi / 10]}}}}}


def _cells() -> list[dict]:
    """a in {2, 1} (written out of order), b in {x, y}; the cell (a=2, b=y) failed."""
    out = []
    for a in (2, 1):
        for b in ("x", "y"):
            ok = not (a == 2 and b == "y")
            v = 10.0 * a + (b == "y")
            out.append({"params": {"a": a, "b": b}, "status": "ok" if ok else "failed",
                        "metrics": {"solve.value": v, "simulate.p.value": v + 0.5} if ok else {},
                        "summary": _sim(v, v + 1.0) if ok else {}})
    return out


def test_plot_names():
    assert plot_name("robots[0].count") == "vs_robots_0_count.png"
    assert plot_name("rate[Arrived*]") == "vs_rate_Arrived.png"
    assert plot_name("edges.scale") == "vs_edges_scale.png"


def test_metric_ci_reads_the_cells_summary():
    s = _sim(3.0, 5.0)
    assert metric_ci(s, "simulate.p.value") == (3.0, 5.0)
    assert metric_ci(s, "simulate.p.reward_rate") == (0.3, 0.5)
    assert metric_ci(s, "simulate.p.throughput") is None     # not in this summary
    assert metric_ci(s, "evaluate.p.value") is None and metric_ci(s, "solve.value") is None   # exact


def test_series_per_parameter_with_gaps_and_cis():
    got = sweep_series(["a", "b"], ["solve.value", "simulate.p.value"], _cells())
    a = got["a"]
    assert a["numeric"] and a["values"] == [1, 2]
    by_other = {s["others"]: s for s in a["panels"]["solve.value"]}
    assert by_other["b=x"]["x"] == [1, 2] and by_other["b=x"]["y"] == [10.0, 20.0]
    assert by_other["b=y"]["x"] == [1] and by_other["b=y"]["y"] == [11.0]    # the failed cell: a gap
    assert by_other["b=x"]["label"] == "solved" and by_other["b=x"]["lo"] == [None, None]
    sim = {s["others"]: s for s in a["panels"]["simulate.value"]}
    assert sim["b=x"]["y"] == [10.5, 20.5] and sim["b=x"]["lo"] == [10.0, 20.0] and sim["b=x"]["hi"] == [11.0, 21.0]
    b = got["b"]
    assert not b["numeric"] and b["values"] == ["x", "y"]
    sim = {s["others"]: s for s in b["panels"]["simulate.value"]}
    assert sim["a=2"]["x"] == ["x"] and sim["a=1"]["x"] == ["x", "y"]
    assert sweep_series(["a"], ["solve.value"], [c for c in _cells() if c["params"]["a"] == 1]) == {}  # one value
    pngs = sweep_plots("t", ["a", "b"], ["solve.value", "simulate.p.value"], _cells())
    assert sorted(pngs) == ["vs_a.png", "vs_b.png"] and all(p.startswith(b"\x89PNG") for p in pngs.values())
    assert pngs == sweep_plots("t", ["a", "b"], ["solve.value", "simulate.p.value"], _cells())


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
  simulate: {{policies: [solved], runs: 30, horizon: 100}}
"""


def test_sweep_writes_a_plot_per_parameter_beside_results_csv(tmp_path):
    study = tmp_path / "nav.yaml"
    study.write_text(STUDY.format(base=ROOT / "models" / "navigation.yaml"))
    out = tmp_path / "out"
    run = textwrap.dedent("""
        import sys
        from gspnr_cli.cli.app import app, main
        if not any(c.name == "sweep" for c in app.registered_commands):
            from gspnr_cli.cli.common import GspnrCommand
            from gspnr_cli.cli.sweep import sweep
            app.command("sweep", cls=GspnrCommand)(sweep)
        sys.argv[0] = "gspnr"
        main()
    """)
    r = subprocess.run([sys.executable, "-c", run, "sweep", str(study), "-o", str(out), "--jobs", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert {"results.csv", "vs_robots_0_count.png", "vs_edges_scale.png"} <= {p.name for p in out.iterdir()}
    res = json.loads((out / "results.json").read_text())
    cells = []
    for c in res["cells"]:
        s = json.loads((out / "cells" / c["id"] / "summary.json").read_text())
        cells.append({"params": c["params"], "status": c["status"], "metrics": c["metrics"], "summary": s})
    series = sweep_series(res["parameters"], res["metrics"], cells)
    rate = {s["others"]: s for s in series["robots[0].count"]["panels"]["simulate.reward_rate"]}["edges.scale=1.0"]
    by_robots = {c["params"]["robots[0].count"]: c for c in cells if c["params"]["edges.scale"] == 1.0}
    assert rate["y"] == [by_robots[k]["metrics"]["simulate.solved.reward_rate"] for k in (1, 2)]
    assert [[lo, hi] for lo, hi in zip(rate["lo"], rate["hi"])] == \
        [by_robots[k]["summary"]["simulate"]["solved"]["reward"]["per_time"]["ci95"] for k in (1, 2)]
    assert all(lo <= y <= hi for lo, y, hi in zip(rate["lo"], rate["y"], rate["hi"]))
    png = sweep_plots(res["study"], res["parameters"], res["metrics"], cells)
    assert png["vs_edges_scale.png"] == (out / "vs_edges_scale.png").read_bytes()


def test_panel_titles_say_what_each_value_is():
    """simulate's value is a run's total reward (the mean over runs, with its CI), not the
    objective's value that solve gives: the two panels are titled apart."""
    from gspnr_cli.sweep.plots import _figure

    series = sweep_series(["a", "b"], ["solve.value", "simulate.p.value"], _cells())
    fig = _figure("a", series["a"], "s")
    titles = sorted(ax.get_title() for ax in fig.axes if ax.get_title())
    assert titles == ["simulate: total reward per run (95 % CI across runs)", "solve: value (exact)"]
