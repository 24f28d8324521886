"""Explore, build and solve on every model family, against Storm and a scipy baseline (``make bench``).

    .venv/bin/python bench/families.py [--families stress,grid,fms,solar] [--sizes grid=4x3,5x3]
                                       [--no-storm] [--quick]

Families (each size runs in a fresh subprocess, so peak RSS is per size):

- ``stress`` (:mod:`stress_family`, n locations x r robots on a line, the family the first
  solver was tuned on);
- ``grid`` (:mod:`grid_family`, a G x G map, R robots, rewards on many places);
- ``fms`` (:func:`explore_families.fms_net`, a manufacturing cell after Ciardo's FMS: many
  tokens per place, finite servers, priorities, an inhibitor arc, a weight-2 arc, random
  switches, rewards on many places);
- ``parallel`` (:func:`explore_families.parallel_net`, k independent rings side by side: many
  places, few tokens, wide frontiers);
- ``solar`` (``models/solar_farm.yaml``, the seed paper's mission).

Per size: markings, MDP non-zeros, explore / build seconds and markings per second, our
discounted solve (gamma 0.99, epsilon 1e-6, sound bound) and long-run average solve (epsilon
1e-6) with their iterations, Storm's sound model checking of the same properties on the same
MDP at the same guarantee (absolute precision 1e-6; Storm's conversion is not timed), a plain
scipy value iteration (``P @ v`` + ``maximum.reduceat``, the sup-norm stopping rule), and the
peak RSS of explore + build + our two solves (measured before Storm runs; each solve runs as
``gspnr solve`` runs it, with the state space and the MDP alive and no other solution: the
discounted values wait in a temporary file for Storm's check) in GB per million markings
(``GB/M``), and the same above the process's baseline (``base MB``: interpreter,
numpy, scipy and numba loaded, before any model data; ``+GB/M``); ``data GB/M`` is the
resident memory above the baseline as the solvers start (the state space and the MDP, plus
what the allocator kept), and ``peak in`` the stage that set the peak. The last lines say
which targets hold (issue 12): solve <= Storm, exploration >= 2M markings/s, build at least as
fast as exploration, <= 0.4 GB per million markings for explore + build + solve (above the
process's baseline, at every size of 50,000 markings or more); then the peak with the process
included, and per family the figure at its largest size and the slope between its smallest and
largest sizes (what each further million markings costs).

Before the sizes, a warm-up child compiles (or, when numba's cache is warm, loads) the
compiled kernels: its time is printed separately and not counted in any size. In each size's
process, ``jit s`` is numba's import and code-generator start (``gspnr_cli.jit.warm_up``), a
fixed cost a ``gspnr`` process pays once before its first compiled kernel, also kept out of
the stage times; loading each kernel from the cache stays in them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

GAMMA, EPSILON = 0.99, 1e-6
SIZES = {"stress": ["8x4", "12x4"], "grid": ["4x3", "5x3", "4x4"], "fms": ["8", "10", "13"],
         "parallel": ["8x5", "9x5"], "solar": ["-"]}
QUICK = {"stress": ["8x4"], "grid": ["4x3"], "fms": ["8"], "parallel": ["8x5"], "solar": ["-"]}


def make_net(family: str, size: str):
    if family == "stress":
        from stress_family import stress_net

        return stress_net(*map(int, size.split("x")))
    if family == "grid":
        from grid_family import grid_net

        return grid_net(*map(int, size.split("x")))
    if family == "fms":
        from explore_families import fms_net

        return fms_net(int(size))
    if family == "parallel":
        from explore_families import parallel_net

        return parallel_net(*map(int, size.split("x")))
    from gspnr_cli.io import load_net

    return load_net(str(ROOT / "models" / "solar_farm.yaml"))


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak() -> None:
    """Start a new peak-RSS window (Linux: ``/proc/self/clear_refs``; elsewhere the peak is the
    process's)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def current_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def baseline_vi(mdp) -> tuple[float, int]:
    """Plain value iteration: ``r + gamma P v`` and ``maximum.reduceat``, the sup-norm rule."""
    import numpy as np

    t0 = time.perf_counter()
    P, r, starts = mdp.P, mdp.reward, mdp.row_start[:-1]
    v = np.zeros(mdp.n_states)
    threshold = EPSILON * (1.0 - GAMMA) / (2.0 * GAMMA)
    it = 0
    while True:
        it += 1
        new = np.maximum.reduceat(r + GAMMA * (P @ v), starts)
        res = float(np.max(np.abs(new - v)))
        v = new
        if res <= threshold:
            return time.perf_counter() - t0, it


def _spill(solution, file) -> int:
    """Write a solution's values to ``file``; its iterations."""
    import numpy as np

    np.save(file, solution.values)
    return solution.iterations


def child(family: str, size: str, storm: bool) -> dict:
    import numpy as np
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore
    from gspnr_cli.planning.solvers import solve_average, solve_discounted

    from gspnr_cli import jit

    net = make_net(family, size)
    t0 = time.perf_counter()
    jit.warm_up()  # numba's import and code-generator start, paid once per process
    load_s = time.perf_counter() - t0
    base_mb = current_rss_mb()  # interpreter, numpy, scipy, numba: before any model data
    stage_mb = {}

    def timed(name, fn):
        reset_peak()
        t0 = time.perf_counter()
        result = fn()
        seconds = time.perf_counter() - t0
        stage_mb[name] = peak_rss_mb()
        return result, seconds

    ss, explore_s = timed("explore", lambda: explore(net))
    mdp, build_s = timed("build", lambda: build_mdp(ss))
    data_mb = current_rss_mb()  # the state space and the MDP, as the solvers start
    # each solve as `gspnr solve` runs it: the state space and the MDP alive, no other solution
    # (the discounted values wait on disk for Storm's check)
    spill = tempfile.TemporaryFile()
    disc_it, disc_s = timed("disc", lambda: _spill(solve_discounted(mdp, gamma=GAMMA, epsilon=EPSILON), spill))
    avg, avg_s = timed("avg", lambda: solve_average(mdp, epsilon=EPSILON))
    out = dict(family=family, size=size, markings=ss.n_states, states=mdp.n_states, nnz=int(mdp.P.nnz),
               load_s=load_s, explore_s=explore_s, build_s=build_s, disc_s=disc_s, disc_it=disc_it, avg_s=avg_s,
               avg_it=avg.iterations, avg_method=avg.method, rss_mb=max(stage_mb.values()), base_mb=base_mb,
               data_mb=data_mb, peak_stage=max(stage_mb, key=stage_mb.get))
    out["scipy_s"], out["scipy_it"] = baseline_vi(mdp)
    if storm:
        from gspnr_cli.interop import storm as sb

        sb.LRA_PRECISION = EPSILON  # Storm's LRA precision is process-wide, absolute
        values, out["storm_disc_s"] = sb.storm_discounted(mdp, GAMMA, True, precision=EPSILON, absolute=True)
        spill.seek(0)
        out["storm_disc_diff"] = float(abs(values - np.load(spill)).max())
        values, out["storm_avg_s"] = sb.storm_average(mdp, True, precision=EPSILON)
        out["storm_avg_diff"] = float(abs(values - avg.values).max())
    return out


def warm_up() -> float:
    """Seconds to compile (cold numba cache) or load (warm) every kernel the sizes run, on a
    small model (the state space's integer widths are those of every family here)."""
    code = ("import sys; sys.path[:0] = [%r, %r]\n"
            "from stress_family import stress_net\n"
            "from gspnr_cli.planning.reachability import explore\n"
            "from gspnr_cli.planning.mdp import build_mdp\n"
            "from gspnr_cli.planning.solvers import solve_average, solve_discounted\n"
            "from explore_families import fms_net\n"
            "for net in (stress_net(3, 2), fms_net(2)):  # fms: deterministic immediate states to fold\n"
            "    mdp = build_mdp(explore(net))\n"
            "    solve_discounted(mdp); solve_average(mdp)\n") % (str(ROOT), str(ROOT / "bench"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "GSPNR_JIT": "always"})
    return time.perf_counter() - t0


def have_stormpy() -> bool:
    try:
        import stormpy  # noqa: F401
    except ImportError:
        return False
    return True


COLS = ["family", "size", "markings", "nnz", "jit s", "expl s", "mark/s", "build s", "disc s", "it", "storm s",
        "ours/storm", "ours/scipy", "avg s", "it", "storm s", "ours/storm", "RSS MB", "GB/M", "base MB", "+GB/M", "data GB/M",
        "peak in"]


def row(d: dict) -> list[str]:
    na = "-"
    ratio = (lambda a, b: f"{d[a] / d[b]:.2f}" if b in d and d[b] > 0 else na)
    return [d["family"], d["size"], str(d["markings"]), str(d["nnz"]), f"{d['load_s']:.2f}", f"{d['explore_s']:.2f}",
            f"{d['markings'] / max(d['explore_s'], 1e-9) / 1e6:.2f}M", f"{d['build_s']:.2f}", f"{d['disc_s']:.2f}",
            str(d["disc_it"]), f"{d['storm_disc_s']:.2f}" if "storm_disc_s" in d else na,
            ratio("disc_s", "storm_disc_s"), ratio("disc_s", "scipy_s"), f"{d['avg_s']:.2f}",
            str(d["avg_it"]) + ("" if d["avg_method"] == "value-iteration" else " (PI)"),
            f"{d['storm_avg_s']:.2f}" if "storm_avg_s" in d else na, ratio("avg_s", "storm_avg_s"),
            f"{d['rss_mb']:.0f}", f"{d['rss_mb'] / 1024 / (d['markings'] / 1e6):.2f}", f"{d['base_mb']:.0f}",
            f"{(d['rss_mb'] - d['base_mb']) / 1024 / (d['markings'] / 1e6):.2f}",
            f"{(d['data_mb'] - d['base_mb']) / 1024 / (d['markings'] / 1e6):.2f}", d["peak_stage"]]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", default=",".join(SIZES))
    ap.add_argument("--sizes", action="append", default=[], help="FAMILY=S1,S2 (e.g. grid=4x3,5x3)")
    ap.add_argument("--no-storm", action="store_true")
    ap.add_argument("--quick", action="store_true", help="one small size per family")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:  # the parent checked for stormpy: importing it here would count in the baseline
        print(json.dumps(child(a.child[0], a.child[1], not a.no_storm)))
        return
    storm = not a.no_storm and have_stormpy()
    sizes = dict(QUICK if a.quick else SIZES)
    for spec in a.sizes:
        fam, _, lst = spec.partition("=")
        sizes[fam] = lst.split(",")
    print(f"discounted (gamma {GAMMA}) and long-run average, epsilon {EPSILON:g}; Storm at absolute precision "
          f"{EPSILON:g}, sound" + ("" if storm else " (stormpy missing: no Storm columns)"))
    print(f"kernel warm-up (compile on a cold numba cache, load on a warm one): {warm_up():.1f} s")
    print(" ".join(f"{c:>10}" for c in COLS), flush=True)
    results = []
    for fam in a.families.split(","):
        for size in sizes[fam]:
            cmd = [sys.executable, __file__, "--child", fam, size] + (["--no-storm"] if not storm else [])
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                print(f"{fam} {size}: failed:\n{p.stderr[-2000:]}")
                continue
            d = json.loads(p.stdout.strip().splitlines()[-1])
            results.append(d)
            print(" ".join(f"{c:>10}" for c in row(d)), flush=True)
            for key, val in (("storm_disc_diff", "disc_s"), ("storm_avg_diff", "avg_s")):
                if key in d and d[key] > 2e-6 * (1 + 1e-3):
                    print(f"  warning: ours and Storm differ by {d[key]:.3g} ({key})")
    summarize(results)


def summarize(results: list[dict]) -> None:
    if not results:
        return

    def verdict(ok: bool) -> str:
        return "PASS" if ok else "FAIL"

    for key, name in (("storm_disc_s", "disc_s"), ("storm_avg_s", "avg_s")):
        rs = [(d[name] / d[key], d) for d in results if key in d]
        if rs:
            worst, d = max(rs, key=lambda x: x[0])
            label = "discounted" if name == "disc_s" else "average"
            print(f"{label}: ours/Storm at most {worst:.2f} ({d['family']} {d['size']}; target <= 1.0): "
                  f"{verdict(worst <= 1.0)}")
    big = [d for d in results if d["markings"] >= 50_000]
    if big:
        rate, d = min(((d["markings"] / d["explore_s"], d) for d in big), key=lambda x: x[0])
        print(f"exploration: at least {rate / 1e6:.2f}M markings/s on sizes >= 50,000 markings "
              f"({d['family']} {d['size']}; target >= 2M): {verdict(rate >= 2e6)}")
        slow = [d for d in big if d["build_s"] > d["explore_s"]]
        print(f"build at least as fast as exploration: {verdict(not slow)}"
              + (" (not on " + ", ".join(f"{d['family']} {d['size']}" for d in slow) + ")" if slow else ""))
        gbm, d = max((((d["rss_mb"] - d["base_mb"]) / 1024 / (d["markings"] / 1e6), d) for d in big),
                     key=lambda x: x[0])
        print(f"memory of explore + build + solve (peak RSS above the process baseline): at most {gbm:.2f} GB "
              f"per million markings ({d['family']} {d['size']}; target <= 0.4): {verdict(gbm <= 0.4)}")
        gbm, d = max(((d["rss_mb"] / 1024 / (d["markings"] / 1e6), d) for d in big), key=lambda x: x[0])
        print(f"peak RSS with the process (interpreter, numpy, scipy, numba): at most {gbm:.2f} GB per million "
              f"markings ({d['family']} {d['size']})")
        for fam in dict.fromkeys(d["family"] for d in big):
            rows = sorted((d for d in big if d["family"] == fam), key=lambda d: d["markings"])
            top = rows[-1]
            name = f"{fam} {top['size']}".rstrip(" -")
            line = (f"  {name} ({top['markings']:,} markings): {top['rss_mb']:.0f} MB with the process, "
                    f"{top['rss_mb'] / 1024 / (top['markings'] / 1e6):.2f} GB/M")
            if len(rows) > 1:  # the cost of each further million markings, fixed costs cancelled
                slope = (top["rss_mb"] - rows[0]["rss_mb"]) / 1024 / ((top["markings"] - rows[0]["markings"]) / 1e6)
                line += f"; {slope:.2f} GB per further million markings from {rows[0]['size']}"
            print(line)


if __name__ == "__main__":
    main()
