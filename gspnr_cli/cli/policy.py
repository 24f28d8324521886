"""The `policy` command group: show or query a policy.npz."""

from __future__ import annotations

from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from gspnr_cli.cli.common import JsonOpt, MapOpt, command, emit_json, err, load
from gspnr_cli.errors import GspnrError

policy_app = typer.Typer(help="Show or query a policy.npz.", no_args_is_help=True)
NetOpt = typer.Option(None, "--net", help="Check the policy against this net.")


def _load_policy(path: str, net_path: Optional[str], map_path: Optional[str]):
    from gspnr_cli.planning.policy_file import load as load_policy_file

    pol = load_policy_file(path)
    if net_path is not None:
        pol.check_net(load(net_path, map_path), path)
    return pol


@policy_app.command("show")
@command
def policy_show(policy: str = typer.Argument(..., help="A policy.npz."),
                net: Optional[str] = NetOpt,
                map_path: Optional[str] = MapOpt,
                limit: int = typer.Option(50, "--limit", help="Show at most this many states (0: all)."),
                every: bool = typer.Option(False, "--all", help="Every state, not only those with a choice."),
                by_robot: bool = typer.Option(False, "--by-robot", help="What each robot class does where: per "
                                              "robot place, the actions chosen and in how many decision markings "
                                              "(needs --net; --limit and --all do not apply)."),
                json_out: bool = JsonOpt) -> None:
    """Print marking -> action (and value) for the states where the team decides."""
    if by_robot and net is None:
        raise GspnrError("--by-robot needs --net FILE: a policy.npz holds no robot classes (give the net or "
                         "mission it was solved from)")
    pol = _load_policy(policy, net, map_path)
    if by_robot and _show_by_robot(pol, load(net, map_path), json_out):
        return
    states = list(range(pol.n_states)) if every else pol.decisions().tolist()
    shown = states if limit <= 0 else states[:limit]
    rows = [{"state": s, "marking": pol.marking_str(s), "kind": _kind_name(pol, s),
             "action": pol.action_name(s), "value": float(pol.values[s])} for s in shown]
    if json_out:
        emit_json({"net_id": pol.net_id, "objective": pol.objective, "params": pol.params,
                    "states": pol.n_states, "decision_states": int(len(pol.decisions())),
                    "shown": len(rows), "rows": rows})
        return
    out = Console(highlight=False)
    t = Table(title=f"policy for {pol.net_id[:23]}…  {pol.objective}", title_justify="left")
    for col in ("state", "marking", "action", "value"):
        t.add_column(col, justify="right" if col in ("state", "value") else "left")
    for r in rows:
        marking = r["marking"] + (" (wait copy)" if r["kind"] == "wait copy" else "")
        t.add_row(str(r["state"]), marking, r["action"], f"{r['value']:.6g}")
    out.print(t, markup=False)
    if len(shown) < len(states):
        err.print(f"({len(states) - len(shown):,} more; --limit 0 shows all)", markup=False)


def _show_by_robot(pol, the_net, json_out: bool) -> bool:
    """The robot-terms view; False (after a note) when the net has no robots to show."""
    from gspnr_cli.planning.policy_view import has_robots, robot_view

    if not has_robots(the_net):
        err.print("note: --by-robot: this net was not composed from a mission, so it has no robot classes "
                  "or locations; showing markings", markup=False)
        return False
    view = robot_view(pol, the_net)
    if json_out:
        emit_json({"net_id": pol.net_id, "objective": pol.objective, "params": pol.params,
                   "states": pol.n_states, "by_robot": True, **view.to_dict()})
        return True
    from gspnr_cli.cli.simulate import print_fitted

    groups: list[tuple[str, list[list[str]]]] = []
    for r in view.rows:
        if not groups or groups[-1][0] != r.situation:
            groups.append((r.situation, []))
        groups[-1][1].append([r.action, f"{r.markings:,} of {r.of:,}", f"{r.markings / r.of:.0%}"])
    n = view.decision_states
    if n == 0:
        Console(highlight=False).print("by robot: no marking has a choice (the policy decides nothing)",
                                       markup=False)
        return True
    team = [[a, f"{k:,} of {n:,}", f"{k / n:.0%}"] for a, k in view.team.items()]
    if team:
        groups.append(("team (no robot moved)", team))
    title = f"by robot: {n:,} decision markings, {pol.objective} policy"
    print_fitted(Console(highlight=False), title, [("robot", "left"), ("action", "left"),
                                                   ("markings", "right"), ("share", "right")], groups)
    return True


def _kind_name(pol, s: int) -> str:
    from gspnr_cli.planning.policy import KIND_NAMES
    return KIND_NAMES[int(pol.kind[s])]


@policy_app.command("query")
@command
def policy_query(policy: str = typer.Argument(..., help="A policy.npz."),
                 marking: str = typer.Option(..., "--marking", help="e.g. 'L1=1,NavigatingL1-L2=1' (others 0)."),
                 net: Optional[str] = NetOpt,
                 map_path: Optional[str] = MapOpt,
                 json_out: bool = JsonOpt) -> None:
    """The action the policy takes in one marking."""
    from gspnr_cli.planning.policy import parse_marking

    pol = _load_policy(policy, net, map_path)
    m = parse_marking(marking, pol.places, "--marking")
    s = pol.find(m)
    if s < 0:
        raise GspnrError(f"marking [{marking}] is not reachable in this policy's net")
    r = {"state": s, "marking": pol.marking_str(s), "kind": _kind_name(pol, s), "action": pol.action_name(s),
         "value": float(pol.values[s]), "choices": int(pol.n_choices[s])}
    if json_out:
        emit_json(r)
    else:
        typer.echo(f"{r['marking']} ({r['kind']}) -> {r['action']}  value {r['value']:.6g}")

