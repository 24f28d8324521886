"""gspnr sweep cells on the net-level engine (``do.simulate.engine``): a net too large to enumerate
runs under random, rules and planner files, with exactly the numbers of ``gspnr simulate --engine
net`` at the cell's seed (both draw run ``i``'s numbers from ``(seed, i)``); ``auto`` puts planner
files on the net and the others on the table engine; located errors for bad engines."""

from __future__ import annotations

import json

import pytest

from conftest import invoke

RUNS, HORIZON = 2, 10


def _study(tmp_path, root, policies: str, engine: str | None, base: str = "models/large/cleaning_grid.yaml"):
    eng = f", engine: {engine}" if engine else ""
    study = tmp_path / "study.yaml"
    study.write_text(f"kind: sweep\nname: s\nbase: {root / base}\nseed: 5\n"
                     "vary:\n  product:\n    robots[0].count: [20]\n" if "large" in base else
                     f"kind: sweep\nname: s\nbase: {root / base}\nseed: 5\nvary:\n  product:\n"
                     "    robots[0].count: [1]\n")
    with study.open("a") as f:
        f.write(f"do:\n  simulate: {{policies: [{policies}], runs: {RUNS}, horizon: {HORIZON}{eng}}}\n"
                "  metrics: [value, reward_rate]\n")
    return study


def _planner(tmp_path, root, base: str) -> str:
    pl = tmp_path / "tiny.yaml"
    pl.write_text(f"kind: planner\nname: tiny\nbase: {base}\nbudget_ms: 600000\nseed: 1\nrollouts: 2\n"
                  "batch: 2\nhorizon: 5\n")
    return str(pl)


def test_net_cells_equal_simulate_engine_net(tmp_path, root):
    rules = root / "models" / "large" / "cleaning_grid_rules.yaml"
    pl = _planner(tmp_path, root, str(rules))
    study = _study(tmp_path, root, f"random, {rules}, {pl}", "net")
    r = invoke("sweep", study, "-o", tmp_path / "out", "--jobs", 1, "--json")
    assert r.exit_code == 0, r.output
    cell = json.loads(r.stdout)["cells"][0]
    assert cell["status"] == "ok", cell
    summary = json.loads((tmp_path / "out" / "cells" / cell["id"] / "summary.json").read_text())
    assert {s["engine"] for s in summary["simulate"].values()} == {"net"}
    assert summary["simulate"]["tiny"]["planner"]["budget_hits"] == 0
    r = invoke("simulate", root / "models" / "large" / "cleaning_grid.yaml", "--engine", "net", "-p", "random",
               "-p", rules, "-p", pl, "--runs", RUNS, "--horizon", HORIZON, "--seed", cell["seed"], "--no-plots",
               "-o", tmp_path / "sim", "--json")
    assert r.exit_code == 0, r.output
    sim = json.loads(r.stdout)["policies"]
    assert set(sim) == {"random", "greedy", "tiny"}
    for label, s in sim.items():  # the same seed: the same numbers, bit for bit
        assert cell["metrics"][f"simulate.{label}.value"] == s["reward"]["total"]["mean"]
        assert cell["metrics"][f"simulate.{label}.reward_rate"] == s["reward"]["per_time"]["mean"]
        assert summary["simulate"][label]["events"] == s["events"]


def test_auto_puts_planners_on_the_net_and_the_rest_on_tables(tmp_path, root):
    pl = _planner(tmp_path, root, "random")
    study = _study(tmp_path, root, f"random, {pl}", None, base="models/navigation.yaml")
    r = invoke("sweep", study, "-o", tmp_path / "out", "--jobs", 1, "--json")
    assert r.exit_code == 0, r.output
    cell = json.loads(r.stdout)["cells"][0]
    summary = json.loads((tmp_path / "out" / "cells" / cell["id"] / "summary.json").read_text())
    assert "engine" not in summary["simulate"]["random"]  # the table engine, as before
    assert summary["simulate"]["tiny"]["engine"] == "net"


@pytest.mark.parametrize("sim, message", [
    ("{policies: [random], runs: 2, horizon: 5, engine: fast}", "study.yaml:9:.*engine: must be one of auto, table, net"),
    ("{policies: [solved, random], runs: 2, horizon: 5, engine: net}", "study.yaml:9:.*.solved' needs the state space"),
])
def test_engine_errors_are_located(tmp_path, root, sim, message):
    study = tmp_path / "study.yaml"
    study.write_text(f"kind: sweep\nname: s\nbase: {root / 'models' / 'navigation.yaml'}\nseed: 5\n"
                     "vary:\n  product:\n    robots[0].count: [1]\n"
                     f"do:\n  simulate: {sim}\n  solve: {{objective: average}}\n")
    r = invoke("sweep", study, "-o", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 2
    import re

    assert re.search(message, r.stderr), r.stderr
