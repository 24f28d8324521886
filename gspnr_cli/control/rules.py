"""Handcrafted rule policies: ordered ``when`` / ``prefer`` rules turned into a :class:`Controller`.

A :class:`RuleSet` is what a user's greedy strategy file says (``docs/rules.md``); it is plain
data, already checked against one net by :func:`gspnr_cli.control.rules_file.load_rules`. Semantics of
:func:`controller_from_rules`, in every MDP state:

- a state with a single choice (tangible markings, wait copies, dead markings, vanishing
  markings with one choice) takes it;
- in a state with several choices, the rules are tried in file order. A rule *applies* when its
  ``when`` predicate holds on the state's marking (no ``when``: always) and one of its
  ``prefer`` patterns matches at least one of the state's choices. The first rule that applies
  decides: among the choices matching its *first matching* pattern, it picks uniformly at
  random (one choice matching: deterministic);
- a state where no rule applies is *missing*: ``controller.missing[s]`` is set and the
  fallback fills it in: ``random`` (uniform over the state's choices), ``first`` (the first
  choice, see :mod:`gspnr_cli.control.controllers`) or ``error``. With ``error`` the controller is filled
  in uniformly too (so it stays a valid controller), and *callers* must refuse to go through a
  missing state: :func:`fallback_mode` tells them the mode, :func:`missing_error` builds their
  error message, :func:`reachable` finds the states the controller can reach.

Patterns are globs over transition names (``Inspect_P1_*``), matched against the action
transitions a state offers; the special patterns ``@wait`` (the wait action of ``--allow-wait``),
``@switch`` (the random switch) and ``@any`` (every choice) match the other choices.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from gspnr_cli.control.controllers import Controller
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.mdp import CODE_NAMES, MDP, RANDOM_SWITCH, STAY, WAIT
from gspnr_cli.model.net import ACTION, Net
from gspnr_cli.model.predicates import Predicate
from gspnr_cli.planning.reachability import StateSpace

__all__ = ["RuleSet", "Rule", "FALLBACKS", "SPECIAL", "controller_from_rules", "fallback_mode",
           "reachable", "missing_error", "pattern_transitions"]

FALLBACKS = ("random", "first", "error")
SPECIAL = {"@wait": (WAIT,), "@switch": (RANDOM_SWITCH,), "@any": None}  # None: every choice
_LOWEST_CODE = STAY  # codes run from STAY (-3) up to the last transition index


@dataclass(frozen=True)
class Rule:
    """One rule: an optional condition and glob patterns in order of preference."""

    when: Predicate | None
    prefer: tuple[str, ...]
    where: str = ""  # 'rules.yaml:12:5', for messages


@dataclass(frozen=True)
class RuleSet:
    """A handcrafted policy: rules in priority order plus the fallback for undecided states."""

    name: str
    fallback: str  # one of FALLBACKS
    rules: tuple[Rule, ...]
    source: str = ""  # the file it came from (display name)
    net_id: str = ""  # the net it was checked against


def pattern_transitions(pattern: str, net: Net) -> list[int]:
    """Indices of the action transitions of ``net`` a (non-special) pattern matches."""
    rx = re.compile(fnmatch.translate(pattern))
    kinds = net.kind.tolist()
    return [j for j, name in enumerate(net.transitions) if kinds[j] == ACTION and rx.match(name)]


def _lookup(pattern: str, net: Net) -> np.ndarray:
    """Bool table over choice codes (index ``code - STAY``): which choices the pattern matches."""
    lut = np.zeros(net.n_transitions - _LOWEST_CODE, dtype=bool)
    if pattern in SPECIAL:
        codes = SPECIAL[pattern]
        if codes is None:
            lut[:] = True
        else:
            lut[np.asarray(codes) - _LOWEST_CODE] = True
    else:
        lut[np.asarray(pattern_transitions(pattern, net), dtype=np.int64) - _LOWEST_CODE] = True
    return lut


def fallback_mode(rules: RuleSet, on_missing: str | None = None) -> str:
    """The fallback in force: ``on_missing`` when given, else the file's."""
    mode = on_missing if on_missing is not None else rules.fallback
    if mode not in FALLBACKS:
        raise GspnrError(f"unknown fallback '{mode}' (use {', '.join(FALLBACKS)})")
    return mode


