"""Writing the artifacts of ``gspnr simulate`` into an output directory, all or nothing.

Files: ``summary.json`` (pretty, sorted keys), ``timeseries.csv``, ``traces.jsonl`` (with
``--traces``), ``firings.png`` and ``reward.png`` (:mod:`gspnr_cli.simulation.plots`).
Everything is rendered in memory first, then written into a temporary directory beside the
target and moved into place file by file (``os.replace``), so an error leaves the output
directory as it was, and identical inputs give byte-identical files.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.files import make_dirs

__all__ = ["summary_bytes", "timeseries_bytes", "traces_bytes", "write_outputs", "check_output_dir", "jsonable"]

CSV_COLUMNS = ("policy", "quantity", "time", "mean", "std", "q05", "q50", "q95")


def summary_bytes(summary: dict[str, Any]) -> bytes:
    return (json.dumps(summary, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def _num(x: float) -> str:
    return repr(float(x))


def timeseries_bytes(rows_by_policy: dict[str, list[dict[str, Any]]]) -> bytes:
    out = [",".join(CSV_COLUMNS)]
    for label, rows in rows_by_policy.items():
        for r in rows:
            out.append(",".join([_csv(label), _csv(r["quantity"]), _num(r["time"]), _num(r["mean"]),
                                 _num(r["std"]), _num(r["q05"]), _num(r["q50"]), _num(r["q95"])]))
    return ("\n".join(out) + "\n").encode("utf-8")


def _csv(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def traces_bytes(label: str, traces: dict[str, np.ndarray], transitions: tuple[str, ...],
                 places: tuple[str, ...], markings: np.ndarray, code_names: dict[int, str]) -> bytes:
    """One JSON object per event: run, time, transition fired (null for a move to a wait copy),
    the policy's action, the MDP state and the marking after it (places with tokens)."""
    lines = []
    runs, times, trans = traces["run"].tolist(), traces["time"].tolist(), traces["trans"].tolist()
    mk, st, code = traces["marking"].tolist(), traces["state"].tolist(), traces["code"].tolist()
    cache: dict[int, dict[str, int]] = {}
    for r, t, tr, m, s, c in zip(runs, times, trans, mk, st, code):
        if m not in cache:
            row = markings[m]
            cache[m] = {places[i]: int(row[i]) for i in np.flatnonzero(row).tolist()}
        lines.append(json.dumps({"policy": label, "run": r, "time": t,
                                 "transition": transitions[tr] if tr >= 0 else None,
                                 "action": transitions[c] if c >= 0 else code_names.get(c, str(c)),
                                 "state": s, "marking": cache[m]}, sort_keys=True))
    return ("\n".join(lines) + "\n").encode("utf-8") if lines else b""


def check_output_dir(path: str) -> None:
    """Refuse an output directory that is a file (before any work)."""
    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise GspnrError("is a file, expected an output directory", path)
        for parent in p.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise GspnrError(f"cannot write: '{parent}' is a file, not a directory", path)
                break
    except OSError as exc:  # from exists(): a name too long, a loop of links
        raise GspnrError(f"cannot write: {exc.strerror or exc}", path) from None


ARTIFACTS = ("summary.json", "timeseries.csv", "traces.jsonl", "firings.png", "reward.png")


def write_outputs(path: str, files: dict[str, bytes], owned: tuple[str, ...] = ARTIFACTS) -> list[str]:
    """Write ``files`` (name -> bytes) into directory ``path``: all into a temporary directory
    first, then moved into place; returns the paths written. Files named in ``owned`` that
    this run did not produce (e.g. an old ``traces.jsonl``) are removed, so the directory
    describes one simulation; other files are left alone."""
    check_output_dir(path)
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    try:
        make_dirs(parent)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise GspnrError(f"cannot write: {exc.strerror}", path) from None
    try:
        for name, data in files.items():
            with open(tmp / name, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp / name, 0o644)
        if not target.exists():
            os.chmod(tmp, 0o755)
            os.replace(tmp, target)
        else:
            for name in files:
                os.replace(tmp / name, target / name)
            for name in owned:
                if name not in files and (target / name).is_file():
                    os.unlink(target / name)
    except OSError as exc:
        raise GspnrError(f"cannot write: {exc.strerror}", path) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [str(target / name) for name in files]


def jsonable(x: Any) -> Any:
    """NaN/inf -> None, numpy scalars -> Python (for summary.json)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return f if np.isfinite(f) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
