"""Handcrafted rule files: loading errors, hand-derived decisions, and a per-state reference."""

from __future__ import annotations

import fnmatch

import numpy as np
import pytest
from hypothesis import given, HealthCheck, reject, settings
from hypothesis import strategies as st

from gspnr_cli.errors import GspnrError
from gspnr_cli.control.rules_file import load_rules
from gspnr_cli.planning.mdp import RANDOM_SWITCH, WAIT, build_mdp
from gspnr_cli.model.net import TransitionDef
from gspnr_cli.model.predicates import parse_predicate
from gspnr_cli.planning.reachability import explore
from gspnr_cli.control.rules import Rule, RuleSet, controller_from_rules, fallback_mode, missing_error, reachable

from strategies import net_of, random_nets


def abc():
    """Two robots in A. Actions goB (A->B), goC (A->C); random rnd (A->C); timed tB, tC back to A.

    Markings (A, B, C) with A+B+C = 2: vanishing (2,0,0), (1,1,0), (1,0,1), each with the
    choices goB, goC and the random switch (in that order); tangible (0,2,0), (0,1,1), (0,0,2).
    """
    return net_of([("A", 2), ("B", 0), ("C", 0)],
                  [("goB", "action"), ("goC", "action"), TransitionDef("rnd", "random", weight=1.0),
                   TransitionDef("tB", "timed", rate=1.0), TransitionDef("tC", "timed", rate=1.0)],
                  [("A", "goB", "in"), ("B", "goB", "out"), ("A", "goC", "in"), ("C", "goC", "out"),
                   ("A", "rnd", "in"), ("C", "rnd", "out"), ("B", "tB", "in"), ("A", "tB", "out"),
                   ("C", "tC", "in"), ("A", "tC", "out")])


