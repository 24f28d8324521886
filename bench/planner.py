"""The online planner (docs/planner.md): decision latency, and quality against the exact optimum
and the rules/random baselines, with PASS/FAIL on issue 23's targets, every ratio measured in
this run.

    .venv/bin/python bench/planner.py [--parts latency,budget,exact,large] [--runs 100] [--horizon 500]

- ``latency``: the planner's wall time per planned decision (cache hits excluded) on
  ``models/large/cleaning_grid.yaml`` (20 robots, >= 1e17 markings), ``examples/cleaning_grid_planner.yaml``
  (budget 50 ms): PASS when the median <= 50 ms and the p99 <= 200 ms;
- ``budget``: a planner that always needs more than its budget (``--budgets``, ms): its decisions'
  wall and CPU times; PASS when the wall p99 <= 1.1 x budget + 2 ms;
- ``exact``: where ``gspnr solve --objective average`` is feasible (``models/cleaning_rooms.yaml``,
  the solar farm, ``bench/grid_family.py`` up to 5x3): the optimum, then the planner's long-run
  reward per unit of time, exact (``gspnr_cli.evaluation`` on its decision at every decision
  state) when there are at most ``--exact-decisions`` decision states, else simulated (95% CI);
  PASS when >= 90% of the optimum and >= the base's;
- ``large``: ``models/large/cleaning_grid.yaml``: planner vs the handcrafted rules vs random, ``--runs``
  runs each: PASS when the planner beats both by >= 20% with non-overlapping 95% CIs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from gspnr_cli.control.controllers import uniform  # noqa: E402
from gspnr_cli.control.planner import Planner, planner_controller  # noqa: E402
from gspnr_cli.control.planner_file import load_planner  # noqa: E402
from gspnr_cli.evaluation import evaluate  # noqa: E402
from gspnr_cli.io import load_net  # noqa: E402
from gspnr_cli.planning.planner import solve  # noqa: E402

GRID = ROOT / "models" / "large" / "cleaning_grid.yaml"
GRID_RULES = ROOT / "models" / "large" / "cleaning_grid_rules.yaml"
GRID_PLANNER = ROOT / "examples" / "cleaning_grid_planner.yaml"


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def simulate(net, specs: list[str], runs: int, horizon: float, seed: int = 1) -> dict:
    """``simulate --engine auto`` of ``specs`` through the library: the summary's per-policy part."""
    from gspnr_cli.control.specs import load_subjects
    from gspnr_cli.simulation.experiment import ExperimentOptions, run_experiment

    subjects = load_subjects(specs, net, engine="auto")
    res = run_experiment(net, subjects, ExperimentOptions(runs=runs, horizon=horizon, seed=seed, grid=2))
    return res.summary["policies"]


def planner_file(directory: Path, name: str, **kw) -> str:
    body = {"kind": "planner", "base": "random", "budget_ms": 50, "seed": 1, "rollouts": 64, "batch": 16}
    body.update(kw)
    path = directory / f"{name}.yaml"
    path.write_text("".join(f"{k}: {v}\n" for k, v in body.items()))
    return str(path)


def part_latency(runs: int, horizon: float) -> bool:
    net = load_net(str(GRID))
    from gspnr_cli.control.specs import load_subjects
    from gspnr_cli.simulation.experiment import ExperimentOptions, run_experiment

    sub = load_subjects([str(GRID_PLANNER)], net, engine="net")[0]
    t0 = time.perf_counter()
    res = run_experiment(net, [sub], ExperimentOptions(runs=runs, horizon=horizon, seed=1, grid=2))
    pl = res.summary["policies"][sub.label]["planner"]
    lat = sub.extra["timing"]["latency_ms"]
    ok = lat["median"] <= 50 and lat["p99"] <= 200
    print(f"latency  cleaning_grid 20 robots, {net.n_places} places, {net.n_transitions} transitions: "
          f"{pl['planned']} planned decisions in {runs} runs x {horizon:g}: median {lat['median']:.1f} ms, "
          f"p99 {lat['p99']:.1f} ms, max {lat['max']:.1f} ms, budget {pl['budget_ms']:g} ms cut "
          f"{pl['budget_hits']} ({time.perf_counter() - t0:.0f} s)  {verdict(ok)}", flush=True)
    return ok


