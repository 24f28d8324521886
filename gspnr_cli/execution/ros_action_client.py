"""The client side of the ROS 2 action protocol, for many action servers at once (the ROS 2
backend's goals; :mod:`gspnr_cli.execution.ros2`).

Per distinct (server name, action type), :class:`ActionProtocolClient` holds the three service
clients of the protocol (``<server>/_action/send_goal``, ``.../get_result``,
``.../cancel_goal``) and, only when the goals' feedback is wanted, a subscription to
``.../feedback``. The protocol makes the feedback and status topics optional for a client;
rclpy's ``ActionClient`` always subscribes to both, so every feedback message of every robot
would be received and deserialised even when unused. Goal ids are UUIDs made here (the
``accepted`` event carries it, hex). The clients wait in one
:func:`~gspnr_cli.execution.ros_responses.responses_waitable`.

A goal's life: sent when its server is ready (:meth:`ActionProtocolClient.start`; else when the
server appears, or ``lost`` after ``lost_after``); accepted or ``rejected``; its result asked at
once (``succeeded``, ``aborted`` with a Nav2-style error detail, ``cancelled``; status UNKNOWN:
``lost``). Every event goes to the ``emit`` callback; each goal gets exactly one terminal event
(the first one counts). :meth:`ActionProtocolClient.watch`, called by a timer, bounds every
wait:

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

:meth:`ActionProtocolClient.warn_duplicates` warns once per name about a second server on it
(a ``warning`` event and a Python logging warning).

Everything here runs on the ROS thread (the one spinning the node), except the construction.
"""

from __future__ import annotations

import concurrent.futures
import functools
import logging
import math
import time
import uuid as uuidlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution import rosenv
from gspnr_cli.execution.backend import (ABORTED, ACCEPTED, CANCELLED, FEEDBACK, LOST, REJECTED, SUCCEEDED,
                                         WARNING, GoalRequest)
from gspnr_cli.execution.ros_graph import NAMES_WAIT, UNNAMED, duplicate_detail, offers, processes, takeover
from gspnr_cli.execution.ros_nav2 import complete_poses, failure_detail
from gspnr_cli.execution.ros_responses import never_group, request, responses_waitable

log = logging.getLogger(__name__)

__all__ = ["CANCEL_REJECTED", "ActionGoal", "ActionProtocolClient", "ActionServer"]

# action_msgs/msg/GoalStatus and action_msgs/srv/CancelGoal codes (stable across ROS 2
# releases; spelled out so that this module needs no import for them)
_STATUS_UNKNOWN = 0
_STATUS_SUCCEEDED = 4
_STATUS_CANCELED = 5
_STATUS_ABORTED = 6
_CANCEL_OK = 0
CANCEL_REJECTED = 1
_CANCEL_UNKNOWN_GOAL = 2
_CANCEL_TERMINATED = 3

_RESTART_PERIOD = 1.0     # wall seconds between looks for restarted servers of running goals


def _uuid_msg(cls, raw: bytes):
    """A message of ``cls`` (one with a ``goal_id`` UUID field, or the UUID itself) for ``raw``."""
    msg = cls()
    target = msg.goal_id if hasattr(msg, "goal_id") else msg
    target.uuid = list(raw)
    return msg


@dataclass(eq=False)
class ActionGoal:
    """The ROS thread's record of one goal (made by the caller, with the goal message built)."""

    request: GoalRequest
    message: Any
    key: tuple[str, str]             # (server, action type)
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
class ActionServer:
    """The clients of one (server name, action type); created on the ROS thread."""

    name: str
    action_type: str
    cls: Any
    send: Any
    result: Any
    cancel: Any
    feedback: Any = None             # the feedback subscription, when feedback is wanted
    goals: dict[bytes, ActionGoal] = field(default_factory=dict)   # accepted goals by uuid
    unready_since: float | None = None
    warned: bool = False             # duplicate servers were warned about
    unnamed_since: float | None = None   # a second server seen before the graph named its node
    processes: dict[tuple, str] | None = None   # its servers' endpoint gids -> node, last seen

    def ready(self) -> bool:
        """All three services of the action are up (to send goals)."""
        return (self.send.service_is_ready() and self.result.service_is_ready()
                and self.cancel.service_is_ready())

    def present(self) -> bool:
        """The server is still there (one graph query: a server goes as a whole)."""
        return self.send.service_is_ready()


