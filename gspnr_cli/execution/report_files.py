"""The files of ``gspnr report``, rendered in memory from a run log's events.

- ``summary.json``: :func:`gspnr_cli.execution.report.summarize` plus the log's read warnings
  (``warnings``); sorted keys, indent 2, strict JSON, floats rounded to 9 significant digits.
- ``table.md``: the same as readable Markdown tables (run, goals by outcome, robots,
  activities: measured vs model mean).
- ``gantt.png``: one row per robot, a bar per goal from ``sent`` to its end coloured by
  activity, failed goals marked with a red x at their end, open goals hatched (matplotlib,
  Agg, no timestamps: the same log gives the same bytes).
- ``durations.yaml``: a ``kind: durations`` file (:mod:`gspnr_cli.simulation.durations_file`) giving each
  timed transition with succeeded goals an ``empirical`` distribution of its measured
  durations, so ``gspnr simulate NET --durations durations.yaml`` replays the delays the
  robots showed; a comment header compares measured and model means.

:func:`report_files` returns them all (name -> bytes); writing them is
:func:`gspnr_cli.simulation.output.write_outputs` with ``owned=REPORT_FILES``.
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass
from typing import Any, Optional

import yaml

from gspnr_cli.execution.report import FAILED, TERMINAL, gantt_rows, measured_durations, model_means, summarize
from gspnr_cli.simulation.output import jsonable

__all__ = ["REPORT_FILES", "Report", "report", "report_summary", "report_files", "summary_bytes", "table_markdown", "gantt_png",
           "durations_yaml"]

REPORT_FILES = ("summary.json", "table.md", "gantt.png", "durations.yaml")
SUMMARY_DIGITS = 9      # significant digits of the floats in summary.json
DURATION_DIGITS = 12    # of the measured values in durations.yaml (removes float noise only)
MAX_LEGEND = 20         # activities named in the Gantt chart's legend
MAX_LISTED = 3          # transitions named per activity in table.md


def report_summary(events: list[dict[str, Any]], warnings: list[str]) -> dict[str, Any]:
    """:func:`summarize` with the read warnings (e.g. a torn last line) under ``warnings``."""
    s = summarize(events)
    s["warnings"] = list(warnings)
    return s


def report_files(events: list[dict[str, Any]], warnings: list[str],
                 summary: Optional[dict[str, Any]] = None) -> dict[str, bytes]:
    """``summary.json``, ``table.md``, ``gantt.png`` and ``durations.yaml`` of a run log
    (``summary``: a :func:`report_summary` of the same events, to not compute it twice)."""
    if summary is None:
        summary = report_summary(events, warnings)
    return {
        "summary.json": summary_bytes(summary),
        "table.md": table_markdown(summary).encode("utf-8"),
        "gantt.png": gantt_png(events, summary),
        "durations.yaml": durations_yaml(events, summary),
    }


@dataclass
class Report:
    """What a run log says: ``summary`` (``summary.json``'s content), the log's read
    ``warnings``, and, when asked for, the report's ``files`` rendered in memory."""

    summary: dict[str, Any]
    warnings: list[str]
    files: dict[str, bytes] | None = None


def report(path: str, files: bool = False) -> Report:
    """Read the run log at ``path`` (``gspnr execute --log``) and summarize it.

    Parameters
    ----------
    path : str
        A run log (JSON Lines, format ``gspnr-run/1``); a torn last line is dropped with a warning.
    files : bool
        Also render ``summary.json``, ``table.md``, ``gantt.png`` and ``durations.yaml``.

    Returns
    -------
    Report

    Raises
    ------
    GspnrError
        A file that is not a run log, or an unusable event (located by its line in ``path``).

    Example
    -------
    >>> import tempfile, os
    >>> from gspnr_cli import SessionOptions, execute, load_net
    >>> log = os.path.join(tempfile.mkdtemp(), "run.jsonl")
    >>> run = execute(load_net("models/cleaning_rooms.yaml"), "first", "execution/cleaning_rooms.yaml",
    ...               SessionOptions(backend="sim", log=log, time_scale=0, max_time=500, seed=1))
    >>> rep = report(log)
    >>> rep.summary["decisions"] == run.run.decisions, rep.summary["end_reason"]
    (True, 'max_time')
    """
    from gspnr_cli.errors import GspnrError
    from gspnr_cli.execution.runlog import read_log

    rl = read_log(path)
    try:
        summary = report_summary(rl.events, rl.warnings)
        out = report_files(rl.events, rl.warnings, summary) if files else None
    except GspnrError as e:  # an unusable event: located by line, in this file
        if e.file is None:
            raise GspnrError(e.message, path, e.line, e.col) from None
        raise
    return Report(summary, list(rl.warnings), out)


# --- summary.json -----------------------------------------------------------------------------

def _round(x: float, digits: int) -> float:
    r = float(f"{x:.{digits}g}")
    return 0.0 if r == 0 else r


def _rounded(x: Any, digits: int = SUMMARY_DIGITS) -> Any:
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v, digits) for v in x]
    if isinstance(x, float):
        return _round(x, digits)
    return x


