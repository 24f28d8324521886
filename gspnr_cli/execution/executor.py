"""The executor: drives a robot team by a controller, one event at a time (``docs/execution.md``).

It keeps the current marking, the place of every robot and the goals in flight, and reacts
to what the backend reports:

- in a vanishing marking it applies the controller (a sampled choice per decision) until the
  marking is tangible: a fired transition moves the robots in its input places (per input
  place the longest-waiting robots, ties by robot order), each to the output place of its class;
- in a tangible marking every idle robot in an activity place whose timed transition is
  enabled gets its goal (at most ``min(enabling degree, servers)`` firings in flight per
  transition; the robots of one firing of a cooperative transition get their goals together);
- when a goal succeeds, the robot is done; a timed transition fires as soon as all the robots
  of one of its firings are done (and it is enabled); then the next decision is made at once;
- timed transitions without an activity input place (environment events, timer places) fire
  on the clock at their effective rates;
- a rejected, aborted, timed-out or lost goal is retried up to the activity's ``retries``, with
  a bounded exponential backoff between the attempts' starts (see :class:`ExecuteOptions`),
  then the activity's ``on_failure`` applies (stop the run, or fire a transition);
- a resumed run (``--resume``) first takes over the goals of the log it continues: see
  :meth:`Executor._restore`;
- rewards accrue as ``docs/semantics.md`` defines them;
- :meth:`Executor.pause` holds decisions (the controller is not applied; goals in flight,
  firings on their success, retries and the clock go on) until :meth:`Executor.resume_decisions`
  (the ROS 2 ``~/pause`` and ``~/resume_decisions`` services; logged ``paused`` / ``unpaused``).

After every event the robots' places must add up to the marking of robot places; a violation
stops the run (reason ``error``). The executor never returns with goals still active: on any
stop it cancels them and waits (bounded) for their end.
"""

from __future__ import annotations

import json
import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from gspnr_cli.control.controllers import Controller
from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.execution.backend import (ACCEPTED, CANCELLED, FEEDBACK, LOST, SUCCEEDED,
                                         TERMINAL, WARNING, Backend, GoalEvent)
from gspnr_cli.execution.plan import ON_FAILURE_STOP, Activity, ExecutionPlan
from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, ROBOT, TIMED, Net, marking_text
from gspnr_cli.model.predicates import Predicate
from gspnr_cli.planning.mdp import MDP, RANDOM_SWITCH, WAIT
from gspnr_cli.planning.reachability import DEAD, FIRE, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace, find_marking

__all__ = ["ExecuteOptions", "Executor", "ExecutionState", "PriorGoal", "RunResult", "check_net",
           "STOP_EXIT_CODES"]

IDLE, BUSY, DONE = 0, 1, 2
ON_MISSING = ("error", "random", "wait")
STOP_EXIT_CODES = {"interrupted": 130, "terminated": 143, "failure": 3, "error": 3, "missing": 3}


@dataclass(frozen=True)
class ExecuteOptions:
    """How a run goes and when it stops (model time throughout)."""

    seed: int | None = None
    on_missing: str = "error"          # error | random | wait: a marking the policy does not cover
    max_time: float | None = None
    max_decisions: int | None = None
    until: Predicate | None = None
    cancel_timeout: float = 10.0       # wall seconds to wait for cancellations when stopping
    resumes: int = 0                   # how many times this run was resumed (seeds the stream)
    # Retries back off: attempt k + 1 of a goal is sent no earlier than
    # min(retry_backoff * 2 ** (k - 1), retry_backoff_max) after attempt k was *sent*, so a goal
    # rejected at once (a busy robot) is retried after 1, 2, 4, ... s, while a retry after an
    # attempt that ran that long already (a timeout, a late abort) goes at once. Wall seconds,
    # converted to model time by ``time_scale`` (one model unit per second when the sim runs
    # as fast as possible, time_scale 0). 0 disables the backoff.
    retry_backoff: float = 1.0
    retry_backoff_max: float = 30.0
    time_scale: float | None = None    # model units per wall second (None: the backend's time_scale)


