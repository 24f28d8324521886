"""The ROS 2 backend: goals go to ROS 2 action servers, speaking the action protocol.

One node (default ``/gspnr_executor``) in a private rclpy context holds, per distinct (server
name, action type), the three service clients of the ROS 2 action protocol
(``<server>/_action/send_goal``, ``.../get_result``, ``.../cancel_goal``) and, only when the
goals' feedback is wanted, a subscription to ``.../feedback``. The protocol makes the feedback
and status topics optional for a client; rclpy's ``ActionClient`` always subscribes to both, so
every feedback message of every robot would be received and deserialised even when unused
(most of the executor's CPU with many robots). Goal ids are UUIDs made here: the ``accepted``
event carries the robot-side id (hex), and :meth:`Ros2Backend.cancel_previous` cancels goals by
id. A single-threaded rclpy executor spins the node on a background thread; the clients wait
in one ``Waitable`` of this module (rclpy's executor would pay Python overhead per client per
wake-up: with three clients per robot, most of the CPU left). Everything that touches a client
happens on that thread: the caller's thread posts commands through a guard
condition, and the ROS thread turns responses into
:class:`~gspnr_cli.execution.backend.GoalEvent` values on a thread-safe queue that
:meth:`Ros2Backend.wait` blocks on.

A timer on the ROS thread (every quarter of the shorter of ``lost_after`` and ``cancel_wait``,
0.05 to 0.5 s) watches the goals:

- a server that stays unavailable for ``lost_after`` wall seconds loses its goals (``lost``).
  How soon a server vanishes from the ROS graph depends on how it stopped: a process that shuts
  down cleanly is gone within a fraction of a second; one that is killed (SIGKILL, power loss,
  cable) only when its DDS participant's lease expires (Fast DDS: 20 s by default, set by the
  *robot's* profile);
- a goal request unanswered for ``cancel_wait`` wall seconds is ``lost``;
- a server process replaced by a new one under the same node name (a robot restarted within
  ``lost_after``, before the graph noticed it was gone) is asked again for the results of its
  goals, for ``cancel_wait`` s: the new process answers UNKNOWN for the goals it never had, and
  they are ``lost`` at once (goals without a timeout would otherwise wait forever);
- a goal whose cancellation was asked ends within ``cancel_wait`` wall seconds: by its result
  (``cancelled``, or ``succeeded``/``aborted`` if it ended first: a result that races the
  cancel wins), or else ``lost`` with the cause (no answer to the cancel; cancel refused and
  no result; the server does not know the goal, e.g. a robot process restarted: then at once).

Once the first goal was sent, every 2 s it also counts the servers offering each action name
(their feedback publishers in the graph): a second server on a name (another fleet in the same
ROS domain, or a restarted robot whose dead process is still in the graph) is warned about once
per name, as a ``warning`` event (and a Python logging warning). :meth:`Ros2Backend.preflight` refuses such names, and names served with
another action type, before anything is sent.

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
import uuid as uuidlib
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import Any, Self

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.execution import rosenv
from gspnr_cli.execution.backend import (
    ABORTED,
    ACCEPTED,
    CANCELLED,
    DUPLICATE,
    FEEDBACK,
    LOST,
    MISMATCH,
    MISSING,
    REJECTED,
    SUCCEEDED,
    WARNING,
    GoalEvent,
    GoalRequest,
    ServerCheck,
)

log = logging.getLogger(__name__)

# action_msgs/msg/GoalStatus and action_msgs/srv/CancelGoal codes (stable across ROS 2
# releases; spelled out so that this module needs no import for them)
_STATUS_UNKNOWN = 0
_STATUS_SUCCEEDED = 4
_STATUS_CANCELED = 5
_STATUS_ABORTED = 6
_CANCEL_OK = 0
_CANCEL_REJECTED = 1
_CANCEL_UNKNOWN_GOAL = 2
_CANCEL_TERMINATED = 3

#: Default wall seconds a goal may take to end after its cancellation was asked (and to answer
#: a goal request) before it is given up as ``lost``.
DEFAULT_CANCEL_WAIT = 5.0
#: Default wall seconds a goal's action server may be unavailable before the goal is ``lost``
#: (the executor node's ROS parameter ``lost_after``; the config's ``ros: {lost_after: ...}``).
DEFAULT_LOST_AFTER = 3.0

_CALL_TIMEOUT = 5.0       # wall seconds to wait for the ROS thread to run a posted call
_JOIN_TIMEOUT = 3.0       # wall seconds close() waits for the spin thread
_GRAPH_PERIOD = 2.0       # wall seconds between checks for duplicate servers during a run
_SETTLE = 1.0             # wall seconds preflight keeps looking at the graph once all are up (0.3 s missed
                          # a second server on a name now and then: endpoints arrive participant by participant)
_FEEDBACK_SUFFIX = "_FeedbackMessage"
_UNNAMED = "(a node not yet named in the graph)"
_NAMES_WAIT = 2.0         # wall seconds preflight waits for the graph to name offering nodes
_SIM_POLL = 0.02          # wall seconds between two looks at the simulated clock in wait()
_RESTART_PERIOD = 1.0     # wall seconds between looks for restarted servers of running goals


def _request(client, request, callback: Callable[[Any], None]) -> None:
    """``client.call_async(request)``; ``callback(future)`` on the ROS thread when answered."""
    client.call_async(request).add_done_callback(callback)


def _responses_waitable(callback_group):
    """One rclpy ``Waitable`` that waits on the service clients of every server and resolves
    their futures when responses come (callbacks then run inline, on the ROS thread).

    rclpy's executor would wait on each client itself, at a Python cost per client and wake-up
    (and run each future's callbacks as a task of its own: one more wake-up per response); with
    three clients per robot that was most of this backend's CPU. The clients themselves are in
    a callback group the executor never waits on (:func:`_never_group`)."""
    from rclpy.waitable import NumberOfEntities, Waitable

    class Responses(Waitable):
        def __init__(self):
            super().__init__(callback_group)
            self.clients: list = []      # (client, its handle, the handle's pointer)
            self._ready: list = []
            self._entered: list = []

        def add(self, client) -> None:
            self.clients.append((client, client.handle, client.handle.pointer))

        def __enter__(self):
            self._entered = list(self.clients)
            for _, h, _ in self._entered:
                h.__enter__()

        def __exit__(self, t, v, tb):
            for _, h, _ in self._entered:
                h.__exit__(t, v, tb)
            self._entered = []

        def get_num_entities(self):
            return NumberOfEntities(num_clients=len(self._entered))

        def add_to_wait_set(self, wait_set):
            for _, h, _ in self._entered:
                wait_set.add_client(h)

        def is_ready(self, wait_set):
            ready = wait_set.get_ready_entities("client")
            if not ready:
                return False
            ready = set(ready)
            self._ready = [(c, h) for c, h, p in self._entered if p in ready]
            return bool(self._ready)

        def take_data(self):
            taken = []
            for c, h in self._ready:
                with h:
                    header, response = h.take_response(c.srv_type.Response)
                if header is not None:
                    taken.append((c, header.request_id.sequence_number, response))
            self._ready = []
            return taken

        async def execute(self, taken):
            for client, sequence, response in taken:
                try:
                    future = client.get_pending_request(sequence)
                except KeyError:       # a second server's answer to the same request
                    continue
                future.set_result(response)

    return Responses()


def _never_group():
    """A callback group whose entities rclpy's executor never waits on."""
    from rclpy.callback_groups import CallbackGroup

    class Never(CallbackGroup):
        def can_execute(self, entity):
            return False

        def beginning_execution(self, entity):
            return False

        def ending_execution(self, entity):
            pass

    return Never()


def _sim_time_parameter(on: bool) -> list:
    """The node's ``use_sim_time`` parameter override (none when off)."""
    if not on:
        return []
    from rclpy.parameter import Parameter

    return [Parameter("use_sim_time", Parameter.Type.BOOL, True)]


def _executor_node(node, state_pub, string_cls):
    """The node's diagnostics and services (:mod:`gspnr_cli.execution.ros_node`), or None
    (with a warning) when their message packages are not installed."""
    try:
        from gspnr_cli.execution.ros_node import ExecutorNode

        return ExecutorNode(node, state_pub, string_cls)
    except ImportError as e:
        log.warning("no /diagnostics and no ~/pause, ~/resume_decisions, ~/stop services: %s "
                    "(install gspnr[ros])", e)
        return None


def _is_pose_stamped(msg) -> bool:
    return type(msg).__name__ == "PoseStamped" and hasattr(msg, "header") \
        and hasattr(msg, "pose") and hasattr(msg.pose, "orientation")


def _stamped_poses(msg, template: Any) -> list[tuple[Any, bool, bool]]:
    """Every ``geometry_msgs/PoseStamped`` in goal message ``msg`` (depth first), each with
    whether the goal template left out its ``header.stamp`` and its ``pose.orientation``."""
    found: list[tuple[Any, bool, bool]] = []
    tmpl = template if isinstance(template, dict) else {}
    if _is_pose_stamped(msg):
        header = tmpl.get("header") if isinstance(tmpl.get("header"), dict) else {}
        pose = tmpl.get("pose") if isinstance(tmpl.get("pose"), dict) else {}
        found.append((msg, "stamp" not in header, "orientation" not in pose))
        return found
    fields = getattr(msg, "get_fields_and_field_types", None)
    if fields is None:
        return found
    for name in fields():
        value = getattr(msg, name)
        if hasattr(value, "get_fields_and_field_types"):
            found.extend(_stamped_poses(value, tmpl.get(name)))
    return found


def _complete_poses(message, request: GoalRequest, now_msg) -> None:
    """Nav2-shaped goals: a PoseStamped whose template has no ``header.stamp`` gets ``now_msg``
    (the node's current ROS time); one without ``pose.orientation`` faces its destination:
    yaw = atan2(dy, dx) from the request's origin (the map node the robot leaves) to the pose's
    position (identity when the origin is unknown or the same point)."""
    for pose, no_stamp, no_orientation in _stamped_poses(message, request.goal):
        if no_stamp:
            pose.header.stamp = now_msg
        if no_orientation and request.origin is not None:
            dx = pose.pose.position.x - request.origin[0]
            dy = pose.pose.position.y - request.origin[1]
            if math.hypot(dx, dy) > 1e-9:
                yaw = math.atan2(dy, dx)
                q = pose.pose.orientation
                q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def _failure_detail(result: dict | None) -> str:
    """``error_code 9003: ...`` from a result with Nav2-style ``error_code`` / ``error_msg``."""
    if not isinstance(result, dict) or "error_code" not in result:
        return ""
    text = f"error_code {result['error_code']}"
    msg = result.get("error_msg")
    return f"{text}: {msg}" if msg else text


def _uuid_msg(cls, raw: bytes):
    """A message of ``cls`` (one with a ``goal_id`` UUID field, or the UUID itself) for ``raw``."""
    msg = cls()
    target = msg.goal_id if hasattr(msg, "goal_id") else msg
    target.uuid = list(raw)
    return msg


@dataclass(eq=False)
class _Goal:
    """The ROS thread's record of one goal."""

    request: GoalRequest
    message: Any
    key: tuple[str, str]
    created: float                   # monotonic, when send_goal was called
    uuid: bytes = b""
    sent: bool = False
    answer_by: float = math.inf      # monotonic: the goal request must be answered by then
    accepted: bool = False
    cancel_requested: bool = False
    cancel_sent: bool = False
    cancel_by: float = math.inf      # monotonic: a cancelled goal must have ended by then
    cancel_answer: int | None = None  # the CancelGoal return code, once answered
    cancel_accepted: bool = False    # ... and the goal was among those canceling
    done: bool = False
    last_feedback: float = -math.inf
    probe_until: float = 0.0         # monotonic: re-ask the result until then (a restart was seen)
    restarted: bool = False          # its server's process was seen restarting


@dataclass(eq=False)
class _Server:
    """The clients of one (server name, action type); created on the ROS thread."""

    name: str
    action_type: str
    cls: Any
    send: Any
    result: Any
    cancel: Any
    feedback: Any = None             # the feedback subscription, when feedback is wanted
    goals: dict[bytes, _Goal] = field(default_factory=dict)   # accepted goals by uuid
    unready_since: float | None = None
    warned: bool = False             # duplicate servers were warned about
    processes: dict[tuple, str] | None = None   # its servers' endpoint gids -> node, last seen

    def ready(self) -> bool:
        """All three services of the action are up (to send goals)."""
        return (self.send.service_is_ready() and self.result.service_is_ready()
                and self.cancel.service_is_ready())

    def present(self) -> bool:
        """The server is still there (one graph query: a server goes as a whole)."""
        return self.send.service_is_ready()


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
    declared with the values above as defaults; ``use_sim_time`` too). The node offers the
    parameter services (``ros2 param get /gspnr_executor lost_after``).
    """

    def __init__(self, time_scale: float = 1.0, domain_id: int | None = None,
                 node_name: str = "gspnr_executor", feedback_interval: float = 1.0,
                 lost_after: float | None = None, cancel_wait: float = DEFAULT_CANCEL_WAIT,
                 feedback: bool | Collection[str] = True, use_sim_time: bool = False,
                 ros_args: Sequence[str] = ()):
        if lost_after is None:
            lost_after = DEFAULT_LOST_AFTER
        self._use_sim_time = bool(use_sim_time)
        self._sim_t0: float | None = None    # the first nonzero ROS time read (seconds)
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
        self._time_scale = float(time_scale)
        self._feedback_interval = float(feedback_interval)
        self._lost_after = float(lost_after)
        self._cancel_wait = float(cancel_wait)
        self._feedback = feedback if isinstance(feedback, bool) else frozenset(feedback)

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
        self._servers: dict[tuple[str, str], _Server] = {}  # created on the ROS thread
        self._action_classes: dict[str, Any] = {}
        self._known_ids: set[int] = set()            # caller thread
        self._closed = False
        self._stopping = False
        self._next_graph_check = 0.0
        self._next_restart_check = 0.0
        self._running = False                        # a goal was sent (preflight is over)

        self._context = Context()
        try:
            rclpy.init(args=["gspnr", *ros_args], context=self._context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:      # noqa: BLE001 - rcl's parser: a one-line reason
            why = str(e).strip().splitlines()[0].split(", at /")[0]
            raise GspnrError(f"invalid --ros-args {' '.join(ros_args)!r}: {why}") from None
        try:
            try:
                self._node = rclpy.create_node(node_name, context=self._context,
                                               parameter_overrides=_sim_time_parameter(use_sim_time))
            except InvalidNodeNameException as e:
                raise GspnrError(f"invalid ROS node name '{node_name}': "
                                 f"{str(e).splitlines()[0]}") from None
            self._apply_parameters(rosenv.declare_parameters(self._node, {
                "lost_after": self._lost_after, "cancel_wait": self._cancel_wait,
                "feedback": self._feedback is not False, "feedback_interval": self._feedback_interval,
                "time_scale": self._time_scale}))
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._state_pub = self._node.create_publisher(self._string_cls, "~/state", latched)
            self._ros_node = _executor_node(self._node, self._state_pub, self._string_cls)
            self._wake = self._node.create_guard_condition(self._run_commands)
            self._never = _never_group()
            self._responses = _responses_waitable(self._node.default_callback_group)
            self._node.add_waitable(self._responses)
            period = min(0.5, max(0.05, min(self._lost_after, self._cancel_wait) / 4))
            self._watch_timer = self._node.create_timer(period, self._watch)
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
        if self._use_sim_time:
            t = self._node.get_clock().now().nanoseconds * 1e-9
            if self._sim_t0 is None:
                if t <= 0:          # no /clock yet: model time stands at 0
                    return 0.0
                self._sim_t0 = t
            return max(0.0, t - self._sim_t0) * self._time_scale
        return (time.monotonic() - self._t0) * self._time_scale

    def _wait_for_clock(self, timeout: float) -> None:
        """With ``use_sim_time``: wait (at most ``timeout`` wall seconds) for a /clock."""
        deadline = time.monotonic() + max(0.0, timeout)
        while self._node.get_clock().now().nanoseconds <= 0:
            if time.monotonic() >= deadline:
                raise GspnrError(f"--use-sim-time: no /clock message (rosgraph_msgs/msg/Clock) "
                                 f"within {timeout:g} s ({rosenv.describe_environment()}); "
                                 f"nothing was sent")
            time.sleep(0.02)
        self.now()

    def preflight(self, requests: list[GoalRequest], timeout: float) -> list[ServerCheck]:
        """Import every action type and build every goal (raising :class:`GspnrError`, one
        line per problem, on user errors), then wait up to ``timeout`` wall seconds for every
        server. Sends nothing. A check fails (``ok`` False) when no server answers
        (``missing``), when the name is served with another action type (``type``: the
        graph's type named; found without waiting for the timeout), or when more than one
        server offers the name (``duplicate``: the nodes named)."""
        if self._use_sim_time:
            self._wait_for_clock(timeout)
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
        servers = self._call(lambda: [self._server(k) for k in keys])
        deadline = time.monotonic() + max(0.0, timeout)
        ready = [False] * len(keys)
        settle_until: float | None = None
        while True:
            ready = [r or s.ready() for r, s in zip(ready, servers)]
            now = time.monotonic()
            settled = all(r or self._mistyped(k) for r, k in zip(ready, keys))
            if settled and settle_until is None:   # let a second server on a name show up
                settle_until = now + _SETTLE
            if (settle_until is not None and now >= settle_until) or now >= deadline:
                break
            time.sleep(0.05)
        names_by = time.monotonic() + _NAMES_WAIT     # to name the nodes in a problem report
        while time.monotonic() < names_by and any(
                node == _UNNAMED for server, _ in keys for node, _ in self._offers(server)):
            time.sleep(0.05)
        return [self._check(server, action_type, ok, timeout)
                for (server, action_type), ok in zip(keys, ready)]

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
        goal = _Goal(request, message, (request.server, request.action_type), time.monotonic())
        self._post(lambda: self._start(goal))

    def cancel_goal(self, goal_id: int) -> None:
        if goal_id not in self._known_ids:
            raise KeyError(f"unknown goal id {goal_id}")
        if not self._closed:
            self._post(lambda: self._cancel(goal_id))

    def cancel_previous(self, goals: list[tuple[str, str, str]]) -> None:
        """Send a CancelGoal request for each ``(server, action type, uuid hex)`` (goals a
        previous executor left running) and wait, at most ``cancel_wait`` wall seconds
        overall, for the answers (servers that are not up yet are waited for within the same
        bound). Unknown ids (code 2) and goals that already ended (code 3) are ignored; a
        refusal or a missing answer is logged as a warning. Emits no events. A uuid that is
        not 32 hex digits raises :class:`GspnrError`."""
        if self._closed:
            raise RuntimeError("Ros2Backend is closed")
        wanted: list[tuple[tuple[str, str], bytes]] = []
        for server, action_type, hexid in goals:
            try:
                raw = bytes.fromhex(hexid)
            except (TypeError, ValueError):
                raw = b""
            if len(raw) != 16:
                raise GspnrError(f"goal uuid {hexid!r} of '{server}' is not 32 hex digits")
            rosenv.check_action_name(server)
            self._action_class(action_type)
            wanted.append(((server, action_type), raw))
        if not wanted:
            return
        deadline = time.monotonic() + self._cancel_wait
        servers = self._call(lambda: {k: self._server(k) for k, _ in wanted})
        answers: dict[int, concurrent.futures.Future] = {}
        pending = list(range(len(wanted)))
        while pending and time.monotonic() < deadline:
            up = [i for i in pending if servers[wanted[i][0]].ready()]
            for i in up:
                answers[i] = self._call(functools.partial(self._cancel_by_id, *wanted[i]))
            pending = [i for i in pending if i not in up]
            if pending:
                time.sleep(0.05)
        for i in pending:
            log.warning("previous goal %s on '%s' not cancelled: the server is not available",
                        wanted[i][1].hex(), wanted[i][0][0])
        for i, fut in answers.items():
            (server, _), raw = wanted[i]
            try:
                code = fut.result(max(0.0, deadline - time.monotonic()))
            except concurrent.futures.TimeoutError:
                log.warning("previous goal %s on '%s': no answer to the cancel request within "
                            "%g s", raw.hex(), server, self._cancel_wait)
                continue
            except Exception as e:      # noqa: BLE001
                log.warning("previous goal %s on '%s': cancel failed: %s", raw.hex(), server, e)
                continue
            if code == _CANCEL_REJECTED:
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
                self._call(self._cancel_all, timeout=1.0)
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
            try:
                self._executor.shutdown(timeout_sec=0)
                self._node.remove_waitable(self._responses)
                self._responses.clients.clear()
                for srv in self._servers.values():
                    for client in (srv.send, srv.result, srv.cancel):
                        self._node.destroy_client(client)
                    if srv.feedback is not None:
                        self._node.destroy_subscription(srv.feedback)
                if self._ros_node is not None:
                    self._ros_node.close()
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

    def _offers(self, server: str) -> list[tuple[str, str]]:
        """``(node, action type)`` of every action server the graph has on ``server``: one
        per feedback publisher (every action server has exactly one), so two processes with
        the same node name count twice."""
        try:
            infos = self._node.get_publishers_info_by_topic(server + "/_action/feedback")
        except Exception as e:      # noqa: BLE001 - a graph query is only a hint
            log.debug("graph query for '%s' failed: %s", server, e)
            return []
        out = []
        for info in infos:
            kind = info.topic_type
            if kind.endswith(_FEEDBACK_SUFFIX):
                kind = kind[:-len(_FEEDBACK_SUFFIX)]
            if info.node_name.startswith("_NODE_NAME_UNKNOWN"):
                out.append((_UNNAMED, kind))   # endpoint discovered before its node's name
                continue
            ns = info.node_namespace.rstrip("/")
            out.append((f"{ns}/{info.node_name}", kind))
        return sorted(out)

    def _mistyped(self, key: tuple[str, str]) -> bool:
        offers = self._offers(key[0])
        return bool(offers) and all(kind != key[1] for _, kind in offers)

    def _duplicate_detail(self, server: str, action_type: str, offers) -> str:
        nodes = ", ".join(node for node, _ in offers)
        return (f"action server {server} ({action_type}) is offered by {len(offers)} servers "
                f"(nodes {nodes}): goals could reach the wrong robot; another fleet in this "
                f"ROS domain? ({rosenv.describe_environment()})")

    def _check(self, server: str, action_type: str, ready: bool, timeout: float) -> ServerCheck:
        offers = self._offers(server)
        nodes = tuple(node for node, _ in offers)
        types = sorted({kind for _, kind in offers})
        if offers and action_type not in types:
            return ServerCheck(server, action_type, False,
                               f"action server {server} has type {', '.join(types)} (nodes "
                               f"{', '.join(nodes)}), not {action_type} as the config says",
                               MISMATCH, nodes)
        if len(offers) > 1:
            return ServerCheck(server, action_type, False,
                               self._duplicate_detail(server, action_type, offers),
                               DUPLICATE, nodes)
        if ready:
            return ServerCheck(server, action_type, True, nodes=nodes)
        return ServerCheck(server, action_type, False,
                           f"action server '{server}' ({action_type}) not available after "
                           f"{timeout:g} s ({rosenv.describe_environment()})", MISSING, nodes)

    def _emit(self, goal_id: int, kind: str, *, result: dict | None = None,
              feedback: dict | None = None, detail: str = "", uuid: str = "") -> None:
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

    def _wants_feedback(self, server: str) -> bool:
        if isinstance(self._feedback, bool):
            return self._feedback
        return server in self._feedback

    def _server(self, key: tuple[str, str]) -> _Server:
        srv = self._servers.get(key)
        if srv is not None:
            return srv
        from rclpy.qos import QoSProfile

        name, action_type = key
        cls = self._action_class(action_type)
        base = name.rstrip("/") + "/_action/"
        impl = cls.Impl
        made = []
        try:
            for kind, suffix in ((impl.SendGoalService, "send_goal"),
                                 (impl.GetResultService, "get_result"),
                                 (impl.CancelGoalService, "cancel_goal")):
                made.append(self._node.create_client(kind, base + suffix,
                                                     callback_group=self._never))
        except Exception as e:     # invalid names (normally caught before)
            for c in made:
                self._node.destroy_client(c)
            raise GspnrError(f"invalid action server name '{name}': "
                             f"{str(e).splitlines()[0]}") from None
        srv = _Server(name, action_type, cls, *made)
        for c in made:
            self._responses.add(c)
        if self._wants_feedback(name):
            srv.feedback = self._node.create_subscription(
                impl.FeedbackMessage, base + "feedback",
                functools.partial(self._on_feedback, srv), QoSProfile(depth=10))
        self._servers[key] = srv
        return srv

    def _finish(self, goal: _Goal, kind: str, **fields: Any) -> None:
        """Emit a goal's terminal event (only the first one counts)."""
        if goal.done:
            return
        goal.done = True
        self._goals.pop(goal.request.goal_id, None)
        srv = self._servers.get(goal.key)
        if srv is not None:
            srv.goals.pop(goal.uuid, None)
        self._emit(goal.request.goal_id, kind, **fields)

    def _start(self, goal: _Goal) -> None:
        self._goals[goal.request.goal_id] = goal
        try:
            srv = self._server(goal.key)
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent: {e}")
            return
        if srv.ready():
            srv.unready_since = None
            self._dispatch(goal, srv)
        # else: the watch timer sends it when the server appears, or loses it

    def _dispatch(self, goal: _Goal, srv: _Server) -> None:
        goal.sent = True
        goal.uuid = uuidlib.uuid4().bytes
        goal.answer_by = time.monotonic() + self._cancel_wait
        try:
            request = _uuid_msg(srv.cls.Impl.SendGoalService.Request, goal.uuid)
            _complete_poses(goal.message, goal.request, self._node.get_clock().now().to_msg())
            request.goal = goal.message
            _request(srv.send, request, functools.partial(self._on_goal_response, goal, srv))
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent to '{goal.request.server}': {e}")

    def _on_goal_response(self, goal: _Goal, srv: _Server, future) -> None:
        try:
            response = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"no answer from '{goal.request.server}': {e}")
            return
        if goal.done:               # lost (or cancelled) meanwhile: do not leave it running
            if response.accepted:
                self._cancel_by_id(goal.key, goal.uuid)
            return
        goal.answer_by = math.inf
        if not response.accepted:
            self._finish(goal, REJECTED,
                         detail=f"goal rejected by action server '{goal.request.server}'")
            return
        goal.accepted = True
        srv.goals[goal.uuid] = goal
        if srv.processes is None:
            srv.processes = self._processes(srv.name)
        self._emit(goal.request.goal_id, ACCEPTED, uuid=goal.uuid.hex())
        self._request_result(goal, srv)
        if goal.cancel_requested:
            self._send_cancel(goal)

    def _request_result(self, goal: _Goal, srv: _Server) -> None:
        try:
            _request(srv.result, _uuid_msg(srv.cls.Impl.GetResultService.Request, goal.uuid),
                     functools.partial(self._on_result, goal))
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"result request to '{goal.request.server}' "
                                            f"failed: {e}")

    def _on_result(self, goal: _Goal, future) -> None:
        if goal.done:
            return
        try:
            response = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"no result from '{goal.request.server}': {e}")
            return
        status = response.status
        server = goal.request.server
        if status == _STATUS_SUCCEEDED:
            self._finish(goal, SUCCEEDED, result=rosenv.to_plain(response.result))
        elif status == _STATUS_ABORTED:
            result = rosenv.to_plain(response.result)
            why = _failure_detail(result)
            self._finish(goal, ABORTED, result=result,
                         detail=f"aborted by action server '{server}'" + (f": {why}" if why else ""))
        elif status == _STATUS_CANCELED:
            self._finish(goal, CANCELLED)
        elif status == _STATUS_UNKNOWN and goal.restarted:
            self._finish(goal, LOST, detail=f"action server '{server}' restarted: its new process "
                                            f"does not know the goal (status UNKNOWN); its result "
                                            f"will not come")
        elif status == _STATUS_UNKNOWN:
            self._finish(goal, LOST, detail=f"action server '{server}' does not know the goal "
                                            f"(status UNKNOWN: restarted, or its result expired)")
        else:
            self._finish(goal, LOST, detail=f"action server '{server}' ended the goal with "
                                            f"status {status} (not a terminal status)")

    def _on_feedback(self, srv: _Server, message) -> None:
        goal = srv.goals.get(bytes(message.goal_id.uuid))
        if goal is None or goal.done:
            return      # another client's goal, or one that ended
        now = time.monotonic()
        if now - goal.last_feedback < self._feedback_interval:
            return
        goal.last_feedback = now
        self._emit(goal.request.goal_id, FEEDBACK, feedback=rosenv.to_plain(message.feedback))

    def _cancel(self, goal_id: int) -> None:
        goal = self._goals.get(goal_id)
        if goal is None or goal.done:
            return
        if not goal.cancel_requested:
            goal.cancel_requested = True
            goal.cancel_by = time.monotonic() + self._cancel_wait
        if goal.accepted:
            self._send_cancel(goal)
        elif not goal.sent:
            self._finish(goal, CANCELLED, detail="cancelled before it was sent")
        # else: sent, not answered yet: cancelled as soon as it is accepted

    def _send_cancel(self, goal: _Goal) -> None:
        if goal.cancel_sent:
            return
        goal.cancel_sent = True
        try:
            future = self._cancel_by_id(goal.key, goal.uuid)
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"cancel request to '{goal.request.server}' "
                                            f"failed: {e}")
            return
        future.add_done_callback(functools.partial(self._on_cancel_response, goal))

    def _cancel_by_id(self, key: tuple[str, str], raw: bytes) -> concurrent.futures.Future:
        """Send a CancelGoal request for goal ``raw`` on server ``key`` (ROS thread). Returns a
        future of the return code (its ``goals_canceling`` on ``.response``)."""
        from action_msgs.msg import GoalInfo

        srv = self._server(key)
        request = srv.cls.Impl.CancelGoalService.Request()
        request.goal_info = _uuid_msg(GoalInfo, raw)
        out: concurrent.futures.Future = concurrent.futures.Future()

        def answered(f) -> None:
            try:
                response = f.result()
            except Exception as e:     # noqa: BLE001
                out.set_exception(e)
                return
            out.response = response
            out.set_result(int(response.return_code))

        _request(srv.cancel, request, answered)
        return out

    def _on_cancel_response(self, goal: _Goal, future) -> None:
        if goal.done:
            return
        server = goal.request.server
        try:
            code = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"cancel request to '{server}' failed: {e}")
            return
        goal.cancel_answer = code
        canceling = any(bytes(g.goal_id.uuid) == goal.uuid
                        for g in future.response.goals_canceling)
        if code == _CANCEL_OK and canceling:
            goal.cancel_accepted = True
            return          # the result (canceled, or the goal's own end) follows
        if code == _CANCEL_UNKNOWN_GOAL:
            self._finish(goal, LOST, detail=f"action server '{server}' does not know the goal "
                                            f"(cancel answered ERROR_UNKNOWN_GOAL_ID: the robot "
                                            f"restarted?); its result will not come")
        elif code == _CANCEL_TERMINATED:
            # it ended on the server: its result is due; ask again (the first request may have
            # gone to a process that is gone), the watch timer bounds the wait
            srv = self._servers.get(goal.key)
            if srv is not None:
                self._request_result(goal, srv)
        elif code not in (_CANCEL_OK, _CANCEL_REJECTED):
            self._finish(goal, LOST, detail=f"action server '{server}' answered the cancel "
                                            f"request with unknown code {code}")
        # refused (code 1, or 0 without our goal): the goal may be just ending (its result
        # then wins, e.g. SUCCEEDED) or keep running; the watch timer bounds the wait

    def _cancel_all(self) -> None:
        for goal_id in list(self._goals):
            self._cancel(goal_id)

    def _cancel_expired(self, goal: _Goal) -> None:
        """A cancelled goal that did not end within ``cancel_wait``: give up on it."""
        server, wait = goal.request.server, self._cancel_wait
        code = goal.cancel_answer
        if not goal.accepted:
            why = f"no answer to the goal request within {wait:g} s of its cancellation"
        elif code is None:
            why = f"no answer to the cancel request within {wait:g} s"
        elif code == _CANCEL_TERMINATED:
            why = (f"the goal ended on the server (cancel answered ERROR_GOAL_TERMINATED) but "
                   f"its result did not come within {wait:g} s")
        elif goal.cancel_accepted:
            why = f"cancel accepted but no result within {wait:g} s"
        else:
            why = (f"the server refused to cancel the goal and sent no result within "
                   f"{wait:g} s (it may still be running)")
        self._finish(goal, LOST, detail=f"action server '{server}': {why}")

    def _watch(self) -> None:
        """Timer: duplicate servers; goals to send, lost or past their deadlines."""
        now = time.monotonic()
        if self._running and now >= self._next_graph_check:
            self._next_graph_check = now + _GRAPH_PERIOD
            self._check_duplicates()
        if not self._goals:
            return
        if now >= self._next_restart_check:
            self._next_restart_check = now + _RESTART_PERIOD
            self._check_restarts(now)
        ready: dict[tuple[str, str], bool] = {}
        for goal in list(self._goals.values()):
            if goal.done:
                continue
            key = goal.key
            srv = self._servers[key]
            if key not in ready:
                ready[key] = srv.present() if goal.sent else srv.ready()
                if ready[key]:
                    srv.unready_since = None
                elif srv.unready_since is None:
                    srv.unready_since = now
            server = goal.request.server
            if now >= goal.cancel_by:
                self._cancel_expired(goal)
            elif not goal.sent:
                if ready[key]:
                    self._dispatch(goal, srv)
                elif now - goal.created >= self._lost_after:
                    self._finish(goal, LOST, detail=f"action server '{server}' "
                                                    f"({goal.request.action_type}) not "
                                                    f"available: goal not sent")
            elif not ready[key] and now - srv.unready_since >= self._lost_after:
                self._finish(goal, LOST, detail=f"action server '{server}' disappeared "
                                                f"(unavailable for {self._lost_after:g} s)")
            elif now >= goal.answer_by:
                self._finish(goal, LOST, detail=f"action server '{server}' did not answer the "
                                                f"goal request within {self._cancel_wait:g} s")
            elif now < goal.probe_until:
                self._request_result(goal, srv)

    def _processes(self, server: str) -> dict[tuple, str]:
        """The endpoint gid -> node of every named action server process on ``server`` (one
        feedback publisher each; endpoints not yet named in the graph are left for later)."""
        try:
            infos = self._node.get_publishers_info_by_topic(server + "/_action/feedback")
        except Exception as e:      # noqa: BLE001 - a graph query is only a hint
            log.debug("graph query for '%s' failed: %s", server, e)
            return {}
        return {tuple(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                for i in infos if not i.node_name.startswith("_NODE_NAME_UNKNOWN")}

    def _check_restarts(self, now: float) -> None:
        """Servers of accepted goals whose process restarted: a new server process on the name
        under a node name already seen there (or in place of every process seen). A goal the new
        process never received would otherwise wait for a result forever (goals without a
        timeout: nothing cancels them): its result is asked again, every watch tick for
        ``cancel_wait`` s, of every process on the name; the new one answers UNKNOWN for a goal
        it does not know, and the goal is ``lost`` (then retried as the activity says)."""
        for srv in self._servers.values():
            if not srv.goals:
                continue
            current = self._processes(srv.name)
            seen = srv.processes if srv.processes is not None else current
            new = {g: node for g, node in current.items() if g not in seen}
            replaced = bool(new and seen) and (any(node in seen.values() for node in new.values())
                                               or not any(g in current for g in seen))
            if current:             # a server out of the graph for a moment keeps its history
                srv.processes = current
            if not replaced:
                continue
            log.info("action server %s: a new process (%s) took over the name; asking it for "
                     "the results of %d goal(s)", srv.name, ", ".join(sorted(set(new.values()))),
                     len(srv.goals))
            for goal in srv.goals.values():
                if not goal.done:
                    goal.restarted = True
                    goal.probe_until = now + self._cancel_wait

    def _check_duplicates(self) -> None:
        for srv in self._servers.values():
            if srv.warned:
                continue
            offers = self._offers(srv.name)
            if len(offers) > 1:
                srv.warned = True
                message = (self._duplicate_detail(srv.name, srv.action_type, offers)
                           + " (or a restarted robot whose old process is still in the graph)")
                log.warning("%s", message)
                self._emit(-1, WARNING, detail=message)


def feedback_servers(plan) -> frozenset[str]:
    """The fully resolved server names whose goals' feedback an execution plan uses (its
    activities with ``feedback`` set, for each robot of their class): pass it as
    ``Ros2Backend(feedback=...)`` so that no other feedback topic is subscribed to."""
    return frozenset(plan.server_of(robot, act) for act in plan.activities.values()
                     if act.feedback for robot in plan.robots if robot.cls == act.robot_class)
