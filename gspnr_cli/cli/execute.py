"""The ``execute`` and ``mock-robots`` commands: drive a robot team by a policy (ROS 2 or the
sim backend), and stand-in robots for rehearsals and tests (``docs/execution.md``)."""

from __future__ import annotations

from typing import Literal, Optional

import typer
from rich.table import Table

from gspnr_cli.cli.common import GspnrCommand, MapOpt, check_number, command, emit_json, err, load, out
from gspnr_cli.planning.options import DEFAULT_MAX_STATES

try:  # typer vendors click from 0.2x on (as cli/common.py imports it)
    from typer._click.exceptions import UsageError
except ImportError:  # pragma: no cover
    from click.exceptions import UsageError  # type: ignore[no-redef]

_ROS_ARGS = "gspnr.ros_args"


class ExecuteCommand(GspnrCommand):
    """``gspnr execute``: ROS's own ``--ros-args ... [--]`` blocks are taken off the command line
    before the options are parsed (their ``-p``, ``-r`` are not gspnr's) and handed to the ROS 2
    backend (``rclpy.init()``, which names a bad one in one line). A block runs to ``--`` or the
    end: a long option of gspnr's inside one is refused as a usage error naming it."""

    def parse_args(self, ctx, args):
        from gspnr_cli.execution.rosenv import split_ros_args

        rest, ros_args = split_ros_args(list(args))
        ours = _gspnr_option_in(self, ros_args)
        if ours is not None:
            raise UsageError(f"--ros-args: {ours!r} is a gspnr option, not a ROS argument (ROS arguments run to "
                             f"the end or to '--'): put it before --ros-args, or end the ROS arguments with --",
                             ctx=ctx)
        ctx.meta[_ROS_ARGS] = ros_args
        return super().parse_args(ctx, rest)


def _gspnr_option_in(command, ros_args: list[str]) -> str | None:
    """The first of ``ros_args`` that is one of ``command``'s long options (``--log``,
    ``--log=FILE``): a gspnr option written after ``--ros-args`` without a closing ``--``."""
    names = {o for p in command.params for o in (*p.opts, *p.secondary_opts) if o.startswith("--")}
    return next((a for a in ros_args if a.split("=", 1)[0] in names), None)


@command
def execute(ctx: typer.Context,
            source: str = typer.Argument(..., help="net.json, net, or mission file."),
            map_path: Optional[str] = MapOpt,
            policy: str = typer.Option(..., "--policy", "-p", metavar="SPEC",
                                       help="policy.npz, a rules file, a planner file, random or first."),
            config: str = typer.Option(..., "--config", "-c", metavar="FILE",
                                       help="The execution config (kind: execution)."),
            log: Optional[str] = typer.Option(None, "--log", metavar="FILE",
                                              help="The run log to write (JSON Lines; must not exist)."),
            resume: Optional[str] = typer.Option(None, "--resume", metavar="FILE",
                                                 help="Continue the run of this log (appends to it)."),
            backend: Literal["ros2", "sim"] = typer.Option(
                "ros2", "--backend", help="ros2 (action servers) or sim (simulated robots)."),
            time_scale: float = typer.Option(1.0, "--time-scale", help="Model time units per wall second "
                                             "(sim: 0 = as fast as possible)."),
            durations: Optional[str] = typer.Option(None, "--durations", metavar="FILE",
                                                    help="sim: activity durations file."),
            seed: Optional[int] = typer.Option(None, "--seed", help="Seed of decisions, switches and clocks."),
            on_missing: Optional[Literal["error", "random", "wait"]] = typer.Option(
                None, "--on-missing", help="A marking the policy does not cover (default: error)."),
            max_time: Optional[float] = typer.Option(None, "--max-time", help="Stop at this model time."),
            max_decisions: Optional[int] = typer.Option(None, "--max-decisions", help="Stop after this many decisions."),
            until: Optional[str] = typer.Option(None, "--until", help="Stop when this marking predicate holds."),
            server_timeout: float = typer.Option(10.0, "--server-timeout", help="Wall seconds to wait for the "
                                                 "action servers before the run."),
            domain_id: Optional[int] = typer.Option(None, "--domain-id", help="ros2: ROS_DOMAIN_ID (default: the "
                                                    "environment's)."),
            cancel_wait: float = typer.Option(5.0, "--cancel-wait", help="ros2: wall seconds a cancelled goal may "
                                              "take to end before it counts as lost."),
            use_sim_time: bool = typer.Option(False, "--use-sim-time", help="ros2: model time follows /clock "
                                              "(rosgraph_msgs/Clock; --time-scale units per simulated second)."),
            reject: float = typer.Option(0.0, "--reject", help="sim: probability that a goal is rejected."),
            abort: float = typer.Option(0.0, "--abort", help="sim: probability that a goal aborts."),
            hang: list[str] = typer.Option([], "--hang", help="sim: servers (globs) whose goals never end."),
            max_states: int = typer.Option(DEFAULT_MAX_STATES, "--max-states", help="random, first and rules "
                                           "files past this many markings (and planner files always) decide "
                                           "on the net alone, marking by marking."),
            json_out: bool = typer.Option(False, "--json", help="Print the run's summary as JSON on stdout."),
            ) -> None:
    """Drive the robots by a policy: goals to ROS 2 action servers (or simulated robots), a run log.

    ros2: ROS arguments go last, after --ros-args: the node's name and namespace
    (-r __node:=NAME -r __ns:=/NS) and its parameters (-p lost_after:=10, cancel_wait, feedback,
    feedback_interval, use_sim_time; docs/execution.md)."""
    from gspnr_cli.execution.session import SessionOptions, execute as run_session

    ros_args = tuple(ctx.meta.get(_ROS_ARGS, ()))

    options = SessionOptions(backend=backend, log=log, resume=resume, time_scale=time_scale, seed=seed,
                             on_missing=on_missing, max_time=max_time, max_decisions=max_decisions, until=until,
                             server_timeout=server_timeout, domain_id=domain_id, cancel_wait=cancel_wait,
                             use_sim_time=use_sim_time, ros_args=ros_args, durations=durations, reject=reject,
                             abort=abort, hang=tuple(hang), max_states=max_states)
    options.check()
    check_number("--time-scale", time_scale, ge=0.0)
    check_number("--max-time", max_time, gt=0.0)
    check_number("--server-timeout", server_timeout, gt=0.0)
    check_number("--reject", reject, ge=0.0, le=1.0)
    check_number("--abort", abort, ge=0.0, le=1.0)
    check_number("--max-decisions", max_decisions, ge=0)
    check_number("--cancel-wait", cancel_wait, gt=0.0)
    check_number("--max-states", max_states, ge=1)
    net = load(source, map_path)
    result = run_session(net, policy, config, options,
                         on_warning=lambda w: err.print(f"warning: {w}", markup=False))
    _print(result, net, backend, json_out)
    if result.exit_code:
        raise typer.Exit(result.exit_code)