def part_budget(budgets: list[float]) -> bool:
    """A planner that always needs more than its budget (64 rollouts x 60 time units per choice)
    on ``cleaning_grid``, one run x 100: the wall time of its decisions (the budget's clock) and
    their CPU time (a second planner on the thread's CPU clock, which a busy machine's other
    processes do not advance). PASS when the wall p99 <= 1.1 x budget + 2 ms."""
    from dataclasses import replace

    from gspnr_cli.control.net_policy import policy_for
    from gspnr_cli.planning import net_step as ns
    from gspnr_cli.simulation.net_engine import simulate_net
    from gspnr_cli.simulation.tables import SimConfig

    net = load_net(str(GRID))
    ok_all = True
    with tempfile.TemporaryDirectory() as d:
        for budget in budgets:
            spec = load_planner(planner_file(Path(d), "tight", base=str(GRID_RULES), budget_ms=budget, rollouts=64,
                                             batch=8, horizon=60), net)
            row = []
            for clock in (time.perf_counter, time.thread_time):
                pl = Planner(spec, net, clock=clock)
                pol = replace(policy_for("rules", net, spec.base_rules), external=True)
                simulate_net(ns.net_tables(net), pol, SimConfig(runs=1, horizon=100.0, seed=1, grid=0),
                             decide=lambda m, run, event, pl=pl: pl.decide(m))
                lat = np.asarray(pl.latencies) * 1000.0
                row.append((np.median(lat), np.quantile(lat, 0.99), lat.max(), pl.stats["budget_hits"], len(lat)))
            (wm, wp, wx, wh, n), (cm, cp, cx, _, _) = row
            ok = wp <= 1.1 * budget + 2.0
            ok_all &= ok
            print(f"budget   cleaning_grid, budget {budget:g} ms, {n} decisions ({wh} cut): wall median {wm:.1f} ms, "
                  f"p99 {wp:.1f}, max {wx:.1f}; CPU median {cm:.1f} ms, p99 {cp:.1f}, max {cx:.1f}  {verdict(ok)}",
                  flush=True)
    return ok_all


def exact_or_simulated(net, spec_path: str, ss, mdp, limit: int, runs: int, horizon: float) -> tuple[float, str]:
    counts = np.diff(mdp.row_start)
    n_dec = int(((counts > 1) & (mdp.state_kind == 1)).sum())
    if n_dec <= limit:
        pl = Planner(load_planner(spec_path, net), net)
        ctl = planner_controller(pl, ss, mdp, "planner")
        return float(evaluate(ss, mdp, ctl, "average").value), \
            f"exact, {n_dec} decision states, {pl.stats['budget_hits']} cut by the budget"
    s = simulate(net, [spec_path], runs, horizon)
    pol = next(iter(s.values()))
    c = pol["reward"]["per_time"]
    half = (c["ci95"][1] - c["ci95"][0]) / 2
    return float(c["mean"]), (f"simulated, {runs} runs x {horizon:g}, +- {half:.3f}, {pol['planner']['planned']} "
                              f"planned, {pol['planner']['budget_hits']} cut by the budget")


INSPECT_RULES = "kind: policy-rules\nname: inspect\nrules:\n  - prefer: ['Inspect_*']\n"


