"""A simulation experiment: several policies simulated alike, summarized in one envelope.

This is the library behind ``gspnr simulate``: given the subjects (a controller with the state
space and MDP it acts in, one per policy, :func:`gspnr_cli.control.specs.load_controllers`)
and one :class:`ExperimentOptions`, :func:`run_experiment` simulates each, summarizes them
(``summary.json``'s envelope, format ``gspnr-simulation/1``) and renders the files of an output
directory in memory (:meth:`ExperimentResult.files`). It touches no files and no terminal.
"""

from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import Net

__all__ = ["FORMAT", "ExperimentOptions", "ExperimentResult", "run_experiment", "memory_estimate",
           "default_tracked", "default_token_places", "match_names"]

FORMAT = "gspnr-simulation/1"


def match_names(patterns: Sequence[str], names: Sequence[str], what: str) -> list[int]:
    """The indices of ``names`` matched by any of the glob ``patterns``, sorted; a pattern that
    matches nothing is an error naming it (``what`` says of what: ``transition``, ``place``)."""
    out: list[int] = []
    for pat in patterns:
        rx = re.compile(fnmatch.translate(pat))
        hits = [i for i, n in enumerate(names) if rx.match(n)]
        if not hits:
            raise GspnrError(f"{pat}: matches no {what} of the net")
        out.extend(h for h in hits if h not in out)
    return sorted(out)


def default_tracked(net: Net) -> list[int]:
    """The transitions counted over time by default: those with a reward."""
    return [int(i) for i in (net.transition_reward != 0).nonzero()[0]]


def default_token_places(net: Net) -> list[int]:
    """The places whose tokens go in the time series by default: those with a reward."""
    return [int(i) for i in ((net.place_reward != 0) | (net.place_reward_per_token != 0)).nonzero()[0]]


@dataclass(frozen=True)
class ExperimentOptions:
    """How every policy of an experiment is simulated.

    Parameters
    ----------
    runs : int
        Independent runs per policy.
    horizon : float or None
        Model time per run (None: until ``until`` holds).
    until : str or None
        A marking predicate (docs/rules.md) that ends a run when it holds.
    seed : int
        The random seed: the same seed gives the same results, whatever ``jobs``.
    jobs : int
        Processes to simulate with.
    grid : int
        Time-grid points of the time series (ignored without a horizon).
    tracked, token_places : sequence of int
        Transitions counted over time, places whose tokens the time series give.
    durations : Durations or None
        Non-exponential delays (:mod:`gspnr_cli.simulation.durations`).
    traces : bool
        Keep every run's events.
    max_events : int or None
        Events per run before a run is cut (runs without a horizon: 10,000,000 by default).
    within : float or None
        A time bound (``simulate --within T``, with ``until``): the horizon is ``T``, so the
        runs' probability of reaching ``until`` is the probability of reaching it within ``T``.
    """

    runs: int = 100
    horizon: float | None = None
    until: str | None = None
    seed: int = 0
    jobs: int = 1
    grid: int = 100
    tracked: tuple[int, ...] = ()
    token_places: tuple[int, ...] = ()
    durations: Any = None
    traces: bool = False
    max_events: int | None = None
    within: float | None = None

    @property
    def model_horizon(self) -> float:
        """The horizon as a number (infinite when runs end by ``until`` only)."""
        return float(self.horizon) if self.horizon is not None else math.inf

    @property
    def grid_points(self) -> int:
        """Grid points actually used: none without a finite horizon."""
        return self.grid if math.isfinite(self.model_horizon) else 0

    @property
    def event_limit(self) -> int | None:
        if self.max_events is None and math.isinf(self.model_horizon):
            return 10_000_000
        return self.max_events


@dataclass
class ExperimentResult:
    """What :func:`run_experiment` returns.

    ``summary`` is the JSON envelope (``summary.json``); ``series`` the time series per policy
    label; ``runs`` the (subject, config, run data) of each policy, in order.
    """

    summary: dict[str, Any]
    series: dict[str, list[dict[str, Any]]]
    runs: list[tuple[Any, Any, Any]] = field(default_factory=list)

    def files(self, net: Net, plots: bool = True, group_by: Sequence[str] = (),
              wording: Callable[[str], str] = str) -> dict[str, bytes]:
        """The output directory's files, rendered in memory (``summary.json``, ``timeseries.csv``,
        the plots, ``traces.jsonl`` when the runs kept traces); ``group_by``: the rows of
        ``firings.png`` (:func:`gspnr_cli.simulation.plots.group_transitions`); ``wording``: how
        its title names ``group_by`` (:func:`gspnr_cli.simulation.plots.firings_figure`)."""
        from gspnr_cli.planning.mdp import CODE_NAMES
        from gspnr_cli.simulation.output import summary_bytes, timeseries_bytes, traces_bytes

        files = {"summary.json": summary_bytes(self.summary)}
        if any(self.series.values()):
            files["timeseries.csv"] = timeseries_bytes(self.series)
            if plots:
                files.update(self.plots(net, group_by, wording))
        if any(cfg.traces for _, cfg, _ in self.runs):
            files["traces.jsonl"] = b"".join(
                traces_bytes(sub.label, data.traces, net.transitions, net.places, sub.states.markings, CODE_NAMES)
                for sub, _, data in self.runs)
        return files


    def plots(self, net: Net, group_by: Sequence[str] = (), wording: Callable[[str], str] = str) -> dict[str, bytes]:
        """``firings.png`` (a row per group of tracked transitions, with all of them first when
        there are several) and ``reward.png``, from the runs' grids (needs a horizon)."""
        import numpy as np

        from gspnr_cli.simulation.plots import ALL_TRACKED, group_transitions, plot_bytes

        if not self.runs:
            return {}
        times = self.runs[0][1].grid_times
        track = list(self.runs[0][1].track)
        groups = group_transitions(net, track, group_by)
        rows = []
        for title, members in groups:
            ks = [track.index(t) for t in members if t in track]
            if ks:
                rows.append((title, {sub.label: data.grid_tracked[:, ks, :].sum(axis=1) for sub, _, data in self.runs}))
        if len(track) > 1 and not any(len(set(m) & set(track)) == len(track) for _, m in groups):
            rows.insert(0, (ALL_TRACKED, {sub.label: data.grid_tracked.sum(axis=1) for sub, _, data in self.runs}))
        reward = {sub.label: np.asarray(data.grid_reward) for sub, _, data in self.runs}
        return plot_bytes(times, rows, reward, wording)


