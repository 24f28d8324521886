"""What a run is given, what it keeps and what it returns (``docs/execution.md``).

- :class:`ExecuteOptions`: how a run goes and when it stops;
- :class:`ExecutionState` (with :class:`PriorGoal`): what the executor knows at one moment, as a
  resumed run (``--resume``) rebuilds it from the log;
- :class:`RunResult`: how a run ended (``exit_code``: :data:`STOP_EXIT_CODES`);
- :class:`ActiveGoal` and :class:`Stop`: a goal in flight and the exception that ends a run,
  inside the executor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gspnr_cli.model.predicates import Predicate

__all__ = ["ON_MISSING", "STOP_EXIT_CODES", "ExecuteOptions", "PriorGoal", "ExecutionState", "RunResult",
           "ActiveGoal", "Stop"]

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
class ActiveGoal:
    """A goal in flight: who, for which place, transition and firing group, which attempt, when
    it was sent and its deadline (model time)."""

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


class Stop(Exception):
    """Raised inside a run to end it with ``reason`` (a :data:`STOP_EXIT_CODES` key or a normal
    end such as ``max_time``) and an optional message."""


    def __init__(self, reason: str, message: str = ""):
        super().__init__(message or reason)
        self.reason = reason
        self.message = message
