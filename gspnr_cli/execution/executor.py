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
  :meth:`GoalHandling._restore` (:mod:`gspnr_cli.execution.goals`);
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
from typing import Any, Callable

import numpy as np

from gspnr_cli.control.controllers import Controller
from gspnr_cli.control.online import OnlineController
from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.execution.backend import TERMINAL, Backend
from gspnr_cli.execution.goals import BUSY, DONE, IDLE, GoalHandling
from gspnr_cli.execution.plan import ExecutionPlan
from gspnr_cli.execution.records import (ON_MISSING, STOP_EXIT_CODES, ActiveGoal, ExecuteOptions, ExecutionState,
                                         PriorGoal, RunResult, Stop)
from gspnr_cli.execution.tracking import NetTracker, SpaceTracker, check_net, csr_rows
from gspnr_cli.model.net import ACTION, ROBOT, TIMED, Net, marking_text
from gspnr_cli.planning.mdp import MDP, RANDOM_SWITCH, WAIT
from gspnr_cli.planning.reachability import DEAD, TANGIBLE, VANISHING, StateSpace

__all__ = ["ExecuteOptions", "Executor", "ExecutionState", "PriorGoal", "RunResult", "check_net",
           "STOP_EXIT_CODES", "ON_MISSING", "ActiveGoal", "Stop", "IDLE", "BUSY", "DONE"]


