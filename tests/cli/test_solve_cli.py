"""`gspnr solve` and `gspnr policy`: summaries, the policy.npz artifact, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import invoke as run

from gspnr_cli.io import load_net
from gspnr_cli.planning.policy_file import load as load_policy
from gspnr_cli.planning.mdp import RANDOM_SWITCH, WAIT





@pytest.fixture
def nav(root):
    return root / "models/navigation.yaml"


def test_solve_json_summary_figure1(nav, tmp_path):
    out = tmp_path / "p.npz"
    r = run("solve", nav, "-o", out, "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert (s["markings"], s["vanishing"], s["tangible"], s["dead"]) == (23, 13, 10, 0)
    assert s["states"] == 23 and s["eta"] == pytest.approx(1.2)  # max exit rate 0.2 (2 x 0.1) + 1
    assert s["objective"] == "discounted" and s["gamma"] == 0.99
    assert s["bound"] <= 1e-6 and s["iterations"] > 0
    assert set(s["seconds"]) == {"explore", "build", "solve", "compile", "jit_load"}  # (jit: tests/planning/test_jit.py)
    for key in ("choices", "nonzeros", "value", "net_id"):
        assert key in s
    pol = load_policy(str(out))
    assert pol.values[0] == pytest.approx(s["value"])
    assert pol.net_id == load_net(str(nav)).net_id


def test_solve_allow_wait_forty_states(nav):
    r = run("solve", nav, "--allow-wait", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["markings"] == 28 and s["states"] == 40


def test_policy_is_byte_identical(nav, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert run("solve", nav, "-o", a).exit_code == 0
    assert run("solve", nav, "-o", b).exit_code == 0
    assert a.read_bytes() == b.read_bytes()


def test_policy_contents(nav, tmp_path):
    out = tmp_path / "p.npz"
    assert run("solve", nav, "-o", out, "--allow-wait").exit_code == 0
    with np.load(out, allow_pickle=False) as z:
        assert str(z["format"]) == "gspnr-policy/1"
        assert z["markings"].dtype == np.uint8 and z["markings"].shape == (40, 7)
        assert json.loads(str(z["params"]))["allow_wait"] is True
        assert set(z["kind"].tolist()) == {0, 1, 3}
        acts = z["action"]
        names = [str(x) for x in z["transitions"]]
        # tangible markings and wait copies wait; vanishing ones fire an action or wait
        assert (acts[z["kind"] == 0] == WAIT).all() and (acts[z["kind"] == 3] == WAIT).all()
        van = acts[z["kind"] == 1]
        assert all(a == WAIT or names[a].startswith("Go") for a in van.tolist())
        assert RANDOM_SWITCH not in acts.tolist()


def test_policy_show_and_query(nav, tmp_path):
    out = tmp_path / "p.npz"
    assert run("solve", nav, "-o", out).exit_code == 0
    r = run("policy", "show", out, "--net", nav, "--json", "--limit", "3")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["shown"] == 3 and d["decision_states"] == 5
    assert d["rows"][0]["marking"] == "L1=2" and d["rows"][0]["action"].startswith("Go")
    r = run("policy", "query", out, "--marking", "L1=1,NavigatingL1-L2=1", "--json")
    assert r.exit_code == 0, r.output
    q = json.loads(r.stdout)
    assert q["kind"] == "vanishing" and q["choices"] == 2 and q["action"] in ("GoL1-L2", "GoL1-L3")
    r = run("policy", "query", out, "--marking", "L2=2")
    assert r.exit_code == 2 and "not reachable" in r.stderr
    r = run("policy", "query", out, "--marking", "Nowhere=1")
    assert r.exit_code == 2 and "unknown place 'Nowhere'" in r.stderr


def test_policy_show_counts_the_rest_with_thousands_separators(root, tmp_path):
    """models/solar_farm.yaml: the note after the shown rows counts the decision states left
    out (the --json view's count, less the rows shown) as the header does, 1,234 not 1234."""
    out = tmp_path / "p.npz"
    net = root / "models/solar_farm.yaml"
    assert run("solve", net, "-o", out).exit_code == 0
    d = json.loads(run("policy", "show", out, "--net", net, "--json", "--limit", "0").stdout)
    left = d["decision_states"] - 3
    assert left >= 1000
    r = run("policy", "show", out, "--net", net, "--limit", "3")
    assert r.exit_code == 0, r.output
    assert f"({left:,} more; --limit 0 shows all)" in r.stderr


def test_policy_net_mismatch_is_refused(root, nav, tmp_path):
    out = tmp_path / "p.npz"
    assert run("solve", nav, "-o", out).exit_code == 0
    r = run("policy", "show", out, "--net", root / "models/cleaning.yaml")
    assert r.exit_code == 2
    assert "was solved for net sha256:" in r.stderr and "but the net given is sha256:" in r.stderr


@pytest.mark.parametrize("args, message", [
    (["--gamma", "1.0"], "--gamma must be in (0, 1)"),
    (["--gamma", "0"], "--gamma must be in (0, 1)"),
    (["--objective", "forever"], "--objective must be discounted, total, average, probability or time, got 'forever'"),
    (["--method", "magic"], "--method must be value-iteration or policy-iteration, got 'magic'"),
    (["--epsilon", "0"], "--epsilon must be > 0"),
    (["--eta", "0.1"], "must exceed the maximal exit rate"),
    (["--max-states", "5"], "more than --max-states 5"),
    (["--objective", "total"], "total reward is unbounded"),
])
def test_bad_solve_input(nav, tmp_path, args, message):
    out = tmp_path / "p.npz"
    out.write_bytes(b"previous")
    r = run("solve", nav, "-o", out, *args)
    assert r.exit_code == 2, r.output
    assert message in r.stderr and "Traceback" not in r.output
    assert len(r.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == b"previous"  # not truncated or half-written


def test_unbounded_net_refused(tmp_path):
    f = tmp_path / "grow.yaml"
    f.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B]\n"
                 "transitions:\n  - {name: grow, kind: timed, rate: 1, in: [A], out: [A, B]}\n")
    r = run("solve", f, "--token-bound", "50")
    assert r.exit_code == 2 and "exceeds --token-bound 50" in r.stderr


def test_corrupt_policy_refused(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    r = run("policy", "show", bad)
    assert r.exit_code == 2 and "not a readable policy.npz" in r.stderr
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("gspnr-policy/9"))
    r = run("policy", "show", other)
    assert r.exit_code == 2 and "unsupported policy format 'gspnr-policy/9'" in r.stderr


def test_solve_average_and_minimize(root):
    r = run("solve", root / "models/cleaning.yaml", "--objective", "average", "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["method"] == "value-iteration" and s["bound"] <= 1e-6
    assert s["value"] == pytest.approx(2 / 3, abs=1e-6)  # within the default --epsilon
    r = run("solve", root / "models/cleaning.yaml", "--objective", "average", "--method", "policy-iteration", "--json")
    assert json.loads(r.stdout)["value"] == pytest.approx(2 / 3, abs=1e-9)  # exact
    r = run("solve", root / "models/cleaning.yaml", "--objective", "average", "--minimize", "--epsilon", "1e-10",
            "--json")
    assert r.exit_code == 0, r.output
    # the cheapest long run: both robots travel all the time (-0.1 per robot per time unit;
    # deciding at a location takes no time)
    assert json.loads(r.stdout)["value"] == pytest.approx(-0.2, abs=1e-9)
