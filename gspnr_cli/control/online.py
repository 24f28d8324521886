"""Controllers that decide from the marking alone, one decision at a time (no state space).

A :class:`gspnr_cli.control.controllers.Controller` is a table over an enumerated MDP; a net too
large to enumerate has none. An :class:`OnlineController` is asked at each decision instead:
``decide(marking, codes, rng)`` gets the marking and its choice codes
(:func:`gspnr_cli.planning.net_step.choices`: the enabled action transitions of the top priority by
index, then ``SWITCH``, then ``WAIT``, the MDP's order) and returns one of the codes, or ``None``
when it has no decision there (a rules file whose fallback is ``error``).

The decision rules are those of the table controllers on the same marking:

- ``random``: each choice with equal probability (the wait action and the switch count as one);
- ``first``: the first choice;
- a rules file: the first rule whose ``when`` holds and one of whose patterns matches a choice;
  among the choices that pattern matches, one with equal probability; no rule: the fallback
  (``random``, ``first``, or no decision for ``error``), as
  :func:`gspnr_cli.control.rules.controller_from_rules` decides on the MDP;
- a planner file: :meth:`gspnr_cli.control.planner.Planner.decide` (keyed by the marking, so the
  same decision as on the enumerated MDP), its base where it defers.

A marking with one choice takes it, whatever the controller. The executor runs these on nets
too large to enumerate and for planner files (``docs/execution.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.model.net import Net

__all__ = ["OnlineController", "online_controller"]


class OnlineController:
    """A decision rule asked marking by marking (see the module docstring)."""

    def __init__(self, name: str, kind: str, net: Net, rules: Any = None, planner: Any = None,
                 fallback: str = "random", allow_wait: bool = False):
        self.name, self.kind, self.net, self.allow_wait = name, kind, net, allow_wait
        self.rules, self.planner, self.fallback = rules, planner, fallback
        self._luts: dict[str, np.ndarray] = {}
        self.base: OnlineController | None = None
        if planner is not None:
            spec = planner.spec
            self.base = OnlineController(name, spec.base_kind, net, rules=spec.base_rules,
                                         fallback=_rules_fallback(spec.base_rules) if spec.base_rules else "random")

    def decide(self, marking: np.ndarray, codes: list[int], rng: np.random.Generator) -> int | None:
        """One of ``codes`` for ``marking`` (``None``: no decision); ``rng`` draws the random ones."""
        if len(codes) == 1:
            return codes[0]
        if not codes:
            return None
        if self.kind == "planner":
            from gspnr_cli.planning.net_step import DEFER

            code = self.planner.decide(marking)
            if code != DEFER and code in codes:
                return int(code)
            return self.base.decide(marking, codes, rng)  # type: ignore[union-attr]
        if self.kind == "first":
            return codes[0]
        if self.kind == "rules":
            hits = self._rule_hits(marking, codes)
            if hits is not None:
                return hits[0] if len(hits) == 1 else hits[int(rng.integers(len(hits)))]
            if self.fallback == "error":
                return None
            if self.fallback == "first":
                return codes[0]
        return codes[int(rng.integers(len(codes)))]

    def _rule_hits(self, marking: np.ndarray, codes: list[int]) -> list[int] | None:
        """The choices the first applicable rule's first matching pattern picks (None: no rule)."""
        from gspnr_cli.control.rules import _LOWEST_CODE, _lookup

        for rule in self.rules.rules:
            if rule.when is not None and not bool(rule.when.holds(marking)):
                continue
            for pat in rule.prefer:
                lut = self._luts.get(pat)
                if lut is None:
                    lut = self._luts[pat] = _lookup(pat, self.net)
                hits = [c for c in codes if lut[c - _LOWEST_CODE]]
                if hits:
                    return hits
        return None


def _rules_fallback(rules: Any) -> str:
    from gspnr_cli.control.rules import fallback_mode

    return fallback_mode(rules)


def online_controller(subject: Any, net: Net) -> OnlineController:
    """The online controller of a :class:`gspnr_cli.control.net_policy.NetSubject`."""
    if subject.kind == "planner":
        from gspnr_cli.control.planner import Planner

        return OnlineController(subject.label, "planner", net, planner=Planner(subject.planner, net),
                                allow_wait=subject.allow_wait)
    if subject.kind == "rules":
        return OnlineController(subject.label, "rules", net, rules=subject.rules, fallback=subject.missing_mode,
                                allow_wait=subject.allow_wait)
    if subject.kind in ("random", "first"):
        return OnlineController(subject.label, subject.kind, net, allow_wait=subject.allow_wait)
    raise ValueError(f"no online controller for a {subject.kind} policy")
