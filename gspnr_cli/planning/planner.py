"""From a net to an optimal policy: explore -> build the MDP -> solve, timing each phase.

This is the library behind ``gspnr solve``; it touches no files and no terminal (progress is
reported through callbacks).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Callable

from gspnr_cli import jit
from gspnr_cli.model.net import Net
from gspnr_cli.planning.mdp import MDP, build_mdp
from gspnr_cli.planning.options import OBJECTIVES, SolveOptions
from gspnr_cli.planning.policy import Policy, from_solution
from gspnr_cli.planning.reachability import StateSpace, explore
from gspnr_cli.planning.solvers import Solution, solve_average, solve_discounted, solve_total


@dataclass
class Result:
    """What :func:`solve` returns: the policy and everything it was computed from."""

    policy: Policy
    states: StateSpace
    mdp: MDP
    solution: Solution
    summary: dict[str, Any]


def solve(net: Net, options: SolveOptions | str | None = None, *,
          on_explore: Callable[[int, int], None] | None = None,
          on_iterate: Callable[[int, float], None] | None = None, **settings: Any) -> Result:
    """Optimal policy of ``net`` (docs/semantics.md section 5): explore, build the MDP, solve.

    Parameters
    ----------
    net : Net
        The net to solve.
    options : SolveOptions or str, optional
        How to solve it; a string is the objective (``solve(net, "average")``). Keyword
        ``settings`` override single fields (``solve(net, "average", maximize=False)``).
    on_explore : callable, optional
        Called as ``on_explore(markings, edges)`` while exploring.
    on_iterate : callable, optional
        Called as ``on_iterate(iteration, residual)`` by iterative solvers.

    Returns
    -------
    Result
        The policy, the state space, the MDP, the solution (with its status) and a summary.

    Raises
    ------
    GspnrError
        Settings that cannot be solved (:meth:`SolveOptions.check`), a net too large to explore
        (``max_states``), or an objective the net leaves undefined.

    Notes
    -----
    ``untimed``: the seed paper's MOPN baseline. Solve on :func:`gspnr_cli.planning.untimed.untimed`
    of the net (timed transitions as random ones, no place rewards) and project the policy onto
    this net's MDP (``docs/rules.md``): the policy carries this net's ``net_id``, the untimed
    MDP's values and ``params["untimed"] = True``. Not with ``average`` (the untimed net has
    no time) nor ``allow_wait`` (waiting reaches markings the untimed net does not).

    Example
    -------
    >>> from gspnr_cli import load_net, solve
    >>> result = solve(load_net("models/navigation.yaml"), "average")
    >>> result.solution.converged, round(result.summary["value"], 4)
    (True, 1.25)
    """
    if isinstance(options, str):
        options = SolveOptions(objective=options)
    options = replace(options or SolveOptions(), **settings)
    options.check()
    if options.until is not None:  # refused before any exploration
        from gspnr_cli.model.predicates import parse_predicate

        predicate = parse_predicate(options.until, net.places, "until")
    objective, gamma, epsilon, maximize = options.objective, options.gamma, options.epsilon, options.maximize
    method, allow_wait, eta, untimed = options.method, options.allow_wait, options.eta, options.untimed
    max_states, token_bound = options.max_states, options.token_bound
    jit0 = jit.stats()
    t0 = _clock()
    ss = explore(net, allow_wait=allow_wait, max_states=max_states, token_bound=token_bound,
                 progress=on_explore)
    t1 = _clock()
    mdp = build_mdp(ss, eta=eta)
    t2 = _clock()
    if untimed:
        from gspnr_cli.planning.untimed import project, untimed as untimed_net

        # every marking of the untimed net is vanishing: its cycles are not timeless traps
        uss = explore(untimed_net(net), max_states=max_states, token_bound=token_bound, check_traps=False)
        umdp = build_mdp(uss)
        sol = project(ss, mdp, uss, umdp, _optimize(umdp, objective, gamma, epsilon, maximize, method, on_iterate))
    elif options.within is not None:  # time-bounded reachability: a time-dependent policy
        from gspnr_cli.planning.bounded import solve_bounded
        from gspnr_cli.planning.goals import target_states

        sol = solve_bounded(mdp, target_states(ss.markings, mdp, predicate.holds), options.within, maximize, epsilon,
                            describe=lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]",
                            progress=on_iterate)
    elif options.until is not None:
        from gspnr_cli.planning.goals import solve_goal, target_states

        sol = solve_goal(mdp, target_states(ss.markings, mdp, predicate.holds), objective, maximize, epsilon,
                         describe=lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]")
    elif options.time_rate is not None:
        from gspnr_cli.planning.time_discount import solve_time_discounted

        sol = solve_time_discounted(mdp, options.time_rate, epsilon, maximize, method, progress=on_iterate,
                                    describe=lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]")
        gamma = sol.params["gamma"]
    else:
        sol = _optimize(mdp, objective, gamma, epsilon, maximize, method, on_iterate,
                        describe=lambda s: f"[{net.marking_str(ss.markings[int(mdp.marking[s])]) or '(empty)'}]",
                        transitions=net.transitions)
    t3 = _clock()
    # a discount in time units: gamma is the per-step discount of the timed steps (immediate ones: none)
    time_discount = {k: v for k, v in (("discount_rate", options.time_rate), ("half_life", options.half_life))
                     if v is not None}
    params = {"objective": objective, "maximize": maximize, "epsilon": epsilon, "method": sol.method,
              "allow_wait": allow_wait, "eta": mdp.eta}
    if objective == "discounted":
        params["gamma"] = gamma
        params.update(time_discount)
    if untimed:
        params["untimed"] = True
    if options.until is not None:
        params["until"] = options.until
    if options.within is not None:
        params["within"] = float(options.within)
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
        "seconds": {"explore": round(t1 - t0, 6), "build": round(t2 - t1, 6), "solve": round(t3 - t2, 6),
                    **_jit_seconds(jit0, jit.stats())},
        "compiled_kernels": len(jit.stats()["compiled"]) - len(jit0["compiled"]),
    }
    if objective == "discounted":
        summary["gamma"] = gamma
        summary.update(time_discount)
    if untimed:
        summary["untimed"] = True
    if options.until is not None:
        summary["until"] = options.until
    if options.within is not None:  # the schedule: its intervals and switches
        summary["within"] = float(options.within)
        summary.update({k: sol.params[k] for k in ("switches", "policy_value", "optimum_bound")})
    return Result(policy, ss, mdp, sol, summary)


def _clock() -> float:
    """Seconds of a clock that stops while numba is imported or a kernel loaded or compiled
    (:func:`gspnr_cli.jit.seconds`): the stages' times leave that out."""
    return time.perf_counter() - jit.seconds()


def _jit_seconds(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    """What making compiled kernels cost between two :func:`gspnr_cli.jit.stats`: ``compile``
    (kernels missing from numba's cache), ``jit_load`` (numba's import, loads from its cache)."""
    return {"compile": round(after["compile"] - before["compile"], 6),
            "jit_load": round(after["load"] - before["load"], 6)}


def _optimize(mdp: MDP, objective: str, gamma: float, epsilon: float, maximize: bool, method: str,
              on_iterate: Callable[[int, float], None] | None,
              describe: Callable[[int], str] | None = None,
              transitions: tuple[str, ...] | None = None) -> Solution:
    if objective == "discounted":
        return solve_discounted(mdp, gamma=gamma, epsilon=epsilon, maximize=maximize, method=method,
                                progress=on_iterate)
    if objective == "total":
        return solve_total(mdp, maximize=maximize, epsilon=epsilon, describe=describe, transitions=transitions)
    # describe: an MDP state's marking text, for the messages refusing an undefined optimum
    return solve_average(mdp, maximize=maximize, epsilon=epsilon, method=method, progress=on_iterate,
                         describe=describe)



__all__ = ["solve", "Result", "SolveOptions", "OBJECTIVES"]
