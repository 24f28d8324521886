"""What every command shares: the error console, common options, the error-handling decorator,
the checks of option values, the click classes of the commands (help and usage errors), and
the helpers that load nets and resolve ``--policy`` specs. Imports no command module.

Exit codes: 0 ok, 2 bad input or usage, 1 internal error (a bug). Every error is printed as
``error: ...`` lines on stderr, each at most :data:`MAX_MESSAGE` characters.
"""

from __future__ import annotations

import difflib
import functools
import json
import math
import os
import sys
import traceback
from typing import Any, Callable, Optional

import typer
from rich.console import Console
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

from gspnr_cli.errors import GspnrError

err = Console(stderr=True, highlight=False, soft_wrap=True)  # progress, notes, warnings, errors
out = Console(highlight=False, soft_wrap=True)  # results: tables (--json writes stdout itself)

MapOpt = typer.Option(None, "--map", "-m", metavar="FILE",
                      help="Map file for a mission (overrides the mission's 'map:').")
JsonOpt = typer.Option(False, "--json", help="Machine-readable output on stdout.")

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"]}
MAX_MESSAGE = 2000  # characters per error line, as a last resort (messages say less themselves)
MAX_LINES = 50  # error lines of one failure (then how many more)


# --- printing errors ---------------------------------------------------------------------------

