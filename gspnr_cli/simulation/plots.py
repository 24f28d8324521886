"""The plots of ``gspnr simulate``: ``firings.png`` and ``reward.png`` (matplotlib, Agg, no
timestamps: the same inputs give the same bytes).

- ``firings.png``: a row per *task* (a group of tracked transitions, e.g. every
  ``FinishedInspect_<node>_<battery>``: panels inspected, whatever the node and battery), two
  panels each: the cumulative firings (the mean over runs, and the band holding 90 % of the
  runs: their 5 % and 95 % quantiles, so a count's band never goes below zero) and the rate
  (firings per unit of time over each of :data:`RATE_BINS` intervals of the grid: the slope of
  the mean); both y axes start at zero (less a thin margin, so a line at 0 shows). The first
  row is all tracked transitions together, when there are several.
- ``reward.png``: the cumulative reward (mean, 5-95 % band) and the reward rate (per unit of
  time, per grid interval).

Policies are told apart by colour *and* line style; bands are light and their edges drawn, and
every mean is drawn above every band, so overlapping policies stay visible. One legend, above
the panels.

Groupings (:func:`group_transitions`, ``gspnr simulate --group-by``): ``pattern`` (the default
for nets composed from a mission: the transition's name with its place's template values
replaced by their placeholders, ``FinishedInspect_<node>_<battery>``), ``template`` (the
mission template of its places), ``node`` (the map node it happens at; moves between two nodes
go under ``between nodes``), ``transition`` (one row each), or a glob naming one group
(``FinishedInspect_P1_*``, or ``NAME=GLOB`` to name it).
"""

from __future__ import annotations

import fnmatch
import io
import re
from typing import Any, Callable, Sequence

import numpy as np

from gspnr_cli.errors import ParameterError, ParameterText, literal
from gspnr_cli.model.patterns import GROUPINGS, map_nodes, transition_key

__all__ = ["GROUPINGS", "ALL_TRACKED", "group_transitions", "panel_data", "firings_figure", "reward_figure",
           "plot_bytes", "MAX_ROWS"]

ALL_TRACKED = "all tracked"
MAX_ROWS = 8
RATE_BINS = 25       # intervals of the rate panels (whole grid steps)
HEAD_IN = 0.55       # inches above the panels: title and legend
ROW_IN = 2.3
BAND = (0.05, 0.95)
STYLES = ("-", "--", ":", "-.")


# --- groups of transitions ---------------------------------------------------------------------

def group_transitions(net, tracked: Sequence[int], group_by: Sequence[str]) -> list[tuple[str, list[int]]]:
    """The rows of ``firings.png``: ``(title, transition indices)``, in order of first appearance.

    ``group_by``: any of :data:`GROUPINGS` (applied to the ``tracked`` transitions) and globs
    (``GLOB`` or ``NAME=GLOB``, matched against all the net's transitions; a glob that matches
    nothing is an error). Empty: ``pattern`` for a net composed from a mission (its places know
    their templates), else ``transition``.
    """
    if not group_by:
        has_origins = bool(((net.provenance or {}).get("origins") or {}).get("places"))
        group_by = ["pattern" if has_origins else "transition"]
    nodes = frozenset(map_nodes(net))
    out: dict[str, list[int]] = {}
    for g in group_by:
        if g in GROUPINGS:
            for t in tracked:
                out.setdefault(transition_key(net, int(t), g, nodes), []).append(int(t))
            continue
        title, _, pat = g.partition("=") if "=" in g else (g, "", g)
        rx = re.compile(fnmatch.translate(pat))
        hits = [i for i, n in enumerate(net.transitions) if rx.match(n)]
        if not hits:
            raise ParameterError("{} " + literal(f"{g}: matches no transition of the net (use "
                                                 f"{', '.join(GROUPINGS)}, a glob or NAME=GLOB)"), "group_by")
        out.setdefault(title, []).extend(h for h in hits if h not in out.get(title, []))
    return list(out.items())


# --- what is drawn -----------------------------------------------------------------------------

