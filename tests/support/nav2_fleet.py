"""A small kinematic fleet behind Nav2's ``NavigateToPose`` interface, for the Nav2 tests.

Run as a script in a process of its own (with the test-built ``nav2_msgs`` on the paths, see
``tests/support/nav2_msgs_build.py``)::

    python tests/support/nav2_fleet.py --spec SPEC.json [--record FILE]

``SPEC.json`` is a mapping:

- ``robots``: a list of ``{namespace, start: [x, y]}``; each robot serves
  ``<namespace>/navigate_to_pose`` (``nav2_msgs/action/NavigateToPose``);
- ``speed``: metres per wall second (default 20); ``feedback_hz`` (default 10);
- ``fail_prob``: the probability that a goal fails part-way (default 0); ``fail_goals``: the
  ordinals (0, 1, ... over all the fleet's goals) that fail whatever the draw; a goal that
  follows a failed one of the same robot never fails (a retry gets through); ``error_codes``:
  the ``[code, message]`` pairs a failure takes in turn (default Nav2's TIMEOUT and UNKNOWN);
  ``seed`` (default 0);
- ``fibonacci``: a list of ``action_robots.py`` server specs (``test_msgs/action/Fibonacci``:
  inspecting, docking, charging), served by the same process.

As Nav2's navigator does, a robot runs one goal at a time: a new goal *preempts* the current
one, which ends ABORTED with error_code NONE (0) and error_msg "preempted" from where the robot
stands; a cancel stops the robot where it is (CANCELED). A goal drives the robot in a straight
line from its position to the goal's (x, y) at ``speed``; feedback (``current_pose``,
``distance_remaining``, ``navigation_time``, ``estimated_time_remaining``) goes out at
``feedback_hz``. A failing goal stops after a random fraction of the way and ends ABORTED with
the next of ``error_codes``.

It prints ``ready`` once every server exists, records one JSON line per event with
``--record`` (``event``: ``goal`` with the received pose, stamp and the robot's position;
``succeeded``, ``aborted`` with the code, ``preempted``, ``canceled``), and exits 0 on SIGTERM.
ROS environment rule: it refuses to start (exit 2) unless ``ROS_DOMAIN_ID`` is set and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

NAV2_TIMEOUT, NAV2_UNKNOWN = 9003, 9000
DEFAULT_CODES = [[NAV2_TIMEOUT, "navigation timed out: the robot did not progress"],
                 [NAV2_UNKNOWN, "unknown navigation failure"]]


class Fleet:
    def __init__(self, node, spec: dict, record):
        self.node, self.spec, self._record = node, spec, record
        self.speed = float(spec.get("speed", 20.0))
        self.rng = random.Random(spec.get("seed", 0))
        self.fail_prob = float(spec.get("fail_prob", 0.0))
        self.fail_goals = set(spec.get("fail_goals", []))
        self.codes = spec.get("error_codes") or DEFAULT_CODES
        self.n_goals = self.n_failures = 0
        self.robots = [NavRobot(self, r) for r in spec.get("robots", [])]

    def record(self, **line) -> None:
        if self._record is not None:
            self._record.write(json.dumps({"t": time.time(), **line}) + "\n")
            self._record.flush()

    def next_failure(self, robot: "NavRobot") -> tuple[float, int, str] | None:
        """Decide a new goal's fate: None (it arrives) or (fraction of the way, code, message)."""
        ordinal = self.n_goals
        self.n_goals += 1
        if robot.last_failed:
            return None
        if ordinal in self.fail_goals or self.rng.random() < self.fail_prob:
            code, msg = self.codes[self.n_failures % len(self.codes)]
            self.n_failures += 1
            return self.rng.uniform(0.2, 0.8), int(code), str(msg)
        return None

    def tick(self) -> None:
        for r in self.robots:
            r.tick()