def cap(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` on one line, cut to ``limit`` characters with an ellipsis and the full length."""
    text = " ".join(text.splitlines())
    if len(text) <= limit:
        return text
    tail = f" … ({len(text):,} characters in all)"
    return text[:max(0, limit - len(tail))].rstrip() + tail


def fail(e: GspnrError) -> None:
    """Print an input error, one line per problem; a :class:`ParameterError` names its options."""
    lines = e.as_options().splitlines() or ["invalid input"]
    for line in lines[:MAX_LINES]:
        err.print(cap(f"error: {line}"), markup=False)
    if len(lines) > MAX_LINES:
        err.print(f"error: … and {len(lines) - MAX_LINES:,} more errors", markup=False)


def _compile_count() -> int:
    """How many numba kernels this process has compiled so far (0 without numba loaded)."""
    if "gspnr_cli.jit" not in sys.modules:
        return 0
    return len(sys.modules["gspnr_cli.jit"].stats()["compiled"])


def _compile_note(before: int, seconds_before: float) -> None:
    """On stderr, the time this command spent compiling numba kernels missing from the cache
    (never counted in a stage's time; ``make``'s set-up compiles those the shipped models use)."""
    if _compile_count() <= before:
        return
    st = sys.modules["gspnr_cli.jit"].stats()
    n = len(st["compiled"]) - before
    err.print(f"note: compiled {n} numba kernel{'s' * (n != 1)} in {st['compile'] - seconds_before:.1f} s "
              f"(cached: once per machine; not in the stages' times)", markup=False)


def _compile_seconds() -> float:
    return sys.modules["gspnr_cli.jit"].stats()["compile"] if "gspnr_cli.jit" in sys.modules else 0.0


def command(fn: Callable) -> Callable:
    """Turn input errors into one-line messages and exit 2; internal errors into exit 1. A
    command that succeeded after compiling numba kernels says so last (:func:`_compile_note`); a
    failing one prints its error alone (bad input is one line)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        compiled, compile_s = _compile_count(), _compile_seconds()
        try:
            result = fn(*args, **kwargs)
            _compile_note(compiled, compile_s)
            return result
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
            hint = " (set GSPNR_DEBUG=1 for a traceback)"
            err.print(cap(f"internal error: {type(e).__name__}: {e}", MAX_MESSAGE - len(hint)) + hint, markup=False)
            raise typer.Exit(1)

    return wrapper


def strict_json(data: Any) -> Any:
    """``data`` with every non-finite float (NaN, +-inf) replaced by None: strict JSON."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: strict_json(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [strict_json(v) for v in data]
    return data


def emit_json(data: Any) -> None:
    """``data`` as strict JSON on stdout (non-finite numbers as null: never NaN or Infinity)."""
    sys.stdout.write(json.dumps(strict_json(data), indent=2, sort_keys=True, allow_nan=False) + "\n")


def load(source: str, map_path: Optional[str]):
    from gspnr_cli.io import load_net
    return load_net(source, map_path)


def progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), console=err, transient=True, disable=not err.is_terminal)


def progress_info(phase: str, iteration: Optional[int] = None, residual: Optional[float] = None) -> str:
    """The info text of a progress line: ``values: BiCGSTAB (30,000 unknowns), iteration 120,
    residual 3.1e-09`` (iterations and residual as ``solve`` shows them), or the phase alone
    (``stationary distribution: sparse LU factorization (812 unknowns)``)."""
    if iteration is None:
        return phase
    return f"{phase}, iteration {iteration:,}" + (f", residual {residual:.2e}" if residual is not None else "")


def resolve_policies(bar, specs: list[str], net, on_missing: Optional[str], allow_wait: bool, max_states: int,
                     engine: str = "table"):
    """``--policy`` specs resolved to controllers (:func:`gspnr_cli.control.specs.load_subjects`:
    on the enumerated MDP with ``engine='table'``, on the net itself with ``net``, either with
    ``auto``), exploring with a progress line on ``bar``; returns ``(subjects, task)``."""
    from gspnr_cli.control.specs import load_subjects

    task = bar.add_task("exploring markings", total=None, info="")

    def on_explore(n: int, levels: int) -> None:
        bar.update(task, info=f"{n:,} markings, {levels} levels")

    return load_subjects(specs, net, on_missing, allow_wait=allow_wait, max_states=max_states, engine=engine,
                         progress=on_explore), task


# --- checks of option values -------------------------------------------------------------------

def _bound(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _range_text(gt: Optional[float], ge: Optional[float], lt: Optional[float], le: Optional[float]) -> str:
    lo = f"({_bound(gt)}" if gt is not None else f"[{_bound(ge)}" if ge is not None else None
    hi = f"{_bound(lt)})" if lt is not None else f"{_bound(le)}]" if le is not None else None
    if lo and hi:
        return f"in {lo}, {hi}"
    if gt is not None:
        return f"> {_bound(gt)}"
    if ge is not None:
        return f">= {_bound(ge)}"
    if lt is not None:
        return f"< {_bound(lt)}"
    if le is not None:
        return f"<= {_bound(le)}"
    return ""


def check_number(option: str, value: Optional[float], *, gt: Optional[float] = None, ge: Optional[float] = None,
                 lt: Optional[float] = None, le: Optional[float] = None, note: str = "") -> None:
    """Refuse a non-finite ``value`` (NaN, inf) or one outside the bounds given (``None``: not
    given, nothing to check): ``--gamma must be in (0, 1), got 1``, ``--eta must be a finite
    number > 0, got inf``. ``note`` ends the message (e.g. what the bound is for)."""
    if value is None:
        return
    rng = _range_text(gt, ge, lt, le)
    got = f"{value:g}" if isinstance(value, float) else str(value)
    if not math.isfinite(value):
        raise GspnrError(f"{option} must be a finite number{' ' + rng if rng else ''}, got {got}{note}")
    if ((gt is not None and not value > gt) or (ge is not None and not value >= ge)
            or (lt is not None and not value < lt) or (le is not None and not value <= le)):
        raise GspnrError(f"{option} must be {rng}, got {got}{note}")


def human_bytes(n: float) -> str:
    """``1.2 TB``, ``20 GB``, ``512 MB`` (powers of 1000)."""
    unit = "bytes"
    for unit in ("bytes", "kB", "MB", "GB", "TB", "PB", "EB"):
        if n < 1000 or unit == "EB":
            break
        n /= 1000
    return f"{n:.1f} {unit}" if unit != "bytes" and n < 10 else f"{n:.0f} {unit}"


def _read(path: str) -> str:
    with open(path, encoding="ascii") as f:
        return f.read()


def available_memory() -> Optional[int]:
    """Bytes this process may still allocate (``None``: unknown): MemAvailable of /proc/meminfo
    (else the free pages), within the room left under a cgroup v2 memory limit."""
    avail: Optional[int] = None
    try:
        for line in _read("/proc/meminfo").splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            pass
    try:
        limit = _read("/sys/fs/cgroup/memory.max").strip()
        if limit != "max":
            used = int(_read("/sys/fs/cgroup/memory.current"))
            for line in _read("/sys/fs/cgroup/memory.stat").splitlines():
                if line.startswith("file "):  # page cache: reclaimable
                    used -= int(line.split()[1])
                    break
            room = max(0, int(limit) - max(0, used))
            avail = room if avail is None else min(avail, room)
    except (OSError, ValueError, IndexError):
        pass
    return avail


def check_memory(what: str, needed: float, hint: str = "") -> None:
    """Refuse work whose memory, known in advance, exceeds what is available:
    ``--runs 10,000,000,000 x --grid 100: needs about 12 TB of memory, 20 GB available``."""
    avail = available_memory()
    if avail is not None and needed > avail:
        raise GspnrError(f"{what}: needs about {human_bytes(needed)} of memory, {human_bytes(avail)} "
                         f"available{hint}")


# --- usage errors and help ---------------------------------------------------------------------

try:  # typer vendors click from 0.2x on
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover
    import click.exceptions as _cx  # type: ignore[no-redef]


def _or(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def _lower_first(s: str) -> str:
    return s[0].lower() + s[1:] if s[:1].isupper() and not s[1:2].isupper() else s


def _choices(param: Any) -> Optional[list[str]]:
    desc = getattr(param, "type_descriptor", None)
    if desc is None or not desc.is_choice:
        return None
    return [str(getattr(c, "value", c)) for c in desc.choices or ()]


def _element_type(param: Any) -> Any:
    desc = getattr(param, "type_descriptor", None)
    ann = getattr(desc, "annotation", None)
    args = getattr(ann, "__args__", None)
    return args[0] if getattr(ann, "__origin__", None) is list and args else ann


def _raw_value(e: Exception) -> Any:
    """The value the user gave, from the validation error behind a BadParameter (or None)."""
    errors = getattr(e.__cause__, "errors", None)
    try:
        first = errors()[0] if callable(errors) else None
    except Exception:  # noqa: BLE001 - only a nicer message is at stake
        return None
    if not first or "input" not in first:
        return None
    value, loc = first["input"], first.get("loc") or ()
    if isinstance(value, (list, tuple)):
        return value[loc[0]] if loc and isinstance(loc[0], int) and loc[0] < len(value) else None
    return value


def _option_name(param: Any) -> str:
    opts = list(getattr(param, "opts", None) or ())
    return max(opts, key=len) if opts else f"'{getattr(param, 'display_name_raw', param.name)}'"


def _usage_text(e: Exception) -> str:
    if isinstance(e, _cx.NoSuchOption):
        text = f"no such option '{e.option_name}'"
        options = list(e.possibilities or ())
        guess = difflib.get_close_matches(e.option_name, options, n=2, cutoff=0.75) or options[:1]
        if guess:
            text += f" (did you mean {_or([repr(g) for g in guess])}?)"
        return text
    if isinstance(e, _cx.BadParameter) and not isinstance(e, _cx.MissingParameter) and e.param is not None:
        name, value = _option_name(e.param), _raw_value(e)
        got = f", got {value!r}" if isinstance(value, str) else ""
        choices = _choices(e.param)
        if choices:
            return f"{name} must be {_or(choices)}{got}"
        kind = {float: "a number", int: "an integer"}.get(_element_type(e.param))
        if kind and got:
            return f"{name} must be {kind}{got}"
    msg = e.format_message() if hasattr(e, "format_message") else str(e)
    msg, choose, choices = " ".join(msg.split()).partition(". Choose from: ")
    if choose:  # a missing option with choices
        return f"{_lower_first(msg)} (one of {choices.rstrip('.')})"
    head, sep, tail = msg.partition(". Did you mean ")
    text = _lower_first(head.rstrip("."))
    return text + (f" (did you mean {tail.rstrip('?')}?)" if sep else "")


def usage_error_line(e: Exception) -> str:
    """A click usage error as one line: ``error: gspnr solve: no such option '--gama' (did you
    mean '--gamma'?); see 'gspnr solve --help'``."""
    ctx = getattr(e, "ctx", None)
    path = ctx.command_path if ctx is not None else ""
    line = f"{path}: {_usage_text(e)}" if path else _usage_text(e)
    if ctx is not None and ctx.command.get_help_option(ctx) is not None:
        line += f"; see '{path} {max(ctx.help_option_names, key=len)}'"
    return cap(f"error: {line}")


def _metavar(param: Any) -> Optional[str]:
    choices = _choices(param)
    if choices:
        return "[" + "|".join(choices) + "]"
    return {str: "TEXT", int: "INTEGER", float: "FLOAT"}.get(_element_type(param))


class _Help:
    """Help without Python type names: ``--objective [discounted|total|average]``,
    ``--gamma FLOAT``, arguments by name (``SOURCE``); parser errors that know their command."""

    params: list

    def _tidy_params(self) -> None:
        for p in self.params:
            if isinstance(p, TyperArgument) and p.metavar is None:
                p.metavar = p.name.upper()
            elif isinstance(p, TyperOption) and p.metavar is None and not p.is_flag and not p.count:
                p.metavar = _metavar(p)

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)  # type: ignore[misc]
        except _cx.UsageError as e:  # some parser errors know no command: this one
            if e.ctx is None:
                e.ctx, e.cmd = ctx, ctx.command
            raise

    def format_options(self, ctx: Any, formatter: Any) -> None:
        args, opts = [], []
        for p in self.get_params(ctx):  # type: ignore[attr-defined]
            rec = p.get_help_record(ctx)
            if rec is None:
                continue
            if p.param_type_name == "argument":
                args.append((p.metavar + ("..." if p.nargs != 1 else ""), rec[1]))
            else:
                opts.append(rec)
        for title, rows in (("Arguments", args), ("Options", opts)):
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)


class GspnrCommand(_Help, TyperCommand):
    """Every ``gspnr`` command: the help of :class:`_Help`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._tidy_params()


class GspnrGroup(_Help, TyperGroup):
    """The ``gspnr`` application (and its command groups): usage errors as one ``error:`` line
    on stderr with exit code 2, like every other error (help and exit codes otherwise click's)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._tidy_params()

    def format_options(self, ctx: Any, formatter: Any) -> None:
        super().format_options(ctx, formatter)
        self.format_commands(ctx, formatter)

    def main(self, args: Any = None, prog_name: Optional[str] = None, complete_var: Optional[str] = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _cx.NoArgsIsHelpError as e:  # 'gspnr' alone: the help, on stderr
            e.show()
            sys.exit(e.exit_code)
        except _cx.UsageError as e:
            err.print(usage_error_line(e), markup=False)
            sys.exit(2)
        except _cx.ClickException as e:
            msg = e.format_message() if hasattr(e, "format_message") else str(e)
            err.print(cap(f"error: {_lower_first(msg)}"), markup=False)
            sys.exit(e.exit_code)
        except typer.Abort:
            err.print("error: aborted", markup=False)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)
