"""Discounted solve scaling on the stress family (``make bench``; not part of the test suite).

Per size of :func:`stress_family.stress_net` (n locations, r robots), in a fresh subprocess
(so peak RSS is per size): exploration and MDP build times, our discounted value iteration
(``solve_discounted``, gamma 0.99, epsilon 1e-6: sound bound), Storm's sound discounted
model checking on the same MDP (via :mod:`gspnr_cli.interop.storm`, its default sound
settings; the column is skipped when stormpy is missing; Storm's conversion is not timed), and
a plain scipy value-iteration baseline (``gamma * (P @ v)`` + ``maximum.reduceat``, stopping
when ``2 gamma r / (1 - gamma) <= epsilon`` with ``r`` the sup-norm residual). ``ns/nz/it`` is
our solve time per non-zero and iteration: flat across sizes when the cost is linear in
non-zeros. Peak RSS is the child's ``VmHWM``.

Options: ``--max-markings N`` (default 1e6) drops sizes whose estimated marking count exceeds
N (``--max-markings 3e6`` adds (10, 5), about 2e6 markings: a few minutes, several GB);
``--sizes 5x3,8x4``; ``--no-storm``; ``--no-baseline``; ``--family grid`` (the grid-map family of
:mod:`grid_family`: sizes are ``GxR``, a G x G map and R robots; default sizes 4x3, 5x3, 4x4).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from math import comb
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

SIZES = ((5, 3), (10, 3), (8, 4), (12, 4), (10, 5))
GAMMA, EPSILON = 0.99, 1e-6


def estimate(n: int, r: int) -> int:
    """The family's marking estimate C(k + r - 1, r), k = 5n - 2 (an upper bound in practice)."""
    return comb(5 * n - 2 + r - 1, r)


def baseline_vi(mdp, gamma: float, epsilon: float) -> tuple[float, int]:
    """Plain value iteration: straight ``P @ v`` and ``maximum.reduceat``, the gamma rule."""
    import numpy as np

    t0 = time.perf_counter()
    P, r, starts = mdp.P, mdp.reward, mdp.row_start[:-1]
    v = np.zeros(mdp.n_states)
    threshold = epsilon * (1.0 - gamma) / (2.0 * gamma)
    it = 0
    while True:
        it += 1
        new = np.maximum.reduceat(r + gamma * (P @ v), starts)
        res = float(np.max(np.abs(new - v)))
        v = new
        if res <= threshold:
            break
    return time.perf_counter() - t0, it


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


GRID_SIZES = ((4, 3), (5, 3), (4, 4))


def child(n: int, r: int, storm: bool, baseline: bool, family: str = "stress") -> dict:
    from grid_family import grid_net
    from stress_family import stress_net

    from gspnr_cli.planning.mdp import build_mdp
    from gspnr_cli.planning.reachability import explore
    from gspnr_cli.planning.solvers import solve_discounted

    net = grid_net(n, r) if family == "grid" else stress_net(n, r)
    t0 = time.perf_counter()
    ss = explore(net)
    explore_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    mdp = build_mdp(ss)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = solve_discounted(mdp, gamma=GAMMA, epsilon=EPSILON)
    ours_s = time.perf_counter() - t0
    out = dict(n=n, r=r, **ss.counts(), states=mdp.n_states, choices=mdp.n_choices, nnz=int(mdp.P.nnz),
               explore_s=explore_s, build_s=build_s, ours_s=ours_s, ours_it=sol.iterations,
               bound=sol.bound, v0=float(sol.values[0]))
    if baseline:
        out["scipy_s"], out["scipy_it"] = baseline_vi(mdp, GAMMA, EPSILON)
    if storm:
        from gspnr_cli.interop import storm as sb

        values, seconds = sb.storm_discounted(mdp, GAMMA, True)
        out["storm_s"] = seconds
        out["storm_diff"] = float(abs(values - sol.values).max())
    out["rss_mb"] = peak_rss_mb()
    return out


