"""`gspnr validate`: the structural warnings `info` gives, maps checked alone, BLAS threads."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from typer.testing import CliRunner

from gspnr_cli.cli import app

runner = CliRunner()

STUCK = ("kind: net\nplaces: [{name: A, tokens: 1}, B, Stuck]\ntransitions:\n"
         "  - {name: Go, kind: action, in: [A], out: [B]}\n"
         "  - {name: Back, kind: timed, rate: 1, in: [B], out: [A]}\n"
         "  - {name: Trap, kind: action, in: [A], out: [Stuck]}\n"
         "rewards: [{place: B, value: 1}]\n")


def test_validate_reports_the_warnings_of_info(tmp_path):
    f = tmp_path / "stuck.yaml"
    f.write_text(STUCK)
    r = runner.invoke(app, ["validate", str(f)])
    assert r.exit_code == 0
    assert f"warning: {f}: robot place 'Stuck' has no output transition: a robot there is stuck" in r.stderr
    i = runner.invoke(app, ["info", str(f)])
    assert "robot place 'Stuck' has no output transition" in i.stderr
    j = runner.invoke(app, ["validate", str(f), "--json"])
    assert json.loads(j.stdout)["files"][0]["warnings"] == [
        "robot place 'Stuck' has no output transition: a robot there is stuck"]


def test_a_map_alone_is_checked(tmp_path):
    f = tmp_path / "map.yaml"
    f.write_text("kind: map\nnodes: [A, B]\nedges:\n  - {from: A, to: B, duration: 3, two_way: true}\n"
                 "  - {from: B, to: A, duration: 5}\n")
    r = runner.invoke(app, ["validate", str(f)])
    assert r.exit_code == 2 and r.stderr.strip() == f"error: {f}:5:5: edge B->A listed twice"
    f.write_text("kind: map\nnodes: [A, B]\nedges:\n  - {from: A, to: C, duration: 3}\n")
    r = runner.invoke(app, ["validate", str(f)])
    assert r.exit_code == 2 and "unknown node 'C'" in r.stderr


def test_a_missing_map_composes_no_mission_over_another(tmp_path):
    """``validate MISSION --map missing.yaml``: the one error, and no 'ok:' for the mission
    composed over its own map instead."""
    from conftest import ROOT

    mission = str(ROOT / "models" / "navigation.yaml")
    r = runner.invoke(app, ["validate", mission, "--map", str(tmp_path / "nope.yaml")])
    assert r.exit_code == 2 and "ok:" not in r.stdout
    assert r.stderr.strip() == f"error: {tmp_path / 'nope.yaml'}: no such file"
    j = json.loads(runner.invoke(app, ["validate", mission, "--map", str(tmp_path / "nope.yaml"), "--json"]).stdout)
    assert not j["ok"] and [f["ok"] for f in j["files"]] == [False, False]


def test_the_command_line_runs_blas_on_one_thread_unless_told():
    code = "import os, gspnr_cli.cli; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["1", "1"]
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split()[0] == "2"


# --- execution configs: action types and goals against the installed ROS interfaces -----------

def _exec_config(tmp_path, old, new):
    from conftest import ROOT

    text = (ROOT / "execution/navigation.yaml").read_text()
    assert old in text
    f = tmp_path / "exec.yaml"
    f.write_text(text.replace(old, new))
    return ROOT, f, 1 + next(i for i, x in enumerate(text.splitlines()) if old in x and not x.startswith("#"))


def test_validate_checks_action_types_and_goals_when_ros_is_installed(tmp_path):
    import pytest

    pytest.importorskip("rosidl_parser")
    pytest.importorskip("test_msgs.action")
    root, f, line = _exec_config(tmp_path, "type: test_msgs/action/Fibonacci", "type: test_msgs/action/Fibonaci")
    r = runner.invoke(app, ["validate", str(root / "models/navigation.yaml"), str(f)])
    assert r.exit_code == 2
    assert r.stderr.splitlines()[-1] == (
        f"error: {f}:{line}:5: activity 'Navigating<from>-<to>': action type 'test_msgs/action/Fibonaci' not found: "
        "the ROS package 'test_msgs' has no action 'Fibonaci' (did you mean 'test_msgs/action/Fibonacci'?)")
    root, f, line = _exec_config(tmp_path, 'goal: {order: "<mean>"}', 'goal: {ordr: "<mean>"}')
    r = runner.invoke(app, ["validate", str(root / "models/navigation.yaml"), str(f)])
    assert r.exit_code == 2
    assert f"{f}:{line}:5: activity 'Navigating<from>-<to>': goal field 'ordr' does not exist" in r.stderr
    assert r.stderr.rstrip().endswith("(did you mean 'order'?)")
    # the shipped config passes, and says it was checked (json)
    j = runner.invoke(app, ["validate", str(root / "models/navigation.yaml"), str(root / "execution/navigation.yaml"),
                            "--json"])
    assert j.exit_code == 0
    assert json.loads(j.stdout)["files"][1]["ros_interfaces_checked"] is True


def test_validate_says_when_it_could_not_check_ros_interfaces(tmp_path, monkeypatch):
    root, f, _ = _exec_config(tmp_path, "type: test_msgs/action/Fibonacci", "type: test_msgs/action/Fibonaci")
    monkeypatch.setitem(sys.modules, "rosidl_parser", None)  # as if ROS were not installed
    r = runner.invoke(app, ["validate", str(root / "models/navigation.yaml"), str(f)])
    assert r.exit_code == 0
    assert (f"note: {f}: the ROS interface packages are not installed: action types and goal fields were not "
            "checked") in r.stderr
