"""Monte Carlo simulation (gspnr_cli.simulation.engine, gspnr_cli.simulation.durations) against hand-derived values,
exact solves and exact evaluation, within the reported confidence intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gspnr_cli.control.controllers import Controller, deterministic, uniform
from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.io import load_net
from gspnr_cli.simulation.durations_file import load_durations
from gspnr_cli.control.specs import load_controllers
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
from gspnr_cli.simulation import (SimConfig, confidence, simulate, summarize, time_averaged_tokens,
                                timeseries)
from gspnr_cli.simulation.engine import run_batches
from gspnr_cli.simulation.tables import MissingStateError, build_tables

import reference_durations


def net_of(tmp_path, text: str, name: str = "net.yaml"):
    f = tmp_path / name
    f.write_text("kind: net\n" + text)
    return load_net(str(f))


def space(net, allow_wait=False):
    ss = explore(net, allow_wait=allow_wait)
    return ss, build_mdp(ss)


def run(net, cfg, controller=None, durations_engine="vector", **kw):
    """Simulate ``net``; ``durations_engine="loop"`` runs the marking-level reference loop of
    tests/reference_durations.py instead of the vectorized clock simulator."""
    ss, mdp = space(net)
    ctl = controller(mdp) if controller else uniform(mdp)
    if durations_engine == "loop" and kw.get("durations") is not None and kw["durations"].active:
        return ss, mdp, simulate_loop(ss, mdp, ctl, cfg, **kw)
    return ss, mdp, simulate(ss, mdp, ctl, cfg, **kw)


def simulate_loop(ss, mdp, ctl, cfg, *, durations, target=None, jobs=1):
    """:func:`simulate` with non-exponential ``durations``, by the reference loop."""
    tab = build_tables(ss, mdp, ctl, target, stop_hopeless=math.isinf(cfg.horizon))
    dt = reference_durations.build_duration_tables(tab, ss, mdp, durations)
    return run_batches(reference_durations.run_group_durations, dt, cfg, jobs, ss.net.places, None)


def inside(value: float, c: dict) -> bool:
    lo, hi = c["ci95"]
    return lo <= value <= hi


LOOP = """
places: [{name: A, tokens: 2}]
transitions: [{name: T, kind: timed, rate: 2, servers: SERVERS}]
arcs: [{from: A, to: T}, {from: T, to: A}]
rewards: [{place: A, value: 1}, {transition: T, value: 3}]
"""


@pytest.mark.parametrize("servers,rate", [(1, 2.0), (2, 4.0), ("infinite", 4.0)])
def test_one_timed_transition_throughput_and_reward_rate(tmp_path, servers, rate):
    # a self-loop of rate 2 with 2 tokens: effective rate 2 x min(2, servers);
    # reward rate = place reward 1 (A is always marked) + 3 per firing
    net = net_of(tmp_path, LOOP.replace("SERVERS", str(servers)))
    cfg = SimConfig(runs=200, horizon=50.0, seed=1, track=(0,))
    _, _, d = run(net, cfg)
    thr = d.firings[:, 0] / d.end_time
    assert inside(rate, confidence(thr))
    assert inside(1.0 + 3.0 * rate, confidence(d.reward / d.end_time))
    # the place reward alone is exact: total reward - 3 x firings = horizon
    assert np.allclose(d.reward - 3.0 * d.firings[:, 0], 50.0)
    assert np.allclose(d.end_time, 50.0)
    # timeseries: cumulative firings at the horizon are the run totals, and at every grid
    # time the cumulative reward is time (A always marked) + 3 x firings so far
    assert np.array_equal(d.grid_tracked[:, 0, -1], d.firings[:, 0])
    assert np.allclose(d.grid_reward - 3.0 * d.grid_tracked[:, 0, :], cfg.grid_times[None, :])
    # the summary's tracked block: firings per run and per unit of time, with their CI
    s = summarize(d, net, cfg)["tracked"]
    assert s["transitions"] == ["T"]
    assert s["firings"]["mean"] == pytest.approx(d.firings[:, 0].mean())
    assert inside(rate, s["per_time"])


TWO_STATE = """
places: [{name: A, tokens: 1}, B]
transitions:
  - {name: AB, kind: timed, rate: 3}
  - {name: BA, kind: timed, rate: 1}
