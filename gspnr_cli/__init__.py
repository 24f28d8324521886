"""gspnr: planning and coordinating robot teams with Generalized Stochastic Petri Nets with Rewards.

The public library API is small:

- :func:`gspnr_cli.io.load_net` turns any net source (a hand-written net file, a mission with
  its map, or a ``net.json``) into a :class:`gspnr_cli.net.Net`.
- :func:`gspnr_cli.compose.compose` turns file models (pydantic) into a ``Net``.
- :func:`gspnr_cli.io.netjson.dumps` / :func:`gspnr_cli.io.netjson.loads` write and read the
  canonical ``net.json`` artifact.
"""

__version__ = "0.1.0"
