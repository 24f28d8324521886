"""The interface between the executor core and the robots it drives.

The core (:mod:`gspnr_cli.execution.executor`) decides, one event at a time, which goal each
robot runs; a backend carries goals to robots and reports what happens to them. Two backends
implement it: :mod:`gspnr_cli.execution.sim` (in-process robots on a virtual clock) and
:mod:`gspnr_cli.execution.ros2` (ROS 2 action servers through rclpy).

Time: ``now()`` is *model* time (the net's time unit). A backend maps it to its own clock:
the ROS 2 backend as ``wall seconds x time_scale``; the sim backend keeps a virtual clock.

Goals are sent asynchronously: :meth:`Backend.send_goal` returns at once and what happens
next arrives as :class:`GoalEvent` values from :meth:`Backend.wait`, in the order they
happened. Every goal ends with exactly one terminal event (``succeeded``, ``aborted``,
``rejected``, ``cancelled`` or ``lost``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

# GoalEvent.kind values
ACCEPTED = "accepted"
REJECTED = "rejected"     # terminal: the server refused the goal
FEEDBACK = "feedback"
SUCCEEDED = "succeeded"   # terminal
ABORTED = "aborted"       # terminal: the server gave up
CANCELLED = "cancelled"   # terminal: cancelled at our request (timeout, pre-emption, shutdown)
LOST = "lost"             # terminal: the server disappeared, or the goal could not be sent
TERMINAL = frozenset({REJECTED, SUCCEEDED, ABORTED, CANCELLED, LOST})


@dataclass(frozen=True)
class GoalRequest:
    """One goal for one robot.

    ``server`` is the fully resolved action server name (the robot's namespace applied),
    ``action_type`` a ROS interface name ``package/action/Name``, ``goal`` the goal message's
    fields as plain data (nested dicts, lists, numbers, strings). ``place`` and ``robot`` say
    what the goal is for (logging, the sim backend's durations); ``mean`` is the model's mean
    duration of the activity (1 / rate of the place's timed transition), in model time.
    """

    goal_id: int
    robot: str
    namespace: str
    place: str
    transition: str
    server: str
    action_type: str
    goal: dict[str, Any]
    mean: float
    group: int = -1   # goals sent together for one firing of a cooperative transition share it


@dataclass(frozen=True)
class GoalEvent:
    """Something that happened to a goal. ``result`` holds the result message's fields as
    plain data for ``succeeded`` / ``aborted`` (when the server sent one), ``feedback`` the
    feedback's fields; ``detail`` a human-readable reason (rejections, losses)."""

    goal_id: int
    kind: str
    time: float                      # model time at which the backend saw it
    result: dict[str, Any] | None = None
    feedback: dict[str, Any] | None = None
    detail: str = ""


@dataclass(frozen=True)
class ServerCheck:
    """Preflight result for one (server, action type) pair."""

    server: str
    action_type: str
    ok: bool
    detail: str = ""


class Backend(Protocol):
    """What the executor needs from a backend."""

    def preflight(self, requests: list[GoalRequest], timeout: float) -> list[ServerCheck]:
        """Check, before any goal is sent, that every action type imports, that every goal
        builds a valid message of its type, and that every server answers within ``timeout``
        wall seconds. Returns one check per distinct (server, type); sends nothing."""

    def now(self) -> float:
        """Current model time."""

    def send_goal(self, request: GoalRequest) -> None:
        """Send a goal; returns at once. Its events arrive through :meth:`wait`."""

    def cancel_goal(self, goal_id: int) -> None:
        """Ask for a goal's cancellation; a ``cancelled`` event (or the goal's own terminal
        event, if it ended first) follows."""

    def wait(self, until: float | None) -> list[GoalEvent]:
        """Block until at least one event is available or model time reaches ``until``
        (``None``: no deadline); return the events available, oldest first (possibly none,
        at the deadline). The sim backend advances its virtual clock here."""

    def publish_state(self, state_json: str) -> None:
        """Publish the executor's state after an event (ROS: the ``~/state`` topic)."""

    def close(self) -> None:
        """Release every resource. Called once, after all goals have ended."""
