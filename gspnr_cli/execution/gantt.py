"""The Gantt chart of a run log (``gantt.png`` of ``gspnr report``): who did what, where, when.

:func:`gantt_layout` computes what is drawn (pure data, what the tests check);
:func:`gantt_png` draws it with matplotlib (Agg, no timestamps: the same log and window give
the same bytes).

What the chart shows, one row per robot, within a time window:

- a bar per goal from its ``sent`` to its end, coloured by activity (the execution config's
  pattern, e.g. ``Inspecting_<node>_<battery>``, named in the legend) and labelled, where it
  fits, with the concrete values of its place (``P1 High`` for ``Inspecting_P1_High``,
  ``Center→P1`` for a move ``<from>``/``<to>``): which panel, which edge;
- a retry (a goal of ``attempt`` 2 or more) is labelled ``↻2`` and marked by a black triangle at
  its start (``↻2`` beside the triangle when the bar is too short for its label, unless the
  previous number there leaves no room); a failed goal ends in a red x; an open goal (no end
  in the log) is hatched;
- between goals, a thin bar: *waiting for a partner* (hatched) from the moment the robot
  entered the place it leaves by a cooperative firing (one ``fired`` event moving it together
  with other robots) to that firing; otherwise *idle* (grey; a timer place, such as a resting
  robot's, is idle too);
- each ``resume`` event (a new executor continued the log) is a dashed vertical line.

The window (``window``; the command line's ``--from`` / ``--to``): by default the whole run
when its busiest robot has at most :data:`MAX_GOALS_SHOWN` goals, else the run's first span
holding about that many of them (rounded down to 1, 2 or 5 times a power of ten); the title says
which part is shown (and, for a first part, that ``window`` chooses another: ``wording`` writes
it as the command line's ``--from/--to`` with :func:`gspnr_cli.errors.options_text`). The x-axis
has a margin on both sides, so marks at the window's edges are drawn whole.
"""

from __future__ import annotations

import bisect
import io
import math
import re
from typing import Any, Callable, Optional

from gspnr_cli.errors import ParameterError, ParameterText, Spelled
from gspnr_cli.execution.report import FAILED, gantt_rows, policy_text, summarize

__all__ = ["gantt_layout", "gantt_png", "gantt_figure", "default_window", "place_text", "MAX_GOALS_SHOWN"]

MAX_GOALS_SHOWN = 25     # goals of the busiest robot in the default window
MAX_LEGEND = 20          # activities named in the legend
IDLE, WAIT = "idle", "waiting for a partner"
IDLE_COLOUR, WAIT_COLOUR = "#d9d9d9", "#b35806"
MARGIN = 0.01            # of the window, on each side of the x-axis
WIDTH_IN, DPI = 14.0, 100
CHAR_PX = 6.2            # width of a label character at font size 7 (DejaVu Sans), for "does it fit"
_PLACEHOLDER = re.compile(r"<([A-Za-z_][A-Za-z0-9_]*)>")


def place_text(activity: str, place: Optional[str]) -> str:
    """The concrete values a place gives its activity's pattern: ``P1 High`` for place
    ``Inspecting_P1_High`` of ``Inspecting_<node>_<battery>``, ``Center→P1`` for ``<from>`` and
    ``<to>``; the place's name when it does not match the pattern; "" when the activity is the
    place itself (no pattern) or no place is known."""
    if not place or place == activity:
        return ""
    names = _PLACEHOLDER.findall(activity)
    if not names:
        return place
    parts = _PLACEHOLDER.split(activity)  # literal, name, literal, name, ...
    rx = "".join(re.escape(p) if i % 2 == 0 else "(.+?)" for i, p in enumerate(parts))
    m = re.fullmatch(rx, place)
    if m is None:
        return place
    values = dict(zip(names, m.groups()))
    out = []
    if "from" in values and "to" in values:
        out.append(f"{values.pop('from')}→{values.pop('to')}")
    out += [v for k, v in values.items() if k not in ("from", "to")]
    return " ".join(out)


