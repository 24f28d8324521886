"""Reading execution configs (``kind: execution``, YAML or TOML) against a net.

::

    kind: execution
    robots:
      - {id: inspector_1, namespace: /inspector_1, class: inspector, place: Center_InspectorHigh}
    activities:
      - place: "InspectorNav_<from>_<to>_<battery>"    # the mission's own pattern
        server: navigate_to_pose                         # under the robot's namespace
        type: nav2_msgs/action/NavigateToPose
        goal: {pose: {header: {frame_id: map}, pose: {position: {x: "<to.x>", y: "<to.y>"}}}}
        timeout: 300            # model time units (seconds at --time-scale 1)
        retries: 1
        on_failure: stop        # or {fire: TRANSITION} (placeholders allowed)
        outcome: {field: battery_level, cases: {low: "BatteryDrop_*", high: "BatteryKeep_*"}}
    timers: ["ChargerIdle_*"]   # robot places whose timed transitions run on the clock
    ros: {lost_after: 10}       # wall seconds a server may be unreachable (default 3; Wi-Fi: more)

Patterns: ``<name>`` placeholders match the bindings ``compose`` recorded for each place (its
template and values, kept in net.json's provenance); for a place without a recorded origin
(hand-written nets) they match any non-empty text; ``*`` and ``?`` are globs. The first
activity matching a place decides. Every check names ``file:line:col``: unknown places,
classes or transitions, robots that do not give the net's initial marking, places with a
timed transition no activity or timer covers, placeholders a goal cannot fill.
"""

from __future__ import annotations

import hashlib
import re
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution.plan import (ON_FAILURE_STOP, PLACEHOLDER, Activity, ExecutionPlan, Outcome, Robot,
                                      fill, lookup, placeholders)
from gspnr_cli.io.source import Source, load
from gspnr_cli.model.net import RANDOM, RESOURCE, ROBOT, TIMED, Net
from gspnr_cli.planning.reachability import StateSpace

__all__ = ["ExecutionFile", "load_execution", "execution_from_source", "check_interfaces", "servers_of_config", "KIND"]

KIND = "execution"
RUNTIME = ("robot", "namespace", "place", "transition", "mean")
_NS = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_TYPE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*/action/[A-Z][A-Za-z0-9]*$")
Text = Annotated[str, Field(min_length=1)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class RobotEntry(_Model):
    """One robot of the team."""

    id: Text = Field(description="The robot's name in logs and reports (unique).")
    namespace: Text = Field(description="Its ROS namespace, e.g. /jackal_1 (unique): action servers are "
                                        "resolved under it.")
    robot_class: Optional[Text] = Field(None, alias="class", description="Robot class (default: the net's "
                                                                          "only class).")
    place: Text = Field(description="The place the robot starts in (the net's initial marking).")


class FireOnFailure(_Model):
    fire: Text = Field(description="A transition to fire when the goal failed for good (placeholders allowed).")


class OutcomeEntry(_Model):
    """Pick the branch of the random switch that follows from a field of the goal's result."""

    field: Text = Field(description="Dotted path in the result message, e.g. battery.level.")
    cases: dict[str, Text] = Field(min_length=1, description="Result value (as text) -> glob over the "
                                                             "switch's random transitions.")


class ActivityEntry(_Model):
    """The ROS 2 action robots run while in the places ``place`` matches."""

    place: Text = Field(description="Place pattern: <placeholders> from the mission, or globs.")
    server: Text = Field(description="Action server name, relative to the robot's namespace ('/...': absolute).")
    action_type: Text = Field(alias="type", description="ROS interface, package/action/Name.")
    success: Optional[Text] = Field(None, description="The timed transition a succeeded goal fires, where the place "
                                                      "has several (placeholders allowed); the others fire only "
                                                      "as on_failure.")
    goal: dict[str, Any] = Field(default_factory=dict, description="Goal message fields; strings may hold "
                                                                   "placeholders (<to.x>, <mean>, <robot>...).")
    timeout: Optional[Annotated[float, Field(gt=0, allow_inf_nan=False)]] = Field(
        None, description="Model time after which the goal is cancelled and counts as failed.")
    retries: Annotated[int, Field(ge=0, le=100)] = 0
    feedback: bool = Field(False, description="Log the goals' feedback (at most one message per goal per wall "
                                              "second); only then does the executor subscribe to the "
                                              "action's feedback topic.")
    on_failure: Union[Literal["stop"], FireOnFailure] = "stop"
    outcome: Optional[OutcomeEntry] = None


class RosEntry(_Model):
    """ROS 2 settings of the run (the ros2 backend; the executor node's ROS parameters, given with
    ``--ros-args -p NAME:=VALUE``, override them)."""

    lost_after: Optional[Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)]] = Field(
        None, description="Wall seconds a robot's action server may be unreachable before its goals count as "
                          "lost (default 3; raise it for robots on Wi-Fi).")


