"""The ROS 2 backend against real rclpy action servers (the mock robots).

Network rule and processes: ``tests/support/ros.py``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import signal
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs.action")

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.execution import backend as B
from gspnr_cli.execution import rosenv
from gspnr_cli.execution.mock_robots import MockOptions, MockServer, serve
from gspnr_cli.execution.ros2 import Ros2Backend
from support import ros as ros_support
from support.ros import ROOT, read_jsonl, stop

ros = ros_support.ros    # the ROS environment fixture (tests/support/ros.py)

# rclpy's type support loader imports lark-parser 0.12, which imports deprecated modules
pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")

FIB = "test_msgs/action/Fibonacci"
SCALE = 100.0            # model time units per wall second: an order-5 goal lasts ~50 ms


class Mock:
    def __init__(self, proc: subprocess.Popen, record):
        self.proc = proc
        self.record_path = record

    def records(self) -> list[dict]:
        return read_jsonl(self.record_path)


@contextlib.contextmanager
def mock_robots(ros, servers: list[tuple[str, str]], *args: str, name: str = "mock",
                env: dict | None = None):
    """Start ``python -m gspnr_cli.execution.mock_robots`` serving ``(server, robot)`` pairs;
    wait (bounded) for its ``ready`` line; always stop it."""
    spec = ros.tmp / f"{name}-spec.json"
    spec.write_text(json.dumps([{"server": s, "action_type": FIB, "robot": r}
                                for s, r in servers]))
    record = ros.tmp / f"{name}-record.jsonl"
    cmd = [sys.executable, "-m", "gspnr_cli.execution.mock_robots", "--spec", str(spec),
           "--time-scale", str(SCALE), "--seed", "7", "--record", str(record),
           "--domain-id", str(ros.domain), *args]
    proc = ros.start(cmd, name, env=env, wall=20)
    try:
        yield Mock(proc, record)
    finally:
        stop(proc)


def goal(goal_id: int, robot: str, order: int, server: str = "work", **kw) -> B.GoalRequest:
    fields = {"goal_id": goal_id, "robot": robot, "namespace": f"/{robot}",
              "place": f"p_{robot}", "transition": "t", "server": f"/{robot}/{server}",
              "action_type": FIB, "goal": {"order": order}, "mean": float(order)}
    fields.update(kw)
    return B.GoalRequest(**fields)


def collect(b: Ros2Backend, events: list[B.GoalEvent], done, wall: float) -> list[B.GoalEvent]:
    """Wait (at most ``wall`` seconds, bounded loop) until ``done(events)``."""
    deadline = time.monotonic() + wall
    for _ in range(10_000):
        if done(events):
            break
        left = deadline - time.monotonic()
        if left <= 0:
            break
        events.extend(b.wait(b.now() + left * SCALE))
    return events


def ended(*goal_ids: int):
    return lambda evs: all(any(e.goal_id == g and e.kind in B.TERMINAL for e in evs)
                           for g in goal_ids)


def kinds(events, goal_id, feedback=False) -> list[str]:
    return [e.kind for e in events if e.goal_id == goal_id and (feedback or e.kind != B.FEEDBACK)]


def test_rosenv_is_lazy_and_converts():
    code = ("import sys, gspnr_cli.execution.rosenv, gspnr_cli.execution.ros2, "
            "gspnr_cli.execution.mock_robots; assert 'rclpy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60)

    nested = rosenv.import_action("test_msgs/action/NestedMessage")
    msg = rosenv.goal_message(nested, {"nested_field": {"int32_value": 3, "float64_value": 2,
                                                        "bool_value": True, "byte_value": 7},
                                       "nested_different_pkg": {"sec": 5}})
    plain = rosenv.to_plain(msg)
    assert plain["nested_field"]["int32_value"] == 3
    assert plain["nested_field"]["float64_value"] == 2.0
    assert plain["nested_field"]["byte_value"] == 7
    assert plain["nested_different_pkg"] == {"sec": 5, "nanosec": 0}
    arrays = rosenv.import_message("test_msgs/msg/Arrays")
    plain = rosenv.to_plain(rosenv.to_message(arrays, {"int32_values": [1, 2, 3]}))
    assert plain["int32_values"] == [1, 2, 3] and isinstance(plain["basic_types_values"], list)
    json.dumps(plain)                   # plain data all the way down
    with pytest.raises(GspnrError, match=r"goal field 'nested_field\.foo' does not exist in "
                                         r"test_msgs/action/NestedMessage\.Goal"):
        rosenv.goal_message(nested, {"nested_field": {"foo": 1}},
                            "test_msgs/action/NestedMessage")
    with pytest.raises(GspnrError, match=r"'int32_values\[1\]' .* must be an int32"):
        rosenv.to_message(arrays, {"int32_values": [1, "x", 3]})
    with pytest.raises(GspnrError, match="exactly 3 items"):
        rosenv.to_message(arrays, {"int32_values": [1]})


def test_two_namespaces_succeed(ros):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    servers = [("/robot_1/work", "robot_1"), ("/robot_2/work", "robot_2")]
    with mock_robots(ros, servers) as mock, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], lost_after=2.0) as b:
        reqs = [goal(1, "robot_1", 5), goal(2, "robot_2", 4), goal(3, "robot_1", 3)]
        checks = b.preflight(reqs, timeout=15)
        assert [(c.server, c.ok) for c in checks] == [("/robot_1/work", True),
                                                      ("/robot_2/work", True)]
        for r in reqs:
            b.send_goal(r)
        events = collect(b, [], ended(1, 2, 3), wall=10)
        for r in reqs:
            assert kinds(events, r.goal_id) == [B.ACCEPTED, B.SUCCEEDED], events
            last = [e for e in events if e.goal_id == r.goal_id][-1]
            seq = last.result["sequence"]
            assert seq[:2] == [0, 1] and all(isinstance(x, int) for x in seq)
        times = [e.time for e in events]
        assert times == sorted(times) and 0 < times[-1] < 10 * SCALE

        got = sorted((r["server"], r["robot"], r["goal"]["order"])
                     for r in mock.records() if r["event"] == "goal")
        assert got == [("/robot_1/work", "robot_1", 3), ("/robot_1/work", "robot_1", 5),
                       ("/robot_2/work", "robot_2", 4)]
        assert sum(r["event"] == "succeeded" for r in mock.records()) == 3

        # the state topic: latched, so a late subscriber gets the last state
        b.publish_state('{"step": 1}')
        ctx = Context()
        rclpy.init(args=[], context=ctx, domain_id=ros["domain"],
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = rclpy.create_node("state_probe", context=ctx)
            seen: list[str] = []
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
            node.create_subscription(String, "/gspnr_executor/state",
                                     lambda m: seen.append(m.data), qos)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            deadline = time.monotonic() + 10
            while not seen and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
            executor.shutdown(timeout_sec=0)
            node.destroy_node()
        finally:
            ctx.try_shutdown()
        assert seen == ['{"step": 1}']


def test_reject_and_abort(ros):
    with mock_robots(ros, [("/robot_r/work", "robot_r")], "--reject", "1", name="rej") as rej, \
            mock_robots(ros, [("/robot_a/work", "robot_a")], "--abort", "1", name="abo") as abo, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], lost_after=2.0) as b:
        reqs = [goal(1, "robot_r", 5), goal(2, "robot_a", 5)]
        assert all(c.ok for c in b.preflight(reqs, timeout=15))
        for r in reqs:
            b.send_goal(r)
        events = collect(b, [], ended(1, 2), wall=10)
        assert kinds(events, 1) == [B.REJECTED]
        assert "/robot_r/work" in next(e for e in events if e.goal_id == 1).detail
        assert kinds(events, 2) == [B.ACCEPTED, B.ABORTED]
        assert [r["event"] for r in rej.records()] == ["goal", "rejected"]
        assert [r["event"] for r in abo.records()] == ["goal", "accepted", "aborted"]


def test_hang_cancel_feedback_and_sigterm(ros):
    servers = [("/robot_1/work", "robot_1"), ("/robot_2/work", "robot_2")]
    with mock_robots(ros, servers, "--hang", "robot_2/*", "--feedback-period", "0.05") as mock, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], feedback_interval=0.2,
                        lost_after=2.0) as b:
        assert all(c.ok for c in b.preflight([goal(1, "robot_2", 1)], timeout=15))

        # a hanging goal: accepted, feedback throttled to one per 0.2 s, ended by cancel
        b.send_goal(goal(1, "robot_2", 1))
        events = collect(b, [], lambda evs: kinds(evs, 1, True).count(B.FEEDBACK) >= 3, 5)
        assert kinds(events, 1) == [B.ACCEPTED]
        fb = [e for e in events if e.kind == B.FEEDBACK]
        assert len(fb) >= 3 and all(isinstance(x, int) for x in fb[-1].feedback["sequence"])
        gaps = [b2.time - a.time for a, b2 in itertools.pairwise(fb)]
        assert min(gaps) >= 0.2 * SCALE * 0.95, gaps
        b.cancel_goal(1)
        events = collect(b, events, ended(1), wall=5)
        assert kinds(events, 1) == [B.ACCEPTED, B.CANCELLED]

        # cancelled before it was even accepted: cancelled as soon as it is
        b.send_goal(goal(2, "robot_2", 1))
        b.cancel_goal(2)
        events = collect(b, events, ended(2), wall=5)
        time.sleep(0.3)
        events.extend(b.wait(b.now()))
        assert kinds(events, 2)[-1] == B.CANCELLED
        assert sum(k in B.TERMINAL for k in kinds(events, 2)) == 1
        recs = mock.records()
        assert sum(r["event"] == "cancel_requested" for r in recs) == 2
        assert sum(r["event"] == "canceled" for r in recs) == 2
        assert {r["server"] for r in recs} == {"/robot_2/work"}

        # SIGTERM: the mock aborts what runs and exits cleanly
        b.send_goal(goal(3, "robot_2", 1))
        events = collect(b, events, lambda evs: B.ACCEPTED in kinds(evs, 3), wall=5)
        mock.proc.send_signal(signal.SIGTERM)
        assert mock.proc.wait(5) == 0
        events = collect(b, events, ended(3), wall=5)
        assert kinds(events, 3) == [B.ACCEPTED, B.ABORTED]


def test_preflight_missing_server_and_unsent_goal(ros):
    before = signal.getsignal(signal.SIGINT)
    with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], lost_after=0.5) as b:
        assert signal.getsignal(signal.SIGINT) is before   # rclpy left Ctrl-C alone
        assert b.node_name == "/gspnr_executor"
        t = time.monotonic()
        (check,) = b.preflight([goal(1, "nobody", 3)], timeout=1.0)
        elapsed = time.monotonic() - t
        assert not check.ok and "/nobody/work" in check.detail
        assert 1.0 <= elapsed < 3.0
        b.send_goal(goal(1, "nobody", 3))
        events = collect(b, [], ended(1), wall=5)
        assert kinds(events, 1) == [B.LOST] and "/nobody/work" in events[0].detail


def test_no_clock_with_use_sim_time_names_the_parameter(ros):
    """Preflight with ``use_sim_time`` and nobody publishing /clock: the library's message names
    the parameter ``use_sim_time`` (also the node's ROS parameter), the command line's its
    option ``--use-sim-time``."""
    from gspnr_cli.errors import ParameterError

    with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], use_sim_time=True) as b:
        t0 = time.monotonic()
        with pytest.raises(ParameterError) as e:
            b.preflight([goal(1, "r", 1)], timeout=0.3)
        assert 0.3 <= time.monotonic() - t0 < 10
    rest = (f"no /clock message (rosgraph_msgs/msg/Clock) within 0.3 s ({rosenv.describe_environment()}); "
            "nothing was sent")
    assert str(e.value) == f"use_sim_time: {rest}"
    assert e.value.as_options() == f"--use-sim-time: {rest}"


def test_preflight_user_errors(ros):
    with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"]) as b:
        nav = goal(1, "r", 1, action_type="nav2_msgs/action/NavigateToPose", goal={})
        with pytest.raises(GspnrError, match=r"nav2_msgs.*ros-jazzy-nav2-msgs"):
            b.preflight([nav], timeout=1)
        with pytest.raises(GspnrError, match="has no action 'Nope'"):
            b.preflight([goal(1, "r", 1, action_type="test_msgs/action/Nope")], timeout=1)
        with pytest.raises(GspnrError, match=r"^goal field 'foo' does not exist in "
                                             r"test_msgs/action/Fibonacci\.Goal"):
            b.preflight([goal(1, "r", 1, goal={"foo": 1})], timeout=1)
        with pytest.raises(GspnrError, match=r"goal field 'order' .* must be an int32"):
            b.preflight([goal(1, "r", 1, goal={"order": "ten"})], timeout=1)
        with pytest.raises(GspnrError, match="invalid action server name"):
            b.preflight([goal(1, "r", 1, server="bad name")], timeout=1)
        with pytest.raises(GspnrErrors) as many:
            b.preflight([nav, goal(2, "r", 1, goal={"foo": 1})], timeout=1)
        assert len(many.value.errors) == 2
        # the same goal sent anyway is lost, not raised
        b.send_goal(goal(3, "r", 1, goal={"foo": 1}))
        events = collect(b, [], ended(3), wall=5)
        assert kinds(events, 3) == [B.LOST] and "'foo'" in events[0].detail


def test_serve_in_a_thread_with_stop_event(ros):
    with pytest.raises(GspnrError, match="time scale"):
        serve([MockServer("/r/work", FIB, "r")], MockOptions(time_scale=0))
    stop, up = threading.Event(), threading.Event()
    options = MockOptions(time_scale=SCALE, seed=1, domain_id=ros["domain"])
    thread = threading.Thread(target=serve, args=([MockServer("/r/work", FIB, "r")], options),
                              kwargs={"stop": stop, "ready": up.set}, daemon=True)
    thread.start()
    try:
        assert up.wait(10)
        with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"]) as b:
            assert b.preflight([goal(1, "r", 2)], timeout=10)[0].ok
            b.send_goal(goal(1, "r", 2))
            events = collect(b, [], ended(1), wall=5)
            assert kinds(events, 1) == [B.ACCEPTED, B.SUCCEEDED]
    finally:
        stop.set()
        thread.join(5)
    assert not thread.is_alive()


def test_killed_server_is_lost(ros):
    with mock_robots(ros, [("/robot_1/work", "robot_1")], "--hang", "work", env=ros.profile_env(lease=2)) as mock, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], lost_after=1.0) as b:
        assert b.preflight([goal(1, "robot_1", 1)], timeout=15)[0].ok
        b.send_goal(goal(1, "robot_1", 1))
        events = collect(b, [], lambda evs: B.ACCEPTED in kinds(evs, 1), wall=5)
        mock.proc.kill()
        mock.proc.wait(5)
        t = time.monotonic()
        events = collect(b, events, ended(1), wall=15)
        latency = time.monotonic() - t
        assert kinds(events, 1) == [B.ACCEPTED, B.LOST]
        assert "/robot_1/work" in events[-1].detail
        print(f"SIGKILL -> lost after {latency:.2f} s (2 s lease, lost_after 1 s)")
        assert latency < 10


# ---------------------------------------------------------------------------- ROS arguments and parameters

def test_split_ros_args():
    rest, ros_args = rosenv.split_ros_args(["net.json", "-p", "first", "--ros-args", "-r", "__node:=a",
                                            "-p", "lost_after:=10", "--", "--log", "x", "--ros-args",
                                            "-p", "feedback:=false"])
    assert rest == ["net.json", "-p", "first", "--log", "x"]
    assert ros_args == ["--ros-args", "-r", "__node:=a", "-p", "lost_after:=10", "--",
                        "--ros-args", "-p", "feedback:=false"]
    assert rosenv.split_ros_args(["a", "b"]) == (["a", "b"], [])


def test_parameters_defaults_overrides_and_errors(ros):
    """The node's parameters have the constructor's values as defaults; --ros-args overrides win
    (ints accepted for seconds); bad values and a time scale set there are refused."""
    args = ["--ros-args", "-r", "__node:=exec_a", "-r", "__ns:=/fleet_a", "-p", "lost_after:=7",
            "-p", "feedback:=false"]
    with Ros2Backend(time_scale=SCALE, domain_id=ros.domain, lost_after=9.0, cancel_wait=4.0,
                     ros_args=args) as b:
        assert b.node_name == "/fleet_a/exec_a"
        values = {n: b._node.get_parameter(n).value for n in rosenv.EXECUTOR_PARAMETERS}
        assert values == {"lost_after": 7, "cancel_wait": 4.0, "feedback": False,
                          "feedback_interval": 1.0, "time_scale": SCALE}
        assert b.lost_after == 7.0 and b.cancel_wait == 4.0 and b._feedback is False
        assert all(b._node.describe_parameter(n).read_only for n in rosenv.EXECUTOR_PARAMETERS)
    with Ros2Backend(time_scale=SCALE, domain_id=ros.domain, lost_after=9.0) as b:
        assert b.lost_after == 9.0 and b.node_name == "/gspnr_executor"     # no override: the default
    bad = [(["-p", "lost_after:=-1"], "ROS parameter lost_after must be a number of seconds > 0, got -1"),
           (["-p", "cancel_wait:=soon"], "ROS parameter cancel_wait must be a number of seconds > 0"),
           (["-p", "feedback:=3"], "ROS parameter feedback must be true or false, got 3"),
           (["-p", f"time_scale:={SCALE * 2}"], "ROS parameter time_scale cannot be set with --ros-args"),
           (["-r"], "--ros-args: '-r' needs a value after it"),
           (["-r", "foo"], "--ros-args: cannot parse remap rule '-r foo' (the form is -r FROM:=TO"),
           (["-p", "lost_after"], "--ros-args: cannot parse parameter override rule '-p lost_after' (the form "
                                  "is -p NAME:=VALUE"),
           (["--bogus"], "--ros-args: unknown ROS argument '--bogus' (ROS arguments: -r/--remap")]
    for extra, message in bad:
        with pytest.raises(GspnrError) as e:
            Ros2Backend(time_scale=SCALE, domain_id=ros.domain, ros_args=["--ros-args", *extra])
        assert str(e.value).startswith(message), str(e.value)
        assert "\n" not in str(e.value)
        if "time_scale cannot be set" in message:  # the backend's parameter; the command line's option
            assert str(e.value).endswith("use time_scale")
            assert e.value.as_options().endswith("use --time-scale")


@pytest.mark.parametrize("bad, named", [
    (["-r", "foo"], "remap rule '-r foo'"),
    (["-r", "__node:=1bad"], "remap rule '-r __node:=1bad'"),
    (["--log-level", "nope"], "log level '--log-level nope'"),
    (["--params-file", "/nonexistent/p.yaml"], "params file '--params-file /nonexistent/p.yaml' (Error opening"),
    (["--bogus", "-x"], "unknown ROS arguments '--bogus', '-x'")])
def test_cli_bad_ros_args_one_line(ros, tmp_path, bad, named):
    """``gspnr execute ... --ros-args BAD``: one line naming the bad argument (rcl's own log lines
    about it are held back), exit 2, no log written, nothing sent."""
    from conftest import run_gspnr

    net = tmp_path / "nav.json"
    assert run_gspnr("compose", ROOT / "models" / "navigation.yaml", "-o", net).returncode == 0
    log = tmp_path / "run.jsonl"
    res = run_gspnr("execute", net, "-p", "first", "-c", ROOT / "execution" / "navigation.yaml",
                    "--server-timeout", "1", "--log", log, "--ros-args", *bad, env=ros.env)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --ros-args: ") and named in lines[0], res.stderr
    assert not log.exists()


def test_cli_gspnr_option_after_ros_args_is_named(tmp_path):
    """A gspnr option written inside an unclosed ``--ros-args`` block is named in one line (it
    used to vanish into the ROS arguments: 'give --log FILE' although --log was given)."""
    from conftest import run_gspnr

    log = tmp_path / "run.jsonl"
    for tail, named in ((["--log", log], "'--log'"), (["--backend=sim"], "'--backend=sim'")):
        res = run_gspnr("execute", tmp_path / "net.json", "-p", "first", "-c", ROOT / "execution" / "navigation.yaml",
                        "--ros-args", "-r", "__node:=x", *tail)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, res.stderr
        assert lines[0].startswith(f"error: gspnr execute: --ros-args: {named} is a gspnr option"), lines[0]
    assert not log.exists()


def test_ros_args_leave_an_rcl_log_level_they_set(ros):
    """Holding rcl's parse messages back does not undo ``--log-level rcl:=LEVEL`` (nor leave the
    ``rcl`` logger silenced when they do not set it)."""
    import rclpy.logging as rlog

    with Ros2Backend(time_scale=SCALE, domain_id=ros.domain,
                     ros_args=["--ros-args", "--log-level", "rcl:=error"]):
        assert rlog.get_logger_level("rcl") == rlog.LoggingSeverity.ERROR
    rlog.set_logger_level("rcl", rlog.LoggingSeverity.UNSET)
    with Ros2Backend(time_scale=SCALE, domain_id=ros.domain):
        assert rlog.get_logger_level("rcl") == rlog.LoggingSeverity.UNSET


def test_cli_ros_args_and_config_lost_after_checks(tmp_path):
    """``--ros-args`` goes with the ros2 backend only; the config's ros.lost_after is checked
    (file:line:col) before anything runs."""
    from conftest import run_gspnr

    net = tmp_path / "nav.json"
    assert run_gspnr("compose", ROOT / "models" / "navigation.yaml", "-o", net).returncode == 0
    cfg = ROOT / "execution" / "navigation.yaml"
    res = run_gspnr("execute", net, "-p", "first", "-c", cfg, "--backend", "sim", "--time-scale", "0",
                    "--max-time", "10", "--log", tmp_path / "a.jsonl", "--ros-args", "-p", "lost_after:=3")
    assert res.returncode == 2 and res.stderr.strip() == "error: --ros-args goes with --backend ros2"
    text = cfg.read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + "ros: {lost_after: 0}\n")
    res = run_gspnr("execute", net, "-p", "first", "-c", bad, "--backend", "sim", "--time-scale", "0",
                    "--max-time", "10", "--log", tmp_path / "b.jsonl")
    line = len(text.splitlines()) + 1
    assert res.returncode == 2 and res.stderr.strip() == \
        f"error: {bad}:{line}:7: ros.lost_after: must be > 0 (got 0)", res.stderr
    ok = tmp_path / "ok.yaml"
    ok.write_text(text + "ros: {lost_after: 12.5}\n")
    res = run_gspnr("execute", net, "-p", "first", "-c", ok, "--backend", "sim", "--time-scale", "0",
                    "--max-time", "10", "--log", tmp_path / "c.jsonl")
    assert res.returncode == 0, res.stderr
