"""Execution: driving a robot team by a policy (``gspnr execute``), ``docs/execution.md``.

- :mod:`~gspnr_cli.execution.plan`: an execution config resolved against a net (robots,
  activities, timers) and the goals it makes;
- :mod:`~gspnr_cli.execution.executor`: the event-driven core (decisions, goals, firings, rewards);
- :mod:`~gspnr_cli.execution.backend`: the interface to the robots, with two implementations,
  :mod:`~gspnr_cli.execution.sim` (simulated robots, virtual clock) and
  :mod:`~gspnr_cli.execution.ros2` (ROS 2 action servers; rclpy loaded only there);
- :mod:`~gspnr_cli.execution.mock_robots`: stand-in ROS 2 action servers;
- :mod:`~gspnr_cli.execution.resume`: an executor's state rebuilt from its run log;
- :mod:`~gspnr_cli.execution.report`: what a run log says (summary, Gantt rows, measured durations).

Builds on ``planning`` (state space, MDP), ``control`` (controllers) and ``simulation`` (durations).
"""

__all__: list[str] = []  # the package re-exports nothing: import its modules
