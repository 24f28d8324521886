"""The plots of ``gspnr sweep``: every metric against every varied parameter, with CIs.

:func:`sweep_series` computes what is drawn (pure data, what the tests check);
:func:`sweep_plots` draws one PNG per varied parameter (``vs_<parameter>.png`` beside
``results.csv``; matplotlib, Agg, no timestamps: the same results give the same bytes).

- A panel per measure of a stage (``solve.value``, ``evaluate.value``, ``simulate.reward_rate``,
  ...): one series per policy label (a colour), and per combination of the other parameters'
  values (a line style, named in the legend), over the parameter's values (a numeric axis when
  they are all numbers, else the values in study order).
- ``simulate.value`` is titled "total reward per run" (the mean total reward of a run over the
  horizon, not the objective's value that ``solve`` and ``evaluate`` give).
- ``simulate`` metrics carry their 95 % confidence interval across runs (the cell's
  ``summary.json``: Student t), drawn as error bars; ``solve`` and ``evaluate`` values are
  exact (no bar).
- Cells that failed, or a metric a cell lacks (e.g. ``reward_rate`` of a discounted
  evaluation), leave a gap.
"""

from __future__ import annotations

import io
import re
from typing import Any, Optional

__all__ = ["sweep_series", "sweep_plots", "plot_name", "metric_ci", "MAX_STYLES"]

STYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
MAX_STYLES = 8   # series of other parameters' values drawn per policy (the rest: noted in the title)
SOLVED = "solved"  # the label of solve.value: the solved policy's optimal value
MEASURES = {"value": "value", "reward_rate": "reward per unit of time", "throughput": "tracked firings per unit of time"}
SIMULATE_MEASURES = {**MEASURES, "value": "total reward per run"}  # a run's reward, not the objective's value


def plot_name(key: str) -> str:
    """The file of parameter ``key``'s plot: ``vs_robots_0_count.png`` for ``robots[0].count``."""
    return "vs_" + (re.sub(r"[^A-Za-z0-9_-]+", "_", key).strip("_") or "parameter") + ".png"


def metric_ci(summary: dict[str, Any], metric: str) -> Optional[tuple[float, float]]:
    """The 95 % CI of a ``simulate.LABEL.MEASURE`` metric from its cell's summary (None for
    exact metrics, or when the summary lacks it)."""
    stage, _, rest = metric.partition(".")
    label, _, measure = rest.rpartition(".")
    if stage != "simulate":
        return None
    s = (summary.get("simulate") or {}).get(label) or {}
    path = {"value": ("reward", "total"), "reward_rate": ("reward", "per_time"),
            "throughput": ("tracked", "per_time")}.get(measure)
    node: Any = s
    for k in path or ():
        node = node.get(k) if isinstance(node, dict) else None
    ci = node.get("ci95") if isinstance(node, dict) else None
    if not ci or ci[0] is None or ci[1] is None:
        return None
    return float(ci[0]), float(ci[1])


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def sweep_series(params: list[str], metrics: list[str], cells: list[dict[str, Any]]) -> dict[str, Any]:
    """Per varied parameter (with two values or more), its panels.

    ``cells``: ``{params: {key: value}, status, metrics: {metric: value}, summary}`` (``summary``:
    the cell's summary.json, for CIs). Returns ``{param: {"numeric": bool, "values": [...],
    "panels": {"STAGE.MEASURE": [{"label", "others" (the other parameters' values, as text),
    "x", "y", "lo", "hi"}]}}}``, each series' points in the parameter's order, ``lo``/``hi``
    None for exact metrics.
    """
    out: dict[str, Any] = {}
    for key in params:
        values = list(dict.fromkeys(c["params"][key] for c in cells))
        if len(values) < 2:
            continue
        numeric = all(_is_number(v) for v in values)
        order = sorted(values) if numeric else values
        others = [k for k in params if k != key]
        panels: dict[str, list[dict[str, Any]]] = {}
        for metric in metrics:
            stage, _, rest = metric.partition(".")
            label, _, measure = rest.rpartition(".")
            panel = f"{stage}.{measure or rest}"
            groups: dict[str, dict[Any, tuple]] = {}
            for c in cells:
                v = (c.get("metrics") or {}).get(metric)
                if c.get("status") != "ok" or not _is_number(v):
                    continue
                tag = ", ".join(f"{k}={c['params'][k]}" for k in others)
                ci = metric_ci(c.get("summary") or {}, metric)
                groups.setdefault(tag, {})[c["params"][key]] = (float(v), ci)
            for tag, pts in groups.items():
                xs = [x for x in order if x in pts]
                panels.setdefault(panel, []).append({
                    "label": label or SOLVED, "others": tag, "x": xs, "y": [pts[x][0] for x in xs],
                    "lo": [pts[x][1][0] if pts[x][1] else None for x in xs],
                    "hi": [pts[x][1][1] if pts[x][1] else None for x in xs]})
        out[key] = {"numeric": numeric, "values": order, "panels": panels}
    return out


