"""Scheduling the cells of a study: in this process (``jobs=1``), a local process pool, or an
existing Dask cluster (``scheduler``: imported only then). Workers return plain data and bytes;
the driver alone writes ``cells/<id>/`` and the results, so remote workers need no shared disk
and the results are the same however the cells were scheduled."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.io.files import make_dirs, write_bytes
from gspnr_cli.sweep.cells import Cell, columns, one_line, run_cell
from gspnr_cli.sweep.study import FORMAT, Study

__all__ = ["Progress", "METRIC_DIGITS", "cell_dir", "done_summary", "write_cell", "connect", "run", "results_rows",
           "write_results"]

Progress = Callable[[int, int, int], None]  # done, running, failed


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``path`` whole or not at all (the project's one atomic writer: fsync, then rename)."""
    write_bytes(str(path), data)


def _dump(data: Any) -> bytes:
    return (json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def cell_dir(out: Path, cell: Cell) -> Path:
    return out / "cells" / cell.id


def done_summary(out: Path, cell: Cell) -> dict[str, Any] | None:
    """The summary of a cell finished earlier (``--resume``): its summary.json exists, says ok,
    and its artifacts exist."""
    d = cell_dir(out, cell)
    try:
        s = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("status") != "ok" or s.get("id") != cell.id:
        return None
    if not (d / "net.json").is_file() or (cell.do.get("solve") is not None and not (d / "policy.npz").is_file()):
        return None
    return s


def write_cell(out: Path, cell: Cell, result: dict[str, Any]) -> None:
    d = cell_dir(out, cell)
    make_dirs(d)
    for name, data in sorted(result["files"].items()):
        _atomic_write(d / name, data)
    _atomic_write(d / "summary.json", _dump(result["summary"]))  # last: marks the cell done


def _failed(cell: Cell, e: BaseException) -> dict[str, Any]:
    return {"summary": {"format": FORMAT, "cell": cell.index, "id": cell.id, "params": cell.values,
                        "seed": cell.seed, "do": cell.do, "net_id": None, "status": "failed",
                        "error": one_line(e), "metrics": {}}, "files": {}}


def _local(todo: list[Cell], jobs: int) -> Iterable[tuple[Cell, dict[str, Any], int]]:
    """(cell, result, running) as cells finish."""
    if jobs <= 1 or len(todo) <= 1:
        for cell in todo:
            yield cell, run_cell(cell), 0
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    import gspnr_cli.evaluation
    import gspnr_cli.planning.planner
    import gspnr_cli.simulation  # noqa: F401 - loaded once, inherited by the forked workers

    # fork where there is one: workers inherit the imported modules, and nothing depends on how
    # the driver was started (spawn re-runs the main module: 'python -m gspnr_cli' has no guard)
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx) as pool:
        futures = {pool.submit(run_cell, cell): cell for cell in todo}
        pending = len(futures)
        for fut in as_completed(futures):
            cell = futures[fut]
            pending -= 1
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001 - a worker died: the cell failed
                res = _failed(cell, e)
            yield cell, res, min(pending, jobs)


def connect(address: str, timeout: str = "20s") -> Any:
    """A ``dask.distributed.Client`` of the cluster at ``address`` (Dask imported only here)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ParameterError("{} needs Dask: pip install 'gspnr[dask]' (dask[distributed])", "scheduler") from None
    try:
        return Client(address, timeout=timeout)
    except Exception as e:  # noqa: BLE001 - unreachable, refused, bad address
        raise ParameterError("{} " + literal(f"{address}: cannot connect ({one_line(e)})"), "scheduler") from None


def _dask(todo: list[Cell], client: Any) -> Iterable[tuple[Cell, dict[str, Any], int]]:
    from dask.distributed import as_completed

    try:
        futures = client.map(run_cell, todo, pure=False, key=[f"gspnr-cell-{c.index}-{c.id}" for c in todo])
        by_key = {f.key: c for f, c in zip(futures, todo)}
        pending = len(futures)
        for fut in as_completed(futures):
            cell = by_key[fut.key]
            pending -= 1
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001
                res = _failed(cell, e)
            yield cell, res, pending
    finally:
        client.close()


def run(study: Study, cells: list[Cell], out: Path, *, jobs: int = 1, scheduler: str | None = None,
        resume: bool = False, progress: Progress | None = None) -> list[dict[str, Any]]:
    """Run (or, with ``resume``, reuse) every cell; write cells/, results.csv and results.json.
    Returns the summaries in grid order."""
    summaries: dict[int, dict[str, Any]] = {}
    todo = []
    for cell in cells:
        s = done_summary(out, cell) if resume else None
        if s is not None:
            summaries[cell.index] = s
        else:
            todo.append(cell)
    done = len(summaries)
    failed = 0
    if progress:
        progress(done, 0, failed)
    client = connect(scheduler) if scheduler else None  # before anything is written
    make_dirs(out)
    stream = _dask(todo, client) if client is not None else _local(todo, jobs)
    for cell, res, running in stream:
        write_cell(out, cell, res)
        summaries[cell.index] = res["summary"]
        done += 1
        failed += res["summary"]["status"] != "ok"
        if progress:
            progress(done, running, failed)
    ordered = [summaries[c.index] for c in cells]
    write_results(study, cells, ordered, out)
    return ordered


def _cell_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


METRIC_DIGITS = 12  # significant digits of the metrics in results.csv (no float noise: 0.75, not 0.7500000000000013)


def _metric_text(v: Any) -> str:
    """A metric for results.csv: floats to :data:`METRIC_DIGITS` significant digits, written as
    Python writes the float so rounded (results.json keeps every digit)."""
    if isinstance(v, float) and v == v and abs(v) != float("inf"):
        return repr(float(f"{v:.{METRIC_DIGITS}g}"))
    return _cell_text(v)


def results_rows(study: Study, cells: list[Cell], summaries: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    params = [p.key for p in study.params]
    metrics = columns(study)
    header = ["cell", "id", *params, "seed", "status", *metrics, "error"]
    rows = []
    for cell, s in zip(cells, summaries):
        m = s.get("metrics") or {}
        rows.append([str(cell.index), cell.id, *[_cell_text(cell.values[k]) for k in params], str(cell.seed),
                     s["status"], *[_metric_text(m.get(k)) for k in metrics], s.get("error") or ""])
    return header, rows


def write_results(study: Study, cells: list[Cell], summaries: list[dict[str, Any]], out: Path) -> None:
    header, rows = results_rows(study, cells, summaries)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    _atomic_write(out / "results.csv", buf.getvalue().encode("utf-8"))
    metrics = columns(study)
    data = {"format": FORMAT, "study": study.name, "seed": study.seed,
            "parameters": [p.key for p in study.params], "metrics": metrics,
            "cells": [{"cell": c.index, "id": c.id, "params": c.values, "seed": c.seed, "net_id": s.get("net_id"),
                       "status": s["status"], "error": s.get("error"),
                       "metrics": {k: (s.get("metrics") or {}).get(k) for k in metrics}}
                      for c, s in zip(cells, summaries)]}
    _atomic_write(out / "results.json", _dump(data))