class ActionProtocolClient:
    """The goals of one node on many action servers (see the module docstring).

    ``action_class``: action type name -> its interface class. ``emit(goal_id, kind, *,
    result=None, feedback=None, detail="", uuid="")``: receives every goal event.
    ``feedback``: whose goals' feedback to receive (``True``, ``False`` or a set of server
    names); at most one feedback event per goal per ``feedback_interval`` wall seconds.
    ``lost_after`` and ``cancel_wait``: wall seconds, as in the module docstring.
    """

    def __init__(self, node, action_class: Callable[[str], Any], emit: Callable[..., None], *,
                 feedback: bool | frozenset[str], feedback_interval: float, lost_after: float,
                 cancel_wait: float):
        self._node = node
        self._action_class = action_class
        self._emit = emit
        self._feedback = feedback
        self._feedback_interval = feedback_interval
        self._lost_after = lost_after
        self._cancel_wait = cancel_wait
        self.goals: dict[int, ActionGoal] = {}                  # active goals by goal id
        self.servers: dict[tuple[str, str], ActionServer] = {}
        self._next_restart_check = 0.0
        self._never = never_group()
        self._responses = responses_waitable(node.default_callback_group)
        node.add_waitable(self._responses)

    def destroy(self) -> None:
        """Destroy every client and subscription (the node's executor has stopped)."""
        self._node.remove_waitable(self._responses)
        self._responses.clients.clear()
        for srv in self.servers.values():
            for client in (srv.send, srv.result, srv.cancel):
                self._node.destroy_client(client)
            if srv.feedback is not None:
                self._node.destroy_subscription(srv.feedback)

    # --- servers ------------------------------------------------------------------------------

    def _wants_feedback(self, server: str) -> bool:
        if isinstance(self._feedback, bool):
            return self._feedback
        return server in self._feedback

    def server(self, key: tuple[str, str]) -> ActionServer:
        """The clients of ``(server name, action type)``, created on first use (raises
        :class:`GspnrError` on an invalid name)."""
        srv = self.servers.get(key)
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
        srv = ActionServer(name, action_type, cls, *made)
        for c in made:
            self._responses.add(c)
        if self._wants_feedback(name):
            srv.feedback = self._node.create_subscription(
                impl.FeedbackMessage, base + "feedback",
                functools.partial(self._on_feedback, srv), QoSProfile(depth=10))
        self.servers[key] = srv
        return srv

    # --- sending and results ------------------------------------------------------------------

    def _finish(self, goal: ActionGoal, kind: str, **fields: Any) -> None:
        """Emit a goal's terminal event (only the first one counts)."""
        if goal.done:
            return
        goal.done = True
        self.goals.pop(goal.request.goal_id, None)
        srv = self.servers.get(goal.key)
        if srv is not None:
            srv.goals.pop(goal.uuid, None)
        self._emit(goal.request.goal_id, kind, **fields)

    def start(self, goal: ActionGoal) -> None:
        """Take ``goal`` on: send it now if its server is ready, else when it appears (or lose
        it after ``lost_after``: :meth:`watch`)."""
        self.goals[goal.request.goal_id] = goal
        try:
            srv = self.server(goal.key)
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent: {e}")
            return
        if srv.ready():
            srv.unready_since = None
            self._dispatch(goal, srv)

    def _dispatch(self, goal: ActionGoal, srv: ActionServer) -> None:
        goal.sent = True
        goal.uuid = uuidlib.uuid4().bytes
        goal.answer_by = time.monotonic() + self._cancel_wait
        try:
            message = _uuid_msg(srv.cls.Impl.SendGoalService.Request, goal.uuid)
            complete_poses(goal.message, goal.request, self._node.get_clock().now().to_msg())
            message.goal = goal.message
            request(srv.send, message, functools.partial(self._on_goal_response, goal, srv))
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"goal not sent to '{goal.request.server}': {e}")

    def _on_goal_response(self, goal: ActionGoal, srv: ActionServer, future) -> None:
        try:
            response = future.result()
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"no answer from '{goal.request.server}': {e}")
            return
        if goal.done:               # lost (or cancelled) meanwhile: do not leave it running
            if response.accepted:
                self.cancel_by_id(goal.key, goal.uuid)
            return
        goal.answer_by = math.inf
        if not response.accepted:
            self._finish(goal, REJECTED,
                         detail=f"goal rejected by action server '{goal.request.server}'")
            return
        goal.accepted = True
        srv.goals[goal.uuid] = goal
        if srv.processes is None:
            srv.processes = processes(self._node, srv.name)
        self._emit(goal.request.goal_id, ACCEPTED, uuid=goal.uuid.hex())
        self._request_result(goal, srv)
        if goal.cancel_requested:
            self._send_cancel(goal)

    def _request_result(self, goal: ActionGoal, srv: ActionServer) -> None:
        try:
            request(srv.result, _uuid_msg(srv.cls.Impl.GetResultService.Request, goal.uuid),
                    functools.partial(self._on_result, goal))
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"result request to '{goal.request.server}' "
                                            f"failed: {e}")

    def _on_result(self, goal: ActionGoal, future) -> None:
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
            why = failure_detail(result)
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

    def _on_feedback(self, srv: ActionServer, message) -> None:
        goal = srv.goals.get(bytes(message.goal_id.uuid))
        if goal is None or goal.done:
            return      # another client's goal, or one that ended
        now = time.monotonic()
        if now - goal.last_feedback < self._feedback_interval:
            return
        goal.last_feedback = now
        self._emit(goal.request.goal_id, FEEDBACK, feedback=rosenv.to_plain(message.feedback))

    # --- cancelling ---------------------------------------------------------------------------

    def cancel(self, goal_id: int) -> None:
        """Ask for the cancellation of goal ``goal_id`` (if still active): at once if accepted,
        on acceptance if sent, else it ends ``cancelled`` unsent. It must end within
        ``cancel_wait`` s (:meth:`watch`)."""
        goal = self.goals.get(goal_id)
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

    def cancel_all(self) -> None:
        """:meth:`cancel` every active goal."""
        for goal_id in list(self.goals):
            self.cancel(goal_id)

    def _send_cancel(self, goal: ActionGoal) -> None:
        if goal.cancel_sent:
            return
        goal.cancel_sent = True
        try:
            future = self.cancel_by_id(goal.key, goal.uuid)
        except Exception as e:      # noqa: BLE001
            self._finish(goal, LOST, detail=f"cancel request to '{goal.request.server}' "
                                            f"failed: {e}")
            return
        future.add_done_callback(functools.partial(self._on_cancel_response, goal))

    def cancel_by_id(self, key: tuple[str, str], raw: bytes) -> concurrent.futures.Future:
        """Send a CancelGoal request for goal ``raw`` on server ``key``. Returns a future of the
        return code (its ``goals_canceling`` on ``.response``)."""
        from action_msgs.msg import GoalInfo

        srv = self.server(key)
        message = srv.cls.Impl.CancelGoalService.Request()
        message.goal_info = _uuid_msg(GoalInfo, raw)
        out: concurrent.futures.Future = concurrent.futures.Future()

        def answered(f) -> None:
            try:
                response = f.result()
            except Exception as e:     # noqa: BLE001
                out.set_exception(e)
                return
            out.response = response
            out.set_result(int(response.return_code))

        request(srv.cancel, message, answered)
        return out

    def _on_cancel_response(self, goal: ActionGoal, future) -> None:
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
            srv = self.servers.get(goal.key)
            if srv is not None:
                self._request_result(goal, srv)
        elif code not in (_CANCEL_OK, CANCEL_REJECTED):
            self._finish(goal, LOST, detail=f"action server '{server}' answered the cancel "
                                            f"request with unknown code {code}")
        # refused (code 1, or 0 without our goal): the goal may be just ending (its result
        # then wins, e.g. SUCCEEDED) or keep running; the watch timer bounds the wait

    def _cancel_expired(self, goal: ActionGoal) -> None:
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

    # --- the watch timer ----------------------------------------------------------------------

    def watch(self, now: float) -> None:
        """Goals to send, lost or past their deadlines at monotonic time ``now`` (and, every
        :data:`_RESTART_PERIOD` s, restarted server processes); see the module docstring."""
        if not self.goals:
            return
        if now >= self._next_restart_check:
            self._next_restart_check = now + _RESTART_PERIOD
            self._check_restarts(now)
        ready: dict[tuple[str, str], bool] = {}
        for goal in list(self.goals.values()):
            if goal.done:
                continue
            key = goal.key
            srv = self.servers[key]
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

    def _check_restarts(self, now: float) -> None:
        """Servers of accepted goals whose process restarted (:func:`ros_graph.takeover`). A
        goal the new process never received would otherwise wait for a result forever (goals
        without a timeout: nothing cancels them): its result is asked again, every watch tick
        for ``cancel_wait`` s, of every process on the name; the new one answers UNKNOWN for a
        goal it does not know, and the goal is ``lost`` (then retried as the activity says)."""
        for srv in self.servers.values():
            if not srv.goals:
                continue
            current = processes(self._node, srv.name)
            seen = srv.processes if srv.processes is not None else current
            new = takeover(seen, current)
            if current:             # a server out of the graph for a moment keeps its history
                srv.processes = current
            if not new:
                continue
            log.info("action server %s: a new process (%s) took over the name; asking it for "
                     "the results of %d goal(s)", srv.name, ", ".join(sorted(set(new.values()))),
                     len(srv.goals))
            for goal in srv.goals.values():
                if not goal.done:
                    goal.restarted = True
                    goal.probe_until = now + self._cancel_wait

    def warn_duplicates(self) -> None:
        """Warn, once per server name, when more than one server offers it (a ``warning``
        event with goal id -1, and a logging warning). The warning names the nodes: while the
        graph has not named one yet it waits, up to :data:`ros_graph.NAMES_WAIT` s."""
        now = time.monotonic()
        for srv in self.servers.values():
            if srv.warned:
                continue
            found = offers(self._node, srv.name)
            if len(found) > 1:
                if any(n == UNNAMED for n, _ in found):
                    srv.unnamed_since = srv.unnamed_since if srv.unnamed_since is not None else now
                    if now - srv.unnamed_since < NAMES_WAIT:
                        continue  # the next check names it (or gives up waiting and says so)
                srv.warned = True
                message = (duplicate_detail(srv.name, srv.action_type, found)
                           + " (or a restarted robot whose old process is still in the graph)")
                log.warning("%s", message)
                self._emit(-1, WARNING, detail=message)
