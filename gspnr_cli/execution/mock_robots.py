"""Mock robots: ROS 2 action servers that pretend to carry out goals.

``python -m gspnr_cli.execution.mock_robots --spec spec.json [options]`` serves one action
server per entry of ``spec.json`` (a list of ``{"server", "action_type", "robot"}``), all on one
node of one process, prints ``ready`` once they are all up and runs until SIGINT or SIGTERM,
then aborts what still runs and exits with code 0.

Each goal is rejected with probability ``reject``; otherwise accepted and, after a random
duration, succeeded, or with probability ``abort`` aborted at a uniformly random point of that
duration. The duration is exponential, with mean the goal's integer field ``order`` when the
goal has one (``test_msgs/action/Fibonacci``: the convention the shipped configs use to tell
the mock the activity's mean, in model time) and ``default_mean`` otherwise; it lasts
``duration / time_scale`` wall seconds. While it runs the goal gets feedback every
``feedback_period`` wall seconds (Fibonacci: the sequence so far, at most 20 numbers), and its
result is the type's default (Fibonacci: the sequence). Servers matching a ``hang`` glob (on
the full name or its last component) accept goals and never end them until cancelled. Cancel
requests are always accepted and end the goal as canceled at once. With ``record``, every
event is appended to that file as one JSON line, flushed.

Goals are coroutines on a single-threaded executor, so any number can run at once per server.
The discovery range defaults to LOCALHOST (see :func:`rosenv.prepare_environment`).
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import json
import math
import os
import random
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution import rosenv

__all__ = ["MockServer", "MockOptions", "validate", "hangs", "serve", "load_spec", "main"]

_INT_TYPES = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}
_FIB_LIMIT = 20                 # feedback/result sequences stop growing at that many numbers
_SEQUENCE_TYPES = {f"sequence<{t}>" for t in _INT_TYPES}
_STOP_GRACE = 1.0               # wall seconds to finish goals and answer clients at shutdown


@dataclass
class MockServer:
    """One action server: fully resolved name, ``package/action/Name`` type, robot name."""

    server: str
    action_type: str
    robot: str


@dataclass
class MockOptions:
    """How the mock robots behave (see the module docstring)."""

    time_scale: float = 1.0
    reject: float = 0.0
    abort: float = 0.0
    hang: list[str] = field(default_factory=list)
    default_mean: float = 10.0
    seed: int | None = None
    record: str | None = None
    domain_id: int | None = None
    feedback_period: float = 0.2


def validate(servers: list[MockServer], options: MockOptions) -> None:
    """Raise :class:`GspnrError` on options or servers that make no sense."""

    def number(name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise GspnrError(f"mock robots: {name} must be a finite number, got {value!r}")
        return float(value)

    if number("time scale", options.time_scale) <= 0:
        raise GspnrError(f"mock robots: time scale must be > 0, got {options.time_scale!r}")
    for name in ("reject", "abort"):
        p = number(f"{name} probability", getattr(options, name))
        if not 0 <= p <= 1:
            raise GspnrError(f"mock robots: {name} probability must be in [0, 1], got {p:g}")
    if number("default mean", options.default_mean) < 0:
        raise GspnrError("mock robots: default mean must be >= 0")
    if number("feedback period", options.feedback_period) <= 0:
        raise GspnrError("mock robots: feedback period must be > 0 seconds")
    if not servers:
        raise GspnrError("mock robots: no action servers to serve")
    seen: set[str] = set()
    for s in servers:
        rosenv.check_action_name(s.server)
        if s.server in seen:
            raise GspnrError(f"mock robots: action server '{s.server}' listed twice")
        seen.add(s.server)


def hangs(server: str, patterns: list[str]) -> bool:
    """Does a ``hang`` glob match the server's full name (with or without its leading
    ``/``) or its last name component?"""
    names = {server, server.lstrip("/"), server.rstrip("/").rsplit("/", 1)[-1]}
    return any(fnmatch.fnmatchcase(n, p) for p in patterns for n in names)


class _Recorder:
    """Appends one JSON object per line to a file, flushed per line (thread-safe)."""

    def __init__(self, path: str | None):
        self._file = open(path, "a", encoding="utf-8") if path else None  # noqa: SIM115
        self._lock = threading.Lock()

    def __call__(self, event: str, served: _Served, **fields: Any) -> None:
        if self._file is None:
            return
        line = {"t": round(time.time(), 6), "event": event, "server": served.spec.server,
                "robot": served.spec.robot, **fields}
        with self._lock:
            self._file.write(json.dumps(line, default=str) + "\n")
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


@dataclass(eq=False)
class _Served:
    spec: MockServer
    cls: Any
    hang: bool
    order_field: bool
    feedback_sequence: bool
    result_sequence: bool
    server: Any = None


@dataclass(eq=False)
class _Job:
    served: _Served
    handle: Any
    goal_id: str
    future: Any
    timers: list = field(default_factory=list)
    sequence: list[int] = field(default_factory=lambda: [0, 1])


class _MockRobots:
    def __init__(self, node, servers: list[_Served], options: MockOptions,
                 record: _Recorder):
        self.node = node
        self.servers = servers
        self.options = options
        self.record = record
        self.rng = random.Random(options.seed)
        self.jobs: dict[str, _Job] = {}
        self.early_cancels: set[str] = set()
        self.stopping = False
        from rclpy.action import ActionServer
        for s in servers:
            s.server = ActionServer(
                node, s.cls, s.spec.server,
                execute_callback=functools.partial(self.execute, s),
                goal_callback=functools.partial(self.on_goal, s),
                cancel_callback=functools.partial(self.on_cancel, s))

    # --- callbacks (all on the executor's one thread) ---------------------------------------

    def on_goal(self, served: _Served, goal):
        from rclpy.action import GoalResponse
        plain = rosenv.to_plain(goal)
        self.record("goal", served, goal=plain)
        if self.stopping or self.rng.random() < self.options.reject:
            self.record("rejected", served, goal=plain)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_cancel(self, served: _Served, handle):
        from rclpy.action import CancelResponse
        goal_id = bytes(handle.goal_id.uuid).hex()
        self.record("cancel_requested", served, goal_id=goal_id)
        job = self.jobs.get(goal_id)
        if job is None:
            self.early_cancels.add(goal_id)       # accepted, not executing yet
        elif not job.future.done():
            job.future.set_result("canceled")
        return CancelResponse.ACCEPT

    async def execute(self, served: _Served, handle):
        from rclpy.task import Future
        goal_id = bytes(handle.goal_id.uuid).hex()
        goal = handle.request
        mean = float(goal.order) if served.order_field else self.options.default_mean
        # the same draws for every goal, so that a seed replays a run
        duration = self.rng.expovariate(1.0 / mean) if mean > 0 else 0.0
        aborts = self.rng.random() < self.options.abort
        fraction = self.rng.random()
        wall = duration / self.options.time_scale * (fraction if aborts else 1.0)
        job = _Job(served, handle, goal_id, Future())
        self.jobs[goal_id] = job
        self.record("accepted", served, goal_id=goal_id, goal=rosenv.to_plain(goal),
                    duration=duration, outcome="hang" if served.hang else
                    ("aborted" if aborts else "succeeded"))
        if goal_id in self.early_cancels or handle.is_cancel_requested:
            self.early_cancels.discard(goal_id)
            job.future.set_result("canceled")
        elif self.stopping:
            job.future.set_result("aborted")
        else:
            job.timers.append(self.node.create_timer(
                self.options.feedback_period, functools.partial(self.feedback, job)))
            if not served.hang:
                outcome = "aborted" if aborts else "succeeded"
                if wall <= 0:
                    job.future.set_result(outcome)
                else:
                    job.timers.append(self.node.create_timer(
                        wall, functools.partial(self.end, job, outcome)))
        outcome = await job.future
        for timer in job.timers:
            self.node.destroy_timer(timer)
        self.jobs.pop(goal_id, None)
        if outcome == "canceled" and handle.is_cancel_requested:
            handle.canceled()
        elif outcome == "succeeded":
            handle.succeed()
        else:
            outcome = "aborted"
            handle.abort()
        self.record(outcome, served, goal_id=goal_id)
        result = served.cls.Result()
        if served.result_sequence:
            result.sequence = list(job.sequence)
        return result

    def end(self, job: _Job, outcome: str) -> None:
        if not job.future.done():
            job.future.set_result(outcome)
        for timer in job.timers:
            timer.cancel()

    def feedback(self, job: _Job) -> None:
        if job.future.done():
            return
        message = job.served.cls.Feedback()
        if job.served.feedback_sequence:
            if len(job.sequence) < _FIB_LIMIT:
                job.sequence.append(job.sequence[-1] + job.sequence[-2])
            message.sequence = list(job.sequence)
        job.handle.publish_feedback(message)

    def stop(self) -> None:
        """End every running goal (aborted, or canceled if a cancel was asked)."""
        self.stopping = True
        for job in list(self.jobs.values()):
            if not job.future.done():
                job.future.set_result(
                    "canceled" if job.handle.is_cancel_requested else "aborted")

    def destroy(self) -> None:
        for s in self.servers:
            if s.server is not None:
                s.server.destroy()
                s.server = None


def _served(spec: MockServer, options: MockOptions) -> _Served:
    cls = rosenv.import_action(spec.action_type)
    goal_fields = cls.Goal.get_fields_and_field_types()
    feedback_fields = cls.Feedback.get_fields_and_field_types()
    result_fields = cls.Result.get_fields_and_field_types()
    return _Served(
        spec, cls, hangs(spec.server, options.hang),
        order_field=goal_fields.get("order") in _INT_TYPES,
        feedback_sequence=feedback_fields.get("sequence") in _SEQUENCE_TYPES,
        result_sequence=result_fields.get("sequence") in _SEQUENCE_TYPES)


def serve(servers: list[MockServer], options: MockOptions,
          stop: threading.Event | None = None,
          ready: Callable[[], None] | None = None) -> None:
    """Serve ``servers`` until ``stop`` is set or (when called on the main thread) SIGINT or
    SIGTERM arrives; then end what runs and return, within about a second.

    ``ready`` is called once every server is up. Raises :class:`GspnrError` on bad options,
    names or action types.
    """
    stopped = threading.Event()
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stopped.set())

    def stopping() -> bool:
        return stopped.is_set() or (stop is not None and stop.is_set())

    record = None
    context = None
    try:
        validate(servers, options)
        served = [_served(s, options) for s in servers]
        rosenv.prepare_environment(options.domain_id)
        rclpy = rosenv.require_rclpy()
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        record = _Recorder(options.record)
        context = Context()
        rclpy.init(args=[], context=context, domain_id=options.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(f"gspnr_mock_robots_{os.getpid()}", context=context,
                                 start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        robots = _MockRobots(node, served, options, record)
        try:
            if ready is not None and not stopping():
                ready()
            while not stopping():
                executor.spin_once(timeout_sec=0.1)
            robots.stop()
            # let the goal coroutines finish and the results reach the clients
            deadline = time.monotonic() + _STOP_GRACE
            quiet_from = None
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)
                if not robots.jobs:
                    quiet_from = quiet_from or time.monotonic()
                    if time.monotonic() - quiet_from > 0.2:
                        break
        finally:
            executor.shutdown(timeout_sec=0)
            robots.destroy()
            node.destroy_node()
    finally:
        if context is not None:
            context.try_shutdown()
        if record is not None:
            record.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def load_spec(path: str) -> list[MockServer]:
    """Read a spec file: a JSON list of ``{"server", "action_type", "robot"}``."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as e:
        raise GspnrError(f"cannot read the mock robots spec: {e.strerror}", file=path) \
            from None
    except json.JSONDecodeError as e:
        raise GspnrError(f"invalid JSON: {e.msg}", file=path, line=e.lineno, col=e.colno) \
            from None
    if not isinstance(data, list):
        raise GspnrError("the mock robots spec must be a JSON list of "
                         '{"server", "action_type", "robot"} objects', file=path)
    servers = []
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise GspnrError(f"entry {i} must be an object", file=path)
        extra = set(entry) - {"server", "action_type", "robot"}
        if extra:
            raise GspnrError(f"entry {i} has unknown keys: {', '.join(sorted(extra))}",
                             file=path)
        missing = [k for k in ("server", "action_type") if not isinstance(entry.get(k), str)]
        if missing:
            raise GspnrError(f"entry {i} lacks the string field(s): {', '.join(missing)}",
                             file=path)
        robot = entry.get("robot", "")
        if not isinstance(robot, str):
            raise GspnrError(f"entry {i}: robot must be a string", file=path)
        servers.append(MockServer(entry["server"], entry["action_type"], robot))
    return servers


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m gspnr_cli.execution.mock_robots",
        description="Mock robots: ROS 2 action servers that accept goals and finish them "
                    "after random durations. Prints 'ready' when all servers are up; stops "
                    "on SIGINT/SIGTERM.")
    parser.add_argument("--spec", required=True,
                        help='JSON list of {"server", "action_type", "robot"}')
    parser.add_argument("--time-scale", type=float, default=1.0,
                        help="model time units per wall second (default 1)")
    parser.add_argument("--reject", type=float, default=0.0,
                        help="probability that a goal is rejected")
    parser.add_argument("--abort", type=float, default=0.0,
                        help="probability that an accepted goal aborts")
    parser.add_argument("--hang", nargs="+", action="extend", default=[], metavar="GLOB",
                        help="servers (full name or last component) whose goals never end")
    parser.add_argument("--default-mean", type=float, default=10.0,
                        help="mean duration (model time) of goals without an 'order' field")
    parser.add_argument("--feedback-period", type=float, default=0.2,
                        help="wall seconds between feedback messages")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--record", default=None,
                        help="append one JSON line per event to this file")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS domain id (default: ROS_DOMAIN_ID)")
    args = parser.parse_args(argv)
    options = MockOptions(time_scale=args.time_scale, reject=args.reject, abort=args.abort,
                          hang=args.hang, default_mean=args.default_mean, seed=args.seed,
                          record=args.record, domain_id=args.domain_id,
                          feedback_period=args.feedback_period)

    def ready() -> None:
        print("ready", flush=True)

    try:
        serve(load_spec(args.spec), options, ready=ready)
    except GspnrError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
