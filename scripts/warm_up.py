"""Compile, into numba's cache, every kernel `gspnr solve`, `simulate` and `evaluate` run on the
shipped models (models/*.yaml; the grid of models/large simulated on the net), for the argument
types those models give them.

Run by `make`'s set-up (`make demo`, `make test`, `make install`) right after installing, again
whenever a module with kernels changes (a stamp in .venv), so that the first command a user runs
loads kernels from the cache (a few ms each) instead of compiling them (seconds each). Kernels
depend only on argument types (the arrays' dtypes), not on a model's size, so compiling them on
every shipped model covers larger models built the same way. Each command runs in this process
with ``GSPNR_JIT=always`` (every kernel compiled, even for models small enough to run
interpreted); outputs go to a temporary folder. It also writes the package's ``.pyc`` files
(``compileall``), which Python does not write itself when ``PYTHONDONTWRITEBYTECODE`` is set.
Nothing is downloaded. A command that fails is reported on stderr (its kernels then compile on
first use) without failing the set-up.

    python scripts/warm_up.py            # what it compiled and how long it took
    WARM_UP_VERBOSE=1 python scripts/warm_up.py    # ... and, per command, its time and kernels
"""

from __future__ import annotations

import compileall
import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ["GSPNR_JIT"] = "always"  # before gspnr_cli reads it

# models that are large (10^5 markings): solved (discounted, average) and briefly simulated; not
# `--untimed` (`make reproduce`), which runs the same kernels on the same types (22 s for nothing new)
LARGE = ("inspect_once", "solar_farm")
# finite-mission objectives, on the tutorial's model: extra solve arguments
GOALS = (("--objective", "probability", "--until", "L3 >= 1"), ("--objective", "time", "--until", "L3 >= 1"),
         ("--objective", "total", "--until", "L3 >= 1", "--minimize"))
SHORT = ("--runs", "4", "--horizon", "200", "--seed", "1", "--no-plots")  # a short simulate


def _commands(model: str, tmp: Path) -> list[list[str]]:
    """The commands run on one model (solve, then simulate and evaluate with its policy)."""
    m, d, a = model, str(tmp / "d.npz"), str(tmp / "a.npz")
    cmds = [["solve", m, "-o", d], ["solve", m, "--objective", "average", "-o", a]]
    if Path(m).stem in LARGE:
        return cmds + [["simulate", m, "-p", a, "-p", "random", *SHORT, "-o", str(tmp / "sim")]]
    cmds += [["simulate", m, "-p", a, "-p", "random", *SHORT, "-o", str(tmp / "sim")],
             ["simulate", m, "-p", "random", *SHORT, "--engine", "net", "-o", str(tmp / "simnet")],
             ["evaluate", m, "-p", a, "-p", "random", "--objective", "average"],
             ["evaluate", m, "-p", d, "--objective", "discounted"],
             ["solve", m, "--method", "policy-iteration", "-o", d],
             ["solve", m, "--objective", "average", "--method", "policy-iteration", "-o", a],
             ["solve", m, "--allow-wait", "-o", d], ["solve", m, "--discount-rate", "0.01", "-o", d]]
    if Path(m).stem == "navigation":
        cmds += [["solve", m, *goal, "-o", d] for goal in GOALS]
    return cmds


def _large_commands(tmp: Path) -> list[list[str]]:
    """models/large: too large to enumerate, simulated on the net (as the README does), briefly."""
    grid = "models/large/cleaning_grid.yaml"
    if not (ROOT / grid).exists():
        return []
    return [["simulate", grid, "--engine", "net", "--runs", "4", "--horizon", "50", "--seed", "1", "--no-plots",
             "-p", "random", "-p", "models/large/cleaning_grid_rules.yaml", "-p", "examples/cleaning_grid_planner.yaml",
             "-o", str(tmp / "grid")]]


def _run(args: list[str]) -> tuple[int, str]:
    """One gspnr command in this process: its exit code and the last line it printed on stderr."""
    from gspnr_cli.cli.app import app

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            code = int(app(args, prog_name="gspnr", standalone_mode=False) or 0)  # (the exit code)
        except SystemExit as e:
            code = int(e.code or 0)
        except Exception as e:  # typer's usage errors and the like: the command did not run
            code, err = 1, io.StringIO(f"{type(e).__name__}: {e}")
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return code, (lines[-1] if lines else "")


def _models() -> list[str]:
    """The shipped models that `solve` takes (policy-rules files are not models), relative to ROOT."""
    paths = sorted((ROOT / "models").glob("*.yaml"))
    return [str(p.relative_to(ROOT)) for p in paths if "kind: policy-rules" not in p.read_text()]


def main() -> int:
    t0 = time.perf_counter()
    compileall.compile_dir(str(ROOT / "gspnr_cli"), quiet=1)  # .pyc also when PYTHONDONTWRITEBYTECODE is set
    from gspnr_cli import jit

    verbose, failed = bool(os.environ.get("WARM_UP_VERBOSE")), []
    with tempfile.TemporaryDirectory() as tmp:
        commands = [c for m in _models() for c in _commands(m, Path(tmp))] + _large_commands(Path(tmp))
        for args in commands:
            t, before = time.perf_counter(), jit.stats()
            code, last = _run(args)
            if code != 0:
                failed.append(f"gspnr {' '.join(args)}: exit {code}: {last}")
            if verbose:
                st = jit.stats()
                print(f"{time.perf_counter() - t:6.1f} s  exit {code}  compiled {len(st['compiled']) - len(before['compiled'])}"
                      f" ({st['compile'] - before['compile']:.1f} s)  gspnr {' '.join(args)}", flush=True)
    st = jit.stats()
    print(f"warm-up: {len(st['compiled'])} kernels compiled ({st['compile']:.1f} s), {len(st['loaded'])} loaded "
          f"from numba's cache, {len(commands)} commands in {time.perf_counter() - t0:.1f} s")
    for f in failed:  # a command that did not run: its kernels are not warmed
        print(f"warm-up: {f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    os.chdir(ROOT)
    sys.exit(main())
