"""The executor as a ROS 2 citizen: diagnostics, services and a stamped state, on the ROS 2
backend's node (``docs/execution.md``, section "ROS interface").

On the backend's node (default ``/gspnr_executor``):

- ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``, every
  :data:`DIAGNOSTICS_PERIOD` s, and at once when the run ends): one status for the executor
  (``OK`` while running; ``WARN`` when decisions are paused or a robot's server is lost;
  ``ERROR`` after a run that ended on ``failure``, ``error`` or ``missing``) and one per robot
  (``idle`` at its place, ``busy`` with which goal, place and server, or ``lost`` with the
  cause, ``WARN``, until a later goal of that robot is accepted);
- services (``std_srvs/srv/Trigger``): ``~/pause`` (stop taking decisions; goals in flight go
  on, model time keeps running), ``~/resume_decisions`` and ``~/stop`` (a clean stop, as
  Ctrl-C: goals cancelled, the end logged; reason ``stopped``, exit code 0);
- ``~/state`` (``std_msgs/msg/String`` holding JSON, transient-local: latched): the executor's
  state after each event with ``stamp`` ({sec, nanosec}, the node's clock), ``run_id``,
  ``net_id``, ``net_name``, ``paused`` and ``end_reason`` (``null`` while running; the last
  message, with the end reason, stays latched);
- ``~/robots`` (``visualization_msgs/msg/MarkerArray``, transient-local, frame ``map``): the
  RViz view, after each event: per robot a sphere coloured by its state and a label, at its
  place's map node (:func:`place_positions`).

Everything a message holds is first built as plain data by the functions of this module
(:func:`robot_statuses`, :func:`executor_status`, :func:`stamped_state`,
:func:`place_positions`, :func:`robot_markers`), which need no ROS;
:class:`ExecutorNode` turns them into messages. rclpy and the message packages are imported
only when an :class:`ExecutorNode` is made.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from dataclasses import dataclass
from typing import Any, Protocol

from gspnr_cli.execution.backend import ACCEPTED, LOST, TERMINAL

log = logging.getLogger(__name__)

__all__ = ["DIAGNOSTICS_PERIOD", "Controls", "ExecutorNode", "RobotView", "executor_status",
           "place_positions", "robot_markers", "robot_statuses", "stamped_state"]

#: Seconds between two ``/diagnostics`` messages (1 Hz, as ROS diagnostic aggregators expect).
DIAGNOSTICS_PERIOD = 1.0

# diagnostic_msgs/msg/DiagnosticStatus levels (stable; spelled out so that the plain-data
# builders need no import)
OK, WARN, ERROR, STALE = 0, 1, 2, 3
_FAILED_ENDS = frozenset({"failure", "error", "missing"})

#: The end reason of a run stopped by the ``~/stop`` service.
STOP_REASON = "stopped"


class Controls(Protocol):
    """What the services drive (the :class:`~gspnr_cli.execution.executor.Executor`); every
    method must be safe to call from another thread."""

    paused: bool

    def pause(self) -> None: ...

    def resume_decisions(self) -> None: ...

    def request_stop(self, reason: str) -> None: ...


@dataclass
class RobotView:
    """What the node knows of one robot: its place (the executor's state), its current goal
    (the last one sent, until it ends) and why its last goal was lost (until a later one is
    accepted)."""

    id: str
    namespace: str
    place: str = ""
    goal: dict[str, Any] | None = None   # goal_id, place, server, transition, accepted
    lost: str = ""


def robot_statuses(robots: list[RobotView], node_name: str = "gspnr_executor") -> list[dict[str, Any]]:
    """One diagnostic status per robot, as plain data: ``level``, ``name``, ``message``,
    ``hardware_id`` (the robot's namespace) and ``values`` (key, value strings)."""
    out = []
    prefix = node_name.strip("/").replace("/", ".") or "gspnr_executor"
    for r in robots:
        values = [("robot", r.id), ("namespace", r.namespace), ("place", r.place)]
        if r.goal is not None:
            g = r.goal
            state = "busy"
            message = (f"busy: goal {g['goal_id']} at {g['place']} on {g['server']}"
                       + ("" if g.get("accepted") else " (not accepted yet)"))
            values += [("goal_id", str(g["goal_id"])), ("activity_place", g["place"]),
                       ("server", g["server"]), ("transition", g.get("transition", ""))]
        else:
            state = "idle"
            message = f"idle at {r.place}" if r.place else "idle"
        level = OK
        if r.lost:
            level = WARN
            message = f"lost: {r.lost}" + (f"; now {message}" if r.goal is not None else "")
            values.append(("lost", r.lost))
            state = "lost"
        values.insert(0, ("state", state))
        out.append({"level": level, "name": f"{prefix}: robot {r.id}", "message": message,
                    "hardware_id": r.namespace, "values": values})
    return out


def executor_status(robots: list[RobotView], *, paused: bool, attached: bool,
                    end_reason: str | None, state: dict[str, Any] | None, run_id: str = "",
                    net_id: str = "", node_name: str = "gspnr_executor") -> dict[str, Any]:
    """The executor's own diagnostic status, as plain data (see :func:`robot_statuses`)."""
    lost = [r.id for r in robots if r.lost]
    busy = sum(r.goal is not None for r in robots)
    if end_reason is not None:
        level = ERROR if end_reason in _FAILED_ENDS else OK
        message = f"run ended: {end_reason}"
    elif not attached:
        level, message = OK, "waiting for the run to start (preflight)"
    else:
        level, parts = OK, []
        if paused:
            level = WARN
            parts.append("decisions paused (~/resume_decisions to continue)")
        if lost:
            level = WARN
            parts.append(f"{len(lost)} robot(s) lost: {', '.join(lost)}")
        message = "; ".join(parts) or "running"
    values = [("run_id", run_id), ("net_id", net_id), ("paused", str(paused).lower()),
              ("end_reason", end_reason or ""), ("robots", str(len(robots))),
              ("busy", str(busy)), ("lost", str(len(lost)))]
    if state:
        values += [("model_time", str(state.get("time", ""))), ("reward", str(state.get("reward", "")))]
    prefix = node_name.strip("/").replace("/", ".") or "gspnr_executor"
    return {"level": level, "name": f"{prefix}: executor", "message": message,
            "hardware_id": node_name, "values": values}


#: Radius (m) of the circle on which the map's nodes are laid out when it gives no coordinates.
LAYOUT_RADIUS = 5.0
_COLORS = {"idle": (0.2, 0.8, 0.2), "busy": (0.2, 0.45, 1.0), "lost": (0.9, 0.15, 0.15)}


def _xy(attrs: Any) -> tuple[float, float] | None:
    if not isinstance(attrs, dict):
        return None
    x, y = attrs.get("x"), attrs.get("y")
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (x, y)):
        return float(x), float(y)
    return None


def place_positions(provenance: dict[str, Any] | None, places: list[str]) -> dict[str, tuple[float, float]]:
    """Where each robot place is on the map, in metres: the ``x``, ``y`` of the map node its
    composed binding names (``node``, ``at``, ``to`` or ``from``; between ``from`` and ``to``
    for a place of a move, at the midpoint), from the net's provenance (``compose``). A map
    without coordinates gets its nodes on a circle (:data:`LAYOUT_RADIUS`, by name). Places
    without a node are left out."""
    prov = provenance or {}
    nodes = (prov.get("map") or {}).get("nodes") or {}
    origins = (prov.get("origins") or {}).get("places") or {}
    coords = {n: xy for n, a in nodes.items() if (xy := _xy(a)) is not None}
    if nodes and len(coords) < len(nodes):
        names = sorted(nodes)
        coords = {n: (LAYOUT_RADIUS * math.cos(2 * math.pi * i / len(names)),
                      LAYOUT_RADIUS * math.sin(2 * math.pi * i / len(names))) for i, n in enumerate(names)}
    out: dict[str, tuple[float, float]] = {}
    for place in places:
        b = (origins.get(place) or {}).get("bindings") or {}
        a, z = coords.get(b.get("from", "")), coords.get(b.get("to", ""))
        if a is not None and z is not None:
            out[place] = ((a[0] + z[0]) / 2, (a[1] + z[1]) / 2)
            continue
        for key in ("node", "at", "to", "from", *sorted(b)):
            xy = coords.get(str(b.get(key, "")))
            if xy is not None:
                out[place] = xy
                break
    return out


def robot_markers(robots: list[RobotView], positions: dict[str, tuple[float, float]]) -> list[dict[str, Any]]:
    """RViz markers of the robots, as plain data: per robot with a known position a sphere
    (``ns`` robots; green idle, blue busy, red lost) and a label (``ns`` labels: id, place,
    goal), robots at one place spread on a 0.4 m circle; a robot without a position gets a
    DELETE of its markers."""
    out = []
    n = max(1, len(robots))
    for i, r in enumerate(robots):
        xy = positions.get(r.place)
        if xy is None:
            out += [{"ns": ns, "id": i, "action": "delete"} for ns in ("robots", "labels")]
            continue
        state = "lost" if r.lost else "busy" if r.goal is not None else "idle"
        dx, dy = 0.4 * math.cos(2 * math.pi * i / n), 0.4 * math.sin(2 * math.pi * i / n)
        x, y = xy[0] + (dx if n > 1 else 0.0), xy[1] + (dy if n > 1 else 0.0)
        label = f"{r.id}: {r.place}" + (f" (goal {r.goal['goal_id']})" if r.goal else "") + \
            (" LOST" if r.lost else "")
        out.append({"ns": "robots", "id": i, "action": "add", "type": "sphere", "x": x, "y": y, "z": 0.25,
                    "scale": 0.5, "color": _COLORS[state], "text": ""})
        out.append({"ns": "labels", "id": i, "action": "add", "type": "text", "x": x, "y": y, "z": 0.9,
                    "scale": 0.3, "color": (1.0, 1.0, 1.0), "text": label})
    return out


def stamped_state(state: dict[str, Any], stamp: tuple[int, int], *, run_id: str, net_id: str,
                  net_name: str | None, paused: bool, end_reason: str | None) -> str:
    """The JSON of the ``~/state`` topic: the executor's state with stamp and run fields."""
    out = dict(state)
    out.update({"stamp": {"sec": int(stamp[0]), "nanosec": int(stamp[1])}, "run_id": run_id,
                "net_id": net_id, "net_name": net_name, "paused": paused,
                "end_reason": end_reason})
    return json.dumps(out, sort_keys=True)


class ExecutorNode:
    """Diagnostics and services on ``node`` (the ROS 2 backend's), publishing the stamped
    state through ``state_pub``. Made on the caller's thread before the node spins; the
    ROS thread runs the timer and the services; the caller's thread reports goals
    (:meth:`goal_sent`), states (:meth:`state`) and the end (:meth:`ended`); the ROS thread
    reports goal events (:meth:`goal_event`). A lock guards what they share."""

    def __init__(self, node, state_pub, string_cls, period: float = DIAGNOSTICS_PERIOD):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from std_srvs.srv import Trigger

        self._node, self._state_pub, self._string_cls = node, state_pub, string_cls
        self._DiagnosticArray, self._DiagnosticStatus, self._KeyValue = (
            DiagnosticArray, DiagnosticStatus, KeyValue)
        self._lock = threading.Lock()
        self._controls: Controls | None = None
        self._robots: dict[str, RobotView] = {}
        self._goal_robot: dict[int, str] = {}
        self._state: dict[str, Any] | None = None
        self._run_id = self._net_id = ""
        self._net_name: str | None = None
        self._end_reason: str | None = None
        self._name = node.get_fully_qualified_name()
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._positions: dict[str, tuple[float, float]] = {}
        self._frame = "map"
        self.markers_pub = None
        try:
            from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
            from visualization_msgs.msg import Marker, MarkerArray

            self._Marker, self._MarkerArray = Marker, MarkerArray
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.markers_pub = node.create_publisher(MarkerArray, "~/robots", latched)
        except ImportError as e:
            log.warning("no ~/robots markers: %s (install gspnr[ros])", e)
        self._services = [node.create_service(Trigger, "~/" + name, cb) for name, cb in
                          (("pause", self._on_pause), ("resume_decisions", self._on_resume),
                           ("stop", self._on_stop))]
        self._timer = node.create_timer(period, self.publish_diagnostics)

    # --- the caller's thread --------------------------------------------------------------

    def attach(self, controls: Controls, *, run_id: str, net_id: str, net_name: str | None,
               robots: list[tuple[str, str, str]], positions: dict[str, tuple[float, float]] | None = None,
               frame: str = "map") -> None:
        """The run begins: the services now drive ``controls``; ``robots`` are (id,
        namespace, place) in config order; ``positions`` the places' map coordinates
        (:func:`place_positions`), in ``frame``, for the ``~/robots`` markers."""
        with self._lock:
            self._positions, self._frame = dict(positions or {}), frame
            self._controls = controls
            self._run_id, self._net_id, self._net_name = run_id, net_id, net_name
            self._robots = {rid: RobotView(rid, ns, place) for rid, ns, place in robots}

    @property
    def attached(self) -> bool:
        return self._controls is not None

    def goal_sent(self, request) -> None:
        with self._lock:
            r = self._robots.get(request.robot)
            if r is None:
                return
            self._goal_robot[request.goal_id] = request.robot
            r.goal = {"goal_id": request.goal_id, "place": request.place, "server": request.server,
                      "transition": request.transition, "accepted": False}

    def state(self, state_json: str) -> str:
        """The JSON to publish on ``~/state`` for the executor's ``state_json``."""
        try:
            state = json.loads(state_json)
        except ValueError:
            return state_json
        if not isinstance(state, dict):
            return state_json
        with self._lock:
            self._state = state
            for rid, place in (state.get("robots") or {}).items():
                if rid in self._robots:
                    self._robots[rid].place = place
            busy = state.get("busy") or {}
            for rid, r in self._robots.items():   # goals the executor let go of (pre-emptions)
                if r.goal is not None and busy.get(rid, {}).get("goal_id") != r.goal["goal_id"]:
                    r.goal = None
            markers = robot_markers(list(self._robots.values()), self._positions)
            out = self._stamped(state)
        self._publish_markers(markers)
        return out

    def _publish_markers(self, markers: list[dict[str, Any]]) -> None:
        if self.markers_pub is None or not self._positions:
            return
        M = self._Marker
        msg = self._MarkerArray()
        stamp = self._node.get_clock().now().to_msg()
        for d in markers:
            m = M()
            m.header.frame_id, m.header.stamp = self._frame, stamp
            m.ns, m.id = d["ns"], d["id"]
            if d["action"] == "delete":
                m.action = M.DELETE
            else:
                m.action = M.ADD
                m.type = M.SPHERE if d["type"] == "sphere" else M.TEXT_VIEW_FACING
                m.pose.position.x, m.pose.position.y, m.pose.position.z = d["x"], d["y"], d["z"]
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = float(d["scale"])
                m.color.r, m.color.g, m.color.b = (float(c) for c in d["color"])
                m.color.a = 1.0
                m.text = d["text"]
            msg.markers.append(m)
        try:
            self.markers_pub.publish(msg)
        except Exception as e:   # noqa: BLE001 - the context is shutting down
            log.debug("markers not published: %s", e)

    def ended(self, reason: str, state_json: str) -> None:
        """The run ended: publish the last state (latched) with its end reason, and the
        diagnostics at once."""
        with self._lock:
            self._end_reason = reason
        data = self.state(state_json)
        self._state_pub.publish(self._string_cls(data=data))
        self.publish_diagnostics()

    # --- the ROS thread -------------------------------------------------------------------

    def goal_event(self, goal_id: int, kind: str, detail: str = "") -> None:
        with self._lock:
            rid = self._goal_robot.get(goal_id)
            r = self._robots.get(rid) if rid is not None else None
            if r is None:
                return
            current = r.goal is not None and r.goal["goal_id"] == goal_id
            if kind == ACCEPTED:
                r.lost = ""
                if current:
                    r.goal["accepted"] = True
            elif kind in TERMINAL:
                self._goal_robot.pop(goal_id, None)
                if kind == LOST:
                    r.lost = detail or "goal lost"
                if current:
                    r.goal = None

    def publish_diagnostics(self) -> None:
        with self._lock:
            robots = [RobotView(r.id, r.namespace, r.place, dict(r.goal) if r.goal else None, r.lost)
                      for r in self._robots.values()]
            paused = bool(getattr(self._controls, "paused", False))
            statuses = [executor_status(robots, paused=paused, attached=self._controls is not None,
                                        end_reason=self._end_reason, state=self._state,
                                        run_id=self._run_id, net_id=self._net_id, node_name=self._name)]
            statuses += robot_statuses(robots, self._name)
        msg = self._DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        for s in statuses:
            st = self._DiagnosticStatus()
            st.level = bytes([s["level"]])
            st.name, st.message, st.hardware_id = s["name"], s["message"], s["hardware_id"]
            st.values = [self._KeyValue(key=k, value=str(v)) for k, v in s["values"]]
            msg.status.append(st)
        try:
            self.diagnostics_pub.publish(msg)
        except Exception as e:   # noqa: BLE001 - the context is shutting down
            log.debug("diagnostics not published: %s", e)

    def _stamped(self, state: dict[str, Any]) -> str:
        sec, nsec = self._node.get_clock().now().seconds_nanoseconds()
        return stamped_state(state, (sec, nsec), run_id=self._run_id, net_id=self._net_id,
                             net_name=self._net_name,
                             paused=bool(getattr(self._controls, "paused", False)),
                             end_reason=self._end_reason)

    def _trigger(self, response, what: str, act) -> Any:
        controls = self._controls
        if controls is None:
            response.success, response.message = False, f"no run to {what} yet (preflight)"
        elif self._end_reason is not None:
            response.success, response.message = False, f"the run has ended ({self._end_reason})"
        else:
            response.success, response.message = True, act(controls)
        return response

    def _on_pause(self, request, response):
        def act(c: Controls) -> str:
            was = c.paused
            c.pause()
            return "decisions were already paused" if was else "decisions paused; goals in flight go on"
        return self._trigger(response, "pause", act)

    def _on_resume(self, request, response):
        def act(c: Controls) -> str:
            was = c.paused
            c.resume_decisions()
            return "decisions resumed" if was else "decisions were not paused"
        return self._trigger(response, "resume", act)

    def _on_stop(self, request, response):
        def act(c: Controls) -> str:
            c.request_stop(STOP_REASON)
            return "stopping: goals are cancelled, the end is logged"
        return self._trigger(response, "stop", act)

    def flush(self, timeout: float) -> None:
        """Wait (at most ``timeout`` wall seconds in all) until the reliable subscribers
        acknowledged the last state and diagnostics (best effort)."""
        import time

        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout
        for pub in (self._state_pub, self.diagnostics_pub, self.markers_pub):
            if pub is None:
                continue
            try:
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
            except Exception as e:  # noqa: BLE001 - best effort
                log.debug("waiting for acknowledgements failed: %s", e)

    def close(self) -> None:
        """Destroy the timer, services and diagnostics publisher (on a node no longer spun)."""
        self._node.destroy_timer(self._timer)
        for s in self._services:
            self._node.destroy_service(s)
        self._node.destroy_publisher(self.diagnostics_pub)
        if self.markers_pub is not None:
            self._node.destroy_publisher(self.markers_pub)