class ExecutionFile(_Model):
    """How a net's robots are driven: who they are and which action each place runs."""

    kind: Literal["execution"] = Field(KIND, description="Always 'execution'.")
    name: Optional[Text] = None
    robots: Annotated[list[RobotEntry], Field(min_length=1)]
    activities: list[ActivityEntry] = Field(default_factory=list)
    timers: list[Text] = Field(default_factory=list, description="Robot places whose timed transitions are "
                                                                 "sampled on the clock (no goal is sent).")
    ros: Optional[RosEntry] = Field(None, description="ROS 2 settings (ros2 backend): lost_after.")


def load_execution(path: str, net: Net, ss: StateSpace | None) -> ExecutionPlan:
    """Parse an execution config and resolve it against ``net`` (whose markings are ``ss``)."""
    return execution_from_source(load(path), net, ss)


def execution_from_source(source: Source, net: Net, ss: StateSpace | None) -> ExecutionPlan:
    data = source.data
    if not isinstance(data, dict) or not data:
        raise source.error((), f"not an execution config: expected a mapping with 'kind: {KIND}' and 'robots:'")
    if "kind" in data and data["kind"] != KIND:
        raise source.error(("kind",), f"kind: expected '{KIND}' for an execution config (got {data['kind']!r})")
    try:
        model = ExecutionFile.model_validate(data)
    except ValidationError as exc:
        from gspnr_cli.io import validation_errors

        raise validation_errors(exc, source, ExecutionFile) from None
    return _Resolver(source, net, ss).plan(model)


