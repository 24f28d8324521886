"""ROS 2 plumbing shared by the ROS 2 backend and the mock robots.

- :func:`prepare_environment`: the discovery range and domain, set before ``rclpy.init()``;
- :func:`split_ros_args`: a command line's ``--ros-args ... [--]`` blocks (ROS's own syntax:
  remapping ``-r __node:=NAME``, ``-r __ns:=/NS``, parameters ``-p name:=value``,
  ``--params-file FILE``, ``--log-level``), handed to ``rclpy.init()``;
- :data:`EXECUTOR_PARAMETERS`, :func:`declare_parameters`: the executor node's ROS parameters;
- :func:`import_action`, :func:`import_message`: interface classes by name
  (``package/action/Name``, ``package/msg/Name``);
- :func:`to_message`: plain data (a goal as nested dicts and lists) -> a message;
- :func:`to_plain`: a message -> plain data (dicts, lists, numbers, strings, bools).

Nothing here imports rclpy at module import time: ``import gspnr_cli.execution.rosenv`` works
without ROS installed, and every ROS import happens inside a function. Problems a user can
cause (an interface that does not exist, a package that is not installed, a goal field the
type lacks, a value of the wrong type, a bad action name) raise :class:`GspnrError` with a
one-line message naming the type and the field.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Mapping
from typing import Any

from gspnr_cli.errors import GspnrError, ParameterError, literal

__all__ = ["ROS_PIP_HINT", "DISCOVERY_RANGE_VAR", "DOMAIN_VAR", "MAX_DOMAIN_ID", "ROS_ARGS", "EXECUTOR_PARAMETERS",
           "prepare_environment", "split_ros_args", "declare_parameters", "describe_environment", "require_rclpy",
           "check_action_name", "import_interface", "import_action", "import_message", "to_message",
           "goal_message", "to_plain"]

#: The pip requirements that bring a working rclpy (Fast DDS only) to Python 3.11.
ROS_PIP_HINT = ("pip install 'ros-jazzy-rclpy' 'ros-rclpy[fastrtps]==7.1.6' "
                "'ros-jazzy-std-msgs'")

DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DOMAIN_VAR = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232          # the largest domain id whose DDS ports fit in 16 bits


def prepare_environment(domain_id: int | None = None) -> str:
    """Set the ROS discovery environment of this process; call it before ``rclpy.init()``.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``LOCALHOST`` unless the user has set it
    (to anything non-empty): by default nothing we start talks beyond this machine, so mock
    robots and tests stay on the loopback interface. To drive real robots on the network, set
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (or ``SYSTEM_DEFAULT``, with ``ROS_STATIC_PEERS``
    as needed) in the environment yourself; it is then left alone.

    ``ROS_DOMAIN_ID`` is set when ``domain_id`` is given (0..232; on Linux, ids above 101 use
    ports in the ephemeral range and may occasionally collide with other sockets); otherwise
    the user's value (or ROS's default, 0) stands.

    Returns the discovery range in force.
    """
    if domain_id is not None:
        if isinstance(domain_id, bool) or not isinstance(domain_id, int) \
                or not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise GspnrError(f"ROS domain id must be an integer in 0..{MAX_DOMAIN_ID}, "
                             f"got {domain_id!r}")
        os.environ[DOMAIN_VAR] = str(domain_id)
    if not os.environ.get(DISCOVERY_RANGE_VAR):
        os.environ[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    return os.environ[DISCOVERY_RANGE_VAR]


# --- the command line's ROS arguments and the executor's parameters --------------------------------

ROS_ARGS = "--ros-args"


def split_ros_args(args: list[str]) -> tuple[list[str], list[str]]:
    """``(the other arguments, the ROS arguments)`` of a command line: every block from
    ``--ros-args`` to the next ``--`` (or the end) is ROS's, as ``rclpy.init()`` reads them
    (each block kept with its ``--ros-args`` and its closing ``--``)."""
    rest: list[str] = []
    ros: list[str] = []
    inside = False
    for a in args:
        if inside:
            ros.append(a)
            if a == "--":
                inside = False
        elif a == ROS_ARGS:
            ros.append(a)
            inside = True
        else:
            rest.append(a)
    return rest, ros


#: The executor node's parameters: name -> (kind, meaning). Their defaults are the command
#: line's and the config's values (``gspnr execute --time-scale``, ``--cancel-wait``, the config's
#: ``ros: {lost_after: ...}``); ``--ros-args -p NAME:=VALUE`` (or ``--params-file``) overrides
#: them. They are read once, at the start (read-only: ``ros2 param set`` is refused).
EXECUTOR_PARAMETERS: dict[str, tuple[str, str]] = {
    "lost_after": ("seconds > 0", "wall seconds an action server may be unreachable before its goals "
                                  "are lost (default 3; raise it on Wi-Fi)"),
    "cancel_wait": ("seconds > 0", "wall seconds a cancelled goal may take to end, and a server to "
                                   "answer a goal request, before the goal is lost (default 5)"),
    "feedback": ("bool", "receive the feedback of the activities whose config says feedback: true "
                         "(false: no feedback subscription at all; default true)"),
    "feedback_interval": ("seconds >= 0", "at most one feedback event per goal per that many wall "
                                          "seconds (default 1)"),
    "time_scale": ("read-only", "model time units per wall (or simulated) second: --time-scale; "
                                "shown, not set here (the run log records it)"),
}


def _parameter_value(name: str, value: Any, default: Any) -> Any:
    """A parameter's value checked against its kind (GspnrError naming it otherwise)."""
    kind = EXECUTOR_PARAMETERS[name][0]
    where = f"ROS parameter {name}"
    if kind == "bool":
        if not isinstance(value, bool):
            raise GspnrError(f"{where} must be true or false, got {value!r}")
        return value
    if kind == "read-only":
        if value != default:
            raise ParameterError(literal(f"{where} cannot be set with --ros-args (got {value!r}): use ") + "{}",
                                 name)  # the executor's parameter of that name (the command line: its option)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0 or (value == 0 and kind == "seconds > 0"):
        raise GspnrError(f"{where} must be a number of {kind}, got {value!r}")
    return float(value)