class NavRobot:
    """One robot: position, at most one active goal, a NavigateToPose server."""

    def __init__(self, fleet: Fleet, spec: dict):
        from nav2_msgs.action import NavigateToPose
        from rclpy.action import ActionServer, CancelResponse, GoalResponse

        self.fleet, self.ns = fleet, spec["namespace"].rstrip("/")
        self.x, self.y = (float(v) for v in spec.get("start", (0.0, 0.0)))
        self.cls = NavigateToPose
        self.active = None          # the running goal's state dict
        self.last_failed = False
        self.period = 1.0 / float(fleet.spec.get("feedback_hz", 10.0))
        self.name = f"{self.ns}/navigate_to_pose"
        self.server = ActionServer(
            fleet.node, NavigateToPose, self.name, execute_callback=self._execute,
            goal_callback=lambda _req: GoalResponse.ACCEPT,
            handle_accepted_callback=self._accepted,
            cancel_callback=lambda _h: CancelResponse.ACCEPT)

    def _accepted(self, handle) -> None:
        from rclpy.task import Future

        if self.active is not None:      # Nav2: the new goal preempts the current one
            self._end(self.active, "preempted", code=0, msg="preempted by a new goal")
        pose = handle.request.pose
        gx, gy = pose.pose.position.x, pose.pose.position.y
        q = pose.pose.orientation
        now = time.monotonic()
        fate = self.fleet.next_failure(self)
        length = math.hypot(gx - self.x, gy - self.y)
        self.active = st = {
            "handle": handle, "future": Future(), "goal": (gx, gy), "start": (self.x, self.y),
            "length": length, "t0": now, "last_fb": -math.inf, "fate": fate,
            "uuid": bytes(handle.goal_id.uuid).hex()}
        self.fleet.record(event="goal", robot=self.ns, uuid=st["uuid"], x=gx, y=gy,
                          frame_id=pose.header.frame_id,
                          stamp=pose.header.stamp.sec + 1e-9 * pose.header.stamp.nanosec,
                          orientation=[q.x, q.y, q.z, q.w], at=[self.x, self.y],
                          behavior_tree=handle.request.behavior_tree)
        handle.execute()

    async def _execute(self, handle):
        st = self.active if self.active is not None and self.active["handle"] is handle else None
        if st is None:                   # preempted before it started
            handle.abort()
            return self._result(0, "preempted by a new goal")
        outcome, code, msg = await st["future"]
        if outcome == "succeeded":
            handle.succeed()
        elif outcome == "canceled":
            handle.canceled()
        else:
            handle.abort()
        return self._result(code, msg)

    def _result(self, code: int, msg: str):
        r = self.cls.Result()
        r.error_code, r.error_msg = code, msg
        return r

    def _end(self, st: dict, outcome: str, code: int = 0, msg: str = "") -> None:
        if self.active is st:
            self.active = None
        self.last_failed = outcome == "aborted"
        self.fleet.record(event=outcome, robot=self.ns, uuid=st["uuid"], code=code, msg=msg,
                          at=[self.x, self.y])
        st["future"].set_result(("aborted" if outcome == "preempted" else outcome, code, msg))

    def tick(self) -> None:
        st = self.active
        if st is None:
            return
        handle = st["handle"]
        now = time.monotonic()
        travelled = min(st["length"], self.fleet.speed * (now - st["t0"]))
        fate = st["fate"]
        stop_at = st["length"] * fate[0] if fate is not None else st["length"]
        travelled = min(travelled, stop_at)
        (x0, y0), (gx, gy) = st["start"], st["goal"]
        f = travelled / st["length"] if st["length"] > 0 else 1.0
        self.x, self.y = x0 + f * (gx - x0), y0 + f * (gy - y0)
        if handle.is_cancel_requested:
            self._end(st, "canceled", msg="canceled")
            return
        if travelled >= stop_at - 1e-9:
            if fate is not None:
                self._end(st, "aborted", code=fate[1], msg=fate[2])
            else:
                self.x, self.y = gx, gy
                self._end(st, "succeeded")
            return
        if now - st["last_fb"] >= self.period:
            st["last_fb"] = now
            fb = self.cls.Feedback()
            fb.current_pose.header.frame_id = "map"
            fb.current_pose.header.stamp = self.fleet.node.get_clock().now().to_msg()
            fb.current_pose.pose.position.x, fb.current_pose.pose.position.y = self.x, self.y
            fb.current_pose.pose.orientation = handle.request.pose.pose.orientation
            remaining = st["length"] - travelled
            fb.distance_remaining = float(remaining)
            elapsed = now - st["t0"]
            fb.navigation_time.sec = int(elapsed)
            fb.navigation_time.nanosec = int((elapsed % 1) * 1e9)
            eta = remaining / self.fleet.speed
            fb.estimated_time_remaining.sec = int(eta)
            fb.estimated_time_remaining.nanosec = int((eta % 1) * 1e9)
            handle.publish_feedback(fb)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", required=True, help="JSON file (see the module docstring)")
    ap.add_argument("--node", default="nav2_fleet", help="node name")
    ap.add_argument("--record", default=None, help="JSON Lines file of the fleet's events")
    args = ap.parse_args(argv)
    if not os.environ.get("ROS_DOMAIN_ID") or \
            os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("error: set ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST",
              file=sys.stderr)
        return 2
    spec = json.loads(Path(args.spec).read_text())

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from action_robots import Robot

    class FibonacciServer(Robot):
        """action_robots' server; the result's sequence stops at the 47 values an int32 holds
        (an order of 90, the model's mean inspection time, would overflow)."""

        def _result_message(self, g):
            order = g.order
            g.order = min(order, 46)
            try:
                return super()._result_message(g)
            finally:
                g.order = order

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    record = open(args.record, "a") if args.record else None
    node = rclpy.create_node(args.node, start_parameter_services=False)
    fleet = Fleet(node, spec, record)
    fib = [FibonacciServer(node, s, None) for s in spec.get("fibonacci", [])]

    def tick():
        fleet.tick()
        for r in fib:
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