def panel_data(times: np.ndarray, values: np.ndarray, bins: int = RATE_BINS) -> dict[str, np.ndarray]:
    """What a row of the plots draws from ``values`` (runs x grid points, cumulative): ``mean``,
    ``lo`` / ``hi`` (the 5 % and 95 % quantiles across runs, within the values' own range),
    ``rate_t`` (the edges of at most ``bins`` intervals of whole grid steps, for a step line)
    and ``rate`` (the mean's increase over each interval divided by its length)."""
    v = np.asarray(values, dtype=np.float64)
    mean = v.mean(axis=0)
    lo, hi = np.quantile(v, BAND, axis=0)
    step = max(1, -(-(len(times) - 1) // bins))
    idx = np.unique(np.r_[np.arange(0, len(times), step), len(times) - 1])
    edges = times[idx]
    dt = np.diff(edges)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(dt > 0, np.diff(mean[idx]) / np.where(dt > 0, dt, 1.0), 0.0)
    return {"mean": mean, "lo": lo, "hi": hi, "rate_t": edges, "rate": rate}


def _tex_safe(text: Any) -> str:
    return str(text).replace("$", r"\$")


def _colours(n: int) -> list:
    import matplotlib

    return list(matplotlib.colormaps["tab10"].colors)[:max(n, 1)] if n <= 10 else \
        [matplotlib.colormaps["tab20"](i % 20) for i in range(n)]


def _draw_pair(ax_cum, ax_rate, times: np.ndarray, by_policy: dict[str, np.ndarray], ylabel: str,
               rate_label: str) -> None:
    labels = list(by_policy)
    colours = _colours(len(labels))
    data = {lab: panel_data(times, v) for lab, v in by_policy.items()}
    for k, lab in enumerate(labels):  # every band first, then every mean: none hides another's mean
        d, c = data[lab], colours[k % len(colours)]
        ax_cum.fill_between(times, d["lo"], d["hi"], color=c, alpha=0.12, linewidth=0)
        for edge in (d["lo"], d["hi"]):
            ax_cum.plot(times, edge, color=c, linewidth=0.5, alpha=0.6, linestyle=STYLES[k % len(STYLES)])
    for k, lab in enumerate(labels):
        d, c, ls = data[lab], colours[k % len(colours)], STYLES[k % len(STYLES)]
        ax_cum.plot(times, d["mean"], color=c, linestyle=ls, linewidth=1.8, label=_tex_safe(lab))
        if len(d["rate"]):
            ax_rate.stairs(d["rate"], d["rate_t"], color=c, linestyle=ls, linewidth=1.4, baseline=None)
    ax_cum.set_ylabel(ylabel, fontsize=8)
    ax_rate.set_ylabel(rate_label, fontsize=8)
    for ax in (ax_cum, ax_rate):
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25)
        ax.set_xlim(times[0], times[-1])


ZERO_MARGIN = 0.03   # of the y range, below zero: a policy's line at 0 stays visible above the axis


def _from_zero(ax) -> None:
    """Start the y axis at 0 (a quantity that is never negative, less a thin margin so that a
    line at 0 is not hidden by the axis), keeping its top."""
    top = ax.get_ylim()[1]
    top = top if top > 0 else 1.0
    ax.set_ylim(-ZERO_MARGIN * top, top)


def _figure(rows: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, HEAD_IN + ROW_IN * rows), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 2, squeeze=False)
    return fig, axes


def _legend_and_title(fig, axes, title: str, rows: int) -> None:
    height = HEAD_IN + ROW_IN * rows
    lines = title.count("\n") + 1
    handles, labels = axes[0][0].get_legend_handles_labels()
    # the panels first, in the space below the head (tight_layout would reserve the title's
    # height a second time if it were already there), then the title and the one legend
    fig.tight_layout(rect=(0, 0, 1, 1.0 - (0.5 + 0.18 * (lines - 1)) / height), h_pad=1.2)
    fig.suptitle(title, fontsize=10, y=1.0 - 0.06 / height, va="top")
    fig.legend(handles, labels, loc="upper center", ncol=min(5, max(1, len(labels))), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 1.0 - (0.1 + 0.18 * lines) / height))


def firings_figure(times: np.ndarray, rows: list[tuple[str, dict[str, np.ndarray]]], total: int | None = None,
                   wording: Callable[[str], str] = str):
    """``rows``: ``(title, {policy label: cumulative firings, runs x grid})``; ``total``: how many
    rows there were before the first :data:`MAX_ROWS` were kept (said in the title, with the
    parameter that chooses them, ``group_by``: ``wording`` writes it, as the command line's
    ``--group-by`` with :func:`gspnr_cli.errors.options_text`)."""
    shown = rows[:MAX_ROWS]
    fig, axes = _figure(len(shown))
    for (title, by_policy), (ax_c, ax_r) in zip(shown, axes):
        _draw_pair(ax_c, ax_r, times, by_policy, "firings", "firings / time")
        for ax in (ax_c, ax_r):  # counts and their rates are never negative: axes from zero
            _from_zero(ax)
        ax_c.set_title(_tex_safe(f"{title}: cumulative"), fontsize=9)
        ax_r.set_title(_tex_safe(f"{title}: rate"), fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time", fontsize=8)
    head = "firings per task: mean over runs, band: 90 % of runs (5-95 %); rate: per unit of time"
    n = total if total is not None else len(rows)
    if n > len(shown):
        head += wording(ParameterText(literal(f"\nfirst {len(shown)} of {n} rows (") + "{} to choose)", "group_by"))
    _legend_and_title(fig, axes, head, len(shown))
    return fig


def reward_figure(times: np.ndarray, by_policy: dict[str, np.ndarray]):
    """Cumulative reward and reward rate, per policy (``runs x grid`` each)."""
    fig, axes = _figure(1)
    ax_c, ax_r = axes[0]
    _draw_pair(ax_c, ax_r, times, by_policy, "cumulative reward", "reward / time")
    ax_c.set_title("cumulative reward", fontsize=9)
    ax_r.set_title("reward rate", fontsize=9)
    for ax in axes[0]:
        ax.set_xlabel("time", fontsize=8)
    _legend_and_title(fig, axes, "reward: mean over runs, band: 90 % of runs (5-95 %)", 1)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def plot_bytes(times: np.ndarray, rows: list[tuple[str, dict[str, np.ndarray]]],
               reward: dict[str, np.ndarray], wording: Callable[[str], str] = str) -> dict[str, bytes]:
    """``firings.png`` (when there are rows; ``wording``: see :func:`firings_figure`) and ``reward.png``."""
    out: dict[str, bytes] = {}
    if rows:
        out["firings.png"] = _png(firings_figure(times, rows, wording=wording))
    out["reward.png"] = _png(reward_figure(times, reward))
    return out
