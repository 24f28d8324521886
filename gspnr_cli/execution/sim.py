"""The ``sim`` backend: in-process robots on a virtual clock, no ROS.

A goal is accepted at once and succeeds after a duration drawn for its firing: exponential
with the activity's mean (``1/rate`` of the place's timed transition), or the transition's
distribution of a ``--durations`` file. The goals of one firing of a cooperative transition
(the same ``group``) share one duration, so a run follows the net's timing exactly.

``time_scale``: 0 runs as fast as possible (the clock jumps to the next event); a positive
value paces the clock against the wall (model time = wall seconds x time_scale).
Faults for tests and rehearsals: ``reject`` / ``abort`` probabilities per goal (an aborted goal
ends at a uniform point of its duration) and ``hang`` globs over server names (full name or
its last component): those goals never end until cancelled.
"""

from __future__ import annotations

import fnmatch
import heapq
import math
import threading
import time as _time
from typing import Any

import numpy as np

from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.execution.backend import (ABORTED, ACCEPTED, CANCELLED, REJECTED, SUCCEEDED, GoalEvent, GoalRequest,
                                         ServerCheck)

__all__ = ["SimBackend"]


class SimBackend:
    """See the module docstring."""

    def __init__(self, durations: Any = None, transition_index: dict[str, int] | None = None,
                 time_scale: float = 0.0, seed: int | None = None, reject: float = 0.0, abort: float = 0.0,
                 hang: tuple[str, ...] = (), spawn_key: tuple[int, ...] = ()):
        if not (time_scale >= 0 and math.isfinite(time_scale)):
            raise ParameterError("{} must be >= 0 and finite, got " + str(time_scale), "time_scale")
        for name, p in (("reject", reject), ("abort", abort)):
            if not 0.0 <= p <= 1.0:
                raise GspnrError(f"--{name} must be in [0, 1], got {p}")
        self.durations = durations
        self.tindex = transition_index or {}
        self.time_scale = float(time_scale)
        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,) + tuple(spawn_key)))
        self.reject, self.abort, self.hang = reject, abort, tuple(hang)
        self._now = 0.0
        self._wall0 = _time.monotonic()
        self._heap: list[tuple[float, int, GoalEvent]] = []
        self._seq = 0
        self._active: dict[int, GoalRequest] = {}
        self._last_group: tuple[int, float] | None = None
        self._wake = threading.Event()
        self.sent: list[GoalRequest] = []      # every goal request, in order (tests read it)
        self.cancelled: list[int] = []         # goal ids whose cancellation was asked
        self.states: int = 0                   # how many states were published

    # --- the Backend protocol

    def preflight(self, requests: list[GoalRequest], timeout: float) -> list[ServerCheck]:
        seen = {(r.server, r.action_type) for r in requests}
        return [ServerCheck(s, t, True) for s, t in sorted(seen)]

    def now(self) -> float:
        if self.time_scale > 0:
            return max(self._now, (_time.monotonic() - self._wall0) * self.time_scale)
        return self._now

    def send_goal(self, request: GoalRequest) -> None:
        self.sent.append(request)
        now = self.now()
        self._active[request.goal_id] = request
        if self.reject and self.rng.random() < self.reject:
            self._push(now, GoalEvent(request.goal_id, REJECTED, now, detail="rejected (simulated)"))
            return
        self._push(now, GoalEvent(request.goal_id, ACCEPTED, now))
        if self._hangs(request.server):
            return
        d = self._duration(request)
        if self.abort and self.rng.random() < self.abort:
            at = now + d * float(self.rng.random())
            self._push(at, GoalEvent(request.goal_id, ABORTED, at, detail="aborted (simulated)"))
            return
        self._push(now + d, GoalEvent(request.goal_id, SUCCEEDED, now + d, result={}))

    def cancel_goal(self, goal_id: int) -> None:
        self.cancelled.append(goal_id)
        if goal_id not in self._active:
            return
        now = self.now()
        self._heap = [e for e in self._heap if e[2].goal_id != goal_id or e[2].kind == ACCEPTED]
        heapq.heapify(self._heap)
        self._push(now, GoalEvent(goal_id, CANCELLED, now, detail="cancelled"))

    def wait(self, until: float | None) -> list[GoalEvent]:
        now = self._now = self.now()
        if not self._heap or self._heap[0][0] > now:
            nxt = self._heap[0][0] if self._heap else math.inf
            target = min(nxt, until if until is not None else math.inf)
            if math.isinf(target):
                raise GspnrError("the simulated run waits for an event that never comes (no goal in flight, "
                                 "no timed transition enabled)")
            if self.time_scale > 0:
                self._wake.wait(max(0.0, (target - now) / self.time_scale))
                self._wake.clear()
                self._now = max(self._now, min(target, self.now()))
            else:
                self._now = max(self._now, target)
        out = []
        while self._heap and self._heap[0][0] <= self._now:
            _, _, ev = heapq.heappop(self._heap)
            if ev.kind != ACCEPTED:
                self._active.pop(ev.goal_id, None)
            out.append(ev)
        return out

    def cancel_previous(self, goals: list[tuple[str, str, str]]) -> None:
        """A no-op: simulated robots do not outlive the executor that ran them."""

    def publish_state(self, state_json: str) -> None:
        self.states += 1

    def wake(self) -> None:
        self._wake.set()

    def close(self) -> None:
        pass

    # --- helpers

    def _push(self, at: float, ev: GoalEvent) -> None:
        heapq.heappush(self._heap, (at, self._seq, ev))
        self._seq += 1

    def _hangs(self, server: str) -> bool:
        last = server.rstrip("/").rsplit("/", 1)[-1]
        return any(fnmatch.fnmatchcase(server, h) or fnmatch.fnmatchcase(last, h) for h in self.hang)

    def _duration(self, req: GoalRequest) -> float:
        last = self._last_group
        if last is not None and last[0] == req.group:
            return last[1]  # another robot of the same firing (its goals are sent one after another)
        dist = None
        if self.durations is not None:
            dist = self.durations.dists.get(self.tindex.get(req.transition, -1))
        if dist is not None and dist.name != "exponential":
            d = float(dist.sample(self.rng, req.mean, 1)[0])
        else:
            d = float(self.rng.exponential(req.mean))
        self._last_group = (req.group, d)
        return d
