"""The ROS 2 backend: goals go to ROS 2 action servers through rclpy action clients.

One node (default ``/gspnr_executor``) in a private rclpy context holds one action client per
distinct (server name, action type) and the ``~/state`` publisher. A single-threaded rclpy
executor spins it on a background thread; everything that touches an action client (sending
goals, cancelling, reading responses) happens on that thread: the caller's thread posts
commands through a guard condition, and the ROS thread turns responses into
:class:`~gspnr_cli.execution.backend.GoalEvent` values on a thread-safe queue that
:meth:`Ros2Backend.wait` blocks on. A 4 Hz timer on the ROS thread watches the servers of
active goals: a server that stays unavailable for ``lost_after`` wall seconds loses its goals
(``lost``). How soon a server vanishes from the ROS graph depends on how it stopped: a process
that shuts down cleanly (SIGINT/SIGTERM handled, node destroyed) is gone within a fraction of a
second; one that is killed (SIGKILL, power loss, cable) only when its DDS participant's lease
expires (Fast DDS: 20 s by default, set by the *robot's* profile).

rclpy is imported lazily (in the constructor), and the context is initialised without rclpy's
signal handlers: Ctrl-C is the caller's.
"""

from __future__ import annotations

import atexit
import collections
import concurrent.futures
import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Self

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.execution import rosenv
from gspnr_cli.execution.backend import (
    ABORTED,
    ACCEPTED,
    CANCELLED,
    FEEDBACK,
    LOST,
    REJECTED,
    SUCCEEDED,
    GoalEvent,
    GoalRequest,
    ServerCheck,
)

log = logging.getLogger(__name__)

# action_msgs/msg/GoalStatus and action_msgs/srv/CancelGoal codes (stable across ROS 2
# releases; spelled out so that this module needs no import for them)
_STATUS_SUCCEEDED = 4
_STATUS_CANCELED = 5
_STATUS_ABORTED = 6
_CANCEL_OK = 0
_CANCEL_REJECTED = 1

_CALL_TIMEOUT = 5.0       # wall seconds to wait for the ROS thread to run a posted call
_JOIN_TIMEOUT = 3.0       # wall seconds close() waits for the spin thread


@dataclass(eq=False)
class _Goal:
    """The ROS thread's record of one goal."""

    request: GoalRequest
    message: Any
    key: tuple[str, str]
    created: float                   # monotonic, when send_goal was called
    sent: bool = False
    handle: Any = None               # ClientGoalHandle once accepted
    cancel_requested: bool = False
    cancel_sent: bool = False
    done: bool = False
    last_feedback: float = -math.inf


