"""Rebuilding an executor's state from its run log (``gspnr execute --resume``).

The log's ``fired`` events are replayed from the net's initial marking: they give the marking,
each robot's place and when it got there, the firing and decision counts and the reward (the
cumulative reward of the last firing, plus the place rewards of the marking up to the log's
last event). The ``goal`` events give the goal counts (one per goal: ``sent``, and its first
terminal status, as ``gspnr report`` counts them) and the firings in progress, replaying the
executor's own bookkeeping: a goal's ``sent`` puts its robot into its firing group (the event's
``group``; logs without it: the goals of one transition sent one after another at one time, as
many as the firing takes), a firing of the robot (or an ``on_failure`` firing of its group)
takes it out. So the resumed executor knows which robots are done with their part of a firing
(their latest goal succeeded: not sent again), which goals to re-send (all other goals of those
firings) and which goals the dead executor left open (cancelled by uuid and closed in the log
before anything is sent): see :meth:`gspnr_cli.execution.goals.GoalHandling._restore`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution.records import ExecutionState, PriorGoal
from gspnr_cli.execution.plan import ExecutionPlan
from gspnr_cli.execution.runlog import TERMINAL
from gspnr_cli.execution.tracking import NetTracker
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


def state_from_events(events: list[dict[str, Any]], net: Net, ss: StateSpace | None, plan: ExecutionPlan,
                      path: str) -> ExecutionState:
    """The executor's state at the log's last event (see the module docstring); ``ss`` (None for
    a run on the net alone) tells whether the last marking is tangible."""
    ends = [e for e in events if e.get("event") == "end"]
    if ends and events[-1].get("event") == "end" and ends[-1].get("reason") == "dead":
        raise GspnrError("the run reached a dead marking: there is nothing to resume", path, len(events))
    m = np.asarray(net.initial, dtype=np.int64).copy()
    pre, post = net.pre.tocsr(), net.post.tocsr()
    robot_index = {r.id: i for i, r in enumerate(plan.robots)}
    places = [r.place for r in plan.robots]
    since = [0.0] * len(plan.robots)
    reward, t_fired = 0.0, 0.0
    decisions = firings = 0
    next_goal = 1
    waiting = False
    goals: dict[int, PriorGoal] = {}       # every goal sent, by id
    current: dict[int, int] = {}           # robot -> goal id of its latest goal in a firing in progress
    last_sent: list[tuple[int, float, int, int]] = []  # (transition, time, group, members) of the last 'sent'
    for line, e in enumerate(events, start=1):
        kind = e.get("event")
        if kind == "decision":
            decisions += 1
            waiting = e.get("choice") == "wait"
        elif kind == "goal" and isinstance(e.get("goal_id"), int) and not isinstance(e.get("goal_id"), bool):
            gid = e["goal_id"]
            next_goal = max(next_goal, gid + 1)
            status = e.get("status")
            if status == "sent" and gid not in goals:
                g = _sent_goal(e, net, plan, robot_index, goals, current, last_sent)
                if g is not None:
                    goals[gid] = g
                    current[g.robot] = gid
            elif status == "accepted" and gid in goals and isinstance(e.get("uuid"), str):
                goals[gid].uuid = goals[gid].uuid or e["uuid"]
            elif status in TERMINAL and gid in goals and not goals[gid].status:
                g = goals[gid]
                g.status, g.time = status, float(e.get("time", 0.0))
                g.cause = e.get("cause") if isinstance(e.get("cause"), str) else ""
                g.result = e.get("result")
                if status == "cancelled" and g.cause == "preempted" and current.get(g.robot) == gid:
                    del current[g.robot]  # released by the executor
        elif kind == "fired":
            waiting = False
            moved = [robot_index.get(mv.get("robot")) for mv in e.get("robots") or []]
            if e.get("kind") == "on_failure":
                # the failing robot's firing is given up: its other robots are let go, idle
                given_up = {(goals[current[r]].transition, goals[current[r]].group) for r in moved if r in current}
                for r in [r for r, gid in current.items() if (goals[gid].transition, goals[gid].group) in given_up]:
                    del current[r]
            for r in moved:
                current.pop(r, None)
            t = net.transition_index.get(e.get("transition"))
            if t is None:
                raise GspnrError(f"fired transition {e.get('transition')!r} is not in the net", path, line)
            idx, w = _row(pre, t)
            m[idx] -= w
            if np.any(m < 0):
                raise GspnrError(f"fired transition '{e['transition']}' was not enabled: the log does not "
                                 f"follow the net", path, line)
            idx, w = _row(post, t)
            m[idx] += w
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
    if ss is not None:
        s = find_marking(ss, m)
        tangible = s >= 0 and ss.kind[s] == TANGIBLE
    else:
        tangible = NetTracker(net).kind(-1, m) == TANGIBLE
    if waiting or tangible:
        rate = float(net.place_reward[m > 0].sum() + (net.place_reward_per_token * m).sum())
        reward += rate * (last - t_fired)
    counts: dict[str, int] = {}
    for g in goals.values():
        counts["sent"] = counts.get("sent", 0) + 1
        if g.status:
            counts[g.status] = counts.get(g.status, 0) + 1
    return ExecutionState(marking=m, robot_place=places, since=since, time=last, reward=reward,
                          decisions=decisions, firings=firings, next_goal=next_goal, goal_counts=counts,
                          current=[goals[gid] for _, gid in sorted(current.items())
                                   if goals[gid].place == places[goals[gid].robot]],
                          open_goals=[g for g in goals.values() if not g.status], waiting=waiting)


def _row(m, t: int) -> tuple[np.ndarray, np.ndarray]:
    """(columns, weights) of row ``t`` of a CSR matrix (``getrow`` builds a matrix: slow)."""
    lo, hi = int(m.indptr[t]), int(m.indptr[t + 1])
    return m.indices[lo:hi], m.data[lo:hi].astype(np.int64)


def _sent_goal(e: dict[str, Any], net: Net, plan: ExecutionPlan, robot_index: dict[str, int],
               goals: dict[int, PriorGoal], current: dict[int, int],
               last_sent: list[tuple[int, float, int, int]]) -> PriorGoal | None:
    """The goal of a ``sent`` event (None if it names no robot, activity place or transition of
    this net and config). Its firing group: the event's ``group``; without one (older logs), a
    retry's is its robot's previous goal's, and a first attempt joins the goals of the same
    transition sent just before it at the same time while that firing lacks robots."""
    r = robot_index.get(e.get("robot"))
    p = net.place_index.get(e.get("place"))
    t = net.transition_index.get(e.get("transition"))
    if r is None or p is None or t is None or p not in plan.activities:
        return None
    gid, time = e["goal_id"], float(e.get("time", 0.0))
    attempt = e.get("attempt") if isinstance(e.get("attempt"), int) else 1
    group = e.get("group")
    if not isinstance(group, int) or isinstance(group, bool):
        prev = goals.get(current.get(r, -1))
        size = sum(int(w) for q, w in zip(*_row(net.pre.tocsr(), t)) if int(q) in plan.activities)
        if attempt > 1 and prev is not None and prev.transition == t:
            group = prev.group
        elif last_sent and last_sent[0][:2] == (t, time) and last_sent[0][3] < size:
            group = last_sent[0][2]
        else:
            group = gid
    if last_sent and last_sent[0][:3] == (t, time, group):
        last_sent[0] = (t, time, group, last_sent[0][3] + 1)
    else:
        last_sent[:] = [(t, time, group, 1)]
    act = plan.activities[p]
    server = e.get("server") if isinstance(e.get("server"), str) else plan.server_of(plan.robots[r], act)
    action_type = e.get("action_type") if isinstance(e.get("action_type"), str) else act.action_type
    return PriorGoal(goal_id=gid, robot=r, place=p, transition=t, group=group, attempt=attempt, server=server,
                     action_type=action_type)