class _Resolver:
    def __init__(self, source: Source, net: Net, ss: StateSpace | None):
        self.src, self.net, self.ss = source, net, ss
        prov = net.provenance or {}
        self.origins: dict[str, dict] = (prov.get("origins") or {}).get("places") or {}
        self.nodes: dict[str, dict] = (prov.get("map") or {}).get("nodes") or {}
        self.robot_places = [p for p in range(net.n_places) if net.role[p] == ROBOT]
        if ss is not None:
            marked = ss.markings.max(axis=0) if ss.n_states else np.zeros(net.n_places)
            fired = set(np.unique(ss.trans).tolist())
        else:  # no state space (a net too large to enumerate): what the net's structure allows
            marked = np.asarray(net.initial) + np.asarray(net.post.sum(axis=0)).ravel()
            fired = set(range(net.n_transitions))
        self.marked = {int(p) for p in np.flatnonzero(marked > 0)}
        pre = net.pre.tocsc()
        self.timed_out: dict[int, list[int]] = {}
        for p in range(net.n_places):
            ts = pre.indices[pre.indptr[p]:pre.indptr[p + 1]]
            self.timed_out[p] = [int(t) for t in ts if net.kind[t] == TIMED and int(t) in fired]

    def err(self, loc: tuple, msg: str) -> GspnrError:
        return self.src.error(loc, msg)

    def plan(self, model: ExecutionFile) -> ExecutionPlan:
        robots = self._robots(model)
        timers = self._timers(model)
        activities = self._activities(model, timers)
        uncovered = [p for p in sorted(self.marked) if self.net.role[p] == ROBOT and self.timed_out[p]
                     and p not in activities and p not in timers]
        if uncovered:
            p = uncovered[0]
            more = f" (and {len(uncovered) - 1} more places)" if len(uncovered) > 1 else ""
            raise self.err(("activities",), f"robots in place '{self.net.places[p]}' run timed transition "
                                            f"'{self.net.transitions[self.timed_out[p][0]]}', but no activity "
                                            f"or timer covers the place{more}")
        name = model.name or (self.src.name.rsplit("/", 1)[-1].rsplit(".", 1)[0])
        return ExecutionPlan(name=name, robots=robots, activities=activities, timers=frozenset(timers),
                             nodes=self.nodes, path=self.src.name,
                             sha256=hashlib.sha256(self.src.text.encode("utf-8")).hexdigest(),
                             lost_after=model.ros.lost_after if model.ros else None)

    # --- robots

    def _robots(self, model: ExecutionFile) -> tuple[Robot, ...]:
        net = self.net
        classes = sorted({c for p, c in enumerate(net.place_class) if net.role[p] == ROBOT})
        ids: dict[str, int] = {}
        spaces: dict[str, int] = {}
        out = []
        for i, r in enumerate(model.robots):
            loc = ("robots", i)
            if r.id in ids:
                raise self.err(loc + ("id",), f"robot id '{r.id}' is given twice (robots {ids[r.id] + 1} and {i + 1})")
            ids[r.id] = i
            ns = r.namespace if r.namespace.startswith("/") else "/" + r.namespace
            if not _NS.match(ns):
                raise self.err(loc + ("namespace",), f"robot '{r.id}': namespace '{r.namespace}' is not a valid "
                                                     f"ROS namespace (e.g. /jackal_1)")
            if ns in spaces:
                raise self.err(loc + ("namespace",), f"robot '{r.id}': namespace '{ns}' is already robot "
                                                     f"{spaces[ns] + 1}'s: a namespace is a robot's identity")
            spaces[ns] = i
            cls = r.robot_class
            if cls is None:
                if len(classes) != 1:
                    raise self.err(loc, f"robot '{r.id}' needs a class (the net has several: {', '.join(classes)})")
                cls = classes[0]
            elif cls not in classes:
                raise self.err(loc + ("class",), f"robot '{r.id}': unknown robot class '{cls}' "
                                                 f"(the net's: {', '.join(classes) or 'none'})")
            p = net.place_index.get(r.place)
            if p is None:
                raise self.err(loc + ("place",), f"robot '{r.id}': unknown place '{r.place}'{_close(r.place, net.places)}")
            if net.role[p] == RESOURCE:
                raise self.err(loc + ("place",), f"robot '{r.id}': place '{r.place}' is a resource place, not a "
                                                 f"robot's")
            if net.place_class[p] != cls:
                raise self.err(loc + ("place",), f"robot '{r.id}' of class '{cls}' cannot start in place "
                                                 f"'{r.place}' (a {net.place_class[p]} place)")
            out.append(Robot(r.id, ns, cls, p))
        counts = np.bincount([r.place for r in out], minlength=net.n_places)
        for p in self.robot_places:
            if counts[p] != net.initial[p]:
                raise self.err(("robots",), f"the robots put {int(counts[p])} in place '{net.places[p]}', the "
                                            f"net's initial marking has {int(net.initial[p])} there")
        return tuple(out)

    # --- patterns

    def _match(self, pattern: str) -> list[tuple[int, dict[str, str]]]:
        """Robot places the pattern matches, with the bindings of each."""
        keys = [m.group(1) for m in PLACEHOLDER.finditer(pattern)]
        rx = _regex(pattern)
        out = []
        for p in self.robot_places:
            name = self.net.places[p]
            origin = self.origins.get(name)
            if keys and origin is not None:
                b = origin.get("bindings") or {}
                if all(k in b for k in keys) and PLACEHOLDER.sub(lambda m: b[m.group(1)], pattern) == name:
                    out.append((p, dict(b)))
                    continue
                if all(k in b for k in keys):
                    continue
            m = rx.fullmatch(name)
            if m:
                b = dict(origin.get("bindings") or {}) if origin else {}
                b.update({k: v for k, v in m.groupdict().items()})
                out.append((p, {_unslot(k): v for k, v in b.items()}))
        return out

    def _timers(self, model: ExecutionFile) -> set[int]:
        out: set[int] = set()
        for i, pat in enumerate(model.timers):
            hits = [p for p, _ in self._match(pat)]
            if not hits:
                raise self.err(("timers", i), f"timer '{pat}' matches no robot place{_close(pat, self.net.places)}")
            out.update(hits)
        return out

    def _activities(self, model: ExecutionFile, timers: set[int]) -> dict[int, Activity]:
        out: dict[int, Activity] = {}
        for i, a in enumerate(model.activities):
            loc = ("activities", i)
            if not _TYPE.match(a.action_type):
                raise self.err(loc + ("type",), f"activity '{a.place}': type '{a.action_type}' is not an action "
                                                f"type name (package/action/Name, e.g. nav2_msgs/action/NavigateToPose)")
            hits = self._match(a.place)
            if not hits:
                raise self.err(loc + ("place",), f"activity '{a.place}' matches no robot place"
                                                 f"{_close(a.place, self.net.places)}")
            for p, b in hits:
                if p in out or p in timers:
                    continue
                name = self.net.places[p]
                ts = self.timed_out[p]
                if not ts:
                    if p in self.marked:
                        raise self.err(loc + ("place",), f"activity '{a.place}': robots in place '{name}' wait for "
                                                         f"a decision (no timed transition leaves it): give it no "
                                                         f"activity")
                    continue
                t = self._success(loc, a, p, ts, b)
                self._check_goal(loc, a, p, t, b)
                out[p] = Activity(place=p, transition=t, label=a.place, server=a.server, action_type=a.action_type,
                                  goal=a.goal, bindings=b, mean=1.0 / float(self.net.rate[t]), timeout=a.timeout,
                                  retries=a.retries, on_failure=self._on_failure(loc, a, p, b),
                                  outcome=self._outcome(loc, a), robot_class=self.net.place_class[p],
                                  feedback=a.feedback)
        return out

    def _success(self, loc: tuple, a: ActivityEntry, p: int, ts: list[int], b: dict[str, str]) -> int:
        """The timed transition a goal's success fires: the place's only one, or the one ``success`` names."""
        name = self.net.places[p]
        if a.success is None:
            if len(ts) > 1:
                raise self.err(("activities",) + loc[1:2] + ("place",),
                               f"activity '{a.place}': place '{name}' has {len(ts)} timed transitions "
                               f"({', '.join(self.net.transitions[t] for t in ts)}): say which one a succeeded "
                               f"goal fires with 'success:' (the others fire only as on_failure)")
            return ts[0]
        want = PLACEHOLDER.sub(lambda m: b.get(m.group(1), m.group(0)), a.success)
        hit = [t for t in ts if self.net.transitions[t] == want]
        if not hit:
            raise self.err(loc + ("success",), f"activity '{a.place}': success transition '{want}' is not a timed "
                                               f"transition leaving place '{name}' (those: "
                                               f"{', '.join(self.net.transitions[t] for t in ts)})")
        return hit[0]

    def _check_goal(self, loc: tuple, a: ActivityEntry, p: int, t: int, b: dict[str, str]) -> None:
        values = {k: "x" for k in RUNTIME}
        values.update(b)
        for name, attr in placeholders(a.goal):
            try:
                lookup(name, attr, values, b, self.nodes)
            except KeyError:
                what = f"<{name}.{attr}>" if attr else f"<{name}>"
                if attr and name in b:
                    why = f"map node '{b[name]}' has no attribute '{attr}' (the map gives x, y to nodes)"
                elif attr:
                    why = f"'{name}' is not a binding of place '{self.net.places[p]}'"
                else:
                    why = (f"place '{self.net.places[p]}' binds {', '.join(sorted(b)) or 'nothing'}; "
                           f"also known: {', '.join(RUNTIME)}")
                raise self.err(loc + ("goal",), f"activity '{a.place}': goal placeholder {what} cannot be "
                                                f"filled: {why}") from None
        fill(a.goal, {**values}, b, self.nodes)

    def _on_failure(self, loc: tuple, a: ActivityEntry, p: int, b: dict[str, str]) -> int:
        if a.on_failure == "stop":
            return ON_FAILURE_STOP
        raw = a.on_failure.fire
        name = PLACEHOLDER.sub(lambda m: b.get(m.group(1), m.group(0)), raw)
        t = self.net.transition_index.get(name)
        if t is None:
            raise self.err(loc + ("on_failure", "fire"), f"activity '{a.place}': on_failure transition '{name}' "
                                                         f"does not exist{_close(name, self.net.transitions)}")
        if self.net.pre[t, p] == 0:
            raise self.err(loc + ("on_failure", "fire"), f"activity '{a.place}': on_failure transition '{name}' "
                                                         f"does not take robots from place '{self.net.places[p]}'")
        return t

    def _outcome(self, loc: tuple, a: ActivityEntry) -> Outcome | None:
        if a.outcome is None:
            return None
        import fnmatch

        cases = {}
        randoms = [t for t in range(self.net.n_transitions) if self.net.kind[t] == RANDOM]
        for value, pat in a.outcome.cases.items():
            hits = frozenset(t for t in randoms if fnmatch.fnmatchcase(self.net.transitions[t], pat))
            if not hits:
                raise self.err(loc + ("outcome", "cases", value), f"activity '{a.place}': outcome case '{value}': "
                                                                  f"'{pat}' matches no random transition")
            cases[value] = hits
        return Outcome(a.outcome.field, cases)


