"""A net as a JANI Markov automaton (model type ``ma``), with its rewards and the objectives
``gspnr solve`` computes as properties, so Storm (``stormpy.parse_jani_model``) checks them.

The automaton has one location ``l`` and one bounded integer variable per place (its token
count, ``[0, max]`` with ``max`` the largest count in the reachable markings, from
:func:`gspnr_cli.planning.reachability.explore`; variable names are the place names made
identifiers, ``p_<name>``, the place's own name in the variable's ``comment``). Its edges
encode docs/semantics.md exactly:

- ``en(t)``: every input place holds ``>= w`` tokens and every inhibitor place ``< w``.
- an immediate transition of priority ``k`` may fire only when no immediate transition of a
  higher priority is enabled: its guard is ``en(t) and not H_k`` (``H_k``: some immediate
  transition of priority ``> k`` is enabled). A timed transition needs ``en(t)`` and no
  enabled immediate transition at all (``V``).
- ``action`` transitions: one instantaneous edge each, named by a JANI action of the
  transition's name (a nondeterministic choice: the policy's).
- ``random`` transitions: one instantaneous edge per priority level, the *random switch*,
  enabled when one of its random transitions may fire; one destination per random
  transition of that level, probability ``ite(en(t), w_t, 0) / sum over the level's random
  transitions of ite(en(t'), w_t', 0)`` (the enabled ones in proportion to their weights; a
  disabled one gets probability 0 and, so that no assignment leaves a variable's bounds,
  leaves the marking as it is).
- ``timed`` transitions: their effective rate is ``rate x min(deg(t), servers)`` (infinite
  servers: ``rate x deg(t)``), ``deg(t) = min over input places of floor(m[p] / w)`` (1
  without input places). They race in ONE Markovian edge, enabled in tangible markings, of
  rate ``E = sum of ite(en(t), effective rate, 0)`` with one destination per timed
  transition of probability ``ite(en(t), effective rate, 0) / E``. (One edge per transition
  would be the natural encoding, but Storm, as of stormpy 2.0, does not add up the rates of
  two Markovian edges that reach the same marking: it keeps one of them.)
- dead markings (nothing enabled) get a Markovian self loop of rate 1 and earn nothing: our
  dead states are absorbing and time goes on in them (docs/semantics.md section 5).

Rewards: one transient real variable ``reward``:

- per state (the location's transient value): in tangible markings (``not V`` and some timed
  transition enabled), the place rewards (``value`` while marked, ``value x m[p]`` per token)
  plus, for each enabled timed transition with a reward, ``effective rate x reward``: the
  expected reward per unit of time of its firings, which is exactly what our MDP earns per
  uniformized step (docs/semantics.md section 5) and what Storm integrates over the
  sojourn; 0 in vanishing and dead markings (they take no time or earn nothing).
- per instantaneous edge (an edge assignment): an action transition's reward; a random
  switch's expected reward over its enabled outcomes.

Properties (``filter(values, ..., initial)``): ``average_max`` / ``average_min`` (long-run
reward per unit of time, JANI ``Smax``/``Smin`` of ``reward`` accumulated over steps and
time: ``gspnr solve --objective average``), ``total_max`` / ``total_min`` (expected total
reward, ``Emax``/``Emin`` without a goal: ``--objective total``; only meaningful where our
``total`` is defined, i.e. when no end component earns reward), and, when some reachable
marking is dead, ``time_to_dead_min`` / ``time_to_dead_max`` (expected time until a dead
marking); with a target (``until``, ``gspnr export --until PRED``): ``reach_max`` / ``reach_min``
(``Pmax/Pmin`` of ``F goal``: ``--objective probability``), ``time_to_goal_min`` / ``_max``
(``--objective time``) and ``reward_to_goal_min`` / ``_max`` (``--objective total --until``),
the predicate written out over the place variables; with a time bound too (``within``):
``reach_within_max`` / ``_min`` (``Pmax/Pmin`` of ``true U[0,T] goal``: ``--objective probability
--within T``). Discounted values (discount per uniformized MDP step) have no JANI counterpart.

State counts: Storm's automaton has exactly our reachable markings (tangible, vanishing and
dead) as states: the guards already apply the priorities and maximal progress, so Storm
explores no timed firing from a vanishing marking (its own GSPN translation does, which is
why ``../shared/data/README.md`` reports larger state counts for it).
"""

from __future__ import annotations

import json
import math
import re
from typing import Any, Iterable

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, TIMED, Net

__all__ = ["to_jani", "dumps", "variable_names", "goal_expression", "PROPERTIES", "GOAL_PROPERTIES",
           "WITHIN_PROPERTIES", "REWARD",
           "LOCATION"]

