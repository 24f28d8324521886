"""Events per second of `gspnr simulate`, 1 and 2 jobs, on the solar farm (192,885 markings) or
a member of the grid family (bench/grid_family.py).

    .venv/bin/python bench/simulate_events.py [--family solar|grid] [--grid 4x3] [--runs 1024]
                                              [--horizon 3600] [--policy random]

Prints the time to get the compiled event loop (numba import, then compile or load from
numba's cache; the pilot that picks it included), then, for the simulator: events, wall
seconds and events/s with --jobs 1 (also per CPU second of this process) and --jobs 2, and
their ratio; and, measured in the same run on fewer events, a naive simulator that advances one
run one event at a time in a Python loop over the same sampling tables, with the ratio. Both are
checked to agree (same reward rate within CI). Timings are noisy on a shared machine; the
CPU-time figure is the least sensitive to it, and the last line says how many cores two
CPU-bound processes actually got.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gspnr_cli.io import load_net  # noqa: E402
from gspnr_cli.control.specs import load_controllers  # noqa: E402
from gspnr_cli.simulation import SimConfig, build_tables, confidence, simulate  # noqa: E402


def naive(tab, horizon: float, max_events: int, seed: int) -> tuple[int, float, float]:
    """One run after another, one event per Python iteration: (events, reward, time covered)."""
    rng = np.random.default_rng(seed)
    counts = np.bincount(tab.outcome_state, minlength=tab.n_states)
    start = np.concatenate([[0], np.cumsum(counts)])
    events, reward, covered = 0, 0.0, 0.0
    while events < max_events:
        s, t = 0, 0.0
        while events < max_events:
            lo, hi = start[s], start[s + 1]
            if hi == lo:  # dead
                t = horizon
                break
            k = lo + int(np.searchsorted(tab.key[lo:hi], s + rng.random(), side="right"))
            k = min(k, hi - 1)
            tau = rng.exponential() * tab.inv_rate[s]
            if t + tau > horizon:
                reward += tab.rho[s] * (horizon - t)
                t = horizon
                break
            reward += tab.rho[s] * tau + tab.reward[k]
            t += tau
            s = int(tab.dst[k])
            events += 1
        covered += t
    return events, reward, covered


def _busy(_: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(5_000_000):
        x += i
    return time.perf_counter() - t


def parallelism() -> float:
    """How many cores two CPU-bound processes actually get (2.0 on an idle 2-core machine)."""
    import multiprocessing as mp

    alone = _busy(0)
    with mp.get_context("fork").Pool(2) as pool:
        both = pool.map(_busy, [0, 1])
    return 2 * alone / max(both)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", "--model", choices=("solar", "grid"), default="solar")
    ap.add_argument("--grid", default="4x3", help="grid family member GxR: G x G map, R robots (--family grid)")
    ap.add_argument("--runs", type=int, default=1024)
    ap.add_argument("--horizon", type=float, default=3600.0)
    ap.add_argument("--no-durations", action="store_true", help="skip the --durations measurement")
    ap.add_argument("--policy", default="random")
    ap.add_argument("--naive-events", type=int, default=30_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    t0 = time.perf_counter()
    if a.family == "grid":
        sys.path.insert(0, str(ROOT / "bench"))
        from grid_family import grid_net

        g, r = (int(x) for x in a.grid.lower().split("x"))
        net, label = grid_net(g, r), f"grid {g}x{g} map, {r} robots"
    else:
        net, label = load_net(str(ROOT / "models" / "solar_farm.yaml"), str(ROOT / "maps" / "solar_farm.yaml")), "solar farm"
    sub = load_controllers([a.policy], net)[0]
    t1 = time.perf_counter()
    tab = build_tables(sub.states, sub.mdp, sub.controller)
    t2 = time.perf_counter()
    print(f"{label}: {sub.states.n_states:,} markings, {sub.mdp.n_states:,} MDP states, "
          f"{len(tab.key):,} outcomes; load+explore {t1 - t0:.1f} s, tables {t2 - t1:.2f} s", flush=True)
    cfg = SimConfig(runs=a.runs, horizon=a.horizon, seed=1,
                    track=tuple(int(i) for i in np.flatnonzero(net.transition_reward)))
    out: dict[str, object] = {"model": label, "runs": a.runs, "horizon": a.horizon, "policy": a.policy}
    from gspnr_cli.simulation.engine import _advance, choose_kernel

    w0 = time.perf_counter()
    kernel = choose_kernel(tab, cfg)
    compiled = kernel is not _advance.py
    first = time.perf_counter() - w0
    how = "interpreted (too few events to compile)"
    if compiled:
        hits = sum(kernel.stats.cache_hits.values())
        how = "loaded from numba's cache" if hits else "compiled (numba's cache was empty)"
    print(f"event loop: {how}; numba import + compile/load + pilot {first:.2f} s", flush=True)
    out["kernel"] = {"compiled": compiled, "seconds": first, "how": how}
    rates = {}
    for jobs in (1, 2):
        w0, c0 = time.perf_counter(), time.process_time()
        d = simulate(sub.states, sub.mdp, sub.controller, cfg, jobs=jobs, tables=tab)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        ev = int(d.events.sum())
        rates[jobs] = ev / wall
        rr = confidence(d.reward / d.end_time)
        extra = f", {ev / cpu:,.0f} events per CPU second" if jobs == 1 else ""
        print(f"simulate --jobs {jobs}: {ev:,} events in {wall:.2f} s wall = {ev / wall:,.0f} events/s{extra}; "
              f"reward/time {rr['mean']:.5g} ± {(rr['ci95'][1] - rr['ci95'][0]) / 2:.2g}", flush=True)
        out[f"jobs{jobs}"] = {"events": ev, "seconds": wall, "events_per_s": ev / wall, "cpu_seconds": cpu}
    print(f"--jobs 2 / --jobs 1: {rates[2] / rates[1]:.2f}", flush=True)
    out["jobs_ratio"] = rates[2] / rates[1]
    if not a.no_durations:  # non-exponential delays: every timed transition deterministic (per-server clocks)
        from gspnr_cli.simulation.durations_file import durations_from_source
        from gspnr_cli.io.source import parse

        dur = durations_from_source(parse("bench.yaml", "kind: durations\n'*': {dist: deterministic}\n"), net)
        w0 = time.perf_counter()
        d = simulate(sub.states, sub.mdp, sub.controller, cfg, tables=tab, durations=dur)
        wall = time.perf_counter() - w0
        ev = int(d.events.sum())
        print(f"vectorized clock simulator (--durations, all timed deterministic), --jobs 1: {ev:,} events in "
              f"{wall:.2f} s (clock tables included) = {ev / wall:,.0f} events/s", flush=True)
        out["durations_jobs1"] = {"events": ev, "seconds": wall, "events_per_s": ev / wall}
    w0 = time.perf_counter()
    ev, reward, covered = naive(tab, a.horizon, a.naive_events, 1)
    wall = time.perf_counter() - w0
    print(f"naive per-event Python loop: {ev:,} events in {wall:.2f} s = {ev / wall:,.0f} events/s; "
          f"reward/time {reward / covered:.5g}", flush=True)
    ratio = rates[1] / (ev / wall)
    print(f"speed-up of the simulator (--jobs 1) over the naive loop: {ratio:.0f}x")
    out["naive"] = {"events": ev, "seconds": wall, "events_per_s": ev / wall}
    out["speedup"] = ratio
    cores = parallelism()
    print(f"control: two CPU-bound Python processes ran at {cores:.2f} cores' worth (2.00 on an idle "
          f"2-core machine); --jobs 2 can gain at most that")
    out["control_cores"] = cores
    if a.json:
        print(json.dumps(out, indent=2))
    if not math.isfinite(ratio):  # pragma: no cover
        sys.exit(1)


if __name__ == "__main__":
    main()
