"""The `solve` command: net -> reachable markings -> MDP -> optimal policy.npz."""

from __future__ import annotations

from typing import Literal, Optional

import typer
from rich.table import Table

from gspnr_cli.cli.common import MapOpt, check_number, command, emit_json, err, load, out, progress
from gspnr_cli.cli.options import GammaOpt, Objective, check_discount, discount_text
from gspnr_cli.errors import GspnrError, options_text
from gspnr_cli.planning.options import DEFAULT_EPSILON, DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND


@command
def solve(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
          map_path: Optional[str] = MapOpt,
          output: Optional[str] = typer.Option(None, "--output", "-o", metavar="FILE",
                                               help="Write the policy.npz here ('-': stdout)."),
          objective: Objective = typer.Option(
              "discounted", "--objective", help="What to optimize (probability and time need --until; total "
                                                "with --until: the reward until it holds)."),
          until: Optional[str] = typer.Option(None, "--until", metavar="PRED",
                                              help="The target: a marking predicate (docs/rules.md) for "
                                                   "probability, time and total (docs/objectives.md)."),
          within: Optional[float] = typer.Option(None, "--within", metavar="T",
                                                 help="With --objective probability: reach --until within T "
                                                      "time units (the policy depends on the time left)."),
          gamma: Optional[float] = GammaOpt,
          discount_rate: Optional[float] = typer.Option(None, "--discount-rate", metavar="R",
                                                        help="Discount per unit of model time instead of --gamma: "
                                                             "a reward t time units ahead counts exp(-R t)."),
          half_life: Optional[float] = typer.Option(None, "--half-life", metavar="H",
                                                    help="The same as --discount-rate ln(2)/H: a reward H time "
                                                         "units ahead counts half."),
          epsilon: float = typer.Option(DEFAULT_EPSILON, "--epsilon", help="Bound on the distance of the values from the "
                                                                "optimum (> 0)."),
          minimize: bool = typer.Option(False, "--minimize", help="Minimize instead of maximize."),
          maximize: bool = typer.Option(False, "--maximize", help="Maximize (the default, except for --objective "
                                                               "time, which minimizes unless told this)."),
          method: Literal["value-iteration", "policy-iteration"] = typer.Option(
              "value-iteration", "--method", help="Solution method (discounted and average)."),
          allow_wait: bool = typer.Option(False, "--allow-wait", help="Offer a wait action where an action and a timed transition are both enabled."),
          eta: Optional[float] = typer.Option(None, "--eta", help="Uniformization constant, above the largest "
                                              "exit rate of the net's markings (default: that rate + 1)."),
          max_states: int = typer.Option(DEFAULT_MAX_STATES, "--max-states", help="Stop past this many reachable markings."),
          token_bound: int = typer.Option(DEFAULT_TOKEN_BOUND, "--token-bound", help="Stop when a place exceeds this many tokens."),
          untimed: bool = typer.Option(False, "--untimed", help="The MOPN baseline: solve with timed transitions "
                                       "as random ones (weight = rate, no place rewards), project onto this net."),
          json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
          ) -> None:
    """Explore the reachable markings, build the equivalent MDP, and compute an optimal policy."""
    from gspnr_cli.io.files import write_bytes
    from gspnr_cli.planning.policy_file import to_bytes
    from gspnr_cli.planning.planner import SolveOptions, solve as plan

    if json_out and output == "-":
        raise GspnrError("--json prints the summary on stdout: write the policy to a file with -o FILE")
    # before any work: every number finite and in range (--eta > the max exit rate: once it is known)
    gamma = check_discount(gamma, discount_rate, half_life, objective)
    check_number("--epsilon", epsilon, gt=0.0)
    check_number("--eta", eta, gt=0.0, note=" (it must also exceed the largest exit rate of the net)")
    check_number("--max-states", max_states, ge=1)
    check_number("--token-bound", token_bound, ge=1)
    check_number("--within", within, gt=0.0)
    if within is not None and (objective != "probability" or until is None):
        raise GspnrError("--within T (a time bound) goes with --objective probability and --until PRED")
    if minimize and maximize:
        raise GspnrError("--minimize and --maximize: give one of them")
    net = load(source, map_path)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate

        parse_predicate(until, net.places)  # refused before any exploration
    with progress() as bar:
        explore_task = bar.add_task("exploring markings", total=None, info="")
        solve_task = bar.add_task("solving", total=None, info="", visible=False)

        def on_explore(n: int, levels: int) -> None:
            bar.update(explore_task, info=f"{n:,} markings, {levels} levels")

        def on_iterate(it: int, residual: float) -> None:
            bar.update(solve_task, visible=True, info=f"iteration {it:,}, residual {residual:.2e}")

        options = SolveOptions(objective=objective, gamma=gamma, epsilon=epsilon, maximize=maximize or not (minimize or objective == "time"),
                               method=method, allow_wait=allow_wait, eta=eta, max_states=max_states,
                               token_bound=token_bound, untimed=untimed, discount_rate=discount_rate,
                               half_life=half_life, until=until, within=within)
        try:
            result = plan(net, options, on_explore=on_explore, on_iterate=on_iterate)
        except GspnrError as exc:
            from gspnr_cli.planning.reachability import StateLimitError

            if not isinstance(exc, StateLimitError):
                raise
            raise GspnrError(f"{exc.as_options()}, or plan online without the state space: gspnr simulate "
                             f"{source} -p planner.yaml (docs/planner.md)") from None
    if output is not None:
        write_bytes(output, to_bytes(result.policy))
    s = dict(result.summary)
    if output is not None:
        s["output"] = output
    s["warnings"] = [options_text(w) for w in _warnings(net, result, untimed,
                                                        rewards=objective not in ("probability", "time"))]
    for w in s["warnings"]:  # as validate prints them: the file first
        err.print(f"warning: {'<stdin>' if source == '-' else source}: {w}", markup=False)
    if json_out:
        emit_json(s)
        return
    t = Table(title=f"solve {net.name or ''}  {net.net_id[:23]}…", show_header=False, title_justify="left")
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("markings", f"{s['markings']:,} ({s['vanishing']:,} vanishing, {s['tangible']:,} tangible, "
                          f"{s['dead']:,} dead)")
    t.add_row("MDP", f"{s['states']:,} states, {s['choices']:,} choices, {s['nonzeros']:,} non-zeros, "
                     f"{s['decision_states']:,} decision states")
    t.add_row("eta", f"{s['eta']:g}")
    obj = s["objective"] + (f" ({discount_text(s)})" if "gamma" in s else "")
    t.add_row("objective", f"{'maximize' if s['maximize'] else 'minimize'} {obj}, {s['method']}")
    if s.get("until") is not None:
        t.add_row("until", s["until"] + (f", within {s['within']:g}" if s.get("within") is not None else ""))
    if s.get("within") is not None:  # a time-dependent policy: its schedule and its two-sided bound
        t.add_row("schedule", f"{s['switches']:,} switches of choice with the time left, over "
                              f"{s['iterations']:,} intervals")
        t.add_row("bounds", f"{s['policy_value']:.10g} (policy) <= optimum <= {s['optimum_bound']:.10g}"
                  if s["maximize"] else f"{s['optimum_bound']:.10g} <= optimum <= {s['policy_value']:.10g} (policy)")
    if s.get("untimed"):
        t.add_row("untimed", "solved on the untimed net (MOPN), projected; values are the untimed MDP's")
    t.add_row("value at initial marking", f"{s['value']:.10g}")
    t.add_row("iterations, bound", f"{s['iterations']:,}, {s['bound']:.3g}")
    sec = s["seconds"]
    t.add_row("seconds", f"explore {sec['explore']:.3f}, build {sec['build']:.3f}, solve {sec['solve']:.3f}")
    if sec["compile"] or sec["jit_load"]:  # not in the stages' times (gspnr_cli.jit)
        t.add_row("numba", f"compile {sec['compile']:.3f} ({s['compiled_kernels']} kernels, cached for next time), "
                           f"load {sec['jit_load']:.3f}" if sec["compile"] else f"load {sec['jit_load']:.3f}")
    if output is not None and output != "-":
        t.add_row("policy", output)
    (err if output == "-" else out).print(t, markup=False)  # results on stdout, unless the policy is there


def _warnings(net, result, untimed: bool, rewards: bool = True) -> list[str]:
    """The net's structural warnings, its reward warnings decided exactly on the markings the
    solve explored (structurally with --untimed, whose markings are another net's); none about
    rewards for goal objectives (``rewards=False``: probability and time use none)."""
    from gspnr_cli.model.analysis import structural_warnings, warnings
    from gspnr_cli.model.warnings import state_space_warnings
    from gspnr_cli.planning.reachability import TANGIBLE, WAIT_FIRE

    ss = result.states
    if not rewards:
        return warnings(net)
    if untimed or ss.net is not net:
        return structural_warnings(net)
    time_passes = ss.kind == TANGIBLE
    time_passes[ss.src[ss.flag == WAIT_FIRE]] = True
    return warnings(net) + state_space_warnings(net, ss.markings, time_passes, ss.trans, ss.allow_wait)