REWARD = "reward"
DEAD = "dead"
LOCATION = "l"
AUTOMATON = "gspnr"
PROPERTIES = ("average_max", "average_min", "total_max", "total_min", "time_to_dead_min", "time_to_dead_max")
GOAL_PROPERTIES = ("reach_max", "reach_min", "time_to_goal_min", "time_to_goal_max", "reward_to_goal_min",
                   "reward_to_goal_max")
WITHIN_PROPERTIES = ("reach_within_max", "reach_within_min")
"""With a target and a time bound (``within``): the probability of reaching it within the bound."""
"""With a target (``until``): probability of reaching it, expected time and reward until it."""

Expr = Any  # a JANI expression: a number, a bool, a variable name or {"op": ...}


# --- expressions --------------------------------------------------------------------------------

def _op(op: str, left: Expr, right: Expr) -> Expr:
    return {"op": op, "left": left, "right": right}


def _fold(op: str, items: list[Expr], empty: Expr) -> Expr:
    """``items`` joined by a binary associative ``op`` as a balanced tree (shallow for parsers)."""
    if not items:
        return empty
    while len(items) > 1:
        items = [_op(op, items[i], items[i + 1]) if i + 1 < len(items) else items[i]
                 for i in range(0, len(items), 2)]
    return items[0]


def _and(items: list[Expr]) -> Expr:
    items = [e for e in items if e is not True]
    if any(e is False for e in items):
        return False
    return _fold("∧", items, True)


def _or(items: list[Expr]) -> Expr:
    items = [e for e in items if e is not False]
    if any(e is True for e in items):
        return True
    return _fold("∨", items, False)


def _not(e: Expr) -> Expr:
    if isinstance(e, bool):
        return not e
    return {"op": "¬", "exp": e}


def _ite(cond: Expr, then: Expr, other: Expr) -> Expr:
    if cond is True:
        return then
    if cond is False:
        return other
    return {"op": "ite", "if": cond, "then": then, "else": other}


def _sum(items: list[Expr]) -> Expr:
    return _fold("+", items, 0)


def _num(x: float) -> int | float:
    """A number as JANI JSON: integers as integers, other values by their exact repr."""
    x = float(x)
    return int(x) if x.is_integer() and abs(x) < 2**53 else x


def _times(a: Expr, b: Expr) -> Expr:
    if a == 1:
        return b
    if b == 1:
        return a
    return _op("*", a, b)


def variable_names(net: Net) -> dict[str, str]:
    """Place -> JANI variable name: ``p_`` + the name with every non-identifier character
    replaced by ``_`` (a numeric suffix tells apart names that would collide)."""
    out: dict[str, str] = {}
    taken = {REWARD, DEAD}
    for p in net.places:
        base = "p_" + re.sub(r"[^A-Za-z0-9_]", "_", p)
        name, k = base, 1
        while name in taken:
            k += 1
            name = f"{base}_{k}"
        taken.add(name)
        out[p] = name
    return out


