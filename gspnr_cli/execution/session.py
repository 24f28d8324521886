"""An execution session: everything ``gspnr execute`` does between reading its files and
printing its table, as one library call (``docs/execution.md``).

:func:`execute` loads the policy and the execution config against the net, continues a run
from its log when asked (``resume``: the log's start record checked against this run, the
executor's state rebuilt from its events), makes the backend (simulated robots, or ROS 2 action
servers), checks the servers before anything is sent (preflight), writes the run log's
``start`` (or ``resume``) record, runs the executor with SIGINT and SIGTERM turned into a clean
stop, and returns a :class:`SessionResult`.

Example
-------
>>> import tempfile, os
>>> from gspnr_cli import load_net
>>> from gspnr_cli.execution.session import SessionOptions, execute
>>> net = load_net("models/cleaning_rooms.yaml")
>>> log = os.path.join(tempfile.mkdtemp(), "run.jsonl")
>>> res = execute(net, "first", "execution/cleaning_rooms.yaml",
...               SessionOptions(backend="sim", log=log, time_scale=0, max_time=500, seed=1))
>>> res.reason, res.exit_code
('max_time', 0)
"""

from __future__ import annotations

import hashlib
import json
import signal
import threading
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from gspnr_cli.errors import GspnrError, ParameterError
from gspnr_cli.model.net import Net
from gspnr_cli.planning.options import DEFAULT_MAX_STATES

__all__ = ["BACKENDS", "SessionOptions", "SessionResult", "execute"]

BACKENDS = ("sim", "ros2")


@dataclass(frozen=True)
class SessionOptions:
    """How to run: where the log goes, which robots, when to stop.

    Parameters
    ----------
    backend : {"sim", "ros2"}
        Simulated robots on a virtual clock, or ROS 2 action servers.
    log, resume : str or None
        The run log to write (must not exist), or the log of a run to continue (appended to);
        exactly one of the two.
    time_scale : float
        Model time units per wall second (sim: 0 runs as fast as possible).
    seed : int or None
        Seed of decisions, random switches and simulated clocks (a resumed run: the log's).
    on_missing : {"error", "random", "wait"} or None
        A marking the policy does not cover (None: error, or a rules file's own fallback).
    max_time, max_decisions, until
        Stop at this model time, after this many decisions, or when this marking predicate holds.
    server_timeout : float
        Wall seconds to wait for the action servers before the run (preflight).
    domain_id : int or None
        ros2: the ROS_DOMAIN_ID (None: the environment's).
    cancel_wait : float
        ros2: wall seconds a cancelled goal may take to end before it counts as lost.
    use_sim_time : bool
        ros2: model time follows ``/clock`` (``time_scale`` model units per simulated second).
    ros_args : tuple of str
        ros2: ROS arguments for the executor node (``--ros-args -r __node:=NAME -p lost_after:=10``).
    durations, reject, abort, hang
        sim: an activity durations file, the probabilities that a goal is rejected or aborts,
        and server globs whose goals never end.
    max_states : int
        ``random``, ``first`` and rules files run on the state space when it has at most this
        many markings, else (and planner files always) on the net alone, decided marking by
        marking (:mod:`gspnr_cli.control.online`); a policy.npz needs its state space.
    """

    backend: str = "ros2"
    log: str | None = None
    resume: str | None = None
    time_scale: float = 1.0
    seed: int | None = None
    on_missing: str | None = None
    max_time: float | None = None
    max_decisions: int | None = None
    until: str | None = None
    server_timeout: float = 10.0
    domain_id: int | None = None
    cancel_wait: float = 5.0
    use_sim_time: bool = False
    ros_args: tuple[str, ...] = ()
    durations: str | None = None
    reject: float = 0.0
    abort: float = 0.0
    hang: tuple[str, ...] = ()
    max_states: int = DEFAULT_MAX_STATES

    def check(self) -> None:
        """Refuse settings that cannot run, before anything is loaded."""
        from gspnr_cli.execution.executor import ON_MISSING

        if (self.log is None) == (self.resume is None):
            raise ParameterError("give {} FILE for a new run, or {} FILE to continue one", "log", "resume")
        if self.backend not in BACKENDS:
            raise ParameterError("{} must be sim or ros2, got " + repr(self.backend), "backend")
        if self.on_missing is not None and self.on_missing not in ON_MISSING:
            raise ParameterError("{} must be one of " + ", ".join(ON_MISSING) + f", got {self.on_missing!r}",
                                 "on_missing")


