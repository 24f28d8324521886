"""The ``gspnr evaluate`` command (part of the CLI layer: registered on :data:`gspnr_cli.cli.app`)."""

from __future__ import annotations

from typing import Any, Literal, Optional

import numpy as np
import typer

from gspnr_cli.cli.common import (JsonOpt, MapOpt, check_number, command, emit_json, load, out, progress,
                                  progress_info, resolve_policies)
from gspnr_cli.cli.options import GammaOpt, MaxStatesOpt, Objective, check_discount
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning.options import time_discount_rate

TOP_THROUGHPUTS = 5  # transitions listed per policy in the table


@command
def evaluate(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
             map_path: Optional[str] = MapOpt,
             policy: list[str] = typer.Option(..., "--policy", "-p", metavar="SPEC",
                                              help="random, first, a policy.npz from 'gspnr solve', or a rules "
                                                   "file (repeatable)."),
             objective: Objective = typer.Option(
                 "discounted", "--objective", help="The value to compute (as gspnr solve: discounted by default; "
                                                   "probability and time need --until)."),
             until: Optional[str] = typer.Option(None, "--until", metavar="PRED",
                                                 help="The target (a marking predicate): probability of reaching "
                                                      "it, expected time (time) or reward (total) until it."),
             within: Optional[float] = typer.Option(None, "--within", metavar="T",
                                                    help="With --objective probability: the probability of "
                                                         "reaching --until within T time units."),
             gamma: Optional[float] = GammaOpt,
             discount_rate: Optional[float] = typer.Option(None, "--discount-rate", metavar="R",
                                                           help="Discount per unit of model time instead of "
                                                                "--gamma (as gspnr solve)."),
             half_life: Optional[float] = typer.Option(None, "--half-life", metavar="H",
                                                       help="The same as --discount-rate ln(2)/H."),
             allow_wait: bool = typer.Option(False, "--allow-wait",
                                             help="Explore with the wait action for random/first/rules (a "
                                                  "policy.npz uses its own setting)."),
             on_missing: Optional[Literal["random", "first", "error"]] = typer.Option(
                 None, "--on-missing", help="Rules files: what decides the markings no rule decides "
                                            "(default: the file's fallback)."),
             solver: Literal["auto", "direct", "iterative"] = typer.Option(
                 "auto", "--solver", help="direct (sparse LU), iterative (BiCGSTAB, checked) or auto."),
             max_states: int = MaxStatesOpt,
             values: bool = typer.Option(False, "--values", help="With --json: also every state's value."),
             json_out: bool = JsonOpt) -> None:
    """Exact value of fixed policies (no sampling): discounted, total, long-run average, or until a
    target (probability, within a time bound too; time; total)."""
    from gspnr_cli.evaluation import check_options
    from gspnr_cli.evaluation import evaluate as run

    # before exploring: every number finite and in range
    gamma = check_discount(gamma, discount_rate, half_life, objective)
    rate = time_discount_rate(discount_rate, half_life)
    check_number("--max-states", max_states, ge=1)
    check_number("--within", within, gt=0.0)
    check_options(objective, gamma, solver)
    if within is not None and (objective != "probability" or until is None):
        raise GspnrError("--within T (a time bound) goes with --objective probability and --until PRED")
    if (until is None and objective in ("probability", "time")) or \
            (until is not None and objective not in ("probability", "time", "total")):
        raise GspnrError("--objective probability and time need --until PRED; --until goes with --objective "
                         "probability, time or total")
    net = load(source, map_path)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate

        parse_predicate(until, net.places)  # refused before any policy is loaded
    results: dict[str, dict[str, Any]] = {}
    evals = []
    with progress() as bar:
        subjects, task = resolve_policies(bar, policy, net, on_missing, allow_wait, max_states)
        for sub in subjects:
            bar.update(task, description=f"evaluating {sub.label}", info="")
            _refuse_missing(sub)
            try:
                ev = run(sub.states, sub.mdp, _controller(sub), objective, gamma=gamma, solver=solver,
                         discount_rate=rate if objective == "discounted" else None, until=until, within=within,
                         progress=lambda phase, it, res: bar.update(task, info=progress_info(phase, it, res)))
            except ParameterError as e:  # still named as options when printed
                raise ParameterError(literal(f"--policy {sub.spec}: ") + e.template, *e.parameters, file=e.file,
                                     line=e.line, col=e.col) from None
            except GspnrError as e:
                raise GspnrError(f"--policy {sub.spec}: {e.message}", e.file, e.line, e.col) from None
            evals.append((sub, ev))
            results[sub.label] = ev.to_dict(values=values)
    if json_out:
        times = {k: v for k, v in (("discount_rate", rate), ("half_life", half_life)) if v is not None}
        goal = {"until": until} if until is not None else {}
        if within is not None:
            goal["within"] = within
        emit_json({"net_id": net.net_id, "objective": objective, **goal, **times, "policies": results})
    else:
        _print_table(net, objective + (f" until {until}" if until is not None else "") +
                     (f" within {within:g}" if within is not None else ""), gamma, evals, rate, half_life)