arcs: [{from: A, to: AB}, {from: AB, to: B}, {from: B, to: BA}, {from: BA, to: A}]
rewards: [{place: B, value: 2}]
"""


def test_two_state_ctmc_stationary_tokens(tmp_path):
    # P(A) = 1/(1+3) = 0.25 in the long run; reward rate 2 x P(B) = 1.5
    net = net_of(tmp_path, TWO_STATE)
    cfg = SimConfig(runs=120, horizon=400.0, seed=2)
    ss, _, d = run(net, cfg)
    tok = time_averaged_tokens(d, np.asarray(net.incidence.toarray(), float), net.initial)
    assert inside(0.25, confidence(tok[:, 0]))
    assert np.allclose(tok.sum(axis=1), 1.0)  # one token, always somewhere
    assert inside(1.5, confidence(d.reward / d.end_time))
    s = summarize(d, net, cfg)
    assert s["tokens"]["A"] == pytest.approx(tok[:, 0].mean())
    assert inside(3 * 0.25, confidence(d.firings[:, 0] / 400.0))  # throughput of AB = 3 P(A)
    assert s["transitions"]["AB"]["throughput"] == pytest.approx(d.firings[:, 0].mean() / 400.0)


def test_all_tracked_is_the_per_run_sum(tmp_path):
    # AB and BA alternate: together they fire at 2 x 3 P(A) = 1.5 per unit of time
    net = net_of(tmp_path, TWO_STATE)
    cfg = SimConfig(runs=100, horizon=200.0, seed=3, track=(0, 1), grid=20)
    ss, _, d = run(net, cfg)
    rows = timeseries(d, net, cfg, (), ss.markings)
    get = {q: [r for r in rows if r["quantity"] == q] for q in ("firings:all tracked", "firings:AB", "firings:BA")}
    both = d.grid_tracked.sum(axis=1)
    for j, r in enumerate(get["firings:all tracked"]):
        assert r["mean"] == pytest.approx(get["firings:AB"][j]["mean"] + get["firings:BA"][j]["mean"])
        assert r["std"] == pytest.approx(both[:, j].std(ddof=1))
    assert inside(1.5, summarize(d, net, cfg)["tracked"]["per_time"])


SWITCH = """
places: [{name: S, tokens: 1}, X, Y]
transitions:
  - {name: toX, kind: random, weight: 1}
  - {name: toY, kind: random, weight: 3}
  - {name: backX, kind: timed, rate: 1}
  - {name: backY, kind: timed, rate: 1}
arcs:
  - {from: S, to: toX}
  - {from: toX, to: X}
  - {from: S, to: toY}
  - {from: toY, to: Y}
  - {from: X, to: backX}
  - {from: backX, to: S}
  - {from: Y, to: backY}
  - {from: backY, to: S}
"""


def test_random_switch_fires_in_proportion_to_weights(tmp_path):
    net = net_of(tmp_path, SWITCH)
    cfg = SimConfig(runs=64, horizon=200.0, seed=3)
    _, _, d = run(net, cfg)
    ix = {n: i for i, n in enumerate(net.transitions)}
    x, y = d.firings[:, ix["toX"]].sum(), d.firings[:, ix["toY"]].sum()
    n = x + y
    p = y / n
    half = 1.96 * math.sqrt(0.75 * 0.25 / n)
    assert abs(p - 0.75) < half * 1.5  # binomial CI (widened: 1.5 sigma margin beyond 95%)
    # every switch firing is followed by one timed firing: the cycle takes exactly Exp(1)
    assert inside(1.0, confidence((d.firings[:, ix["toX"]] + d.firings[:, ix["toY"]]) / d.end_time))


CHOICE = """
places: [{name: Idle, tokens: 1}, Fast, Slow]
transitions:
  - {name: GoFast, kind: action}
  - {name: GoSlow, kind: action}
  - {name: DoneFast, kind: timed, rate: 2}
  - {name: DoneSlow, kind: timed, rate: 0.5}
arcs:
  - {from: Idle, to: GoFast}
  - {from: GoFast, to: Fast}
  - {from: Idle, to: GoSlow}
  - {from: GoSlow, to: Slow}
  - {from: Fast, to: DoneFast}
  - {from: DoneFast, to: Idle}
  - {from: Slow, to: DoneSlow}
  - {from: DoneSlow, to: Idle}
