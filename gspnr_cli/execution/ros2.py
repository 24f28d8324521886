"""The ROS 2 backend: goals go to ROS 2 action servers, speaking the action protocol.

:class:`Ros2Backend` is the :class:`~gspnr_cli.execution.backend.Backend` the executor calls.
One node (default ``/gspnr_executor``) in a private rclpy context carries it; the work is done
by the modules beside this one, one concept each:

- :mod:`~gspnr_cli.execution.ros_action_client`: the client side of the action protocol (goal
  send, result, cancel, feedback; UUIDs made here; the bounded waits: ``lost_after``,
  ``cancel_wait``, restarted server processes, duplicate servers warned about during a run);
- :mod:`~gspnr_cli.execution.ros_responses`: the one ``Waitable`` its service clients wait in;
- :mod:`~gspnr_cli.execution.ros_graph`: what the ROS graph says (preflight checks: missing,
  mistyped and duplicate servers; server processes);
- :mod:`~gspnr_cli.execution.ros_nav2`: Nav2-shaped goals (stamps, orientations) and results;
- :mod:`~gspnr_cli.execution.ros_setup`: the context (``--ros-args``), the node, its ``~/state``
  topic and the ROS citizen parts of :mod:`~gspnr_cli.execution.ros_node`;
- :mod:`~gspnr_cli.execution.ros_clock`: model time from the wall clock or ``/clock``.

Threads: a single-threaded rclpy executor spins the node on a background thread, and everything
that touches a client happens there. The caller's thread posts commands through a guard
condition (:meth:`Ros2Backend._post`, :meth:`Ros2Backend._call`); the ROS thread turns
responses into :class:`~gspnr_cli.execution.backend.GoalEvent` values on a thread-safe queue
that :meth:`Ros2Backend.wait` blocks on. A timer on the ROS thread (every quarter of the
shorter of ``lost_after`` and ``cancel_wait``, 0.05 to 0.5 s) watches the goals; once the first
goal was sent, every 2 s it also counts the servers offering each action name (a second server
on a name is warned about once per name, as a ``warning`` event). :meth:`Ros2Backend.preflight`
refuses such names, and names served with another action type, before anything is sent.
:meth:`Ros2Backend.cancel_previous` cancels a previous executor's goals by their UUIDs.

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
from collections.abc import Callable, Collection, Sequence
from typing import Any, Self

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.execution import ros_graph, rosenv
from gspnr_cli.execution.backend import FEEDBACK, LOST, GoalEvent, GoalRequest, ServerCheck
from gspnr_cli.execution.ros_action_client import CANCEL_REJECTED, ActionGoal, ActionProtocolClient
from gspnr_cli.execution.ros_clock import ModelClock
from gspnr_cli.execution.ros_nav2 import complete_poses
from gspnr_cli.execution.ros_setup import create_node, executor_node, init_context, state_publisher

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_CANCEL_WAIT", "DEFAULT_LOST_AFTER", "Ros2Backend", "feedback_servers"]

#: Default wall seconds a goal may take to end after its cancellation was asked (and to answer
#: a goal request) before it is given up as ``lost``.
DEFAULT_CANCEL_WAIT = 5.0
#: Default wall seconds a goal's action server may be unavailable before the goal is ``lost``
#: (the executor node's ROS parameter ``lost_after``; the config's ``ros: {lost_after: ...}``).
DEFAULT_LOST_AFTER = 3.0

_CALL_TIMEOUT = 5.0       # wall seconds to wait for the ROS thread to run a posted call
_JOIN_TIMEOUT = 3.0       # wall seconds close() waits for the spin thread
_GRAPH_PERIOD = 2.0       # wall seconds between checks for duplicate servers during a run
_SIM_POLL = 0.02          # wall seconds between two looks at the simulated clock in wait()

#: Nav2 goal completion, under the name tests (and older callers) import it by.
_complete_poses = complete_poses


class Ros2Backend:
    """A :class:`~gspnr_cli.execution.backend.Backend` over ROS 2 actions (rclpy).

    ``time_scale``: model time units per wall second (model time = wall seconds since
    construction x ``time_scale``). ``domain_id``: the ROS domain (``None``: the environment's).
    ``feedback``: whose goals' feedback to receive: ``True`` (every server), ``False`` (none: no
    feedback subscription at all) or a collection of fully resolved server names.
    ``feedback_interval``: at most one ``feedback`` event per goal per that many wall
    seconds. ``lost_after``: wall seconds a goal's server may be unavailable before the goal is
    ``lost`` (also: how long a goal waits for its server to appear before being sent).
    ``cancel_wait``: wall seconds a goal may take to end once its cancellation was asked (the
    cancel's answer and the result), and a server to answer a goal request, before the goal is
    ``lost`` (default :data:`DEFAULT_CANCEL_WAIT`); also bounds :meth:`cancel_previous`.
    ``use_sim_time``: model time follows the ROS clock of ``/clock`` (``rosgraph_msgs/Clock``,
    the node's ``use_sim_time`` parameter): ``time_scale`` model units per simulated second
    from the first clock reading; :meth:`preflight` waits for a clock, :meth:`wait` ends
    when the simulated time reaches its deadline (the bounded waits of ``lost_after`` and
    ``cancel_wait`` stay on the wall clock). ``ros_args``: ROS arguments for ``rclpy.init()``
    (``--ros-args -r __node:=NAME -r __ns:=/NS -p lost_after:=10 ...``): the node's name and
    namespace, and overrides of its read-only ROS parameters (:data:`rosenv.EXECUTOR_PARAMETERS`,
    declared with the values above as defaults; ``use_sim_time`` too); one that rcl cannot
    parse raises :class:`GspnrError` with one line naming it. The node offers the parameter
    services (``ros2 param get /gspnr_executor lost_after``).
    """

    def __init__(self, time_scale: float = 1.0, domain_id: int | None = None,
                 node_name: str = "gspnr_executor", feedback_interval: float = 1.0,
                 lost_after: float | None = None, cancel_wait: float = DEFAULT_CANCEL_WAIT,
                 feedback: bool | Collection[str] = True, use_sim_time: bool = False,
                 ros_args: Sequence[str] = ()):
        if lost_after is None:
            lost_after = DEFAULT_LOST_AFTER
        self._use_sim_time = bool(use_sim_time)
        _check_settings(time_scale, feedback_interval, lost_after, cancel_wait)
        self._time_scale = float(time_scale)
        self._feedback_interval = float(feedback_interval)
        self._lost_after = float(lost_after)
        self._cancel_wait = float(cancel_wait)
        self._feedback = feedback if isinstance(feedback, bool) else frozenset(feedback)

        rosenv.prepare_environment(domain_id)
        rclpy = rosenv.require_rclpy()
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self._string_cls = rosenv.import_message("std_msgs/msg/String")
        self._events: queue.Queue[GoalEvent] = queue.Queue()
        self._commands: collections.deque[Callable[[], None]] = collections.deque()
        self._action_classes: dict[str, Any] = {}
        self._known_ids: set[int] = set()            # caller thread
        self._closed = False
        self._stopping = False
        self._next_graph_check = 0.0
        self._running = False                        # a goal was sent (preflight is over)

        self._context = init_context(ros_args, domain_id)
        try:
            self._node = create_node(rclpy, self._context, node_name, use_sim_time)
            self._apply_parameters(rosenv.declare_parameters(self._node, {
                "lost_after": self._lost_after, "cancel_wait": self._cancel_wait,
                "feedback": self._feedback is not False, "feedback_interval": self._feedback_interval,
                "time_scale": self._time_scale}))
            self._state_pub = state_publisher(self._node, self._string_cls)
            self._ros_node = executor_node(self._node, self._state_pub, self._string_cls)
            self._wake = self._node.create_guard_condition(self._run_commands)
            self._client = ActionProtocolClient(
                self._node, self._action_class, self._emit, feedback=self._feedback,
                feedback_interval=self._feedback_interval, lost_after=self._lost_after,
                cancel_wait=self._cancel_wait)
            period = min(0.5, max(0.05, min(self._lost_after, self._cancel_wait) / 4))
            self._watch_timer = self._node.create_timer(period, self._watch)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self._node)
        except BaseException:
            self._context.try_shutdown()
            raise
        self._clock = ModelClock(self._node, self._time_scale, self._use_sim_time)
        self._thread = threading.Thread(target=self._spin, name="gspnr-ros2-executor",
                                        daemon=True)
        self._thread.start()
        # a daemon thread still inside rcl at interpreter exit aborts the process
        atexit.register(self.close)

    def _apply_parameters(self, params: dict[str, Any]) -> None:
        """The node's ROS parameters in force (:func:`rosenv.declare_parameters`)."""
        self._lost_after = params["lost_after"]
        self._cancel_wait = params["cancel_wait"]
        self._feedback_interval = params["feedback_interval"]
        if not params["feedback"]:
            self._feedback = False
        self._use_sim_time = bool(self._node.get_parameter("use_sim_time").value)

    # --- Backend ----------------------------------------------------------------------------

    @property
    def time_scale(self) -> float:
        """Model time units per wall (or, with ``use_sim_time``, simulated) second."""
        return self._time_scale

    @property
    def lost_after(self) -> float:
        """Wall seconds a goal's server may be unavailable before the goal is ``lost``."""
        return self._lost_after

    @property
    def node_name(self) -> str:
        """The node's fully qualified name (e.g. ``/gspnr_executor``)."""
        return self._node.get_fully_qualified_name()

    @property
    def cancel_wait(self) -> float:
        """Wall seconds a cancelled goal may take to end before it is ``lost``."""
        return self._cancel_wait

    def now(self) -> float:
        """Current model time (:class:`~gspnr_cli.execution.ros_clock.ModelClock`)."""
        return self._clock.now()

    def preflight(self, requests: list[GoalRequest], timeout: float) -> list[ServerCheck]:
        """Import every action type and build every goal (raising :class:`GspnrError`, one
        line per problem, on user errors), then wait up to ``timeout`` wall seconds for every
        server (with ``use_sim_time``, first for a ``/clock``). Sends nothing. A check fails
        (``ok`` False) when no server answers (``missing``), when the name is served with
        another action type (``type``: the graph's type named; found without waiting for the
        timeout), or when more than one server offers the name (``duplicate``: the nodes
        named): :func:`gspnr_cli.execution.ros_graph.wait_for_servers`."""
        if self._use_sim_time:
            self._clock.wait_for_clock(timeout)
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
        servers = self._call(lambda: [self._client.server(k) for k in keys])
        return ros_graph.wait_for_servers(self._node, keys, servers, timeout)

    def send_goal(self, request: GoalRequest) -> None:
        if self._closed:
            raise RuntimeError("Ros2Backend is closed")
        if request.goal_id in self._known_ids:
            raise ValueError(f"goal id {request.goal_id} was already sent")
        self._known_ids.add(request.goal_id)
        self._running = True     # from now on, a second server on a name is warned about
        if self._ros_node is not None:
            self._ros_node.goal_sent(request)
        try:
            rosenv.check_action_name(request.server)
            cls = self._action_class(request.action_type)
            message = rosenv.goal_message(cls, request.goal, request.action_type)
        except GspnrError as e:
            self._emit(request.goal_id, LOST, detail=f"goal not sent: {e}")
            return
        goal = ActionGoal(request, message, (request.server, request.action_type), time.monotonic())
        self._post(lambda: self._client.start(goal))

    def cancel_goal(self, goal_id: int) -> None:
        if goal_id not in self._known_ids:
            raise KeyError(f"unknown goal id {goal_id}")
        if not self._closed:
            self._post(lambda: self._client.cancel(goal_id))

    def cancel_previous(self, goals: list[tuple[str, str, str]]) -> None:
        """Send a CancelGoal request for each ``(server, action type, uuid hex)`` (goals a
        previous executor left running) and wait, at most ``cancel_wait`` wall seconds
        overall, for the answers (servers that are not up yet are waited for within the same
        bound). Unknown ids (code 2) and goals that already ended (code 3) are ignored; a
        refusal or a missing answer is logged as a warning. Emits no events. A uuid that is
        not 32 hex digits raises :class:`GspnrError`."""
        if self._closed:
            raise RuntimeError("Ros2Backend is closed")
        wanted = [self._previous_goal(*g) for g in goals]
        if not wanted:
            return
        deadline = time.monotonic() + self._cancel_wait
        servers = self._call(lambda: {k: self._client.server(k) for k, _ in wanted})
        answers: dict[int, concurrent.futures.Future] = {}
        pending = list(range(len(wanted)))
        while pending and time.monotonic() < deadline:
            up = [i for i in pending if servers[wanted[i][0]].ready()]
            for i in up:
                answers[i] = self._call(functools.partial(self._client.cancel_by_id, *wanted[i]))
            pending = [i for i in pending if i not in up]
            if pending:
                time.sleep(0.05)
        for i in pending:
            log.warning("previous goal %s on '%s' not cancelled: the server is not available",
                        wanted[i][1].hex(), wanted[i][0][0])
        for i, fut in answers.items():
            self._previous_answer(wanted[i], fut, deadline)

    def _previous_goal(self, server: str, action_type: str, hexid: str) -> tuple[tuple[str, str], bytes]:
        """``((server, action type), raw uuid)`` of a previous goal, checked."""
        try:
            raw = bytes.fromhex(hexid)
        except (TypeError, ValueError):
            raw = b""
        if len(raw) != 16:
            raise GspnrError(f"goal uuid {hexid!r} of '{server}' is not 32 hex digits")
        rosenv.check_action_name(server)
        self._action_class(action_type)
        return (server, action_type), raw

    def _previous_answer(self, wanted: tuple[tuple[str, str], bytes],
                         fut: concurrent.futures.Future, deadline: float) -> None:
        """Wait (until ``deadline``) for the answer to a previous goal's cancel; warn unless it
        was cancelled, unknown or already ended."""
        (server, _), raw = wanted
        try:
            code = fut.result(max(0.0, deadline - time.monotonic()))
        except concurrent.futures.TimeoutError:
            log.warning("previous goal %s on '%s': no answer to the cancel request within "
                        "%g s", raw.hex(), server, self._cancel_wait)
            return
        except Exception as e:      # noqa: BLE001
            log.warning("previous goal %s on '%s': cancel failed: %s", raw.hex(), server, e)
            return
        if code == CANCEL_REJECTED:
            log.warning("previous goal %s on '%s': the server refused to cancel it",
                        raw.hex(), server)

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
            elif self._use_sim_time:    # simulated seconds are not wall seconds: poll the clock
                while True:             # ends at the deadline, or with an event (wake() too)
                    left = (until - self.now()) / self._time_scale
                    try:
                        events.append(self._events.get(timeout=min(left, _SIM_POLL)) if left > 0
                                      else self._events.get_nowait())
                        break
                    except queue.Empty:
                        if left <= 0:
                            raise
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
        if self._ros_node is not None and self._ros_node.attached:
            state_json = self._ros_node.state(state_json)   # stamp, run id, net id, end reason
        self._state_pub.publish(self._string_cls(data=state_json))

    def attach_run(self, controls, **run: Any) -> None:
        """The run starts: ``~/pause``, ``~/resume_decisions`` and ``~/stop`` drive
        ``controls`` (the executor); diagnostics, markers and the state carry the run's ids,
        robots and places (``run``: the keywords of
        :meth:`gspnr_cli.execution.ros_node.ExecutorNode.attach`)."""
        if self._ros_node is not None:
            self._ros_node.attach(controls, **run)

    def run_ended(self, reason: str, state_json: str) -> None:
        """The run ended: its last state, with the end reason, stays latched on ``~/state``."""
        if self._ros_node is not None and self._ros_node.attached and not self._closed:
            self._ros_node.ended(reason, state_json)

    def close(self) -> None:
        """Stop the ROS thread, destroy the node and shut the context down (bounded: a few
        seconds at most). Goals still active get a cancel request first (best effort)."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        if self._thread.is_alive():
            try:   # send cancel requests for whatever still runs, and let them go out
                self._call(self._client.cancel_all, timeout=1.0)
            except Exception as e:  # noqa: BLE001 - best effort
                log.debug("cancelling the remaining goals failed: %s", e)
        if self._ros_node is not None and self._ros_node.attached:
            self._ros_node.flush(1.0)   # the last state and diagnostics reach their subscribers
        self._stopping = True
        try:
            self._wake.trigger()
        except Exception as e:     # noqa: BLE001
            log.debug("waking the ROS 2 executor failed: %s", e)
        self._thread.join(_JOIN_TIMEOUT)
        if self._thread.is_alive():
            log.warning("ROS 2 executor thread did not stop within %.0f s", _JOIN_TIMEOUT)
        else:
            self._destroy()
        try:
            self._context.try_shutdown()
        except Exception as e:          # noqa: BLE001
            log.warning("error while shutting the ROS 2 context down: %s", e)

    def _destroy(self) -> None:
        """Destroy the clients, the citizen parts and the node (the ROS thread has stopped)."""
        try:
            self._executor.shutdown(timeout_sec=0)
            self._client.destroy()
            if self._ros_node is not None:
                self._ros_node.close()
            self._node.destroy_node()
        except Exception as e:      # noqa: BLE001
            log.warning("error while destroying the ROS 2 node: %s", e)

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

    def _processes(self, server: str) -> dict[tuple, str]:
        """The graph's server processes on ``server`` (:func:`ros_graph.processes`)."""
        return ros_graph.processes(self._node, server)

    def _emit(self, goal_id: int, kind: str, *, result: dict | None = None,
              feedback: dict | None = None, detail: str = "", uuid: str = "") -> None:
        """Queue a goal event for :meth:`wait` (and tell the citizen parts, feedback aside)."""
        if self._ros_node is not None and kind != FEEDBACK:
            self._ros_node.goal_event(goal_id, kind, detail)
        self._events.put(GoalEvent(goal_id, kind, self.now(), result=result,
                                   feedback=feedback, detail=detail, uuid=uuid))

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

    def _watch(self) -> None:
        """Timer: duplicate servers (once a goal was sent, every :data:`_GRAPH_PERIOD` s);
        goals to send, lost or past their deadlines (:meth:`ActionProtocolClient.watch`)."""
        now = time.monotonic()
        if self._running and now >= self._next_graph_check:
            self._next_graph_check = now + _GRAPH_PERIOD
            self._client.warn_duplicates()
        self._client.watch(now)


def _check_settings(time_scale, feedback_interval, lost_after, cancel_wait) -> None:
    """Refuse a time scale that is not a positive number, a negative feedback interval, and a
    ``lost_after`` or ``cancel_wait`` that is not a positive number of seconds."""
    if not (isinstance(time_scale, (int, float)) and math.isfinite(time_scale)
            and time_scale > 0):
        raise GspnrError(f"time scale must be a positive number, got {time_scale!r}")
    if not (isinstance(feedback_interval, (int, float)) and feedback_interval >= 0):
        raise GspnrError(f"feedback interval must be >= 0 seconds, got "
                         f"{feedback_interval!r}")
    for what, value in (("lost-after", lost_after), ("cancel wait", cancel_wait)):
        if isinstance(value, bool) or not (isinstance(value, (int, float))
                                           and math.isfinite(value) and value > 0):
            raise GspnrError(f"{what} must be a positive number of seconds, got {value!r}")


def feedback_servers(plan) -> frozenset[str]:
    """The fully resolved server names whose goals' feedback an execution plan uses (its
    activities with ``feedback`` set, for each robot of their class): pass it as
    ``Ros2Backend(feedback=...)`` so that no other feedback topic is subscribed to."""
    return frozenset(plan.server_of(robot, act) for act in plan.activities.values()
                     if act.feedback for robot in plan.robots if robot.cls == act.robot_class)
