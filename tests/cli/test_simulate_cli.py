"""`gspnr simulate` on the command line: outputs, reproducibility, bad input (exit 2, nothing written)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


from conftest import invoke



gspnr = invoke


@pytest.fixture(scope="module")
def nav(tmp_path_factory, request):
    root = request.config.rootpath
    d = tmp_path_factory.mktemp("nav")
    net = d / "net.json"
    assert gspnr("compose", str(root / "models" / "navigation.yaml"), "-o", str(net)).exit_code == 0
    pol = d / "policy.npz"
    r = gspnr("solve", str(net), "--objective", "average", "-o", str(pol), "--json")
    assert r.exit_code == 0, r.output
    return {"net": str(net), "policy": str(pol), "value": json.loads(r.stdout)["value"], "dir": d}


def files(d) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_outputs_and_json(nav, tmp_path):
    out = tmp_path / "sim"
    r = gspnr("simulate", nav["net"], "--policy", nav["policy"], "--policy", "random", "--policy", "first",
              "--runs", "40", "--horizon", "500", "--seed", "7", "--tokens", "L*", "--traces", "-o", str(out),
              "--json")
    assert r.exit_code == 0, r.output
    assert set(files(out)) == {"summary.json", "timeseries.csv", "traces.jsonl", "firings.png", "reward.png"}
    s = json.loads(r.stdout)
    assert s == json.loads((out / "summary.json").read_text())
    assert s["policy_order"] == ["policy", "random", "first"] and set(s["policies"]) == set(s["policy_order"])
    p = s["policies"]["policy"]
    assert p["runs"] == 40 and p["horizon"] == 500
    assert s["tracked"] == ["GoL1-L3"]  # the transition with a reward
    # firings and throughput per transition agree; tokens of all places sum to the 2 robots
    t = p["transitions"]["GoL1-L3"]
    assert t["throughput"] == pytest.approx(t["firings"] / 500)
    assert sum(p["tokens"].values()) == pytest.approx(2.0)
    lo, hi = p["reward"]["per_time"]["ci95"]
    assert lo < p["reward"]["per_time"]["mean"] < hi
    # traces: one line per event of every policy, in run order
    lines = (out / "traces.jsonl").read_text().splitlines()
    assert len(lines) == sum(x["events"] for x in s["policies"].values())
    first = json.loads(lines[0])
    assert set(first) == {"policy", "run", "time", "transition", "action", "state", "marking"}
    # timeseries: per policy, reward + tracked firings + L1..L3 tokens, 100 grid points each
    csv = (out / "timeseries.csv").read_text().splitlines()
    assert csv[0] == "policy,quantity,time,mean,std,q05,q50,q95"
    assert len(csv) - 1 == 3 * (1 + 1 + 3) * 100
    assert (out / "firings.png").read_bytes()[:4] == b"\x89PNG"


def test_byte_identical_seeds_and_jobs(nav, tmp_path):
    args = ["simulate", nav["net"], "-p", nav["policy"], "-p", "random", "--runs", "130", "--horizon", "300",
            "--traces"]
    outs = {}
    for name, extra in {"a": ["--seed", "3"], "b": ["--seed", "3"], "j2": ["--seed", "3", "--jobs", "2"],
                        "other": ["--seed", "4"]}.items():
        r = gspnr(*args, *extra, "-o", str(tmp_path / name))
        assert r.exit_code == 0, r.output
        outs[name] = files(tmp_path / name)
    assert outs["a"] == outs["b"] == outs["j2"]
    assert outs["a"]["summary.json"] != outs["other"]["summary.json"]
    # rerun into the same directory without --traces and plots: the old ones go, others stay
    (tmp_path / "a" / "notes.txt").write_text("mine")
    r = gspnr(*args[:-1], "--seed", "3", "--no-plots", "-o", str(tmp_path / "a"))
    assert r.exit_code == 0
    assert set(files(tmp_path / "a")) == {"summary.json", "timeseries.csv", "notes.txt"}


def test_until(nav, tmp_path):
    r = gspnr("simulate", nav["net"], "--runs", "50", "--until", "L3 >= 1", "--seed", "1", "--json")
    assert r.exit_code == 0, r.output
    u = json.loads(r.stdout)["policies"]["random"]["until"]
    assert u["reached"] == 50 and u["probability"]["mean"] == 1.0
    assert u["time_to_reach"]["mean"] > 0
    r = gspnr("simulate", nav["net"], "--runs", "50", "--until", "L3 >= 1", "--horizon", "0.001", "--json")
    assert json.loads(r.stdout)["policies"]["random"]["until"]["reached"] == 0


def test_durations_cli(nav, tmp_path):
    dur = tmp_path / "d.yaml"
    dur.write_text("kind: durations\ndurations:\n  'Arrived*': {dist: deterministic}\n")
    r = gspnr("simulate", nav["net"], "-p", nav["policy"], "--runs", "20", "--horizon", "200", "--durations",
              str(dur), "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["durations"]["ArrivedL1-L3"] == "deterministic"
    assert s["policies"]["policy"]["events"] > 0


def test_rules_file_policy(nav, tmp_path):
    rules = tmp_path / "prefer_l3.yaml"
    rules.write_text("kind: policy-rules\nfallback: error\nrules:\n  - prefer: ['GoL1-L3', '@any']\n")
    r = gspnr("simulate", nav["net"], "-p", str(rules), "--runs", "20", "--horizon", "300", "--json")
    assert r.exit_code == 0, r.output
    p = json.loads(r.stdout)["policies"]["prefer_l3"]
    assert p["transitions"]["GoL1-L2"]["firings"] == 0  # always preferred away
    assert p["missing"]["visits"] == 0


def test_missing_state_error(nav, tmp_path):
    rules = tmp_path / "partial.yaml"
    rules.write_text("kind: policy-rules\nfallback: error\nrules:\n  - when: 'L1 >= 2'\n    prefer: 'GoL1-L2'\n")
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "gspnr_cli", "simulate", nav["net"], "-p", str(rules), "--runs", "5",
                        "--horizon", "100", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.startswith("error: policy 'partial' has no decision for the marking [")
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()
    r = gspnr("simulate", nav["net"], "-p", str(rules), "--runs", "5", "--horizon", "100", "--on-missing",
              "random", "--json")
    assert r.exit_code == 0
    assert json.loads(r.stdout)["policies"]["partial"]["missing"]["visits"] > 0


@pytest.mark.parametrize("args,message", [
    (["--runs", "0", "--horizon", "5"], "--runs must be >= 1"),
    (["--horizon", "-5"], "--horizon must be > 0, got -5"),
    ([], "give --horizon"),
    (["--horizon", "5", "--until", "L1 >="], "--until 'L1 >='"),
    (["--horizon", "5", "--until", "Nowhere >= 1"], "unknown place 'Nowhere'"),
    (["--horizon", "5", "-p", "thing.txt"], "unknown policy type"),
    (["--horizon", "5", "-p", "missing.npz"], "missing.npz: no such file"),
    (["--horizon", "5", "--track", "Nope*"], "--track Nope*: matches no transition"),
    (["--horizon", "5", "--jobs", "0"], "--jobs must be >= 1"),
    (["--horizon", "5", "--seed", "-1"], "--seed must be >= 0"),
    (["--horizon", "5", "--durations", "nowhere.yaml"], "nowhere.yaml: no such file"),
    (["--horizon", "5", "--grid", "1"], "--grid must be >= 2"),
    (["--horizon", "5", "--on-missing", "maybe"], "--on-missing must be error or random"),
])
def test_bad_input_exit_2_nothing_written(nav, tmp_path, args, message):
    out = tmp_path / "never"
    r = gspnr("simulate", nav["net"], *args, "-o", str(out))
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert not out.exists()


def test_policy_net_mismatch(nav, tmp_path, request):
    root = request.config.rootpath
    other = tmp_path / "cleaning.json"
    assert gspnr("compose", str(root / "models" / "cleaning.yaml"), "--map", str(root / "maps" / "three_rooms.yaml"),
                 "-o", str(other)).exit_code == 0
    out = tmp_path / "never"
    r = gspnr("simulate", str(other), "-p", nav["policy"], "--horizon", "5", "-o", str(out))
    assert r.exit_code == 2 and "was solved for net" in r.output and not out.exists()


def test_bad_durations_file_located(nav, tmp_path):
    dur = tmp_path / "d.yaml"
    dur.write_text("kind: durations\ndurations:\n  GoL1-L3: {dist: deterministic}\n")
    out = tmp_path / "never"
    r = gspnr("simulate", nav["net"], "--horizon", "5", "--durations", str(dur), "-o", str(out))
    assert r.exit_code == 2
    assert f"{dur}:3:3: durations entry 'GoL1-L3': matches only immediate transitions" in r.output
    assert not out.exists()


def test_output_is_a_file(nav, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = gspnr("simulate", nav["net"], "--horizon", "5", "-o", str(f))
    assert r.exit_code == 2 and "expected an output directory" in r.output
    assert f.read_text() == "x"
