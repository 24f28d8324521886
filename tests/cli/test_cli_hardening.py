"""Bad input on the command line: one `error:` line on stderr and exit code 2, never a
traceback; strict JSON on stdout; sizes refused when their memory is known to exceed what is
available; bounded messages; usage errors like every other error; help with choices and `-h`."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from conftest import invoke as run

from gspnr_cli.cli import common
from gspnr_cli.errors import GspnrError

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = [["validate"], ["compose"], ["import"], ["info"], ["render"], ["schema"], ["solve"], ["policy"],
            ["policy", "show"], ["policy", "query"], ["simulate"], ["evaluate"], ["execute"], ["mock-robots"],
            ["report"]]




def one_error_line(r) -> str:
    assert r.exit_code == 2, (r.exit_code, r.output)
    assert "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


def strict_loads(text: str):
    def refuse(name: str):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def nav(tmp_path_factory) -> Path:
    net = tmp_path_factory.mktemp("nav") / "net.json"
    r = run("compose", ROOT / "models/navigation.yaml", "-o", net)
    assert r.exit_code == 0, r.output
    return net


# --- numeric options -----------------------------------------------------------------------------

BAD_FLOATS = [
    # solve
    (["solve"], "--gamma", "inf"), (["solve"], "--gamma", "nan"), (["solve"], "--gamma", "-inf"),
    (["solve"], "--gamma", "1e400"), (["solve"], "--gamma", "1.5"), (["solve"], "--gamma", "0"),
    (["solve"], "--epsilon", "inf"), (["solve"], "--epsilon", "nan"), (["solve"], "--epsilon", "0"),
    (["solve"], "--epsilon", "-1e-3"),
    (["solve"], "--eta", "inf"), (["solve"], "--eta", "nan"), (["solve"], "--eta", "0"), (["solve"], "--eta", "-2"),
    (["solve", "--objective", "total"], "--gamma", "inf"),
    # simulate
    (["simulate"], "--horizon", "inf"), (["simulate"], "--horizon", "nan"), (["simulate"], "--horizon", "0"),
    (["simulate"], "--horizon", "-5"),
    # evaluate
    (["evaluate", "-p", "random", "--objective", "discounted"], "--gamma", "inf"),
    (["evaluate", "-p", "random", "--objective", "discounted"], "--gamma", "nan"),
    (["evaluate", "-p", "random", "--objective", "discounted"], "--gamma", "1"),
    (["evaluate", "-p", "random", "--objective", "discounted"], "--gamma", "-0.5"),
    (["evaluate", "-p", "random", "--objective", "average"], "--gamma", "nan"),
]


@pytest.mark.parametrize("cmd, option, value", BAD_FLOATS,
                         ids=[f"{c[0]}{len(c)}{o}={v}" for c, o, v in BAD_FLOATS])
def test_non_finite_or_out_of_range_float_refused(nav, cmd, option, value):
    extra = ["--horizon", "10"] if cmd[0] == "simulate" and option != "--horizon" else []
    line = one_error_line(run(cmd[0], nav, *cmd[1:], *extra, option, value))
    assert option in line
    assert "must be" in line


@pytest.mark.parametrize("args, option", [
    (["--time-scale", "inf"], "--time-scale"), (["--time-scale", "-1"], "--time-scale"),
    (["--max-time", "nan"], "--max-time"), (["--server-timeout", "inf"], "--server-timeout"),
    (["--reject", "nan"], "--reject"), (["--abort", "1.5"], "--abort"),
])
def test_execute_float_options_refused(nav, tmp_path, args, option):
    r = run("execute", nav, "-p", "random", "-c", ROOT / "execution/navigation.yaml", "--backend", "sim",
            "--log", tmp_path / "run.jsonl", *args)
    assert option in one_error_line(r)
    assert not (tmp_path / "run.jsonl").exists()


@pytest.mark.parametrize("args, option", [(["--mean", "inf"], "--mean"), (["--time-scale", "nan"], "--time-scale"),
                                          (["--reject", "-0.1"], "--reject")])
def test_mock_robots_float_options_refused(args, option):
    assert option in one_error_line(run("mock-robots", ROOT / "execution/navigation.yaml", *args))


def test_eta_below_the_max_exit_rate_says_so(nav):
    line = one_error_line(run("solve", nav, "--eta", "0.1"))
    assert "--eta 0.1 must exceed the maximal exit rate" in line


@pytest.mark.parametrize("value, message", [
    ("inf", "--eta must be a finite number > 0, got inf"),
    ("0", "--eta must be > 0, got 0"),
])
def test_number_messages(nav, value, message):
    assert message in one_error_line(run("solve", nav, "--eta", value))


def test_check_number():
    common.check_number("--x", None, gt=0.0)
    common.check_number("--x", 0.5, gt=0.0, lt=1.0)
    common.check_number("--x", 0, ge=0)
    for value, bounds, message in ((float("inf"), {}, "--x must be a finite number, got inf"),
                                   (float("nan"), {"ge": 0.0, "le": 1.0}, "--x must be a finite number in [0, 1]"),
                                   (1.0, {"gt": 0.0, "lt": 1.0}, "--x must be in (0, 1), got 1"),
                                   (0, {"ge": 1}, "--x must be >= 1, got 0"),
                                   (2.5, {"le": 2.0}, "--x must be <= 2, got 2.5")):
        with pytest.raises(GspnrError, match=message.replace("(", r"\(").replace(")", r"\)")
                           .replace("[", r"\[").replace("]", r"\]")):
            common.check_number("--x", value, **bounds)


# --- strict JSON ---------------------------------------------------------------------------------

def test_solve_json_is_strict(nav, tmp_path):
    r = run("solve", nav, "-o", tmp_path / "p.npz", "--json")
    assert r.exit_code == 0, r.output
    s = strict_loads(r.stdout)
    assert s["eta"] > 0 and s["value"] == s["value"]


def test_eta_inf_never_reaches_json(nav):
    r = run("solve", nav, "--eta", "inf", "--json")
    assert r.exit_code == 2 and r.stdout == ""
    assert "Infinity" not in r.output


@pytest.mark.parametrize("cmd", [
    ["info", ROOT / "models/navigation.yaml", "--json"],
    ["validate", ROOT / "models/navigation.yaml", "--json"],
    ["evaluate", ROOT / "models/navigation.yaml", "-p", "random", "--objective", "average", "--json"],
    ["simulate", ROOT / "models/navigation.yaml", "--runs", "5", "--horizon", "10", "--json"],
])
def test_other_json_outputs_are_strict(cmd):
    r = run(*cmd)
    assert r.exit_code == 0, r.output
    strict_loads(r.stdout)


def test_emit_json_writes_non_finite_numbers_as_null(capsys):
    common.emit_json({"a": float("inf"), "b": [float("nan"), -float("inf"), 1.5], "c": {"d": (2, float("nan"))}})
    assert strict_loads(capsys.readouterr().out) == {"a": None, "b": [None, None, 1.5], "c": {"d": [2, None]}}


# --- sizes known in advance ----------------------------------------------------------------------

@pytest.mark.parametrize("args, what", [
    (["--runs", "10000000000"], "--runs 10,000,000,000 x --grid 100"),
    (["--grid", "1000000000"], "--runs 100 x --grid 1,000,000,000"),
])
def test_huge_simulation_refused_quickly(nav, tmp_path, args, what):
    t0 = time.perf_counter()
    r = run("simulate", nav, "--horizon", "10", *args, "-o", tmp_path / "out")
    assert time.perf_counter() - t0 < 20
    line = one_error_line(r)
    assert what in line and "needs about" in line and "available" in line
    assert not (tmp_path / "out").exists()


def test_memory_message_names_both_sizes(nav, monkeypatch):
    monkeypatch.setattr(common, "available_memory", lambda: 20 * 10**9)
    line = one_error_line(run("simulate", nav, "--horizon", "10", "--runs", "10000000000"))
    assert line.startswith("error: --runs 10,000,000,000 x --grid 100")
    assert " TB of memory, 20 GB available" in line


def test_memory_check_passes_ordinary_runs(nav, monkeypatch):
    monkeypatch.setattr(common, "available_memory", lambda: 2 * 10**9)
    r = run("simulate", nav, "--horizon", "10", "--runs", "50", "--grid", "20")
    assert r.exit_code == 0, r.output


def test_memory_estimate_grows_with_the_sizes():
    from gspnr_cli.simulation.experiment import memory_estimate

    base = memory_estimate(100, 100, 1, 8, 7, 1, 1)
    assert memory_estimate(200, 100, 1, 8, 7, 1, 1) > base
    assert memory_estimate(100, 1000, 1, 8, 7, 1, 1) > base
    assert memory_estimate(100, 100, 2, 8, 7, 1, 1) > base
    assert memory_estimate(10**10, 100, 1, 8, 7, 1, 1) > 10**12


def test_human_bytes():
    assert common.human_bytes(1.2e12) == "1.2 TB"
    assert common.human_bytes(20e9) == "20 GB"
    assert common.human_bytes(512) == "512 bytes"


def test_available_memory_is_known_here():
    avail = common.available_memory()
    assert avail is None or avail >= 0


# --- message length ------------------------------------------------------------------------------

def test_unbounded_net_message_is_bounded(tmp_path):
    f = tmp_path / "grow.yaml"
    f.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B]\n"
                 "transitions:\n  - {name: T, kind: timed, rate: 1, in: [A], out: [A, B]}\n")
    line = one_error_line(run("solve", f, "--token-bound", "3000"))
    assert len(line) < 2000
    assert "exceeds --token-bound 3000" in line and "3,001 steps" in line
    assert line.count("T") < 40  # the first and last steps only


def test_short_path_shown_whole(tmp_path):
    f = tmp_path / "grow.yaml"
    f.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B]\n"
                 "transitions:\n  - {name: grow, kind: timed, rate: 1, in: [A], out: [A, B]}\n")
    line = one_error_line(run("solve", f, "--token-bound", "2"))
    assert "reached after grow -> grow -> grow (3 steps)" in line


def test_error_printer_caps_long_messages(monkeypatch):
    import gspnr_cli.model.analysis as analysis

    def boom(net):
        raise GspnrError("x" * 100_000)

    monkeypatch.setattr(analysis, "summary", boom)
    line = one_error_line(run("info", ROOT / "models/navigation.yaml"))
    assert len(line) <= common.MAX_MESSAGE
    assert line.endswith("(100,007 characters in all)")


def test_internal_error_capped(monkeypatch):
    import gspnr_cli.model.analysis as analysis

    def boom(net):
        raise ZeroDivisionError("y" * 50_000)

    monkeypatch.setattr(analysis, "summary", boom)
    monkeypatch.delenv("GSPNR_DEBUG", raising=False)
    r = run("info", ROOT / "models/navigation.yaml")
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) <= common.MAX_MESSAGE and "characters in all" in lines[0]


# --- usage errors --------------------------------------------------------------------------------

@pytest.mark.parametrize("args, expected", [
    (["solve", "{nav}", "--gama", "0.9"],
     "error: gspnr solve: no such option '--gama' (did you mean '--gamma'?); see 'gspnr solve --help'"),
    (["solve"], "error: gspnr solve: missing argument 'SOURCE'; see 'gspnr solve --help'"),
    (["solve", "{nav}", "--objective", "forever"],
     "error: gspnr solve: --objective must be discounted, total, average, probability or time, got 'forever'; "
     "see 'gspnr solve --help'"),
    (["solve", "{nav}", "--gamma", "abc"], "error: gspnr solve: --gamma must be a number, got 'abc'; "
                                           "see 'gspnr solve --help'"),
    (["solve", "{nav}", "--max-states", "1.5"], "error: gspnr solve: --max-states must be an integer, got '1.5'"),
    (["sovle"], "error: gspnr: no such command 'sovle' (did you mean 'solve'?); see 'gspnr --help'"),
    (["policy", "shw"], "error: gspnr policy: no such command 'shw' (did you mean 'show'?)"),
    (["evaluate", "{nav}"], "error: gspnr evaluate: missing option '--policy' / '-p'; see 'gspnr evaluate --help'"),
    (["simulate", "{nav}", "--horizon", "1", "--on-missing", "maybe"],
     "error: gspnr simulate: --on-missing must be error or random, got 'maybe'"),
    (["execute", "{nav}", "-p", "random", "-c", "x.yaml", "--backend", "gazebo"],
     "error: gspnr execute: --backend must be ros2 or sim, got 'gazebo'"),
    (["info", "{nav}", "extra"], "error: gspnr info: got unexpected extra argument(s) (extra)"),
    (["solve", "{nav}", "--gamma"], "error: gspnr solve: option '--gamma' requires an argument"),
])
def test_usage_error_is_one_line(nav, args, expected):
    line = one_error_line(run(*[str(nav) if a == "{nav}" else a for a in args]))
    assert line.startswith(expected), line


def test_usage_error_in_a_child_process(nav):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "gspnr_cli", "solve", str(nav), "--gama", "1"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        "error: gspnr solve: no such option '--gama' (did you mean '--gamma'?); see 'gspnr solve --help'"]


# --- help ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("cmd", [[], *COMMANDS], ids=["gspnr", *(" ".join(c) for c in COMMANDS)])
@pytest.mark.parametrize("flag", ["-h", "--help"])
def test_help_flags(cmd, flag):
    r = run(*cmd, flag)
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("Usage: gspnr")
    for noise in ("<str>", "<int>", "<float>", "<list[", "<bool>"):
        assert noise not in r.stdout, (noise, r.stdout)
    if cmd:
        assert f"  Example: gspnr {' '.join(cmd)}" in r.stdout, r.stdout


@pytest.mark.parametrize("cmd, shown", [
    (["solve"], "--objective [discounted|total|average|probability|time]"),
    (["solve"], "--method [value-iteration|policy-iteration]"),
    (["evaluate"], "--objective [discounted|total|average|probability|time]"),
    (["evaluate"], "--solver [auto|direct|iterative]"),
    (["evaluate"], "--on-missing [random|first|error]"),
    (["simulate"], "--on-missing [error|random]"),
    (["execute"], "--backend [ros2|sim]"),
    (["execute"], "--on-missing [error|random|wait]"),
    (["render"], "--format [dot|svg|png|pdf]"),
])
def test_choices_in_help(cmd, shown):
    r = run(*cmd, "--help")
    assert r.exit_code == 0 and shown in r.stdout, r.stdout


def test_choices_still_work(nav, tmp_path):
    r = run("solve", nav, "--objective", "average", "--method", "policy-iteration", "--json")
    assert r.exit_code == 0, r.output
    s = strict_loads(r.stdout)
    assert s["objective"] == "average" and s["method"] == "policy-iteration"
