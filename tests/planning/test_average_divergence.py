"""`--objective average` optimizes over time-divergent (non-Zeno) policies (docs/semantics.md
section 6): zero-time loops must be left, refused only when no such policy exists (or when a
zero-time loop makes the optimum unbounded).

The brute force here is independent of gspnr_cli.planning: the MDP comes from the dict-based
tests/reference.py, every deterministic stationary policy is enumerated, and each one's gain
is computed from exact linear solves (stationary distribution of every bottom SCC, absorption
probabilities of the transient states). A policy is time-divergent from a state when no
zero-time recurrent class can be reached from it.
"""

from __future__ import annotations

import itertools
import json
import random

import numpy as np
import pytest
from typer.testing import CliRunner

from gspnr_cli.cli import app
from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.model.net import TransitionDef
from gspnr_cli.planning import planner
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
from gspnr_cli.planning.solvers import METHODS, evaluate_average, solve_average

import reference
from strategies import net_of

runner = CliRunner()

# The issue's 6-transition net: every policy that avoids the zero-time loops ends in the dead
# marking (optimum 0 both ways), yet `--objective average` refused it.
ISSUE_NET = """\
kind: net
name: average_zeno_issue
places:
  - {name: p0, tokens: 2}
  - p1
transitions:
  - {name: r0, kind: random, weight: 2, priority: 2, in: [p1], out: [p0]}
  - {name: a1, kind: action, priority: 2, in: [p1]}
  - {name: r2, kind: random, weight: 2, in: [p0], out: [p1], inhibit: {p1: 1}}
  - {name: a3, kind: action, in: {p1: 1, p0: 1}, out: [p1], inhibit: {p0: 1}}
  - {name: r4, kind: random, weight: 3, in: [p0], out: [p1]}
  - {name: t5, kind: timed, rate: 3, in: [p0], inhibit: {p1: 1}}
rewards:
  - {place: p0, value: 2.64, per_token: true}
  - {place: p1, value: -1.97, per_token: true}
  - {transition: r4, value: 3.2}
"""

# A -go-> B; B -back (reward 1)-> A or B -leave-> C; C -t (rate 1)-> A, C earns 2 per unit of
# time. Maximizing, a policy may loop go/back k times before each leave: unbounded. Minimizing:
# go, leave: 2 per unit of time.
PUMP_NET = """\
kind: net
places:
  - {name: A, tokens: 1}
  - B
  - C
transitions:
  - {name: go, kind: action, in: [A], out: [B]}
  - {name: back, kind: action, in: [B], out: [A]}
  - {name: leave, kind: action, in: [B], out: [C]}
  - {name: t, kind: timed, rate: 1, in: [C], out: [A]}
rewards:
  - {place: C, value: 2}
  - {transition: back, value: 1}
"""

# A -go-> B -back-> A and nothing else: every policy loops without time passing.
TRAP_NET = """\
kind: net
places:
  - {name: A, tokens: 1}
  - B
transitions:
  - {name: go, kind: action, in: [A], out: [B]}
  - {name: back, kind: action, in: [B], out: [A]}
"""