def summary_bytes(summary: dict[str, Any]) -> bytes:
    """Strict JSON (no NaN: undefined values are null), sorted keys, indent 2, rounded floats."""
    text = json.dumps(_rounded(jsonable(summary)), indent=2, sort_keys=True, allow_nan=False)
    return (text + "\n").encode("utf-8")


# --- table.md ---------------------------------------------------------------------------------

def _num(x: Any, digits: int = 6) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        return f"{x:,}"
    return f"{_round(float(x), digits):g}" if math.isfinite(x) else str(x)


def _pct(x: Optional[float]) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _cell(text: str) -> str:
    """Plain text in a table cell: pipes escaped, line breaks as spaces."""
    return re.sub(r"\s*[\r\n]+\s*", " ", text).replace("\\", "\\\\").replace("|", "\\|")


def _code(text: Any) -> str:
    """A name as inline code (so ``<from>`` and ``*`` show as written), safe in a table cell."""
    s = re.sub(r"[\r\n]+", " ", str(text))
    ticks = max((len(m) for m in re.findall(r"`+", s)), default=0)
    fence = "`" * (ticks + 1)
    pad = " " if s.startswith("`") or s.endswith("`") else ""
    return f"{fence}{pad}{s}{pad}{fence}".replace("|", "\\|")


def _policy_text(policy: Any) -> str:
    if isinstance(policy, dict):
        name, spec = policy.get("name"), policy.get("spec")
        text = str(name or spec or "?")
        if spec and name and spec != name:
            text += f" ({spec})"
        return text
    return "?" if policy is None else str(policy)


def _end_text(s: dict[str, Any]) -> str:
    if s["complete"]:
        return str(s["end_reason"])
    return "incomplete (no end event: the executor stopped without finishing the log)"


