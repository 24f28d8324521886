"""Nav2-shaped goals and results for the ROS 2 backend (``nav2_msgs/action/NavigateToPose`` and
any action whose goal holds ``geometry_msgs/PoseStamped`` fields).

- :func:`complete_poses`: before a goal is sent, every ``PoseStamped`` in it whose config
  template left out ``header.stamp`` gets the node's current ROS time, and every one without
  ``pose.orientation`` faces its destination from the map node the robot leaves;
- :func:`failure_detail`: the ``error_code`` / ``error_msg`` of a result (Nav2's convention),
  for the ``aborted`` event's detail.

Messages are inspected by their fields (duck typing): nothing here imports ROS.
"""

from __future__ import annotations

import math
from typing import Any

from gspnr_cli.execution.backend import GoalRequest

__all__ = ["complete_poses", "failure_detail"]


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


def complete_poses(message, request: GoalRequest, now_msg) -> None:
    """Nav2-shaped goals: a PoseStamped whose template has no ``header.stamp`` gets ``now_msg``
    (the node's current ROS time); one without ``pose.orientation`` faces its destination:
    yaw = atan2(dy, dx) from the request's origin (the map node the robot leaves) to the pose's
    position (identity when the origin is unknown or the same point). Changes ``message`` in
    place."""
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


def failure_detail(result: dict | None) -> str:
    """``error_code 9003: ...`` from a result with Nav2-style ``error_code`` / ``error_msg``
    (``""`` when the result has no ``error_code``)."""
    if not isinstance(result, dict) or "error_code" not in result:
        return ""
    text = f"error_code {result['error_code']}"
    msg = result.get("error_msg")
    return f"{text}: {msg}" if msg else text