def _regex(pattern: str) -> re.Pattern:
    """A place pattern as a regex: placeholders match non-empty text (the same name the same
    text), ``*`` any text, ``?`` one character."""
    parts, seen, pos = [], set(), 0
    for m in PLACEHOLDER.finditer(pattern):
        parts.append(_glob(pattern[pos:m.start()]))
        k = "p_" + m.group(1)
        parts.append(f"(?P={k})" if k in seen else f"(?P<{k}>.+?)")
        seen.add(k)
        pos = m.end()
    parts.append(_glob(pattern[pos:]))
    return re.compile("".join(parts))


def _unslot(k: str) -> str:
    return k[2:] if k.startswith("p_") else k


def _glob(text: str) -> str:
    return "".join(".*" if c == "*" else "." if c == "?" else re.escape(c) for c in text)


def _close(name: str, names: tuple[str, ...]) -> str:
    from gspnr_cli.model.names import did_you_mean

    return did_you_mean(name, names)





def check_interfaces(source: Source, plan: ExecutionPlan, net: Net) -> bool:
    """Check each activity's action type and goal against the installed ROS interfaces: the
    type exists (else "did you mean" among its package's actions) and the goal, filled as
    ``execute`` fills it for the first robot of the class, is a valid goal message of it.

    Returns False, checking nothing, when the ROS interface support (``rosidl_parser``) is
    not installed; raises :class:`GspnrError` at the activity's ``type`` or ``goal``."""
    try:
        import rosidl_parser  # noqa: F401 - only whether it is there
    except ImportError:
        return False
    from gspnr_cli.execution.rosenv import goal_message, import_action

    entries = source.data.get("activities") if isinstance(source.data, dict) else None
    index = {e.get("place"): i for i, e in enumerate(entries or []) if isinstance(e, dict)}
    done: set[tuple[str, str]] = set()
    for a in plan.activities.values():
        loc = ("activities", index.get(a.label, 0))
        label = f"activity '{a.label}'"
        if (a.label, a.action_type) not in done:
            try:
                cls = import_action(a.action_type)
            except GspnrError as e:
                raise source.error(loc + ("type",), f"{label}: {e.message}{_close_action(a.action_type)}") from None
            done.add((a.label, a.action_type))
        robot = next((r for r in plan.robots if r.cls == a.robot_class), None)
        if robot is None:
            continue
        request = plan.request(0, robot, a, net.places[a.place], net.transitions[a.transition])
        try:
            goal_message(cls, request.goal, a.action_type)
        except GspnrError as e:
            raise source.error(loc + ("goal",), f"{label}: {e.message}{_close_field(cls, e.message)}") from None
    return True


