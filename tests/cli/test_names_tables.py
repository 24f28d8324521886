"""Issue 10: policy names (a rules file's ``name:``, a policy.npz's file stem), tables that fit
80 columns, ``evaluate``'s progress (phases, iterations and residual), shell completion."""

from __future__ import annotations

import io
import json
import os
import subprocess
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from gspnr_cli.cli import app
from gspnr_cli.io import load_net
from gspnr_cli.control.specs import _labels, load_controllers

from conftest import BIN, ROOT, run_gspnr

NAV = ROOT / "models" / "navigation.yaml"
runner = CliRunner()

LONG_RULES = "my-very-long-handcrafted-greedy-policy-name"
LONG_STEM = "a_rather_long_policy_file_name_from_solve"


def rules_file(path: Path, name: str | None, fallback: str = "random") -> Path:
    head = "kind: policy-rules\n" + (f"name: {name}\n" if name else "") + f"fallback: {fallback}\n"
    path.write_text(head + 'rules:\n  - when: "L1 >= 2"\n    prefer: ["GoL1-L3"]\n  - prefer: ["@any"]\n')
    return path


@pytest.fixture(scope="module")
def nav(tmp_path_factory):
    from gspnr_cli.planning.policy_file import to_bytes
    from gspnr_cli.planning.planner import solve

    d = tmp_path_factory.mktemp("names")
    net = load_net(str(NAV))
    data = to_bytes(solve(net, "average").policy)
    for stem in ("policy", "mopn", LONG_STEM):
        (d / f"{stem}.npz").write_bytes(data)
    (d / "other").mkdir()
    (d / "other" / "policy.npz").write_bytes(data)
    rules_file(d / "greedy.yaml", "nearest")
    rules_file(d / "second.yaml", "nearest")
    rules_file(d / "unnamed.yaml", None)
    rules_file(d / "long.yaml", LONG_RULES)
    rules_file(d / "random.yaml", "random")
    return {"dir": d, "net": net}


def cli(*args, columns: int = 80) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS=str(columns))
    env.pop("FORCE_COLOR", None)
    return run_gspnr(*args, env=env, timeout=300, installed=True)


def fits(text: str, width: int = 80) -> None:
    long = [line for line in text.splitlines() if len(line) > width]
    assert not long, f"{len(long)} lines wider than {width}:\n" + "\n".join(long)


# --- 1. names ------------------------------------------------------------------------------------

def test_a_rules_files_name_is_its_label_and_a_policy_is_named_after_its_file(nav):
    d = nav["dir"]
    specs = [d / "greedy.yaml", d / "policy.npz", d / "unnamed.yaml", d / "second.yaml", d / "other" / "policy.npz",
             "random", d / "random.yaml", d / "mopn.npz"]
    subs = load_controllers([str(s) for s in specs], nav["net"])
    labels = ["nearest", "policy", "unnamed", "nearest-2", "policy-2", "random", "random-2", "mopn"]
    assert [s.label for s in subs] == labels
    assert [s.controller.name for s in subs] == labels  # evaluate --json's "controller"
    assert subs[0].rules.name == "nearest" and subs[2].rules.name == "unnamed"


def test_labels_stay_unique():
    assert _labels(["a", "a-2", "a", "a"]) == ["a", "a-2", "a-3", "a-4"]
    assert _labels(["x", "y", "x"]) == ["x", "y", "x-2"]


def test_simulate_and_evaluate_key_their_outputs_by_label(nav, tmp_path):
    d = nav["dir"]
    specs = ["-p", d / "mopn.npz", "-p", ROOT / "examples" / "navigation_rules.yaml", "-p", d / "greedy.yaml",
             "-p", d / "second.yaml", "-p", "random"]
    labels = ["mopn", "nearest-first", "nearest", "nearest-2", "random"]
    r = cli("simulate", NAV, *specs, "--runs", "5", "--horizon", "50", "--no-plots", "-o", tmp_path / "sim")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["policy_order"] == labels and sorted(summary["policies"]) == sorted(labels)
    assert summary["policies"]["nearest-first"]["spec"].endswith("navigation_rules.yaml")
    csv = (tmp_path / "sim" / "timeseries.csv").read_text().splitlines()
    assert {line.split(",")[0] for line in csv[1:]} == set(labels)
    for label in labels:
        assert label in r.stdout
    r = cli("evaluate", NAV, *specs, "--objective", "discounted", "--json")
    assert r.returncode == 0, r.stderr
    pols = json.loads(r.stdout)["policies"]
    assert sorted(pols) == sorted(labels)
    assert all(pols[label]["controller"] == label for label in labels)


