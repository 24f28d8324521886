"""The net-level engine (``simulate --engine net``): the same semantics as the table-driven engine
on the enumerated MDP, checked statistically (means within a few standard errors of each other)
on shipped models and random nets, plus its reproducibility and its reach past --max-states."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from gspnr_cli.control.net_policy import policy_for
from gspnr_cli.control.specs import load_controllers, load_net_subjects
from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.model.predicates import parse_predicate
from gspnr_cli.planning import net_step as ns
from gspnr_cli.planning.reachability import explore
from gspnr_cli.simulation.net_engine import simulate_net
from gspnr_cli.simulation.simulate import simulate
from gspnr_cli.simulation.tables import SimConfig
from conftest import invoke
from strategies import explore_or_refused, net_of, random_nets

Z = 4.5  # standard errors apart at most (deterministic seeds: no flakiness, still a real check)


def _net(root, name):
    return load_net(str(root / "models" / name))


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    se = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    assert abs(a.mean() - b.mean()) <= Z * se + 1e-9, (what, a.mean(), b.mean(), se)


def _both(net, spec, cfg, allow_wait=False, until=None):
    sub = load_controllers([spec], net, allow_wait=allow_wait)[0]
    pred = parse_predicate(until, net.places) if until else None
    target = pred.holds(sub.states.markings) if pred else None
    table = simulate(sub.states, sub.mdp, sub.controller, cfg, target=target)
    nsub = load_net_subjects([spec], net, allow_wait=allow_wait)[0]
    pol = policy_for(nsub.kind, net, nsub.rules, nsub.missing_mode, until=pred)
    t0 = bool(pred.holds(np.asarray(net.initial))) if pred else False
    data, _ = simulate_net(ns.net_tables(net, allow_wait), pol, cfg, target0=t0)
    return table, data


def _compare(table, data, net):
    _close(table.reward, data.reward, "reward")
    _close(table.events.astype(float), data.events.astype(float), "events")
    busy = np.flatnonzero(table.firings.sum(axis=0) + data.firings.sum(axis=0))
    for t in busy[:6]:
        _close(table.firings[:, t].astype(float), data.firings[:, t].astype(float), net.transitions[t])


@pytest.mark.parametrize("model,spec", [("navigation.yaml", "random"), ("navigation.yaml", "first"),
                                        ("solar_farm.yaml", "random"), ("cleaning_rooms.yaml", "random"),
                                        ("solar_farm.yaml", "solar_farm_handcrafted.yaml")])
def test_same_results_as_the_table_engine_on_shipped_models(root, model, spec):
    net = _net(root, model)
    spec = str(root / "models" / spec) if spec.endswith(".yaml") else spec
    cfg = SimConfig(runs=300, horizon=60.0, seed=3, grid=0)
    table, data = _both(net, spec, cfg)
    _compare(table, data, net)


def test_wait_action_and_until(root):
    net = _net(root, "navigation.yaml")
    cfg = SimConfig(runs=400, horizon=40.0, seed=5, grid=0)
    table, data = _both(net, "random", cfg, allow_wait=True)
    _compare(table, data, net)
    place = next(p for p in net.places if not p.startswith("r.") and net.initial[net.place_index[p]] == 0)
    table, data = _both(net, "random", cfg, until=f"{place} >= 1")
    hit_t, hit_n = np.isfinite(table.hit_time), np.isfinite(data.hit_time)
    _close(hit_t.astype(float), hit_n.astype(float), "P(until)")
    _close(table.end_time, data.end_time, "time")


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(random_nets())
def test_same_results_as_the_table_engine_on_random_nets(net):
    if explore_or_refused(net, max_states=2000) is None:
        return  # timeless traps, unbounded nets: nothing to compare (recorded)
    cfg = SimConfig(runs=200, horizon=8.0, seed=11, grid=0, max_events=5000)
    for spec in ("random", "first"):
        try:
            table, data = _both(net, spec, cfg)
        except GspnrError as e:  # a controller that loops through immediate choices: both refuse
            assert "loops through immediate choices" in str(e)
            continue
        if table.truncated.any() or data.truncated.any():
            continue
        _compare(table, data, net)


def test_hand_derived_rates():
    """One robot alternates between two places (rates 2 and 1): mean reward rate 2/3 of the
    time in A (reward 1 per unit of time), 1 firing per 1.5 time units of each transition."""
    net = net_of([("A", 1), ("B", 0)], [("go", "timed", 2.0), ("back", "timed", 1.0)],
                 [("A", "go", "in"), ("B", "go", "out"), ("B", "back", "in"), ("A", "back", "out")],
                 place_rewards={"B": 1.0})
    cfg = SimConfig(runs=200, horizon=200.0, seed=1, grid=0)
    data, _ = simulate_net(ns.net_tables(net), policy_for("random", net), cfg)
    rate = data.reward / data.end_time
    assert abs(rate.mean() - 2 / 3) < 4 * rate.std(ddof=1) / math.sqrt(len(rate))
    thr = data.firings[:, net.transition_index["go"]] / data.end_time
    assert abs(thr.mean() - 2 / 3) < 4 * thr.std(ddof=1) / math.sqrt(len(thr)) + 0.01


def test_choices_agree_with_the_state_space(root):
    """The choices the net-level core lists are the MDP's, state by state (solar farm, with wait)."""
    from gspnr_cli.planning.mdp import build_mdp

    net = _net(root, "solar_farm.yaml")
    ss = explore(net, allow_wait=True)
    mdp = build_mdp(ss)
    tabs = ns.net_tables(net, allow_wait=True)
    rng = np.random.default_rng(0)
    for s in rng.choice(ss.n_states, 400, replace=False).tolist():
        lo, hi = int(mdp.row_start[s]), int(mdp.row_start[s + 1])
        want = mdp.code[lo:hi].tolist() if ss.kind[s] == 1 else []
        assert ns.choices(tabs, ss.markings[s]) == want


