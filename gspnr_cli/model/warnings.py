"""Reward warnings: rewards a net can never pay, and nets without any reward.

A place reward accrues only while time passes with the place marked: in a tangible marking
(or, with ``allow_wait``, in a vanishing one where the team chose to wait). A transition
reward is paid only when the transition fires. A reward that can never be paid is not an
error (the net is valid), but it usually means a modelling mistake: a sweep over its value
gives the same result in every cell.

Two ways to decide it:

- :func:`reward_warnings` decides from the net's structure alone (``validate``, ``info``):

  * a place is *never marked* and a transition *never fires* when no firing sequence, even
    ignoring token counts and inhibitor arcs, can mark or enable them (the least fixpoint of
    "a transition may fire when each of its input places may be marked; its output places
    may then be marked", an over-approximation of reachability: what it rules out is
    exact);
  * a place is *left in zero time* when an immediate transition takes it as its only input
    (weight 1, no inhibitor arc): whenever the place is marked that transition is enabled,
    the marking is vanishing, and time never passes there (except, with ``allow_wait``,
    when an action and a timed transition are both enabled).

- :func:`state_space_warnings` decides exactly from the reachable markings ``solve`` computed
  (``marked_while_time_passes[P]``, ``fired[T]``).

Rewards are judged by group: a group warns when none of its members can ever pay, so a broad
pattern such as ``*Low*`` whose members include a few zero-time places stays silent. The groups
are the net's reward entries when its provenance lists them (``provenance["rewards"]``: one
``{target, pattern, value, per_token, members}`` per entry of the mission's ``rewards:``, the
names it matched), else as ``info`` lists them (same target kind, value and ``per_token``), so
that two entries of the same value are then judged together.

A warning is a ``str``; one that names a parameter (``allow_wait``) is a
:class:`~gspnr_cli.errors.ParameterText`, which the command line prints with its options
(``--allow-wait``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.errors import ParameterText, literal
from gspnr_cli.model.net import ACTION, TIMED, Net

SHOW = 3  # names listed per warning


def _some(names: list[str], n: int = SHOW) -> str:
    shown = ", ".join(f"'{x}'" for x in names[:n])
    return shown + (f", … (+{len(names) - n} more)" if len(names) > n + 1 else
                    (f", '{names[n]}'" if len(names) == n + 1 else ""))


def possible(net: Net) -> tuple[np.ndarray, np.ndarray]:
    """``(may_mark[P], may_fire[T])``: the structural over-approximation of the places some
    reachable marking marks and the transitions some reachable marking enables (counts and
    inhibitor arcs ignored). ``False`` entries are exact: never marked, never fires."""
    may_mark = np.asarray(net.initial > 0).copy()
    if not net.n_transitions:
        return may_mark, np.zeros(0, dtype=bool)
    pre = (net.pre > 0).astype(np.int64).tocsr()
    post = (net.post > 0).astype(np.int64).tocsr()
    n_in = np.asarray(pre.sum(axis=1)).ravel()
    may_fire = np.zeros(net.n_transitions, dtype=bool)
    while True:  # at most P rounds: each round marks at least one more place, or stops
        ready = np.asarray(pre @ may_mark.astype(np.int64)).ravel() == n_in
        new_mark = may_mark | (np.asarray(post.T @ ready.astype(np.int64)).ravel() > 0)
        if (ready == may_fire).all() and (new_mark == may_mark).all():
            return may_mark, may_fire
        may_fire, may_mark = ready, new_mark


def zero_time_exits(net: Net) -> np.ndarray:
    """Per place, an immediate transition enabled whenever the place is marked (its only
    input place, weight 1, no inhibitor arc), else -1: the place is left in zero time."""
    out = np.full(net.n_places, -1, dtype=np.int64)
    if not net.n_transitions:
        return out
    pre = net.pre.tocsr()
    n_in = np.diff(pre.indptr)
    n_inhibit = np.diff(net.inhibit.tocsr().indptr)
    single = np.flatnonzero((net.kind != TIMED) & (n_in == 1) & (n_inhibit == 0))
    single = single[pre.data[pre.indptr[single]] == 1]
    places = pre.indices[pre.indptr[single]]
    # prefer an action (its wording: "an action is always enabled there"), then the first by name
    order = np.lexsort((single, net.kind[single] != ACTION))[::-1]
    out[places[order]] = single[order]
    return out


def _entry_groups(net: Net, entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One group per reward entry of ``provenance["rewards"]`` (members by name; names the net
    lacks and entries of value 0 left out)."""
    index = {"place": net.place_index, "transition": {n: j for j, n in enumerate(net.transitions)}}
    out = []
    for e in entries:
        target = "place" if e.get("target") == "place" else "transition"
        members = [index[target][n] for n in e.get("members") or () if n in index[target]]
        if members and float(e.get("value") or 0.0):
            out.append({"target": target, "value": float(e["value"]),
                        "per_token": bool(e.get("per_token")) if target == "place" else None, "members": members})
    return out


