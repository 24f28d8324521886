"""What every command shares: the error console, common options, the error-handling decorator,
and the helpers that load nets and resolve ``--policy`` specs. Imports no command module.

Exit codes: 0 ok, 2 bad input or usage, 1 internal error (a bug).
"""

from __future__ import annotations

import functools
import json
import os
import sys
import traceback
from typing import Any, Callable, Optional

import typer
from rich.console import Console

from gspnr_cli.errors import GspnrError

err = Console(stderr=True, highlight=False, soft_wrap=True)

MapOpt = typer.Option(None, "--map", "-m", help="Map file for a mission (overrides the mission's 'map:').")
JsonOpt = typer.Option(False, "--json", help="Machine-readable output on stdout.")


def fail(e: GspnrError) -> None:
    for line in str(e).splitlines():
        err.print(f"error: {line}", markup=False)


def command(fn: Callable) -> Callable:
    """Turn input errors into one-line messages and exit 2; internal errors into exit 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except GspnrError as e:
            fail(e)
            raise typer.Exit(2)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except BrokenPipeError:
            raise typer.Exit(0)
        except Exception as e:  # a bug: say so plainly
            if os.environ.get("GSPNR_DEBUG"):
                traceback.print_exc()
            err.print(f"internal error: {type(e).__name__}: {e} (set GSPNR_DEBUG=1 for a traceback)",
                      markup=False)
            raise typer.Exit(1)

    return wrapper


def emit_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, sort_keys=True) + "\n")


def load(source: str, map_path: Optional[str]):
    from gspnr_cli.io import load_net
    return load_net(source, map_path)


def progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), console=err, transient=True, disable=not err.is_terminal)


def resolve_policies(bar, specs: list[str], net, on_missing: Optional[str], allow_wait: bool, max_states: int):
    """``--policy`` specs resolved to controllers (:func:`gspnr_cli.io.policies.load_controllers`),
    exploring with a progress line on ``bar``; returns ``(subjects, task)``."""
    from gspnr_cli.io.policies import load_controllers

    task = bar.add_task("exploring markings", total=None, info="")

    def on_explore(n: int, levels: int) -> None:
        bar.update(task, info=f"{n:,} markings, {levels} levels")

    return load_controllers(specs, net, on_missing, allow_wait=allow_wait, max_states=max_states,
                            progress=on_explore), task
