"""First solves (issue 25): the wall time of ``gspnr solve MODEL -o policy.npz`` of every shipped
model in a fresh process, best of ``--runs``, beside the interpreter's own start (``python -c
pass``) and numpy's import measured in the same run, so that figures from a busy machine can be
read as ratios.

    .venv/bin/python bench/first_solve.py [--runs 3] [--models navigation,solar_farm] [--gspnr CMD]
        [--objective average] [--discount-rate R] [--json]

The shipped models are ``models/*.yaml`` and ``models/*.toml`` that are nets or missions (policy
rules files are skipped). ``--gspnr`` runs another command (e.g. ``"env PYTHONPATH=/tmp/orig
.venv/bin/python -m gspnr_cli"`` for an older tree). Run it after set-up (``make``: numba's cache is
then warm); a run that compiled kernels says so (``compiled``), and its time is not a first solve's.
Each solve's stage seconds are taken from its ``--json`` summary in one more run (not timed).
Output is captured (not a terminal: no progress display, which a terminal run also draws).
``--objective`` and ``--discount-rate`` are passed to every solve (``make demo``'s first solve is
``--objective average``); a model that refuses the objective (``total`` on a model whose reward
adds up forever) is listed as refused.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shipped_models() -> list[Path]:
    """The nets and missions under ``models/`` (not ``models/large``), by name."""
    found = []
    for path in sorted(ROOT.glob("models/*.yaml")) + sorted(ROOT.glob("models/*.toml")):
        text = path.read_text()
        if re.search(r"""^kind\s*[:=]\s*["']?policy-rules""", text, re.M):
            continue
        found.append(path)
    return found


def timed(cmd: list[str]) -> tuple[float, float, subprocess.CompletedProcess]:
    """Wall and CPU (user + system, the child's) seconds of one run of ``cmd`` (one BLAS thread,
    as gspnr sets for itself: numpy's import alone then costs what it costs gspnr)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), proc


def best(cmd: list[str], runs: int) -> dict:
    walls, cpus, compiled = [], [], False
    for _ in range(runs):
        wall, cpu, proc = timed(cmd)
        if proc.returncode == 2 and not walls:  # refused (bad input: here, the objective)
            return {"refused": proc.stderr.strip().splitlines()[-1]}
        if proc.returncode != 0:
            raise SystemExit(f"{shlex.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
        compiled |= "note: compiled" in proc.stderr
        walls.append(wall)
        cpus.append(cpu)
    return {"wall": min(walls), "cpu": min(cpus), "walls": walls, "compiled": compiled}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--models", default="", help="comma-separated model names (default: every shipped model)")
    ap.add_argument("--gspnr", default="", help="the gspnr command (default: the console script beside python)")
    ap.add_argument("--objective", default="", help="solve's --objective (default: its own, discounted)")
    ap.add_argument("--discount-rate", default="", help="solve's --discount-rate")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args()
    python = sys.executable
    script = Path(python).parent / "gspnr"
    default = [str(script)] if script.exists() else [python, "-m", "gspnr_cli"]
    gspnr = shlex.split(args.gspnr) if args.gspnr else default
    models = shipped_models()
    if args.models:
        wanted = set(args.models.split(","))
        models = [m for m in models if m.stem in wanted or m.name in wanted]
    base = {"python -c pass": best([python, "-c", "pass"], args.runs),
            "python -c 'import numpy'": best([python, "-c", "import numpy"], args.runs)}
    start = base["python -c pass"]["wall"]
    flags = (["--objective", args.objective] if args.objective else []) + \
        (["--discount-rate", args.discount_rate] if args.discount_rate else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "policy.npz")
        for model in models:
            rel = str(model.relative_to(ROOT))
            r = best([*gspnr, "solve", rel, *flags, "-o", out], args.runs)
            if "refused" in r:
                rows.append({"model": rel, **r})
                continue
            summary = json.loads(subprocess.run([*gspnr, "solve", rel, *flags, "-o", out, "--json"], capture_output=True,
                                                text=True, cwd=ROOT, check=True).stdout)
            rows.append({"model": rel, "markings": summary["markings"], **r, "ratio": r["wall"] / start,
                         "seconds": summary["seconds"]})
    if args.json:
        print(json.dumps({"runs": args.runs, "flags": flags, "baseline": base, "solves": rows}, indent=2))
        return
    for name, r in base.items():
        print(f"{name:34s} wall {r['wall']:.3f} s  cpu {r['cpu']:.3f} s")
    print(f"{'model':34s} {'markings':>9s} {'wall':>7s} {'cpu':>7s} {'x pass':>7s}  "
          "stages (explore/build/solve, numba load)")
    for r in rows:
        if "refused" in r:
            print(f"{r['model']:34s} refused: {r['refused'][:60]}")
            continue
        sec = r["seconds"]
        note = "  (compiled kernels: not a first solve)" if r["compiled"] else ""
        print(f"{r['model']:34s} {r['markings']:9,d} {r['wall']:7.3f} {r['cpu']:7.3f} {r['ratio']:7.1f}  "
              f"{sec['explore']:.3f}/{sec['build']:.3f}/{sec['solve']:.3f}, {sec['jit_load']:.3f}{note}")


if __name__ == "__main__":
    main()
