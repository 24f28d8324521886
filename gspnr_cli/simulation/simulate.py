"""``simulate``: Monte Carlo runs of a net under a controller, with the engine the delays need
(exponential: :mod:`gspnr_cli.simulation.engine`; other distributions:
:mod:`gspnr_cli.simulation.durations`). Semantics: ``docs/simulation.md``.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable

import numpy as np

from gspnr_cli.control.controllers import Controller
from gspnr_cli.errors import ParameterError
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.reachability import StateSpace
from gspnr_cli.simulation import durations as dmod
from gspnr_cli.simulation.engine import _run_group, choose_kernel, run_batches
from gspnr_cli.simulation.tables import RunData, SimConfig, Tables, build_tables


def simulate(ss: StateSpace, mdp: MDP, controller: Controller, cfg: SimConfig, *,
             target: np.ndarray | None = None, jobs: int = 1, durations: Any = None,
             progress: Callable[[int], None] | None = None, tables: Tables | None = None) -> RunData:
    """Simulate ``cfg.runs`` runs of the net of ``ss`` under ``controller``.

    ``target[m]`` per marking: the ``--until`` predicate (runs stop when it holds).
    ``durations``: a :class:`gspnr_cli.simulation.durations.Durations` for non-exponential delays
    (the per-server clock simulator of :mod:`gspnr_cli.simulation.durations`). ``tables``: prebuilt by
    :func:`build_tables` with the same controller and target (to simulate again without
    rebuilding them).
    """
    if cfg.runs < 1:
        raise ParameterError("{} must be >= 1, got " + str(cfg.runs), "runs")
    if not cfg.horizon > 0:
        raise ParameterError("{} must be > 0, got " + f"{cfg.horizon:g}", "horizon")
    if math.isinf(cfg.horizon) and target is None:
        raise ParameterError("give {} (or {} to stop each run when a condition holds)", "horizon", "until")
    stop_hopeless = math.isinf(cfg.horizon)
    tab = tables if tables is not None else build_tables(ss, mdp, controller, target,
                                                         stop_hopeless=stop_hopeless)
    places = ss.net.places
    if durations is not None and durations.active:
        ct = dmod.build_clock_tables(tab, ss, mdp, durations)
        return run_batches(dmod.run_group_clocks, ct, cfg, jobs, places, progress)
    engine = functools.partial(_run_group, kernel=choose_kernel(tab, cfg))  # chosen (and compiled) once
    return run_batches(engine, tab, cfg, jobs, places, progress)
