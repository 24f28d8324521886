"""From a net to an optimal policy: explore -> build the MDP -> solve, timing each phase.

This is the library behind ``gspnr solve``; it touches no files and no terminal (progress is
reported through callbacks).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable


from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.mdp import MDP, build_mdp
from gspnr_cli.model.net import Net
from gspnr_cli.planning.policy import Policy, from_solution
from gspnr_cli.planning.reachability import DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND, StateSpace, explore
from gspnr_cli.planning.solvers import METHODS, Solution, solve_average, solve_discounted, solve_total

OBJECTIVES = ("discounted", "total", "average")


@dataclass
class Result:
    policy: Policy
    states: StateSpace
    mdp: MDP
    solution: Solution
    summary: dict[str, Any]


def solve(net: Net, objective: str = "discounted", *, gamma: float = 0.99, epsilon: float = 1e-6,
          maximize: bool = True, method: str = "value-iteration", allow_wait: bool = False,
          eta: float | None = None, max_states: int = DEFAULT_MAX_STATES,
          token_bound: int = DEFAULT_TOKEN_BOUND,
          on_explore: Callable[[int, int], None] | None = None,
          on_iterate: Callable[[int, float], None] | None = None, untimed: bool = False) -> Result:
    """Optimal policy of ``net`` for ``objective`` (see docs/semantics.md section 5).

    ``untimed``: the seed paper's MOPN baseline. Solve on :func:`gspnr_cli.planning.untimed.untimed`
    of the net (timed transitions as random ones, no place rewards) and project the policy onto
    this net's MDP (``docs/rules.md``): the policy carries this net's ``net_id``, the untimed
    MDP's values and ``params["untimed"] = True``. Not with ``average`` (the untimed net has
    no time) nor ``allow_wait`` (waiting reaches markings the untimed net does not).
    """
    if objective not in OBJECTIVES:
        raise GspnrError(f"unknown objective '{objective}' (use {', '.join(OBJECTIVES)})")
    if method not in METHODS:
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    if not math.isfinite(epsilon):
        raise GspnrError(f"--epsilon must be a finite number > 0, got {epsilon:g}")
    if not epsilon > 0:
        raise GspnrError(f"--epsilon must be > 0, got {epsilon:g}")
    if not math.isfinite(gamma):
        raise GspnrError(f"--gamma must be a finite number in (0, 1), got {gamma:g}")
    if objective == "discounted" and not 0.0 < gamma < 1.0:
        raise GspnrError(f"--gamma must be in (0, 1), got {gamma:g}")
    if eta is not None and not math.isfinite(eta):
        raise GspnrError(f"--eta must be a finite number > 0, got {eta:g}")
    if eta is not None and not eta > 0:
        raise GspnrError(f"--eta must be > 0, got {eta:g}")
    if untimed and objective == "average":
        raise GspnrError("--untimed: the untimed net has no time, so '--objective average' is undefined "
                         "(use discounted or total)")
    if untimed and allow_wait:
        raise GspnrError("--untimed with --allow-wait: waiting reaches markings the untimed net never "
                         "reaches, where its policy has no decision (drop one of the two)")
    t0 = time.perf_counter()
    ss = explore(net, allow_wait=allow_wait, max_states=max_states, token_bound=token_bound,
                 progress=on_explore)
    t1 = time.perf_counter()
    mdp = build_mdp(ss, eta=eta)
    t2 = time.perf_counter()
    if untimed:
        from gspnr_cli.planning.untimed import project, untimed as untimed_net

        # every marking of the untimed net is vanishing: its cycles are not timeless traps
        uss = explore(untimed_net(net), max_states=max_states, token_bound=token_bound, check_traps=False)
        umdp = build_mdp(uss)
        sol = project(ss, mdp, uss, umdp, _optimize(umdp, objective, gamma, epsilon, maximize, method, on_iterate))
    else:
        sol = _optimize(mdp, objective, gamma, epsilon, maximize, method, on_iterate,
                        describe=lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]")
    t3 = time.perf_counter()
    params = {"objective": objective, "maximize": maximize, "epsilon": epsilon, "method": sol.method,
              "allow_wait": allow_wait, "eta": mdp.eta}
    if objective == "discounted":
        params["gamma"] = gamma
    if untimed:
        params["untimed"] = True
    policy = from_solution(net, ss, mdp, sol, params)
    counts = ss.counts()
    summary = {
        **counts,
        "states": mdp.n_states,
        "choices": mdp.n_choices,
        "nonzeros": int(mdp.P.nnz),
        "decision_states": int(len(mdp.decision_states)),
        "eta": mdp.eta,
        "objective": objective,
        "maximize": maximize,
        "method": sol.method,
        "value": float(sol.values[0]) if len(sol.values) else 0.0,
        "iterations": int(sol.iterations),
        "bound": float(sol.bound),
        "epsilon": epsilon,
        "net_id": net.net_id,
        "seconds": {"explore": round(t1 - t0, 6), "build": round(t2 - t1, 6), "solve": round(t3 - t2, 6)},
    }
    if objective == "discounted":
        summary["gamma"] = gamma
    if untimed:
        summary["untimed"] = True
    return Result(policy, ss, mdp, sol, summary)


def _optimize(mdp: MDP, objective: str, gamma: float, epsilon: float, maximize: bool, method: str,
              on_iterate: Callable[[int, float], None] | None,
              describe: Callable[[int], str] | None = None) -> Solution:
    if objective == "discounted":
        return solve_discounted(mdp, gamma=gamma, epsilon=epsilon, maximize=maximize, method=method,
                                progress=on_iterate)
    if objective == "total":
        return solve_total(mdp, maximize=maximize, epsilon=epsilon)
    # describe: an MDP state's marking text, for the messages refusing an undefined optimum
    return solve_average(mdp, maximize=maximize, epsilon=epsilon, method=method, progress=on_iterate,
                         describe=describe)



__all__ = ["solve", "Result", "OBJECTIVES"]