rewards: [{transition: DoneFast, value: 1}, {transition: DoneSlow, value: 5}]
"""


def test_action_choice_under_a_deterministic_controller(tmp_path):
    net = net_of(tmp_path, CHOICE)
    ix = {n: i for i, n in enumerate(net.transitions)}
    ss, mdp = space(net)
    # in the decision state take GoSlow, elsewhere the only choice
    choice = mdp.row_start[:-1].copy()
    for s in mdp.decision_states:
        rows = np.arange(mdp.row_start[s], mdp.row_start[s + 1])
        choice[s] = rows[mdp.code[rows] == ix["GoSlow"]][0]
    ctl = deterministic("slow", mdp, choice)
    cfg = SimConfig(runs=100, horizon=200.0, seed=4)
    d = simulate(ss, mdp, ctl, cfg)
    assert d.firings[:, ix["GoFast"]].sum() == 0
    # the cycle is Exp(0.5): 0.5 firings per unit of time, 5 reward each
    assert inside(0.5, confidence(d.firings[:, ix["DoneSlow"]] / d.end_time))
    assert inside(2.5, confidence(d.reward / d.end_time))


def test_average_policy_matches_solve_value(root):
    from gspnr_cli.planning.planner import solve

    net = load_net(str(root / "models" / "navigation.yaml"))
    res = solve(net, "average")
    from gspnr_cli.control.controllers import from_policy

    ctl = from_policy(res.policy, res.states, res.mdp)
    # long runs: the finite-horizon mean is g + h(s0)/T (h the bias of the initial marking,
    # about 10 here), negligible against the CI only when T is large
    cfg = SimConfig(runs=40, horizon=20000.0, seed=5)
    d = simulate(res.states, res.mdp, ctl, cfg)
    c = confidence(d.reward / d.end_time)
    assert inside(res.summary["value"], c), (res.summary["value"], c)


def test_random_policy_matches_exact_evaluation(root):
    evaluate = pytest.importorskip("gspnr_cli.evaluation").evaluate  # the exact evaluator (its own module)

    net = load_net(str(root / "models" / "navigation.yaml"))
    sub = load_controllers(["random"], net)[0]
    ev = evaluate(sub.states, sub.mdp, sub.controller, "average")
    cfg = SimConfig(runs=40, horizon=20000.0, seed=6)  # see test_average_policy_matches_solve_value
    d = simulate(sub.states, sub.mdp, sub.controller, cfg)
    assert inside(ev.value, confidence(d.reward / d.end_time))
    # throughput of the rewarded action and time-averaged tokens of the rewarded place
    i = net.transitions.index("GoL1-L3")
    assert inside(float(ev.throughput[i]), confidence(d.firings[:, i] / d.end_time))
    p = net.places.index("NavigatingL1-L3")
    tok = time_averaged_tokens(d, np.asarray(net.incidence.toarray(), float), net.initial)
    assert inside(float(ev.tokens[p]), confidence(tok[:, p]))


def _same(a, b) -> bool:
    names = ("end_time", "reward", "events", "firings", "firing_time", "final_marking", "grid_state",
             "grid_reward", "grid_tracked", "missing_visits")
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names) and \
        all(np.array_equal(a.traces[k], b.traces[k]) for k in a.traces)


class _Unpicklable(Exception):
    def __reduce__(self):
        raise TypeError("no pickling")


def test_worker_processes_hand_back_errors_and_stop():
    """--jobs: an error in a forked worker's chunk is raised here; an error in this process's
    chunk stops the workers at once (none is left behind)."""
    import os
    import time

    from gspnr_cli.simulation.engine import run_batches

    cfg = SimConfig(runs=4 * 64, horizon=1.0)  # 4 batches: chunks [0, 1] here, [2, 3] forked

    def children() -> set[int]:
        out = set()
        for d in os.listdir("/proc") if os.path.isdir("/proc") else ():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == os.getpid():
                        out.add(int(d))
            except (OSError, ValueError, IndexError):
                pass
        return out

    before = children()

    def fails_in(batch, exc=GspnrError, slow=None):
        def engine(tables, cfg, batches, places, progress):
            if slow in batches:
                time.sleep(60)
            if batch in batches:
                raise exc(f"boom in batch {batch}")
            return None
        return engine

    with pytest.raises(GspnrError, match="boom in batch 3"):
        run_batches(fails_in(3), None, cfg, jobs=2)
    with pytest.raises(RuntimeError, match="boom in batch 2"):
        run_batches(fails_in(2, _Unpicklable), None, cfg, jobs=2)
    t0 = time.perf_counter()
    with pytest.raises(GspnrError, match="boom in batch 0"):
        run_batches(fails_in(0, slow=3), None, cfg, jobs=2)
    assert time.perf_counter() - t0 < 30
    assert children() <= before  # no worker left, not even a zombie


def test_seeds_and_jobs_reproducible(root):
    net = load_net(str(root / "models" / "navigation.yaml"))
    sub = load_controllers(["random"], net)[0]
    args = (sub.states, sub.mdp, sub.controller)
    cfg = SimConfig(runs=150, horizon=300.0, seed=11, track=(0, 1), traces=True)  # 3 batches
    a = simulate(*args, cfg)
    b = simulate(*args, cfg)
    c = simulate(*args, cfg, jobs=2)
    assert _same(a, b) and _same(a, c)
    other = simulate(*args, SimConfig(runs=150, horizon=300.0, seed=12, track=(0, 1), traces=True))
    assert not np.array_equal(a.reward, other.reward)
    # traces agree with the counts: one line per event, firings per transition
    assert len(a.traces["run"]) == a.events.sum()
    fired = a.traces["trans"] >= 0
    counts = np.zeros_like(a.firings)
    np.add.at(counts, (a.traces["run"][fired], a.traces["trans"][fired]), 1)
    assert np.array_equal(counts, a.firings)


def test_until_time_to_reach(tmp_path):
    net = net_of(tmp_path, """