class Executor(GoalHandling):
    """One run (see the module docstring). ``log`` receives each event (a dict) and returns it;
    ``clock`` gives wall time (tests may replace it)."""

    def __init__(self, net: Net, ss: StateSpace | None, mdp: MDP | None, controller: Controller | OnlineController,
                 plan: ExecutionPlan, backend: Backend, log: Callable[[dict], Any],
                 options: ExecuteOptions = ExecuteOptions(), state: ExecutionState | None = None):
        if options.on_missing not in ON_MISSING:
            raise ParameterError("{} must be one of " + ", ".join(ON_MISSING) + f", got {options.on_missing!r}", "on_missing")
        if (ss is None) != isinstance(controller, OnlineController):
            raise ValueError("an online controller runs without a state space, a table controller with one")
        check_net(net, ss)
        self.net, self.ss, self.mdp, self.ctl, self.plan = net, ss, mdp, controller, plan
        self.track = SpaceTracker(net, ss) if ss is not None else NetTracker(net, controller.allow_wait)
        self.backend, self._log, self.opt = backend, log, options
        self.rng = np.random.default_rng(np.random.SeedSequence(options.seed, spawn_key=(options.resumes,)))
        self.pre, self.post, self.inh = csr_rows(net.pre), csr_rows(net.post), csr_rows(net.inhibit)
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
        self.goals: dict[int, ActiveGoal] = {}        # active goals by id
        self.robot_goal: dict[int, int] = {}     # robot -> its active goal id
        self.done_at: dict[int, float] = {}      # robot -> when its goal succeeded
        self.group_of: dict[int, int] = {}       # robot -> firing group it belongs to
        self.outcome: dict[int, dict] = {}       # robot -> result of its last succeeded goal
        self.outcome_place: dict[int, int] = {}  # robot -> the activity place of that goal
        self.robot_t: dict[int, int] = {}        # robot -> the timed transition its goal is for
        self.retry_at: dict[int, tuple[float, ActiveGoal]] = {}  # robot -> (when, failed goal): a retry due
        self.goal_counts: dict[str, int] = dict(state.goal_counts)
        self.prior = state                       # a resumed run restores its goals in run()
        self.waiting = bool(state.waiting)
        self.env_next: float | None = None
        self.stop_request: str | None = None
        self.paused = False    # decisions held (pause()/resume_decisions(), any thread)
        self._paused_seen = False  # the pause state last logged (the run's thread)
        self._halting = False  # a stop is under way: goal ends are logged, nothing more is done
        self._deg_key: tuple[int, bool, int] | None = None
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
        """The state index of the current marking (-1 off the state space, or without one); the
        executor follows edges instead, this is for the start."""
        return self.track.locate(self.m)

    def _kind(self) -> int:
        return self.track.kind(self.s, self.m)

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
        """Enabled timed transition -> ``min(enabling degree, servers)`` (the tracker's answer,
        kept until the marking or the wait changes)."""
        key = (self.s, self.waiting, self.firings)
        if self._deg_key != key:
            self._deg_key, self._deg = key, self.track.degrees(self.s, self.waiting, self.m)
        return self._deg

    def _check_invariant(self) -> None:
        counts = np.bincount(np.asarray(self.rplace, dtype=np.int64), minlength=self.net.n_places)
        bad = np.flatnonzero(self.robot_place_mask & (counts != self.m))
        if len(bad):
            p = int(bad[0])
            raise Stop("error", f"robot tracking broken at place '{self.net.places[p]}': {int(counts[p])} "
                                 f"robot(s) there, marking says {int(self.m[p])}")

    # ------------------------------------------------------------------ firing

    def _pick(self, place: int, n: int, prefer: list[int] | None = None) -> list[int]:
        """``n`` robots in ``place``: those in ``prefer`` first, then idle ones, longest there first."""
        here = [r for r in range(len(self.robots)) if self.rplace[r] == place]
        first = [r for r in (prefer or []) if r in here]
        rest = sorted((r for r in here if r not in first), key=lambda r: (self.rstate[r] != IDLE, self.since[r], r))
        chosen = (first + rest)[:n]
        if len(chosen) < n:
            raise Stop("error", f"place '{self.net.places[place]}' should hold {n} robot(s) for a firing, "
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
        self.s = self.track.follow(self.s, t, was_waiting, self.m)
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
                raise Stop("error", f"more than 100,000 decisions without time passing at {self.marking_str()}")
            if self.opt.max_decisions is not None and self.decisions >= self.opt.max_decisions:
                raise Stop("max_decisions")
            self._decide()

    def _decide(self) -> None:
        t_start = _time.perf_counter()
        if self.ss is None:
            self._decide_online(t_start)
            return
        s = self.s
        missing = s < 0 or bool(self.ctl.missing[s])
        if missing:
            mode = self.opt.on_missing
            if mode == "error":
                raise Stop("missing", f"the policy has no decision for marking {self.marking_str()}")
            if mode == "wait":
                self.waiting = True
                self.log("decision", state=s, marking=self.marking_str(), choice="wait", transition=None,
                         robots=[], latency_ms=0.0, missing=True)
                self.decisions += 1
                return
        if s < 0:  # 'random' outside the model: any choice of the marking
            codes = self.track.choices(self.m)
            self._apply(s, codes[int(self.rng.integers(len(codes)))], t_start, True, "random")
            return
        lo, hi = int(self.mdp.row_start[s]), int(self.mdp.row_start[s + 1])
        if missing:
            c = lo + int(self.rng.integers(hi - lo))
        else:
            prob = self.ctl.decision(s, lo, hi, self.now)  # a time-dependent policy: by the model time
            c = lo + (int(np.argmax(prob)) if prob.max() >= 1.0 else int(self.rng.choice(hi - lo, p=prob / prob.sum())))
        self._apply(s, int(self.mdp.code[c]), t_start, missing)

    def _decide_online(self, t_start: float) -> None:
        """A decision without a state space: the online controller's, or ``on_missing``'s."""
        codes = self.track.choices(self.m)
        code = self.ctl.decide(self.m, codes, self.rng)  # type: ignore[union-attr]
        if code is not None:
            self._apply(-1, code, t_start, False)
            return
        mode = self.opt.on_missing
        if mode == "error":
            raise Stop("missing", f"the policy has no decision for marking {self.marking_str()}")
        if mode == "wait":
            self.waiting = True
            self.log("decision", state=-1, marking=self.marking_str(), choice="wait", transition=None,
                     robots=[], latency_ms=0.0, missing=True)
            self.decisions += 1
            return
        self._apply(-1, codes[int(self.rng.integers(len(codes)))], t_start, True)

    def _apply(self, s: int, code: int, t_start: float, missing: bool, label: str | None = None) -> None:
        """Take choice ``code`` (a transition, the random switch or wait) in state ``s``; log it."""
        if code == WAIT:
            self.waiting = True
            self.decisions += 1
            self.log("decision", state=s, marking=self.marking_str(), choice="wait", transition=None, robots=[],
                     latency_ms=round((_time.perf_counter() - t_start) * 1e3, 3), missing=missing)
            return
        if code == RANDOM_SWITCH:
            self._record_choice(s, self._switch(s), "random switch", t_start, missing)
            return
        self._record_choice(s, code, label or self.net.transitions[code], t_start, missing)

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
        cands = self.track.switch_candidates(s, self.m)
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
            raise Stop(self.stop_request)
        if self.opt.until is not None and bool(self.opt.until.holds(self.m)):
            raise Stop("until")
        if self.opt.max_time is not None and self.now >= self.opt.max_time:
            raise Stop("max_time")
        if self._kind() == DEAD and not self.goals and not self.retry_at and not any(s == DONE for s in self.rstate):
            raise Stop("dead")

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
                halt: Stop | None = None
                for ev in events:  # every event is logged, also those after one that stops the run
                    try:
                        self._goal_event(ev)
                    except Stop as stop:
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
                    raise Stop("error", f"no progress at model time {self.now!r}: waits until {deadline!r} "
                                         f"bring no event and no time passes")
        except Stop as stop:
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