class _Encoder:
    def __init__(self, net: Net, var: dict[str, str]):
        self.net = net
        self.var = var
        T = net.n_transitions
        pre, post, inh = net.pre.tocsr(), net.post.tocsr(), net.inhibit.tocsr()
        self.inputs = [list(zip(pre.indices[pre.indptr[t]:pre.indptr[t + 1]].tolist(),
                                pre.data[pre.indptr[t]:pre.indptr[t + 1]].tolist())) for t in range(T)]
        self.inhibitors = [list(zip(inh.indices[inh.indptr[t]:inh.indptr[t + 1]].tolist(),
                                    inh.data[inh.indptr[t]:inh.indptr[t + 1]].tolist())) for t in range(T)]
        inc = (post - pre).tocsr()
        inc.eliminate_zeros()
        self.delta = [list(zip(inc.indices[inc.indptr[t]:inc.indptr[t + 1]].tolist(),
                               inc.data[inc.indptr[t]:inc.indptr[t + 1]].tolist())) for t in range(T)]
        self.en = [self._enabled(t) for t in range(T)]
        kind = net.kind.tolist()
        self.kind = kind
        self.immediate = [t for t in range(T) if kind[t] != TIMED]
        self.timed = [t for t in range(T) if kind[t] == TIMED]
        self.priority = net.priority.tolist()
        self.levels = sorted({self.priority[t] for t in self.immediate})
        self.vanishing = _or([self.en[t] for t in self.immediate])
        self.some_timed = _or([self.en[t] for t in self.timed])
        self.tangible = _and([_not(self.vanishing), self.some_timed])
        self.dead = _and([_not(self.vanishing), _not(self.some_timed)])

    def place(self, p: int) -> str:
        return self.var[self.net.places[p]]

    def _enabled(self, t: int) -> Expr:
        conds = [_op("≥", self.place(p), int(w)) for p, w in self.inputs[t]]
        conds += [_op("<", self.place(p), int(w)) for p, w in self.inhibitors[t]]
        return _and(conds)

    def higher(self, k: int) -> Expr:
        """Some immediate transition of priority > k is enabled."""
        return _or([self.en[t] for t in self.immediate if self.priority[t] > k])

    def assignments(self, t: int, guard: Expr = True) -> list[dict]:
        out = []
        for p, d in self.delta[t]:
            v = self.place(p)
            new = _op("+", v, int(d)) if d > 0 else _op("-", v, int(-d))
            out.append({"ref": v, "value": _ite(guard, new, v)})
        return out

    def degree(self, t: int) -> Expr:
        if not self.inputs[t]:
            return 1
        parts = [self.place(p) if w == 1 else {"op": "floor", "exp": _op("/", self.place(p), int(w))}
                 for p, w in self.inputs[t]]
        return _fold("min", parts, 1)

    def effective_rate(self, t: int) -> Expr:
        rate = _num(self.net.rate[t])
        servers = int(self.net.servers[t])
        if servers == 1 or not self.inputs[t]:
            return rate
        deg = self.degree(t)
        busy = deg if servers == INFINITE else _op("min", deg, servers)
        return _times(rate, busy)