places: [{name: A, tokens: 1}, B]
transitions: [{name: AB, kind: timed, rate: 2}]
arcs: [{from: A, to: AB}, {from: AB, to: B}]
""")
    ss, mdp = space(net)
    target = ss.markings[:, 1] >= 1
    d = simulate(ss, mdp, uniform(mdp), SimConfig(runs=400, horizon=math.inf, seed=8), target=target)
    assert np.isfinite(d.hit_time).all()
    assert inside(0.5, confidence(d.hit_time))  # Exp(2)
    capped = simulate(ss, mdp, uniform(mdp), SimConfig(runs=400, horizon=0.25, seed=8), target=target)
    assert inside(1 - math.exp(-0.5), confidence(np.isfinite(capped.hit_time).astype(float)))
    # runs that can never reach the predicate stop (no horizon): all of them here
    never = ss.markings[:, 0] >= 2
    d2 = simulate(ss, mdp, uniform(mdp), SimConfig(runs=5, horizon=math.inf, seed=1), target=never)
    assert not np.isfinite(d2.hit_time).any()


def test_missing_states_counted_or_refused(tmp_path):
    net = net_of(tmp_path, CHOICE)
    ss, mdp = space(net)
    u = uniform(mdp)
    miss = np.zeros(mdp.n_states, bool)
    miss[mdp.decision_states] = True
    ctl = Controller("greedy", u.prob, miss)
    d = simulate(ss, mdp, ctl, SimConfig(runs=10, horizon=20.0, seed=1))
    # every visit to Idle is a decision: visits = firings of GoFast + GoSlow
    ix = {n: i for i, n in enumerate(net.transitions)}
    assert np.array_equal(d.missing_visits, d.firings[:, ix["GoFast"]] + d.firings[:, ix["GoSlow"]])
    with pytest.raises(MissingStateError) as info:
        simulate(ss, mdp, ctl, SimConfig(runs=10, horizon=20.0, seed=1, on_missing="error", label="greedy"))
    # the library names the setting that decides those states; the command line its option
    lead = "policy 'greedy' has no decision for the marking [Idle=1] reached in a run"
    assert str(info.value) == f"{lead} (use on_missing='random' to fall back to a uniform choice)"
    assert info.value.as_options() == f"{lead} (use --on-missing random to fall back to a uniform choice)"
    assert isinstance(info.value, ParameterError)


def test_a_missing_state_in_a_worker_process_keeps_its_text_and_its_options():
    """--jobs: a forked worker's MissingStateError reaches this process whole (its label and
    marking may hold braces: the error is pickled by its template, not its text)."""
    cfg = SimConfig(runs=4 * 64, horizon=1.0)  # 4 batches: chunks [0, 1] here, [2, 3] forked
    here = MissingStateError.reached("p{0}", "A{x}=1")

    def engine(tables, cfg, batches, places, progress):
        if 3 in batches:
            raise MissingStateError.reached("p{0}", "A{x}=1")
        return None

    with pytest.raises(MissingStateError) as info:
        run_batches(engine, None, cfg, jobs=2)
    assert str(info.value) == str(here) and info.value.as_options() == here.as_options()
    assert str(here).startswith("policy 'p{0}' has no decision for the marking [A{x}=1] reached in a run (use "
                                "on_missing='random'") and "--on-missing random" in here.as_options()


def test_a_time_dependent_policy_refuses_durations(root, tmp_path):
    from gspnr_cli.control.controllers import TimedController, from_policy
    from gspnr_cli.planning.planner import solve

    net = load_net(str(root / "models" / "navigation.yaml"))
    result = solve(net, "probability", until="L3 >= 1", within=20.0)
    ctl = from_policy(result.policy, result.states, result.mdp)
    assert isinstance(ctl, TimedController)
    dur = _durations(tmp_path, net, "kind: durations\ndurations:\n  'Arrived*': {dist: deterministic}\n")
    with pytest.raises(ParameterError) as info:
        simulate(result.states, result.mdp, ctl, SimConfig(runs=5, horizon=20.0, seed=1), durations=dur)
    assert str(info.value) == ("durations: a time-dependent policy (solved with within=T) runs with exponential "
                               "delays only")
    assert info.value.as_options() == ("--durations: a time-dependent policy (solve --within) runs with "
                                       "exponential delays only")


def test_timeseries_quantiles(tmp_path):
    net = net_of(tmp_path, TWO_STATE)
    cfg = SimConfig(runs=50, horizon=10.0, seed=9, grid=11, track=(0, 1))
    ss, _, d = run(net, cfg)
    # tokens in B at each grid time = firings of AB - firings of BA so far (B starts empty)
    b = ss.markings[d.grid_state, 1].astype(np.int64)
    assert np.array_equal(b, d.grid_tracked[:, 0, :] - d.grid_tracked[:, 1, :])
    # and the reward (2 per unit of time in B) grows exactly when B is marked
    assert np.all(np.diff(d.grid_reward, axis=1) >= 0)
    rows = timeseries(d, net, cfg, (1,), ss.markings)
    at_end = {r["quantity"]: r for r in rows if r["time"] == 10.0}
    assert at_end["firings:AB"]["mean"] == pytest.approx(d.firings[:, 0].mean())
    assert at_end["reward"]["mean"] == pytest.approx(d.reward.mean())
    start = [r for r in rows if r["time"] == 0.0 and r["quantity"] == "tokens:B"][0]
    assert start["mean"] == 0.0 and start["q95"] == 0.0
    q = [r for r in rows if r["quantity"] == "reward"]
    assert all(r["q05"] <= r["q50"] <= r["q95"] for r in q)


# ----------------------------------------------------------------- durations
# every durations test runs both simulators: the vectorized one (per-server clocks advanced for
# all runs at once) and the marking-level reference loop


@pytest.fixture(params=["vector", "loop"])
def engine(request):
    return request.param

LEGS = """
places: [{name: Here, tokens: 1}, There]
transitions:
  - {name: Go, kind: timed, rate: 1}
  - {name: Back, kind: timed, rate: 0.5}