def _groups(net: Net) -> list[dict[str, Any]]:
    """Reward groups (target, value, per_token) with member indices: the net's reward entries
    (see the module docstring), else by value in ``info``'s order."""
    entries = (net.provenance or {}).get("rewards")
    if entries:
        return _entry_groups(net, entries)
    groups: dict[tuple, dict[str, Any]] = {}
    for target, arr, per_token in (("place", net.place_reward, False), ("place", net.place_reward_per_token, True),
                                   ("transition", net.transition_reward, None)):
        for i in np.flatnonzero(arr).tolist():
            key = (target, float(arr[i]), per_token)
            groups.setdefault(key, {"target": target, "value": float(arr[i]), "per_token": per_token,
                                    "members": []})["members"].append(i)
    return list(groups.values())


def _what(g: dict[str, Any]) -> str:
    if g["target"] == "transition":
        return f"reward {g['value']:g} per firing"
    return f"reward {g['value']:g} per time unit" + (" per token" if g["per_token"] else " while marked")


def _names(net: Net, g: dict[str, Any], members: list[int]) -> list[str]:
    return [(net.places if g["target"] == "place" else net.transitions)[i] for i in members]


def _lead(net: Net, g: dict[str, Any]) -> str:
    names = _names(net, g, g["members"])
    if g["target"] == "place":
        return f"place {_what(g)} on {_some(names)} never accrues"
    return f"transition {_what(g)} on {_some(names)} is never paid"


def _place_reason(net: Net, g: dict[str, Any], unmarked: np.ndarray, exits: np.ndarray | None,
                  never: str, allow_wait: bool) -> ParameterText:
    """Why no member of a place group accrues: never marked, and/or left in zero time (naming
    the parameter ``allow_wait`` when waiting would let time pass)."""
    m = np.asarray(g["members"])
    one = len(m) == 1
    parts, parameters = [], []
    if unmarked[m].any():
        parts.append(literal(never + (" it" if one else " " + ("them" if unmarked[m].all() else
                                                             _some(_names(net, g, m[unmarked[m]].tolist()), 2)))))
    left = m[~unmarked[m]]
    if len(left):
        it = "it" if len(left) == 1 else "them"
        text = literal(f"robots leave {it} in zero time")
        notes = []
        if exits is not None:
            t = int(exits[left[0]])
            kind = "an action" if net.kind[t] == ACTION else "an immediate transition"
            eg = f"'{net.transitions[t]}'" if len(set(exits[left].tolist())) == 1 else f"e.g. '{net.transitions[t]}'"
            notes.append(literal(f"{kind}, {eg}, is enabled whenever {'it is' if len(left) == 1 else 'one is'} marked"))
        else:
            notes.append(literal(f"every reachable marking that marks {it} is vanishing"))
        if not allow_wait and (exits is None or (net.kind[exits[left]] == ACTION).all()):
            notes.append("time passes there only with {}, where an action and a timed transition are both enabled")
            parameters.append("allow_wait")
        text += f" ({'; '.join(notes)})" if notes else ""
        parts.append(text)
    return ParameterText("; ".join(parts), *parameters)


def no_reward_warning(net: Net) -> list[str]:
    """The warning for a net without any reward (empty when it has some)."""
    if net.place_reward.any() or net.place_reward_per_token.any() or net.transition_reward.any():
        return []
    return ["the net has no rewards: every policy is worth 0 (give rewards: place rewards per time unit, "
            "transition rewards per firing)"]


def _warn(net: Net, place_ok: np.ndarray, unmarked: np.ndarray, fired: np.ndarray, exits: np.ndarray | None,
          never: str, never_t: str, allow_wait: bool) -> list[str]:
    out: list[str] = []
    for g in _groups(net):
        if g["target"] == "place":
            if not place_ok[g["members"]].any():
                reason = _place_reason(net, g, unmarked, exits, never, allow_wait)
                out.append(ParameterText(literal(f"{_lead(net, g)}: ") + reason.template, *reason.parameters))
        elif not fired[g["members"]].any():
            out.append(f"{_lead(net, g)}: {never_t}")
    return out + no_reward_warning(net)


def reward_warnings(net: Net) -> list[str]:
    """Structural reward warnings (see the module docstring), then the no-reward warning."""
    may_mark, may_fire = possible(net)
    exits = zero_time_exits(net)
    return _warn(net, may_mark & (exits < 0), ~may_mark, may_fire, exits, "no firing sequence can mark",
                 "no firing sequence can enable it", allow_wait=False)


def state_space_warnings(net: Net, markings: np.ndarray, time_passes: np.ndarray, fired_transitions: np.ndarray,
                         allow_wait: bool) -> list[str]:
    """Exact reward warnings from the reachable markings ``markings[N, P]``: ``time_passes[N]``
    says in which of them time passes (tangible, or a vanishing one the team may wait in),
    ``fired_transitions`` the transition of every firing between them (repeats allowed)."""
    marked = markings.max(axis=0, initial=0) > 0
    marked_tp = markings[np.asarray(time_passes, bool)].max(axis=0, initial=0) > 0
    fired = np.bincount(np.asarray(fired_transitions).astype(np.int64, copy=False),
                        minlength=net.n_transitions)[:net.n_transitions] > 0
    return _warn(net, marked_tp, ~marked, fired, None, "no reachable marking marks",
                 "no reachable marking enables it", allow_wait)


__all__ = ["possible", "zero_time_exits", "reward_warnings", "state_space_warnings", "no_reward_warning"]
