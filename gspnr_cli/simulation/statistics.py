"""Summaries of simulated runs: confidence intervals, time-averaged tokens, the summary.json
content and the time series of ``gspnr simulate`` (``docs/simulation.md``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gspnr_cli.simulation.tables import CI_METHOD, RunData, SimConfig

__all__ = ["ALL_TRACKED", "QUANTILES", "confidence", "summarize", "time_averaged_tokens", "timeseries"]


# ------------------------------------------------------------------ statistics

def confidence(x: np.ndarray) -> dict[str, Any]:
    """Mean, sample std and a 95% Student-t confidence interval of the mean."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return {"mean": None, "std": None, "ci95": [None, None], "n": 0}
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "std": 0.0, "ci95": [mean, mean], "n": 1}
    from scipy.stats import t as student

    std = float(x.std(ddof=1))
    half = float(student.ppf(0.975, n - 1)) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": n}


def time_averaged_tokens(data: RunData, net_incidence: np.ndarray, m0: np.ndarray) -> np.ndarray:
    """(R, P) time-averaged tokens per run: (m_final T - sum_k t_k Delta_k) / T (m0 for T = 0)."""
    T = data.end_time[:, None]
    integral = data.final_marking * T - data.firing_time @ net_incidence
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(T > 0, integral / np.where(T > 0, T, 1.0), m0[None, :].astype(np.float64))


def summarize(data: RunData, net, cfg: SimConfig, *, until: str | None = None, missing_states: int = 0,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The per-policy section of summary.json.

    Every statistic is across runs: a mean, the sample std and a Student-t 95% confidence
    interval of the mean (:func:`confidence`; non-finite values left out). A finite-horizon
    mean is the long-run rate plus the bias of the initial marking over the horizon: compare
    it with long-run values only with a long horizon (``docs/simulation.md``, Outputs).

    Parameters
    ----------
    data : RunData
        From :func:`gspnr_cli.simulation.simulate.simulate` with ``cfg``.
    net : Net
        The net simulated (for transition and place names, incidence and initial marking).
    cfg : SimConfig
        The settings simulated with (``runs``, ``horizon``, ``seed``, ``track``).
    until : str, optional
        The ``--until`` predicate the runs stopped on: adds ``until`` (runs that reached it,
        the probability, and the time to reach over the runs that did).
    missing_states : int
        States the controller has no decision for, reported under ``missing``.
    extra : dict, optional
        Keys added to the section as they are.

    Returns
    -------
    dict
        ``runs``, ``horizon`` (None when infinite), ``seed``, ``events``, ``time`` (run
        lengths), ``reward`` (``total`` and ``per_time``), ``ci``, per transition ``firings``
        (mean per run) and ``throughput`` (mean over runs of firings / run length), ``tokens``
        (mean over runs of the time-averaged tokens of each place), ``missing``; with tracked
        transitions ``tracked``, with truncated runs ``truncated_runs``.

    Example
    -------
    >>> from gspnr_cli import SimConfig, build_mdp, explore, first, load_net, simulate
    >>> net = load_net("models/navigation.yaml")
    >>> ss = explore(net)
    >>> mdp = build_mdp(ss)
    >>> cfg = SimConfig(runs=50, horizon=1000.0, seed=3)
    >>> s = summarize(simulate(ss, mdp, first(mdp), cfg), net, cfg)
    >>> s["runs"], s["time"]["mean"], s["ci"]
    (50, 1000.0, 'Student t, 95%, across runs')
    >>> round(sum(s["tokens"].values()), 9)  # the two robots are always somewhere
    2.0
    """
    T = data.end_time
    inc = np.asarray(net.incidence.toarray(), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_time = np.where(T > 0, data.reward / np.where(T > 0, T, 1.0), np.nan)
        thr = np.where(T[:, None] > 0, data.firings / np.where(T > 0, T, 1.0)[:, None], np.nan)
    tokens = time_averaged_tokens(data, inc, net.initial)
    out: dict[str, Any] = {
        "runs": int(cfg.runs),
        "horizon": cfg.horizon if math.isfinite(cfg.horizon) else None,
        "seed": int(cfg.seed),
        "events": int(data.events.sum()),
        "time": confidence(T),
        "reward": {"total": confidence(data.reward), "per_time": confidence(per_time)},
        "ci": CI_METHOD,
        "transitions": {name: {"firings": float(data.firings[:, i].mean()),
                               "throughput": float(np.nanmean(thr[:, i])) if np.isfinite(thr[:, i]).any() else None}
                        for i, name in enumerate(net.transitions)},
        "tokens": {name: float(tokens[:, i].mean()) for i, name in enumerate(net.places)},
        "missing": {"states": int(missing_states), "visits": int(data.missing_visits.sum()),
                    "runs_with_visits": int((data.missing_visits > 0).sum())},
    }
    if len(cfg.track):
        # all tracked transitions together, per run (e.g. every FinishedInspect_*: inspections)
        k = data.firings[:, list(cfg.track)].sum(axis=1).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            k_rate = np.where(T > 0, k / np.where(T > 0, T, 1.0), np.nan)
        out["tracked"] = {"transitions": [net.transitions[i] for i in cfg.track],
                          "firings": confidence(k), "per_time": confidence(k_rate)}
    if data.truncated.any():
        out["truncated_runs"] = int(data.truncated.sum())
    if until is not None:
        hit = np.isfinite(data.hit_time)
        out["until"] = {"predicate": until, "reached": int(hit.sum()),
                        "probability": confidence(hit.astype(np.float64)),
                        "time_to_reach": confidence(data.hit_time[hit])}
    if extra:
        out.update(extra)
    return out


QUANTILES = (0.05, 0.5, 0.95)
ALL_TRACKED = "all tracked"  # the quantity 'firings:all tracked' of timeseries.csv


def timeseries(data: RunData, net, cfg: SimConfig, places: tuple[int, ...],
               markings: np.ndarray) -> list[dict[str, Any]]:
    """Rows (time, quantity, mean, std, q05, q50, q95) on the grid, across runs.

    Quantities: ``reward`` (cumulative), ``firings:all tracked`` (their sum, with two or more
    tracked transitions), ``firings:T`` (cumulative firings of each tracked transition), ``tokens:P`` (tokens in each chosen place); ``markings`` are the state
    space's markings (``grid_state`` indexes them).
    """
    grid = cfg.grid_times
    if not len(grid):
        return []
    series: list[tuple[str, np.ndarray]] = [("reward", data.grid_reward)]
    if len(cfg.track) > 1:  # all tracked transitions together, per run (e.g. inspections)
        series.append((f"firings:{ALL_TRACKED}", data.grid_tracked.sum(axis=1).astype(np.float64)))
    for k, t in enumerate(cfg.track):
        series.append((f"firings:{net.transitions[t]}", data.grid_tracked[:, k, :].astype(np.float64)))
    for p in places:
        series.append((f"tokens:{net.places[p]}", markings[data.grid_state, p].astype(np.float64)))
    rows = []
    for name, values in series:
        mean = values.mean(axis=0)
        std = values.std(axis=0, ddof=1) if values.shape[0] > 1 else np.zeros(len(grid))
        q = np.quantile(values, QUANTILES, axis=0)
        for j, g in enumerate(grid):
            rows.append({"time": float(g), "quantity": name, "mean": float(mean[j]), "std": float(std[j]),
                         "q05": float(q[0, j]), "q50": float(q[1, j]), "q95": float(q[2, j])})
    return rows