@dataclass
class PriorGoal:
    """A goal of the run before a resume, as its log shows it (robot, place and transition as
    indices). ``status`` is its first terminal status (``""`` while open: no terminal event),
    ``cause`` a cancellation's cause, ``time`` that event's time, ``result`` a success's result,
    ``uuid`` the robot-side id of its ``accepted`` event (``""`` if none was logged)."""

    goal_id: int
    robot: int
    place: int
    transition: int
    group: int
    attempt: int
    server: str
    action_type: str
    status: str = ""
    cause: str = ""
    time: float = 0.0
    result: Any = None
    uuid: str = ""


@dataclass
class ExecutionState:
    """What the executor knows at one moment; rebuilt from a log by ``--resume``.

    ``goal_counts``: the goals so far by outcome (``sent`` and each terminal status, one per
    goal, as ``gspnr report`` counts them); a resumed run's counts (its ``end`` event, its
    result) continue from them, so they are whole-run totals like ``decisions`` and ``firings``.
    ``current``: per robot taking part in a firing of an activity's transition, its latest goal
    for that firing: a ``succeeded`` one makes the robot *done* (its goal is not sent again),
    any other is re-sent in the same firing group. ``open_goals``: the goals sent and never
    ended (the dead executor's); the resumed run cancels them robot-side
    (``Backend.cancel_previous``, by uuid) and closes them in the log (``cancelled``, cause
    ``resume``) before it sends any goal. ``waiting``: the last decision since the last firing
    was the policy's 'wait'."""

    marking: np.ndarray
    robot_place: list[int]
    since: list[float]                 # model time each robot entered its place
    time: float = 0.0
    reward: float = 0.0
    decisions: int = 0
    firings: int = 0
    next_goal: int = 1
    goal_counts: dict[str, int] = field(default_factory=dict)
    current: list[PriorGoal] = field(default_factory=list)
    open_goals: list[PriorGoal] = field(default_factory=list)
    waiting: bool = False


@dataclass
class RunResult:
    reason: str
    time: float
    decisions: int
    firings: int
    reward: float
    marking: np.ndarray
    robot_place: dict[str, str]
    goals: dict[str, int]
    message: str = ""

    @property
    def exit_code(self) -> int:
        return STOP_EXIT_CODES.get(self.reason, 0)


@dataclass
class _Goal:
    goal_id: int
    robot: int
    place: int
    transition: int
    group: int
    attempt: int
    sent: float
    deadline: float
    failed: str = ""                   # set when we cancel it for a timeout
    cause: str = ""                    # why we cancelled it otherwise: "preempted" or "stop"


class _Stop(Exception):
    def __init__(self, reason: str, message: str = ""):
        super().__init__(message or reason)
        self.reason = reason
        self.message = message


def _rows(m) -> list[tuple[np.ndarray, np.ndarray]]:
    """(columns, weights) of each row of a CSR matrix."""
    return [(m.indices[m.indptr[i]:m.indptr[i + 1]].astype(np.int64), m.data[m.indptr[i]:m.indptr[i + 1]].astype(np.int64))
            for i in range(m.shape[0])]


def check_net(net: Net, ss: StateSpace) -> None:
    """Refuse a net in which firing a transition does not say which robot goes where.

    Every transition that can fire must keep the robots of each class (as many robot tokens of
    the class in as out) and put them into at most one output place per class."""
    pre, post = _rows(net.pre), _rows(net.post)
    cls = np.array(net.place_class, dtype=object)
    for t in np.unique(ss.trans).tolist():
        ins: dict[str, int] = {}
        outs: dict[str, list[int]] = {}
        for p, w in zip(*pre[t]):
            if net.role[p] == ROBOT:
                ins[cls[p]] = ins.get(cls[p], 0) + int(w)
        for p, w in zip(*post[t]):
            if net.role[p] == ROBOT:
                outs.setdefault(cls[p], []).append(int(p))
                ins.setdefault(cls[p], 0)
        name = net.transitions[t]
        for c, n_in in ins.items():
            places = outs.get(c, [])
            n_out = sum(int(w) for p, w in zip(*post[t]) if p in places)
            if n_in != n_out:
                raise GspnrError(f"transition '{name}' takes {n_in} and gives {n_out} robot token(s) of class "
                                 f"'{c}': robots cannot appear or vanish (make counter places resources, "
                                 f"named 'r.*' or role: resource)")
            if len(places) > 1:
                raise GspnrError(f"transition '{name}' moves {c} robots into {len(places)} places "
                                 f"({', '.join(net.places[p] for p in places)}): which robot goes where "
                                 f"is ambiguous")


