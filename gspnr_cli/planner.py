"""From a net to an optimal policy: explore -> build the MDP -> solve, timing each phase.

This is the library behind ``gspnr solve``; it touches no files and no terminal (progress is
reported through callbacks).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable


from gspnr_cli.errors import GspnrError
from gspnr_cli.mdp import MDP, build_mdp
from gspnr_cli.net import Net
from gspnr_cli.policy import Policy, from_solution
from gspnr_cli.reachability import DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND, StateSpace, explore
from gspnr_cli.solvers import METHODS, Solution, solve_average, solve_discounted, solve_total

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
          on_iterate: Callable[[int, float], None] | None = None) -> Result:
    """Optimal policy of ``net`` for ``objective`` (see docs/semantics.md section 5)."""
    if objective not in OBJECTIVES:
        raise GspnrError(f"unknown objective '{objective}' (use {', '.join(OBJECTIVES)})")
    if method not in METHODS:
        raise GspnrError(f"unknown method '{method}' (use {', '.join(METHODS)})")
    if not epsilon > 0:
        raise GspnrError(f"--epsilon must be > 0, got {epsilon:g}")
    if objective == "discounted" and not 0.0 < gamma < 1.0:
        raise GspnrError(f"--gamma must be in (0, 1), got {gamma:g}")
    if eta is not None and not eta > 0:
        raise GspnrError(f"--eta must be > 0, got {eta:g}")
    t0 = time.perf_counter()
    ss = explore(net, allow_wait=allow_wait, max_states=max_states, token_bound=token_bound,
                 progress=on_explore)
    t1 = time.perf_counter()
    mdp = build_mdp(ss, eta=eta)
    t2 = time.perf_counter()
    if objective == "discounted":
        sol = solve_discounted(mdp, gamma=gamma, epsilon=epsilon, maximize=maximize, method=method,
                               progress=on_iterate)
    elif objective == "total":
        sol = solve_total(mdp, maximize=maximize, epsilon=epsilon)
    else:
        sol = solve_average(mdp, maximize=maximize, epsilon=epsilon)
    t3 = time.perf_counter()
    params = {"objective": objective, "maximize": maximize, "epsilon": epsilon, "method": sol.method,
              "allow_wait": allow_wait, "eta": mdp.eta}
    if objective == "discounted":
        params["gamma"] = gamma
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
    return Result(policy, ss, mdp, sol, summary)



__all__ = ["solve", "Result", "OBJECTIVES"]
