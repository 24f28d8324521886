"""A policy in robot terms: what each robot class does where (``gspnr policy show --by-robot``).

A mission-composed net records, for each place a template made, the template, the name
pattern and the placeholder values (``provenance["origins"]["places"]``, see
:mod:`gspnr_cli.model.compose`): ``P1_InspectorLow`` was made from ``<from>_Inspector<battery>``
with ``from = P1, battery = Low``. A robot place is then described as its class, its node (the
value of ``node``/``from``/``to`` when only one is bound, ``on A->B`` when both are), the other
bindings (``battery Low``) and, when the place is not the class's plain location, the pattern's
fixed words (``WaitingCharge_Low``).

The view counts, over the policy's *decision states* (markings with several choices), how
often the chosen action takes a token from each robot place: ``inspector at P1, battery Low ->
InspectorGo_P1_Center_Low in 340 of 412`` means that in 412 decision markings the chosen
action moves a robot out of ``P1_InspectorLow`` and in 340 of them it is
``InspectorGo_P1_Center_Low``. A cooperative action (inputs from robots of two classes) counts
once for each robot place it takes from. Choices that move no robot (wait, random switch, an
action with resource inputs only) are counted for the team.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from gspnr_cli.model.net import ROBOT, Net
from gspnr_cli.planning.mdp import CODE_NAMES
from gspnr_cli.planning.policy import Policy

__all__ = ["RobotRow", "RobotView", "has_robots", "robot_view", "describe_place"]

_PLACEHOLDER = re.compile(r"<[^<>]+>")
_ENDS = ("from", "to", "1", "2")


@dataclass(frozen=True)
class RobotRow:
    """One (robot place, chosen action) pair and how often the policy chooses it there."""

    robot_class: str
    place: str
    situation: str  # 'inspector at P1, battery Low'
    node: str | None  # the map node, when the place has one
    edge: tuple[str, str] | None  # (from, to), when the place is on an edge
    bindings: dict[str, str]  # the other placeholder values (battery: Low)
    action: str
    markings: int  # decision markings where this action is chosen and takes from this place
    of: int  # decision markings where the chosen action takes from this place
    present: int  # decision markings where this place is marked

    def to_dict(self) -> dict[str, Any]:
        return {"class": self.robot_class, "place": self.place, "situation": self.situation,
                "node": self.node, "edge": list(self.edge) if self.edge else None, "bindings": self.bindings,
                "action": self.action, "markings": self.markings, "of": self.of, "present": self.present}


@dataclass(frozen=True)
class RobotView:
    """The robot-terms view: rows by class, node and place, then by count (most first)."""

    rows: tuple[RobotRow, ...]
    team: dict[str, int]  # choices that move no robot -> decision markings
    decision_states: int

    def to_dict(self) -> dict[str, Any]:
        return {"decision_states": self.decision_states, "rows": [r.to_dict() for r in self.rows],
                "team": dict(self.team)}


def has_robots(net: Net) -> bool:
    """Whether ``net`` was composed from a mission (its places carry template origins)."""
    origins = (net.provenance or {}).get("origins")
    return bool(isinstance(origins, dict) and origins.get("places"))


def describe_place(robot_class: str, place: str, origin: dict | None) -> tuple[str, str | None,
                                                                               tuple[str, str] | None,
                                                                               dict[str, str]]:
    """``(situation, node, edge, other bindings)`` of a robot place from its template origin.

    >>> describe_place("inspector", "P1_InspectorLow", {"pattern": "<from>_Inspector<battery>",
    ...                "bindings": {"from": "P1", "battery": "Low"}})[0]
    'inspector at P1, battery Low'
    >>> describe_place("inspector", "WaitingCharge_P1_Low", {"pattern": "WaitingCharge_<node>_Low",
    ...                "bindings": {"node": "P1"}})[0]
    'inspector at P1 (WaitingCharge_Low)'
    >>> describe_place("robot", "Stray", None)[0]
    'robot in Stray'
    """
    if not origin or not isinstance(origin.get("bindings"), dict):
        return f"{robot_class} in {place}", None, None, {}
    b = {str(k): str(v) for k, v in origin["bindings"].items()}
    ends = [b[k] for k in _ENDS if k in b]
    node = b.get("node") or (ends[0] if len(ends) == 1 else None)
    edge = (b.get("from") or b.get("1"), b.get("to") or b.get("2")) if node is None and len(ends) == 2 else None
    rest = {k: v for k, v in sorted(b.items()) if k not in ("node",) + _ENDS}
    where = f" at {node}" if node is not None else (f" on {edge[0]}->{edge[1]}" if edge else "")
    words = _PLACEHOLDER.sub("", str(origin.get("pattern", ""))).strip("_-. ")
    words = re.sub(r"[_\-.]{2,}", "_", words)
    state = f" ({words})" if words and words.lower() != robot_class.lower() else ""
    if not where and not rest:
        return f"{robot_class} in {place}", None, None, {}
    extra = "".join(f", {k} {v}" for k, v in rest.items())
    return f"{robot_class}{where}{extra}{state}", node, edge, rest


def robot_view(policy: Policy, net: Net) -> RobotView:
    """Count the policy's choices per robot place (see the module docstring); ``net`` is the
    policy's net (the caller checks ``net_id``)."""
    decisions = policy.decisions()
    act = policy.action[decisions].astype(np.int64)
    T = net.n_transitions
    chosen = np.bincount(act[act >= 0], minlength=T)  # decision markings choosing each transition
    pre = net.pre.tocoo()
    robot = np.asarray(net.role)[pre.col] == ROBOT
    t_of, p_of = pre.row[robot].astype(np.int64), pre.col[robot].astype(np.int64)
    per_place = np.bincount(p_of, weights=chosen[t_of], minlength=net.n_places).astype(np.int64)
    moved = np.zeros(T, dtype=bool)
    moved[t_of] = True
    present = (policy.markings[decisions] > 0).sum(axis=0) if len(decisions) else np.zeros(net.n_places, int)
    origins = ((net.provenance or {}).get("origins") or {}).get("places") or {}
    nodes = list(((net.provenance or {}).get("map") or {}).get("nodes") or {})
    rows = []
    for t, p in zip(t_of.tolist(), p_of.tolist()):
        if chosen[t] == 0:
            continue
        cls, place = net.place_class[p], net.places[p]
        situation, node, edge, rest = describe_place(cls, place, origins.get(place))
        rows.append(RobotRow(cls, place, situation, node, edge, rest, net.transitions[t], int(chosen[t]),
                             int(per_place[p]), int(present[p])))
    order = {n: i for i, n in enumerate(nodes)}
    rows.sort(key=lambda r: (r.robot_class, order.get(r.node or "", len(order)), r.node or "", r.situation,
                             -r.markings, r.action))
    team: dict[str, int] = {}
    codes, counts = np.unique(act[act < 0], return_counts=True)
    for c, k in zip(codes.tolist(), counts.tolist()):
        team[f"({CODE_NAMES[c]})"] = int(k)
    for t in np.flatnonzero((chosen > 0) & ~moved).tolist():
        team[net.transitions[t]] = int(chosen[t])
    return RobotView(tuple(rows), team, int(len(decisions)))
