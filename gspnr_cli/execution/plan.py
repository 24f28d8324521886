"""What an execution config says, resolved against one net: the robots, the activity of each
place in which robots *do* something, and the places whose timed transitions run on the clock.

Plain data (the file format and its checks live in :mod:`gspnr_cli.execution.config`). A goal is
made from an activity's goal template for one robot at one place: :meth:`ExecutionPlan.request`.

Goal templates are plain data whose strings may hold placeholders:

- ``<robot>``, ``<namespace>``, ``<place>``, ``<transition>``, ``<mean>`` (the model's mean
  duration ``1/rate`` of the place's timed transition);
- the bindings of the place's pattern (``<from>``, ``<to>``, ``<battery>``, ...);
- ``<b.x>``, ``<b.y>``: an attribute of the map node bound to ``b`` (``<to.x>``).

A string that is exactly one placeholder takes the value's type (``"<to.x>"`` -> ``3.5``); a
number that is a whole number becomes an int (``<mean>`` of 90.0 -> 90). Placeholders inside
longer strings are replaced by their text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from gspnr_cli.execution.backend import GoalRequest

__all__ = ["PLACEHOLDER", "ON_FAILURE_STOP", "Robot", "Outcome", "Activity", "ExecutionPlan", "lookup", "fill",
           "placeholders"]

PLACEHOLDER = re.compile(r"<([A-Za-z0-9_]+)(?:\.([A-Za-z0-9_]+))?>")
ON_FAILURE_STOP = -1  # Activity.on_failure: stop the run (else a transition index to fire)


@dataclass(frozen=True)
class Robot:
    """One robot: its id, ROS namespace (its identity), class and starting place index."""

    id: str
    namespace: str
    cls: str
    place: int


@dataclass(frozen=True)
class Outcome:
    """How a goal's result picks the branch of the random switch that follows.

    ``field`` is a dotted path in the result; ``cases`` maps its value (as text) to the
    transitions (indices) the switch may take; a value without a case falls back to the
    switch's weights."""

    field: str
    cases: dict[str, frozenset[int]]


@dataclass(frozen=True)
class Activity:
    """The ROS 2 action robots run in one place; its success fires ``transition``."""

    place: int
    transition: int
    label: str                  # the config's place pattern (reports group by it)
    server: str                 # relative to the robot's namespace, or absolute ('/...')
    action_type: str
    goal: Any                   # the goal template (plain data with placeholders)
    bindings: dict[str, str]
    mean: float
    timeout: float | None = None  # model time
    retries: int = 0
    on_failure: int = ON_FAILURE_STOP
    outcome: Outcome | None = None
    robot_class: str = "robot"
    feedback: bool = False      # log the goals' feedback (only then does ROS 2 subscribe to it)


@dataclass(frozen=True)
class ExecutionPlan:
    """A config resolved against a net (see the module docstring)."""

    name: str
    robots: tuple[Robot, ...]
    activities: dict[int, Activity]       # place index -> activity
    timers: frozenset[int]                # robot places whose timed transitions run on the clock
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)  # map node -> attributes
    path: str = ""
    sha256: str = ""
    lost_after: float | None = None       # ros2: wall seconds a server may be unreachable (None: default)

    def server_of(self, robot: Robot, activity: Activity) -> str:
        if activity.server.startswith("/"):
            return activity.server
        return (robot.namespace.rstrip("/") + "/" + activity.server) if robot.namespace != "/" \
            else "/" + activity.server

    def request(self, goal_id: int, robot: Robot, activity: Activity, place_name: str,
                transition_name: str, group: int | None = None) -> GoalRequest:
        values: dict[str, Any] = dict(activity.bindings)
        values.update(robot=robot.id, namespace=robot.namespace, place=place_name,
                      transition=transition_name, mean=activity.mean)
        goal = fill(activity.goal, values, activity.bindings, self.nodes)
        return GoalRequest(goal_id=goal_id, robot=robot.id, namespace=robot.namespace, place=place_name,
                           transition=transition_name, server=self.server_of(robot, activity),
                           action_type=activity.action_type, goal=goal, mean=activity.mean,
                           group=goal_id if group is None else group,
                           origin=self.origin(activity))

    def origin(self, activity: Activity) -> tuple[float, float] | None:
        """The x, y of the map node bound to ``from`` (where a navigation starts), if any."""
        node = self.nodes.get(activity.bindings.get("from", ""), {})
        x, y = node.get("x"), node.get("y")
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) \
                and not isinstance(x, bool) and not isinstance(y, bool):
            return float(x), float(y)
        return None


def _number(v: Any) -> Any:
    """A float that is a whole number (within rounding) as an int; anything else as it is."""
    if isinstance(v, float) and abs(v - round(v)) <= 1e-9 * max(1.0, abs(v)):
        return int(round(v))
    return v


def lookup(name: str, attr: str | None, values: dict[str, Any], bindings: dict[str, str],
           nodes: dict[str, dict[str, Any]]) -> Any:
    """The value of one placeholder; KeyError when it has none."""
    if attr is None:
        return values[name]
    node = bindings[name]
    return nodes[node][attr]


def fill(template: Any, values: dict[str, Any], bindings: dict[str, str],
         nodes: dict[str, dict[str, Any]]) -> Any:
    """The template with every placeholder replaced (see the module docstring)."""
    if isinstance(template, dict):
        return {k: fill(v, values, bindings, nodes) for k, v in template.items()}
    if isinstance(template, list):
        return [fill(v, values, bindings, nodes) for v in template]
    if not isinstance(template, str) or "<" not in template:
        return template
    whole = PLACEHOLDER.fullmatch(template)
    if whole:
        return _number(lookup(whole.group(1), whole.group(2), values, bindings, nodes))
    return PLACEHOLDER.sub(lambda m: _text(lookup(m.group(1), m.group(2), values, bindings, nodes)), template)


def _text(v: Any) -> str:
    v = _number(v)
    return repr(v) if isinstance(v, float) else str(v)


def placeholders(template: Any) -> list[tuple[str, str | None]]:
    """Every placeholder of a goal template, in order."""
    if isinstance(template, dict):
        return [p for v in template.values() for p in placeholders(v)]
    if isinstance(template, list):
        return [p for v in template for p in placeholders(v)]
    if isinstance(template, str):
        return [(m.group(1), m.group(2)) for m in PLACEHOLDER.finditer(template)]
    return []