def _table(header: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    out = ["| " + " | ".join(header) + " |",
           "|" + "|".join("---:" if i in right else "---" for i in range(len(header))) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def table_markdown(s: dict[str, Any]) -> str:
    """The summary as Markdown: run facts, goals by outcome, robots, activities."""
    name = s.get("net_name") or "run"
    lines = [f"# Run report: {_cell(str(name))}", ""]
    backend = str(s.get("backend") or "?")
    if s.get("time_scale") is not None:
        backend += f" (time scale {_num(s['time_scale'])})"
    reward = _num(s["reward"])
    if s["reward_per_time"] is not None:
        reward += f" ({_num(s['reward_per_time'])} per unit of time)"
    decisions = _num(s["decisions"]) + (f" ({s['missing_decisions']:,} in states the policy lacks)"
                                        if s["missing_decisions"] else "")
    facts = [
        ["net", f"{_code(name)} ({_code(s.get('net_id') or '?')})"],
        ["policy", _cell(_policy_text(s.get("policy")))],
        ["backend", _cell(backend)],
        ["seed", _num(s.get("seed"))],
        ["end", _cell(_end_text(s)) + (f", {s['resumes']} resume(s)" if s["resumes"] else "")],
        ["model time", f"{_num(s['start_time'])} to {_num(s['end_time'])} (duration {_num(s['duration'])})"],
        ["wall time", "–" if s["wall_seconds"] is None else f"{_num(s['wall_seconds'], 4)} s"],
        ["decisions", decisions],
        ["firings", _num(s["firings_total"])],
        ["reward", reward],
    ]
    if s["log_messages"]["warning"] or s["log_messages"]["error"]:
        facts.append(["logged", f"{s['log_messages']['warning']:,} warning(s), {s['log_messages']['error']:,} "
                                f"error(s)"])
    lines += _table(["", ""], facts, set()) + ["", "## Goals", ""]
    g = s["goals"]
    lines += _table(["outcome", "goals"], [[k, _num(g[k])] for k in ("sent", *TERMINAL, "open")], {1})
    lines += ["", "## Robots", ""]
    rows = [[_code(rid), _code(r["namespace"]) if r["namespace"] else "–", _cell(str(r["class"] or "–")),
             _num(r["goals"]), _num(r["failures"]), _num(r["busy_time"]), _pct(r["utilisation"])]
            for rid, r in s["robots"].items()]
    lines += _table(["robot", "namespace", "class", "goals", "failures", "busy time", "utilisation"], rows,
                    {3, 4, 5, 6}) if rows else ["(no robots)"]
    lines += ["", "## Activities", "",
              "Measured: model time from a goal's `sent` to its `succeeded`. Model: the mean duration "
              "1/rate of the goals' transitions.", ""]
    rows = []
    for label, a in sorted(s["activities"].items()):
        ts = a["transitions"]
        tcell = ", ".join(_code(t) for t in ts[:MAX_LISTED]) + (f" (+{len(ts) - MAX_LISTED} more)"
                                                                 if len(ts) > MAX_LISTED else "")
        rows.append([_code(label), tcell or "–", f"{a['count']:,} / {a['goals']:,}", _num(a["mean"]),
                     _num(a["min"]), _num(a["max"]), _num(a["model_mean"]),
                     "–" if a["ratio"] is None else f"{a['ratio']:.3f}"])
    lines += _table(["activity", "transitions", "succeeded / goals", "measured mean", "min", "max",
                     "model mean", "measured / model"], rows, {2, 3, 4, 5, 6, 7}) if rows else ["(no activities)"]
    codes = s.get("error_codes") or {}
    if codes:
        lines += ["", "## Error codes", "",
                  "The `error_code` of failed goals' results (Nav2's codes for `NavigateToPose`).", ""]
        rows = [[_code(code), _num(e["count"]), ", ".join(_code(a) for a in e["activities"][:MAX_LISTED]),
                 _cell("; ".join(e["messages"][:MAX_LISTED])) or "–"] for code, e in codes.items()]
        lines += _table(["error code", "goals", "activities", "messages"], rows, {1})
    notes = [*s.get("warnings", []), *s["notes"], *(f"error event: {m}" for m in s["errors"])]
    if notes:
        lines += ["", "## Notes", ""] + [f"- {_cell(n)}" for n in notes]
    return "\n".join(lines) + "\n"


# --- gantt.png --------------------------------------------------------------------------------

def _tex_safe(text: Any) -> str:
    """Text matplotlib shows as written (a '$' would start mathtext)."""
    return str(text).replace("$", r"\$")


def gantt_png(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None) -> bytes:
    """One row per robot; a bar per goal from ``sent`` to its end, coloured by activity (legend),
    a red x at the end of failed goals, open goals hatched."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    import matplotlib

    s = summary if summary is not None else summarize(events)
    rows = gantt_rows(events)
    robots = list(s["robots"])
    for r in rows:
        if (r["robot"] or "?") not in robots:
            robots.append(r["robot"] or "?")
    y_of = {rid: i for i, rid in enumerate(robots)}
    labels = sorted({r["activity"] for r in rows})
    palette = list(matplotlib.colormaps["tab10" if len(labels) <= 10 else "tab20"].colors)
    color = {a: palette[i % len(palette)] for i, a in enumerate(labels)}

    fig = Figure(figsize=(10.0, min(40.0, 1.6 + 0.45 * max(1, len(robots)))), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    t0, t1 = s["start_time"], s["end_time"]
    failed_x, failed_y = [], []
    any_open = False
    for r in rows:
        y = y_of[r["robot"] or "?"]
        open_ = r["outcome"] == "open"
        any_open |= open_
        ax.barh(y, r["end"] - r["start"], left=r["start"], height=0.6, color=color[r["activity"]],
                edgecolor="black", linewidth=0.4, alpha=0.55 if open_ else 1.0, hatch="//" if open_ else None)
        if r["failed"]:
            failed_x.append(r["end"]); failed_y.append(y)
    if failed_x:
        ax.plot(failed_x, failed_y, linestyle="none", marker="x", color="red", markersize=9,
                markeredgewidth=2, zorder=5)
    ax.set_yticks(range(len(robots)), [_tex_safe(r) for r in robots], fontsize=8)
    ax.set_ylim(len(robots) - 0.5 if robots else 0.5, -0.5)
    ax.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
    ax.set_xlabel("model time")
    ax.grid(axis="x", alpha=0.3)
    title = f"{s.get('net_name') or 'run'}: {_policy_text(s.get('policy'))} on {s.get('backend') or '?'}, " + \
        (f"end: {s['end_reason']}" if s["complete"] else "incomplete log")
    ax.set_title(_tex_safe(title), fontsize=10)
    handles = [Patch(facecolor=color[a], edgecolor="black", linewidth=0.4, label=_tex_safe(a))
               for a in labels[:MAX_LEGEND]]
    if len(labels) > MAX_LEGEND:
        handles.append(Patch(facecolor="white", edgecolor="none", label=f"(+{len(labels) - MAX_LEGEND} more)"))
    if failed_x:
        handles.append(Line2D([], [], linestyle="none", marker="x", color="red", markersize=8,
                              markeredgewidth=2, label="failed (" + "/".join(FAILED) + ": not those the executor cancelled)"))
    if any_open:
        handles.append(Patch(facecolor="lightgrey", edgecolor="black", hatch="//", linewidth=0.4,
                             label="open (no end in the log)"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    else:
        ax.text(0.5, 0.5, "no goals", transform=ax.transAxes, ha="center", va="center")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})
    return buf.getvalue()


# --- durations.yaml ---------------------------------------------------------------------------

_GLOB = re.compile(r"([*?\[])")


def _yaml_str(text: str) -> str:
    """A double-quoted YAML scalar (one line, any character escaped as YAML needs)."""
    return yaml.safe_dump(text, default_style='"', allow_unicode=True, width=math.inf).rstrip("\n")


def _yaml_float(x: float) -> str:
    """A float YAML 1.1 reads back as a float (PyYAML needs a '.' before an exponent)."""
    r = repr(_round(x, DURATION_DIGITS))
    mant, e, exp = r.partition("e")
    if e and "." not in mant:
        r = f"{mant}.0e{exp}"
    return r


def durations_yaml(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None) -> bytes:
    """``kind: durations``: each timed transition with measured durations -> ``{dist:
    empirical, values: [...]}`` (names exact; a glob character in a name is bracketed, ``[*]``,
    so the entry matches that name only), with a comment header of measured vs model means."""
    s = summary if summary is not None else summarize(events)
    measured = measured_durations(events)
    means = model_means(events)
    net = s.get("net_name") or "?"
    head = [
        "# gspnr report: the activity durations measured in a run of gspnr execute",
        f"# net {_yaml_str(str(net))} ({s.get('net_id') or '?'}), policy "
        f"{_yaml_str(_policy_text(s.get('policy')))}, backend {s.get('backend') or '?'}"
        + ("" if s["complete"] else " (incomplete log)"),
        "# a value: model time from a goal's 'sent' to its 'succeeded' (one value per goal: a cooperative",
        "# transition gets one value per robot's goal); timers and immediate transitions are not measured",
        "# use: gspnr simulate NET --durations durations.yaml",
        "#",
    ]
    if measured:
        head.append("# transition: measured mean vs model mean (goals)")
        for t, vals in measured.items():
            m = math.fsum(vals) / len(vals)
            model = means.get(t)
            n = f"{len(vals)} goal{'s' if len(vals) != 1 else ''}"
            cmp = f"{_num(model)} (x{m / model:.3f}, {n})" if model else f"unknown ({n})"
            head.append(f"#   {_yaml_str(t)}: {_num(m)} vs {cmp}")
    else:
        head.append("# no goal succeeded: nothing measured")
    body = ["kind: durations", "durations:" + ("" if measured else " {}")]
    for t, vals in measured.items():
        key = _yaml_str(_GLOB.sub(r"[\1]", t))
        body.append(f"  {key}: {{dist: empirical, values: [{', '.join(_yaml_float(v) for v in vals)}]}}")
    return ("\n".join(head + body) + "\n").encode("utf-8")
