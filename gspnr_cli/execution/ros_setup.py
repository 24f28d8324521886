"""The ROS 2 backend's node as a ROS citizen: its private rclpy context (with the command line's
``--ros-args``), the node with its ROS parameters, the latched ``~/state`` topic, and the
diagnostics, services and markers of :mod:`gspnr_cli.execution.ros_node`.

- :func:`init_context`: a context initialised with ``--ros-args ...`` (remapping ``-r
  __node:=NAME``, ``-r __ns:=/NS``, parameters ``-p NAME:=VALUE``, ``--params-file``,
  ``--log-level``) and without rclpy's signal handlers (Ctrl-C is the caller's). An argument
  rcl cannot parse raises :class:`GspnrError` with one line naming it (rcl's own log lines
  about it are held back);
- :func:`create_node`: the node (``use_sim_time`` set when asked), an invalid name refused in
  one line;
- :func:`state_publisher`: ``~/state`` (``std_msgs/msg/String``, reliable, transient-local:
  the last state stays latched for late subscribers);
- :func:`executor_node`: ``/diagnostics``, ``~/pause``, ``~/resume_decisions``, ``~/stop``
  and ``~/robots`` (:class:`~gspnr_cli.execution.ros_node.ExecutorNode`), or ``None`` with a
  warning when their message packages are not installed.

The node's own ROS parameters are declared by :func:`gspnr_cli.execution.rosenv.declare_parameters`.
rclpy is imported inside the functions only.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence

from gspnr_cli.errors import GspnrError

log = logging.getLogger(__name__)

__all__ = ["create_node", "executor_node", "init_context", "ros_args_error", "state_publisher"]

# what rcl says it could not parse -> what that argument should look like
_FORMS = {
    "remap rule": "-r FROM:=TO with valid ROS names, e.g. -r __node:=my_executor or -r __ns:=/fleet",
    "parameter override rule": "-p NAME:=VALUE, e.g. -p lost_after:=10",
    "log level": "--log-level LEVEL or NAME:=LEVEL, LEVEL one of debug, info, warn, error, fatal",
}
_KNOWN = ("-r/--remap FROM:=TO, -p/--param NAME:=VALUE, --params-file FILE, -e/--enclave NAME, "
          "--log-level LEVEL")
_PARSE = re.compile(r"Couldn't parse (?P<what>[^:]+?): '(?P<arg>[^']*)'(?:\. Error: (?P<why>.*))?$")
_TRAILING = re.compile(r"Couldn't parse trailing (?P<flag>\S+) flag")


def ros_args_error(exc: Exception, ros_args: Sequence[str]) -> str:
    """One line for ``--ros-args`` that ``rclpy.init()`` refused with ``exc``, naming the bad
    argument: an unknown ROS flag (rclpy's ``UnknownROSArgsError``), a flag whose value rcl
    cannot parse (with the form it takes), or a flag without its value."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if type(exc).__name__ == "UnknownROSArgsError":
        unknown = re.findall(r"'([^']*)'", text) or [text]
        return (f"--ros-args: unknown ROS argument{'s' if len(unknown) > 1 else ''} "
                f"{', '.join(repr(u) for u in unknown)} (ROS arguments: {_KNOWN})")
    text = text.split(", at /")[0].removeprefix("failed to initialize rcl: ")
    m = _PARSE.search(text)
    if m:
        what, arg = m["what"], m["arg"]
        form = _FORMS.get(what)
        why = f"the form is {form}" if form else (m["why"] or "").rstrip(".") or "not valid"
        return f"--ros-args: cannot parse {what} {arg!r} ({why})"
    m = _TRAILING.search(text)
    if m:
        return f"--ros-args: {m['flag']!r} needs a value after it (ROS arguments: {_KNOWN})"
    return f"--ros-args {' '.join(ros_args)!r}: {text}"


def init_context(ros_args: Sequence[str], domain_id: int | None):
    """A new rclpy ``Context`` initialised with ``ros_args`` (after the program name) in
    ``domain_id`` (``None``: the environment's), without signal handlers. rcl's log lines while
    it parses the arguments are held back (the ``rcl`` logger at FATAL for the call; a level the
    arguments set for ``rcl`` stays); an argument it refuses raises :class:`GspnrError` with
    :func:`ros_args_error`'s line."""
    import rclpy
    import rclpy.logging as rlog
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    before = rlog.get_logger_level("rcl")
    rlog.set_logger_level("rcl", rlog.LoggingSeverity.FATAL)
    try:
        rclpy.init(args=["gspnr", *ros_args], context=context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:      # noqa: BLE001 - rcl's parser: a one-line reason
        raise GspnrError(ros_args_error(e, ros_args)) from None
    finally:
        if rlog.get_logger_level("rcl") == rlog.LoggingSeverity.FATAL:
            rlog.set_logger_level("rcl", before)
    return context


def _sim_time_parameter(on: bool) -> list:
    """The node's ``use_sim_time`` parameter override (none when off)."""
    if not on:
        return []
    from rclpy.parameter import Parameter

    return [Parameter("use_sim_time", Parameter.Type.BOOL, True)]


def create_node(rclpy, context, node_name: str, use_sim_time: bool):
    """The node ``node_name`` in ``context`` (``--ros-args`` remapping applies), its
    ``use_sim_time`` parameter set when ``use_sim_time``; an invalid name raises
    :class:`GspnrError`."""
    from rclpy.exceptions import InvalidNodeNameException

    try:
        return rclpy.create_node(node_name, context=context,
                                 parameter_overrides=_sim_time_parameter(use_sim_time))
    except InvalidNodeNameException as e:
        raise GspnrError(f"invalid ROS node name '{node_name}': "
                         f"{str(e).splitlines()[0]}") from None


def state_publisher(node, string_cls):
    """The node's ``~/state`` publisher (``string_cls``: ``std_msgs/msg/String``), latched."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return node.create_publisher(string_cls, "~/state", latched)


def executor_node(node, state_pub, string_cls):
    """The node's diagnostics and services (:mod:`gspnr_cli.execution.ros_node`), or None
    (with a warning) when their message packages are not installed."""
    try:
        from gspnr_cli.execution.ros_node import ExecutorNode

        return ExecutorNode(node, state_pub, string_cls)
    except ImportError as e:
        log.warning("no /diagnostics and no ~/pause, ~/resume_decisions, ~/stop services: %s "
                    "(install gspnr[ros])", e)
        return None