def _close_field(action_cls, message: str) -> str:
    """`` (did you mean 'order'?)`` for a goal field that does not exist (top-level or nested)."""
    m = re.match(r"goal field '([^']+)' does not exist", message)
    if not m:
        return ""
    *path, name = m.group(1).split(".")
    cls = action_cls.Goal
    for part in path:  # down the nested messages (their classes from the fields' types)
        typ = cls.get_fields_and_field_types().get(part, "")
        pkg, _, short = typ.partition("/")
        try:
            import importlib

            cls = getattr(importlib.import_module(f"{pkg}.msg"), short)
        except Exception:  # noqa: BLE001 - no suggestion then
            return ""
    return _close(name, tuple(cls.get_fields_and_field_types()))


def _close_action(name: str) -> str:
    """`` (did you mean 'pkg/action/Name'?)`` among the actions of ``name``'s package, or ''."""
    import importlib

    package = name.split("/")[0]
    try:
        module = importlib.import_module(f"{package}.action")
    except Exception:  # noqa: BLE001 - no package, no suggestion
        return ""
    actions = [f"{package}/action/{k}" for k, v in vars(module).items()
               if isinstance(v, type) and all(hasattr(v, x) for x in ("Goal", "Result", "Feedback"))]
    return _close(name, tuple(actions))


def servers_of_config(path: str, plan: ExecutionPlan | None = None) -> list[tuple[str, str, str]]:
    """``(server, action type, robot id)`` of every action server a config's robots use.

    With a ``plan`` (the config resolved against its net) only the activities of each robot's
    class; without, every activity for every robot (a mock serves them all)."""
    if plan is not None:
        out = {(plan.server_of(r, a), a.action_type, r.id) for r in plan.robots for a in plan.activities.values()
               if a.robot_class == r.cls}
        return sorted(out)
    source = load(path)
    if not isinstance(source.data, dict):
        raise source.error((), "not an execution config")
    try:
        model = ExecutionFile.model_validate(source.data)
    except ValidationError as exc:
        from gspnr_cli.io import validation_errors

        raise validation_errors(exc, source, ExecutionFile) from None
    out = set()
    for i, r in enumerate(model.robots):
        ns = r.namespace if r.namespace.startswith("/") else "/" + r.namespace
        if not _NS.match(ns):
            raise source.error(("robots", i, "namespace"), f"robot '{r.id}': namespace '{r.namespace}' is not a "
                                                           f"valid ROS namespace")
        for a in model.activities:
            server = a.server if a.server.startswith("/") else ns.rstrip("/") + "/" + a.server
            out.add((server, a.action_type, r.id))
    return sorted(out)