def run_experiment(net: Net, subjects: Sequence[Any], options: ExperimentOptions, *,
                   on_start: Callable[[Any], Callable[[int], None] | None] | None = None) -> ExperimentResult:
    """Simulate each subject (a policy's controller in its own state space) under ``options``.

    Parameters
    ----------
    net : Net
        The net every subject acts in.
    subjects : sequence of Subject
        From :func:`gspnr_cli.control.specs.load_controllers`.
    options : ExperimentOptions
        The same settings for every subject.
    on_start : callable, optional
        Called with each subject before it is simulated; may return a progress callback that
        receives the number of runs just finished.

    Returns
    -------
    ExperimentResult
        The summary envelope, the time series and the run data.
    """
    from gspnr_cli.simulation.output import jsonable
    from gspnr_cli.simulation.simulate import simulate
    from gspnr_cli.simulation.statistics import summarize, timeseries
    from gspnr_cli.simulation.tables import CI_METHOD, SimConfig

    predicate = None
    if options.until is not None:
        from gspnr_cli.model.predicates import parse_predicate
        predicate = parse_predicate(options.until, net.places, "until")
    H, G = options.model_horizon, options.grid_points
    runs, seen = [], []
    for sub in subjects:
        cfg = SimConfig(runs=options.runs, horizon=H, seed=options.seed, grid=G, track=tuple(options.tracked),
                        on_missing="error" if sub.missing_mode == "error" else "random", traces=options.traces,
                        max_events=options.event_limit, label=sub.label)
        progress = on_start(sub) if on_start is not None else None
        if getattr(sub, "states", None) is None:  # a net-level subject: no state space
            from gspnr_cli.simulation.net_engine import simulate_subject

            data, markings, extra = simulate_subject(net, sub, cfg, predicate, tuple(options.token_places),
                                                     options.jobs, options.durations, progress)
        else:
            target = predicate.holds(sub.states.markings) if predicate is not None else None
            data = simulate(sub.states, sub.mdp, _controller(sub), cfg, target=target, jobs=options.jobs,
                            durations=options.durations, progress=progress)
            markings = sub.states.markings
            extra = {"mdp_states": int(sub.mdp.n_states), "markings": int(sub.states.n_states)}
        runs.append((sub, cfg, data))
        seen.append((markings, extra))
    per_policy: dict[str, Any] = {}
    series: dict[str, list[dict[str, Any]]] = {}
    for (sub, cfg, data), (markings, extra) in zip(runs, seen):
        per_policy[sub.label] = summarize(
            data, net, cfg, until=options.until, missing_states=sub.missing_states or 0,
            extra={"spec": sub.spec, "kind": sub.kind, "allow_wait": sub.allow_wait, **extra})
        series[sub.label] = timeseries(data, net, cfg, tuple(options.token_places), markings)
    dur = options.durations
    summary = jsonable({
        "format": FORMAT, "net": net.name, "net_id": net.net_id, "runs": options.runs,
        "horizon": options.horizon, "until": options.until, **({"within": options.within} if options.within is not None else {}),
        "seed": options.seed, "grid": G,
        "ci": CI_METHOD, "tracked": [net.transitions[i] for i in options.tracked],
        "token_places": [net.places[i] for i in options.token_places],
        "durations": dur.describe(net.transitions) if dur is not None else None,
        "policies": per_policy, "policy_order": list(per_policy),
    })
    return ExperimentResult(summary, series, runs)


def _controller(sub: Any) -> Any:
    """The subject's controller; a time-dependent policy file's own (its choices by time left)."""
    policy = getattr(sub, "policy", None)
    if policy is None or not policy.timed:
        return sub.controller
    from gspnr_cli.control.controllers import from_policy

    return from_policy(policy, sub.states, sub.mdp, sub.label)


def memory_estimate(runs: int, grid: int, policies: int, transitions: int, places: int, tracked: int,
                    token_places: int) -> int:
    """Bytes the simulation needs at least, from how :mod:`gspnr_cli.simulation` allocates them.

    Kept per run and policy until the end: its scalars, firing counts and times per transition,
    the final marking, and on the grid the state (int32), the reward and the tracked firings
    (int32). While a policy is simulated, also its runs' random-number blocks and the tracked
    firings per grid interval (int64); while its time series are computed, a float64 copy of
    every tracked and token quantity, one more for the quantiles, and the rows of the CSV.
    """
    from gspnr_cli.simulation.tables import BLOCK

    K, G = tracked, grid
    kept = 41 + 16 * transitions + 8 * places + (12 * G + 4 * K * G)
    simulating = runs * (2 * 8 * BLOCK + 9 * 8 + (8 * K * (G + 1) if G else 0))
    quantities = (1 + (K > 1) + K + token_places) if G else 0
    series = runs * 8 * G * ((K > 1) + K + token_places + 1) if G else 0
    rows = policies * G * quantities * 400  # a dict of seven floats per row and grid point
    return runs * policies * kept + max(simulating, series + rows)