arcs: [{from: Here, to: Go}, {from: Go, to: There}, {from: There, to: Back}, {from: Back, to: Here}]
rewards: [{place: There, value: 1}]
"""


def _durations(tmp_path, net, text):
    f = tmp_path / "dur.yaml"
    f.write_text(text)
    return load_durations(str(f), net)


def test_deterministic_legs_are_exact(tmp_path, engine):
    # one robot: Go takes exactly 1, Back exactly 2: in 10.5 time units Go fires at 1, 4, 7, 10
    net = net_of(tmp_path, LEGS)
    dur = _durations(tmp_path, net, "kind: durations\ndurations:\n  '*': {dist: deterministic}\n")
    cfg = SimConfig(runs=5, horizon=10.5, seed=1, track=(0, 1))
    _, _, d = run(net, cfg, durations=dur, durations_engine=engine)
    ix = {n: i for i, n in enumerate(net.transitions)}
    assert (d.firings[:, ix["Go"]] == 4).all() and (d.firings[:, ix["Back"]] == 3).all()
    # time in There: [1,3] [4,6] [7,9] [10,10.5] = 6.5
    assert np.allclose(d.reward, 6.5)
    # a long horizon: throughput 1/3 exactly (up to the last partial cycle)
    _, _, d2 = run(net, SimConfig(runs=3, horizon=3000.0, seed=1), durations=dur, durations_engine=engine)
    assert np.all(d2.firings[:, ix["Go"]] == 1000)


def test_distributions_keep_the_mean(tmp_path, engine):
    # a single-robot cycle's throughput is 1/(sum of mean leg times) whatever the distributions
    # (long runs: the finite-horizon count has an O(1/T) renewal bias)
    net = net_of(tmp_path, LEGS)
    ix = net.transitions.index("Go")
    for spec in ("{dist: uniform, spread: 0.5}", "{dist: lognormal, cv: 0.5}", "{dist: gamma, shape: 4}"):
        dur = _durations(tmp_path, net, f"kind: durations\nGo: {spec}\nBack: {spec}\n")
        _, _, d = run(net, SimConfig(runs=10, horizon=3000.0, seed=2), durations=dur, durations_engine=engine)
        assert inside(1 / 3, confidence(d.firings[:, ix] / d.end_time)), spec
    dur = _durations(tmp_path, net, "kind: durations\nGo: {dist: empirical, values: [1, 3]}\n"
                                    "Back: {dist: deterministic}\n")
    _, _, d = run(net, SimConfig(runs=10, horizon=3000.0, seed=2), durations=dur, durations_engine=engine)
    assert inside(1 / 4, confidence(d.firings[:, ix] / d.end_time))  # mean 2 + 2


RACE = """
places: [{name: A, tokens: 1}, B, C]
transitions:
  - {name: AB, kind: timed, rate: 1}
  - {name: AC, kind: timed, rate: 0.5}
  - {name: BA, kind: timed, rate: 1}
  - {name: CA, kind: timed, rate: 1}
