"""The ``gspnr simulate`` command (part of the CLI layer: registered on :data:`gspnr_cli.cli.app`)."""

from __future__ import annotations

import fnmatch
import re
from typing import Any, Literal, Optional

import typer

from gspnr_cli.cli.common import (check_memory, check_number, command, emit_json, err, load, out, progress,
                                  resolve_policies)
from gspnr_cli.errors import GspnrError, options_text
from gspnr_cli.cli.options import MaxStatesOpt

def _globs(patterns: list[str], names: tuple[str, ...], what: str) -> list[int]:
    out: list[int] = []
    for pat in patterns:
        rx = re.compile(fnmatch.translate(pat))
        hits = [i for i, n in enumerate(names) if rx.match(n)]
        if not hits:
            raise GspnrError(f"{what} {pat}: matches no {what.lstrip('-').rstrip('s')} of the net"
                             if what != "--track" else f"--track {pat}: matches no transition of the net")
        out.extend(h for h in hits if h not in out)
    return sorted(out)


def _ci_text(c: dict[str, Any]) -> str:
    if c.get("mean") is None:
        return "-"
    lo, hi = c["ci95"]
    return f"{c['mean']:.6g} ± {(hi - lo) / 2:.2g}"


@command
def simulate(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
             map_path: Optional[str] = typer.Option(None, "--map", "-m", metavar="FILE",
                                                    help="Map file for a mission."),
             policy: list[str] = typer.Option(["random"], "--policy", "-p", metavar="SPEC",
                                              help="random, first, a policy.npz, a rules file or a planner file (repeatable)."),
             runs: int = typer.Option(100, "--runs", help="Independent runs per policy."),
             horizon: Optional[float] = typer.Option(None, "--horizon", help="Model time per run (> 0)."),
             until: Optional[str] = typer.Option(None, "--until", help="Stop a run when this marking predicate "
                                                                       "holds (e.g. 'sum(r.Required*) == 0')."),
             within: Optional[float] = typer.Option(None, "--within", metavar="T",
                                                    help="With --until: runs last T time units (the horizon), "
                                                         "so P(until) is the probability of reaching it within T."),
             seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same bytes)."),
             jobs: int = typer.Option(1, "--jobs", "-j", help="Processes (results do not depend on it)."),
             grid: int = typer.Option(100, "--grid", help="Time-grid points of timeseries.csv (>= 2)."),
             track: list[str] = typer.Option([], "--track", help="Transitions (globs) counted over time "
                                                                 "(default: those with a reward)."),
             tokens: list[str] = typer.Option([], "--tokens", help="Places (globs) whose tokens go in "
                                                                   "timeseries.csv (default: places with a reward)."),
             group_by: list[str] = typer.Option([], "--group-by", metavar="HOW", help="Rows of firings.png: "
                                                "pattern (default for missions), template, node, transition, "
                                                "or a glob / NAME=GLOB of transitions (repeatable)."),
             durations: Optional[str] = typer.Option(None, "--durations", help="Non-exponential delays "
                                                                               "(kind: durations file)."),
             on_missing: Optional[Literal["error", "random"]] = typer.Option(
                 None, "--on-missing", help="States a rules file does not decide (default: the file's fallback)."),
             allow_wait: bool = typer.Option(False, "--allow-wait", help="Explore with wait actions for random, "
                                                                         "first and rules files."),
             traces: bool = typer.Option(False, "--traces", help="Also write traces.jsonl (every event)."),
             plots: bool = typer.Option(True, "--plots/--no-plots", help="Write firings.png and reward.png."),
             max_events: Optional[int] = typer.Option(None, "--max-events", help="Stop a run after this many "
                                                      "events (default: none; 10,000,000 without --horizon)."),
             max_states: int = MaxStatesOpt,
             engine: Literal["auto", "table", "net"] = typer.Option(
                 "auto", "--engine", help="table: on the enumerated state space; net: on the net itself (no "
                                          "state space; random, first, rules and planner files); auto: table "
                                          "unless past --max-states or a planner file."),
             output: Optional[str] = typer.Option(None, "--output", "-o", metavar="DIR", help="Output directory."),
             json_out: bool = typer.Option(False, "--json", help="Print summary.json on stdout.")) -> None:
    """Monte Carlo simulation of policies: rewards, throughputs, tokens, time series and plots."""
    from gspnr_cli.control.specs import spec_kind
    from gspnr_cli.simulation.experiment import (ExperimentOptions, default_token_places, default_tracked,
                                                 run_experiment)
    from gspnr_cli.simulation.output import check_output_dir, write_outputs

    # --- checks before any work
    check_number("--runs", runs, ge=1)
    check_number("--horizon", horizon, gt=0.0)
    check_number("--within", within, gt=0.0)
    if within is not None:
        if until is None:
            raise GspnrError("--within T (a time bound) goes with --until PRED")
        if horizon is not None and horizon != within:
            raise GspnrError(f"--within {within:g} is the runs' horizon: drop --horizon {horizon:g} (or give the same)")
        horizon = within
    if horizon is None and until is None:
        raise GspnrError("give --horizon (model time per run) or --until (a condition that ends each run)")
    check_number("--jobs", jobs, ge=1)
    check_number("--seed", seed, ge=0)
    check_number("--grid", grid, ge=2)
    check_number("--max-events", max_events, ge=1, le=2**63 - 1)
    check_number("--max-states", max_states, ge=1)
    for spec in policy:
        spec_kind(spec)
    if output is not None:
        check_output_dir(output)
    net = load(source, map_path)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate
        parse_predicate(until, net.places)  # refused before any policy is loaded
    tracked = _globs(track, net.transitions, "--track") if track else default_tracked(net)
    if group_by:  # refused before any work; a glob's transitions are tracked too
        from gspnr_cli.simulation.plots import group_transitions
        tracked = sorted({*tracked, *(t for _, ts in group_transitions(net, tracked, group_by) for t in ts)})
    token_places = _globs(tokens, net.places, "--tokens") if tokens else default_token_places(net)
    dur = None
    if durations is not None:
        from gspnr_cli.simulation.durations_file import load_durations
        dur = load_durations(durations, net)
    options = ExperimentOptions(runs=runs, horizon=horizon, until=until, seed=seed, jobs=jobs, grid=grid,
                                tracked=tuple(tracked), token_places=tuple(token_places), durations=dur,
                                traces=traces, max_events=max_events, within=within)
    _check_memory(runs, options.grid_points, len(policy), net.n_transitions, net.n_places, len(tracked),
                  len(token_places))

    with progress() as bar:
        subjects, task = resolve_policies(bar, policy, net, on_missing, allow_wait, max_states, engine)
        bar.update(task, visible=False)

        def on_start(sub):
            rt = bar.add_task(f"simulating {sub.label}", total=runs, info="")
            return lambda k: bar.advance(rt, k)

        result = run_experiment(net, subjects, options, on_start=on_start)
    if output is not None:
        write_outputs(output, result.files(net, plots=plots, group_by=group_by, wording=options_text))
    if json_out:  # the summary alone on stdout (the table is the same results)
        emit_json(result.summary)
        if output:
            err.print(f"wrote {output.rstrip('/')}/", markup=False)
        return
    _table(result.summary, net, tracked, output)


