"""The ``gspnr sweep`` command: a parameter study, cell by cell, on local processes or a Dask
cluster (docs/sweep.md). Exit codes: 0 every cell ok, 3 some cell failed, 2 a bad study."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer

from gspnr_cli.cli.common import check_number, command, err, out as stdout
from gspnr_cli.errors import GspnrError

FAILED_EXIT = 3


@command
def sweep(study: str = typer.Argument(..., help="The study file (kind: sweep; YAML or TOML)."),
          output: str = typer.Option(..., "--output", "-o", metavar="DIR",
                                     help="Directory for cells/<id>/, results.csv and results.json."),
          jobs: int | None = typer.Option(None, "--jobs", "-j",
                                             help="Local worker processes (default: the number of cores)."),
          scheduler: str | None = typer.Option(None, "--scheduler", metavar="ADDRESS",
                                                  help="Run the cells on this Dask cluster (tcp://HOST:8786); "
                                                       "needs the [dask] extra."),
          resume: bool = typer.Option(False, "--resume", help="Skip the cells whose outputs exist."),
          json_out: bool = typer.Option(False, "--json", help="Print results.json on stdout (instead of the "
                                                              "results table)."),
          ) -> None:
    """Run a parameter study: compose, solve, evaluate and simulate every cell of a grid."""
    from gspnr_cli.sweep.cells import prepare
    from gspnr_cli.sweep.runner import done_summary, results_rows, run
    from gspnr_cli.sweep.study import load_study

    if jobs is not None:
        check_number("--jobs", jobs, ge=1)
    if scheduler is not None and jobs is not None:
        raise GspnrError("--jobs is for local runs: the Dask cluster has its own workers (drop one of the two)")
    out = Path(output)
    if out.exists() and not out.is_dir():
        raise GspnrError(f"--output {output}: exists and is not a directory")
    spec = load_study(study)
    cells = prepare(spec)  # every target checked before anything is written
    n = len(cells)
    reused = sum(done_summary(out, c) is not None for c in cells) if resume else 0
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("cells"), BarColumn(), TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                   console=err, transient=True, disable=not err.is_terminal)
    with bar:
        task = bar.add_task("cells", total=n, info="")

        def on_progress(done: int, running: int, failed: int) -> None:
            bar.update(task, completed=done, info=f"{done}/{n} done, {running} running, {failed} failed")

        summaries = run(spec, cells, out, jobs=jobs or os.cpu_count() or 1, scheduler=scheduler,
                        resume=resume, progress=on_progress)
    _write_plots(spec, cells, summaries, out)
    if json_out:
        sys.stdout.write((out / "results.json").read_text(encoding="utf-8"))
    else:
        _print_results(spec, *results_rows(spec, cells, summaries))
    failed = [s for s in summaries if s["status"] != "ok"]
    for s in failed:
        err.print(f"cell {s['cell']} ({s['id']}) failed: {s.get('error')}", markup=False, soft_wrap=True)
    again = f" ({reused} reused)" if resume else ""
    err.print(f"sweep {spec.name}: {n} cells{again}, {n - len(failed)} ok, {len(failed)} failed; "
              f"results in {out / 'results.csv'}", markup=False)
    if failed:
        raise typer.Exit(FAILED_EXIT)


def _write_plots(spec, cells, summaries, out: Path) -> None:
    """``vs_<parameter>.png`` beside results.csv: every metric against each varied parameter."""
    from gspnr_cli.io.files import write_bytes
    from gspnr_cli.sweep.cells import columns
    from gspnr_cli.sweep.plots import sweep_plots

    data = [{"params": c.values, "status": s["status"], "metrics": s.get("metrics") or {}, "summary": s}
            for c, s in zip(cells, summaries)]
    for name, png in sweep_plots(spec.name, [p.key for p in spec.params], columns(spec), data).items():
        write_bytes(str(out / name), png)


def _print_results(spec, header: list[str], rows: list[list[str]]) -> None:
    """The results table on stdout: one row per cell, labelled by its parameter values, with its
    status and metrics (exact ones, of solve and evaluate, to 10 significant digits as those
    commands print them; simulated ones to 6, as simulate does; results.csv keeps 12). When the
    metrics do not fit the terminal side by side, one such table per stage and policy
    (``evaluate.solved``: its value, reward_rate, throughput), the cells down the rows."""
    from gspnr_cli.cli.simulate import print_fitted

    params = [p.key for p in spec.params]
    col = {h: i for i, h in enumerate(header)}
    metrics = header[col["status"] + 1:col["error"]]
    labels = [" ".join(f"{k}={row[col[k]]}" for k in params) or f"cell {row[col['cell']]}" for row in rows]
    title = f"sweep {spec.name}: {len(rows)} cells"

    def cells(names: list[str], status: bool) -> list[tuple[str, list[list[str]]]]:
        return [(label, [[*([row[col["status"]]] if status else []), *[_shown(m, row[col[m]]) for m in names]]])
                for label, row in zip(labels, rows)]

    head = [("cell", "left"), ("status", "left")]
    if print_fitted(stdout, title, [*head, *[(m.replace(".", ".\n"), "right") for m in metrics]],
                    cells(metrics, True), only_if_fits=True):
        return
    stages: dict[str, list[str]] = {}
    for m in metrics:
        stages.setdefault(m.rpartition(".")[0], []).append(m)
    first = True
    for stage, names in stages.items():
        print_fitted(stdout, f"{title}: {stage}" if stage else title,
                     [*head[:2 if first else 1], *[(m.rpartition(".")[2], "right") for m in names]],
                     cells(names, first))
        first = False


def _shown(metric: str, text: str) -> str:
    """A metric of results.csv as the table shows it (see :func:`_print_results`)."""
    try:
        v = float(text)
    except ValueError:
        return text or "-"
    return f"{v:.{6 if metric.startswith('simulate.') else 10}g}"