class Ros2Backend:
    """A :class:`~gspnr_cli.execution.backend.Backend` over ROS 2 actions (rclpy).

    ``time_scale``: model time units per wall second (model time = wall seconds since
    construction x ``time_scale``). ``domain_id``: the ROS domain (``None``: the environment's).
    ``feedback_interval``: at most one ``feedback`` event per goal per that many wall
    seconds. ``lost_after``: wall seconds a goal's server may be unavailable before the goal is
    ``lost`` (also: how long a goal waits for its server to appear before being sent).
    """

    def __init__(self, time_scale: float = 1.0, domain_id: int | None = None,
                 node_name: str = "gspnr_executor", feedback_interval: float = 1.0,
                 lost_after: float = 3.0):
        if not (isinstance(time_scale, (int, float)) and math.isfinite(time_scale)
                and time_scale > 0):
            raise GspnrError(f"time scale must be a positive number, got {time_scale!r}")
        if not (isinstance(feedback_interval, (int, float)) and feedback_interval >= 0):
            raise GspnrError(f"feedback interval must be >= 0 seconds, got "
                             f"{feedback_interval!r}")
        if not (isinstance(lost_after, (int, float)) and math.isfinite(lost_after)
                and lost_after > 0):
            raise GspnrError(f"lost-after must be a positive number of seconds, got "
                             f"{lost_after!r}")
        self._time_scale = float(time_scale)
        self._feedback_interval = float(feedback_interval)
        self._lost_after = float(lost_after)

        rosenv.prepare_environment(domain_id)
        rclpy = rosenv.require_rclpy()
        from rclpy.context import Context
        from rclpy.exceptions import InvalidNodeNameException
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self._string_cls = rosenv.import_message("std_msgs/msg/String")
        self._events: queue.Queue[GoalEvent] = queue.Queue()
        self._commands: collections.deque[Callable[[], None]] = collections.deque()
        self._goals: dict[int, _Goal] = {}           # ROS thread only
        self._clients: dict[tuple[str, str], Any] = {}  # created on the ROS thread
        self._unready_since: dict[tuple[str, str], float | None] = {}
        self._action_classes: dict[str, Any] = {}
        self._known_ids: set[int] = set()            # caller thread
        self._closed = False
        self._stopping = False

        self._context = Context()
        rclpy.init(args=[], context=self._context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            try:
                self._node = rclpy.create_node(node_name, context=self._context,
                                               start_parameter_services=False)
            except InvalidNodeNameException as e:
                raise GspnrError(f"invalid ROS node name '{node_name}': "
                                 f"{str(e).splitlines()[0]}") from None
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._state_pub = self._node.create_publisher(self._string_cls, "~/state", latched)
            self._wake = self._node.create_guard_condition(self._run_commands)
            period = min(0.25, max(0.05, self._lost_after / 4))
            self._watch_timer = self._node.create_timer(period, self._watch_servers)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self._node)
        except BaseException:
            self._context.try_shutdown()
            raise
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._spin, name="gspnr-ros2-executor",
                                        daemon=True)
        self._thread.start()
        # a daemon thread still inside rcl at interpreter exit aborts the process
        atexit.register(self.close)

    # --- Backend ----------------------------------------------------------------------------

    @property
    def node_name(self) -> str:
        """The node's fully qualified name (e.g. ``/gspnr_executor``)."""
        return self._node.get_fully_qualified_name()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self._time_scale

    def preflight(self, requests: list[GoalRequest], timeout: float) -> list[ServerCheck]:
        """Import every action type and build every goal (raising :class:`GspnrError`, one
        line per problem, on user errors), then wait up to ``timeout`` wall seconds for every
        server. Sends nothing."""
        errors: list[GspnrError] = []
        seen_errors: set[str] = set()
        pairs: dict[tuple[str, str], None] = {}
        for req in requests:
            try:
                rosenv.check_action_name(req.server)
                cls = self._action_class(req.action_type)
                rosenv.goal_message(cls, req.goal, req.action_type)
            except GspnrError as e:
                if str(e) not in seen_errors:
                    seen_errors.add(str(e))
                    errors.append(e)
                continue
            pairs[(req.server, req.action_type)] = None
        if errors:
            raise errors[0] if len(errors) == 1 else GspnrErrors(errors)

        keys = list(pairs)
        clients = self._call(lambda: [self._client(k) for k in keys])
        deadline = time.monotonic() + max(0.0, timeout)
        ready = [False] * len(keys)
        while True:
            ready = [r or c.server_is_ready() for r, c in zip(ready, clients)]
            left = deadline - time.monotonic()
            if all(ready) or left <= 0:
                break
            time.sleep(min(0.05, left))
        checks = []
        for (server, action_type), ok in zip(keys, ready):
            detail = "" if ok else self._missing_detail(server, action_type, timeout)
            checks.append(ServerCheck(server, action_type, ok, detail))
        return checks

    def send_goal(self, request: GoalRequest) -> None:
        if self._closed:
            raise RuntimeError("Ros2Backend is closed")
        if request.goal_id in self._known_ids:
            raise ValueError(f"goal id {request.goal_id} was already sent")
        self._known_ids.add(request.goal_id)
        try:
            rosenv.check_action_name(request.server)
            cls = self._action_class(request.action_type)
            message = rosenv.goal_message(cls, request.goal, request.action_type)
        except GspnrError as e:
            self._emit(request.goal_id, LOST, detail=f"goal not sent: {e}")
            return
        goal = _Goal(request, message, (request.server, request.action_type), time.monotonic())
        self._post(lambda: self._start(goal))

    def cancel_goal(self, goal_id: int) -> None:
        if goal_id not in self._known_ids:
            raise KeyError(f"unknown goal id {goal_id}")
        if not self._closed:
            self._post(lambda: self._cancel(goal_id))

    def wait(self, until: float | None) -> list[GoalEvent]:
        events: list[GoalEvent] = []
        try:
            if until is None:
                while True:     # wake up now and then only to notice a dead ROS thread
                    try:
                        events.append(self._events.get(timeout=1.0))
                        break
                    except queue.Empty:
                        if not self._thread.is_alive():
                            raise RuntimeError("the ROS 2 executor thread has stopped")
            else:
                left = (until - self.now()) / self._time_scale
                events.append(self._events.get(timeout=left) if left > 0
                              else self._events.get_nowait())
        except queue.Empty:
            return events
        while True:
            try:
                events.append(self._events.get_nowait())
            except queue.Empty:
                return events

    def wake(self) -> None:
        """Make a blocked :meth:`wait` return now (thread- and signal-safe): a stop was asked."""
        self._events.put(GoalEvent(-1, "wake", self.now()))

    def publish_state(self, state_json: str) -> None:
        if self._closed:
            return
        self._state_pub.publish(self._string_cls(data=state_json))

    def close(self) -> None:
        """Stop the ROS thread, destroy the node and shut the context down (bounded: a few
        seconds at most). Goals still active get a cancel request first (best effort)."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        if self._thread.is_alive():
            try:   # send cancel requests for whatever still runs, and let them go out
                self._call(self._cancel_all, timeout=1.0)
            except Exception as e:  # noqa: BLE001 - best effort
                log.debug("cancelling the remaining goals failed: %s", e)
        self._stopping = True
        try:
            self._wake.trigger()
        except Exception as e:     # noqa: BLE001
            log.debug("waking the ROS 2 executor failed: %s", e)
        self._thread.join(_JOIN_TIMEOUT)
        if self._thread.is_alive():
            log.warning("ROS 2 executor thread did not stop within %.0f s", _JOIN_TIMEOUT)
        else:
            try:
                self._executor.shutdown(timeout_sec=0)
                for client in self._clients.values():
                    client.destroy()
                self._node.destroy_node()
            except Exception as e:      # noqa: BLE001
                log.warning("error while destroying the ROS 2 node: %s", e)
        try:
            self._context.try_shutdown()
        except Exception as e:          # noqa: BLE001
            log.warning("error while shutting the ROS 2 context down: %s", e)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- caller-thread helpers ----------------------------------------------------------------

    def _action_class(self, action_type: str):
        cls = self._action_classes.get(action_type)
        if cls is None:
            cls = self._action_classes[action_type] = rosenv.import_action(action_type)
        return cls

    def _post(self, fn: Callable[[], None]) -> None:
        self._commands.append(fn)
        self._wake.trigger()

    def _call(self, fn: Callable[[], Any], timeout: float = _CALL_TIMEOUT) -> Any:
        """Run ``fn`` on the ROS thread and return its result (or raise its exception)."""
        future: concurrent.futures.Future = concurrent.futures.Future()

        def run() -> None:
            try:
                future.set_result(fn())
            except BaseException as e:  # noqa: BLE001 - handed to the caller
                future.set_exception(e)

        self._post(run)
        try:
            return future.result(timeout)
        except concurrent.futures.TimeoutError:
            raise RuntimeError("the ROS 2 executor thread did not answer") from None

    def _missing_detail(self, server: str, action_type: str, timeout: float) -> str:
        try:
            from rclpy.action.graph import get_action_names_and_types
            others = dict(self._call(lambda: get_action_names_and_types(self._node)))
        except Exception:      # noqa: BLE001 - the detail is only a hint
            others = {}
        types = others.get(server)
        if types and action_type not in types:
            return (f"action server '{server}' has type {', '.join(types)}, "
                    f"not {action_type}")
        return (f"action server '{server}' ({action_type}) not available after "
                f"{timeout:g} s ({rosenv.describe_environment()})")

    def _emit(self, goal_id: int, kind: str, *, result: dict | None = None,
              feedback: dict | None = None, detail: str = "") -> None:
        self._events.put(GoalEvent(goal_id, kind, self.now(), result=result,
                                   feedback=feedback, detail=detail))

    # --- the ROS thread ---------------------------------------------------------------------

    def _spin(self) -> None:
        while not self._stopping and self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=1.0)
            except Exception:
                if self._stopping or not self._context.ok():
                    break
                log.exception("error in the ROS 2 executor")

    def _run_commands(self) -> None:
        while self._commands:
            fn = self._commands.popleft()
            try:
                fn()
            except Exception:
                log.exception("error in a ROS 2 backend command")

    def _client(self, key: tuple[str, str]):
        client = self._clients.get(key)
        if client is None:
            from rclpy.action import ActionClient
            server, action_type = key
            try:
                client = ActionClient(self._node, self._action_class(action_type), server)
            except ValueError as e:          # invalid names (normally caught before)
                raise GspnrError(f"invalid action server name '{server}': "
                                 f"{str(e).splitlines()[0]}") from None
            self._clients[key] = client
            self._unready_since[key] = None
        return client

    def _finish(self, goal: _Goal, kind: str, **fields: Any) -> None:
        """Emit a goal's terminal event (only the first one counts)."""
        if goal.done:
            return
        goal.done = True
        self._goals.pop(goal.request.goal_id, None)
        self._emit(goal.request.goal_id, kind, **fields)

    def _start(self, goal: _Goal) -> None:
        self._goals[goal.request.goal_id] = goal
        try:
            client = self._client(goal.key)
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent: {e}")
            return
        if client.server_is_ready():
            self._unready_since[goal.key] = None
            self._dispatch(goal, client)
        # else: the watch timer sends it when the server appears, or loses it

    def _dispatch(self, goal: _Goal, client) -> None:
        goal.sent = True
        try:
            future = client.send_goal_async(
                goal.message, feedback_callback=functools.partial(self._on_feedback, goal))
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent to '{goal.request.server}': {e}")
            return
        future.add_done_callback(functools.partial(self._on_goal_response, goal))

    def _on_goal_response(self, goal: _Goal, future) -> None:
        try:
            handle = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"no answer from '{goal.request.server}': {e}")
            return
        if goal.done:               # lost (or cancelled) meanwhile: do not leave it running
            if handle.accepted:
                handle.cancel_goal_async()
            return
        if not handle.accepted:
            self._finish(goal, REJECTED,
                         detail=f"goal rejected by action server '{goal.request.server}'")
            return
        goal.handle = handle
        self._emit(goal.request.goal_id, ACCEPTED)
        handle.get_result_async().add_done_callback(functools.partial(self._on_result, goal))
        if goal.cancel_requested:
            self._send_cancel(goal)

    def _on_result(self, goal: _Goal, future) -> None:
        if goal.done:
            return
        try:
            response = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"no result from '{goal.request.server}': {e}")
            return
        status = response.status
        if status == _STATUS_SUCCEEDED:
            self._finish(goal, SUCCEEDED, result=rosenv.to_plain(response.result))
        elif status == _STATUS_ABORTED:
            self._finish(goal, ABORTED, result=rosenv.to_plain(response.result),
                         detail=f"aborted by action server '{goal.request.server}'")
        elif status == _STATUS_CANCELED:
            self._finish(goal, CANCELLED)
        else:
            self._finish(goal, LOST, detail=f"action server '{goal.request.server}' ended "
                                            f"the goal with status {status} (unknown goal)")

    def _on_feedback(self, goal: _Goal, message) -> None:
        if goal.done or goal.handle is None:
            return
        now = time.monotonic()
        if now - goal.last_feedback < self._feedback_interval:
            return
        goal.last_feedback = now
        self._emit(goal.request.goal_id, FEEDBACK, feedback=rosenv.to_plain(message.feedback))

    def _cancel(self, goal_id: int) -> None:
        goal = self._goals.get(goal_id)
        if goal is None or goal.done:
            return
        goal.cancel_requested = True
        if goal.handle is not None:
            self._send_cancel(goal)
        elif not goal.sent:
            self._finish(goal, CANCELLED, detail="cancelled before it was sent")
        # else: sent, not answered yet: cancelled as soon as it is accepted

    def _send_cancel(self, goal: _Goal) -> None:
        if goal.cancel_sent:
            return
        goal.cancel_sent = True
        try:
            future = goal.handle.cancel_goal_async()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"cancel request to '{goal.request.server}' "
                                            f"failed: {e}")
            return
        future.add_done_callback(functools.partial(self._on_cancel_response, goal))

    def _on_cancel_response(self, goal: _Goal, future) -> None:
        if goal.done:
            return
        try:
            response = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"cancel request to '{goal.request.server}' "
                                            f"failed: {e}")
            return
        uuid = bytes(goal.handle.goal_id.uuid)
        canceling = any(bytes(g.goal_id.uuid) == uuid for g in response.goals_canceling)
        refused = response.return_code == _CANCEL_REJECTED or (
            response.return_code == _CANCEL_OK and not canceling)
        if refused:
            # the server keeps running the goal and we cannot stop it: give up on it
            self._finish(goal, LOST, detail=f"action server '{goal.request.server}' refused "
                                            f"to cancel the goal (it may still be running)")
        # otherwise the result (canceled, or the goal's own end) follows

    def _cancel_all(self) -> None:
        for goal_id in list(self._goals):
            self._cancel(goal_id)

    def _watch_servers(self) -> None:
        """Timer: send goals whose server appeared, lose goals whose server vanished."""
        if not self._goals:
            return
        now = time.monotonic()
        ready: dict[tuple[str, str], bool] = {}
        for goal in list(self._goals.values()):
            if goal.done:
                continue
            key = goal.key
            if key not in ready:
                client = self._clients[key]
                ready[key] = client.server_is_ready()
                if ready[key]:
                    self._unready_since[key] = None
                elif self._unready_since.get(key) is None:
                    self._unready_since[key] = now
            server = goal.request.server
            if not goal.sent:
                if ready[key]:
                    self._dispatch(goal, self._clients[key])
                elif now - goal.created >= self._lost_after:
                    self._finish(goal, LOST, detail=f"action server '{server}' "
                                                    f"({goal.request.action_type}) not "
                                                    f"available: goal not sent")
            elif not ready[key] and now - self._unready_since[key] >= self._lost_after:
                self._finish(goal, LOST, detail=f"action server '{server}' disappeared "
                                                f"(unavailable for {self._lost_after:g} s)")
