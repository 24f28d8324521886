"""Tuning a planner through ``gspnr sweep``: ``planner.KEY`` parameters change the planner files
among a study's policies, cell by cell. Each cell gives exactly what ``gspnr simulate`` /
``gspnr evaluate`` give with a planner file that holds the cell's settings (same seed); bad keys
and values are located errors in the study file."""

from __future__ import annotations

import json
import re

import pytest

from conftest import invoke

RUNS, HORIZON = 2, 10
PLANNER = "kind: planner\nname: tiny\nbase: {base}\nbudget_ms: 600000\nseed: 1\nrollouts: 2\nbatch: 2\nhorizon: 5\n"


def _sweep(tmp_path, study: str):
    path = tmp_path / "study.yaml"
    path.write_text(study)
    r = invoke("sweep", path, "-o", tmp_path / "out", "--jobs", 1, "--json")
    assert r.exit_code == 0, r.output
    cells = json.loads(r.stdout)["cells"]
    assert all(c["status"] == "ok" for c in cells), cells
    return cells


def _with(tmp_path, file_base: str, **settings) -> str:
    """A planner file equal to the study's one with ``settings`` written into it."""
    text = PLANNER.format(base=file_base)
    for k, v in settings.items():
        text = re.sub(rf"^{k}: .*$", f"{k}: {v}", text, flags=re.M) if re.search(rf"^{k}:", text, re.M) \
            else text + f"{k}: {v}\n"
    path = tmp_path / ("pl_" + "_".join(f"{k}{v}" for k, v in settings.items()) + ".yaml")
    path.write_text(text)
    return str(path)


def test_simulate_cells_equal_simulate_with_the_settings_written_in(tmp_path, root):
    rules = root / "models" / "large" / "cleaning_grid_rules.yaml"
    pl = tmp_path / "tiny.yaml"
    pl.write_text(PLANNER.format(base=rules))
    cells = _sweep(tmp_path, f"kind: sweep\nname: tune\nbase: {root / 'models/large/cleaning_grid.yaml'}\nseed: 5\n"
                             "vary:\n  product:\n    planner.rollouts: [2, 6]\n    planner.margin_se: [0, 1]\n"
                             f"do:\n  simulate: {{policies: [{pl}], runs: {RUNS}, horizon: {HORIZON}, engine: net}}\n"
                             "  metrics: [value, reward_rate]\n")
    assert [c["params"] for c in cells] == [{"planner.rollouts": r, "planner.margin_se": m}
                                            for r in (2, 6) for m in (0, 1)]
    rollouts = {}
    for c in cells:
        p = c["params"]
        summary = json.loads((tmp_path / "out" / "cells" / c["id"] / "summary.json").read_text())
        rollouts[p["planner.rollouts"], p["planner.margin_se"]] = summary["simulate"]["tiny"]["planner"]["rollouts"]
        written = _with(tmp_path, str(rules), rollouts=p["planner.rollouts"], margin_se=p["planner.margin_se"])
        r = invoke("simulate", root / "models/large/cleaning_grid.yaml", "--engine", "net", "-p", written,
                   "--runs", RUNS, "--horizon", HORIZON, "--seed", c["seed"], "--no-plots", "-o", tmp_path / "sim",
                   "--json")
        assert r.exit_code == 0, r.output
        s = json.loads(r.stdout)["policies"]["tiny"]
        assert c["metrics"]["simulate.tiny.value"] == s["reward"]["total"]["mean"]
        assert c["metrics"]["simulate.tiny.reward_rate"] == s["reward"]["per_time"]["mean"]
        assert summary["simulate"]["tiny"]["planner"] == s["planner"]
    # the setting took effect: three times the rollouts per candidate, about three times the rollouts
    assert rollouts[6, 1] > 2 * rollouts[2, 1] > 0


def test_evaluate_cells_equal_evaluate_with_the_settings_written_in(tmp_path, root):
    """Two settings, two exact values: short rollouts behind a wide margin improve on the base
    (first earns 0 on navigation) but stay short of the optimum; margin 0 with rollouts long
    enough to see a trip pay reaches it (``gspnr solve``'s value)."""
    pl = tmp_path / "tiny.yaml"
    pl.write_text(PLANNER.format(base="first"))
    nav = root / "models" / "navigation.yaml"
    cells = _sweep(tmp_path, f"kind: sweep\nname: tune\nbase: {nav}\nseed: 5\n"
                             "vary:\n  zip:\n    planner.margin_se: [1000000, 0]\n    planner.horizon: [5, 20]\n"
                             f"do:\n  evaluate: {{policies: [{pl}, first], objective: average}}\n"
                             "  metrics: [reward_rate]\n")
    values = []
    for c, (margin, horizon) in zip(cells, ((1000000, 5), (0, 20))):
        r = invoke("evaluate", nav, "-p", _with(tmp_path, "first", margin_se=margin, horizon=horizon),
                   "--objective", "average", "--json")
        assert r.exit_code == 0, r.output
        got = json.loads(r.stdout)["policies"]["tiny"]
        assert c["metrics"]["evaluate.tiny.reward_rate"] == got["reward_rate"]
        values.append(got["reward_rate"])
    r = invoke("solve", nav, "--objective", "average", "--json")
    optimum = json.loads(r.stdout)["value"]
    assert cells[0]["metrics"]["evaluate.first.reward_rate"] < values[0] < values[1] - 0.1
    assert values[1] == pytest.approx(optimum, rel=1e-9)


@pytest.mark.parametrize("vary, policies, message", [
    ("planner.rolouts: [2]", "{pl}", r"study.yaml:7:5: unknown parameter 'planner.rolouts': no planner setting 'rolouts' \(did you mean 'rollouts'\?\)"),
    ("planner.depth: [1, 4]", "{pl}", r"study.yaml:7:\d+: planner.depth: must be <= 3 \(got 4\)"),
    ("planner.budget_ms: [0]", "{pl}", r"study.yaml:7:\d+: planner.budget_ms: must be > 0"),
    ("planner.rollouts: [2]", "random", r"study.yaml:7:\d+: planner.rollouts: no planner file among the policies"),
    ("planner.base: [random, nowhere.yaml]", "{pl}", r"study.yaml:7:\d+: planner.base: rules file not found"),
])
def test_bad_planner_parameters_are_located(tmp_path, root, vary, policies, message):
    pl = tmp_path / "tiny.yaml"
    pl.write_text(PLANNER.format(base="random"))
    study = tmp_path / "study.yaml"
    study.write_text(f"kind: sweep\nname: s\nbase: {root / 'models' / 'navigation.yaml'}\nseed: 5\n"
                     f"vary:\n  product:\n    {vary}\n"
                     f"do:\n  simulate: {{policies: [{policies.format(pl=pl)}], runs: 2, horizon: 5}}\n")
    r = invoke("sweep", study, "-o", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 2 and not (tmp_path / "out").exists()
    assert len(r.stderr.strip().splitlines()) == 1 and re.search(message, r.stderr), r.stderr