def controller_from_rules(rules: RuleSet, ss: StateSpace, mdp: MDP, on_missing: str | None = None) -> Controller:
    """The controller the rules define on ``mdp`` (see the module docstring).

    Vectorized: each rule's predicate is evaluated once over the markings of all states still
    undecided, each pattern once over all their choices.
    """
    net = ss.net
    if rules.net_id and rules.net_id != net.net_id:
        raise GspnrError(f"{rules.source or rules.name}: the rules were checked against net {rules.net_id}, "
                         f"not this net ({net.net_id})")
    mode = fallback_mode(rules, on_missing)
    S, C = mdp.n_states, mdp.n_choices
    cs = mdp.choice_state
    counts = np.diff(mdp.row_start)
    code_ix = mdp.code.astype(np.int64) - _LOWEST_CODE
    chosen = counts[cs] == 1  # single-choice states take their only choice
    open_ = counts > 1  # decision states no rule has decided yet
    markings = ss.markings
    for rule in rules.rules:
        todo = np.flatnonzero(open_)
        if len(todo) == 0:
            break
        if rule.when is not None:
            todo = todo[rule.when.holds(markings[mdp.marking[todo]])]
        cand = np.zeros(S, dtype=bool)
        cand[todo] = True
        for pattern in rule.prefer:
            if not cand.any():
                break
            hit_c = _lookup(pattern, net)[code_ix] & cand[cs]
            hit_s = np.zeros(S, dtype=bool)
            hit_s[cs[hit_c]] = True
            chosen |= hit_c
            cand &= ~hit_s
            open_ &= ~hit_s
    missing = open_
    if missing.any():
        if mode == "first":
            chosen[mdp.row_start[:-1][missing]] = True
        else:  # random, and error (filled in uniformly; callers refuse to reach these states)
            chosen |= missing[cs]
    k = np.bincount(cs[chosen], minlength=S)
    prob = np.where(chosen, 1.0 / np.maximum(k, 1)[cs], 0.0)
    assert C == 0 or k.min() >= 1
    return Controller(rules.name, prob, missing)


def reachable(controller: Controller, mdp: MDP, start: int = 0) -> np.ndarray:
    """Bool per state: reachable from ``start`` when choices are taken with ``controller.prob``."""
    taken = np.flatnonzero(controller.prob > 0)
    rows = mdp.P.tocsr()[taken]
    src = np.repeat(mdp.choice_state[taken], np.diff(rows.indptr))
    keep = rows.data > 0
    G = sp.csr_matrix((np.ones(int(keep.sum()), dtype=np.int8), (src[keep], rows.indices[keep])),
                      shape=(mdp.n_states, mdp.n_states))
    out = np.zeros(mdp.n_states, dtype=bool)
    if mdp.n_states:
        out[breadth_first_order(G, start, directed=True, return_predecessors=False)] = True
    return out


def missing_error(rules: RuleSet, ss: StateSpace, mdp: MDP, state: int) -> GspnrError:
    """The one-line error for reaching missing ``state`` under the ``error`` fallback."""
    net = ss.net
    lo, hi = int(mdp.row_start[state]), int(mdp.row_start[state + 1])
    names = [net.transitions[c] if c >= 0 else CODE_NAMES[c] for c in mdp.code[lo:hi].tolist()]
    marking = net.marking_str(ss.markings[mdp.marking[state]])
    return GspnrError(f"no rule decides in reachable marking [{marking}] (choices: {', '.join(names)}); "
                      f"add a rule, or use fallback random/first", rules.source or None)
