"""The `solve` command: net -> reachable markings -> MDP -> optimal policy.npz."""

from __future__ import annotations

from typing import Literal, Optional

import typer
from rich.table import Table

from gspnr_cli.cli.common import MapOpt, check_number, command, emit_json, err, load, progress
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.options import DEFAULT_EPSILON, DEFAULT_GAMMA, DEFAULT_MAX_STATES, DEFAULT_TOKEN_BOUND


@command
def solve(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
          map_path: Optional[str] = MapOpt,
          output: Optional[str] = typer.Option(None, "--output", "-o", metavar="FILE",
                                               help="Write the policy.npz here ('-': stdout)."),
          objective: Literal["discounted", "total", "average"] = typer.Option(
              "discounted", "--objective", help="What to optimize."),
          gamma: float = typer.Option(DEFAULT_GAMMA, "--gamma", help="Discount per MDP step (discounted), in (0, 1)."),
          epsilon: float = typer.Option(DEFAULT_EPSILON, "--epsilon", help="Bound on the distance of the values from the "
                                                                "optimum (> 0)."),
          minimize: bool = typer.Option(False, "--minimize", help="Minimize instead of maximize."),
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
    check_number("--gamma", gamma, **({"gt": 0.0, "lt": 1.0} if objective == "discounted" else {}))
    check_number("--epsilon", epsilon, gt=0.0)
    check_number("--eta", eta, gt=0.0, note=" (it must also exceed the largest exit rate of the net)")
    check_number("--max-states", max_states, ge=1)
    check_number("--token-bound", token_bound, ge=1)
    net = load(source, map_path)
    with progress() as bar:
        explore_task = bar.add_task("exploring markings", total=None, info="")
        solve_task = bar.add_task("solving", total=None, info="", visible=False)

        def on_explore(n: int, levels: int) -> None:
            bar.update(explore_task, info=f"{n:,} markings, {levels} levels")

        def on_iterate(it: int, residual: float) -> None:
            bar.update(solve_task, visible=True, info=f"iteration {it:,}, residual {residual:.2e}")

        options = SolveOptions(objective=objective, gamma=gamma, epsilon=epsilon, maximize=not minimize,
                               method=method, allow_wait=allow_wait, eta=eta, max_states=max_states,
                               token_bound=token_bound, untimed=untimed)
        result = plan(net, options, on_explore=on_explore, on_iterate=on_iterate)
    if output is not None:
        write_bytes(output, to_bytes(result.policy))
    s = dict(result.summary)
    if output is not None:
        s["output"] = output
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
    obj = s["objective"] + (f" (gamma {s['gamma']:g})" if "gamma" in s else "")
    t.add_row("objective", f"{'maximize' if s['maximize'] else 'minimize'} {obj}, {s['method']}")
    if s.get("untimed"):
        t.add_row("untimed", "solved on the untimed net (MOPN), projected; values are the untimed MDP's")
    t.add_row("value at initial marking", f"{s['value']:.10g}")
    t.add_row("iterations, bound", f"{s['iterations']:,}, {s['bound']:.3g}")
    sec = s["seconds"]
    t.add_row("seconds", f"explore {sec['explore']:.3f}, build {sec['build']:.3f}, solve {sec['solve']:.3f}")
    if output is not None and output != "-":
        t.add_row("policy", output)
    err.print(t, markup=False)
