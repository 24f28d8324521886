"""Simulation: Monte Carlo runs of a net under a controller (``gspnr simulate``).

- :mod:`~gspnr_cli.simulation.tables`: the flat outcome tables, :class:`SimConfig`, :class:`RunData`;
- :mod:`~gspnr_cli.simulation.engine`: the engine (a per-event loop, a :mod:`gspnr_cli.jit` kernel:
  compiled for large simulations) and the batch runner (``--jobs``);
- :mod:`~gspnr_cli.simulation.durations`: non-exponential delays, a clock per busy server (a
  vectorized simulator, all runs advance together, and a reference loop);
- :mod:`~gspnr_cli.simulation.simulate`: :func:`simulate`, which picks the engine;
- :mod:`~gspnr_cli.simulation.statistics`: confidence intervals, summaries, time series.

Builds on ``planning`` (state space, MDP) and ``control`` (controllers). Semantics:
``docs/simulation.md``.
"""

from gspnr_cli.simulation.simulate import simulate
from gspnr_cli.simulation.statistics import (ALL_TRACKED, confidence, summarize, time_averaged_tokens,
                                             timeseries)
from gspnr_cli.simulation.tables import BATCH, BLOCK, CI_METHOD, RunData, SimConfig, Tables, build_tables

__all__ = ["simulate", "summarize", "timeseries", "confidence", "time_averaged_tokens", "SimConfig",
           "RunData", "Tables", "build_tables", "BATCH", "BLOCK", "CI_METHOD", "ALL_TRACKED"]