execute.command_class = ExecuteCommand


def _print(result, net, backend: str, json_out: bool) -> None:
    """The run's summary on stdout: JSON (``--json``), else a table."""
    if json_out:
        emit_json(result.summary())
        return
    res = result.run
    t = Table(title=f"execute {net.name or ''} ({backend})", show_header=False, title_justify="left")
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("stopped", res.reason + (f": {res.message}" if res.message else ""))
    t.add_row("model time", f"{res.time:,.3f}")
    t.add_row("decisions, firings", f"{res.decisions:,}, {res.firings:,}")
    t.add_row("goals", ", ".join(f"{k} {v:,}" for k, v in sorted(res.goals.items())) or "none")
    t.add_row("reward", f"{res.reward:.6g}" + (f" ({res.reward / res.time:.6g} per time unit)" if res.time > 0 else ""))
    t.add_row("robots", ", ".join(f"{k} at {v}" for k, v in res.robot_place.items()))
    t.add_row("log", result.log)
    out.print(t, markup=False)


@command
def mock_robots(config: str = typer.Argument(..., help="An execution config: one server per robot and activity."),
                time_scale: float = typer.Option(1.0, "--time-scale", help="Model time units per wall second."),
                reject: float = typer.Option(0.0, "--reject", help="Probability that a goal is rejected."),
                abort: float = typer.Option(0.0, "--abort", help="Probability that a goal aborts."),
                hang: list[str] = typer.Option([], "--hang", help="Servers (globs over the full or last name) "
                                               "whose goals never end until cancelled."),
                default_mean: float = typer.Option(10.0, "--mean", help="Mean duration of goals without an "
                                                   "integer 'order' field (model time)."),
                seed: Optional[int] = typer.Option(None, "--seed"),
                record: Optional[str] = typer.Option(None, "--record", metavar="FILE",
                                                     help="Append every goal event to this "
                                                     "JSON Lines file."),
                domain_id: Optional[int] = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID."),
                net_source: Optional[str] = typer.Option(None, "--net", metavar="FILE",
                                                         help="The net the config is for: serve only "
                                                         "the activities of each robot's class."),
                ) -> None:
    """Stand-in robots: ROS 2 action servers that succeed after a simulated duration; prints 'ready'."""
    from gspnr_cli.execution.mock_robots import MockOptions, MockServer, serve
    from gspnr_cli.execution.config import servers_of_config

    check_number("--time-scale", time_scale, gt=0.0)
    check_number("--mean", default_mean, gt=0.0)
    check_number("--reject", reject, ge=0.0, le=1.0)
    check_number("--abort", abort, ge=0.0, le=1.0)
    plan = None
    if net_source is not None:
        from gspnr_cli.execution.config import load_execution
        from gspnr_cli.planning.reachability import explore

        net = load(net_source, None)
        plan = load_execution(config, net, explore(net))
    servers = [MockServer(server=s, action_type=t, robot=r) for s, t, r in servers_of_config(config, plan)]
    opts = MockOptions(time_scale=time_scale, reject=reject, abort=abort, hang=list(hang), default_mean=default_mean,
                       seed=seed, record=record, domain_id=domain_id)

    def ready() -> None:
        typer.echo("ready")

    serve(servers, opts, ready=ready)
