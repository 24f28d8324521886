"""``simulate``: Monte Carlo runs of a net under a controller, with the engine the delays need
(exponential: :mod:`gspnr_cli.simulation.engine`; other distributions:
:mod:`gspnr_cli.simulation.durations`). Semantics: ``docs/simulation.md``.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable

import numpy as np

from gspnr_cli.control.controllers import Controller, TimedController
from gspnr_cli.errors import ParameterError, Spelled
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.reachability import StateSpace
from gspnr_cli.simulation import durations as dmod
from gspnr_cli.simulation.engine import _run_group, choose_kernel, run_batches
from gspnr_cli.simulation.tables import RunData, SimConfig, Tables, build_tables

__all__ = ["simulate"]


def simulate(ss: StateSpace, mdp: MDP, controller: Controller, cfg: SimConfig, *,
             target: np.ndarray | None = None, jobs: int = 1, durations: Any = None,
             progress: Callable[[int], None] | None = None, tables: Tables | None = None) -> RunData:
    """Simulate ``cfg.runs`` runs of the net of ``ss`` under ``controller``.

    A run starts in the initial marking at time 0 and moves over the states of ``mdp``: in a
    vanishing marking a choice is drawn with the controller's probabilities (no time passes);
    in a tangible marking or wait copy the sojourn is exponential with the exit rate and the
    transition that fires is drawn in proportion to its effective rate; a dead marking is kept
    until the horizon. Rewards accrue as :func:`gspnr_cli.solve` defines them. A run ends at
    ``cfg.horizon`` (model time) or, with ``target``, as soon as it enters a target marking.
    The same ``cfg.seed`` gives the same runs, whatever ``jobs`` (``docs/simulation.md``).

    Parameters
    ----------
    ss : StateSpace
        The state space ``controller`` acts in (:func:`~gspnr_cli.planning.reachability.explore`).
    mdp : MDP
        Its MDP (:func:`~gspnr_cli.planning.mdp.build_mdp`).
    controller : Controller
        Choice probabilities per MDP choice (:mod:`gspnr_cli.control.controllers`).
    cfg : SimConfig
        Runs, horizon, seed and what to record.
    target : ndarray of bool, optional
        ``target[m]`` per marking: the ``--until`` predicate (runs stop when it holds).
    jobs : int
        Processes to simulate on (the results do not depend on it).
    durations : Durations, optional
        A :class:`gspnr_cli.simulation.durations.Durations` for non-exponential delays (the
        per-server clock simulator of :mod:`gspnr_cli.simulation.durations`).
    progress : callable, optional
        Called with the number of runs just finished.
    tables : Tables, optional
        Prebuilt by :func:`build_tables` with the same controller and target (to simulate
        again without rebuilding them).

    Returns
    -------
    RunData
        Per-run results in run order (end time, reward, firings, final marking, time grid, ...);
        :func:`~gspnr_cli.simulation.statistics.summarize` turns them into statistics.

    Raises
    ------
    ParameterError
        ``runs < 1``, a horizon not > 0, an infinite horizon without ``target``, or
        ``durations`` with a time-dependent controller (a policy solved with ``within``).
    MissingStateError
        (``cfg.on_missing == "error"``) a run reached a state the controller has no decision
        for; a :class:`ParameterError` whose message names ``on_missing='random'``.
    GspnrError
        A run that enters a loop of immediate choices the controller never leaves (time would
        stop).

    Example
    -------
    >>> from gspnr_cli import SimConfig, build_mdp, evaluate, explore, load_net, summarize, uniform
    >>> net = load_net("models/navigation.yaml")
    >>> ss = explore(net)
    >>> mdp = build_mdp(ss)
    >>> ctl = uniform(mdp)
    >>> cfg = SimConfig(runs=100, horizon=10_000.0, seed=1)
    >>> runs = simulate(ss, mdp, ctl, cfg)
    >>> runs.reward.shape, float(runs.end_time.min())
    ((100,), 10000.0)
    >>> low, high = summarize(runs, net, cfg)["reward"]["per_time"]["ci95"]
    >>> low < evaluate(ss, mdp, ctl, "average").value < high  # the exact long-run reward rate
    True
    """
    if cfg.runs < 1:
        raise ParameterError("{} must be >= 1, got " + str(cfg.runs), "runs")
    if not cfg.horizon > 0:
        raise ParameterError("{} must be > 0, got " + f"{cfg.horizon:g}", "horizon")
    if math.isinf(cfg.horizon) and target is None:
        raise ParameterError("give {} (or {} to stop each run when a condition holds)", "horizon", "until")
    stop_hopeless = math.isinf(cfg.horizon)
    if isinstance(controller, TimedController):  # choices by the time left: the vectorized simulator
        if durations is not None and durations.active:
            raise ParameterError("{}: a time-dependent policy ({}) runs with exponential delays only", "durations",
                                 Spelled("solved with within=T", "solve --within"))
        from gspnr_cli.simulation.timed import build_timed_tables, run_group_timed

        return run_batches(run_group_timed, build_timed_tables(ss, mdp, controller, target, stop_hopeless), cfg, jobs,
                           ss.net.places, progress)
    tab = tables if tables is not None else build_tables(ss, mdp, controller, target,
                                                         stop_hopeless=stop_hopeless)
    places = ss.net.places
    if durations is not None and durations.active:
        ct = dmod.build_clock_tables(tab, ss, mdp, durations)
        return run_batches(dmod.run_group_clocks, ct, cfg, jobs, places, progress)
    engine = functools.partial(_run_group, kernel=choose_kernel(tab, cfg))  # chosen (and compiled) once
    return run_batches(engine, tab, cfg, jobs, places, progress)