def write(tmp_path, text, name="rules.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def setup(net, allow_wait=False):
    ss = explore(net, allow_wait=allow_wait)
    return ss, build_mdp(ss)


def decisions(ss, mdp, ctl):
    """{(marking, state kind): {choice name: probability > 0}} for every state with several choices."""
    net = ss.net
    out = {}
    for s in mdp.decision_states.tolist():
        lo, hi = mdp.row_start[s], mdp.row_start[s + 1]
        names = {}
        for c in range(lo, hi):
            code = int(mdp.code[c])
            name = net.transitions[code] if code >= 0 else {RANDOM_SWITCH: "@switch", WAIT: "@wait"}[code]
            if ctl.prob[c] > 0:
                names[name] = round(float(ctl.prob[c]), 12)
        out[tuple(int(x) for x in ss.markings[mdp.marking[s]])] = names
    return out


RULES = """\
kind: policy-rules
name: hand
fallback: random
rules:
  - when: "B >= 1"            # (1,1,0): goC
    prefer: [goC, goB]
  - when: "A >= 1"            # applies nowhere: @wait is not a choice without --allow-wait
    prefer: ["@wait"]
  - when: "C"                 # (1,0,1): the random switch
    prefer: ["@wait", "@switch"]
  - prefer: ["go*"]           # (2,0,0): goB or goC, 1/2 each
"""


def test_hand_derived_decisions(tmp_path):
    net = abc()
    ss, mdp = setup(net)
    rules = load_rules(write(tmp_path, RULES), net)
    assert (rules.name, rules.fallback, len(rules.rules)) == ("hand", "random", 4)
    ctl = controller_from_rules(rules, ss, mdp)
    assert decisions(ss, mdp, ctl) == {
        (2, 0, 0): {"goB": 0.5, "goC": 0.5},
        (1, 1, 0): {"goC": 1.0},
        (1, 0, 1): {"@switch": 1.0},
    }
    assert not ctl.missing.any()
    assert ctl.name == "hand"
    # probabilities sum to one per state; single-choice states take their choice
    sums = np.bincount(mdp.choice_state, weights=ctl.prob, minlength=mdp.n_states)
    assert np.allclose(sums, 1.0)


def test_wait_is_a_choice_with_allow_wait(tmp_path):
    net = abc()
    ss, mdp = setup(net, allow_wait=True)
    ctl = controller_from_rules(load_rules(write(tmp_path, RULES), net), ss, mdp)
    got = decisions(ss, mdp, ctl)
    # (1,1,0) has goB, goC, switch, wait: rule 1 still decides; rule 2 now takes wait in (1,0,1)
    assert got[(1, 1, 0)] == {"goC": 1.0}
    assert got[(1, 0, 1)] == {"@wait": 1.0}
    assert got[(2, 0, 0)] == {"goB": 0.5, "goC": 0.5}  # no timed transition enabled: no wait


@pytest.mark.parametrize("mode, want_200, want_101", [
    ("random", {"goB": 1 / 3, "goC": 1 / 3, "@switch": 1 / 3}, {"goB": 1 / 3, "goC": 1 / 3, "@switch": 1 / 3}),
    ("first", {"goB": 1.0}, {"goB": 1.0}),
    ("error", {"goB": 1 / 3, "goC": 1 / 3, "@switch": 1 / 3}, {"goB": 1 / 3, "goC": 1 / 3, "@switch": 1 / 3}),
])
def test_fallbacks_fill_missing_states(tmp_path, mode, want_200, want_101):
    net = abc()
    ss, mdp = setup(net)
    rules = load_rules(write(tmp_path, "kind: policy-rules\nrules:\n  - {when: B, prefer: goC}\n"), net)
    assert rules.name == "rules" and rules.fallback == "random"
    ctl = controller_from_rules(rules, ss, mdp, on_missing=mode)
    got = {k: {n: pytest.approx(v) for n, v in d.items()} for k, d in decisions(ss, mdp, ctl).items()}
    assert got == {(2, 0, 0): want_200, (1, 1, 0): {"goC": 1.0}, (1, 0, 1): want_101}
    miss = {tuple(int(x) for x in ss.markings[mdp.marking[s]]) for s in np.flatnonzero(ctl.missing)}
    assert miss == {(2, 0, 0), (1, 0, 1)}
    assert fallback_mode(rules, mode) == mode
    assert fallback_mode(rules) == "random"


def test_error_mode_and_reachability(tmp_path):
    net = abc()
    ss, mdp = setup(net)
    # always goB: from (2,0,0) -> (1,1,0) -> (0,2,0) -tB-> (1,1,0): three markings, nothing missing
    only_b = load_rules(write(tmp_path, "kind: policy-rules\nfallback: error\nrules:\n  - prefer: goB\n"), net)
    ctl = controller_from_rules(only_b, ss, mdp)
    reach = {tuple(int(x) for x in ss.markings[mdp.marking[s]]) for s in np.flatnonzero(reachable(ctl, mdp))}
    assert reach == {(2, 0, 0), (1, 1, 0), (0, 2, 0)}
    assert not ctl.missing.any()
    # rules for B only: (2,0,0) is missing and reachable (the initial marking)
    partial = load_rules(write(tmp_path, "kind: policy-rules\nfallback: error\nrules:\n"
                                         "  - {when: 'B', prefer: goB}\n", "p.yaml"), net)
    assert fallback_mode(partial) == "error"
    ctl = controller_from_rules(partial, ss, mdp)
    bad = np.flatnonzero(ctl.missing & reachable(ctl, mdp))
    assert 0 in bad.tolist()
    msg = str(missing_error(partial, ss, mdp, int(bad[0])))
    assert msg.endswith("p.yaml: no rule decides in reachable marking [A=2] (choices: goB, goC, random switch); "
                        "add a rule, or use fallback random/first")


def test_net_mismatch_refused(tmp_path, root):
    from gspnr_cli.io import load_net
    rules = load_rules(write(tmp_path, "kind: policy-rules\nrules:\n  - prefer: goB\n"), abc())
    other = load_net(str(root / "models" / "navigation.yaml"))
    ss, mdp = setup(other)
    with pytest.raises(GspnrError, match="checked against net"):
        controller_from_rules(rules, ss, mdp)
    with pytest.raises(GspnrError, match="unknown fallback 'maybe'"):
        controller_from_rules(rules, *setup(abc()), on_missing="maybe")


def test_toml_same_schema(tmp_path):
    net = abc()
    ss, mdp = setup(net)
    toml = """\
kind = "policy-rules"
name = "hand"
[[rules]]
when = "B >= 1"
prefer = ["goC", "goB"]
[[rules]]
when = "C"
prefer = ["@switch"]
[[rules]]
prefer = ["go*"]
"""
    a = controller_from_rules(load_rules(write(tmp_path, toml, "r.toml"), net), ss, mdp)
    b = controller_from_rules(load_rules(write(tmp_path, RULES), net), ss, mdp)
    assert np.array_equal(a.prob, b.prob)


@pytest.mark.parametrize("text, message", [
    ("kind: policy-rules\nrules:\n  - when: 'B >= 1 and Q'\n    prefer: goB\n",
     "rules.yaml:3:23: rule 1: when: unknown place 'Q'"),
    ("kind: policy-rules\nrules:\n  - prefer: goB\n  - when: B = 1\n    prefer: goB\n",
     "rules.yaml:4:13: rule 2: when: unexpected '=' (use == to compare)"),
    ("kind: policy-rules\nrules:\n  - prefer: [goB, 'Go*']\n",
     "rules.yaml:3:19: rule 1: prefer: 'Go*' matches no transition of the net"),
    ("kind: policy-rules\nrules:\n  - prefer: [t*]\n",
     "rules.yaml:3:14: rule 1: prefer: 't*' matches only timed transitions (tB, ...); only action transitions "
     "are choices"),
    ("kind: policy-rules\nrules:\n  - prefer: [wait]\n",
     "rules.yaml:3:14: rule 1: prefer: 'wait' matches no transition of the net (the wait action is written @wait)"),
    ("kind: policy-rules\nrules:\n  - prefer: ['@idle']\n",
     "rules.yaml:3:14: rule 1: prefer: unknown special choice '@idle' (use @wait, @switch, @any)"),
    ("kind: policy-rules\nfallback: maybe\nrules:\n  - prefer: goB\n",
     "rules.yaml:2:1: fallback: must be 'random', 'first' or 'error' (got 'maybe')"),
    ("kind: policy-rules\nrules:\n  - prefer: goB\n    wehn: A\n",
     "rules.yaml:4:5: rule 1: unknown field 'wehn' (did you mean 'when'?)"),
    ("kind: policy-rules\nrules:\n  - when: A\n",
     "rules.yaml:3:5: rule 1: missing field 'prefer'"),
    ("kind: policy-rules\nrules: []\n", "rules.yaml:2:1: rules: must not be empty"),
    ("kind: policy-rules\nrules:\n  - prefer: []\n", "rules.yaml:3:5: rule 1: prefer: must not be empty"),
    ("kind: policy-rules\nrules:\n  - prefer: {a: 1}\n", "rules.yaml:3:5: rule 1: prefer: must be a list"),
    ("kind: mission\nrules: []\n", "rules.yaml:1:1: kind: expected 'policy-rules' for a rules file (got 'mission')"),
    ("- a\n", "rules.yaml:1:1: not a rules file: expected a mapping with 'kind: policy-rules' and 'rules:'"),
    ("kind: policy-rules\nrules:\n  - {when: '(A', prefer: goB}\n",
     "rules.yaml:3:13: rule 1: when: '(' is not closed"),
])
def test_bad_files(tmp_path, text, message):
    net = abc()
    path = write(tmp_path, text)
    with pytest.raises(GspnrError) as info:
        load_rules(path, net)
    got = str(info.value)
    assert "\n" not in got
    assert got.startswith(str(tmp_path / message.split(":", 1)[0]))
    assert got[len(str(tmp_path)) + 1:].startswith(message)


def test_missing_file():
    with pytest.raises(GspnrError, match="no such file"):
        load_rules("/nonexistent/rules.yaml", abc())


# ---------------------------------------------------------------- vectorized vs per-state reference

def reference_prob(rules: RuleSet, ss, mdp, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """The documented semantics, one state at a time: (prob per choice, missing per state)."""
    net = ss.net
    prob = np.zeros(mdp.n_choices)
    missing = np.zeros(mdp.n_states, dtype=bool)
    for s in range(mdp.n_states):
        lo, hi = int(mdp.row_start[s]), int(mdp.row_start[s + 1])
        codes = [int(c) for c in mdp.code[lo:hi]]
        if hi - lo == 1:
            prob[lo] = 1.0
            continue
        m = ss.markings[mdp.marking[s]]
        pick = None
        for rule in rules.rules:
            if rule.when is not None and not bool(rule.when.holds(m)):
                continue
            for pat in rule.prefer:
                def ok(c):
                    if pat == "@any":
                        return True
                    if pat == "@wait":
                        return c == WAIT
                    if pat == "@switch":
                        return c == RANDOM_SWITCH
                    return c >= 0 and fnmatch.fnmatchcase(net.transitions[c], pat)
                hits = [i for i, c in enumerate(codes) if ok(c)]
                if hits:
                    pick = hits
                    break
            if pick is not None:
                break
        if pick is None:
            missing[s] = True
            pick = [0] if mode == "first" else list(range(hi - lo))
        for i in pick:
            prob[lo + i] = 1.0 / len(pick)
    return prob, missing


@st.composite
def rule_sets(draw, net):
    places = list(net.places)
    names = [t for t, k in zip(net.transitions, net.kind.tolist()) if k == 0]
    pats = names + ["t*", "*", "@wait", "@switch", "@any"]
    rules = []
    for _ in range(draw(st.integers(1, 4))):
        when = None
        if draw(st.booleans()):
            p = draw(st.sampled_from(places))
            op = draw(st.sampled_from(["<", "<=", "==", "!=", ">=", ">"]))
            when = parse_predicate(f"{p} {op} {draw(st.integers(0, 2))}", net.places, "when")
        prefer = tuple(draw(st.lists(st.sampled_from(pats), min_size=1, max_size=3)))
        rules.append(Rule(when, prefer))
    return RuleSet("r", draw(st.sampled_from(["random", "first", "error"])), tuple(rules))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets(), st.booleans(), st.data())
def test_vectorized_matches_reference(net, wait, data):
    try:
        ss = explore(net, allow_wait=wait, token_bound=6, max_states=3000, check_traps=False)
    except GspnrError:
        reject()  # beyond the reference: an invalid example, not a pass
    mdp = build_mdp(ss)
    rules = data.draw(rule_sets(net))
    ctl = controller_from_rules(rules, ss, mdp)
    want, missing = reference_prob(rules, ss, mdp, rules.fallback)
    assert np.allclose(ctl.prob, want)
    assert np.array_equal(ctl.missing, missing)


# ---------------------------------------------------------------- the solar farm's handcrafted policy

@pytest.fixture(scope="module")
def solar(request):
    from pathlib import Path

    from gspnr_cli.io import load_net

    root = Path(__file__).resolve().parents[2]
    net = load_net(str(root / "models" / "solar_farm.yaml"))
    rules = load_rules(str(root / "models" / "solar_farm_handcrafted.yaml"), net)
    ss, mdp = setup(net)
    return net, rules, ss, mdp, controller_from_rules(rules, ss, mdp)


def test_solar_farm_handcrafted_covers_every_state(solar):
    net, rules, ss, mdp, ctl = solar
    assert rules.fallback == "error" and rules.name == "handcrafted"
    assert not ctl.missing.any()  # not only the reachable ones: every decision state of the MDP
    reach = reachable(ctl, mdp)
    decision = np.diff(mdp.row_start) > 1
    # the greedy team reaches a fraction of the markings, and decides in all it reaches
    assert 0 < reach.sum() < mdp.n_states and (reach & decision).sum() > 0
    # an independent breadth-first search over the choices the controller takes
    P = mdp.P.tocsr()
    seen = {0}
    queue = [0]
    while queue:
        st_ = queue.pop()
        for c in range(mdp.row_start[st_], mdp.row_start[st_ + 1]):
            if ctl.prob[c] > 0:
                for d in P.indices[P.indptr[c]:P.indptr[c + 1]].tolist():
                    if d not in seen:
                        seen.add(d)
                        queue.append(d)
    assert seen == set(np.flatnonzero(reach).tolist())


R_ALL = "r.Required_P1, r.Required_P2, r.Required_P3, r.Required_P4"


@pytest.mark.parametrize("marking, want", [
    # start: both inspectors High at Center, all panels required: the closest panel first...
    (f"Center_Charger, Center_InspectorHigh=2, {R_ALL}", {"InspectorGo_Center_P1_High": 1.0}),
    # ...then the second inspector takes the next one (P1 is targeted)
    (f"Center_Charger, Center_InspectorHigh, InspectorNav_Center_P1_High, {R_ALL}",
     {"InspectorGo_Center_P2_High": 1.0}),
    # P2 already inspected this round, P1 targeted: P3
    ("Center_Charger, Center_InspectorHigh, InspectorNav_Center_P1_High, r.Required_P1, r.Required_P3, "
     "r.Required_P4, r.Inspected", {"InspectorGo_Center_P3_High": 1.0}),
    # no panel left this round: the closest one anyway
    ("Center_Charger, Center_InspectorHigh, Inspecting_P4_High, r.Inspected=3", {"InspectorGo_Center_P1_High": 1.0}),
    # nobody waits: the charger stays
    (f"Center_Charger, InspectorNav_Center_P2_High, InspectorNav_Center_P1_High, {R_ALL}", {"ChargerRest_Center": 1.0}),
    # an inspector waits at P3: the charger goes there
    ("Center_Charger, WaitingCharge_P3_Low, InspectorNav_Center_P1_High, r.Required_P1, r.Required_P2, "
     "r.Required_P4, r.Inspected", {"ChargerGo_Center_P3": 1.0}),
    # ...from a panel, through Center
    ("P1_Charger, WaitingCharge_P4_Low, Inspecting_P1_High, r.Required_P2, r.Required_P3, r.Inspected",
     {"ChargerGo_P1_Center": 1.0}),
    # at the waiting inspector's node: recharge (also from idling)
    ("P2_Charger, WaitingCharge_P2_Low, InspectorNav_Center_P1_High, r.Required_P1, r.Required_P3, "
     "r.Required_P4, r.Inspected", {"Recharge_P2": 1.0}),
    # just recharged at P2, another inspector waits at P4: the inspector acts first (rule order)...
    (f"P2_Charger, P2_InspectorHigh, WaitingCharge_P4_Low, {R_ALL}", {"Inspect_P2_High": 1.0}),
    # ...then the charger sets off
    ("P2_Charger, Inspecting_P2_High, WaitingCharge_P4_Low, r.Required_P1, r.Required_P3, r.Required_P4",
     {"ChargerGo_P2_Center": 1.0}),
])
def test_solar_farm_hand_checked_decisions(solar, marking, want):
    from gspnr_cli.planning.policy import parse_marking

    net, rules, ss, mdp, ctl = solar
    m = parse_marking(marking, net.places)
    hits = np.flatnonzero((ss.markings == m.astype(ss.markings.dtype)).all(axis=1))
    assert len(hits) == 1, "the marking is reachable"
    s = int(hits[0])
    assert mdp.row_start[s + 1] - mdp.row_start[s] > 1, "a decision state"
    lo, hi = mdp.row_start[s], mdp.row_start[s + 1]
    got = {net.transitions[int(c)]: float(p) for c, p in zip(mdp.code[lo:hi], ctl.prob[lo:hi]) if p > 0}
    assert got == want