def _check_memory(runs: int, grid: int, policies: int, transitions: int, places: int, tracked: int,
                  token_places: int) -> None:
    """Refuse sizes whose memory is known to exceed what is available (before any work)."""
    from gspnr_cli.simulation.experiment import memory_estimate

    needed = memory_estimate(runs, grid, policies, transitions, places, tracked, token_places)
    what = f"--runs {runs:,}" + (f" x --grid {grid:,}" if grid else "")
    quantities = (1 + (tracked > 1) + tracked + token_places) if grid else 0
    if quantities > 1:
        what += f" x {quantities} time-series quantities"
    if policies > 1:
        what += f" x {policies} policies"
    check_memory(what, needed, hint="; lower --runs" + (" or --grid" if grid else ""))


def _table(summary: dict[str, Any], net, tracked: list[int], output: Optional[str]) -> None:
    h = summary["horizon"]
    title = f"simulate {summary['net'] or ''}: {summary['runs']} runs" + (f", horizon {h:g}" if h else "") + \
        (f", until {summary['until']}" if summary["until"] else "") + \
        (f" within {summary['within']:g}" if summary.get("within") is not None else "") + f", seed {summary['seed']}"
    columns = [("policy", "left"), ("reward / time (95% CI)", "right"), ("total reward", "right"),
               ("tracked firings / time", "right")]
    if summary["until"]:
        columns += [("P(until)" if summary.get("within") is None else f"P(until within {summary['within']:g})",
                     "right"), ("time to until", "right")]
    columns.append(("events", "right"))
    names = [net.transitions[i] for i in tracked]
    groups = []
    for label in summary["policy_order"]:
        s = summary["policies"][label]
        thr = sum((s["transitions"][n]["throughput"] or 0.0) for n in names)
        row = [_ci_text(s["reward"]["per_time"]), _ci_text(s["reward"]["total"]), f"{thr:.4g}" if names else "-"]
        if summary["until"]:
            row += [_ci_text(s["until"]["probability"]), _ci_text(s["until"]["time_to_reach"])]
        row.append(f"{s['events']:,}")
        if s["missing"]["visits"]:
            label += f" ({s['missing']['visits']} missing-state visits)"
        groups.append((label, [row]))
    print_fitted(out, title, columns, groups, compact=lambda cell: cell.replace(" ± ", "\n± "))
    out.print(f"CI: {summary['ci']}", markup=False)
    if output:
        err.print(f"wrote {output.rstrip('/')}/", markup=False)  # a path on a line of its own: never broken


