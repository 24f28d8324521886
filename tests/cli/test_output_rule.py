"""One rule for output, the same for every command: results on stdout (a table, the verdict, or
with ``--json`` one JSON document), progress and notes on stderr (``warning:``, ``note:``,
``wrote ...`` and the like: never a results table)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gspnr_cli.cli import app

ROOT = Path(__file__).resolve().parents[2]
NAV = str(ROOT / "models" / "navigation.yaml")
RULES = str(ROOT / "examples" / "navigation_rules.yaml")
runner = CliRunner()

# what stderr may hold on a successful run: notes, never results
NOTE = re.compile(r"^(warning: |note: |wrote |ok: the schemas|sweep \S+: \d+ cells.*results in |\([\d,]+ more; )")
TABLE = ("┏", "┌", "│")


def _run(*args) -> tuple[str, str]:
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, (args, r.output)
    return r.stdout, r.stderr


def _notes_only(stderr: str, args) -> None:
    for line in stderr.splitlines():
        assert not any(c in line for c in TABLE), (args, "a table on stderr", stderr)
        assert not line.strip() or NOTE.match(line), (args, line)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rule")
    pol = d / "p.npz"
    _run("solve", NAV, "--objective", "average", "-o", pol)
    log = d / "run.jsonl"
    _run("execute", NAV, "-p", pol, "-c", ROOT / "execution" / "navigation.yaml", "--backend", "sim",
         "--time-scale", "0", "--max-decisions", "6", "--log", log)
    study = d / "study.yaml"
    study.write_text(f"kind: sweep\nname: rule\nbase: {NAV}\nseed: 1\nvary:\n  product:\n"
                     f"    edges.scale: [1.0, 2.0]\ndo:\n  solve: {{objective: average}}\n"
                     f"  evaluate: {{policies: [solved, {RULES}]}}\n")
    return {"dir": d, "pol": pol, "log": log, "study": study}


def _cases(f):
    d = f["dir"]
    return {  # command -> (arguments, a result the table or verdict must show on stdout)
        "validate": ([NAV], "ok: "),
        "info": ([NAV], "navigation"),
        "solve": ([NAV, "-o", d / "q.npz"], "value at initial marking"),
        "policy show": ([f["pol"], "--net", NAV], "GoL1-L3"),
        "policy show --by-robot": ([f["pol"], "--net", NAV, "--by-robot"], "robot at L1"),
        "evaluate": ([NAV, "-p", f["pol"], "-p", RULES, "--objective", "average"], "nearest-first"),
        "simulate": ([NAV, "-p", f["pol"], "--runs", "5", "--horizon", "50", "--no-plots", "-o", d / "sim/"],
                     "reward / time"),
        "report": ([f["log"], "-o", d / "rep/"], "model time"),
        "sweep": ([f["study"], "-o", d / "sw", "--jobs", "1"], "edges.scale=2.0"),
        "execute": ([NAV, "-p", f["pol"], "-c", ROOT / "execution" / "navigation.yaml", "--backend", "sim",
                     "--time-scale", "0", "--max-decisions", "4", "--log", d / "x.jsonl"], "decisions, firings"),
    }


@pytest.mark.parametrize("command", ["validate", "info", "solve", "policy show", "policy show --by-robot",
                                     "evaluate", "simulate", "report", "sweep", "execute"])
def test_results_on_stdout_notes_on_stderr(files, command):
    args, shown = _cases(files)[command]
    words = command.split()
    flags = [w for w in words if w.startswith("--")]
    cmd = [w for w in words if not w.startswith("--")]
    if command in ("sweep", "execute"):  # each run writes: a fresh directory / log per run
        args = [a if a != files["dir"] / "sw" else files["dir"] / "sw1" for a in args]
        args = [a if a != files["dir"] / "x.jsonl" else files["dir"] / "x1.jsonl" for a in args]
    stdout, stderr = _run(*cmd, *args, *flags)
    assert shown in stdout, (command, stdout)
    _notes_only(stderr, command)
    if "wrote" in stderr:
        assert "//" not in stderr  # 'wrote out/sim/', never 'out/sim//'
    # --json: one JSON document on stdout, and still nothing but notes on stderr
    if command in ("sweep", "execute"):
        args = [a if a != files["dir"] / "sw1" else files["dir"] / "sw2" for a in args]
        args = [a if a != files["dir"] / "x1.jsonl" else files["dir"] / "x2.jsonl" for a in args]
    stdout, stderr = _run(*cmd, *args, *flags, "--json")
    json.loads(stdout)
    _notes_only(stderr, command + " --json")


def test_policy_to_stdout_moves_the_table_to_stderr(files):
    """``solve -o -`` writes the policy itself on stdout: the table then goes to stderr."""
    r = runner.invoke(app, ["solve", NAV, "-o", "-"])
    assert r.exit_code == 0
    assert r.stdout_bytes.startswith(b"PK") and "value at initial marking" in r.stderr


def test_sweep_and_simulate_label_a_rules_file_by_its_name(files):
    """Both name a rules file by its ``name:`` (nearest-first), not its file name."""
    stdout, _ = _run("sweep", files["study"], "-o", files["dir"] / "sw3", "--jobs", "1", "--json")
    metrics = json.loads(stdout)["metrics"]
    assert "evaluate.nearest-first.value" in metrics
    assert not any("navigation_rules" in m for m in metrics)
    stdout, _ = _run("simulate", NAV, "-p", RULES, "--runs", "3", "--horizon", "20", "--json")
    assert list(json.loads(stdout)["policies"]) == ["nearest-first"]
