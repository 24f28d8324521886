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
``rejected``, ``cancelled`` or ``lost``). A goal never outlives its timeout plus a bounded
wait: a backend that asked for a cancellation and hears nothing more within its cancel wait
ends the goal ``lost`` itself, with the cause in ``detail``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["ACCEPTED", "REJECTED", "FEEDBACK", "SUCCEEDED", "ABORTED", "CANCELLED", "LOST", "WARNING", "TERMINAL",
           "GoalRequest", "GoalEvent", "MISSING", "MISMATCH", "DUPLICATE", "ServerCheck", "Backend"]

# GoalEvent.kind values
ACCEPTED = "accepted"
REJECTED = "rejected"     # terminal: the server refused the goal
FEEDBACK = "feedback"
SUCCEEDED = "succeeded"   # terminal
ABORTED = "aborted"       # terminal: the server gave up
CANCELLED = "cancelled"   # terminal: cancelled at our request (timeout, pre-emption, shutdown)
LOST = "lost"             # terminal: the server disappeared, or the goal could not be sent
WARNING = "warning"       # not a goal's event (goal_id -1): a notice for the run log, in detail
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
    # the map coordinates (x, y) of the node the robot leaves (the place's ``<from>`` binding),
    # when the map gives them: ROS 2 faces a goal's PoseStamped from here to its position
    origin: tuple[float, float] | None = None


@dataclass(frozen=True)
class GoalEvent:
    """Something that happened to a goal. ``result`` holds the result message's fields as
    plain data for ``succeeded`` / ``aborted`` (when the server sent one), ``feedback`` the
    feedback's fields; ``detail`` a human-readable reason (rejections, losses; the message of a
    ``warning``); ``uuid`` the robot-side goal id (32 hex digits) on ``accepted``, where the
    backend has one (ROS 2: the action protocol's goal UUID), so that a later run can cancel it.
    """

    goal_id: int
    kind: str
    time: float                      # model time at which the backend saw it
    result: dict[str, Any] | None = None
    feedback: dict[str, Any] | None = None
    detail: str = ""
    uuid: str = ""


# ServerCheck.problem values
MISSING = "missing"       # no server of that name answered in time
MISMATCH = "type"         # a server of that name exists, of another action type
DUPLICATE = "duplicate"   # more than one server offers that name


@dataclass(frozen=True)
class ServerCheck:
    """Preflight result for one (server, action type) pair: ``ok``, or the ``problem``
    (:data:`MISSING`, :data:`MISMATCH`, :data:`DUPLICATE`) with ``detail`` saying what was
    found and ``nodes`` the nodes offering the name (fully qualified, one per server)."""

    server: str
    action_type: str
    ok: bool
    detail: str = ""
    problem: str = ""
    nodes: tuple[str, ...] = ()

    @property
    def message(self) -> str:
        """One line for the user (no trailing period)."""
        if self.ok:
            return f"action server {self.server} ({self.action_type}) is available"
        if self.problem in (MISMATCH, DUPLICATE):
            return self.detail
        return (f"action server {self.server} ({self.action_type}) is not available: "
                f"{self.detail or 'no answer'}")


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

    def cancel_previous(self, goals: list[tuple[str, str, str]]) -> None:
        """Cancel goals a previous executor left running: ``(server, action type, uuid hex)``
        per goal (the ``uuid`` of its ``accepted`` event). Sends one cancel request per goal
        and waits, bounded by the backend's cancel wait, for the answers; ids the servers do
        not know (or goals that already ended) are ignored. Emits no events (these goals are
        not this run's). Returns when every answer came or the wait is over."""

    def publish_state(self, state_json: str) -> None:
        """Publish the executor's state after an event (ROS: the ``~/state`` topic)."""

    def close(self) -> None:
        """Release every resource. Called once, after all goals have ended."""