@dataclass
class SessionResult:
    """How a session ended: the executor's :class:`~gspnr_cli.execution.executor.RunResult`
    (``reason``, model ``time``, counts, ``reward``, where each robot is) and the log written."""

    run: Any
    log: str
    warnings: list[str] = field(default_factory=list)

    @property
    def reason(self) -> str:
        return self.run.reason

    @property
    def exit_code(self) -> int:
        """0 for a run that ended as asked (time, decisions, until, dead marking); otherwise the
        code ``gspnr execute`` exits with (docs/execution.md)."""
        return self.run.exit_code

    def summary(self) -> dict[str, Any]:
        """The ``--json`` summary of ``gspnr execute``."""
        res = self.run
        out = {"reason": res.reason, "time": round(res.time, 6), "decisions": res.decisions,
               "firings": res.firings, "reward": round(res.reward, 9),
               "reward_per_time": round(res.reward / res.time, 9) if res.time > 0 else None,
               "goals": dict(sorted(res.goals.items())), "robots": res.robot_place, "log": self.log,
               "exit_code": res.exit_code}
        if res.message:
            out["message"] = res.message
        return out


def _policy_sha(spec: str) -> str | None:
    if spec in ("random", "first"):
        return None
    try:
        with open(spec, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except OSError:
        return None


def _backend(options: SessionOptions, net: Net, plan: Any, seed: int | None, resumes: int) -> Any:
    if options.backend == "sim":
        from gspnr_cli.execution.sim import SimBackend

        dur = None
        if options.durations:
            from gspnr_cli.simulation.durations_file import load_durations

            dur = load_durations(options.durations, net)
        if options.use_sim_time:
            raise ParameterError("{} goes with {} ros2 (model time follows /clock)", "use_sim_time", "backend")
        if options.ros_args:
            raise ParameterError("{} goes with {} ros2", "ros_args", "backend")
        return SimBackend(durations=dur, transition_index=net.transition_index, time_scale=options.time_scale,
                          seed=seed, reject=options.reject, abort=options.abort, hang=tuple(options.hang),
                          spawn_key=(resumes,))
    if options.durations or options.reject or options.abort or options.hang:
        raise ParameterError("{}, {}, {} and {} simulate robots: they go with {} sim",
                             "durations", "reject", "abort", "hang", "backend")
    if options.time_scale <= 0:
        raise ParameterError("{} must be > 0 with {} ros2 (real robots run on the wall clock)",
                             "time_scale", "backend")
    from gspnr_cli.execution.ros2 import Ros2Backend, feedback_servers

    return Ros2Backend(time_scale=options.time_scale, domain_id=options.domain_id, cancel_wait=options.cancel_wait,
                       feedback=feedback_servers(plan), use_sim_time=options.use_sim_time,
                       lost_after=plan.lost_after, ros_args=options.ros_args)


def _requests(plan: Any, net: Net) -> list:
    """One goal per robot and activity place of its class: every goal the run can send."""
    out = []
    for robot in plan.robots:
        for p, act in sorted(plan.activities.items()):
            if net.place_class[p] == robot.cls:
                out.append(plan.request(0, robot, act, net.places[p], net.transitions[act.transition]))
    return out


def execute(net: Net, policy: str, config: str, options: SessionOptions | None = None, *,
            on_warning: Callable[[str], None] | None = None) -> SessionResult:
    """Drive the robots of ``config`` by ``policy`` on ``net`` until a stop condition.

    Parameters
    ----------
    net : Net
        The net the policy was made for.
    policy : str
        A policy spec: a ``policy.npz``, a rules file, ``random`` or ``first``.
    config : str
        The execution config (``kind: execution``).
    options : SessionOptions
        Backend, log and stop conditions.
    on_warning : callable, optional
        Called with each warning about the log being resumed (a torn last line, ...).

    Returns
    -------
    SessionResult
        How the run ended; ``exit_code`` is 0 when it ended as asked.

    Raises
    ------
    GspnrError
        Bad settings, files that do not fit the net, a log from another run, or servers that
        are missing, duplicated or of another type (nothing is sent then).
    """
    from gspnr_cli.execution.config import load_execution
    from gspnr_cli.execution.executor import ExecutionState
    from gspnr_cli.execution.runlog import LogWriter, read_log
    from gspnr_cli.model.predicates import parse_predicate

    options = options or SessionOptions()
    options.check()
    sub, ctl = _controller(policy, net, options)
    ss = getattr(sub, "states", None)
    plan = load_execution(config, net, ss)
    pred = parse_predicate(options.until, net.places) if options.until else None
    policy_sha = _policy_sha(policy)

    seed, state, n_resumes, rl, warnings = options.seed, None, 0, None, []
    state: ExecutionState | None
    if options.resume is not None:
        from gspnr_cli.execution.resume import check_start, resumes, state_from_events

        rl = read_log(options.resume)
        for w in rl.warnings:
            warnings.append(w)
            if on_warning is not None:
                on_warning(w)
        check_start(rl.start, net, policy_sha, plan, options.resume)
        state = state_from_events(rl.events, net, ss, plan, options.resume)
        n_resumes = resumes(rl.events) + 1
        if seed is None:
            seed = rl.start.get("seed")
    be = _backend(options, net, plan, seed, n_resumes)
    try:
        checks = be.preflight(_requests(plan, net), options.server_timeout)
        bad = [c for c in checks if not c.ok]
        if bad:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise GspnrError(f"{bad[0].message}{more}; nothing was sent")
        if rl is not None:
            writer = LogWriter(options.resume, append_at=rl.valid_bytes, first_seq=len(rl.events))
        else:
            writer = LogWriter(options.log)  # type: ignore[arg-type]
        try:
            run = _run(net, sub, ctl, plan, be, writer, state, n_resumes, policy, policy_sha, config, options,
                       seed, pred, rl.start if rl is not None else None)
        finally:
            writer.close()
    finally:
        be.close()
    return SessionResult(run, writer.path, warnings)


def _controller(policy: str, net: Net, options: SessionOptions) -> tuple[Any, Any]:
    """The policy's subject and controller: a table controller on the state space, or an online
    one on the net alone (planner files; random, first and rules files past ``max_states``)."""
    from gspnr_cli.control.online import online_controller
    from gspnr_cli.control.specs import load_subjects

    on_missing = options.on_missing if options.on_missing != "wait" else None
    sub = load_subjects([policy], net, on_missing, engine="auto", max_states=options.max_states)[0]
    if getattr(sub, "states", None) is None:
        return sub, online_controller(sub, net)
    ctl = sub.controller
    if options.on_missing is None and sub.missing_mode != "error":
        ctl = replace(ctl, missing=ctl.missing & False)  # the rules' fallback decides there
    return sub, ctl


def _first_event(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        return json.loads(f.readline())


def _run_id(start: dict) -> str:
    """A run's id: its log's first wall time (the start record's, microseconds) and the first
    12 hex digits of its net id; the same for every resume of the run."""
    return f"{float(start.get('wall', 0)):.6f}-{str(start.get('net_id', ''))[:12]}"


def _run(net: Net, sub: Any, ctl: Any, plan: Any, be: Any, writer: Any, state: Any, n_resumes: int, policy: str,
         policy_sha: str | None, config: str, options: SessionOptions, seed: int | None, pred: Any,
         start: dict | None = None) -> Any:
    """The executor's run, its log opened by the start (or resume) record (``start``: the
    start record of the log resumed); SIGINT and SIGTERM stop it cleanly (as the end of the
    run; in the main thread only). A backend with ``attach_run`` (ROS 2) gets the executor
    (its pause and stop services) and the run's ids; ``run_ended`` the end."""
    from gspnr_cli import __version__
    from gspnr_cli.execution.executor import ExecuteOptions, Executor
    from gspnr_cli.execution.runlog import FORMAT

    opts = ExecuteOptions(seed=seed, on_missing=options.on_missing or "error", max_time=options.max_time,
                          max_decisions=options.max_decisions, until=pred, resumes=n_resumes,
                          time_scale=options.time_scale)
    ex = Executor(net, getattr(sub, "states", None), getattr(sub, "mdp", None), ctl, plan, be, writer.write, opts,
                  state)
    if state is None:
        ex.log("start", format=FORMAT, version=__version__, net_id=net.net_id, net_name=net.name,
               policy={"spec": policy, "name": sub.label, "sha256": policy_sha},
               config={"path": config, "sha256": plan.sha256}, backend=options.backend,
               time_scale=options.time_scale, seed=seed,
               robots=[{"id": r.id, "namespace": r.namespace, "class": r.cls, "place": net.places[r.place]}
                       for r in plan.robots],
               activities=[{"place": net.places[p], "transition": net.transitions[a.transition], "activity": a.label,
                            "server": a.server, "action_type": a.action_type, "mean": a.mean}
                           for p, a in sorted(plan.activities.items())],
               timers=sorted(net.places[p] for p in plan.timers))
    else:
        ex.log("resume", from_seq=writer.seq, reason="--resume", marking=ex.marking_str())
    run_id = _run_id(start if start is not None else _first_event(writer.path))
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig, why in {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}.items():
            old[sig] = signal.signal(sig, lambda *_a, why=why: ex.request_stop(why))
    attach = getattr(be, "attach_run", None)
    if attach is not None:
        from gspnr_cli.execution.ros_node import place_positions

        attach(ex, run_id=run_id, net_id=net.net_id, net_name=net.name,
               robots=[(r.id, r.namespace, net.places[p]) for r, p in zip(plan.robots, ex.rplace)],
               positions=place_positions(net.provenance, list(net.places)))
    try:
        res = ex.run()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    ended = getattr(be, "run_ended", None)
    if ended is not None:
        ended(res.reason, ex.state_json())
    return res