arcs:
  - {from: A, to: AB}
  - {from: AB, to: B}
  - {from: A, to: AC}
  - {from: AC, to: C}
  - {from: B, to: BA}
  - {from: BA, to: A}
  - {from: C, to: CA}
  - {from: CA, to: A}
"""


def test_deterministic_race_and_mixed_exponential(tmp_path, engine):
    net = net_of(tmp_path, RACE)
    ix = {n: i for i, n in enumerate(net.transitions)}
    det = _durations(tmp_path, net, "kind: durations\ndurations:\n  '*': {dist: deterministic}\n")
    _, _, d = run(net, SimConfig(runs=4, horizon=100.5, seed=1), durations=det, durations_engine=engine)
    assert (d.firings[:, ix["AC"]] == 0).all() and (d.firings[:, ix["AB"]] == 50).all()
    # AB deterministic (1), AC exponential (rate 0.5): P(AC first) = 1 - exp(-0.5)
    mix = _durations(tmp_path, net, "kind: durations\nAB: {dist: deterministic}\n")
    _, _, d = run(net, SimConfig(runs=60, horizon=300.0, seed=3), durations=mix, durations_engine=engine)
    n_ab, n_ac = d.firings[:, ix["AB"]].sum(), d.firings[:, ix["AC"]].sum()
    p = n_ac / (n_ab + n_ac)
    assert abs(p - (1 - math.exp(-0.5))) < 2.5 * math.sqrt(p * (1 - p) / (n_ab + n_ac))


def test_clock_restarts_when_disabled(tmp_path, engine):
    # Work (2) starts at 0; Block (1) puts a token in I, inhibiting Work at t=1 (clock dropped);
    # Unblock (0.5) removes it at t=1.5, Work restarts and fires at 3.5
    net = net_of(tmp_path, """
places: [{name: A, tokens: 1}, {name: K, tokens: 1}, I, B, Z]
transitions:
  - {name: Work, kind: timed, rate: 0.5}
  - {name: Block, kind: timed, rate: 1}
  - {name: Unblock, kind: timed, rate: 2}
arcs:
  - {from: A, to: Work}
  - {from: Work, to: B}
  - {from: I, to: Work, inhibitor: true}
  - {from: K, to: Block}
  - {from: Block, to: I}
  - {from: I, to: Unblock}
  - {from: Unblock, to: Z}