def _write(tmp_path, text, name="net.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _describe(ss, mdp):
    return lambda s: f"[{ss.net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]"


# --- the independent brute force ------------------------------------------------------------------

def _closure(adj: np.ndarray) -> np.ndarray:
    """Reflexive-transitive closure of a boolean adjacency matrix."""
    R = adj | np.eye(len(adj), dtype=bool)
    while True:
        R2 = R | ((R.astype(np.int64) @ R.astype(np.int64)) > 0)
        if (R2 == R).all():
            return R
        R = R2


def _chain(states: dict, keys: list, choose):
    """P, r, tau of the stationary policy ``choose(key) -> {choice index: probability}``."""
    pos = {k: i for i, k in enumerate(keys)}
    n = len(keys)
    P, r, tau = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    for k in keys:
        for c, w in choose(k).items():
            _, rew, dur, succ = states[k][c]
            for s, p in succ.items():
                P[pos[k], pos[s]] += w * p
            r[pos[k]] += w * rew
            tau[pos[k]] += w * dur
    return P, r, tau


def _classes(P: np.ndarray):
    """Bottom SCCs (lists of state indices) of the chain ``P``."""
    R = _closure(P > 0)
    mutual = R & R.T
    rec = [i for i in range(len(P)) if all(R[j, i] for j in np.flatnonzero(R[i]))]
    out, seen = [], set()
    for i in rec:
        if i not in seen:
            cls = [j for j in np.flatnonzero(mutual[i])]
            seen.update(cls)
            out.append(cls)
    return out


def _stationary(P: np.ndarray, cls: list) -> np.ndarray:
    """Stationary distribution of the closed class ``cls``: pi (P - I) = 0, sum pi = 1, exactly."""
    m = len(cls)
    A = (P[np.ix_(cls, cls)] - np.eye(m)).T
    A[-1, :] = 1.0  # replace one (redundant) balance equation by the normalization
    b = np.zeros(m)
    b[-1] = 1.0
    return np.linalg.solve(A, b)


def _gain(P: np.ndarray, r: np.ndarray, tau: np.ndarray) -> list:
    """Gain per state (reward per unit of time), ``None`` where a zero-time class is reachable."""
    n = len(P)
    classes = _classes(P)
    g_cls = []
    for cls in classes:
        pi = _stationary(P, cls)
        den = float(pi @ tau[cls])
        g_cls.append(float(pi @ r[cls]) / den if den > 1e-12 else None)
    rec = {i: c for c, cls in enumerate(classes) for i in cls}
    T = [i for i in range(n) if i not in rec]
    g: list = [None] * n
    for i, c in rec.items():
        g[i] = g_cls[c]
    if T:
        A = np.eye(len(T)) - P[np.ix_(T, T)]
        absorb = np.linalg.solve(A, np.stack([P[np.ix_(T, cls)].sum(axis=1) for cls in classes], axis=1))
        for row, i in enumerate(T):
            reach = [c for c in range(len(classes)) if absorb[row, c] > 1e-12]
            if all(g_cls[c] is not None for c in reach):
                g[i] = float(sum(absorb[row, c] * g_cls[c] for c in reach))
    return g


def _policies(states: dict, keys: list, limit: int = 2000):
    sizes = [len(states[k]) for k in keys]
    if np.prod(sizes, dtype=np.float64) > limit:
        return None
    return list(itertools.product(*(range(s) for s in sizes)))


def brute_force(states: dict):
    """Every deterministic policy: (keys, policies, gains per policy (lists, None = Zeno from there))."""
    keys = list(states)
    pols = _policies(states, keys)
    if pols is None:
        return None
    gains = []
    for pol in pols:
        choice = dict(zip(keys, pol))
        gains.append(_gain(*_chain(states, keys, lambda k: {choice[k]: 1.0})))
    return keys, pols, gains


def best(gains: list, i: int, maximize: bool):
    vals = [g[i] for g in gains if g[i] is not None]
    if not vals:
        return None
    return max(vals) if maximize else min(vals)


def end_components(states: dict, keys: list):
    """Maximal end components: list of (set of state indices, {state index: internal choices})."""
    pos = {k: i for i, k in enumerate(keys)}
    succ = [[{pos[s] for s in c[3]} for c in states[k]] for k in keys]
    alive = {i: set(range(len(succ[i]))) for i in range(len(keys))}
    while True:
        n = len(keys)
        adj = np.zeros((n, n), dtype=bool)
        for i, cs in alive.items():
            for c in cs:
                for j in succ[i][c]:
                    adj[i, j] = True
        R = _closure(adj)
        mutual = R & R.T
        changed = False
        for i in list(alive):
            keep = {c for c in alive[i] if all(j in alive and mutual[i, j] for j in succ[i][c])}
            if keep != alive[i]:
                changed = True
                alive[i] = keep
            if not alive[i]:
                del alive[i]
                changed = True
        if not changed:
            break
    out, seen = [], set()
    for i in alive:
        if i not in seen:
            comp = {j for j in alive if mutual[i, j]}
            seen |= comp
            out.append((comp, {j: alive[j] for j in comp}))
    return out


def pumping_witness(states: dict, keys: list, pols: list, maximize: bool, favourable: bool = True):
    """A zero-time recurrent class of some deterministic policy whose mean reward per step favours
    the optimizer (any, with ``favourable=False``), inside an end component with a timed step:
    (class, policy, the MEC) or None."""
    sign = 1.0 if maximize else -1.0
    mecs = end_components(states, keys)
    for pol in pols:
        P, r, tau = _chain(states, keys, lambda k, c=dict(zip(keys, pol)): {c[k]: 1.0})
        for cls in _classes(P):
            if np.any(tau[cls] > 0):
                continue
            pi = _stationary(P, cls)
            if favourable and sign * float(pi @ r[cls]) <= 1e-9:
                continue
            for comp, internal in mecs:
                if set(cls) <= comp and any(states[keys[i]][c][2] > 0 for i in comp for c in internal[i]):
                    return cls, pol, (comp, internal)
    return None


def pumped_gains(states: dict, keys: list, witness, epsilons=(1e-2, 1e-3, 1e-4)) -> list:
    """Gains (at a state of the class) of randomized stationary policies inside the MEC: in the
    class, the deterministic policy's loop with probability 1 - eps, else uniformly any internal
    choice; elsewhere in the MEC uniformly any internal choice (so the MEC is one recurrent
    class that takes time). They grow like 1/eps when the loop can be pumped."""
    cls, pol, (comp, internal) = witness
    sub = sorted(comp)
    sub_keys = [keys[i] for i in sub]
    # internal choices only (their successors stay in the MEC)
    sub_states = {keys[i]: [states[keys[i]][c] for c in sorted(internal[i])] for i in sub}
    out = []
    for eps in epsilons:
        def choose(k, eps=eps):
            i = keys.index(k)
            m = len(internal[i])
            uniform = {j: 1.0 / m for j in range(m)}
            if i not in cls:
                return uniform
            loop = sorted(internal[i]).index(pol[i])
            return {j: (1 - eps) * (j == loop) + eps / m for j in range(m)}
        g = _gain(*_chain(sub_states, sub_keys, choose))
        out.append(g[sub.index(cls[0])])
    return out


# --- the issue's net ----------------------------------------------------------------------------

@pytest.mark.parametrize("maximize", [True, False])
@pytest.mark.parametrize("method", METHODS)
def test_issue_net_is_solved_at_the_brute_force_optimum(tmp_path, maximize, method):
    net = load_net(str(_write(tmp_path, ISSUE_NET)))
    res = planner.solve(net, "average", maximize=maximize, method=method)
    assert res.solution.method == method  # the zero-time MECs no longer force policy iteration
    assert res.summary["value"] == pytest.approx(0.0, abs=1e-9)
    # the returned policy lets time pass (exact evaluation accepts it) and earns its values
    assert np.allclose(evaluate_average(res.mdp, res.solution.choice), res.solution.values, atol=1e-9)
    markings, _, states, _ = reference.mdp(net)
    keys, pols, gains = brute_force(states)
    assert len(pols) == 4  # two decisions, at [p0=1, p1=1] and [p1=1]
    assert sum(all(x is not None for x in g) for g in gains) == 1  # one non-Zeno policy: a1, a1
    for i, k in enumerate(keys):
        assert res.solution.values[k] == pytest.approx(best(gains, i, maximize), abs=1e-9)
    # the two zero-time loops earn reward (3/5 x 3.2 per switch in [p0=2] and [p0=1]): not pumpable
    # into the gain, since the only end component with time is the dead marking
    assert best(gains, 0, maximize) == 0.0


@pytest.mark.parametrize("flag", [[], ["--minimize"]])
def test_issue_net_cli(tmp_path, flag):
    path = _write(tmp_path, ISSUE_NET)
    r = runner.invoke(app, ["solve", str(path), "--objective", "average", "--json", *flag])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["value"] == pytest.approx(0.0, abs=1e-9)


# --- refusals ------------------------------------------------------------------------------------

def test_every_policy_zeno_is_refused_with_the_marking(tmp_path):
    path = _write(tmp_path, TRAP_NET)
    r = runner.invoke(app, ["solve", str(path), "--objective", "average"])
    assert r.exit_code != 0
    assert "timeless trap" in r.output and "[A=1]" in r.output  # found while exploring
    # the solver itself (library use, without the explorer's check) names the marking too
    net = load_net(str(path))
    ss = explore(net, check_traps=False)
    mdp = build_mdp(ss)
    for method in METHODS:
        for maximize in (True, False):
            with pytest.raises(GspnrError, match=r"from marking \[A=1\] time can never pass"):
                solve_average(mdp, maximize=maximize, method=method, describe=_describe(ss, mdp))
    with pytest.raises(GspnrError, match=r"from MDP state 0 time can never pass"):
        solve_average(mdp)


def test_trap_behind_a_choice_is_refused_naming_a_trapped_marking():
    # from [S=1]: 'stuck' enters the trap A <-> B, 'ok' a timed loop; the trap's markings have no
    # time-divergent policy, so the MDP's optimum is undefined there: refused, naming one
    net = net_of([("S", 1), ("A", 0), ("B", 0), ("W", 0)],
                 [("stuck", "action"), ("ok", "action"), ("go", "action"), ("back", "action"),
                  TransitionDef("t", "timed", rate=1.0)],
                 [("S", "stuck", "in"), ("A", "stuck", "out"), ("S", "ok", "in"), ("W", "ok", "out"),
                  ("A", "go", "in"), ("B", "go", "out"), ("B", "back", "in"), ("A", "back", "out"),
                  ("W", "t", "in"), ("S", "t", "out")])
    ss = explore(net, check_traps=False)
    mdp = build_mdp(ss)
    with pytest.raises(GspnrError, match=r"from marking \[A=1\] time can never pass"):
        solve_average(mdp, describe=_describe(ss, mdp))


def test_pumpable_zero_time_loop(tmp_path):
    path = _write(tmp_path, PUMP_NET)
    r = runner.invoke(app, ["solve", str(path), "--objective", "average"])
    assert r.exit_code != 0
    assert "long-run average is unbounded" in r.output and "[A=1]" in r.output
    r = runner.invoke(app, ["solve", str(path), "--objective", "average", "--minimize", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["value"] == pytest.approx(2.0, abs=1e-9)
    # independently: randomized policies that loop back with probability 1 - eps earn ~ 1/eps
    net = load_net(str(path))
    _, _, states, _ = reference.mdp(net)
    keys, pols, gains = brute_force(states)
    w = pumping_witness(states, keys, pols, True)
    assert w is not None
    g = pumped_gains(states, keys, w)
    assert g[0] < g[1] < g[2] and g[2] > 100 * best(gains, 0, True)
    assert pumping_witness(states, keys, pols, False) is None
    assert best(gains, 0, False) == pytest.approx(2.0, abs=1e-12)


# --- random small nets against the brute force -----------------------------------------------------

def _random_net(rng: random.Random):
    """2-4 places, 1-2 tokens, 3-10 transitions that mostly move a token from one place to
    another; often a pair of immediate transitions moving a token back and forth (a zero-time
    loop), sometimes with a way out through a timed step back into the loop."""
    P = rng.randint(2, 4)
    places = [("p0", rng.choice([1, 1, 2]))] + [(f"p{i}", 0) for i in range(1, P)]
    trans, arcs = [], set()

    def add(kind, ins=(), outs=(), inhibit=()):
        name = f"t{len(trans)}"
        if kind == "timed":
            trans.append(TransitionDef(name, "timed", rate=rng.choice([0.5, 1.0, 3.0]), servers=rng.choice([0, 1])))
        else:
            trans.append(TransitionDef(name, kind, weight=rng.choice([1.0, 2.0, 3.0]) if kind == "random" else None,
                                       priority=rng.randint(1, 2)))
        arcs.update({(f"p{q}", name, "in", 1) for q in ins} | {(f"p{q}", name, "out", 1) for q in outs}
                    | {(f"p{q}", name, "inhibitor", 1) for q in inhibit})

    for _ in range(rng.randint(3, 6)):
        src = rng.randrange(P)
        ins = {src, rng.randrange(P)} if rng.random() < 0.15 else {src}
        outs = {rng.choice([q for q in range(P) if q != src])} if rng.random() < 0.85 else set()
        add(rng.choice(["action", "action", "random", "timed", "timed"]), ins, outs,
            {rng.randrange(P)} if rng.random() < 0.25 else ())
    if rng.random() < 0.6:  # a zero-time loop candidate
        a, b = rng.sample(range(P), 2)
        add(rng.choice(["action", "action", "random"]), {a}, {b})
        add(rng.choice(["action", "action", "random"]), {b}, {a})
        if P > 2 and rng.random() < 0.5:  # left by an action into a place a timed step leaves
            c = rng.choice([q for q in range(P) if q not in (a, b)])
            add("action", {b}, {c})
            add("timed", {c}, {a})
    T = len(trans)
    prew = {f"p{i}": rng.choice([-2.0, -1.0, 0.5, 2.64]) for i in rng.sample(range(P), rng.randint(0, P))}
    trew = {f"t{j}": rng.choice([-3.0, -1.0, 1.0, 3.2]) for j in rng.sample(range(T), rng.randint(0, 3))}
    return net_of(places, trans, sorted(arcs), place_rewards=prew, transition_rewards=trew)


def _brute_forced(net, wait: bool = False):
    """What both directions' checks need of ``net`` (the reference MDP, every deterministic
    policy's gains, our MDP and our state of each reference key), or None when the net is
    beyond the brute force (more than 12 states, or no policy of it evaluated)."""
    try:
        markings, _, states, _ = reference.mdp(net, allow_wait=wait)
    except reference.TooBig:
        return None
    if len(states) > 12:
        return None
    bf = brute_force(states)
    if bf is None:
        return None
    keys, pols, gains = bf
    ss = explore(net, allow_wait=wait, check_traps=False)
    mdp = build_mdp(ss)
    assert mdp.n_states == len(keys)
    # our state of each reference key: markings in the same order, then wait copies by marking
    waits = sorted(k[1] for k in keys if isinstance(k, tuple))
    ours = [k if not isinstance(k, tuple) else mdp.n_markings + waits.index(k[1]) for k in keys]
    return states, keys, pols, gains, mdp, ours


def _check_against_brute_force(bf, maximize: bool, stats: dict, wait: bool = False) -> bool:
    """Our solution of ``bf``'s MDP in direction ``maximize`` against the brute force (``bf``:
    :func:`_brute_forced`'s answer, computed once for both directions); False when None."""
    if bf is None:
        return False
    states, keys, pols, gains, mdp, ours = bf
    trapped = [i for i in range(len(keys)) if best(gains, i, maximize) is None]
    zeno_somewhere = any(any(x is None for x in g) for g in gains)
    witness = None if trapped else pumping_witness(states, keys, pols, maximize)
    for method in METHODS:
        if trapped:  # some state has no time-divergent policy at all
            with pytest.raises(GspnrError, match="time can never pass"):
                solve_average(mdp, maximize=maximize, method=method)
            stats["trap"] += 1
            continue
        if witness is not None:  # the optimum is unbounded: refused, and pumping really pays
            with pytest.raises(GspnrError, match="long-run average is unbounded"):
                solve_average(mdp, maximize=maximize, method=method)
            g = pumped_gains(states, keys, witness)
            sign = 1.0 if maximize else -1.0
            i = witness[0][0]
            assert sign * g[0] < sign * g[1] < sign * g[2]
            assert sign * g[2] > sign * best(gains, i, maximize) + 10.0
            stats["unbounded"] += 1
            continue
        sol = solve_average(mdp, maximize=maximize, method=method, epsilon=1e-9)
        for i in range(len(keys)):
            assert sol.values[ours[i]] == pytest.approx(best(gains, i, maximize), abs=1e-7), (i, method)
        achieved = evaluate_average(mdp, sol.choice)  # refuses a Zeno policy
        assert np.allclose(achieved, sol.values, atol=1e-7)
        stats["with wait"] += wait
        if not zeno_somewhere:
            stats["no zeno"] += 1
        elif pumping_witness(states, keys, pols, maximize, favourable=False) is None:
            stats["zero-time MECs left"] += 1
        else:
            stats["zero-time loops in timed MECs"] += 1
    return True


def test_random_nets_match_brute_force_over_time_divergent_policies():
    rng = random.Random(20240611)
    stats = {"trap": 0, "unbounded": 0, "zero-time MECs left": 0, "zero-time loops in timed MECs": 0,
             "no zeno": 0, "with wait": 0}
    checked = 0
    for _ in range(600):
        net = _random_net(rng)
        wait = rng.random() < 0.25  # --allow-wait: wait copies are timed states of vanishing markings
        bf = _brute_forced(net, wait)
        for maximize in (True, False):
            checked += _check_against_brute_force(bf, maximize, stats, wait)
    print(f"\n{checked} (net, direction) pairs checked; per method: {stats}")
    # every kind of net was met (counts are per method and direction)
    assert checked >= 1000
    assert all(v >= 10 for v in stats.values()), stats
