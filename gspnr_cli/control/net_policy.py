"""Controllers that need no state space, as the net-level kernel runs them.

``random``, ``first`` and rules files (``docs/rules.md``) decide from the marking alone, so they
also run on nets too large to enumerate: :func:`policy_for` turns them (and a ``--until``
predicate) into :class:`gspnr_cli.planning.net_step.PolicyTables`, with exactly the semantics of
:mod:`gspnr_cli.control.controllers` and :func:`gspnr_cli.control.rules.controller_from_rules`
(tested against them): uniform over a state's choices, its first choice, or the first rule that
applies (its condition holds and one of its patterns matches a choice) picking uniformly among
the choices of its first matching pattern; a state no rule decides is *missing* and the fallback
decides. :func:`gspnr_cli.control.specs.load_net_subjects` resolves ``--policy`` specs to
:class:`NetSubject` s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.model.net import Net
from gspnr_cli.model.predicates import Predicate
from gspnr_cli.planning import net_step as ns

__all__ = ["NetSubject", "policy_for", "compile_predicate"]


@dataclass(eq=False)
class NetSubject:
    """One policy to simulate on the net itself (no state space): its kernel tables, or the
    planner (``planner``) that decides at every decision marking."""

    label: str
    spec: str
    kind: str  # 'random' | 'first' | 'rules' | 'planner'
    allow_wait: bool
    rules: Any = None
    planner: Any = None
    missing_mode: str = "random"
    extra: dict[str, Any] = field(default_factory=dict)
    missing_states: int | None = None  # unknown without a state space


def compile_predicate(pred: Predicate) -> tuple[list[int], list[tuple]]:
    """A predicate as a postfix program over linear atoms (see :func:`net_step.policy_tables`)."""
    from gspnr_cli.model import predicates as pm

    ops: list[int] = []
    atoms: list[tuple] = []

    def visit(node: object) -> None:
        if isinstance(node, pm._Cmp):
            coef: dict[int, int] = {}
            for p in node.left.columns:
                coef[p] = coef.get(p, 0) + 1
            for p in node.right.columns:
                coef[p] = coef.get(p, 0) - 1
            places = sorted(p for p, c in coef.items() if c)
            atoms.append((places, [coef[p] for p in places], node.left.constant - node.right.constant,
                          ns.CMP_CODES[node.op]))
            ops.extend([ns.OP_ATOM, len(atoms) - 1])
        elif isinstance(node, pm._Not):
            visit(node.arg)
            ops.append(ns.OP_NOT)
        elif isinstance(node, (pm._All, pm._Any)):
            visit(node.args[0])
            for a in node.args[1:]:
                visit(a)
                ops.append(ns.OP_AND if isinstance(node, pm._All) else ns.OP_OR)
        elif isinstance(node, pm._Sum):  # a sum as a condition: sum >= 1
            visit(pm._Cmp(node, ">=", pm._Sum((), 1)))
        else:  # pragma: no cover - the parser makes no other node
            raise TypeError(f"unknown predicate node {node!r}")

    visit(pred._root)
    return ops, atoms


def policy_for(kind: str, net: Net, rules: Any = None, on_missing: str | None = None,
               until: Predicate | None = None) -> ns.PolicyTables:
    """The kernel tables of a ``random``, ``first`` or ``rules`` controller, with the ``--until``
    target (a planner runs its base's tables with ``external`` set)."""
    target = compile_predicate(until) if until is not None else None
    T = net.n_transitions
    if kind == "random":
        return ns.policy_tables(ns.RANDOM_MODE, T, target=target)
    if kind == "first":
        return ns.policy_tables(ns.FIRST_MODE, T, target=target)
    if kind != "rules":
        raise ParameterError(literal(f"a {kind} policy needs the state space ") + "(use {} table)", "engine")
    from gspnr_cli.control.rules import _lookup, fallback_mode

    if rules.net_id and rules.net_id != net.net_id:
        raise GspnrError(f"{rules.source or rules.name}: the rules were checked against net {rules.net_id}, "
                         f"not this net ({net.net_id})")
    mode = fallback_mode(rules, on_missing)
    programs = [compile_predicate(r.when) if r.when is not None else ([], []) for r in rules.rules]
    patterns = [[_lookup(p, net) for p in r.prefer] for r in rules.rules]
    return ns.policy_tables(ns.RULES_MODE, T, programs, patterns, ns.FALLBACK_CODES[mode], target)
