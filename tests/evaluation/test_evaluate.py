"""`gspnr evaluate`: exact values of fixed controllers against hand-derived values, solve's
reported values, dense computations written independently, and flow conservation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import invoke as run
from hypothesis import event, given, HealthCheck, reject, settings
from hypothesis import strategies as st

from gspnr_cli.control import controllers
from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.evaluation import evaluate, firing_matrix
from gspnr_cli.io import load_net, netjson
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.model.net import TIMED, TransitionDef
from gspnr_cli.planning.planner import solve
from gspnr_cli.planning.reachability import explore

import reference
from strategies import net_of, random_nets





def chain_of(net, allow_wait=False):
    ss = explore(net, allow_wait=allow_wait, check_traps=False)
    return ss, build_mdp(ss)


def by_name(ev, names, what="throughput"):
    arr = getattr(ev, what)
    index = ev.transitions if what == "throughput" else ev.places
    return {n: float(arr[index.index(n)]) for n in names}


def state_of(ss, text):
    for i in range(ss.n_states):
        if ss.net.marking_str(ss.markings[i]) == text:
            return i
    raise KeyError(text)


def flow_residual(net, ev):
    return float(np.max(np.abs(ev.throughput @ (net.post - net.pre).toarray())))


# --- hand-derived nets ----------------------------------------------------------------------------

def shuttle():
    """One robot between A and B: A -(tAB, rate 2, reward 2 per firing)-> B -(tBA, rate 1)-> A;
    place rewards A 1, B 3 per unit of time."""
    return net_of([("A", 1), ("B", 0)],
                  [TransitionDef("tAB", "timed", rate=2.0), TransitionDef("tBA", "timed", rate=1.0)],
                  [("A", "tAB", "in"), ("B", "tAB", "out"), ("B", "tBA", "in"), ("A", "tBA", "out")],
                  place_rewards={"A": 1.0, "B": 3.0}, transition_rewards={"tAB": 2.0})


def test_shuttle_discounted_average_total():
    net = shuttle()
    ss, mdp = chain_of(net)
    assert mdp.eta == 3.0
    ctl = controllers.first(mdp)
    # uniformized rows: A stays w.p. 1/3, B stays w.p. 2/3, so both rows are (1/3, 2/3);
    # r_A = (1 + 2 x 2)/3, r_B = 3/3; with m = (v_A + 2 v_B)/3: m = 11/9 + gamma m
    g = 0.9
    m = (11 / 9) / (1 - g)
    ev = evaluate(ss, mdp, ctl, "discounted", gamma=g)
    assert ev.values[state_of(ss, "A=1")] == pytest.approx(5 / 3 + g * m, abs=1e-12)
    assert ev.values[state_of(ss, "B=1")] == pytest.approx(1 + g * m, abs=1e-12)
    assert ev.extra["bound"] < 1e-12
    # time fractions 1/3 in A, 2/3 in B; tAB fires 2 x 1/3 per unit of time (reward 2 each)
    ev = evaluate(ss, mdp, ctl, "average")
    assert ev.value == pytest.approx(1 / 3 + 2 + 4 / 3, abs=1e-12)
    assert np.allclose(ev.values, 11 / 3, atol=1e-12)
    assert by_name(ev, ["tAB", "tBA"]) == pytest.approx({"tAB": 2 / 3, "tBA": 2 / 3}, abs=1e-12)
    assert by_name(ev, ["A", "B"], "tokens") == pytest.approx({"A": 1 / 3, "B": 2 / 3}, abs=1e-12)
    assert ev.time_fraction == pytest.approx({"tangible": 1.0, "wait": 0.0, "dead": 0.0}, abs=1e-12)
    assert ev.reward_rate == pytest.approx(ev.value, abs=1e-12)
    with pytest.raises(GspnrError, match=r"total reward is infinite.*marking \[(A|B)=1\]"):
        evaluate(ss, mdp, ctl, "total")


def errand():
    """One robot in A chooses `work` (W, rate 1/2 back, 3 per unit of time) or `go` (N, rate 2,
    -1 per unit of time per token, arrive earns 4) to B, from where `back` (M, rate 1) to A."""
    return net_of([("A", 1), ("W", 0), ("N", 0), ("B", 0), ("M", 0)],
                  [("work", "action"), ("go", "action"), ("back", "action"),
                   TransitionDef("done", "timed", rate=0.5), TransitionDef("arrive", "timed", rate=2.0),
                   TransitionDef("ret", "timed", rate=1.0)],
                  [("A", "work", "in"), ("W", "work", "out"), ("W", "done", "in"), ("A", "done", "out"),
                   ("A", "go", "in"), ("N", "go", "out"), ("N", "arrive", "in"), ("B", "arrive", "out"),
                   ("B", "back", "in"), ("M", "back", "out"), ("M", "ret", "in"), ("A", "ret", "out")],
                  place_rewards={"W": 3.0}, place_rewards_per_token={"N": -1.0},
                  transition_rewards={"arrive": 4.0})


def test_errand_average_randomized_and_first():
    net = errand()
    ss, mdp = chain_of(net)
    # uniform: a cycle from A is work (2 time units, reward 6) or go/back (1/2 + 1 time units,
    # reward -1/2 + 4) with probability 1/2 each: 4.75 per 1.75 time units
    ev = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert ev.value == pytest.approx(4.75 / 1.75, abs=1e-12)
    assert np.allclose(ev.values, 4.75 / 1.75, atol=1e-12)
    rate = 0.5 / 1.75  # each branch: half a cycle per cycle
    names = ["work", "done", "go", "arrive", "back", "ret"]
    assert by_name(ev, names) == pytest.approx({n: rate for n in names}, abs=1e-12)
    tokens = by_name(ev, ["A", "W", "N", "B", "M"], "tokens")
    assert tokens == pytest.approx({"A": 0, "W": 1 / 1.75, "N": 0.25 / 1.75, "B": 0, "M": 0.5 / 1.75}, abs=1e-12)
    # first: `go` (transitions are sorted by name), a 1.5-unit cycle earning 3.5
    ev = evaluate(ss, mdp, controllers.first(mdp), "average")
    assert ev.value == pytest.approx(3.5 / 1.5, abs=1e-12)
    assert by_name(ev, ["work", "go", "ret"]) == pytest.approx({"work": 0, "go": 1 / 1.5, "ret": 1 / 1.5}, abs=1e-12)
    assert flow_residual(net, ev) < 1e-12


def test_random_switch_split_by_weight():
    # S -(r1 w 1)-> X -(rate 1)-> S, S -(r2 w 3, reward 1)-> Y -(rate 2)-> S; X earns 1, Y 2 per time
    net = net_of([("S", 1), ("X", 0), ("Y", 0)],
                 [TransitionDef("r1", "random", weight=1.0), TransitionDef("r2", "random", weight=3.0),
                  TransitionDef("tx", "timed", rate=1.0), TransitionDef("ty", "timed", rate=2.0)],
                 [("S", "r1", "in"), ("X", "r1", "out"), ("S", "r2", "in"), ("Y", "r2", "out"),
                  ("X", "tx", "in"), ("S", "tx", "out"), ("Y", "ty", "in"), ("S", "ty", "out")],
                 place_rewards={"X": 1.0, "Y": 2.0}, transition_rewards={"r2": 1.0})
    ss, mdp = chain_of(net)
    ev = evaluate(ss, mdp, controllers.first(mdp), "average")
    cycle = 0.25 * 1 + 0.75 * 0.5  # mean time between two visits to S
    assert ev.value == pytest.approx((0.25 * 1 + 0.75 * (2 * 0.5 + 1)) / cycle, abs=1e-12)
    assert by_name(ev, ["r1", "r2", "tx", "ty"]) == pytest.approx(
        {"r1": 0.25 / cycle, "r2": 0.75 / cycle, "tx": 0.25 / cycle, "ty": 0.75 / cycle}, abs=1e-12)
    assert by_name(ev, ["S", "X", "Y"], "tokens") == pytest.approx({"S": 0, "X": 0.4, "Y": 0.6}, abs=1e-12)


def two_classes():
    """S -(gA w 1)-> A <-> A2 (rates 1, 2; A earns 1, A2 4) or S -(gB w 2)-> B (tb rate 3 loops, 1 per firing)."""
    return net_of([("S", 1), ("A", 0), ("A2", 0), ("B", 0)],
                  [TransitionDef("gA", "random", weight=1.0), TransitionDef("gB", "random", weight=2.0),
                   TransitionDef("ta", "timed", rate=1.0), TransitionDef("ta2", "timed", rate=2.0),
                   TransitionDef("tb", "timed", rate=3.0)],
                  [("S", "gA", "in"), ("A", "gA", "out"), ("S", "gB", "in"), ("B", "gB", "out"),
                   ("A", "ta", "in"), ("A2", "ta", "out"), ("A2", "ta2", "in"), ("A", "ta2", "out"),
                   ("B", "tb", "in"), ("B", "tb", "out")],
                  place_rewards={"A": 1.0, "A2": 4.0}, transition_rewards={"tb": 1.0})


def test_two_recurrent_classes_weighted_by_absorption():
    net = two_classes()
    ss, mdp = chain_of(net)
    ev = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert ev.recurrent_classes == 2
    # class {A, A2}: 2/3 of the time in A, 1/3 in A2 -> 2/3 + 4/3 = 2; class {B}: 3; reached 1/3, 2/3
    assert ev.values[state_of(ss, "A=1")] == pytest.approx(2.0, abs=1e-12)
    assert ev.values[state_of(ss, "A2=1")] == pytest.approx(2.0, abs=1e-12)
    assert ev.values[state_of(ss, "B=1")] == pytest.approx(3.0, abs=1e-12)
    assert ev.value == pytest.approx(1 / 3 * 2 + 2 / 3 * 3, abs=1e-12)
    assert by_name(ev, ["gA", "gB", "ta", "ta2", "tb"]) == pytest.approx(
        {"gA": 0, "gB": 0, "ta": 2 / 9, "ta2": 2 / 9, "tb": 2.0}, abs=1e-12)
    assert by_name(ev, ["S", "A", "A2", "B"], "tokens") == pytest.approx(
        {"S": 0, "A": 2 / 9, "A2": 1 / 9, "B": 2 / 3}, abs=1e-12)
    assert flow_residual(net, ev) < 1e-12
    with pytest.raises(GspnrError, match="total reward is infinite"):
        evaluate(ss, mdp, controllers.uniform(mdp), "total")


def dead_end():
    # S -(go, 5)-> B -(t rate 2; B earns 1 per unit of time)-> C dead; S -(skip, 1)-> C
    return net_of([("S", 1), ("B", 0), ("C", 0)],
                  [("go", "action"), ("skip", "action"), TransitionDef("t", "timed", rate=2.0)],
                  [("S", "go", "in"), ("B", "go", "out"), ("S", "skip", "in"), ("C", "skip", "out"),
                   ("B", "t", "in"), ("C", "t", "out")],
                  place_rewards={"B": 1.0}, transition_rewards={"go": 5.0, "skip": 1.0})


def test_total_until_dead_and_dead_time():
    net = dead_end()
    ss, mdp = chain_of(net)
    assert evaluate(ss, mdp, controllers.first(mdp), "total").value == pytest.approx(5.5, abs=1e-12)
    assert evaluate(ss, mdp, controllers.uniform(mdp), "total").value == pytest.approx(3.25, abs=1e-12)
    g = 0.95
    vb = (1 / 3) / (1 - g / 3)  # eta 3: B earns 1/3 per step and stays w.p. 1/3
    ev = evaluate(ss, mdp, controllers.first(mdp), "discounted", gamma=g)
    assert ev.value == pytest.approx(5 + g * vb, abs=1e-12)
    ev = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert ev.value == 0.0 and ev.time_fraction["dead"] == pytest.approx(1.0, abs=1e-12)
    assert by_name(ev, ["C"], "tokens")["C"] == pytest.approx(1.0, abs=1e-12)


def test_total_undefined_only_off_the_policy_path_is_nan():
    # S -(safe, 2)-> D dead, or S -(loop)-> L, where tl keeps L earning forever
    net = net_of([("S", 1), ("D", 0), ("L", 0)],
                 [("loop", "action"), ("safe", "action"), TransitionDef("tl", "timed", rate=1.0)],
                 [("S", "loop", "in"), ("L", "loop", "out"), ("S", "safe", "in"), ("D", "safe", "out"),
                  ("L", "tl", "in"), ("L", "tl", "out")],
                 place_rewards={"L": 1.0}, transition_rewards={"safe": 2.0})
    ss, mdp = chain_of(net)
    choice = mdp.row_start[:-1].copy()
    s = state_of(ss, "S=1")
    choice[s] = np.flatnonzero(mdp.code == net.transitions.index("safe"))[0]
    ev = evaluate(ss, mdp, controllers.deterministic("safe", mdp, choice), "total")
    assert ev.value == 2.0
    assert np.isnan(ev.values[state_of(ss, "L=1")])
    assert ev.to_dict(values=True)["values"][state_of(ss, "L=1")] is None
    with pytest.raises(GspnrError, match=r"infinite or undefined.*\[L=1\]"):
        evaluate(ss, mdp, controllers.first(mdp), "total")  # `loop` comes first


def zeno():
    # A -(a2b, 1)-> B -(b2a)-> A is a loop of actions; `leave` -> C (1 per unit of time), rate 1 back
    return net_of([("A", 1), ("B", 0), ("C", 0)],
                  [("a2b", "action"), ("b2a", "action"), ("leave", "action"), TransitionDef("tc", "timed", rate=1.0)],
                  [("A", "a2b", "in"), ("B", "a2b", "out"), ("B", "b2a", "in"), ("A", "b2a", "out"),
                   ("A", "leave", "in"), ("C", "leave", "out"), ("C", "tc", "in"), ("A", "tc", "out")],
                  place_rewards={"C": 1.0}, transition_rewards={"a2b": 1.0})


def test_zeno_refused_and_randomized_escape():
    net = zeno()
    ss, mdp = chain_of(net)
    with pytest.raises(GspnrError, match=r"zeno.*\[(A|B)=1\]"):
        evaluate(ss, mdp, controllers.first(mdp), "average")
    with pytest.raises(GspnrError, match="total reward is infinite"):
        evaluate(ss, mdp, controllers.first(mdp), "total")
    # uniform: a2b fires once on average before `leave`, then 1 time unit in C: 2 per unit of time
    ev = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert ev.value == pytest.approx(2.0, abs=1e-12)
    assert by_name(ev, ["a2b", "b2a", "leave", "tc"]) == pytest.approx(
        {"a2b": 1.0, "b2a": 1.0, "leave": 1.0, "tc": 1.0}, abs=1e-12)


def test_bad_arguments():
    ss, mdp = chain_of(shuttle())
    ctl = controllers.first(mdp)
    with pytest.raises(GspnrError, match="unknown objective"):
        evaluate(ss, mdp, ctl, "bias")
    with pytest.raises(ParameterError, match=r"^gamma must be in \(0, 1\), got 1$") as exc:
        evaluate(ss, mdp, ctl, "discounted", gamma=1.0)
    assert exc.value.as_options() == "--gamma must be in (0, 1), got 1"  # as the command line says it
    other = build_mdp(explore(errand()))
    with pytest.raises(GspnrError, match="does not match this MDP"):
        evaluate(ss, mdp, controllers.first(other), "discounted")


# --- against solve --------------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["navigation", "cleaning"])
@pytest.mark.parametrize("objective", ["discounted", "average"])
def test_shipped_examples_match_solve(root, model, objective):
    net = load_net(str(root / f"models/{model}.yaml"))
    for wait in (False, True):
        res = solve(net, objective, epsilon=1e-8, allow_wait=wait)
        ctl = controllers.from_policy(res.policy, res.states, res.mdp)
        ev = evaluate(res.states, res.mdp, ctl, objective)
        assert ev.value == pytest.approx(res.summary["value"], abs=1e-8)
        assert np.max(np.abs(ev.values - res.solution.values)) <= 1e-8
        if objective == "average":
            assert flow_residual(net, ev) < 1e-12
            assert ev.reward_rate == pytest.approx(ev.value, abs=1e-12)
            assert sum(ev.time_fraction.values()) == pytest.approx(1.0, abs=1e-12)
            _little(net, res.states, ev)
        # the iterative solver agrees with the direct one
        it = evaluate(res.states, res.mdp, ctl, objective, solver="iterative")
        assert np.max(np.abs(it.values - ev.values)) <= 1e-9 * (1 + np.max(np.abs(ev.values)))


def _little(net, ss, ev):
    """Little's law for a timed transition with infinite servers and a single input arc of weight 1
    from p and no inhibitor: it fires at rate x (time-averaged tokens in p)."""
    pre, inh = net.pre.toarray(), net.inhibit.toarray()
    checked = 0
    for t in range(net.n_transitions):
        ins = np.flatnonzero(pre[t])
        if net.kind[t] == TIMED and net.servers[t] == 0 and len(ins) == 1 and pre[t, ins[0]] == 1 \
                and not inh[t].any():
            assert ev.throughput[t] == pytest.approx(net.rate[t] * ev.tokens[ins[0]], abs=1e-10)
            checked += 1
    return checked


def test_cleaning_little_and_flow(root):
    net = load_net(str(root / "models/cleaning.yaml"))
    ss, mdp = chain_of(net)
    ev = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert _little(net, ss, ev) == net.n_transitions - int((net.kind != TIMED).sum())
    assert flow_residual(net, ev) < 1e-12
    # two robots: the tokens of the robot places add up to 2 at every instant
    assert ev.tokens.sum() == pytest.approx(2.0, abs=1e-12)


# --- random nets: solve, and a dense computation written independently ------------------------------

def _our_index(states: dict, n_markings: int) -> dict:
    waits = sorted(k[1] for k in states if isinstance(k, tuple))
    idx = {i: i for i in range(n_markings)}
    idx.update({("wait", w): n_markings + r for r, w in enumerate(waits)})
    return idx


def _dense(net, wait):
    """Uniform controller on the reference MDP: (keys, P, r, tau, F firings per step, markings)."""
    markings, kinds, edges = reference.explore(net, allow_wait=wait)
    _, _, states, eta = reference.mdp(net, allow_wait=wait)
    keys = list(states)
    pos = {k: i for i, k in enumerate(keys)}
    n, T = len(keys), net.n_transitions
    P, r, tau, F = np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros((n, T))
    M = np.zeros((n, net.n_places))
    for k in keys:
        i, choices = pos[k], states[k]
        w = 1.0 / len(choices)
        for label, rew, dur, succ in choices:
            r[i] += w * rew
            tau[i] += w * dur
            for s, p in succ.items():
                P[i, pos[s]] += w * p
        mk = k[1] if isinstance(k, tuple) else k
        M[i] = markings[mk]
        if isinstance(k, tuple):  # wait copy: the timed firings the wait action offers
            for t, _, mult, is_wait in edges[mk]:
                if is_wait:
                    F[i, t] += net.rate[t] * mult / eta
        elif kinds[mk] == "tangible":
            for t, _, mult, _ in edges[mk]:
                F[i, t] += net.rate[t] * mult / eta
        elif kinds[mk] == "vanishing":
            imm = [(t, j) for t, j, _, is_wait in edges[mk] if not is_wait]
            rnd = [t for t, _ in imm if net.kind[t] == 1]
            wsum = sum(net.weight[t] for t in rnd)
            for t, _ in imm:
                F[i, t] += w * (1.0 if net.kind[t] == 0 else net.weight[t] / wsum)
    return keys, P, r, tau, F, M


def _limit(P):
    A = (P + np.eye(len(P))) / 2
    for _ in range(80):
        A = A @ A
        A /= A.sum(axis=1, keepdims=True)
    return A


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.sampled_from(["discounted", "total", "average"]))
def test_random_nets_solved_policy_value_matches_solve(net, wait, objective):
    try:
        reference.explore(net, allow_wait=wait, token_bound=6, max_states=300)
    except reference.TooBig:
        reject()  # beyond the reference: an invalid example, not a pass
    try:
        res = solve(net, objective, gamma=0.9, epsilon=1e-9, allow_wait=wait)
    except GspnrError:
        event("solve refused")
        return  # no defined optimum (unbounded total, timeless trap, ...)
    event(f"compared {objective}")
    ctl = controllers.from_policy(res.policy, res.states, res.mdp)
    ev = evaluate(res.states, res.mdp, ctl, objective, gamma=0.9)
    assert ev.value == pytest.approx(res.summary["value"], abs=1e-7)
    assert np.max(np.abs(ev.values - res.solution.values)) <= 1e-7


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans())
def test_random_nets_uniform_against_dense(net, wait):
    try:
        reference.explore(net, allow_wait=wait, token_bound=6, max_states=60)
    except reference.TooBig:
        event("too big")
        reject()  # beyond the reference: an invalid example, not a pass
    _check_uniform_dense(net, wait)


@pytest.mark.parametrize("model", ["navigation", "cleaning"])
def test_shipped_examples_uniform_against_dense(root, model):
    net = load_net(str(root / f"models/{model}.yaml"))
    for wait in (False, True):
        _check_uniform_dense(net, wait)


def _check_uniform_dense(net, wait):
    ss, mdp = chain_of(net, wait)
    keys, P, r, tau, F, M = _dense(net, wait)
    idx = np.array([_our_index(dict.fromkeys(keys), mdp.n_markings)[k] for k in keys])
    ctl = controllers.uniform(mdp)
    n = len(keys)
    g = 0.9
    v = np.linalg.solve(np.eye(n) - g * P, r)
    assert np.max(np.abs(evaluate(ss, mdp, ctl, "discounted", gamma=g).values[idx] - v)) < 1e-9
    # the expected firings per step, from the edges, agree with the transition matrix's owner choices
    ours = np.asarray((sp_rows(mdp, ctl) @ firing_matrix(ss, mdp)).todense())
    assert np.allclose(ours[idx], F, atol=1e-12)
    L = _limit(P)
    rec = np.diag(L) > 1e-12
    den = L @ tau
    s0 = keys.index(0)  # the initial marking (its wait copy, if any, comes first)
    # total: a recurrent state earning reward reached from the initial marking makes it undefined
    bad = rec & (r != 0)
    if (L[s0, bad] > 1e-12).any():
        with pytest.raises(GspnrError, match="infinite or undefined"):
            evaluate(ss, mdp, ctl, "total")
        _event("total undefined")
    else:
        _event("total compared")
        ev = evaluate(ss, mdp, ctl, "total")
        good = ~rec & ~(L[:, bad] > 1e-12).any(axis=1)
        tot = np.zeros(n)
        tot[good] = np.linalg.solve(np.eye(int(good.sum())) - P[np.ix_(good, good)], r[good])
        assert np.allclose(ev.values[idx[good]], tot[good], atol=1e-8)
        assert np.all(ev.values[idx[rec & ~bad]] == 0)
    zeno = rec & (den <= 1e-12)
    if (L[s0, zeno] > 1e-12).any():
        with pytest.raises(GspnrError, match="zeno"):
            evaluate(ss, mdp, ctl, "average")
        _event("zeno")
        return
    _event("average compared, big" if mdp.n_states >= 5 else "average compared, small")
    ev = evaluate(ss, mdp, ctl, "average")
    grec = np.where(rec, (L @ r) / np.where(rec, den, 1.0), 0.0)
    gain = L @ grec
    fine = ~(L[:, zeno] > 1e-12).any(axis=1)
    assert np.allclose(ev.values[idx[fine]], gain[fine], atol=1e-8)
    x = np.where(rec, L[s0] / np.where(rec, den, 1.0), 0.0)  # steps per unit of time
    assert np.allclose(ev.throughput, x @ F, atol=1e-8)
    assert np.allclose(ev.tokens, (x * tau) @ M, atol=1e-8)
    assert flow_residual(net, ev) < 1e-9
    occ = x * tau
    kinds = reference.explore(net, allow_wait=wait)[1]
    is_wait = np.array([isinstance(k, tuple) for k in keys])
    is_dead = np.array([not isinstance(k, tuple) and kinds[k] == "dead" for k in keys])
    assert ev.time_fraction["wait"] == pytest.approx(occ[is_wait].sum(), abs=1e-9)
    assert ev.time_fraction["dead"] == pytest.approx(occ[is_dead].sum(), abs=1e-9)
    assert sum(ev.time_fraction.values()) == pytest.approx(1.0, abs=1e-9)


def _event(text):
    try:
        event(text)
    except Exception:  # outside a hypothesis test
        pass


def sp_rows(mdp, ctl):
    """The controller as a states x choices matrix (probability of each choice in its state)."""
    import scipy.sparse as sp
    return sp.csr_matrix((ctl.prob, (mdp.choice_state, np.arange(mdp.n_choices))),
                         shape=(mdp.n_states, mdp.n_choices))


# --- CLI ------------------------------------------------------------------------------------------

def test_cli_json_and_table(root, tmp_path):
    nav = root / "models/navigation.yaml"
    pol = tmp_path / "avg.npz"
    assert run("solve", nav, "--objective", "average", "-o", pol).exit_code == 0
    r = run("evaluate", nav, "--policy", "random", "--policy", pol, "--objective", "average", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d["policies"]) == {"random", "avg"}
    net = load_net(str(nav))
    ss, mdp = chain_of(net)
    lib = evaluate(ss, mdp, controllers.uniform(mdp), "average")
    assert d["policies"]["random"]["value"] == pytest.approx(lib.value, abs=1e-12)
    assert d["policies"]["avg"]["value"] == pytest.approx(1.25, abs=1e-9)  # see test_solvers
    assert d["policies"]["random"]["throughput"]["GoL1-L3"] == pytest.approx(
        float(lib.throughput[net.transitions.index("GoL1-L3")]), abs=1e-12)
    r = run("evaluate", nav, "--policy", pol, "--objective", "discounted", "--gamma", "0.9")
    assert r.exit_code == 0 and "avg" in r.stdout  # the table: a result, on stdout


@pytest.mark.parametrize("args, message", [
    (["--policy", "random", "--objective", "bias"], "--objective must be discounted, total, average, probability or time, got 'bias'"),
    (["--policy", "random", "--objective", "total"], "total reward is infinite"),
    (["--policy", "random", "--objective", "discounted", "--gamma", "1"], "--gamma must be in"),
    (["--policy", "nope.txt", "--objective", "average"], "unknown policy type"),
])
def test_cli_errors_one_line(root, args, message):
    r = run("evaluate", root / "models/navigation.yaml", *args)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_cli_policy_of_another_net_and_zeno(root, tmp_path):
    pol = tmp_path / "nav.npz"
    assert run("solve", root / "models/navigation.yaml", "-o", pol).exit_code == 0
    r = run("evaluate", root / "models/cleaning.yaml", "--policy", pol, "--objective", "average")
    assert r.exit_code == 2 and "was solved for net" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    net_file = tmp_path / "zeno.json"
    net_file.write_text(netjson.dumps(zeno()))
    r = run("evaluate", net_file, "--policy", "first", "--objective", "average")
    assert r.exit_code == 2 and "zeno" in r.stderr and "--policy first" in r.stderr


def test_cli_policy_solved_with_another_eta_is_evaluated_on_its_mdp(root, tmp_path):
    # the discounted value depends on eta (the discount is per uniformized step): evaluate
    # must use the policy's eta, not the default, and then reproduces solve's value
    pol = tmp_path / "eta.npz"
    nav = root / "models/navigation.yaml"
    r = run("solve", nav, "--eta", "5", "-o", pol, "--json", "--epsilon", "1e-9")
    assert r.exit_code == 0
    solved = json.loads(r.stdout)["value"]
    r = run("evaluate", nav, "--policy", pol, "--policy", "random", "--objective", "discounted", "--json")
    assert r.exit_code == 0, r.output
    ev = json.loads(r.stdout)["policies"]
    assert ev["eta"]["eta"] == 5.0 and ev["eta"]["value"] == pytest.approx(solved, abs=1e-8)
    assert ev["random"]["eta"] != 5.0  # the others keep the default uniformization


def test_solar_farm_at_scale(root):
    """The iterative path on 192,885 states: solve's discounted value, and flow conservation."""
    net = load_net(str(root / "models/solar_farm.yaml"))
    res = solve(net, "discounted", epsilon=1e-6)
    ctl = controllers.from_policy(res.policy, res.states, res.mdp)
    ev = evaluate(res.states, res.mdp, ctl, "discounted")
    assert ev.extra["methods"] == ["iterative"] and ev.extra["bound"] < 1e-8
    # solve's values are within width/2 of the optimum, its greedy policy within width
    assert np.max(np.abs(ev.values - res.solution.values)) <= 1.5e-6 + ev.extra["bound"]
    ev = evaluate(res.states, res.mdp, controllers.uniform(res.mdp), "average")
    assert flow_residual(net, ev) < 1e-10
    assert sum(ev.time_fraction.values()) == pytest.approx(1.0, abs=1e-9)
    assert ev.reward_rate == pytest.approx(ev.value, abs=1e-9)