# --- 2. tables within 80 columns -----------------------------------------------------------------

def _numbers_of_simulation(s: dict) -> list[str]:
    out = [f"{s['events']:,}"]
    for c in (s["reward"]["per_time"], s["reward"]["total"], s["until"]["probability"]):
        lo, hi = c["ci95"]
        out += [f"{c['mean']:.6g}", f"± {(hi - lo) / 2:.2g}"]
    return out


@pytest.mark.parametrize("long", [False, True], ids=["short-labels", "long-labels"])
def test_simulate_table_fits_80_columns_with_every_label_and_number(nav, tmp_path, long):
    d = nav["dir"]
    pols = [d / f"{LONG_STEM}.npz", d / "long.yaml"] if long else [d / "policy.npz", d / "greedy.yaml"]
    args = [NAV, "-p", pols[0], "-p", "random", "-p", pols[1], "-p", "first", "--runs", "8", "--horizon", "60",
            "--until", "L3 >= 1", "--no-plots", "-o", tmp_path / "sim"]
    r = cli("simulate", *args)
    assert r.returncode == 0, r.stderr
    fits(r.stdout)
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert len(summary["policy_order"]) == 4
    for label in summary["policy_order"]:
        assert label in r.stdout
        for number in _numbers_of_simulation(summary["policies"][label]):
            assert number in r.stdout, (label, number)
    if not long:  # still one table: a row per policy, each CI's mean and half-width stacked
        assert r.stdout.count("┏") == 1
    wide = cli("simulate", *args[:-1], tmp_path / "wide", columns=200)
    assert wide.returncode == 0, wide.stderr  # room enough: one line per policy
    assert wide.stdout.count("┏") == 1 and max(len(x) for x in wide.stdout.splitlines()) > 80


@pytest.mark.parametrize("long", [False, True], ids=["short-labels", "long-labels"])
def test_evaluate_tables_fit_80_columns_with_every_label_and_number(nav, long):
    d = nav["dir"]
    pols = [d / f"{LONG_STEM}.npz", d / "long.yaml"] if long else [d / "policy.npz", d / "greedy.yaml"]
    args = [NAV, "-p", pols[0], "-p", "random", "-p", pols[1], "-p", "first", "--objective", "average"]
    r = cli("evaluate", *args)
    assert r.returncode == 0, r.stderr
    fits(r.stdout)
    res = json.loads(cli("evaluate", *args, "--json").stdout)["policies"]
    assert len(res) == 4
    for label, ev in res.items():
        assert label in r.stdout
        f = ev["time_fraction"]
        for number in (f"{ev['value']:.10g}", f"{f['tangible']:.3f}/{f['wait']:.3f}/{f['dead']:.3f}"):
            assert number in r.stdout, (label, number)
        for name, thr in sorted(ev["throughput"].items(), key=lambda kv: -kv[1])[:1]:
            assert name in r.stdout and f"{thr:.6g}" in r.stdout