def to_jani(net: Net, bounds: Iterable[int] | None = None, *, dead_reachable: bool | None = None,
            max_states: int | None = None, until: str | None = None, within: float | None = None) -> dict[str, Any]:
    """The JANI model (a dict, ready for :func:`json.dumps`) of ``net`` (module doc).

    ``bounds``: the largest token count of each place (default: explored); ``dead_reachable``:
    whether a dead marking is reachable (adds the time-to-dead properties; default: explored);
    ``until``: a marking predicate (docs/rules.md), the target of the goal properties
    (:data:`GOAL_PROPERTIES`: ``gspnr solve --until``); ``within`` (with ``until``): also
    :data:`WITHIN_PROPERTIES`, the probability of reaching it within that many time units.
    """
    if bounds is None or dead_reachable is None:
        from gspnr_cli.planning.reachability import DEAD as DEAD_KIND
        from gspnr_cli.planning.reachability import DEFAULT_MAX_STATES, explore

        # bounds only: a timeless trap is no reason to refuse the export (Storm sees it too)
        ss = explore(net, max_states=max_states or DEFAULT_MAX_STATES, check_traps=False)
        if bounds is None:
            bounds = ss.markings.max(axis=0).tolist() if ss.n_states else [0] * net.n_places
        if dead_reachable is None:
            dead_reachable = bool((ss.kind == DEAD_KIND).any())
    bounds = [int(b) for b in bounds]
    if len(bounds) != net.n_places:
        raise ValueError("one bound per place")
    var = variable_names(net)
    enc = _Encoder(net, var)
    edges: list[dict] = []
    actions: list[str] = []
    tr_reward = net.transition_reward.tolist()
    weight = net.weight.tolist()

    for t in enc.immediate:
        if enc.kind[t] != ACTION:
            continue
        name = net.transitions[t]
        guard = _and([enc.en[t], _not(enc.higher(enc.priority[t]))])
        edge: dict[str, Any] = {"location": LOCATION, "action": name, "guard": {"exp": guard},
                                "destinations": [{"location": LOCATION, "assignments": enc.assignments(t)}],
                                "comment": f"action {name}"}
        if tr_reward[t] != 0:
            edge["assignments"] = [{"ref": REWARD, "value": _num(tr_reward[t])}]
        actions.append(name)
        edges.append(edge)

    for k in enc.levels:
        members = [t for t in enc.immediate if enc.kind[t] == RANDOM and enc.priority[t] == k]
        if not members:
            continue
        guard = _and([_or([enc.en[t] for t in members]), _not(enc.higher(k))])
        w = {t: _ite(enc.en[t], _num(weight[t]), 0) for t in members}
        total = _sum(list(w.values()))
        dests = []
        for t in members:
            prob = 1 if len(members) == 1 else _op("/", w[t], total)  # a lone member: enabled with the switch
            dests.append({"location": LOCATION, "probability": {"exp": prob},
                          "assignments": enc.assignments(t, True if len(members) == 1 else enc.en[t]),
                          "comment": net.transitions[t]})
        edge = {"location": LOCATION, "guard": {"exp": guard}, "destinations": dests,
                "comment": f"random switch of priority {k}: " + ", ".join(net.transitions[t] for t in members)}
        rewarded = [t for t in members if tr_reward[t] != 0]
        if rewarded:
            expected = _op("/", _sum([_ite(enc.en[t], _num(weight[t] * tr_reward[t]), 0) for t in rewarded]), total) \
                if len(members) > 1 else _num(tr_reward[rewarded[0]])
            edge["assignments"] = [{"ref": REWARD, "value": expected}]
        edges.append(edge)

    if enc.timed:
        # ONE Markovian edge for all timed transitions: Storm (stormpy 2.0) does not add up the
        # rates of two Markovian edges that lead to the same marking (it keeps one of them)
        rates = {t: _ite(enc.en[t], enc.effective_rate(t), 0) for t in enc.timed}
        total = _sum(list(rates.values()))
        dests = []
        for t in enc.timed:
            single = len(enc.timed) == 1
            dests.append({"location": LOCATION, "probability": {"exp": 1 if single else _op("/", rates[t], total)},
                          "assignments": enc.assignments(t, True if single else enc.en[t]),
                          "comment": f"timed {net.transitions[t]}"})
        edges.append({"location": LOCATION, "guard": {"exp": enc.tangible}, "rate": {"exp": total},
                      "destinations": dests, "comment": "the race of the enabled timed transitions "
                                                       "(tangible markings)"})
    if enc.dead is not False:
        edges.append({"location": LOCATION, "guard": {"exp": enc.dead}, "rate": {"exp": 1},
                      "destinations": [{"location": LOCATION, "assignments": []}],
                      "comment": "dead marking: absorbing, time goes on"})

    # state reward: in tangible markings, place rewards + expected transition rewards per time unit
    terms: list[Expr] = []
    pr, prt = net.place_reward.tolist(), net.place_reward_per_token.tolist()
    for i in range(net.n_places):
        v = var[net.places[i]]
        if pr[i] != 0:
            terms.append(_ite(_op("≥", v, 1), _num(pr[i]), 0))
        if prt[i] != 0:
            terms.append(_times(_num(prt[i]), v))
    for t in enc.timed:
        if tr_reward[t] != 0:
            terms.append(_ite(enc.en[t], _times(_num(tr_reward[t]), enc.effective_rate(t)), 0))
    state_reward = _ite(enc.tangible, _sum(terms), 0) if terms else 0

    variables: list[dict] = [
        {"name": REWARD, "type": "real", "transient": True, "initial-value": 0.0,
         "comment": "gspnr rewards: per unit of time in tangible markings, per firing on edges"},
        {"name": DEAD, "type": "bool", "transient": True, "initial-value": False,
         "comment": "a dead marking (nothing enabled)"},
    ]
    initial = net.initial.tolist()
    for i, p in enumerate(net.places):
        variables.append({"name": var[p], "type": {"kind": "bounded", "base": "int", "lower-bound": 0,
                                                   "upper-bound": max(bounds[i], int(initial[i]))},
                          "initial-value": int(initial[i]), "comment": f"tokens in place '{p}'"})
    location = {"name": LOCATION, "transient-values": [
        {"ref": REWARD, "value": state_reward},
        {"ref": DEAD, "value": enc.dead},
    ]}
    properties = _properties(dead_reachable)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate

        goal = goal_expression(parse_predicate(until, net.places, "until"), [var[p] for p in net.places])
        properties += _goal_properties(goal) + (_within_properties(goal, within) if within is not None else [])
    elif within is not None:
        raise GspnrError("within (a time bound) needs a target (until)")
    return {
        "jani-version": 1,
        "name": net.name or "gspnr",
        "type": "ma",
        "features": ["derived-operators"],
        "metadata": {"description": f"gspnr net {net.name!r} ({net.net_id}): places are bounded "
                                    f"integer variables p_<name>, see each variable's comment"},
        "actions": [{"name": a} for a in actions],
        "constants": [],
        "variables": variables,
        "properties": properties,
        "automata": [{"name": AUTOMATON, "locations": [location], "initial-locations": [LOCATION],
                      "variables": [], "edges": edges}],
        "system": {"elements": [{"automaton": AUTOMATON}],
                   "syncs": [{"result": a, "synchronise": [a]} for a in actions]},
    }


def _filtered(name: str, values: dict) -> dict:
    return {"name": name, "expression": {"op": "filter", "fun": "values", "states": {"op": "initial"},
                                         "values": values}}


