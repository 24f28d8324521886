"""Model time of the ROS 2 backend: from the wall clock, or from the ROS clock of ``/clock``.

- wall: model time = wall (monotonic) seconds since the clock was made x ``time_scale``;
- ``use_sim_time`` (the node's parameter: its ROS clock follows ``/clock``,
  ``rosgraph_msgs/msg/Clock``): model time = simulated seconds since the first nonzero reading
  x ``time_scale``; 0 until a first ``/clock`` message came. Timeouts and rewards then follow
  the simulator's time (the bounded waits of ``lost_after`` and ``cancel_wait`` stay on the wall
  clock).
"""

from __future__ import annotations

import time

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.execution import rosenv

__all__ = ["ModelClock"]


class ModelClock:
    """Model time from ``node``'s clock (see the module docstring)."""

    def __init__(self, node, time_scale: float, use_sim_time: bool):
        self._node = node
        self._time_scale = float(time_scale)
        self._use_sim_time = bool(use_sim_time)
        self._sim_t0: float | None = None    # the first nonzero ROS time read (seconds)
        self._t0 = time.monotonic()

    @property
    def simulated(self) -> bool:
        """Model time follows ``/clock``."""
        return self._use_sim_time

    def now(self) -> float:
        """Current model time (>= 0)."""
        if self._use_sim_time:
            t = self._node.get_clock().now().nanoseconds * 1e-9
            if self._sim_t0 is None:
                if t <= 0:          # no /clock yet: model time stands at 0
                    return 0.0
                self._sim_t0 = t
            return max(0.0, t - self._sim_t0) * self._time_scale
        return (time.monotonic() - self._t0) * self._time_scale

    def wait_for_clock(self, timeout: float) -> None:
        """With ``use_sim_time``: wait (at most ``timeout`` wall seconds) for a ``/clock``
        message (model time 0 is its reading); a :class:`~gspnr_cli.errors.ParameterError`
        naming ``use_sim_time`` (the command line: ``--use-sim-time``) if none came."""
        deadline = time.monotonic() + max(0.0, timeout)
        while self._node.get_clock().now().nanoseconds <= 0:
            if time.monotonic() >= deadline:
                raise ParameterError("{}: " + literal(f"no /clock message (rosgraph_msgs/msg/Clock) within "
                                                      f"{timeout:g} s ({rosenv.describe_environment()}); "
                                                      f"nothing was sent"), "use_sim_time")
            time.sleep(0.02)
        self.now()