def test_print_fitted_shortens_then_stacks(monkeypatch):
    from gspnr_cli.cli.simulate import print_fitted

    def show(width, groups, compact=None):
        buf = io.StringIO()
        print_fitted(Console(file=buf, width=width, highlight=False, soft_wrap=True), "title",
                     [("policy", "left"), ("a quantity", "right"), ("another quantity", "right")], groups, compact)
        return buf.getvalue()

    groups = [("p1", [["123456.789 ± 12", "-1.5e+06 ± 3e+05"]]), ("p2", [["1 ± 0", "2 ± 0.5"]])]
    one_line = show(80, groups)
    assert one_line.count("┏") == 1 and "123456.789 ± 12" in one_line
    narrow = show(36, groups, compact=lambda c: c.replace(" ± ", "\n± "))
    fits(narrow, 36)
    assert narrow.count("┏") == 1 and "123456.789" in narrow and "± 3e+05" in narrow
    stacked = show(40, groups)  # no compact form: one table per policy
    fits(stacked, 40)
    assert stacked.count("┏") == 0 and "p1" in stacked and "-1.5e+06 ± 3e+05" in stacked
    assert "another quantity" in stacked


# --- 3. evaluate's progress ----------------------------------------------------------------------

@pytest.mark.parametrize("objective", ["discounted", "average"])
def test_evaluation_reports_phases_iterations_and_residual(nav, objective):
    from gspnr_cli.evaluation import evaluate

    sub = load_controllers(["random"], nav["net"])[0]
    seen = []
    ev = evaluate(sub.states, sub.mdp, sub.controller, objective, solver="iterative",
                  progress=lambda *a: seen.append(a))
    its = [(p, i, r) for p, i, r in seen if i is not None]
    assert its and all(isinstance(i, int) and isinstance(r, float) for _, i, r in its)
    assert any("BiCGSTAB" in p for p, _, _ in its)
    assert seen[0][0] == "markov chain"
    direct = []
    ev2 = evaluate(sub.states, sub.mdp, sub.controller, objective, solver="direct",
                   progress=lambda *a: direct.append(a))
    assert any("sparse LU factorization" in p for p, _, _ in direct)
    assert all(i is None for _, i, _ in direct)
    assert ev.value == pytest.approx(ev2.value, rel=1e-9, abs=1e-12)


class _Bar:
    """A stand-in progress display: records every info text."""

    def __init__(self):
        self.infos: list[str] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def add_task(self, description, **fields):
        self.infos.append(fields.get("info", ""))
        return 0

    def update(self, task, **fields):
        if "info" in fields:
            self.infos.append(fields["info"])

    def advance(self, task, k=1):
        pass


@pytest.mark.parametrize("solver", ["iterative", "direct"])
def test_evaluate_progress_shows_iterations_and_residual_or_the_phase(monkeypatch, solver):
    import gspnr_cli.cli.evaluate as cmd

    bar = _Bar()
    monkeypatch.setattr(cmd, "progress", lambda: bar)
    r = runner.invoke(app, ["evaluate", str(NAV), "-p", "random", "--objective", "average", "--solver", solver])
    assert r.exit_code == 0, r.output
    if solver == "iterative":
        assert any("iteration" in i and "residual" in i and "BiCGSTAB" in i for i in bar.infos), bar.infos
    else:
        assert any("sparse LU" in i for i in bar.infos), bar.infos


def test_progress_info_text():
    from gspnr_cli.cli.common import progress_info

    assert progress_info("values: BiCGSTAB (1,000 unknowns)", 120, 3.14e-9) == \
        "values: BiCGSTAB (1,000 unknowns), iteration 120, residual 3.14e-09"
    assert progress_info("values: sparse LU solve (5 unknowns)") == "values: sparse LU solve (5 unknowns)"


# --- 4. shell completion -------------------------------------------------------------------------

def test_help_offers_shell_completion():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0
    assert "--install-completion" in r.output and "--show-completion" in r.output


def test_completion_script_and_completions():
    r = cli("--show-completion", "bash")
    assert r.returncode == 0 and "_GSPNR_COMPLETE" in r.stdout
    env = dict(os.environ, _GSPNR_COMPLETE="complete_bash", COMP_WORDS="gspnr evaluate --obj", COMP_CWORD="2")
    r = subprocess.run([str(BIN / "gspnr")], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ["--objective"]
    env.update(COMP_WORDS="gspnr si", COMP_CWORD="1")
    r = subprocess.run([str(BIN / "gspnr")], capture_output=True, text=True, env=env, timeout=60)
    assert r.stdout.split() == ["simulate"]
