"""The ``execute`` and ``mock-robots`` commands: drive a robot team by a policy (ROS 2 or the
sim backend), and stand-in robots for rehearsals and tests (``docs/execution.md``)."""

from __future__ import annotations

import hashlib
import signal
from typing import Literal, Optional

import typer
from rich.table import Table

from gspnr_cli import __version__
from gspnr_cli.cli.common import MapOpt, check_number, command, emit_json, err, load
from gspnr_cli.errors import GspnrError

BACKENDS = ("sim", "ros2")


def _policy_sha(spec: str) -> Optional[str]:
    if spec in ("random", "first"):
        return None
    try:
        with open(spec, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except OSError:
        return None


def _backend(kind: str, net, plan, time_scale: float, durations: Optional[str], seed: Optional[int],
             reject: float, abort: float, hang: list[str], domain_id: Optional[int], resumes: int,
             cancel_wait: float = 5.0):
    if kind == "sim":
        from gspnr_cli.execution.sim import SimBackend

        dur = None
        if durations:
            from gspnr_cli.simulation.durations_file import load_durations

            dur = load_durations(durations, net)
        return SimBackend(durations=dur, transition_index=net.transition_index, time_scale=time_scale, seed=seed,
                          reject=reject, abort=abort, hang=tuple(hang), spawn_key=(resumes,))
    if durations or reject or abort or hang:
        raise GspnrError("--durations, --reject, --abort and --hang simulate robots: they go with --backend sim")
    if time_scale <= 0:
        raise GspnrError("--time-scale must be > 0 with --backend ros2 (real robots run on the wall clock)")
    from gspnr_cli.execution.ros2 import Ros2Backend, feedback_servers

    return Ros2Backend(time_scale=time_scale, domain_id=domain_id, cancel_wait=cancel_wait,
                       feedback=feedback_servers(plan))


def _requests(plan, net) -> list:
    """One goal per robot and activity place of its class: every goal the run can send."""
    out = []
    for robot in plan.robots:
        for p, act in sorted(plan.activities.items()):
            if net.place_class[p] == robot.cls:
                out.append(plan.request(0, robot, act, net.places[p], net.transitions[act.transition]))
    return out


@command
def execute(source: str = typer.Argument(..., help="net.json, net, or mission file."),
            map_path: Optional[str] = MapOpt,
            policy: str = typer.Option(..., "--policy", "-p", metavar="SPEC",
                                       help="policy.npz, a rules file, random or first."),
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
            reject: float = typer.Option(0.0, "--reject", help="sim: probability that a goal is rejected."),
            abort: float = typer.Option(0.0, "--abort", help="sim: probability that a goal aborts."),
            hang: list[str] = typer.Option([], "--hang", help="sim: servers (globs) whose goals never end."),
            json_out: bool = typer.Option(False, "--json", help="Print the run's summary as JSON on stdout."),
            ) -> None:
    """Drive the robots by a policy: goals to ROS 2 action servers (or simulated robots), a run log."""
    from gspnr_cli.control.controllers import Controller
    from gspnr_cli.execution.executor import ON_MISSING, ExecutionState
    from gspnr_cli.execution.config import load_execution
    from gspnr_cli.control.specs import load_controllers
    from gspnr_cli.execution.runlog import FORMAT, LogWriter, read_log
    from gspnr_cli.model.predicates import parse_predicate

    if (log is None) == (resume is None):
        raise GspnrError("give --log FILE for a new run, or --resume FILE to continue one")
    if backend not in BACKENDS:
        raise GspnrError(f"--backend must be sim or ros2, got {backend!r}")
    if on_missing is not None and on_missing not in ON_MISSING:
        raise GspnrError(f"--on-missing must be one of {', '.join(ON_MISSING)}, got {on_missing!r}")
    check_number("--time-scale", time_scale, ge=0.0)
    check_number("--max-time", max_time, gt=0.0)
    check_number("--server-timeout", server_timeout, gt=0.0)
    check_number("--reject", reject, ge=0.0, le=1.0)
    check_number("--abort", abort, ge=0.0, le=1.0)
    check_number("--max-decisions", max_decisions, ge=0)
    net = load(source, map_path)
    sub = load_controllers([policy], net, on_missing if on_missing != "wait" else None)[0]
    ctl = sub.controller
    if on_missing is None and sub.missing_mode != "error":
        ctl = Controller(ctl.name, ctl.prob, ctl.missing & False)  # the rules' fallback decides there
    plan = load_execution(config, net, sub.states)
    pred = parse_predicate(until, net.places) if until else None
    policy_sha = _policy_sha(policy)

    state: Optional[ExecutionState] = None
    n_resumes = 0
    if resume is not None:
        from gspnr_cli.execution.resume import check_start, resumes, state_from_events

        rl = read_log(resume)
        for w in rl.warnings:
            err.print(f"warning: {w}", markup=False)
        check_start(rl.start, net, policy_sha, plan, resume)
        state = state_from_events(rl.events, net, sub.states, plan, resume)
        n_resumes = resumes(rl.events) + 1
        if seed is None:
            seed = rl.start.get("seed")
    check_number("--cancel-wait", cancel_wait, gt=0.0)
    be = _backend(backend, net, plan, time_scale, durations, seed, reject, abort, hang, domain_id, n_resumes,
                  cancel_wait)
    try:
        checks = be.preflight(_requests(plan, net), server_timeout)
        bad = [c for c in checks if not c.ok]
        if bad:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise GspnrError(f"{bad[0].message}{more}; nothing was sent")
        if resume is not None:
            writer = LogWriter(resume, append_at=rl.valid_bytes, first_seq=len(rl.events))
        else:
            writer = LogWriter(log)  # type: ignore[arg-type]
        try:
            code = _run(net, sub, ctl, plan, be, writer, state, n_resumes, policy, policy_sha, config, backend,
                        time_scale, seed, on_missing or "error", max_time, max_decisions, pred, FORMAT, json_out)
        finally:
            writer.close()
    finally:
        be.close()
    if code:
        raise typer.Exit(code)


def _run(net, sub, ctl, plan, be, writer, state, n_resumes, policy, policy_sha, config, backend, time_scale,
         seed, on_missing, max_time, max_decisions, pred, fmt, json_out) -> int:
    from gspnr_cli.execution.executor import ExecuteOptions, Executor

    opts = ExecuteOptions(seed=seed, on_missing=on_missing, max_time=max_time, max_decisions=max_decisions,
                          until=pred, resumes=n_resumes, time_scale=time_scale)
    ex = Executor(net, sub.states, sub.mdp, ctl, plan, be, writer.write, opts, state)
    if state is None:
        ex.log("start", format=fmt, version=__version__, net_id=net.net_id, net_name=net.name,
               policy={"spec": policy, "name": sub.label, "sha256": policy_sha},
               config={"path": config, "sha256": plan.sha256}, backend=backend, time_scale=time_scale, seed=seed,
               robots=[{"id": r.id, "namespace": r.namespace, "class": r.cls, "place": net.places[r.place]}
                       for r in plan.robots],
               activities=[{"place": net.places[p], "transition": net.transitions[a.transition], "activity": a.label,
                            "server": a.server, "action_type": a.action_type, "mean": a.mean}
                           for p, a in sorted(plan.activities.items())],
               timers=sorted(net.places[p] for p in plan.timers))
    else:
        ex.log("resume", from_seq=writer.seq, reason="--resume", marking=ex.marking_str())
    old = {}
    handlers = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}
    for sig, why in handlers.items():
        old[sig] = signal.signal(sig, lambda *_a, why=why: ex.request_stop(why))
    try:
        res = ex.run()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    summary = {"reason": res.reason, "time": round(res.time, 6), "decisions": res.decisions,
               "firings": res.firings, "reward": round(res.reward, 9),
               "reward_per_time": round(res.reward / res.time, 9) if res.time > 0 else None,
               "goals": dict(sorted(res.goals.items())), "robots": res.robot_place, "log": writer.path,
               "exit_code": res.exit_code}
    if res.message:
        summary["message"] = res.message
    if json_out:
        emit_json(summary)
    else:
        t = Table(title=f"execute {net.name or ''} ({backend})", show_header=False, title_justify="left")
        t.add_column("what", style="bold")
        t.add_column("value")
        t.add_row("stopped", res.reason + (f": {res.message}" if res.message else ""))
        t.add_row("model time", f"{res.time:,.3f}")
        t.add_row("decisions, firings", f"{res.decisions:,}, {res.firings:,}")
        t.add_row("goals", ", ".join(f"{k} {v:,}" for k, v in sorted(res.goals.items())) or "none")
        t.add_row("reward", f"{res.reward:.6g}" + (f" ({res.reward / res.time:.6g} per time unit)" if res.time > 0 else ""))
        t.add_row("robots", ", ".join(f"{k} at {v}" for k, v in res.robot_place.items()))
        t.add_row("log", writer.path)
        err.print(t, markup=False)
    return res.exit_code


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
