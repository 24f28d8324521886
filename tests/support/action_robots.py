"""Robot action servers written from the ROS 2 action *protocol*, independently of
``gspnr mock-robots`` (and of rclpy's ActionServer), for the fleet tests.

Run as a script in a process of its own::

    python tests/support/action_robots.py --spec SPEC.json [--node NAME] [--namespace NS]
        [--record FILE]

``SPEC.json`` is a list of servers, each a mapping:

- ``name`` (absolute action name, e.g. ``/robot_1/work``) and ``type``
  (``package/action/Name``; default ``test_msgs/action/Fibonacci``);
- ``duration``: wall seconds a goal runs (default 0.3); ``per_order``: if given, a goal runs
  ``order x per_order`` wall seconds instead; ``result``: ``succeed`` (default), ``abort`` or
  ``hang`` (the goal never ends on its own);
- ``feedback_hz``: feedback messages per second of a running goal (default 10; 0: none);
- ``busy``: ``reject`` (a goal arriving while another runs is rejected) or ``accept`` (default);
- ``cancel``: ``accept`` (default: the goal ends ``canceled``), ``refuse`` (the goal keeps
  running), ``race`` (the cancel is refused because the goal is just finishing: it succeeds
  ``race_delay`` s, default 0.2, after the refusal went out);
  ``cancel_delay``: wall seconds before a cancel is answered (default 0);
  ``cancel_code``: answer every cancel request with this return code and change nothing.

The action is served as the protocol defines it: services ``<name>/_action/send_goal``,
``.../cancel_goal``, ``.../get_result`` and topics ``.../feedback``, ``.../status``
(transient local). Services are polled by a 100 Hz timer (taking requests by hand, so that
answers can be deferred: a result request is answered when the goal ends). A goal id the
server does not know gets status UNKNOWN (result) or ERROR_UNKNOWN_GOAL_ID (cancel), a goal
that already ended ERROR_GOAL_TERMINATED, as rcl_action does.

It prints ``ready`` on stdout once every server exists, records one JSON line per event with
``--record`` (``t`` wall Unix time, ``pid``, ``server``, ``event``, ``uuid`` hex, details; event
``clients`` with ``count`` whenever the number of cancel clients in its graph changes: a client
it can answer), and exits 0 on
SIGTERM/SIGINT. ROS environment rule: it refuses to start (exit 2) unless ``ROS_DOMAIN_ID`` is
set and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any

# GoalStatus values
UNKNOWN, ACCEPTED, EXECUTING, CANCELING, SUCCEEDED, CANCELED, ABORTED = range(7)
TERMINAL = (SUCCEEDED, CANCELED, ABORTED)
# CancelGoal return codes
NONE, REJECTED, UNKNOWN_GOAL_ID, GOAL_TERMINATED = range(4)


@dataclass
class Goal:
    uuid: bytes
    order: int
    stamp: Any
    started: float
    end_at: float                       # monotonic; inf: until cancelled
    status: int = EXECUTING
    last_feedback: float = 0.0
    result_requests: list = field(default_factory=list)   # request headers waiting for it
    cancel_at: float | None = None      # a deferred cancel answer is due (monotonic)
    cancel_header: Any = None


class Robot:
    """One action server (see the module docstring)."""

    def __init__(self, node, spec: dict, record):
        from action_msgs.msg import GoalStatusArray
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.node, self.spec, self._record = node, spec, record
        self.name = spec["name"]
        package, _, short = spec.get("type", "test_msgs/action/Fibonacci").split("/")
        self.cls = getattr(importlib.import_module(f"{package}.action"), short)
        self.goals: dict[bytes, Goal] = {}
        never = _never_group()
        base = self.name.rstrip("/") + "/_action/"
        impl = self.cls.Impl
        self.send_srv = node.create_service(impl.SendGoalService, base + "send_goal", _unused,
                                            callback_group=never)
        self.cancel_srv = node.create_service(impl.CancelGoalService, base + "cancel_goal",
                                              _unused, callback_group=never)
        self.result_srv = node.create_service(impl.GetResultService, base + "get_result",
                                              _unused, callback_group=never)
        self.feedback_pub = node.create_publisher(impl.FeedbackMessage, base + "feedback",
                                                  QoSProfile(depth=10))
        status_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.status_pub = node.create_publisher(GoalStatusArray, base + "status", status_qos)
        self._status_cls = GoalStatusArray
        self._pending_race: list[tuple[float, Goal]] = []
        self._cancel_name = base + "cancel_goal"
        self._clients = 0                   # cancel clients this server's graph shows
        self._next_count = 0.0

    # --- helpers

    def record(self, event: str, goal: Goal | None = None, **extra) -> None:
        if self._record is None:
            return
        line = {"t": time.time(), "pid": os.getpid(), "server": self.name, "event": event,
                **({"uuid": goal.uuid.hex()} if goal is not None else {}), **extra}
        self._record.write(json.dumps(line) + "\n")
        self._record.flush()

    def _duration(self, order: int) -> float:
        if self.spec.get("result") == "hang":
            return math.inf
        if "per_order" in self.spec:
            return max(0.0, order * float(self.spec["per_order"]))
        return float(self.spec.get("duration", 0.3))

    def _take(self, srv):
        with srv.handle:
            return srv.handle.service_take_request(srv.srv_type.Request)

    def _publish_status(self) -> None:
        from action_msgs.msg import GoalStatus

        msg = self._status_cls()
        for g in self.goals.values():
            s = GoalStatus(status=g.status)
            s.goal_info.goal_id.uuid = list(g.uuid)
            s.goal_info.stamp = g.stamp
            msg.status_list.append(s)
        self.status_pub.publish(msg)

    def _result_message(self, g: Goal):
        response = self.cls.Impl.GetResultService.Response()
        response.status = g.status
        if hasattr(response.result, "sequence"):
            seq = [0, 1]
            while len(seq) < g.order + 1:
                seq.append(seq[-1] + seq[-2])
            response.result.sequence = seq[:max(0, g.order) + 1]
        return response

    def _end(self, g: Goal, status: int) -> None:
        g.status = status
        self.record({SUCCEEDED: "succeeded", CANCELED: "canceled", ABORTED: "aborted"}[status], g)
        for header in g.result_requests:
            self.result_srv.send_response(self._result_message(g), header)
        g.result_requests.clear()
        self._publish_status()

    def _cancel_response(self, code: int, goals: list[Goal]):
        from action_msgs.msg import GoalInfo

        response = self.cls.Impl.CancelGoalService.Response(return_code=code)
        for g in goals:
            info = GoalInfo(stamp=g.stamp)
            info.goal_id.uuid = list(g.uuid)
            response.goals_canceling.append(info)
        return response

    # --- the protocol

    def poll(self) -> None:
        now = time.monotonic()
        if now >= self._next_count:        # record when clients come and go (they can cancel)
            self._next_count = now + 0.1
            n = self.node.count_clients(self._cancel_name)
            if n != self._clients:
                self._clients = n
                self.record("clients", count=n)
        while True:
            request, header = self._take(self.send_srv)
            if header is None:
                break
            self._on_goal(request, header, now)
        while True:
            request, header = self._take(self.cancel_srv)
            if header is None:
                break
            self._on_cancel(request, header, now)
        while True:
            request, header = self._take(self.result_srv)
            if header is None:
                break
            uuid = bytes(request.goal_id.uuid)
            g = self.goals.get(uuid)
            self.record("result_request", g, known=g is not None, **({} if g else {"uuid": uuid.hex()}))
            if g is None:
                response = self.cls.Impl.GetResultService.Response(status=UNKNOWN)
                self.result_srv.send_response(response, header)
            elif g.status in TERMINAL:
                self.result_srv.send_response(self._result_message(g), header)
            else:
                g.result_requests.append(header)
        for g in list(self.goals.values()):
            if g.cancel_at is not None and now >= g.cancel_at:
                g.cancel_at, header = None, g.cancel_header
                self._answer_cancel(g, header, now)
            if g.status not in (EXECUTING, CANCELING):
                continue
            if now >= g.end_at:
                self._end(g, ABORTED if self.spec.get("result") == "abort" else SUCCEEDED)
                continue
            hz = float(self.spec.get("feedback_hz", 10))
            if hz > 0 and now - g.last_feedback >= 1.0 / hz:
                g.last_feedback = now
                msg = self.cls.Impl.FeedbackMessage()
                msg.goal_id.uuid = list(g.uuid)
                if hasattr(msg.feedback, "sequence"):
                    msg.feedback.sequence = [0, 1, int((now - g.started) * 1000)]
                self.feedback_pub.publish(msg)

    def _on_goal(self, request, header, now: float) -> None:
        uuid = bytes(request.goal_id.uuid)
        order = int(getattr(request.goal, "order", 0))
        busy = any(g.status in (EXECUTING, CANCELING) for g in self.goals.values())
        response = self.cls.Impl.SendGoalService.Response()
        stamp = self.node.get_clock().now().to_msg()
        if uuid in self.goals or (busy and self.spec.get("busy") == "reject"):
            response.accepted = False
            self.send_srv.send_response(response, header)
            self.record("rejected", Goal(uuid, order, stamp, now, now), busy=busy)
            return
        g = Goal(uuid, order, stamp, now, now + self._duration(order))
        self.goals[uuid] = g
        response.accepted, response.stamp = True, stamp
        self.send_srv.send_response(response, header)
        self.record("accepted", g, order=order)
        self._publish_status()

    def _on_cancel(self, request, header, now: float) -> None:
        uuid = bytes(request.goal_info.goal_id.uuid)
        g = self.goals.get(uuid)
        self.record("cancel_request", g, uuid=uuid.hex())
        code = self.spec.get("cancel_code")
        if code is not None:
            self.cancel_srv.send_response(self._cancel_response(int(code), []), header)
            self.record("cancel_answer", g, code=int(code), uuid=uuid.hex())
            return
        if g is None:
            self.cancel_srv.send_response(self._cancel_response(UNKNOWN_GOAL_ID, []), header)
            self.record("cancel_answer", None, code=UNKNOWN_GOAL_ID, uuid=uuid.hex())
            return
        delay = float(self.spec.get("cancel_delay", 0))
        if delay > 0:
            g.cancel_at, g.cancel_header = now + delay, header
            return
        self._answer_cancel(g, header, now)

    def _answer_cancel(self, g: Goal, header, now: float) -> None:
        mode = self.spec.get("cancel", "accept")
        if g.status in TERMINAL:
            self.cancel_srv.send_response(self._cancel_response(GOAL_TERMINATED, []), header)
            self.record("cancel_answer", g, code=GOAL_TERMINATED)
            return
        if mode in ("refuse", "race"):
            self.cancel_srv.send_response(self._cancel_response(REJECTED, []), header)
            self.record("cancel_answer", g, code=REJECTED)
            if mode == "race":   # it was just finishing: the result follows the refusal
                g.end_at = min(g.end_at, now + float(self.spec.get("race_delay", 0.2)))
            return
        g.status = CANCELING
        self.cancel_srv.send_response(self._cancel_response(NONE, [g]), header)
        self.record("cancel_answer", g, code=NONE)
        self._end(g, CANCELED)


def _unused(request, response):  # never called: the services are polled
    return response


def _never_group():
    """A callback group whose entities the executor never waits on (they are polled)."""
    from rclpy.callback_groups import CallbackGroup

    class Never(CallbackGroup):
        def can_execute(self, entity):
            return False

        def beginning_execution(self, entity):
            return False

        def ending_execution(self, entity):
            pass

    return Never()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", required=True, help="JSON file: a list of servers")
    ap.add_argument("--node", default="action_robots", help="node name")
    ap.add_argument("--namespace", default="/", help="node namespace")
    ap.add_argument("--record", default=None, help="JSON Lines file of the server events")
    args = ap.parse_args(argv)
    if not os.environ.get("ROS_DOMAIN_ID") or \
            os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("error: set ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST",
              file=sys.stderr)
        return 2
    with open(args.spec) as f:
        specs = json.load(f)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    record = open(args.record, "a") if args.record else None
    node = rclpy.create_node(args.node, namespace=args.namespace,
                             start_parameter_services=False)
    robots = [Robot(node, spec, record) for spec in specs]

    def tick():
        for r in robots:
            r.poll()

    node.create_timer(0.01, tick)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("ready", flush=True)
    try:
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.try_shutdown()
        if record is not None:
            record.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
