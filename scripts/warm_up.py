"""Compile, into numba's cache, every kernel `gspnr solve`, `simulate` and `evaluate` run on the
shipped models (models/*.yaml), for the argument types those models give them.

Run by `make`'s set-up (`make demo`, `make test`, `make install`) right after installing, so the
first command a user runs loads kernels from the cache (a few ms each) instead of compiling them
(seconds each). Kernels depend only on argument types (the arrays' dtypes), not on a model's
size, so compiling them on every shipped model covers larger models built the same way. Each
command runs in this process with ``GSPNR_JIT=always`` (every kernel compiled, even for models
small enough to run interpreted); outputs go to a temporary folder. Nothing is downloaded.

    python scripts/warm_up.py            # prints what it compiled and how long it took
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

# models that are large (10^5 markings): solved only, with the objectives `make reproduce` uses
LARGE = ("inspect_once", "solar_farm")
# finite-mission objectives, on a small model: name -> extra solve arguments
GOALS = (("probability", "--until", "L3 >= 1"), ("time", "--until", "L3 >= 1"),
         ("total", "--until", "L3 >= 1"))


def _commands(model: Path, tmp: Path) -> list[list[str]]:
    """The commands run on one model (solve, then simulate and evaluate with its policy)."""
    m, d, a = str(model), str(tmp / "d.npz"), str(tmp / "a.npz")
    cmds = [["solve", m, "-o", d], ["solve", m, "--objective", "average", "-o", a]]
    if model.stem in LARGE:
        return cmds + [["solve", m, "--untimed", "-o", str(tmp / "u.npz")]]
    cmds += [["simulate", m, "-p", a, "-p", "random", "--runs", "4", "--horizon", "200", "--seed", "1",
              "--no-plots", "-o", str(tmp / "sim")],
             ["simulate", m, "-p", d, "--runs", "4", "--horizon", "200", "--seed", "1", "--engine", "net",
              "--no-plots", "-o", str(tmp / "simnet")],
             ["evaluate", m, "-p", a, "-p", "random", "--objective", "average"],
             ["evaluate", m, "-p", d, "--objective", "discounted"],
             ["solve", m, "--method", "policy-iteration", "-o", d],
             ["solve", m, "--objective", "average", "--method", "policy-iteration", "-o", a],
             ["solve", m, "--allow-wait", "-o", d], ["solve", m, "--discount-rate", "0.01", "-o", d]]
    if model.stem == "navigation":
        cmds += [["solve", m, "--objective", objective, *extra, "-o", d] for objective, *extra in GOALS]
    return cmds


def _run(args: list[str]) -> int:
    """One gspnr command in this process, its output dropped; its exit code."""
    from gspnr_cli.cli.app import app

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            return int(app(args, prog_name="gspnr", standalone_mode=False) or 0)  # (the exit code)
        except SystemExit as e:
            return int(e.code or 0)
        except Exception:  # typer's usage errors and the like: the command did not run
            return 1


def main() -> int:
    t0 = time.perf_counter()
    compileall.compile_dir(str(ROOT / "gspnr_cli"), quiet=1)  # .pyc also when PYTHONDONTWRITEBYTECODE is set
    from gspnr_cli import jit

    models = sorted(p for p in (ROOT / "models").glob("*.yaml") if "kind: policy-rules" not in p.read_text())
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        for model in models:
            for args in _commands(model.relative_to(ROOT), Path(tmp)):
                t = time.perf_counter()
                code = _run(args)
                if code != 0:
                    failed.append(" ".join(args))
                if os.environ.get("WARM_UP_VERBOSE"):
                    print(f"{time.perf_counter() - t:6.1f} s  exit {code}  gspnr {' '.join(args)}", flush=True)
    st = jit.stats()
    print(f"warm-up: {len(st['compiled'])} kernels compiled ({st['compile']:.1f} s), {len(st['loaded'])} loaded "
          f"from numba's cache, in {time.perf_counter() - t0:.1f} s")
    for f in failed:  # a model the commands refuse: its kernels are simply not warmed
        print(f"warm-up: gspnr {f} did not run", file=sys.stderr)
    return 0


if __name__ == "__main__":
    os.chdir(ROOT)
    sys.exit(main())
