"""Compose scaling benchmark (``make bench``; not part of the test suite).

Generates, in a temporary directory, linear maps of 250..2000 nodes (node i <-> node i+1,
with durations) and a mission with a navigation edge template and two node action templates
applied at all nodes, with two robots. Times the full in-process compose -- load + validate +
compose + ``net.json`` dumps -- best of 3 per size, and prints a table with the growth ratio
t(2n)/t(n).

Targets: 1000 nodes under 1 s; ratio <= 2.5 (near-linear). Prints PASS/FAIL, always exits 0.
Options: ``--profile N`` prints a cProfile of one compose at N nodes; ``--sizes 250,500``;
``--repeat K`` (best of K); ``--coords`` (nodes with x/y).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gspnr_cli.io import load_net, netjson  # noqa: E402

SIZES = (250, 500, 1000, 2000)
REPEAT = 3
TARGET_SECONDS_1000 = 1.0
TARGET_RATIO = 2.5

MISSION = """\
kind: mission
name: linear_bench
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}
      - {name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}
  vacuum:
    per: node
    places: ["<node>", "Vacuuming_<node>"]
    transitions:
      - {name: "Vacuum_<node>", kind: action, in: ["<node>"], out: ["Vacuuming_<node>"]}
      - {name: "FinishedVacuum_<node>", kind: timed, mean: 30, in: ["Vacuuming_<node>"], out: ["<node>"]}
  mop:
    per: node
    places: ["<node>", "Mopping_<node>"]
    transitions:
      - {name: "Mop_<node>", kind: action, in: ["<node>"], out: ["Mopping_<node>"]}
      - {name: "FinishedMop_<node>", kind: timed, mean: 45, in: ["Mopping_<node>"], out: ["<node>"]}
apply:
  - {template: navigation, edges: all}
  - {template: vacuum, nodes: all}
  - {template: mop, nodes: all}
robots:
  - {at: N0}
  - {at: N%(last)d}
rewards:
  - {transition: "FinishedVacuum_*", value: 10}
  - {transition: "FinishedMop_*", value: 15}
  - {place: "Navigating*", value: -0.1, per_token: true}
"""


def write_case(directory: Path, n: int, coords: bool = False) -> tuple[str, str]:
    """A linear map of ``n`` nodes (in the style of maps/three_rooms.yaml: node names, two-way
    edges with durations; ``coords``: nodes with x/y drawing positions) and the mission."""
    lines = ["kind: map", f"name: linear_{n}"]
    if coords:
        lines += ["nodes:"] + [f"  - {{name: N{i}, x: {i}, y: 0}}" for i in range(n)]
    else:
        lines.append("nodes: [" + ", ".join(f"N{i}" for i in range(n)) + "]")
    lines.append("edges:")
    lines += [f"  - {{from: N{i}, to: N{i + 1}, duration: {5 + i % 7}, two_way: true}}" for i in range(n - 1)]
    map_path = directory / f"linear_{n}.yaml"
    map_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    mission_path = directory / f"mission_{n}.yaml"
    mission_path.write_text(MISSION % {"last": n - 1}, encoding="utf-8")
    return str(mission_path), str(map_path)


def compose_once(mission: str, map_path: str):
    net = load_net(mission, map_path)
    text = netjson.dumps(net)
    return net, text


def expected_size(n: int) -> tuple[int, int]:
    # places: n nodes + 2(n-1) Navigating + n Vacuuming + n Mopping
    # transitions: 2(n-1) Go + 2(n-1) Arrived + 4n (Vacuum, FinishedVacuum, Mop, FinishedMop)
    return n + 2 * (n - 1) + 2 * n, 4 * (n - 1) + 4 * n


def run(sizes=SIZES, repeat=REPEAT, coords: bool = False) -> int:
    rows = []
    with tempfile.TemporaryDirectory(prefix="gspnr-bench-") as tmp:
        for n in sizes:
            mission, map_path = write_case(Path(tmp), n, coords)
            best = cpu = float("inf")
            net = None
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                net, _text = compose_once(mission, map_path)
                best = min(best, time.perf_counter() - t0)
                cpu = min(cpu, time.process_time() - c0)
            assert (net.n_places, net.n_transitions) == expected_size(n), "unexpected net size"
            rows.append((n, net.n_places, net.n_transitions, best, cpu))

    print(f"compose scaling: linear maps{' with node x/y' if coords else ''}, navigation + 2 node "
          f"templates, 2 robots; best of {repeat}")
    print("(seconds: wall clock, which the targets apply to; cpu: process time, for a loaded machine)")
    print(f"{'nodes':>6} {'places':>7} {'transitions':>11} {'seconds':>8} {'t(2n)/t(n)':>10} {'cpu':>7}")
    ratios = []
    times = {n: t for n, _, _, t, _ in rows}
    for n, p, t, s, c in rows:
        ratio = s / times[n // 2] if n % 2 == 0 and n // 2 in times else None
        if ratio is not None:
            ratios.append(ratio)
        print(f"{n:>6} {p:>7} {t:>11} {s:>8.3f} {'' if ratio is None else f'{ratio:.2f}':>10} {c:>7.3f}")

    ok = True
    if 1000 in times:
        good = times[1000] < TARGET_SECONDS_1000
        ok &= good
        print(f"{'PASS' if good else 'FAIL'}: 1000 nodes in {times[1000]:.3f} s "
              f"(target < {TARGET_SECONDS_1000:g} s)")
    if ratios:
        good = max(ratios) <= TARGET_RATIO
        ok &= good
        print(f"{'PASS' if good else 'FAIL'}: max ratio t(2n)/t(n) = {max(ratios):.2f} "
              f"(target <= {TARGET_RATIO:g})")
    print("PASS" if ok else "FAIL")
    return 0


def profile(n: int) -> int:
    with tempfile.TemporaryDirectory(prefix="gspnr-bench-") as tmp:
        mission, map_path = write_case(Path(tmp), n)
        prof = cProfile.Profile()
        prof.enable()
        compose_once(mission, map_path)
        prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(35)
    print(out.getvalue())
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", type=int, metavar="N", help="profile one compose at N nodes")
    ap.add_argument("--sizes", help="comma-separated node counts (default 250,500,1000,2000)")
    ap.add_argument("--coords", action="store_true", help="give map nodes x/y positions (more YAML to parse)")
    ap.add_argument("--repeat", type=int, default=REPEAT, help=f"runs per size, best kept (default {REPEAT})")
    args = ap.parse_args(argv)
    if args.profile:
        return profile(args.profile)
    sizes = tuple(int(x) for x in args.sizes.split(",")) if args.sizes else SIZES
    return run(sizes, max(1, args.repeat), args.coords)


if __name__ == "__main__":
    sys.exit(main())