def _figure(key: str, entry: dict[str, Any], study: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    import matplotlib

    panels = entry["panels"]
    n = max(1, len(panels))
    cols = min(3, n)
    rows = -(-n // cols)
    fig = Figure(figsize=(4.6 * cols, 0.9 + 3.1 * rows), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    labels = list(dict.fromkeys(s["label"] for ss in panels.values() for s in ss))
    tags = list(dict.fromkeys(s["others"] for ss in panels.values() for s in ss))
    colours = list(matplotlib.colormaps["tab10"].colors)
    pos = {v: i for i, v in enumerate(entry["values"])}
    dropped = max(0, len(tags) - MAX_STYLES)
    for ax, (panel, series) in zip(axes.flat, panels.items()):
        for s in series:
            ti = tags.index(s["others"])
            if ti >= MAX_STYLES:
                continue
            li = labels.index(s["label"])
            xs = s["x"] if entry["numeric"] else [pos[x] for x in s["x"]]
            # categories: series side by side, so their error bars do not overlap
            if not entry["numeric"]:
                xs = [x + 0.06 * (ti - (min(len(tags), MAX_STYLES) - 1) / 2) for x in xs]
            name = s["label"] + (f" ({s['others']})" if s["others"] else "")
            ax.plot(xs, s["y"], color=colours[li % len(colours)], linestyle=STYLES[ti % len(STYLES)],
                    marker=MARKERS[ti % len(MARKERS)], markersize=5, linewidth=1.4, label=name)
            lo, hi = s["lo"], s["hi"]
            bars = [(x, y, y - a, b - y) for x, y, a, b in zip(xs, s["y"], lo, hi) if a is not None]
            if bars:
                bx, by, blo, bhi = zip(*bars)
                ax.errorbar(bx, by, yerr=[blo, bhi], fmt="none", ecolor=colours[li % len(colours)], capsize=3,
                            linewidth=1.0)
        stage, _, measure = panel.partition(".")
        exact = "95 % CI across runs" if stage == "simulate" else "exact"
        words = (SIMULATE_MEASURES if stage == "simulate" else MEASURES).get(measure, measure)
        ax.set_title(f"{stage}: {words} ({exact})", fontsize=9)
        ax.set_xlabel(key.replace("$", r"\$"), fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25)
        if not entry["numeric"]:
            ax.set_xticks(range(len(entry["values"])), [str(v) for v in entry["values"]])
        elif len(entry["values"]) <= 12:  # the values studied, as written (no 1.25 robots)
            ax.set_xticks(entry["values"], [f"{v:g}" for v in entry["values"]])
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    handles: dict[str, Any] = {}
    for ax in axes.flat:  # one legend for every panel: a series has one look everywhere
        for h, name in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(name, h)
    title = f"sweep {study}: metrics against {key}"
    if dropped:
        title += f" (first {MAX_STYLES} of {len(tags)} combinations of the other parameters)"
    fig.suptitle(title.replace("$", r"\$"), fontsize=10)
    width = 4.6 * cols
    legend_in = 0.25 + 0.065 * max((len(n) for n in handles), default=0)
    fig.set_size_inches(width + legend_in, fig.get_size_inches()[1])
    fig.legend(list(handles.values()), [n.replace("$", r"\$") for n in handles], loc="upper right",
               fontsize=7, frameon=False, bbox_to_anchor=(1.0, 0.95))
    fig.tight_layout(rect=(0, 0, width / (width + legend_in), 0.97))
    return fig


def sweep_plots(study: str, params: list[str], metrics: list[str], cells: list[dict[str, Any]]) -> dict[str, bytes]:
    """``{vs_<parameter>.png: bytes}`` for every parameter with two values or more and some
    metric to draw (see :func:`sweep_series` for ``cells``)."""
    out = {}
    for key, entry in sweep_series(params, metrics, cells).items():
        if not entry["panels"]:
            continue
        buf = io.BytesIO()
        _figure(key, entry, study).savefig(buf, format="png", dpi=100, metadata={"Software": None})
        out[plot_name(key)] = buf.getvalue()
    return out
