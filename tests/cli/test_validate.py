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
         "  - {name: Trap, kind: action, in: [A], out: [Stuck]}\n")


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


def test_the_command_line_runs_blas_on_one_thread_unless_told():
    code = "import os, gspnr_cli.cli; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["1", "1"]
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split()[0] == "2"