def test_compiled_and_interpreted_give_the_same_bits(root):
    net = _net(root, "navigation.yaml")
    cfg = SimConfig(runs=70, horizon=20.0, seed=2, grid=5, track=(0,))
    tabs, pol = ns.net_tables(net), policy_for("random", net)
    from gspnr_cli.simulation import net_engine as ne

    out = []
    for kernel in (ns.run_block.py, ns.run_block.compiled):
        eng = ne._engine(kernel, pol, (0, 1), False, "random", None)
        out.append(eng(tabs, cfg, [0, 1], net.places, None))
    for name in ("reward", "end_time", "events", "firings", "final_marking", "grid_reward", "grid_state"):
        assert np.array_equal(getattr(out[0], name), getattr(out[1], name)), name


def test_same_seed_same_bytes_whatever_jobs(root, tmp_path):
    model = root / "models" / "solar_farm.yaml"
    rules = root / "models" / "solar_farm_handcrafted.yaml"
    outs = []
    for k, jobs in enumerate((1, 2, 1)):
        o = tmp_path / f"o{k}"
        r = invoke("simulate", model, "-p", "random", "-p", rules, "--engine", "net", "--runs", 150,
                   "--horizon", 30, "--seed", 4, "--jobs", jobs, "--no-plots", "-o", o)
        assert r.exit_code == 0, r.output
        outs.append({f.name: f.read_bytes() for f in o.iterdir()})
    assert outs[0] == outs[1] == outs[2]
    assert set(outs[0]) == {"summary.json", "timeseries.csv"}
    o = tmp_path / "o3"
    r = invoke("simulate", model, "-p", "random", "--engine", "net", "--runs", 150, "--horizon", 30,
               "--seed", 5, "--no-plots", "-o", o)
    assert (o / "summary.json").read_bytes() != outs[0]["summary.json"]


def test_past_max_states_the_net_engine_runs(root, tmp_path):
    model = root / "models" / "solar_farm.yaml"
    r = invoke("simulate", model, "-p", "random", "--max-states", 100, "--engine", "table", "--runs", 20,
               "--horizon", 10)
    assert r.exit_code == 2 and "--max-states" in r.output
    r = invoke("simulate", model, "-p", "random", "--max-states", 100, "--runs", 50, "--horizon", 10,
               "--json", "--no-plots", "-o", tmp_path / "o")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)["policies"]["random"]
    assert s["engine"] == "net" and s["markings"] is None and s["runs"] == 50
    assert (tmp_path / "o" / "timeseries.csv").exists()


def test_net_engine_refusals(root):
    model = root / "models" / "navigation.yaml"
    r = invoke("simulate", model, "-p", "random", "--engine", "net", "--runs", 5, "--horizon", 5, "--traces")
    assert r.exit_code == 2 and "--engine table" in r.output
    r = invoke("simulate", model, "-p", "x.npz", "--engine", "net", "--runs", 5, "--horizon", 5)
    assert r.exit_code == 2


def test_a_state_without_decision_names_the_fallback_setting(root, tmp_path):
    """On the net as on the state space: the library names ``on_missing='random'``, the command
    line ``--on-missing random``; the same words from both engines."""
    from gspnr_cli.errors import ParameterError
    from gspnr_cli.simulation.net_engine import simulate_subject
    from gspnr_cli.simulation.tables import MissingStateError

    net = _net(root, "navigation.yaml")
    rules = tmp_path / "partial.yaml"
    rules.write_text("kind: policy-rules\nfallback: error\nrules:\n  - when: 'L1 >= 2'\n    prefer: 'GoL1-L2'\n")
    cfg = SimConfig(runs=5, horizon=100.0, seed=1, on_missing="error", label="partial")
    errors = []
    nsub = load_net_subjects([str(rules)], net)[0]
    nsub.label = "partial"
    with pytest.raises(MissingStateError) as info:
        simulate_subject(net, nsub, cfg)
    errors.append(info.value)
    sub = load_controllers([str(rules)], net)[0]
    with pytest.raises(MissingStateError) as info:
        simulate(sub.states, sub.mdp, sub.controller, cfg)
    errors.append(info.value)
    lead = "policy 'partial' has no decision for the marking [L1=1, NavigatingL1-L2=1] reached in a run"
    for e in errors:
        assert isinstance(e, ParameterError)
        assert str(e) == f"{lead} (use on_missing='random' to fall back to a uniform choice)"
        assert e.as_options() == f"{lead} (use --on-missing random to fall back to a uniform choice)"
    for engine in ("net", "table"):
        r = invoke("simulate", root / "models" / "navigation.yaml", "-p", rules, "--engine", engine, "--runs", 5,
                   "--horizon", 100)
        assert r.exit_code == 2 and r.stderr == f"error: {errors[0].as_options()}\n", r.stderr