""")
    det = _durations(tmp_path, net, "kind: durations\ndurations:\n  '*': {dist: deterministic}\n")
    _, _, d = run(net, SimConfig(runs=2, horizon=10.0, seed=1, traces=True), durations=det, durations_engine=engine)
    w = net.transitions.index("Work")
    times = d.traces["time"][d.traces["trans"] == w]
    assert np.allclose(times, 3.5)
    assert np.allclose(d.end_time, 10.0)  # dead afterwards: stays until the horizon


def test_youngest_clock_dropped(tmp_path, engine):
    # Work (deterministic 2, infinite servers): a clock starts at 0 (one token in A), a second
    # at 0.5 when Refill brings a token; Take removes a token at 1, so the degree drops to 1 and
    # the younger clock goes: Work fires once, at 2 (not at 2.5)
    net = net_of(tmp_path, """
places: [{name: A, tokens: 1}, {name: H, tokens: 1}, {name: K, tokens: 1}, B, J]
transitions:
  - {name: Work, kind: timed, rate: 0.5}
  - {name: Refill, kind: timed, rate: 2}
  - {name: Take, kind: timed, rate: 1, servers: 1}
arcs:
  - {from: A, to: Work}
  - {from: Work, to: B}
  - {from: H, to: Refill}
  - {from: Refill, to: A}
  - {from: K, to: Take}
  - {from: A, to: Take}
  - {from: Take, to: J}
""")
    det = _durations(tmp_path, net, "kind: durations\ndurations:\n  '*': {dist: deterministic}\n")
    _, _, d = run(net, SimConfig(runs=1, horizon=10.0, seed=1, traces=True), durations=det, durations_engine=engine)
    w = net.transitions.index("Work")
    assert np.allclose(d.traces["time"][d.traces["trans"] == w], [2.0])


@pytest.mark.parametrize("text,message", [
    ("kind: durations\nNope: {dist: deterministic}\n", r"dur.yaml:2:1: durations entry 'Nope': no transition"),
    ("kind: durations\nGo: {dist: uniform, spread: 2}\n", r"dur.yaml:2:\d+: durations entry 'Go': spread must be"),
    ("kind: durations\nGo: {dist: gamma}\n", r"dur.yaml:2:\d+: durations entry 'Go': gamma needs 'shape'"),
    ("kind: durations\nGo: {dist: weibull}\n", r"dur.yaml:2:\d+: durations entry 'Go': dist must be one of"),
    ("kind: durations\nGo: {dist: lognormal, cv: 1, mean: 3}\n", r"unknown parameter 'mean' for lognormal"),
    ("kind: net\n", r"expected kind: durations"),
])
def test_bad_durations_files(tmp_path, text, message):
    net = net_of(tmp_path, LEGS)
    with pytest.raises(GspnrError, match=message):
        _durations(tmp_path, net, text)


def test_zeno_loop_under_a_controller_is_refused(tmp_path):
    # A <-> B by action transitions; AC leaves to the timed part. A controller that always
    # takes AB in A loops forever in zero time: refused, naming the marking
    net = net_of(tmp_path, """
places: [{name: A, tokens: 1}, B, C]
transitions:
  - {name: AB, kind: action}
  - {name: BA, kind: action}
  - {name: AC, kind: action}
  - {name: CA, kind: timed, rate: 1}
arcs:
  - {from: A, to: AB}
  - {from: AB, to: B}
  - {from: B, to: BA}
  - {from: BA, to: A}
  - {from: A, to: AC}
  - {from: AC, to: C}
  - {from: C, to: CA}
  - {from: CA, to: A}
""")
    ss, mdp = space(net)
    ab = net.transitions.index("AB")
    choice = mdp.row_start[:-1].copy()
    for s in mdp.decision_states:
        rows = np.arange(mdp.row_start[s], mdp.row_start[s + 1])
        choice[s] = rows[mdp.code[rows] == ab][0]
    ctl = deterministic("loop", mdp, choice)
    with pytest.raises(GspnrError, match=r"policy 'loop' loops through immediate choices forever .* \[A=1\]"):
        simulate(ss, mdp, ctl, SimConfig(runs=3, horizon=10.0, seed=1, label="loop"))
    # the random controller leaves the loop with probability 1: fine
    d = simulate(ss, mdp, uniform(mdp), SimConfig(runs=3, horizon=10.0, seed=1))
    assert (d.end_time == 10.0).all()


def test_dead_marking_stays_until_the_horizon(tmp_path):
    # A -> B once (rate 1), then dead: B holds from the firing time to the horizon
    net = net_of(tmp_path, """