def part_exact(limit: int, runs: int, horizon: float, models: list[str]) -> bool:
    """Per model: the optimum, the base policy's exact value, the planner's. Bases: ``random`` on
    cleaning_rooms and the solar farm; on the grid family, where a random walk earns nothing,
    "inspect where you stand" (one rule), with rollouts long enough to see a trip pay (300) and
    depth 2 (a rollout over the depth-1 planner: at depth 1, 5x3 stops at a site worth 8 whose
    neighbours are all worse, two steps short of the sites worth 10)."""
    from grid_family import grid_net

    from gspnr_cli.control.rules import controller_from_rules
    from gspnr_cli.control.rules_file import load_rules

    nets = {"cleaning_rooms": load_net(str(ROOT / "models" / "cleaning_rooms.yaml")),
            "solar_farm": load_net(str(ROOT / "models" / "solar_farm.yaml"))}
    for g, r in ((3, 2), (4, 2), (5, 3)):
        nets[f"grid {g}x{r}"] = grid_net(g, r)
    ok_all = True
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "inspect.yaml").write_text(INSPECT_RULES)
        for name, net in nets.items():
            if models and name not in models:
                continue
            t0 = time.perf_counter()
            res = solve(net, "average")
            opt = float(res.summary["value"])
            if name.startswith("grid"):
                spec = planner_file(Path(d), "planner", budget_ms=1000, base="inspect.yaml", horizon=300, depth=2)
                base_ctl = controller_from_rules(load_rules(str(Path(d) / "inspect.yaml"), net), res.states, res.mdp)
                base_name = "inspect rules"
            else:
                spec = planner_file(Path(d), "planner", budget_ms=1000)
                base_ctl, base_name = uniform(res.mdp), "random"
            base = float(evaluate(res.states, res.mdp, base_ctl, "average").value)
            value, how = exact_or_simulated(net, spec, res.states, res.mdp, limit, runs, horizon)
            ratio = value / opt if opt else float("nan")
            ok = ratio >= 0.9 and value >= base - 1e-9
            ok_all &= ok
            print(f"exact    {name}: optimum {opt:.4f}, base ({base_name}) {base:.4f}, planner {value:.4f} ({how}): "
                  f"{100 * ratio:.1f}% of the optimum ({time.perf_counter() - t0:.0f} s)  {verdict(ok)}", flush=True)
    return ok_all


def part_large(runs: int, horizon: float) -> bool:
    net = load_net(str(GRID))
    t0 = time.perf_counter()
    s = simulate(net, [str(GRID_PLANNER), str(GRID_RULES), "random"], runs, horizon)
    rows = {k: v["reward"]["per_time"] for k, v in s.items()}
    pl = rows.pop(next(iter(rows)))
    ok = True
    for name, c in rows.items():
        gain = (pl["mean"] - c["mean"]) / abs(c["mean"]) if c["mean"] else float("inf")
        apart = pl["ci95"][0] > c["ci95"][1]
        ok &= gain >= 0.2 and apart
        print(f"large    cleaning_grid: planner {pl['mean']:.4f} [{pl['ci95'][0]:.4f}, {pl['ci95'][1]:.4f}] vs "
              f"{name} {c['mean']:.4f} [{c['ci95'][0]:.4f}, {c['ci95'][1]:.4f}]: {100 * gain:+.1f}%, CIs "
              f"{'apart' if apart else 'overlap'}  {verdict(gain >= 0.2 and apart)}")
    print(f"large    {runs} runs x {horizon:g} each ({time.perf_counter() - t0:.0f} s)")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="latency,budget,exact,large")
    ap.add_argument("--budgets", default="10,50", help="budget: the budgets (ms) of the tight planner")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--horizon", type=float, default=500.0)
    ap.add_argument("--latency-runs", type=int, default=3)
    ap.add_argument("--exact-decisions", type=int, default=3000)
    ap.add_argument("--exact-runs", type=int, default=100)
    ap.add_argument("--exact-horizon", type=float, default=2000.0)
    ap.add_argument("--models", default="", help="exact: only these (comma-separated names)")
    a = ap.parse_args()
    from gspnr_cli import jit

    jit.warm_up()
    parts = a.parts.split(",")
    ok = True
    if "latency" in parts:
        ok &= part_latency(a.latency_runs, a.horizon)
    if "budget" in parts:
        ok &= part_budget([float(b) for b in a.budgets.split(",")])
    if "exact" in parts:
        ok &= part_exact(a.exact_decisions, a.exact_runs, a.exact_horizon, [m for m in a.models.split(",") if m])
    if "large" in parts:
        ok &= part_large(a.runs, a.horizon)
    print(json.dumps({"all": verdict(ok)}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