# --- tables that fit the terminal (80 columns in pipes and CI logs) ---------------------------------

def _longest_word(text: str) -> int:
    from rich.cells import cell_len

    return max((cell_len(w) for w in text.split()), default=0)


def _widest_line(text: str) -> int:
    from rich.cells import cell_len

    return max((cell_len(line) for line in text.splitlines()), default=0)


def print_fitted(console, title: str, columns: list[tuple[str, str]], groups: list[tuple[str, list[list[str]]]],
                 compact: Optional[Any] = None, only_if_fits: bool = False) -> bool:
    """Print a table of policies within ``console.width`` columns, dropping no cell's content.

    ``columns`` are ``(header, justify)``, the first one the policy label's; ``groups`` are
    ``(label, rows)``, each row a cell (str) per other column; the label is shown on a group's
    first row. Tried in turn, the first that fits: one table, every cell on one line (headers
    and labels wrap at spaces, never inside a word or a number); the same with each cell made
    compact by ``compact`` (e.g. a CI's mean and half-width on two lines); one table per policy,
    titled with its label: its quantities down the rows (a group of one row), or its rows.
    With ``only_if_fits``, the last way is not taken: nothing is printed. Returns whether a
    single table was printed.
    """
    from rich.cells import cell_len
    from rich.table import Table

    width = console.width
    n = len(columns)
    for fmt in (lambda c: c, compact):
        if fmt is None:
            continue
        cells = [[[fmt(c) for c in row] for row in rows] for _, rows in groups]
        widths = [max([_longest_word(columns[0][0])] + [_longest_word(label) for label, _ in groups])]
        for j in range(1, n):
            widths.append(max([_longest_word(columns[j][0])] +
                              [_widest_line(row[j - 1]) for rows in cells for row in rows]))
        spare = width - (sum(widths) + 3 * n + 1)
        if spare < 0:
            continue
        short = [j for j in range(1, n) if widths[j] < cell_len(columns[j][0])]
        while spare > 0 and short:  # room left: fewer wrapped headers, shared out evenly
            for j in short[:spare]:
                widths[j] += 1
                spare -= 1
            short = [j for j in short if widths[j] < cell_len(columns[j][0])]
        t = Table(title=title, title_justify="left")
        t.add_column(columns[0][0], overflow="fold")
        for (header, justify), w in zip(columns[1:], widths[1:]):
            t.add_column(header, justify=justify, width=w)  # type: ignore[arg-type]
        for (label, _), rows in zip(groups, cells):
            for k, row in enumerate(rows):
                t.add_row(label if k == 0 else "", *row)
        console.print(t, markup=False)
        return True
    if only_if_fits:
        return False
    console.print(title, markup=False, soft_wrap=False)
    for label, rows in groups:
        if len(rows) == 1:
            t = Table(title=label, title_justify="left", show_header=False)
            t.add_column("quantity", overflow="fold")
            t.add_column("value", justify="right", overflow="fold")
            for (header, _), cell in zip(columns[1:], rows[0]):
                t.add_row(header, cell)
        else:
            t = Table(title=label, title_justify="left")
            for header, justify in columns[1:]:
                t.add_column(header, justify=justify, overflow="fold")  # type: ignore[arg-type]
            for row in rows:
                t.add_row(*row)
        console.print(t, markup=False)
    return False