def _nice_floor(x: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``x`` (> 0)."""
    p = 10.0 ** math.floor(math.log10(x))
    return max(m * p for m in (1.0, 2.0, 5.0) if m * p <= x * (1 + 1e-12))


def default_window(rows: list[dict[str, Any]], t0: float, t1: float) -> tuple[float, float]:
    """The whole run ``[t0, t1]``, or its first span holding about :data:`MAX_GOALS_SHOWN`
    goals of the busiest robot (see the module's docstring)."""
    counts: dict[Any, int] = {}
    for r in rows:
        counts[r["robot"]] = counts.get(r["robot"], 0) + 1
    busiest = max(counts.values(), default=0)
    if busiest <= MAX_GOALS_SHOWN or t1 <= t0:
        return t0, t1
    return t0, t0 + _nice_floor((t1 - t0) * MAX_GOALS_SHOWN / busiest)


def _subtract(lo: float, hi: float, cuts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``[lo, hi]`` minus the union of ``cuts``, as sorted intervals."""
    out, cur = [], lo
    for a, b in sorted(cuts):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b > a]


def _waits(events: list[dict[str, Any]]) -> dict[str, list[tuple[float, float]]]:
    """Per robot, the intervals it spent in a place it then left by a cooperative firing."""
    since: dict[str, float] = {}
    t_start = float(events[0].get("time", 0.0))
    for r in events[0].get("robots") or []:
        if isinstance(r, dict) and isinstance(r.get("id"), str):
            since[r["id"]] = t_start
    out: dict[str, list[tuple[float, float]]] = {}
    for ev in events:
        if ev.get("event") != "fired":
            continue
        moves = [m for m in ev.get("robots") or [] if isinstance(m, dict) and isinstance(m.get("robot"), str)]
        t = float(ev["time"])
        if len({m["robot"] for m in moves}) >= 2:
            for m in moves:
                a = since.get(m["robot"], t_start)
                if t > a:
                    out.setdefault(m["robot"], []).append((a, t))
        for m in moves:
            since[m["robot"]] = t
    return out


def gantt_layout(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None,
                 window: tuple[Optional[float], Optional[float]] = (None, None)) -> dict[str, Any]:
    """What :func:`gantt_png` draws, as data.

    Returns a dict: ``robots`` (row order, top to bottom), ``run`` (first and last event's
    time), ``window`` (the time span drawn), ``shortened`` (the default window is not the whole
    run), ``bars`` (those overlapping the window, each ``{robot, kind: goal|idle|wait, start,
    end, activity, place, text, outcome, failed, attempt}``; idle and wait bars have no
    activity), ``resumes`` (times of ``resume`` events in the window), ``activities`` (the
    activities of the goals drawn, sorted: the legend's colours).

    ``window``: ``(from, to)``, either None for its default; a window that does not overlap
    the run, or ends before it starts, is a :class:`GspnrError`.
    """
    s = summary if summary is not None else summarize(events)
    rows = gantt_rows(events)
    t0, t1 = float(s["start_time"]), float(s["end_time"])
    lo, hi = window
    if lo is not None and hi is not None and hi <= lo:
        raise ParameterError("{} " + f"{hi:g} must be after " + "{} " + f"{lo:g}", "to", "from")
    if lo is None and hi is None:
        lo, hi = default_window(rows, t0, t1)
        shortened = (lo, hi) != (t0, t1)
    else:
        if lo is not None and lo >= t1 > t0:
            raise ParameterError("{} " + f"{lo:g} is not before the run's end (model time {t0:g} to {t1:g})", "from")
        if hi is not None and hi <= t0 < t1:
            raise ParameterError("{} " + f"{hi:g} is not after the run's start (model time {t0:g} to {t1:g})", "to")
        if lo is None:
            lo = t0
        if hi is None:
            span = default_window(rows, t0, t1)
            hi = min(t1, lo + (span[1] - span[0])) if t1 > lo else lo + 1.0
        shortened = False
    robots = list(s["robots"])
    for r in rows:
        if (r["robot"] or "?") not in robots:
            robots.append(r["robot"] or "?")
    bars: list[dict[str, Any]] = []
    busy: dict[str, list[tuple[float, float]]] = {}
    for r in rows:
        rid = r["robot"] or "?"
        busy.setdefault(rid, []).append((r["start"], r["end"]))
        text = place_text(r["activity"], r.get("place"))
        if (r.get("attempt") or 1) > 1:
            text = f"↻{r['attempt']} {text}".rstrip()
        bars.append({"robot": rid, "kind": "goal", "start": r["start"], "end": r["end"], "activity": r["activity"],
                     "place": r.get("place"), "text": text, "outcome": r["outcome"], "failed": r["failed"],
                     "attempt": r.get("attempt") or 1})
    waits = _waits(events)
    for rid in robots:
        mine = sorted(waits.get(rid, []))
        starts = [x for x, _ in mine]
        for a, b in _subtract(t0, t1, busy.get(rid, [])):
            k = max(0, bisect.bisect_right(starts, a) - 1)  # waits do not overlap: scan from the last before a
            w = []
            while k < len(mine) and mine[k][0] < b:
                x, y = mine[k]
                if y > a:
                    w.append((max(a, x), min(b, y)))
                k += 1
            for x, y in w:
                bars.append(_gap(rid, WAIT, x, y))
            for x, y in _subtract(a, b, w):
                bars.append(_gap(rid, IDLE, x, y))
    eps = 1e-12 * max(1.0, abs(hi))
    shown = [b for b in bars if b["end"] >= lo - eps and b["start"] <= hi + eps
             and (b["end"] > b["start"] or b["kind"] == "goal")]
    shown.sort(key=lambda b: (robots.index(b["robot"]), b["start"], b["kind"] != "goal"))
    resumes = [float(ev["time"]) for ev in events if ev.get("event") == "resume" and lo <= float(ev["time"]) <= hi]
    return {"robots": robots, "run": (t0, t1), "window": (float(lo), float(hi)), "shortened": shortened,
            "bars": shown, "resumes": resumes,
            "activities": sorted({b["activity"] for b in shown if b["kind"] == "goal"})}


def _gap(rid: str, kind: str, a: float, b: float) -> dict[str, Any]:
    return {"robot": rid, "kind": "wait" if kind == WAIT else "idle", "start": a, "end": b, "activity": None,
            "place": None, "text": "", "outcome": None, "failed": False, "attempt": None}


def _tex_safe(text: Any) -> str:
    """Text matplotlib shows as written (a '$' would start mathtext)."""
    return str(text).replace("$", r"\$")


#: The parameter that chooses the part of a run drawn (the command line: its two options).
_WINDOW = Spelled("window", "--from/--to")


def _title(s: dict[str, Any], lay: dict[str, Any], wording: Callable[[str], str] = str) -> str:
    """The chart's title: the run, how it ended, the span drawn (``wording`` writes the
    :class:`~gspnr_cli.errors.ParameterText` that says how to choose another)."""
    end = f"end: {s['end_reason']}" if s["complete"] else "incomplete log"
    (t0, t1), (lo, hi) = lay["run"], lay["window"]
    part = f"model time {lo:g} to {hi:g} of {t0:g} to {t1:g}" if (lo, hi) != (t0, t1) else \
        f"model time {t0:g} to {t1:g}"
    if lay["shortened"]:
        part += wording(ParameterText(" (first part: see {})", _WINDOW))
    return f"{s.get('net_name') or 'run'}: {policy_text(s.get('policy'))} on {s.get('backend') or '?'}, {end}\n{part}"


def gantt_png(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None,
              window: tuple[Optional[float], Optional[float]] = (None, None),
              wording: Callable[[str], str] = str) -> bytes:
    """The chart :func:`gantt_layout` describes, as PNG bytes (``wording``: see
    :func:`gantt_figure`)."""
    fig = gantt_figure(events, summary, window, wording)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", metadata={"Software": None})
    return buf.getvalue()


def gantt_figure(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None,
                 window: tuple[Optional[float], Optional[float]] = (None, None),
                 wording: Callable[[str], str] = str):
    """The chart as a matplotlib ``Figure`` (Agg canvas, one axes). ``wording`` writes the
    title's note on a first part: ``str`` names the parameter ``window``,
    :func:`gspnr_cli.errors.options_text` the command line's ``--from/--to``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    import matplotlib

    s = summary if summary is not None else summarize(events)
    lay = gantt_layout(events, s, window)
    robots, labels = lay["robots"], lay["activities"]
    y_of = {rid: i for i, rid in enumerate(robots)}
    palette = list(matplotlib.colormaps["tab10" if len(labels) <= 10 else "tab20"].colors)
    color = {a: palette[i % len(palette)] for i, a in enumerate(labels)}
    lo, hi = lay["window"]
    span = hi - lo if hi > lo else 1.0

    fig = Figure(figsize=(WIDTH_IN, min(40.0, 1.9 + 0.55 * max(1, len(robots)))), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    px_per_unit = 0.78 * WIDTH_IN * DPI / span   # about: the axes take ~78 % of the width
    failed_x, failed_y, retry_x, retry_y = [], [], [], []
    retry_text_end: dict[int, float] = {}  # per row, where the last retry number beside a mark ends
    kinds = set()
    segments: dict[tuple, list[tuple[float, float]]] = {}  # one broken_barh per robot and look
    for b in lay["bars"]:
        y = y_of[b["robot"]]
        kinds.add(b["kind"])
        if b["kind"] != "goal":
            segments.setdefault((y, b["kind"], None, False), []).append((b["start"], b["end"] - b["start"]))
            continue
        open_ = b["outcome"] == "open"
        kinds.add("open" if open_ else "goal")
        segments.setdefault((y, "goal", b["activity"], open_), []).append((b["start"], b["end"] - b["start"]))
        a, z = max(b["start"], lo), min(b["end"], hi)
        labelled = bool(b["text"]) and (z - a) * px_per_unit >= CHAR_PX * len(b["text"]) + 4
        if labelled:
            ax.text((a + z) / 2, y, _tex_safe(b["text"]), ha="center", va="center", fontsize=7, clip_on=True)
        if b["failed"]:
            failed_x.append(b["end"]); failed_y.append(y)
        if b["attempt"] > 1:
            retry_x.append(b["start"]); retry_y.append(y - 0.3)
            mark = f" ↻{b['attempt']}"
            free = b["start"] - retry_text_end.get(y, -math.inf)
            if not labelled and lo <= b["start"] <= hi and free >= 0:
                # the bar is too short for "↻k ...": k beside the mark, where the last one leaves room
                ax.text(b["start"], y - 0.34, mark, ha="left", va="bottom", fontsize=6, zorder=7, clip_on=True)
                retry_text_end[y] = b["start"] + (CHAR_PX * len(mark) + 2) / px_per_unit
    for (y, kind, activity, open_), segs in segments.items():
        if kind == "idle":
            ax.broken_barh(segs, (y - 0.09, 0.18), facecolors=IDLE_COLOUR, linewidth=0)
        elif kind == "wait":
            ax.broken_barh(segs, (y - 0.15, 0.3), facecolors="white", edgecolors=WAIT_COLOUR, hatch="////",
                           linewidth=0.6)
        else:
            ax.broken_barh(segs, (y - 0.3, 0.6), facecolors=color[activity], edgecolors="black", linewidth=0.4,
                           alpha=0.55 if open_ else 1.0, hatch="//" if open_ else None)
    if retry_x:
        ax.plot(retry_x, retry_y, linestyle="none", marker="v", color="black", markersize=6, zorder=5)
    if failed_x:
        ax.plot(failed_x, failed_y, linestyle="none", marker="x", color="red", markersize=9,
                markeredgewidth=2, zorder=6)
    for t in lay["resumes"]:
        ax.axvline(t, color="#6a3d9a", linestyle="--", linewidth=1.4, zorder=4)
        ax.text(t, -0.47, " resumed", color="#6a3d9a", fontsize=7, va="top", ha="left", zorder=7,
                bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.5, "alpha": 0.8})
    ax.set_yticks(range(len(robots)), [_tex_safe(r) for r in robots], fontsize=8)
    ax.set_ylim(len(robots) - 0.5 if robots else 0.5, -0.5)
    ax.set_xlim(lo - MARGIN * span, hi + MARGIN * span)
    ax.set_xlabel("model time")
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(_tex_safe(_title(s, lay, wording)), fontsize=10)
    handles = [Patch(facecolor=color[a], edgecolor="black", linewidth=0.4, label=_tex_safe(a))
               for a in labels[:MAX_LEGEND]]
    if len(labels) > MAX_LEGEND:
        handles.append(Patch(facecolor="white", edgecolor="none", label=f"(+{len(labels) - MAX_LEGEND} more)"))
    if "wait" in kinds:
        handles.append(Patch(facecolor="white", edgecolor=WAIT_COLOUR, hatch="////", linewidth=0.6,
                             label="waiting for a partner (then a cooperative action)"))
    if "idle" in kinds:
        handles.append(Patch(facecolor=IDLE_COLOUR, edgecolor="none", label="idle (no goal)"))
    if retry_x:
        handles.append(Line2D([], [], linestyle="none", marker="v", color="black", markersize=6,
                              label="retry (↻k: attempt k)"))
    if failed_x:
        handles.append(Line2D([], [], linestyle="none", marker="x", color="red", markersize=8, markeredgewidth=2,
                              label="failed (" + "/".join(FAILED) + ": not those the executor cancelled)"))
    if "open" in kinds:
        handles.append(Patch(facecolor="lightgrey", edgecolor="black", hatch="//", linewidth=0.4,
                             label="open (no end in the log)"))
    if lay["resumes"]:
        handles.append(Line2D([], [], color="#6a3d9a", linestyle="--", label="resumed (a new executor)"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    if not any(b["kind"] == "goal" for b in lay["bars"]):
        ax.text(0.5, 0.5, "no goals in this window", transform=ax.transAxes, ha="center", va="center")
    return fig
