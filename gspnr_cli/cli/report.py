"""The ``gspnr report`` command: what a run of ``gspnr execute`` did, from its run log (part of
the CLI layer: registered on :data:`gspnr_cli.cli.app`)."""

from __future__ import annotations

import sys
from typing import Any, Optional

import typer
from rich.table import Table

from gspnr_cli.cli.common import check_number, command, err, out
from gspnr_cli.errors import GspnrError, options_text


@command
def report(log: str = typer.Argument(..., help="A run log (JSON Lines) written by gspnr execute."),
           output: Optional[str] = typer.Option(None, "--output", "-o",
                                                help="Output directory: summary.json, table.md, gantt.png and "
                                                     "durations.yaml (for gspnr simulate --durations)."),
           t_from: Optional[float] = typer.Option(None, "--from", metavar="TIME",
                                                  help="gantt.png from this model time (default: the run's start)."),
           t_to: Optional[float] = typer.Option(None, "--to", metavar="TIME",
                                                help="gantt.png up to this model time (default: the run's end, or "
                                                     "a readable first part of a long run)."),
           json_out: bool = typer.Option(False, "--json", help="Print summary.json on stdout "
                                                               "(instead of the tables).")) -> None:
    """Summarise a run log: outcome, goals, reward, robot utilisation, measured vs model durations."""
    from gspnr_cli.execution.report_files import REPORT_FILES, report as read_report, summary_bytes
    from gspnr_cli.simulation.output import check_output_dir, write_outputs

    check_number("--from", t_from)
    check_number("--to", t_to)
    if t_from is not None and t_to is not None and t_to <= t_from:
        raise GspnrError(f"--to {t_to:g} must be after --from {t_from:g}")
    if output is not None:
        check_output_dir(output)
    rep = read_report(log, files=output is not None, window=(t_from, t_to), wording=options_text)  # --from/--to
    for w in rep.warnings:
        err.print(f"warning: {w}", markup=False)
    summary = rep.summary
    for note in summary["notes"]:
        err.print(f"warning: {log}: {note}", markup=False)
    if rep.files is not None:
        write_outputs(output, rep.files, owned=REPORT_FILES)
    if json_out:
        sys.stdout.write(summary_bytes(summary).decode("utf-8"))
    else:
        _print(summary, log, output)


def _num(x: Any, digits: int = 6) -> str:
    if x is None:
        return "-"
    if isinstance(x, int) and not isinstance(x, bool):
        return f"{x:,}"
    return f"{x:.{digits}g}"


def _print(s: dict[str, Any], log: str, output: Optional[str]) -> None:
    from gspnr_cli.execution.report import TERMINAL

    pol = s.get("policy")
    pol_text = (pol.get("name") or pol.get("spec") or "?") if isinstance(pol, dict) else str(pol or "?")
    end = f"end: {s['end_reason']}" if s["complete"] else "INCOMPLETE (no end event)"
    t = Table(title=f"report {s.get('net_name') or log}: {pol_text} on {s.get('backend') or '?'}, {end}",
              title_justify="left", show_header=False)
    t.add_column("", no_wrap=True)
    t.add_column("", overflow="fold")
    g = s["goals"]
    outcomes = ", ".join(f"{g[k]:,} {k}" for k in (*TERMINAL, "open") if g[k])
    rpt = _num(s["reward"]) + (f" ({_num(s['reward_per_time'])} per unit of time)"
                               if s["reward_per_time"] is not None else "")
    for key, value in (("model time", f"{_num(s['start_time'])} to {_num(s['end_time'])} "
                                      f"(duration {_num(s['duration'])})"),
                       ("wall time", "-" if s["wall_seconds"] is None else f"{_num(s['wall_seconds'], 4)} s"),
                       ("decisions", _num(s["decisions"]) + (f" ({s['missing_decisions']:,} missing)"
                                                             if s["missing_decisions"] else "")),
                       ("firings", _num(s["firings_total"])),
                       ("reward", rpt),
                       ("goals", f"{g['sent']:,} sent" + (f": {outcomes}" if outcomes else ""))):
        t.add_row(key, value)
    out.print(t, markup=False)
    if s["robots"]:
        # robot ids and classes never break; a namespace column only when namespaces are not PREFIX/<robot>
        prefix = _namespace_prefix(s["robots"])
        own = prefix is not None
        t = Table(title="robots" + (f" (namespace {prefix}/<robot>)" if own else ""), title_justify="left")
        t.add_column("robot", no_wrap=True)
        if not own:  # the one column that gives way to the width, past its first 24 characters
            longest = max(len(r["namespace"] or "-") for r in s["robots"].values())
            t.add_column("namespace", overflow="fold", min_width=min(longest, 24))
        t.add_column("class", no_wrap=True)
        for col in ("goals", "failures", "busy time", "busy %"):
            t.add_column(col, justify="right", no_wrap=True)
        for rid, r in s["robots"].items():
            u = "-" if r["utilisation"] is None else f"{100 * r['utilisation']:.1f} %"
            t.add_row(rid, *(() if own else (r["namespace"] or "-",)), str(r["class"] or "-"), _num(r["goals"]),
                      _num(r["failures"]), _num(r["busy_time"]), u)
        out.print(t, markup=False)
    if s["activities"]:
        t = Table(title="activities: measured durations (sent to succeeded) vs the model's mean",
                  title_justify="left")
        t.add_column("activity", overflow="fold", min_width=12)
        for col in ("succeeded", "mean", "min", "max", "model", "ratio"):
            t.add_column(col, justify="right", no_wrap=True)
        for label, a in sorted(s["activities"].items()):
            t.add_row(label, f"{a['count']:,}/{a['goals']:,}", _num(a["mean"], 4), _num(a["min"], 4),
                      _num(a["max"], 4), _num(a["model_mean"], 4), "-" if a["ratio"] is None else f"{a['ratio']:.3f}")
        out.print(t, markup=False)
    if s.get("error_codes"):
        t = Table(title="error codes of failed results (Nav2's NavigateToPose codes)", title_justify="left")
        t.add_column("error code", justify="right", no_wrap=True)
        t.add_column("goals", justify="right", no_wrap=True)
        t.add_column("activities", overflow="fold")
        t.add_column("messages", overflow="fold")
        for code, e in s["error_codes"].items():
            t.add_row(code, _num(e["count"]), ", ".join(e["activities"]), "; ".join(e["messages"]) or "-")
        out.print(t, markup=False)
    if output is not None:
        err.print(f"wrote {output.rstrip('/')}/", markup=False)


def _namespace_prefix(robots: dict) -> str | None:
    """``P`` when every robot's namespace is ``P/<robot id>`` (``""`` for ``/<robot id>``), else None."""
    prefixes = set()
    for rid, r in robots.items():
        ns = r.get("namespace") or ""
        if not ns.endswith(f"/{rid}"):
            return None
        prefixes.add(ns[:-len(rid) - 1])
    return prefixes.pop() if len(prefixes) == 1 else None
