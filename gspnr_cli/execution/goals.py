"""The goals of a run: sending them, their retries with backoff, their timeouts, their ends,
cancelling them at a stop, and taking over the goals of the run a resumed run continues.

:class:`GoalHandling` is the part of :class:`gspnr_cli.execution.executor.Executor` that talks to
the backend about goals; it works on the executor's robot bookkeeping (``rstate``: idle, busy,
done; ``goals``: the active goals by id; ``robot_goal``, ``group_of``, ``robot_t``, ``done_at``,
``retry_at``, ``outcome``) and fires through the executor's ``_fire``. See the executor's module
docstring for the rules (which goals are sent when, retries, ``on_failure``), and
:meth:`GoalHandling._restore` for a resumed run.
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

from gspnr_cli.execution.backend import ACCEPTED, CANCELLED, FEEDBACK, LOST, SUCCEEDED, TERMINAL, WARNING, GoalEvent
from gspnr_cli.execution.plan import ON_FAILURE_STOP, Activity
from gspnr_cli.execution.records import ActiveGoal, PriorGoal, Stop
from gspnr_cli.planning.reachability import VANISHING

__all__ = ["GoalHandling", "IDLE", "BUSY", "DONE"]

IDLE, BUSY, DONE = 0, 1, 2  # a robot's state in its activity: no goal, a goal in flight, its goal succeeded


class GoalHandling:
    """Goals to and from the robots (see the module docstring); a mixin of the executor."""

    def _dispatch(self) -> None:
        """Send goals to idle robots in activity places whose timed transition may progress."""
        if self._kind() == VANISHING and not self.waiting:
            return
        degrees = self._timed_degrees()
        for t, deg in degrees.items():
            places = self.driven.get(t)
            if places is None:
                continue
            running = {self.group_of[r] for r in self.group_of if self.rstate[r] in (BUSY, DONE)
                       and self.robot_t.get(r) == t}
            for _ in range(deg - len(running)):
                members: list[tuple[int, int]] = []
                for p in places:
                    w = int(self.pre[t][1][list(self.pre[t][0]).index(p)])
                    idle = sorted((r for r in range(len(self.robots)) if self.rplace[r] == p and self.rstate[r] == IDLE),
                                  key=lambda r: (self.since[r], r))
                    if len(idle) < w:
                        members = []
                        break
                    members += [(r, p) for r in idle[:w]]
                if not members:
                    break
                group = self.next_goal
                for r, p in members:
                    self._send(r, p, t, group, attempt=1)

    def _send(self, r: int, p: int, t: int, group: int, attempt: int) -> None:
        """Send robot ``r`` its goal for place ``p`` (transition ``t``) as part of firing ``group``
        (the goal id of the firing's first goal; the ``sent`` event logs it, ``--resume`` reads it)."""
        act = self.plan.activities[p]
        gid = self.next_goal
        self.next_goal += 1
        self.retry_at.pop(r, None)
        req = self.plan.request(gid, self.robots[r], act, self.net.places[p], self.net.transitions[t], group)
        deadline = self.now + act.timeout if act.timeout else math.inf
        self.goals[gid] = ActiveGoal(gid, r, p, t, group, attempt, self.now, deadline)
        self.robot_goal[r] = gid
        self.rstate[r] = BUSY
        self.group_of[r] = group
        self.robot_t[r] = t
        self._count("sent")
        self.log("goal", status="sent", goal_id=gid, robot=req.robot, namespace=req.namespace, place=req.place,
                 transition=req.transition, activity=act.label, server=req.server, action_type=req.action_type,
                 attempt=attempt, group=group, goal=req.goal)
        self.backend.send_goal(req)

    def _backoff(self, attempt: int) -> float:
        """The least model time between the sending of attempt ``attempt`` and of the next one
        (see :class:`ExecuteOptions`)."""
        base, cap = self.opt.retry_backoff, self.opt.retry_backoff_max
        if base <= 0:
            return 0.0
        scale = self.opt.time_scale
        if scale is None:
            scale = float(getattr(self.backend, "time_scale", 0.0) or 0.0)
        wall = min(base * 2.0 ** (attempt - 1), max(base, cap))
        return wall * (scale if scale > 0 else 1.0)

    def _send_retries(self) -> None:
        """Send the retries whose backoff is over, earliest first."""
        for r, (due, g) in sorted(self.retry_at.items(), key=lambda x: (x[1][0], x[0])):
            if due <= self.now and self.retry_at.get(r, (None, None))[1] is g:
                self._send(r, g.place, g.transition, g.group, g.attempt + 1)

    def _goal_event(self, ev: GoalEvent) -> None:
        if ev.kind == WARNING:  # a backend's notice (e.g. a second server on a robot's action name)
            self.log("warning", message=ev.detail)
            return
        g = self.goals.get(ev.goal_id)
        if g is None:
            return  # a goal we already let go of (pre-empted robot); its end is not news
        r = g.robot
        act = self.plan.activities[g.place]
        base = dict(goal_id=g.goal_id, robot=self.robots[r].id, namespace=self.robots[r].namespace,
                    place=self.net.places[g.place], transition=self.net.transitions[g.transition],
                    activity=act.label, server=self.plan.server_of(self.robots[r], act),
                    action_type=act.action_type, attempt=g.attempt)
        if ev.kind in (ACCEPTED, FEEDBACK):
            self.log("goal", status=ev.kind, **base, **({"feedback": ev.feedback} if ev.feedback else {}),
                     **({"uuid": ev.uuid} if ev.uuid else {}))
            return
        if ev.kind not in TERMINAL:
            return
        del self.goals[g.goal_id]
        status = ev.kind
        if g.failed == "timeout" and status == CANCELLED:
            status = "timeout"
        self._count(status)
        extra: dict[str, Any] = {}
        if ev.detail:
            extra["detail"] = ev.detail
        if ev.result is not None and status == SUCCEEDED:
            extra["result"] = ev.result
        if isinstance(ev.result, dict) and status != SUCCEEDED and "error_code" in ev.result:
            # a failed result with Nav2-style error fields (nav2_msgs' error_code, error_msg)
            extra["error_code"] = ev.result["error_code"]
            if ev.result.get("error_msg"):
                extra["error_msg"] = ev.result["error_msg"]
        if status == CANCELLED and g.cause:
            extra["cause"] = g.cause
        mine = self.robot_goal.get(r) == g.goal_id
        retry = (mine and status != SUCCEEDED and self.stop_request is None and not self._halting
                 and g.attempt <= act.retries)
        due = g.sent + self._backoff(g.attempt) if retry else -math.inf
        if due > self.now:
            extra["retry_at"] = round(due, 9)  # the retry waits for its backoff
        self.log("goal", status=status, **base, **extra)
        if not mine:
            return
        if status == SUCCEEDED:
            self.rstate[r] = DONE
            self.done_at[r] = self.now
            self.robot_goal.pop(r, None)
            if ev.result is not None:
                self.outcome[r] = ev.result
                self.outcome_place[r] = g.place
            return
        if self.stop_request is not None or self._halting:
            return
        self.robot_goal.pop(r, None)
        self.rstate[r] = IDLE
        if retry:
            if due <= self.now:
                self._send(r, g.place, g.transition, g.group, g.attempt + 1)
            else:  # the robot stays busy with this firing until its retry is sent
                self.rstate[r] = BUSY
                self.retry_at[r] = (due, g)
            return
        self._failed(r, g, act, status)

    def _failed(self, r: int, g: ActiveGoal, act: Activity, status: str) -> None:
        who = f"robot {self.robots[r].id} ({self.robots[r].namespace}) at {self.net.places[g.place]}"
        if act.on_failure == ON_FAILURE_STOP:
            raise Stop("failure", f"{who}: goal {status} after {g.attempt} attempt(s)")
        t = act.on_failure
        # the other robots of this firing stop their part: they stay where they are, idle
        for other in [x for x, grp in self.group_of.items() if grp == g.group and x != r]:
            self._release(other, cancel=self.rstate[other] == BUSY)
        self.group_of.pop(r, None)
        if not self._enabled(t):
            raise Stop("failure", f"{who}: goal {status}; on_failure transition '{self.net.transitions[t]}' "
                                   f"is not enabled")
        self.log("warning", message=f"{who}: goal {status} after {g.attempt} attempt(s): firing "
                                    f"'{self.net.transitions[t]}'")
        self._fire(t, prefer=[r], kind="on_failure")

    def _timeouts(self) -> None:
        for g in list(self.goals.values()):
            if not g.failed and self.now >= g.deadline:
                g.failed = "timeout"
                self.backend.cancel_goal(g.goal_id)

    def _fire_done(self) -> bool:
        """Fire a driven timed transition whose firing's robots are all done; True if one fired.
        Firings whose robots finished first go first."""
        done = [r for r, st in enumerate(self.rstate) if st == DONE]
        if not done:
            return False
        groups: dict[tuple[int, int], list[int]] = {}
        for r, grp in self.group_of.items():
            groups.setdefault((self.robot_t.get(r, -1), grp), []).append(r)
        ready = [(max(self.done_at[r] for r in rs), key) for key, rs in groups.items()
                 if all(self.rstate[r] == DONE for r in rs)]
        for _, (t, grp) in sorted(ready):
            if self._degree(t) > 0:
                self._fire(t, prefer=sorted(groups[(t, grp)], key=lambda r: (self.done_at[r], r)))
                return True
        return False


    def _cancel_all(self) -> None:
        """Cancel every active goal and wait (bounded, wall time) for their ends (retries
        waiting for their backoff are not sent)."""
        self.retry_at.clear()
        if not self.goals:
            return
        for gid, g in list(self.goals.items()):
            g.cause = g.cause or "stop"
            self.backend.cancel_goal(gid)
        limit = _time.monotonic() + self.opt.cancel_timeout
        while self.goals and _time.monotonic() < limit:
            for ev in self.backend.wait(self._clock() - self.t0 + 0.5):
                if ev.kind in TERMINAL and ev.goal_id in self.goals:
                    g = self.goals.pop(ev.goal_id)
                    status = "timeout" if g.failed == "timeout" and ev.kind == CANCELLED else ev.kind
                    self._count(status)
                    self.log("goal", status=status, goal_id=g.goal_id, robot=self.robots[g.robot].id,
                             namespace=self.robots[g.robot].namespace, place=self.net.places[g.place],
                             transition=self.net.transitions[g.transition],
                             activity=self.plan.activities[g.place].label, **self._server_fields(g),
                             attempt=g.attempt, **({"detail": ev.detail} if ev.detail else {}),
                             **({"cause": g.cause} if status == CANCELLED else {}))
        for g in list(self.goals.values()):
            self._count(LOST)
            self.log("goal", status=LOST, goal_id=g.goal_id, robot=self.robots[g.robot].id,
                     namespace=self.robots[g.robot].namespace, place=self.net.places[g.place],
                     transition=self.net.transitions[g.transition], activity=self.plan.activities[g.place].label,
                     **self._server_fields(g), attempt=g.attempt,
                     detail=f"no answer to the cancel request within {self.opt.cancel_timeout:g} s")
        self.goals.clear()

    def _server_fields(self, g: ActiveGoal) -> dict[str, str]:
        """``server`` and ``action_type`` of a goal's events (as every goal event has them)."""
        act = self.plan.activities[g.place]
        return {"server": self.plan.server_of(self.robots[g.robot], act), "action_type": act.action_type}

    def _restore(self) -> None:
        """A resumed run takes over the goals of the run before (``ExecutionState.current`` and
        ``open_goals``), first thing in :meth:`run`:

        1. the dead executor's open goals are cancelled robot-side, before any goal is sent:
           ``Backend.cancel_previous`` with (server, action type, uuid) of those whose
           ``accepted`` event logged a uuid (robots still running them would refuse new goals);
        2. each open goal is closed in the log: ``cancelled``, cause ``resume``, counted with the
           goals (reports do not count it as a failure);
        3. a robot whose latest goal for its firing succeeded is done again (with its result, for
           an outcome): it is not sent that goal again, it waits for the firing's other robots;
        4. every other robot of those firings is sent its goal again, in the same firing group
           (the firing still needs all its robots); a firing short of robots (the executor died
           between the goals of one firing) is completed with idle robots of the place, longest
           there first. A re-sent goal keeps its attempt number, unless its last attempt failed:
           then attempt + 1, or 1 when the retries were used up (the run had stopped on it).
        """
        st = self.prior
        if not st.current and not st.open_goals:
            return
        prev = [(g.server, g.action_type, g.uuid) for g in st.open_goals if g.uuid]
        cancel_previous = getattr(self.backend, "cancel_previous", None)
        if prev and cancel_previous is not None:
            cancel_previous(prev)
        for g in st.open_goals:
            self._count(CANCELLED)
            act = self.plan.activities[g.place]
            self.log("goal", status=CANCELLED, goal_id=g.goal_id, robot=self.robots[g.robot].id,
                     namespace=self.robots[g.robot].namespace, place=self.net.places[g.place],
                     transition=self.net.transitions[g.transition], activity=act.label, server=g.server,
                     action_type=g.action_type, attempt=g.attempt, cause="resume",
                     **({"uuid": g.uuid} if g.uuid else {}),
                     detail="the executor that sent it stopped: " + (
                         "cancelled by uuid on resume" if g.uuid else "no uuid logged, abandoned on resume"))
        groups: dict[tuple[int, int], list[PriorGoal]] = {}
        for g in st.current:
            groups.setdefault((g.transition, g.group), []).append(g)
        for (t, grp), members in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            places = self.driven.get(t)
            if places is None:
                continue
            chosen: list[tuple[int, int, PriorGoal | None]] = [
                (g.robot, g.place, g) for g in members if self.rplace[g.robot] == g.place and g.place in places]
            taken = {g.robot for g in st.current}  # robots of other firings are not fillers
            for p in places:
                w = int(self.pre[t][1][list(self.pre[t][0]).index(p)])
                need = w - sum(1 for _, q, _ in chosen if q == p)
                if need > 0:
                    idle = sorted((r for r in range(len(self.robots)) if self.rplace[r] == p and r not in taken
                                   and self.rstate[r] == IDLE and r not in self.group_of),
                                  key=lambda r: (self.since[r], r))[:need]
                    chosen += [(r, p, None) for r in idle]
                    taken.update(idle)
            for r, p, g in chosen:
                if g is not None and g.status == SUCCEEDED:
                    self.rstate[r] = DONE
                    self.done_at[r] = g.time
                    self.group_of[r] = grp
                    self.robot_t[r] = t
                    if g.result is not None:
                        self.outcome[r] = g.result
                        self.outcome_place[r] = p
            for r, p, g in chosen:
                if g is None or g.status != SUCCEEDED:
                    self._send(r, p, t, grp, self._resent_attempt(g))

    def _resent_attempt(self, g: PriorGoal | None) -> int:
        """The attempt number of a goal re-sent on resume (see :meth:`_restore`)."""
        if g is None:
            return 1
        if not g.status or (g.status == CANCELLED and g.cause in ("stop", "resume")):
            return g.attempt
        return g.attempt + 1 if g.attempt <= self.plan.activities[g.place].retries else 1
