"""The files of ``gspnr report``, rendered in memory from a run log's events.

- ``summary.json``: :func:`gspnr_cli.execution.report.summarize` plus the log's read warnings
  (``warnings``); sorted keys, indent 2, strict JSON, floats rounded to 9 significant digits.
- ``table.md``: the same as readable Markdown tables (run, goals by outcome, robots,
  activities: measured vs model mean).
- ``gantt.png``: one row per robot, a bar per goal labelled with its concrete place, idle and
  waiting-for-a-partner time, retries, failures and resumes marked, within a time window
  (:mod:`gspnr_cli.execution.gantt`; matplotlib, Agg, no timestamps: the same log gives the
  same bytes).
- ``durations.yaml``: a ``kind: durations`` file (:mod:`gspnr_cli.simulation.durations_file`) giving each
  timed transition with succeeded goals an ``empirical`` distribution of its measured
  durations, so ``gspnr simulate NET --durations durations.yaml`` replays the delays the
  robots showed; a comment header compares measured and model means.

:func:`report_files` returns them all (name -> bytes); writing them is
:func:`gspnr_cli.simulation.output.write_outputs` with ``owned=REPORT_FILES``.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Optional

from gspnr_cli.io.sidecar import yaml_float, yaml_str
from gspnr_cli.execution.report import TERMINAL, measured_durations, model_means, summarize
from gspnr_cli.execution.report import policy_text as _policy_text
from gspnr_cli.simulation.output import jsonable

__all__ = ["REPORT_FILES", "Report", "report", "report_summary", "report_files", "summary_bytes", "table_markdown", "gantt_png",
           "durations_yaml"]

REPORT_FILES = ("summary.json", "table.md", "gantt.png", "durations.yaml")
SUMMARY_DIGITS = 9      # significant digits of the floats in summary.json
DURATION_DIGITS = 12    # of the measured values in durations.yaml (removes float noise only)
MAX_LISTED = 3          # transitions named per activity in table.md


def report_summary(events: list[dict[str, Any]], warnings: list[str]) -> dict[str, Any]:
    """:func:`summarize` with the read warnings (e.g. a torn last line) under ``warnings``."""
    s = summarize(events)
    s["warnings"] = list(warnings)
    return s


def report_files(events: list[dict[str, Any]], warnings: list[str],
                 summary: Optional[dict[str, Any]] = None,
                 window: tuple[Optional[float], Optional[float]] = (None, None),
                 wording: Callable[[str], str] = str) -> dict[str, bytes]:
    """``summary.json``, ``table.md``, ``gantt.png`` and ``durations.yaml`` of a run log
    (``summary``: a :func:`report_summary` of the same events, to not compute it twice;
    ``window``: the Gantt chart's ``(from, to)`` model times, None for the default;
    ``wording``: how the chart names ``window``, see :func:`report`)."""
    if summary is None:
        summary = report_summary(events, warnings)
    return {
        "summary.json": summary_bytes(summary),
        "table.md": table_markdown(summary).encode("utf-8"),
        "gantt.png": gantt_png(events, summary, window, wording),
        "durations.yaml": durations_yaml(events, summary),
    }


@dataclass
class Report:
    """What a run log says: ``summary`` (``summary.json``'s content), the log's read
    ``warnings``, and, when asked for, the report's ``files`` rendered in memory."""

    summary: dict[str, Any]
    warnings: list[str]
    files: dict[str, bytes] | None = None


def report(path: str, files: bool = False,
           window: tuple[Optional[float], Optional[float]] = (None, None),
           wording: Callable[[str], str] = str) -> Report:
    """Read the run log at ``path`` (``gspnr execute --log``) and summarize it.

    Parameters
    ----------
    path : str
        A run log (JSON Lines, format ``gspnr-run/1``); a torn last line is dropped with a warning.
    files : bool
        Also render ``summary.json``, ``table.md``, ``gantt.png`` and ``durations.yaml``.
    window : (float or None, float or None)
        The Gantt chart's time window (``--from``, ``--to``; None: the default,
        :func:`gspnr_cli.execution.gantt.default_window`).
    wording : callable
        How the chart's title writes the parameter that chooses the window when it shows a
        long run's first part: ``str`` (the default) names it ``window``;
        :func:`gspnr_cli.errors.options_text` as the command line's ``--from/--to``.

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
        out = report_files(rl.events, rl.warnings, summary, window, wording) if files else None
    except GspnrError as e:  # an unusable event (located by line) or window: in this file
        if e.file is None:
            raise _in_file(e, path) from None
        raise
    return Report(summary, list(rl.warnings), out)


def _in_file(e: Exception, path: str) -> Exception:
    """``e`` located in the file ``path`` (a :class:`~gspnr_cli.errors.ParameterError` still
    names its parameters as the command line's options when printed there)."""
    from gspnr_cli.errors import GspnrError, ParameterError

    if isinstance(e, ParameterError):
        return ParameterError(e.template, *e.parameters, file=path, line=e.line, col=e.col)
    return GspnrError(e.message, path, e.line, e.col)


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


# --- gantt.png: gspnr_cli.execution.gantt ----------------------------------------------------

def gantt_png(events: list[dict[str, Any]], summary: Optional[dict[str, Any]] = None,
              window: tuple[Optional[float], Optional[float]] = (None, None),
              wording: Callable[[str], str] = str) -> bytes:
    """The Gantt chart (:func:`gspnr_cli.execution.gantt.gantt_png`) within ``window``."""
    from gspnr_cli.execution.gantt import gantt_png as draw

    return draw(events, summary, window, wording)


# --- durations.yaml ---------------------------------------------------------------------------

_GLOB = re.compile(r"([*?\[])")


def _yaml_str(text: str) -> str:
    """A double-quoted YAML scalar (one line): :func:`gspnr_cli.io.sidecar.yaml_str`."""
    return yaml_str(text)


def _yaml_float(x: float) -> str:
    """A duration rounded to :data:`DURATION_DIGITS` digits, as YAML reads it back:
    :func:`gspnr_cli.io.sidecar.yaml_float`."""
    return yaml_float(_round(x, DURATION_DIGITS))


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
