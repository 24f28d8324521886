"""Reachability objectives (``solve --until``) against Storm on the same models, in one run (``make bench``).

    .venv/bin/python bench/objectives.py [--models navigation,inspection_team,inspect_once] [--no-storm]
        [--objectives probability,time,total,within] [--within-max-states 10000]

Per model and objective (``Pmax=? [F goal]``, ``Tmin=? [F goal]`` on the Markov automaton,
``Rmin=? [F goal]`` where the rewards have one sign): our solve (graph precomputations, then
policy iteration with exact solves: gspnr_cli/planning/goals.py) and Storm's sound model
checking of the same property on the same model at precision 1e-10 (its conversion not timed),
both in this process; the values must agree within 1e-6 relative, and the line says PASS when
ours takes at most Storm's time (ratio = ours / Storm), FAIL otherwise. ``within``: ``Pmax=?
[F<=T goal]`` on the Markov automaton (T per model: :data:`WITHIN`), ours
(gspnr_cli/planning/bounded.py) and Storm's unif+ both at absolute precision 1e-6, the values
within 2e-6 (the two precisions); by default on models of at most 10,000 states only (on
inspect_once each side takes about 6.5 minutes: ``--within-max-states 200000``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gspnr_cli.io import load_net  # noqa: E402
from gspnr_cli.model.predicates import parse_predicate  # noqa: E402
from gspnr_cli.planning.goals import solve_goal, target_states  # noqa: E402
from gspnr_cli.planning.mdp import build_mdp  # noqa: E402
from gspnr_cli.planning.reachability import explore  # noqa: E402

TARGETS = {"navigation": "L3 >= 1", "cleaning": "Mopping_L2 >= 1", "inspection_team": "r.Photos >= 2",
           "solar_farm": "r.Inspected >= 4", "inspect_once": "r.Inspected >= 4"}
FORMULA = {"probability": 'Pmax=? [F "goal"]', "time": 'Tmin=? [F "goal"]', "total": 'R{"r"}min=? [F "goal"]'}
WITHIN = {"navigation": 2.0, "cleaning": 3.0, "inspection_team": 40.0, "solar_farm": 300.0, "inspect_once": 300.0}
WITHIN_PRECISION = 1e-6
OBJECTIVES = ("probability", "time", "total", "within")


def storm_seconds(mdp, target, what: str, within: float = 0.0) -> tuple[float, float]:
    """Storm's value at the initial state and its model-checking seconds."""
    from stormpy import datastructures as ds
    from stormpy import models

    from gspnr_cli.interop import storm as sb

    labeling = models.StateLabeling(mdp.n_states)
    labeling.add_label("init")
    labeling.add_label_to_state("init", 0)
    labeling.add_label("goal")
    for s in np.flatnonzero(target):
        labeling.add_label_to_state("goal", int(s))
    rewards = models.SparseRewardModel[float](optional_state_action_reward_vector=mdp.reward.tolist())
    comps = models.SparseModelComponents[float](transition_matrix=sb._matrix(mdp), state_labeling=labeling,
                                                reward_models={sb.REWARD_MODEL: rewards})
    if what in ("time", "within"):
        timed = sb.markovian_states(mdp)
        comps.markovian_states = ds.BitVector(mdp.n_states, np.flatnonzero(timed).tolist())
        comps.exit_rates = np.where(timed, mdp.eta, 0.0).tolist()
        model = models.SparseMA[float](comps)
    else:
        model = models.SparseMdp[float](comps)
    formula = f'Pmax=? [F<={within!r} "goal"]' if what == "within" else FORMULA[what]
    r = sb.check(model, formula, mdp.n_states)
    return float(r.values[0]), r.seconds


def _timebounded_precision() -> None:
    """Storm's unif+ precision: a process-wide setting, absolute as our epsilon."""
    from stormpy import developer

    developer.set_from_exploded_string(["--timebounded:precision", repr(WITHIN_PRECISION), "--timebounded:absolute"])


def ours(mdp, target, what: str, within: float) -> float:
    if what == "within":
        from gspnr_cli.planning.bounded import solve_bounded

        return float(solve_bounded(mdp, target, within, True, WITHIN_PRECISION).values[0])
    return float(solve_goal(mdp, target, what, maximize=(what == "probability"), epsilon=1e-10).values[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="navigation,inspection_team,inspect_once")
    ap.add_argument("--no-storm", action="store_true")
    ap.add_argument("--objectives", default=",".join(OBJECTIVES))
    ap.add_argument("--within-max-states", type=int, default=10_000)
    args = ap.parse_args(argv)
    objectives = args.objectives.split(",")
    if "within" in objectives and not args.no_storm:
        _timebounded_precision()
    ok = True
    print(f"{'model':<16} {'objective':<12} {'states':>8} {'ours s':>8} {'Storm s':>8} {'ratio':>7}  value")
    for name in args.models.split(","):
        net = load_net(str(ROOT / "models" / f"{name}.yaml"))
        ss = explore(net)
        mdp = build_mdp(ss)
        target = target_states(ss.markings, mdp, parse_predicate(TARGETS[name], net.places).holds)
        for what in objectives:
            if what == "total" and (mdp.reward < 0).any():
                continue  # Storm's reachability rewards need rewards of one sign
            if what == "within" and mdp.n_states > args.within_max_states:
                print(f"{name:<16} {what:<12} {mdp.n_states:>8,} skipped (past --within-max-states)")
                continue
            t0 = time.perf_counter()
            mine = ours(mdp, target, what, WITHIN[name])
            sec = time.perf_counter() - t0
            line = f"{name:<16} {what:<12} {mdp.n_states:>8,} {sec:>8.3f}"
            if args.no_storm:
                print(f"{line} {'-':>8} {'-':>7}  {mine:.10g}")
                continue
            value, storm = storm_seconds(mdp, target, what, WITHIN[name])
            tol = 2 * WITHIN_PRECISION if what == "within" else 1e-6 * max(1.0, abs(value))
            agree = abs(mine - value) <= tol
            fast = sec <= storm
            ok &= agree and fast
            print(f"{line} {storm:>8.3f} {sec / max(storm, 1e-9):>7.2f}  {mine:.10g} (Storm {value:.10g})"
                  f"  {'PASS' if agree and fast else 'FAIL'}{'' if agree else ' (values differ)'}")
    print("objectives vs Storm:", "PASS" if ok else "FAIL")
    return 0


if __name__ == "__main__":
    sys.exit(main())