def test_cli_rules_file_on_the_solar_farm(root):
    """The handcrafted rules (fallback: error) evaluated exactly: tokens are conserved."""
    model = root / "models/solar_farm.yaml"
    r = run("evaluate", model, "--policy", root / "models/solar_farm_handcrafted.yaml", "--objective", "average",
            "--json")
    assert r.exit_code == 0, r.output
    ev = r.stdout and json.loads(r.stdout)["policies"]["handcrafted"]
    net = load_net(str(model))
    thr = np.array([ev["throughput"][t] for t in net.transitions])
    assert np.max(np.abs(thr @ (net.post - net.pre).toarray())) < 1e-10
    assert ev["missing_states"] == 0
    assert ev["reward_rate"] == pytest.approx(ev["value"], abs=1e-9)
    assert sum(ev["time_fraction"].values()) == pytest.approx(1.0, abs=1e-9)


def test_solar_farm_average_policy_at_scale(root):
    """Exact long-run average of solve's average policy on 192,885 states equals solve's value.

    Regression: with the stationary system pinned at the class's first state (a marking with
    ~1e-21 of the mass) the iterative solve met its backward-error target and returned 2.95
    instead of 0.963 (Storm: 0.9628793067)."""
    net = load_net(str(root / "models/solar_farm.yaml"))
    res = solve(net, "average", epsilon=1e-6)
    ctl = controllers.from_policy(res.policy, res.states, res.mdp)
    ev = evaluate(res.states, res.mdp, ctl, "average")
    assert ev.value == pytest.approx(res.summary["value"], abs=res.summary["bound"] + 1e-9)
    assert flow_residual(net, ev) < 1e-9