class Executor:
    """One run (see the module docstring). ``log`` receives each event (a dict) and returns it;
    ``clock`` gives wall time (tests may replace it)."""

    def __init__(self, net: Net, ss: StateSpace, mdp: MDP, controller: Controller, plan: ExecutionPlan,
                 backend: Backend, log: Callable[[dict], Any], options: ExecuteOptions = ExecuteOptions(),
                 state: ExecutionState | None = None):
        if options.on_missing not in ON_MISSING:
            raise ParameterError("{} must be one of " + ", ".join(ON_MISSING) + f", got {options.on_missing!r}", "on_missing")
        check_net(net, ss)
        self.net, self.ss, self.mdp, self.ctl, self.plan = net, ss, mdp, controller, plan
        self.backend, self._log, self.opt = backend, log, options
        self.rng = np.random.default_rng(np.random.SeedSequence(options.seed, spawn_key=(options.resumes,)))
        self.pre, self.post, self.inh = _rows(net.pre), _rows(net.post), _rows(net.inhibit)
        # edges are sorted by source: the edges of state s are edge_start[s]:edge_start[s + 1]
        self.edge_start = np.searchsorted(ss.src, np.arange(ss.n_states + 1))
        self.robot_place_mask = net.role == ROBOT
        self.robots = plan.robots
        self._timed = np.flatnonzero(net.kind == TIMED)
        act_places = set(plan.activities)
        # timed transitions an activity's success fires: they fire when the robots of one firing are
        # done; their robots are those in their activity input places
        success = {a.transition for a in plan.activities.values()}
        self.driven = {t: [int(p) for p in self.pre[t][0] if int(p) in act_places] for t in sorted(success)}
        # timed transitions taking robots from an activity place that no success fires: failure
        # branches, fired only by an activity's on_failure
        self.failure_only = {int(t) for t in self._timed if int(t) not in success
                             and any(int(p) in act_places for p in self.pre[t][0])}
        self.clocked = np.array([t for t in self._timed if int(t) not in success and int(t) not in self.failure_only],
                                dtype=np.int64)
        self.place_reward = np.asarray(net.place_reward, dtype=np.float64)
        self.place_reward_tok = np.asarray(net.place_reward_per_token, dtype=np.float64)
        if state is None:
            m0 = np.asarray(net.initial, dtype=np.int64).copy()
            state = ExecutionState(m0, [r.place for r in self.robots], [0.0] * len(self.robots))
        self.m = np.asarray(state.marking, dtype=np.int64).copy()
        self.rplace = list(state.robot_place)
        self.since = list(state.since)
        self.order = list(range(len(self.robots)))  # tie-break: robot order
        self.t0 = state.time              # model time at backend time 0
        self.now = state.time
        self.reward = state.reward
        self.decisions, self.firings = state.decisions, state.firings
        self.next_goal = state.next_goal
        self.rstate = [IDLE] * len(self.robots)
        self.goals: dict[int, _Goal] = {}        # active goals by id
        self.robot_goal: dict[int, int] = {}     # robot -> its active goal id
        self.done_at: dict[int, float] = {}      # robot -> when its goal succeeded
        self.group_of: dict[int, int] = {}       # robot -> firing group it belongs to
        self.outcome: dict[int, dict] = {}       # robot -> result of its last succeeded goal
        self.outcome_place: dict[int, int] = {}  # robot -> the activity place of that goal
        self.robot_t: dict[int, int] = {}        # robot -> the timed transition its goal is for
        self.retry_at: dict[int, tuple[float, _Goal]] = {}  # robot -> (when, failed goal): a retry due
        self.goal_counts: dict[str, int] = dict(state.goal_counts)
        self.prior = state                       # a resumed run restores its goals in run()
        self.waiting = bool(state.waiting)
        self.env_next: float | None = None
        self.stop_request: str | None = None
        self.paused = False    # decisions held (pause()/resume_decisions(), any thread)
        self._paused_seen = False  # the pause state last logged (the run's thread)
        self._halting = False  # a stop is under way: goal ends are logged, nothing more is done
        self._deg_key: tuple[int, bool] | None = None
        self._deg: dict[int, int] = {}
        self.s = self._find_state()
        self._check_invariant()

    # ------------------------------------------------------------------ events and logging

    def log(self, event: str, **fields: Any) -> None:
        self._log({"event": event, "time": round(self.now, 9), **fields})

    def _count(self, status: str) -> None:
        self.goal_counts[status] = self.goal_counts.get(status, 0) + 1

    def marking_str(self) -> str:
        return marking_text(self.net.places, self.m)

    def _clock(self) -> float:
        """Model time: the backend's time plus ``t0`` (the model time at backend time 0)."""
        return self.t0 + self.backend.now()

    def _backend_time(self, t: float) -> float:
        """The earliest backend time at which :meth:`_clock` reads at least model time ``t``.

        ``t - t0`` alone is not it: in floating point ``t0 + (t - t0)`` may fall an ulp short
        of ``t`` (whenever ``t0`` is not 0: a resumed run, a sim paced against the wall), and
        a wait until a deadline would end just before it, again and again (a livelock)."""
        u = t - self.t0
        while self.t0 + u < t:
            u = math.nextafter(u, math.inf)
        return u

    # ------------------------------------------------------------------ state tracking

    def _find_state(self) -> int:
        """The state-space index of the current marking (-1 if the model never reaches it); the
        executor follows edges instead, this is for the start and the rare marking off an edge."""
        return find_marking(self.ss, self.m)

    def _successor(self, s: int, t: int, waiting: bool) -> int:
        """Follow the edge ``s --t-->`` in the state space (its destination), or -1."""
        if s < 0:
            return -1
        lo, hi = int(self.edge_start[s]), int(self.edge_start[s + 1])
        flag = WAIT_FIRE if waiting else FIRE
        hit = np.flatnonzero((self.ss.trans[lo:hi] == t) & (self.ss.flag[lo:hi] == flag))
        return int(self.ss.dst[lo + hit[0]]) if len(hit) else -1

    def _kind(self) -> int:
        return int(self.ss.kind[self.s]) if self.s >= 0 else self._kind_of_marking()

    def _kind_of_marking(self) -> int:
        imm = [t for t in range(self.net.n_transitions) if self.net.kind[t] != TIMED and self._enabled(t)]
        if imm:
            return VANISHING
        return TANGIBLE if any(self._enabled(int(t)) for t in self._timed) else DEAD

    def _enabled(self, t: int) -> bool:
        p, w = self.pre[t]
        if np.any(self.m[p] < w):
            return False
        ip, iw = self.inh[t]
        return not np.any(self.m[ip] >= iw)

    def _degree(self, t: int) -> int:
        """``min(enabling degree, servers)`` of timed ``t`` in the current marking (0 if disabled)."""
        return self._timed_degrees().get(t, 0)

    def _timed_degrees(self) -> dict[int, int]:
        """Enabled timed transition -> ``min(enabling degree, servers)``: the timed edges of the
        current state (its wait copy's when waiting), computed from the marking outside the model."""
        key = (self.s, self.waiting)
        if self._deg_key == key:
            return self._deg
        if self.s >= 0:
            lo, hi = int(self.edge_start[self.s]), int(self.edge_start[self.s + 1])
            flag = WAIT_FIRE if self.waiting and self.ss.kind[self.s] == VANISHING else FIRE
            trans, mult, fl = self.ss.trans[lo:hi], self.ss.mult[lo:hi], self.ss.flag[lo:hi]
            sel = (fl == flag) & (self.net.kind[trans] == TIMED)
            deg = dict(zip(trans[sel].tolist(), mult[sel].tolist()))
            if self.waiting and flag == FIRE:  # no wait copy in this exploration: read the marking
                deg = self._degrees_from_marking()
        else:
            deg = self._degrees_from_marking()
        self._deg_key, self._deg = key, deg
        return deg

    def _degrees_from_marking(self) -> dict[int, int]:
        out = {}
        for t in self._timed.tolist():
            if self._enabled(t):
                p, w = self.pre[t]
                d = int(np.min(self.m[p] // w)) if len(p) else 1
                k = int(self.net.servers[t])
                out[t] = d if k == INFINITE else min(d, k)
        return out

    def _check_invariant(self) -> None:
        counts = np.bincount(np.asarray(self.rplace, dtype=np.int64), minlength=self.net.n_places)
        bad = np.flatnonzero(self.robot_place_mask & (counts != self.m))
        if len(bad):
            p = int(bad[0])
            raise _Stop("error", f"robot tracking broken at place '{self.net.places[p]}': {int(counts[p])} "
                                 f"robot(s) there, marking says {int(self.m[p])}")

    # ------------------------------------------------------------------ firing

    def _pick(self, place: int, n: int, prefer: list[int] | None = None) -> list[int]:
        """``n`` robots in ``place``: those in ``prefer`` first, then idle ones, longest there first."""
        here = [r for r in range(len(self.robots)) if self.rplace[r] == place]
        first = [r for r in (prefer or []) if r in here]
        rest = sorted((r for r in here if r not in first), key=lambda r: (self.rstate[r] != IDLE, self.since[r], r))
        chosen = (first + rest)[:n]
        if len(chosen) < n:
            raise _Stop("error", f"place '{self.net.places[place]}' should hold {n} robot(s) for a firing, "
                                 f"it holds {len(here)}")
        return chosen

    def _fire(self, t: int, prefer: list[int] | None = None, kind: str | None = None) -> None:
        """Fire ``t``: move its robots, update marking, state, reward; log it."""
        net = self.net
        moved: list[tuple[int, int]] = []  # (robot, from place)
        for p, w in zip(*self.pre[t]):
            if net.role[p] == ROBOT:
                moved += [(r, int(p)) for r in self._pick(int(p), int(w), prefer)]
        dest: dict[str, int] = {}
        for p, w in zip(*self.post[t]):
            if net.role[p] == ROBOT:
                dest[net.place_class[p]] = int(p)
        was_waiting = self.waiting
        p_in, w_in = self.pre[t]
        p_out, w_out = self.post[t]
        self.m[p_in] -= w_in
        self.m[p_out] += w_out
        record = []
        for r, src in moved:
            to = dest[self.robots[r].cls]
            self._release(r, cancel=self.rstate[r] == BUSY)
            self.rplace[r] = to
            self.since[r] = self.now
            record.append({"robot": self.robots[r].id, "from": net.places[src], "to": net.places[to]})
        self.reward += float(net.transition_reward[t])
        self.firings += 1
        prev = self.s
        self.s = self._successor(prev, t, was_waiting)
        if self.s < 0 or not np.array_equal(self.ss.markings[self.s], self.m):
            self.s = self._find_state()
        self.waiting = False
        self.env_next = None
        kind = kind or ("timed" if net.kind[t] == TIMED else "action" if net.kind[t] == ACTION else "random")
        self.log("fired", transition=net.transitions[t], kind=kind, robots=record, reward=round(self.reward, 9),
                 marking=self.marking_str())
        self._check_invariant()

    def _release(self, r: int, cancel: bool) -> None:
        """The robot leaves its activity: forget its goal (cancelling it when still active)."""
        gid = self.robot_goal.pop(r, None)
        if gid is not None and cancel and gid in self.goals:
            self.goals[gid].cause = self.goals[gid].cause or "preempted"
            self.backend.cancel_goal(gid)
        self.retry_at.pop(r, None)  # a retry waiting for its backoff is not sent
        self.rstate[r] = IDLE
        self.done_at.pop(r, None)
        self.group_of.pop(r, None)
        self.robot_t.pop(r, None)

    # ------------------------------------------------------------------ decisions

    def _settle(self) -> None:
        """Apply the controller until the marking is not vanishing (or the team waits)."""
        guard = 0
        while not self.waiting and not self.paused and self._kind() == VANISHING:
            guard += 1
            if guard > 100_000:
                raise _Stop("error", f"more than 100,000 decisions without time passing at {self.marking_str()}")
            if self.opt.max_decisions is not None and self.decisions >= self.opt.max_decisions:
                raise _Stop("max_decisions")
            self._decide()

    def _decide(self) -> None:
        t_start = _time.perf_counter()
        s = self.s
        missing = s < 0 or bool(self.ctl.missing[s])
        if missing:
            mode = self.opt.on_missing
            if mode == "error":
                raise _Stop("missing", f"the policy has no decision for marking {self.marking_str()}")
            if mode == "wait":
                self.waiting = True
                self.log("decision", state=s, marking=self.marking_str(), choice="wait", transition=None,
                         robots=[], latency_ms=0.0, missing=True)
                self.decisions += 1
                return
        if s < 0:  # 'random' outside the model: any enabled immediate transition
            imm = [t for t in range(self.net.n_transitions) if self.net.kind[t] != TIMED and self._enabled(t)]
            self._record_choice(s, int(self.rng.choice(imm)), "random", t_start, True)
            return
        lo, hi = int(self.mdp.row_start[s]), int(self.mdp.row_start[s + 1])
        if missing:
            c = lo + int(self.rng.integers(hi - lo))
        else:
            prob = self.ctl.prob[lo:hi]
            c = lo + (int(np.argmax(prob)) if prob.max() >= 1.0 else int(self.rng.choice(hi - lo, p=prob / prob.sum())))
        code = int(self.mdp.code[c])
        if code == WAIT:
            self.waiting = True
            self.decisions += 1
            self.log("decision", state=s, marking=self.marking_str(), choice="wait", transition=None, robots=[],
                     latency_ms=round((_time.perf_counter() - t_start) * 1e3, 3), missing=missing)
            return
        if code == RANDOM_SWITCH:
            self._record_choice(s, self._switch(s), "random switch", t_start, missing)
            return
        self._record_choice(s, code, self.net.transitions[code], t_start, missing)

    def _record_choice(self, s: int, t: int, choice: str, t_start: float, missing: bool) -> None:
        self.decisions += 1
        self.log("decision", state=s, marking=self.marking_str(), choice=choice, transition=self.net.transitions[t],
                 robots=[self.robots[r].id for r in self._movers(t)],
                 latency_ms=round((_time.perf_counter() - t_start) * 1e3, 3), missing=missing)
        self._fire(t, kind="action" if self.net.kind[t] == ACTION else "random")

    def _movers(self, t: int) -> list[int]:
        out = []
        for p, w in zip(*self.pre[t]):
            if self.net.role[p] == ROBOT:
                out += self._pick(int(p), int(w))
        return out

    def _switch(self, s: int) -> int:
        """The random transition a switch fires: by an activity's outcome, else by weight."""
        lo, hi = int(self.edge_start[s]), int(self.edge_start[s + 1])
        sel = (self.ss.flag[lo:hi] == FIRE) & (self.net.kind[self.ss.trans[lo:hi]] == RANDOM)
        cands = self.ss.trans[lo:hi][sel].astype(np.int64)
        w = self.net.weight[cands].astype(np.float64)
        allowed = self._outcome_filter(cands)
        if allowed is not None:
            w = np.where(allowed, w, 0.0)
        return int(cands[self.rng.choice(len(cands), p=w / w.sum())])

    def _outcome_filter(self, cands: np.ndarray) -> np.ndarray | None:
        """Which switch branches a robot's reported result allows (None: no outcome applies)."""
        for r, result in list(self.outcome.items()):
            act = self.plan.activities.get(self.outcome_place.get(r, -1))
            if act is None or act.outcome is None:
                continue
            here = self.rplace[r]
            mine = np.array([here in self.pre[int(t)][0] for t in cands])
            if not mine.any():
                continue
            value = _field(result, act.outcome.field)
            del self.outcome[r]
            allowed_set = act.outcome.cases.get(str(value).lower() if isinstance(value, bool) else str(value))
            if allowed_set is None:
                self.log("warning", message=f"robot {self.robots[r].id}: result {act.outcome.field}={value!r} "
                                            f"matches no outcome case: the switch is sampled by its weights")
                return None
            allowed = mine & np.isin(cands, list(allowed_set))
            if not allowed.any():
                self.log("warning", message=f"robot {self.robots[r].id}: outcome {value!r} names no enabled "
                                            f"branch: the switch is sampled by its weights")
                return None
            return allowed
        return None

    # ------------------------------------------------------------------ goals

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
        self.goals[gid] = _Goal(gid, r, p, t, group, attempt, self.now, deadline)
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

    def _failed(self, r: int, g: _Goal, act: Activity, status: str) -> None:
        who = f"robot {self.robots[r].id} ({self.robots[r].namespace}) at {self.net.places[g.place]}"
        if act.on_failure == ON_FAILURE_STOP:
            raise _Stop("failure", f"{who}: goal {status} after {g.attempt} attempt(s)")
        t = act.on_failure
        # the other robots of this firing stop their part: they stay where they are, idle
        for other in [x for x, grp in self.group_of.items() if grp == g.group and x != r]:
            self._release(other, cancel=self.rstate[other] == BUSY)
        self.group_of.pop(r, None)
        if not self._enabled(t):
            raise _Stop("failure", f"{who}: goal {status}; on_failure transition '{self.net.transitions[t]}' "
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

    # ------------------------------------------------------------------ clock-driven transitions

    def _env_rates(self) -> tuple[np.ndarray, np.ndarray]:
        if not len(self.clocked):
            return self.clocked, np.zeros(0)
        degrees = self._timed_degrees()
        deg = np.array([degrees.get(int(t), 0) for t in self.clocked], dtype=np.float64)
        return self.clocked, deg * self.net.rate[self.clocked]

    def _schedule_env(self) -> None:
        if self.env_next is not None:
            return
        if self._kind() == VANISHING and not self.waiting:
            return
        _, rates = self._env_rates()
        total = float(rates.sum())
        self.env_next = self.now + float(self.rng.exponential(1.0 / total)) if total > 0 else math.inf

    def _fire_env(self) -> None:
        ts, rates = self._env_rates()
        total = rates.sum()
        if total <= 0:
            self.env_next = None
            return
        t = int(ts[self.rng.choice(len(ts), p=rates / total)])
        self._fire(t)

    # ------------------------------------------------------------------ rewards and stops

    def _reward_rate(self) -> float:
        if not (self.waiting or self._kind() == TANGIBLE):
            return 0.0
        m = self.m
        return float(self.place_reward[m > 0].sum() + (self.place_reward_tok * m).sum())

    def _advance(self, to: float) -> None:
        if to > self.now:
            self.reward += self._reward_rate() * (to - self.now)
            self.now = to

    def _check_stop(self) -> None:
        if self.stop_request:
            raise _Stop(self.stop_request)
        if self.opt.until is not None and bool(self.opt.until.holds(self.m)):
            raise _Stop("until")
        if self.opt.max_time is not None and self.now >= self.opt.max_time:
            raise _Stop("max_time")
        if self._kind() == DEAD and not self.goals and not self.retry_at and not any(s == DONE for s in self.rstate):
            raise _Stop("dead")

    def pause(self) -> None:
        """Hold decisions (thread-safe: a ROS service may call it): the controller is not
        applied until :meth:`resume_decisions`; goals in flight go on, their ends are logged and
        their transitions fire, model time and timeouts keep running."""
        self.paused = True
        self._wake()

    def resume_decisions(self) -> None:
        """Take decisions again after :meth:`pause` (thread-safe)."""
        self.paused = False
        self._wake()

    def _wake(self) -> None:
        wake = getattr(self.backend, "wake", None)
        if wake is not None:
            wake()

    def request_stop(self, reason: str) -> None:
        """Ask the run to stop (from a signal handler): it cancels its goals and ends."""
        self.stop_request = reason
        wake = getattr(self.backend, "wake", None)
        if wake is not None:
            wake()

    # ------------------------------------------------------------------ the loop

    def state_json(self) -> str:
        return json.dumps({
            "time": round(self.now, 6),
            "marking": {p: int(v) for p, v in zip(self.net.places, self.m) if v},
            "robots": {r.id: self.net.places[self.rplace[i]] for i, r in enumerate(self.robots)},
            "busy": {self.robots[g.robot].id: {"goal_id": g.goal_id, "place": self.net.places[g.place]}
                     for g in self.goals.values()},
            "reward": round(self.reward, 6), "paused": self.paused}, sort_keys=True)

    def run(self) -> RunResult:
        """Run until a stop condition (see :class:`ExecuteOptions`); always ends with no goal active."""
        reason, message = "dead", ""
        # model time runs from here: not from the backend's creation (preflight waited for servers)
        self.t0 = self.now - self.backend.now()
        idle_rounds, last_now = 0, self.now
        try:
            self._restore()
            self._settle()
            self._step_after_events()
            while True:
                self._check_stop()
                deadline = min([self.env_next if self.env_next is not None else math.inf,
                                self.opt.max_time if self.opt.max_time is not None else math.inf]
                               + [g.deadline for g in self.goals.values() if not g.failed]
                               + [due for due, _ in self.retry_at.values()])
                until = None if math.isinf(deadline) else self._backend_time(deadline)
                events = self.backend.wait(until)
                self._advance(max(self.now, self._clock()))
                halt: _Stop | None = None
                for ev in events:  # every event is logged, also those after one that stops the run
                    try:
                        self._goal_event(ev)
                    except _Stop as stop:
                        halt = halt or stop
                        self._halting = True
                if halt is not None:
                    raise halt
                if self.stop_request:
                    continue
                unpaused = self._paused_seen and not self.paused
                if self.paused != self._paused_seen:
                    self._paused_seen = self.paused
                    self.log("paused" if self.paused else "unpaused", marking=self.marking_str())
                self._timeouts()
                sent = self.next_goal
                self._send_retries()
                fired = False
                if self.env_next is not None and self.now >= self.env_next:
                    self._fire_env()
                    fired = True
                # accepted and feedback change nothing: no decision, dispatch or state to publish
                if fired or not events or unpaused or any(ev.kind in TERMINAL for ev in events):
                    self._step_after_events()
                # waits that end at their deadline (by the backend's clock) but bring no event, let no
                # model time pass and lead to nothing, again and again, are a livelock: stop with an
                # error rather than spin at 100 % CPU (a paused clock, waits ending early, is not one)
                stuck = (not events and not fired and self.now == last_now and self.next_goal == sent
                         and until is not None and self.backend.now() >= until)
                idle_rounds = idle_rounds + 1 if stuck else 0
                last_now = self.now
                if idle_rounds > 10_000:
                    raise _Stop("error", f"no progress at model time {self.now!r}: waits until {deadline!r} "
                                         f"bring no event and no time passes")
        except _Stop as stop:
            reason, message = stop.reason, stop.message
        except GspnrError as e:
            reason, message = "error", str(e)
        self._cancel_all()
        if message:
            self.log("error" if reason in ("error", "failure", "missing") else "warning", message=message)
        self.log("end", reason=reason, decisions=self.decisions, firings=self.firings, reward=round(self.reward, 9),
                 goals=dict(sorted(self.goal_counts.items())), marking=self.marking_str())
        return RunResult(reason, self.now, self.decisions, self.firings, self.reward, self.m.copy(),
                         {r.id: self.net.places[self.rplace[i]] for i, r in enumerate(self.robots)},
                         dict(self.goal_counts), message)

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

    def _step_after_events(self) -> None:
        # settle first: in a vanishing marking (e.g. a timer just fired and a decision is due) no
        # timed transition is enabled, so a done robot's firing checked only there, before the
        # decision, waited for the next goal event, and with none to come (the other robots done
        # too, only timers running) it never fired: the run idled to --max-time
        self._settle()
        while self._fire_done():
            self._settle()
        self._check_stop()
        self._dispatch()
        self._schedule_env()
        self.backend.publish_state(self.state_json())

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

    def _server_fields(self, g: _Goal) -> dict[str, str]:
        """``server`` and ``action_type`` of a goal's events (as every goal event has them)."""
        act = self.plan.activities[g.place]
        return {"server": self.plan.server_of(self.robots[g.robot], act), "action_type": act.action_type}


def _field(result: Any, path: str) -> Any:
    cur = result
    for part in path.split("."):
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and part.lstrip("-").isdigit():
            cur = cur[int(part)]
        else:
            return None
    return cur
