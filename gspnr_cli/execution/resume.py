"""Rebuilding an executor's state from its run log (``gspnr execute --resume``).

The log's ``fired`` events are replayed from the net's initial marking: they give the marking,
each robot's place and when it got there, the firing and decision counts and the reward (the
cumulative reward of the last firing, plus the place rewards of the marking up to the log's
last event). Goals that were in flight are not restored: the resumed executor sends new goals
to every robot that is in an activity place, so they are re-sent.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution.executor import ExecutionState
from gspnr_cli.execution.plan import ExecutionPlan
from gspnr_cli.model.net import Net
from gspnr_cli.planning.reachability import TANGIBLE, StateSpace, find_marking

__all__ = ["check_start", "state_from_events", "resumes"]


def check_start(start: dict[str, Any], net: Net, policy_sha: str | None, plan: ExecutionPlan, path: str) -> None:
    """Refuse to resume a log written for another net, policy or config."""
    if start.get("net_id") != net.net_id:
        raise GspnrError(f"the run log is for net {start.get('net_id')}, not this net ({net.net_id})", path, 1)
    pol = start.get("policy") or {}
    if pol.get("sha256") != policy_sha:
        raise GspnrError(f"the run log was written with another policy ({pol.get('spec')}, sha256 "
                         f"{str(pol.get('sha256'))[:12]}...)", path, 1)
    cfg = start.get("config") or {}
    if cfg.get("sha256") != plan.sha256:
        raise GspnrError(f"the run log was written with another execution config ({cfg.get('path')})", path, 1)
    ids = [r.get("id") for r in start.get("robots") or []]
    if ids != [r.id for r in plan.robots]:
        raise GspnrError("the run log's robots differ from the config's", path, 1)


def resumes(events: list[dict[str, Any]]) -> int:
    return sum(1 for e in events if e.get("event") == "resume")


def state_from_events(events: list[dict[str, Any]], net: Net, ss: StateSpace, plan: ExecutionPlan,
                      path: str) -> ExecutionState:
    """The executor's state at the log's last event (see the module docstring)."""
    ends = [e for e in events if e.get("event") == "end"]
    if ends and events[-1].get("event") == "end" and ends[-1].get("reason") == "dead":
        raise GspnrError("the run reached a dead marking: there is nothing to resume", path, len(events))
    m = np.asarray(net.initial, dtype=np.int64).copy()
    robot_index = {r.id: i for i, r in enumerate(plan.robots)}
    places = [r.place for r in plan.robots]
    since = [0.0] * len(plan.robots)
    reward, t_fired = 0.0, 0.0
    decisions = firings = 0
    next_goal = 1
    for line, e in enumerate(events, start=1):
        kind = e.get("event")
        if kind == "decision":
            decisions += 1
        elif kind == "goal" and isinstance(e.get("goal_id"), int):
            next_goal = max(next_goal, e["goal_id"] + 1)
        elif kind == "fired":
            t = net.transition_index.get(e.get("transition"))
            if t is None:
                raise GspnrError(f"fired transition {e.get('transition')!r} is not in the net", path, line)
            row = net.pre.getrow(t)
            m[row.indices] -= row.data
            if np.any(m < 0):
                raise GspnrError(f"fired transition '{e['transition']}' was not enabled: the log does not "
                                 f"follow the net", path, line)
            row = net.post.getrow(t)
            m[row.indices] += row.data
            for mv in e.get("robots") or []:
                r = robot_index.get(mv.get("robot"))
                p = net.place_index.get(mv.get("to"))
                if r is None or p is None:
                    raise GspnrError(f"unknown robot or place in {mv!r}", path, line)
                places[r] = p
                since[r] = float(e["time"])
            firings += 1
            reward = float(e.get("reward", reward))
            t_fired = float(e["time"])
    last = float(events[-1].get("time", t_fired))
    s = find_marking(ss, m)
    if s >= 0 and ss.kind[s] == TANGIBLE:
        rate = float(net.place_reward[m > 0].sum() + (net.place_reward_per_token * m).sum())
        reward += rate * (last - t_fired)
    return ExecutionState(marking=m, robot_place=places, since=since, time=last, reward=reward,
                          decisions=decisions, firings=firings, next_goal=next_goal)