def _controller(sub):
    """The subject's controller; a time-dependent policy file's own (its choices by time left)."""
    if sub.policy is None or not sub.policy.timed:
        return sub.controller
    from gspnr_cli.control.controllers import from_policy

    return from_policy(sub.policy, sub.states, sub.mdp, sub.label)


def _refuse_missing(sub) -> None:
    """A rules file whose fallback is 'error' must decide every state the controller reaches."""
    if sub.missing_mode != "error" or not sub.controller.missing.any():
        return
    from gspnr_cli.control.rules import missing_error, reachable

    hit = np.flatnonzero(reachable(sub.controller, sub.mdp) & sub.controller.missing)
    if len(hit):
        raise missing_error(sub.rules, sub.states, sub.mdp, int(hit[0]))


def _print_table(net, objective: str, gamma: float, evals, rate=None, half_life=None) -> None:
    from gspnr_cli.cli.simulate import print_fitted

    title = f"evaluate {net.name or ''}  {objective}" + (f" (gamma {gamma:g})" if objective == "discounted" else "")
    if objective == "discounted" and rate is not None:  # gamma per timed step: each policy's eta, in --json
        title = f"evaluate {net.name or ''}  {objective} (discount rate {rate:.6g} per unit of time" + \
            (f", half-life {half_life:g})" if half_life is not None else ")")
    columns = [("policy", "left"),
               ("reward per unit of time" if objective == "average" else "value at initial marking", "right")]
    if objective == "average":
        columns.append(("time tangible/wait/dead", "right"))
    columns += [("classes", "right"), ("seconds", "right")]
    groups = []
    for sub, ev in evals:
        label = sub.label + (f" ({sub.missing_states:,} missing)" if sub.missing_states else "")
        row = [f"{ev.value:.10g}"]
        if objective == "average":
            f = ev.time_fraction
            row.append(f"{f['tangible']:.3f}/{f['wait']:.3f}/{f['dead']:.3f}")
        row += [f"{ev.recurrent_classes:,}", f"{ev.seconds:.3f}"]
        groups.append((label, [row]))
    print_fitted(out, title, columns, groups)
    if objective != "average":
        return
    groups = []
    for sub, ev in evals:
        order = np.argsort(-ev.throughput, kind="stable")[:TOP_THROUGHPUTS]
        rows = [[ev.transitions[i], f"{ev.throughput[i]:.6g}"] for i in order if ev.throughput[i] > 0]
        if rows:
            groups.append((sub.label, rows))
    print_fitted(out, f"top {TOP_THROUGHPUTS} throughputs (firings per unit of time)",
                 [("policy", "left"), ("transition", "left"), ("throughput", "right")], groups)