def declare_parameters(node, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """Declare the :data:`EXECUTOR_PARAMETERS` on ``node`` (read-only, with their meaning as
    description) with ``defaults``; returns the values in force: an override given with
    ``--ros-args`` wins over its default. Overrides of names the node does not have are
    warned about (a typo would otherwise pass unnoticed)."""
    import logging

    from rcl_interfaces.msg import ParameterDescriptor

    out: dict[str, Any] = {}
    for name, (_, meaning) in EXECUTOR_PARAMETERS.items():
        default = defaults[name]
        descriptor = ParameterDescriptor(description=meaning, read_only=True,
                                         dynamic_typing=True)     # checked here, one line
        value = node.declare_parameter(name, default, descriptor).value
        out[name] = _parameter_value(name, value, default)
    known = set(EXECUTOR_PARAMETERS) | {"use_sim_time"}
    unknown = sorted(set(getattr(node, "_parameter_overrides", {}) or {}) - known)
    if unknown:
        logging.getLogger(__name__).warning(
            "--ros-args: no parameter %s on the executor node (its parameters: %s)",
            ", ".join(unknown), ", ".join(sorted(known)))
    return out


def describe_environment() -> str:
    """The discovery settings in force, for messages: ``ROS_DOMAIN_ID=.., ..._RANGE=..``."""
    return (f"{DOMAIN_VAR}={os.environ.get(DOMAIN_VAR, '0')}, "
            f"{DISCOVERY_RANGE_VAR}={os.environ.get(DISCOVERY_RANGE_VAR, '') or 'SUBNET'}")


def require_rclpy():
    """Import and return ``rclpy``, or raise :class:`GspnrError` saying how to install it."""
    try:
        import rclpy
    except ImportError as e:
        raise GspnrError(f"ROS 2 (rclpy) is not available ({e}): {ROS_PIP_HINT}") from None
    return rclpy


def check_action_name(name: str) -> None:
    """Raise :class:`GspnrError` unless ``name`` is a valid ROS action name."""
    require_rclpy()
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_topic_name import validate_topic_name

    if not isinstance(name, str) or not name:
        raise GspnrError(f"invalid action server name {name!r}: it must be a non-empty string")
    try:
        if name.startswith("/"):
            validate_full_topic_name(name)
        else:
            validate_topic_name(name)
    except InvalidTopicNameException as e:
        reason = str(e).splitlines()[0]
        raise GspnrError(f"invalid action server name '{name}': {reason}") from None


# --- interface types ------------------------------------------------------------------------

def _debian_name(package: str) -> str:
    return "ros-jazzy-" + package.replace("_", "-")


def import_interface(name: str, kind: str):
    """The class of interface ``name`` (``package/<kind>/Name``); ``kind`` is ``action``,
    ``msg`` or ``srv``."""
    label = {"action": "action type", "msg": "message type", "srv": "service type"}[kind]
    parts = name.split("/") if isinstance(name, str) else []
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise GspnrError(f"{label} {name!r} is not of the form 'package/{kind}/Name' "
                         f"(e.g. 'test_msgs/{kind}/...')")
    package, _, short = parts
    if not package.isidentifier() or not short.isidentifier():
        raise GspnrError(f"{label} '{name}' is not a valid ROS interface name")
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ModuleNotFoundError as e:
        if e.name == package:
            raise GspnrError(f"{label} '{name}' not found: install the ROS package "
                             f"'{package}' ({_debian_name(package)})") from None
        if e.name == f"{package}.{kind}":
            raise GspnrError(f"{label} '{name}' not found: the ROS package '{package}' has "
                             f"no {kind} interfaces") from None
        raise GspnrError(f"{label} '{name}' cannot be imported: {e}") from None
    except ImportError as e:   # a Python package without its compiled type support, etc.
        raise GspnrError(f"{label} '{name}' cannot be imported: {e}") from None
    cls = getattr(module, short, None)
    if cls is None:
        raise GspnrError(f"{label} '{name}' not found: the ROS package '{package}' has no "
                         f"{kind} '{short}'")
    if kind == "action" and not all(hasattr(cls, k) for k in ("Goal", "Result", "Feedback")):
        raise GspnrError(f"{label} '{name}' is not an action")
    if kind == "msg" and not hasattr(cls, "get_fields_and_field_types"):
        raise GspnrError(f"{label} '{name}' is not a message")
    return cls


def import_action(name: str):
    """The action class of ``package/action/Name`` (with ``.Goal``, ``.Result``,
    ``.Feedback``)."""
    return import_interface(name, "action")


def import_message(name: str):
    """The message class of ``package/msg/Name``."""
    return import_interface(name, "msg")


# --- plain data -> message --------------------------------------------------------------------

_INT_RANGES = {
    "int8": (-2 ** 7, 2 ** 7 - 1), "uint8": (0, 2 ** 8 - 1),
    "int16": (-2 ** 15, 2 ** 15 - 1), "uint16": (0, 2 ** 16 - 1),
    "int32": (-2 ** 31, 2 ** 31 - 1), "uint32": (0, 2 ** 32 - 1),
    "int64": (-2 ** 63, 2 ** 63 - 1), "uint64": (0, 2 ** 64 - 1),
    "short": (-2 ** 15, 2 ** 15 - 1), "unsigned short": (0, 2 ** 16 - 1),
    "long": (-2 ** 31, 2 ** 31 - 1), "unsigned long": (0, 2 ** 32 - 1),
    "long long": (-2 ** 63, 2 ** 63 - 1), "unsigned long long": (0, 2 ** 64 - 1),
    "char": (0, 255), "wchar": (0, 2 ** 16 - 1),
}
_FLOAT32_MAX = 3.4028234663852886e38


class _Bad(Exception):
    """A value that does not fit its field: ``expected`` says what would."""

    def __init__(self, expected: str):
        super().__init__(expected)
        self.expected = expected


def _show(value: Any) -> str:
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{text} ({type(value).__name__})"


def _message_class(t) -> type:
    """The class of a NamespacedType slot (``pkg/msg/Name``)."""
    module = importlib.import_module(".".join(t.namespaces))
    return getattr(module, t.name)


def _type_label(cls) -> str:
    """``test_msgs/msg/BasicTypes`` or ``test_msgs/action/Fibonacci.Goal``-like label."""
    module = cls.__module__.split(".")
    name = cls.__name__
    if len(module) >= 2 and module[1] == "action" and "_" in name:
        base, _, part = name.rpartition("_")
        return f"{module[0]}/action/{base}.{part}"
    return f"{module[0]}/{module[1]}/{name}" if len(module) >= 2 else name


def _fields(cls) -> dict[str, Any]:
    """Field name -> rosidl_parser type of a message class."""
    names = list(cls.get_fields_and_field_types())
    return dict(zip(names, cls.SLOT_TYPES))


def _basic(t, value: Any) -> Any:
    from rosidl_parser import definition as d

    if isinstance(t, d.AbstractGenericString):
        bound = getattr(t, "maximum_size", None)
        if not isinstance(value, str):
            raise _Bad("a string")
        if bound is not None and len(value) > bound:
            raise _Bad(f"a string of at most {bound} characters")
        return value
    name = t.typename
    if name == "boolean":
        if not isinstance(value, bool):
            raise _Bad("a boolean (true/false)")
        return value
    if name == "octet":
        if isinstance(value, (bytes, bytearray)) and len(value) == 1:
            return bytes(value)
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 255:
            return bytes([value])
        raise _Bad("a byte (an integer in [0, 255])")
    if name in _INT_RANGES:
        lo, hi = _INT_RANGES[name]
        if name in ("char", "wchar") and isinstance(value, str) and len(value) == 1 \
                and ord(value) <= hi:
            return ord(value)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise _Bad(f"an {name} (an integer in [{lo}, {hi}])")
        return value
    if name in ("float", "double", "long double"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(f"a {'float32' if name == 'float' else 'float64'} (a number)")
        value = float(value)
        if name == "float" and math.isfinite(value) and abs(value) > _FLOAT32_MAX:
            raise _Bad("a float32 (a number of magnitude at most 3.4e38)")
        return value
    raise _Bad(f"a value of ROS type {name}")  # pragma: no cover - no other basic types


def _value(t, value: Any, path: str, ctx: tuple[str, str]) -> Any:
    """Convert ``value`` for a field of rosidl type ``t`` (raising GspnrError)."""
    from rosidl_parser import definition as d

    what, label = ctx
    if isinstance(t, d.AbstractNestedType):
        if isinstance(value, (bytes, bytearray)) and isinstance(t.value_type, d.BasicType) \
                and t.value_type.typename in ("octet", "uint8"):
            value = list(value)
        if not isinstance(value, (list, tuple)):
            raise GspnrError(f"{what} field '{path}' of {label} must be a list, "
                             f"got {_show(value)}")
        if isinstance(t, d.Array) and len(value) != t.size:
            raise GspnrError(f"{what} field '{path}' of {label} must be a list of exactly "
                             f"{t.size} items, got {len(value)}")
        if isinstance(t, d.BoundedSequence) and len(value) > t.maximum_size:
            raise GspnrError(f"{what} field '{path}' of {label} must be a list of at most "
                             f"{t.maximum_size} items, got {len(value)}")
        return [_value(t.value_type, v, f"{path}[{i}]", ctx) for i, v in enumerate(value)]
    if isinstance(t, d.NamespacedType):
        return _build(_message_class(t), value, path, ctx)
    try:
        return _basic(t, value)
    except _Bad as e:
        raise GspnrError(f"{what} field '{path}' of {label} must be {e.expected}, "
                         f"got {_show(value)}") from None


def _build(cls, data: Any, path: str, ctx: tuple[str, str]):
    what, label = ctx
    if not isinstance(data, Mapping):
        where = f"{what} field '{path}' of {label}" if path else f"{what} for {label}"
        raise GspnrError(f"{where} must be a mapping of field names to values, "
                         f"got {_show(data)}")
    fields = _fields(cls)
    msg = cls()
    for key, value in data.items():
        sub = f"{path}.{key}" if path else str(key)
        if key not in fields:
            known = ", ".join(fields) or "none"
            owner = f"{_type_label(cls)} fields" if path else "fields"
            raise GspnrError(f"{what} field '{sub}' does not exist in {label} "
                             f"({owner}: {known})")
        setattr(msg, key, _value(fields[key], value, sub, ctx))
    return msg


def to_message(cls, data: Mapping[str, Any] | None, *, what: str = "goal",
               type_name: str | None = None):
    """Build a message of class ``cls`` from plain data (nested dicts for nested messages,
    lists for arrays and sequences). Fields left out keep their defaults.

    ``what`` (``goal``, ``result``...) and ``type_name`` (default: the class's own name, e.g.
    ``test_msgs/action/Fibonacci.Goal``) only word the errors: ``goal field 'pose.foo' does
    not exist in test_msgs/action/Fibonacci.Goal``.
    """
    label = type_name or _type_label(cls)
    return _build(cls, {} if data is None else data, "", (what, label))


def goal_message(action_cls, goal: Mapping[str, Any] | None, action_type: str | None = None):
    """The ``Goal`` message of an action class, built from plain data."""
    name = f"{action_type}.Goal" if action_type else None
    return to_message(action_cls.Goal, goal, what="goal", type_name=name)


# --- message -> plain data ----------------------------------------------------------------------

def to_plain(value: Any) -> Any:
    """A message (or field value) as plain data: messages as dicts (field -> value), arrays
    and sequences as lists, numpy scalars as Python numbers, single bytes (``octet``) as ints.
    """
    if hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES"):
        return {name: to_plain(getattr(value, name))
                for name in value.get_fields_and_field_types()}
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    tolist = getattr(value, "tolist", None)     # array.array, numpy arrays and scalars
    if callable(tolist):
        out = tolist()
        return [to_plain(v) for v in out] if isinstance(out, list) else out
    return value
