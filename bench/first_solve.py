"""First solves (issue 25): the wall time of ``gspnr solve MODEL -o policy.npz`` of every shipped
model in a fresh process, best of ``--runs``, beside the interpreter's own start (``python -c
pass``) and numpy's import measured in the same run, so that figures from a busy machine can be
read as ratios.

    .venv/bin/python bench/first_solve.py [--runs 3] [--models navigation,solar_farm] [--gspnr CMD]
        [--objective average] [--discount-rate R] [--json]

The shipped models are ``models/*.yaml`` and ``models/*.toml`` that are nets or missions (policy
rules files are skipped). ``--gspnr`` runs another command (e.g. ``"env PYTHONSAFEPATH=1 PYTHONPATH=/tmp/orig
.venv/bin/python -m gspnr_cli"`` for an older tree: without PYTHONSAFEPATH, ``-m`` would find this
checkout's package first). Run it after set-up (``make``: numba's cache is
then warm); a run that compiled kernels says so (``compiled``), and its time is not a first solve's.
Each solve's stage seconds are taken from its ``--json`` summary in one more run (not timed).
Output is captured (not a terminal: no progress display, which a terminal run also draws).
``--objective`` and ``--discount-rate`` are passed to every solve (``make demo``'s first solve is
``--objective average``); a model that refuses the objective (``total`` on a model whose reward
adds up forever) is listed as refused.

Two more lines give the floor every solve stands on: ``gspnr solve models/navigation.yaml`` (23
markings: the interpreter, the imports, composing and writing, no work to speak of) and the
same with ``GSPNR_JIT=always``, which adds numba's start (its import, its code generator's
start, each kernel's load from the cache) and nothing else: a solve that needs compiled
kernels costs at least that.

``--sizes`` solves generated nets of 10^3-10^5 markings instead (bench/grid_family.py,
stress_family.py, explore_families.py: grid maps with several robots, a line of locations,
a manufacturing cell, parallel rings) in each of the three ways ``GSPNR_JIT`` allows:
``auto`` (gspnr's own choice of where numba's start pays), ``never`` (numpy and the
interpreter only) and ``always`` (compiled kernels throughout), and prints ``auto`` over the
better of the other two: how far the choice is from the best fixed one on each net.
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


# (family, size): the nets of --sizes; the choice's constants (gspnr_cli/jit.py, planning/reachability.py,
# planning/bellman.py) were set on the first of each family's sizes and checked on the others
SIZES = [("grid", (3, 2)), ("grid", (4, 2)), ("grid", (5, 2)), ("grid", (3, 3)), ("grid", (6, 2)), ("grid", (4, 3)),
         ("stress", (6, 3)), ("stress", (8, 3)), ("stress", (8, 4)), ("fms", (3,)), ("fms", (5,)), ("fms", (7,)),
         ("parallel", (6, 4)), ("parallel", (7, 5)),
         ("grid", (3, 4)), ("grid", (5, 3)), ("grid", (7, 2)), ("stress", (10, 3)), ("stress", (5, 4)),
         ("fms", (4,)), ("fms", (6,)), ("parallel", (5, 5)), ("parallel", (8, 4))]


def generated_nets(tmp: Path) -> list[tuple[str, Path]]:
    """The --sizes nets as net.json files in ``tmp``."""
    sys.path.insert(0, str(ROOT / "bench"))
    from explore_families import fms_net, parallel_net
    from grid_family import grid_net
    from stress_family import stress_net

    from gspnr_cli.io.netjson import dumps

    make = {"grid": grid_net, "stress": stress_net, "fms": fms_net, "parallel": parallel_net}
    nets = []
    for family, size in SIZES:
        name = f"{family} {'x'.join(map(str, size))}"
        path = tmp / f"{family}_{'x'.join(map(str, size))}.json"
        path.write_text(dumps(make[family](*size)))
        nets.append((name, path))
    return nets


def with_jit(cmd: list[str], mode: str) -> list[str]:
    return ["env", f"GSPNR_JIT={mode}", *cmd]


def sizes(gspnr: list[str], runs: int, as_json: bool, modes: tuple = ("always", "never", "auto")) -> None:
    """--sizes: auto against never and always on the generated nets (``modes``: those run)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "policy.npz")
        for name, path in generated_nets(Path(tmp)):
            markings = json.loads(subprocess.run([*gspnr, "solve", str(path), "-o", out, "--json"], capture_output=True,
                                                 text=True, cwd=ROOT, check=True).stdout)["markings"]
            walls = {mode: best(with_jit([*gspnr, "solve", str(path), "-o", out], mode), runs) for mode in modes}
            rows.append({"net": name, "markings": markings, **{m: r["wall"] for m, r in walls.items()},
                         "compiled": any(r["compiled"] for r in walls.values())})
    if as_json or len(modes) < 3:
        print(json.dumps({"runs": runs, "sizes": rows}, indent=2))
        return
    print(f"{'net':16s} {'markings':>9s} {'always':>7s} {'never':>7s} {'auto':>7s} {'auto/best':>9s}")
    for r in rows:
        note = "  (compiled kernels: run again)" if r["compiled"] else ""
        print(f"{r['net']:16s} {r['markings']:9,d} {r['always']:7.3f} {r['never']:7.3f} {r['auto']:7.3f} "
              f"{r['auto'] / min(r['always'], r['never']):9.2f}{note}")
    ratios = [r["auto"] / min(r["always"], r["never"]) for r in rows]
    total = sum(r["auto"] for r in rows) / sum(min(r["always"], r["never"]) for r in rows)
    print(f"auto/best: median {sorted(ratios)[len(ratios) // 2]:.2f}, worst {max(ratios):.2f}, "
          f"all nets together {total:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--models", default="", help="comma-separated model names (default: every shipped model)")
    ap.add_argument("--gspnr", default="", help="the gspnr command (default: the console script beside python)")
    ap.add_argument("--objective", default="", help="solve's --objective (default: its own, discounted)")
    ap.add_argument("--discount-rate", default="", help="solve's --discount-rate")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--sizes", action="store_true", help="generated nets of 10^3-10^5 markings, auto vs never/always")
    ap.add_argument("--modes", default="always,never,auto", help="--sizes: the GSPNR_JIT modes to run (fewer: JSON)")
    args = ap.parse_args()
    python = sys.executable
    script = Path(python).parent / "gspnr"
    default = [str(script)] if script.exists() else [python, "-m", "gspnr_cli"]
    gspnr = shlex.split(args.gspnr) if args.gspnr else default
    if args.sizes:
        sizes(gspnr, args.runs, args.json, tuple(args.modes.split(",")))
        return
    models = shipped_models()
    if args.models:
        wanted = set(args.models.split(","))
        models = [m for m in models if m.stem in wanted or m.name in wanted]
    with tempfile.TemporaryDirectory() as tmp:
        nav = [*gspnr, "solve", "models/navigation.yaml", "-o", str(Path(tmp) / "policy.npz")]
        base = {"python -c pass": best([python, "-c", "pass"], args.runs),
                "python -c 'import numpy'": best([python, "-c", "import numpy"], args.runs),
                "floor: solve navigation": best(nav, args.runs),
                "+ numba's start (GSPNR_JIT=always)": best(with_jit(nav, "always"), args.runs)}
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