def have_stormpy() -> bool:
    try:
        import stormpy  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-markings", type=float, default=1e6)
    ap.add_argument("--sizes", help="e.g. 5x3,8x4 (overrides the default list)")
    ap.add_argument("--no-storm", action="store_true")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--family", choices=("stress", "grid"), default="stress")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    storm = not a.no_storm and have_stormpy()
    if a.child:
        n, r = map(int, a.child.split("x"))
        print(json.dumps(child(n, r, storm, not a.no_baseline, a.family)))
        return
    if a.family == "grid":
        sizes = [tuple(map(int, s.split("x"))) for s in a.sizes.split(",")] if a.sizes else list(GRID_SIZES)
        skipped = []
    else:
        sizes = [tuple(map(int, s.split("x"))) for s in a.sizes.split(",")] if a.sizes else \
            [s for s in SIZES if estimate(*s) <= a.max_markings]
        skipped = [s for s in SIZES if not a.sizes and estimate(*s) > a.max_markings]
    cols = ["n,r", "markings", "vanish", "tangible", "choices", "nnz", "expl s", "mark/s", "build s",
            "ours s", "it", "ns/nz/it", "scipy s", "it", "storm s", "ours/storm", "ours/scipy", "RSS MB"]
    print(f"{a.family} family: discounted value iteration, gamma {GAMMA}, epsilon {EPSILON:g}"
          + ("" if storm else " (stormpy missing: no Storm column)"))
    print(" ".join(f"{c:>10}" for c in cols))
    rates, storm_ratios = [], []
    for n, r in sizes:
        cmd = [sys.executable, __file__, "--child", f"{n}x{r}", "--family", a.family] + \
            (["--no-storm"] if not storm else []) + (["--no-baseline"] if a.no_baseline else [])
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            print(f"{n},{r}: failed:\n{p.stderr[-2000:]}")
            continue
        d = json.loads(p.stdout.strip().splitlines()[-1])
        na = "-"
        row = [f"{n},{r}", d["markings"], d["vanishing"], d["tangible"], d["choices"], d["nnz"],
               f"{d['explore_s']:.2f}", f"{d['markings'] / max(d['explore_s'], 1e-9):.0f}", f"{d['build_s']:.2f}",
               f"{d['ours_s']:.2f}", d["ours_it"], f"{1e9 * d['ours_s'] / (d['nnz'] * d['ours_it']):.2f}",
               f"{d['scipy_s']:.2f}" if "scipy_s" in d else na, d.get("scipy_it", na),
               f"{d['storm_s']:.2f}" if "storm_s" in d else na,
               f"{d['ours_s'] / d['storm_s']:.2f}" if "storm_s" in d else na,
               f"{d['ours_s'] / d['scipy_s']:.2f}" if "scipy_s" in d else na,
               f"{d['rss_mb']:.0f}"]
        print(" ".join(f"{str(c):>10}" for c in row), flush=True)
        if d["markings"] >= 100_000:
            rates.append(d["markings"] / max(d["explore_s"], 1e-9))
        if "storm_s" in d:
            storm_ratios.append(d["ours_s"] / d["storm_s"])
        if "storm_diff" in d and d["storm_diff"] > 1e-5 * (1 + abs(d["v0"])):
            print(f"  warning: ours and Storm differ by {d['storm_diff']:.3g}")
    if rates:
        print(f"exploration: at least {min(rates):,.0f} markings/s on the sizes with >= 100,000 markings "
              f"(target >= 1,000,000): {'PASS' if min(rates) >= 1e6 else 'FAIL'}")
    if storm_ratios:
        print(f"solve: ours/Storm at most {max(storm_ratios):.2f} (target <= 1.0): "
              f"{'PASS' if max(storm_ratios) <= 1.0 else 'FAIL'}")
    if skipped:
        print(f"skipped (estimated markings > --max-markings {a.max_markings:g}): "
              + ", ".join(f"{n},{r} (~{estimate(n, r):.2g})" for n, r in skipped))


if __name__ == "__main__":
    main()
