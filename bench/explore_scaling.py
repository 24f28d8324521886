"""Exploration and MDP-build speed and memory on several model families (issue 12).

Each case runs in a fresh subprocess (so peak RSS, the child's ``VmHWM``, is per case):
``explore`` then ``build_mdp`` (and, with ``--solve``, ``solve_discounted`` gamma 0.99), timed
separately. Columns: markings, explore seconds and markings/s, build seconds and markings/s,
peak RSS (MB) and GB per million markings.

Cases are ``family:size``: ``grid:GxR`` (bench/grid_family.py), ``stress:NxR``
(bench/stress_family.py), ``solar`` (models/solar_farm.yaml), ``fms:N`` and ``parallel:KxS``
(bench/explore_families.py); ``--wait`` explores with the wait action; ``--warm`` loads numba
and the compiled kernels before the timed part (otherwise their ~0.4 s load and ~50-100 MB are
in the explore column, as in a fresh ``gspnr`` process). Example::

    python bench/explore_scaling.py grid:4x3 grid:5x3 stress:10x3 solar fms:8 parallel:9x5
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def make_net(case: str):
    fam, _, size = case.partition(":")
    nums = [int(x) for x in size.split("x")] if size else []
    if fam == "grid":
        from grid_family import grid_net
        return grid_net(*nums)
    if fam == "stress":
        from stress_family import stress_net
        return stress_net(*nums)
    if fam == "solar":
        from gspnr_cli.io import load_net
        return load_net(str(ROOT / "models" / "solar_farm.yaml"))
    if fam == "fms":
        from explore_families import fms_net
        return fms_net(*nums)
    if fam == "parallel":
        from explore_families import parallel_net
        return parallel_net(*nums)
    raise SystemExit(f"unknown family {fam!r}")


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def child(case: str, wait: bool, solve: bool, warm: bool) -> dict:
    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore

    if warm:  # load numba and the compiled kernels first: times and RSS growth without them
        import os
        os.environ["GSPNR_JIT"] = "always"
        build_mdp(explore(make_net("parallel:2x3"), allow_wait=True))
        del os.environ["GSPNR_JIT"]
    net = make_net(case)
    base = peak_rss_mb()
    t0 = time.perf_counter()
    ss = explore(net, allow_wait=wait)
    explore_s = time.perf_counter() - t0
    explore_rss = peak_rss_mb()
    t0 = time.perf_counter()
    mdp = build_mdp(ss)
    build_s = time.perf_counter() - t0
    build_rss = peak_rss_mb()
    out = dict(case=case, markings=ss.n_states, edges=len(ss.src), nnz=int(mdp.P.nnz), explore_s=explore_s,
               build_s=build_s, base_mb=base, explore_mb=explore_rss, build_mb=build_rss)
    if solve:
        from gspnr_cli.planning.solvers import solve_discounted
        t0 = time.perf_counter()
        solve_discounted(mdp, gamma=0.99, epsilon=1e-6)
        out["solve_s"] = time.perf_counter() - t0
    out["rss_mb"] = peak_rss_mb()
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=["grid:4x3", "grid:5x3", "stress:10x3", "solar", "fms:8",
                                                 "parallel:9x5"])
    ap.add_argument("--wait", action="store_true")
    ap.add_argument("--solve", action="store_true")
    ap.add_argument("--warm", action="store_true", help="load numba and the kernels before timing")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.child, a.wait, a.solve, a.warm)))
        return
    cols = ["case", "markings", "edges", "expl s", "expl M/s", "build s", "build M/s", "base MB", "expl MB",
            "build MB", "peak MB", "GB/M"] + (["solve s"] if a.solve else [])
    print(" ".join(f"{c:>11}" for c in cols))
    for case in a.cases:
        cmd = [sys.executable, __file__, "--child", case] + (["--wait"] if a.wait else []) + \
            (["--solve"] if a.solve else []) + (["--warm"] if a.warm else [])
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            print(f"{case}: failed:\n{p.stderr[-2000:]}")
            continue
        d = json.loads(p.stdout.strip().splitlines()[-1])
        m = d["markings"]
        row = [case, m, d["edges"], f"{d['explore_s']:.3f}", f"{m / d['explore_s'] / 1e6:.2f}",
               f"{d['build_s']:.3f}", f"{m / d['build_s'] / 1e6:.2f}", f"{d['base_mb']:.0f}",
               f"{d['explore_mb']:.0f}", f"{d['build_mb']:.0f}", f"{d['rss_mb']:.0f}",
               f"{d['rss_mb'] / 1024 / (m / 1e6):.2f}"] + ([f"{d['solve_s']:.2f}"] if a.solve else [])
        print(" ".join(f"{str(c):>11}" for c in row), flush=True)


if __name__ == "__main__":
    main()