places: [{name: A, tokens: 1}, B]
transitions: [{name: AB, kind: timed, rate: 1}]
arcs: [{from: A, to: AB}, {from: AB, to: B}]
rewards: [{place: B, value: 1}, {place: A, value: 10}]
""")
    ss, mdp = space(net)
    d = simulate(ss, mdp, uniform(mdp), SimConfig(runs=200, horizon=3.0, seed=4, traces=True))
    fired = np.full(200, np.nan)
    fired[d.traces["run"]] = d.traces["time"]
    hit = np.isfinite(fired)
    assert np.all(fired[hit] < 3.0) and np.allclose(d.end_time, 3.0)
    assert np.allclose(d.firing_time[:, 0], np.where(hit, fired, 0.0))
    tok = time_averaged_tokens(d, np.asarray(net.incidence.toarray(), float), net.initial)
    assert np.allclose(tok[:, 1], np.where(hit, (3.0 - fired) / 3.0, 0.0))
    # place rewards accrue in the tangible marking only: A earns 10 per unit of time until the
    # firing, the dead marking (B) earns nothing, as in the MDP
    assert np.allclose(d.reward, 10 * np.where(hit, fired, 3.0))
    assert inside(1 - math.exp(-3.0), confidence(hit.astype(float)))


def test_vector_and_loop_clock_simulators_agree(root):
    # the same model under two independent implementations of the clock semantics
    net = load_net(str(root / "models" / "navigation.yaml"))
    sub = load_controllers(["random"], net)[0]
    dur = load_durations_text(net, "kind: durations\n'Arrived*': {dist: lognormal, cv: 0.3}\n")
    cfg = SimConfig(runs=128, horizon=500.0, seed=21)
    args = (sub.states, sub.mdp, sub.controller, cfg)
    vec = simulate(*args, durations=dur)
    loop = simulate_loop(*args, durations=dur)
    a, b = confidence(vec.reward / vec.end_time), confidence(loop.reward / loop.end_time)
    half = (a["ci95"][1] - a["mean"]) + (b["ci95"][1] - b["mean"])
    assert abs(a["mean"] - b["mean"]) < half
    # and --jobs does not change the vectorized clock simulator's results
    two = simulate(*args, durations=dur, jobs=2)
    assert np.array_equal(vec.reward, two.reward) and np.array_equal(vec.firings, two.firings)


def load_durations_text(net, text):
    from gspnr_cli.simulation.durations_file import durations_from_source
    from gspnr_cli.io.source import parse

    return durations_from_source(parse("durations.yaml", text), net)


def test_grouping_of_runs_does_not_change_results(root):
    # runs simulated 64 at a time give the same arrays as all 200 together (random numbers are
    # tied to (seed, batch), never to which runs share a vectorized step)
    from gspnr_cli.simulation.engine import _run_group, run_batches
    from gspnr_cli.simulation.tables import build_tables

    class Limited:
        max_group_runs = 64

        def __init__(self, tab):
            self._tab = tab

        def __getattr__(self, name):
            return getattr(self._tab, name)

    net = load_net(str(root / "models" / "navigation.yaml"))
    sub = load_controllers(["random"], net)[0]
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    cfg = SimConfig(runs=200, horizon=200.0, seed=13, track=(0,), traces=True)
    assert _same(run_batches(_run_group, tab, cfg), run_batches(_run_group, Limited(tab), cfg))


def test_policy_specs_labels_and_shared_explorations(root, tmp_path):
    from gspnr_cli.planning.policy_file import to_bytes
    from gspnr_cli.planning.planner import solve

    net = load_net(str(root / "models" / "navigation.yaml"))
    wait = tmp_path / "a" / "policy.npz"
    wait.parent.mkdir()
    wait.write_bytes(to_bytes(solve(net, "average", allow_wait=True).policy))
    plain = tmp_path / "policy.npz"
    plain.write_bytes(to_bytes(solve(net, "average").policy))
    subs = load_controllers(["random", str(wait), "first", str(plain)], net)
    assert [s.label for s in subs] == ["random", "policy", "first", "policy-2"]
    assert [s.allow_wait for s in subs] == [False, True, False, False]
    # one exploration per allow_wait value, shared
    assert subs[0].states is subs[2].states is subs[3].states and subs[1].states is not subs[0].states
    assert subs[1].mdp.n_states > subs[0].mdp.n_states  # wait copies
    with pytest.raises(GspnrError, match="unknown policy type"):
        load_controllers(["policy.json"], net)
    with pytest.raises(GspnrError, match="no such file"):
        load_controllers([str(tmp_path / "none.npz")], net)