def _properties(dead_reachable: bool) -> list[dict]:
    both = ["steps", "time"]
    out = [
        _filtered("average_max", {"op": "Smax", "exp": REWARD, "accumulate": both}),
        _filtered("average_min", {"op": "Smin", "exp": REWARD, "accumulate": both}),
        _filtered("total_max", {"op": "Emax", "exp": REWARD, "accumulate": both}),
        _filtered("total_min", {"op": "Emin", "exp": REWARD, "accumulate": both}),
    ]
    if dead_reachable:
        out += [
            _filtered("time_to_dead_min", {"op": "Emin", "exp": 1, "accumulate": ["time"], "reach": DEAD}),
            _filtered("time_to_dead_max", {"op": "Emax", "exp": 1, "accumulate": ["time"], "reach": DEAD}),
        ]
    return out


def _goal_properties(goal: Expr) -> list[dict]:
    """``gspnr solve --until``'s objectives: the probability of reaching ``goal`` (``Pmax/Pmin``
    of ``F goal``), the expected time until it (``Emin/Emax`` of 1 accumulated over time, reach
    ``goal``) and the expected reward until it (``reward`` over steps and time)."""
    out = []
    for d in ("max", "min"):
        out.append(_filtered(f"reach_{d}", {"op": f"P{d}", "exp": {"op": "F", "exp": goal}}))
    for d in ("min", "max"):
        out.append(_filtered(f"time_to_goal_{d}", {"op": f"E{d}", "exp": 1, "accumulate": ["time"], "reach": goal}))
    for d in ("min", "max"):
        out.append(_filtered(f"reward_to_goal_{d}", {"op": f"E{d}", "exp": REWARD, "accumulate": ["steps", "time"],
                                                     "reach": goal}))
    return out


def _within_properties(goal: Expr, within: float) -> list[dict]:
    """``solve --objective probability --until PRED --within T``: ``Pmax``/``Pmin`` of ``true U[0, T]
    goal`` (Storm: ``Pmax=? [F<=T goal]`` on the Markov automaton, a time bound in model time)."""
    from gspnr_cli.planning.bounded import check_within

    bound = {"upper": _num(check_within(within, "within"))}
    return [_filtered(f"reach_within_{d}", {"op": f"P{d}", "exp": {"op": "U", "left": True, "right": goal,
                                                                   "time-bounds": bound}})
            for d in ("max", "min")]


def goal_expression(predicate, variables: list[str]) -> Expr:
    """A marking predicate (:class:`~gspnr_cli.model.predicates.Predicate`) as a JANI boolean
    expression over the place variables ``variables`` (one per place, in place order)."""
    from gspnr_cli.model.predicates import _All, _Any, _Cmp, _Not, _Sum

    ops = {"<": "<", "<=": "≤", "==": "=", "!=": "≠", ">=": "≥", ">": ">"}

    def total(node: _Sum) -> Expr:
        items: list[Expr] = [variables[c] for c in node.columns]
        if node.constant or not items:
            items.append(int(node.constant))
        return _sum(items)

    def visit(node: Any) -> Expr:
        if isinstance(node, _Cmp):
            return _op(ops[node.op], total(node.left), total(node.right))
        if isinstance(node, _Not):
            return _not(visit(node.arg))
        if isinstance(node, _All):
            return _and([visit(a) for a in node.args])
        if isinstance(node, _Any):
            return _or([visit(a) for a in node.args])
        raise TypeError(f"not a predicate node: {node!r}")  # pragma: no cover
    return visit(predicate._root)


def dumps(model: dict[str, Any]) -> str:
    """The JANI model as JSON text (deterministic: same net, same bytes)."""
    def check(x: Any) -> None:
        if isinstance(x, float) and not math.isfinite(x):
            raise GspnrError("the net has a non-finite number, which JANI cannot hold")
    _walk(model, check)
    return json.dumps(model, indent=1, ensure_ascii=False) + "\n"


def _walk(x: Any, fn) -> None:
    stack = [x]
    while stack:
        y = stack.pop()
        if isinstance(y, dict):
            stack.extend(y.values())
        elif isinstance(y, list):
            stack.extend(y)
        else:
            fn(y)


def export_jani(net: Net, max_states: int | None = None, until: str | None = None,
                within: float | None = None) -> str:
    """``net`` as JANI text (explores the net for the variable bounds); with ``until``, the goal
    properties of that target too (and with ``within``, the time-bounded ones)."""
    return dumps(to_jani(net, max_states=max_states, until=until, within=within))


__all__ += ["export_jani"]
