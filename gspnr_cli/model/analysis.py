"""Structural analysis of a net: counts, robot classes, and modelling warnings.

Warnings are things a net may legitimately do but that usually mean a modelling error in a
robot team: a transition that creates or destroys robot tokens of a class (a robot appears
or vanishes), moves a token across classes, or a robot place that no transition leaves.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.model.net import ACTION, KIND_NAMES, RANDOM, RESOURCE, ROBOT, TIMED, Net


def class_balance(net: Net) -> tuple[list[str], np.ndarray]:
    """Per robot class, the change in its token count when each transition fires (C x T)."""
    classes = list(net.robot_classes)
    member = np.zeros((len(classes), net.n_places), dtype=np.int64)
    for c, idx in enumerate(net.robot_classes.values()):
        member[c, idx] = 1
    delta = np.asarray(net.incidence @ member.T).T if net.n_transitions else np.zeros((len(classes), 0), np.int64)
    return classes, delta.reshape(len(classes), net.n_transitions)


def _count(n: int) -> str:
    return f"{n} robot token{'s' if n != 1 else ''}"


def warnings(net: Net) -> list[str]:
    """Modelling warnings, in net order: per transition, then per place.

    - a transition that changes the number of robot tokens of a class: it creates or destroys
      robots, or (when one class loses what another gains) turns robots of one class into
      another;
    - a robot place that no transition consumes from: a robot that gets there is stuck.
    """
    out: list[str] = []
    classes, delta = class_balance(net)
    for t in range(net.n_transitions):
        lost = [(classes[c], -int(delta[c, t])) for c in range(len(classes)) if delta[c, t] < 0]
        gained = [(classes[c], int(delta[c, t])) for c in range(len(classes)) if delta[c, t] > 0]
        name = net.transitions[t]
        if lost and gained:
            frm = " and ".join(f"{_count(n)} of class '{c}'" for c, n in lost)
            to = " and ".join(f"{_count(n)} of class '{c}'" for c, n in gained)
            out.append(f"transition '{name}' turns {frm} into {to}: a robot cannot change class "
                       f"(classes are not conserved)")
            continue
        for c, n in gained:
            out.append(f"transition '{name}' creates {_count(n)} of class '{c}': "
                       f"class '{c}' is not conserved")
        for c, n in lost:
            out.append(f"transition '{name}' destroys {_count(n)} of class '{c}': "
                       f"class '{c}' is not conserved")
    leaves = np.asarray((net.pre > 0).sum(axis=0)).ravel() if net.n_transitions else np.zeros(net.n_places)
    for p in np.flatnonzero((leaves == 0) & (net.role == ROBOT)).tolist():
        out.append(f"robot place '{net.places[p]}' has no output transition: a robot there is stuck")
    return out


def reward_groups(rewards: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rewards (as in :func:`summary`) grouped by target kind, value and ``per_token``.

    Each group: ``{"target": "place"|"transition", "value", "per_token" (places only),
    "names": [...]}``, groups in order of their first member.
    """
    groups: dict[tuple, dict[str, Any]] = {}
    for r in rewards:
        target = "place" if "place" in r else "transition"
        key = (target, r["value"], r.get("per_token"))
        g = groups.get(key)
        if g is None:
            g = groups[key] = {"target": target, "value": r["value"], "names": []}
            if target == "place":
                g["per_token"] = r["per_token"]
        g["names"].append(r[target])
    return list(groups.values())


def summary(net: Net) -> dict[str, Any]:
    """What ``gspnr info`` reports, as plain data."""
    kinds = {name: int((net.kind == k).sum()) for k, name in enumerate(KIND_NAMES)}
    n_arcs = {"input": int(net.pre.nnz), "output": int(net.post.nnz), "inhibitor": int(net.inhibit.nnz)}
    classes = {c: {"places": len(idx), "tokens": int(net.initial[idx].sum())}
               for c, idx in net.robot_classes.items()}
    resources = {net.places[i]: int(net.initial[i]) for i in np.flatnonzero(net.role == RESOURCE).tolist()}
    rewards = []
    for i in np.flatnonzero(net.place_reward).tolist():
        rewards.append({"place": net.places[i], "value": float(net.place_reward[i]), "per_token": False})
    for i in np.flatnonzero(net.place_reward_per_token).tolist():
        rewards.append({"place": net.places[i], "value": float(net.place_reward_per_token[i]), "per_token": True})
    for j in np.flatnonzero(net.transition_reward).tolist():
        rewards.append({"transition": net.transitions[j], "value": float(net.transition_reward[j])})
    priorities = sorted({int(p) for p in net.priority[net.kind != TIMED].tolist()})
    return {
        "name": net.name,
        "net_id": net.net_id,
        "places": net.n_places,
        "robot_places": int((net.role == ROBOT).sum()),
        "resource_places": int((net.role == RESOURCE).sum()),
        "transitions": net.n_transitions,
        "transitions_by_kind": kinds,
        "arcs": n_arcs,
        "classes": classes,
        "resources": resources,
        "initial_marking": {net.places[i]: int(v) for i, v in enumerate(net.initial.tolist()) if v},
        "rewards": rewards,
        "immediate_priorities": priorities,
        "warnings": structural_warnings(net),
    }


def structural_warnings(net: Net) -> list[str]:
    """Every warning ``validate`` and ``info`` give for a net: :func:`warnings` (robot classes,
    stuck places), then the reward warnings (:func:`gspnr_cli.model.warnings.reward_warnings`)."""
    from gspnr_cli.model.warnings import reward_warnings

    return warnings(net) + reward_warnings(net)


__all__ = ["class_balance", "warnings", "structural_warnings", "reward_groups", "summary", "ACTION", "RANDOM", "TIMED"]