def test_evaluate_defaults_to_the_objective_solve_defaults_to(tmp_path):
    """Without --objective, evaluate computes the discounted value, as solve optimizes it: the
    optimal policy's value is the solver's."""
    from conftest import ROOT, invoke

    pol = tmp_path / "p.npz"
    s = invoke("solve", ROOT / "models/navigation.yaml", "-o", pol, "--json")
    assert s.exit_code == 0, s.output
    r = invoke("evaluate", ROOT / "models/navigation.yaml", "-p", pol, "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    ev = out["policies"]["p"]
    assert out["objective"] == "discounted" and abs(ev["value"] - json.loads(s.stdout)["value"]) < 1e-5


def test_refusals_name_parameters_and_the_command_line_its_options(root):
    """The library's refusals name its parameters (``objective``, ``within``, ``allow_wait``);
    ``as_options()``, which the command line prints, names the options instead."""
    nav = load_net(str(root / "models/navigation.yaml"))
    ss = explore(nav)
    mdp = build_mdp(ss)
    with pytest.raises(ParameterError, match=r"; use objective discounted or objective average$") as info:
        evaluate(ss, mdp, controllers.uniform(mdp), "total")
    assert info.value.as_options() == str(info.value).replace("use objective discounted or objective average",
                                                              "use --objective discounted or --objective average")
    timed = solve(nav, "probability", until="L3 >= 1", within=2.0)
    ctl = controllers.from_policy(timed.policy, timed.states, timed.mdp, "timed")
    with pytest.raises(ParameterError) as info:
        evaluate(timed.states, timed.mdp, ctl, "average")
    assert str(info.value) == ("timed: a time-dependent policy (solve within) is evaluated with objective probability "
                               "until PRED within T")
    assert info.value.as_options() == ("timed: a time-dependent policy (solve --within) is evaluated with --objective "
                                       "probability --until PRED --within T")
    team = load_net(str(root / "models/inspection_team.yaml"))
    waiting = solve(team, "discounted", allow_wait=True)
    ss = explore(team)  # without the wait action: other states than the policy's
    assert ss.n_states != waiting.states.n_states
    with pytest.raises(ParameterError, match=r"^p\.npz: the policy's states do not match this net's MDP \(the policy "
                                             r"was solved with allow_wait\)$") as info:
        controllers.from_policy(waiting.policy, ss, build_mdp(ss), "p.npz")
    assert info.value.as_options().endswith("(the policy was solved with --allow-wait)")
