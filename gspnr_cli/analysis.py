"""Structural analysis of a net: counts, robot classes, and modelling warnings.

Warnings are things a net may legitimately do but that usually mean a modelling error in a
robot team: a transition that creates or destroys robot tokens of a class (a robot appears
or vanishes), moves a token across classes, or a robot place that no transition leaves.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.net import ACTION, KIND_NAMES, RANDOM, RESOURCE, ROBOT, TIMED, Net


def class_balance(net: Net) -> tuple[list[str], np.ndarray]:
    """Per robot class, the change in its token count when each transition fires (C x T)."""
    classes = list(net.robot_classes)
    member = np.zeros((len(classes), net.n_places), dtype=np.int64)
    for c, idx in enumerate(net.robot_classes.values()):
        member[c, idx] = 1
    delta = np.asarray(net.incidence @ member.T).T if net.n_transitions else np.zeros((len(classes), 0), np.int64)
    return classes, delta.reshape(len(classes), net.n_transitions)


def warnings(net: Net) -> list[str]:
    out: list[str] = []
    classes, delta = class_balance(net)
    for c, cls in enumerate(classes):
        for t in np.flatnonzero(delta[c]).tolist():
            d = int(delta[c, t])
            verb = "creates" if d > 0 else "destroys"
            out.append(f"transition '{net.transitions[t]}' {verb} {abs(d)} robot token(s) of class "
                       f"'{cls}': class '{cls}' is not conserved")
    leaves = np.asarray((net.pre > 0).sum(axis=0)).ravel() if net.n_transitions else np.zeros(net.n_places)
    for p in np.flatnonzero((leaves == 0) & (net.role == ROBOT)).tolist():
        out.append(f"robot place '{net.places[p]}' has no output transition: a robot there is stuck")
    return out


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
        "warnings": warnings(net),
    }


__all__ = ["class_balance", "warnings", "summary", "ACTION", "RANDOM", "TIMED"]
