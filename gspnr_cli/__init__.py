"""gspnr: planning and coordinating robot teams with Generalized Stochastic Petri Nets with Rewards.

The public library API is small:

- :func:`gspnr_cli.io.load_net` turns any net source (a hand-written net file, a mission with
  its map, or a ``net.json``) into a :class:`gspnr_cli.net.Net`.
- :func:`gspnr_cli.compose.compose_mission` / :func:`gspnr_cli.compose.compose_net_file` turn
  file models (pydantic) into a ``Net``.
- :func:`gspnr_cli.reachability.explore` -> :func:`gspnr_cli.mdp.build_mdp` ->
  :mod:`gspnr_cli.solvers` (or :func:`gspnr_cli.planner.solve` for all three) give a policy.
- :func:`gspnr_cli.io.netjson.dumps` / :func:`gspnr_cli.io.netjson.loads` write and read the
  canonical ``net.json`` artifact.
"""

__version__ = "0.1.0"
