"""The executor as a ROS 2 citizen (``gspnr_cli/execution/ros_node.py``): ``/diagnostics``, the
``~/pause``, ``~/resume_decisions`` and ``~/stop`` services, the stamped, latched state, the
``~/robots`` markers and ``--use-sim-time``, against a running ``gspnr execute --backend ros2``
driving ``tests/support/action_robots.py``; the plain-data builders without ROS. Each ROS test
runs in the pytest process (its probe node) beside the processes it starts.

Network rule and processes: ``tests/support/ros.py``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gspnr_cli.execution import ros_node as RN
from support import ros as ros_support
from support.ros import GSPNR, NAV_CFG, ROBOTS, ROOT, compose, read_jsonl, stop

ros = ros_support.ros    # the ROS environment fixture (tests/support/ros.py)

SCALE = 100.0                    # model time units per wall second


# ---------------------------------------------------------------------------- plain data (no ROS)

def test_statuses_from_plain_data():
    robots = [RN.RobotView("r1", "/r1", "L1"),
              RN.RobotView("r2", "/r2", "NavL1-L2", {"goal_id": 7, "place": "NavL1-L2", "server": "/r2/nav",
                                                     "transition": "Arrive", "accepted": True}),
              RN.RobotView("r3", "/r3", "NavL2-L3", None, "action server '/r3/nav' disappeared")]
    st = RN.robot_statuses(robots, "/gspnr_executor")
    assert [s["name"] for s in st] == ["gspnr_executor: robot r1", "gspnr_executor: robot r2",
                                       "gspnr_executor: robot r3"]
    assert [s["level"] for s in st] == [RN.OK, RN.OK, RN.WARN]
    assert st[0]["message"] == "idle at L1" and st[0]["hardware_id"] == "/r1"
    assert st[1]["message"] == "busy: goal 7 at NavL1-L2 on /r2/nav"
    assert ("goal_id", "7") in st[1]["values"] and ("state", "busy") in st[1]["values"]
    assert st[2]["message"].startswith("lost: action server '/r3/nav' disappeared")
    ex = RN.executor_status(robots, paused=False, attached=True, end_reason=None, state={"time": 3.0},
                            run_id="x", net_id="n", node_name="/gspnr_executor")
    assert ex["level"] == RN.WARN and "1 robot(s) lost: r3" in ex["message"]
    ok = RN.executor_status(robots[:2], paused=False, attached=True, end_reason=None, state=None)
    assert ok["level"] == RN.OK and ok["message"] == "running"
    paused = RN.executor_status(robots[:2], paused=True, attached=True, end_reason=None, state=None)
    assert paused["level"] == RN.WARN and paused["message"].startswith("decisions paused")
    assert RN.executor_status(robots, paused=True, attached=True, end_reason="failure",
                              state=None)["level"] == RN.ERROR
    assert RN.executor_status(robots, paused=False, attached=True, end_reason="stopped",
                              state=None)["level"] == RN.OK
    doc = json.loads(RN.stamped_state({"time": 1.5, "robots": {}}, (12, 34), run_id="R", net_id="N",
                                      net_name="nav", paused=True, end_reason=None))
    assert doc["stamp"] == {"sec": 12, "nanosec": 34} and doc["run_id"] == "R" and doc["net_id"] == "N"
    assert doc["paused"] is True and doc["end_reason"] is None and doc["time"] == 1.5


def test_place_positions_and_markers():
    prov = {"map": {"nodes": {"A": {"x": 0.0, "y": 0.0}, "B": {"x": 4.0, "y": 2.0}}},
            "origins": {"places": {"At_A": {"bindings": {"node": "A"}},
                                   "Nav_A_B": {"bindings": {"from": "A", "to": "B"}},
                                   "Arrived_B": {"bindings": {"to": "B"}}, "Free": {"bindings": {}}}}}
    pos = RN.place_positions(prov, ["At_A", "Nav_A_B", "Arrived_B", "Free"])
    assert pos == {"At_A": (0.0, 0.0), "Nav_A_B": (2.0, 1.0), "Arrived_B": (4.0, 2.0)}
    # a map without coordinates: its nodes on a circle, by name
    ring = RN.place_positions({"map": {"nodes": {"A": {}, "B": {}}}, "origins": prov["origins"]},
                              ["At_A", "Arrived_B"])
    assert ring["At_A"] == pytest.approx((RN.LAYOUT_RADIUS, 0.0))
    assert ring["Arrived_B"] == pytest.approx((-RN.LAYOUT_RADIUS, 0.0))
    robots = [RN.RobotView("r1", "/r1", "At_A"), RN.RobotView("r2", "/r2", "Free"),
              RN.RobotView("r3", "/r3", "Nav_A_B", {"goal_id": 4, "place": "Nav_A_B", "server": "/r3/nav"}, "gone")]
    ms = RN.robot_markers(robots, pos)
    spheres = {m["id"]: m for m in ms if m["ns"] == "robots"}
    assert spheres[0]["action"] == "add" and spheres[0]["color"] == RN._COLORS["idle"]
    assert spheres[1]["action"] == "delete"            # no position: its markers are deleted
    assert spheres[2]["color"] == RN._COLORS["lost"] and abs(spheres[2]["x"] - 2.0) <= 0.4
    label = next(m for m in ms if m["ns"] == "labels" and m["id"] == 2)
    assert label["text"] == "r3: Nav_A_B (goal 4) LOST"


def test_module_is_lazy():
    code = "import sys, gspnr_cli.execution.ros_node; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60)


# ---------------------------------------------------------------------------- against a running executor

def _missing(*modules: str) -> list[str]:
    out = []
    for m in modules:
        try:
            found = importlib.util.find_spec(m) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            out.append(m)
    return out


_MISSING = _missing("rclpy", "test_msgs.action", "diagnostic_msgs.msg", "std_srvs.srv")
needs_ros = pytest.mark.skipif(bool(_MISSING), reason=f"not installed: {', '.join(_MISSING)} (gspnr[ros])")
ros_warnings = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


@contextlib.contextmanager
def robots(ros, specs: list[dict], name: str = "robots"):
    spec = ros.tmp / f"{name}-spec.json"
    spec.write_text(json.dumps(specs))
    proc = ros.start([sys.executable, str(ROBOTS), "--spec", str(spec), "--record", str(ros.tmp / f"{name}.jsonl")],
                     name, wall=20)
    try:
        yield proc
    finally:
        stop(proc)


@contextlib.contextmanager
def executor(ros, log: Path, *args: str, scale: float = SCALE):
    net = compose(ros.tmp)
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(NAV_CFG), "--backend", "ros2",
           "--time-scale", str(scale), "--log", str(log), "--server-timeout", "15", *args]
    proc = ros.start(cmd, "execute", ready=False, stdout=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        stop(proc)


def _events(log: Path) -> list[dict]:
    return read_jsonl(log)


class Probe:
    """A test-side node: /diagnostics and the state topic recorded, Trigger services called."""

    def __init__(self, domain: int, executor: str = "/gspnr_executor"):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String

        self.ctx = Context()
        rclpy.init(args=[], context=self.ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("ros_node_probe", context=self.ctx)
        self.diagnostics: list = []
        self.states: list[dict] = []
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        from visualization_msgs.msg import MarkerArray

        self.markers: list = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.node.create_subscription(MarkerArray, f"{executor}/robots", self.markers.append, latched)
        self.node.create_subscription(String, f"{executor}/state",
                                      lambda m: self.states.append(json.loads(m.data)), latched)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_until(self, cond, wall: float, what: str) -> None:
        deadline = time.monotonic() + wall
        for _ in range(100_000):
            if cond():
                return
            if time.monotonic() > deadline:
                break
            self.ex.spin_once(timeout_sec=0.05)
        pytest.fail(f"timed out after {wall} s waiting for {what}")

    def spin_for(self, wall: float) -> None:
        deadline = time.monotonic() + wall
        for _ in range(100_000):
            if time.monotonic() > deadline:
                return
            self.ex.spin_once(timeout_sec=0.05)

    def trigger(self, service: str, wall: float = 10.0):
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            self.spin_until(client.service_is_ready, wall, f"service {service}")
            future = client.call_async(Trigger.Request())
            self.spin_until(future.done, wall, f"the answer of {service}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def parameters(self, node: str, names: list[str], wall: float = 10.0) -> dict:
        """``ros2 param get``: the values of ``names`` on ``node`` (its get_parameters service)."""
        from rcl_interfaces.srv import DescribeParameters, GetParameters
        from rclpy.parameter import parameter_value_to_python

        out = {}
        for srv_type, suffix in ((GetParameters, "get_parameters"), (DescribeParameters, "describe_parameters")):
            client = self.node.create_client(srv_type, f"{node}/{suffix}")
            try:
                self.spin_until(client.service_is_ready, wall, f"{node}/{suffix}")
                future = client.call_async(srv_type.Request(names=names))
                self.spin_until(future.done, wall, f"the answer of {node}/{suffix}")
                res = future.result()
            finally:
                self.node.destroy_client(client)
            if suffix == "get_parameters":
                out.update(zip(names, (parameter_value_to_python(v) for v in res.values)))
            else:
                out["read_only"] = [d.read_only for d in res.descriptors]
        return out

    def close(self) -> None:
        self.ex.shutdown(timeout_sec=0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


@contextlib.contextmanager
def probe(ros, executor: str = "/gspnr_executor"):
    p = Probe(ros["domain"], executor)
    try:
        yield p
    finally:
        p.close()


def _statuses(msg) -> dict[str, tuple[int, str, dict]]:
    return {s.name: (s.level[0] if isinstance(s.level, bytes) else int(s.level), s.message,
                     {kv.key: kv.value for kv in s.values}) for s in msg.status}


EXEC = "gspnr_executor: executor"
R1, R2 = "gspnr_executor: robot robot_1", "gspnr_executor: robot robot_2"


@needs_ros
@ros_warnings
def test_diagnostics_pause_resume_and_stop(ros):
    """Diagnostics name every robot (idle or busy with its goal); ~/pause holds decisions while
    goals in flight end; ~/resume_decisions takes them again; ~/stop ends the run cleanly
    (exit 0, reason stopped); the last state, stamped with run id, net id and end reason,
    stays latched."""
    log = ros["tmp"] / "run.jsonl"
    # goals of order 10 / 20 run 0.5 / 1 wall s
    specs = [{"name": f"/robot_{i}/navigate", "per_order": 0.05, "feedback_hz": 0} for i in (1, 2)]
    with robots(ros, specs), probe(ros) as p, executor(ros, log, "--max-time", "1000000") as proc:
        p.spin_until(lambda: any(EXEC in _statuses(m) and _statuses(m)[EXEC][2].get("run_id")
                                 and any(v[2].get("state") == "busy" for k, v in _statuses(m).items()
                                         if k != EXEC) for m in p.diagnostics), 30, "a busy robot in /diagnostics")
        last = _statuses(p.diagnostics[-1])
        assert set(last) == {EXEC, R1, R2}
        assert last[EXEC][0] == RN.OK and last[EXEC][1] == "running"
        busy = [v for k, v in last.items() if k != EXEC and v[2]["state"] == "busy"]
        assert busy and all(v[1].startswith("busy: goal ") and v[2]["server"].endswith("/navigate") for v in busy)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in p.diagnostics]
        assert stamps == sorted(stamps)
        # the RViz view: per robot a sphere and a label at its place (this map has no x, y: a ring)
        p.spin_until(lambda: p.markers, 10, "markers on ~/robots")
        ms = p.markers[-1].markers
        assert sorted((m.ns, m.id) for m in ms) == [("labels", 0), ("labels", 1), ("robots", 0), ("robots", 1)]
        assert all(m.header.frame_id == "map" for m in ms)
        assert {m.text.split(":")[0] for m in ms if m.ns == "labels"} == {"robot_1", "robot_2"}
        assert all(math.hypot(m.pose.position.x, m.pose.position.y) <= RN.LAYOUT_RADIUS + 0.5 for m in ms)

        # pause: decisions held, goals in flight go on and end
        res = p.trigger("/gspnr_executor/pause")
        assert res.success, res.message
        p.spin_until(lambda: any(e["event"] == "paused" for e in _events(log)), 10, "the paused event")
        n = len(p.diagnostics)
        p.spin_until(lambda: len(p.diagnostics) > n + 1, 5, "diagnostics while paused")
        st = _statuses(p.diagnostics[-1])
        assert st[EXEC][0] == RN.WARN and st[EXEC][1].startswith("decisions paused"), st[EXEC]
        assert st[EXEC][2]["paused"] == "true"
        p.spin_for(2.5)        # longer than any goal: those in flight have ended
        assert p.trigger("/gspnr_executor/pause").message == "decisions were already paused"
        assert any(s["paused"] for s in p.states)
        res = p.trigger("/gspnr_executor/resume_decisions")
        assert res.success and res.message == "decisions resumed"
        p.spin_until(lambda: any(e["event"] == "unpaused" for e in _events(log))
                     and any(e["event"] == "decision" for e in _events(log)[_index(log, "unpaused"):]),
                     10, "a decision after resume_decisions")

        res = p.trigger("/gspnr_executor/stop")
        assert res.success, res.message
        code = proc.wait(20)
        assert code == 0, (ros["tmp"] / "execute.stderr").read_text()
        p.spin_until(lambda: any(s.get("end_reason") == "stopped" for s in p.states), 10,
                     "the last state (end reason)")
        p.spin_until(lambda: any(_statuses(m)[EXEC][1] == "run ended: stopped" for m in p.diagnostics), 5,
                     "the end in /diagnostics")

    events = _events(log)
    i_pause, i_unpause = _index(log, "paused"), _index(log, "unpaused")
    assert i_pause < i_unpause
    held = events[i_pause:i_unpause]
    assert not [e for e in held if e["event"] == "decision"], "a decision was taken while paused"
    # goals in flight at the pause went on: they ended while paused (and their transitions fired)
    assert any(e["event"] == "goal" and e["status"] == "succeeded" for e in held)
    assert any(e["event"] == "fired" for e in held)
    # model time ran on while paused (the probe waited 2.5 wall s between pause and resume)
    assert events[i_unpause]["time"] - events[i_pause]["time"] >= 2.5 * SCALE
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "stopped"
    assert "lost" not in end["goals"]
    start = events[0]
    final = [s for s in p.states if s.get("end_reason") == "stopped"][-1]
    assert final["run_id"] == f"{start['wall']:.6f}-{start['net_id'][:12]}"
    assert final["net_id"] == start["net_id"] and final["paused"] is False
    assert final["stamp"]["sec"] > 0 and set(final["robots"]) == {"robot_1", "robot_2"}
    assert all(s["run_id"] == final["run_id"] for s in p.states)


def _index(log: Path, kind: str) -> int:
    events = _events(log)
    return next((i for i, e in enumerate(events) if e["event"] == kind), len(events))


@needs_ros
@ros_warnings
def test_lost_robot_in_diagnostics_and_latched_end(ros):
    """A robot whose server goes away is 'lost' (WARN, with the cause) in /diagnostics and the
    executor WARNs; the run's end (failure) is ERROR, and the last state carries it."""
    log = ros["tmp"] / "run.jsonl"
    specs = [{"name": "/robot_1/navigate", "result": "hang", "feedback_hz": 0},
             {"name": "/robot_2/navigate", "result": "hang", "feedback_hz": 0}]
    with probe(ros) as p:
        with robots(ros, specs) as fleet, executor(ros, log, "--max-time", "1000000") as proc:
            p.spin_until(lambda: any(e["event"] == "goal" and e["status"] == "accepted" for e in _events(log)),
                         30, "an accepted goal")
            stop(fleet)    # a clean stop: the servers leave the graph at once
            p.spin_until(lambda: any(v[2].get("state") == "lost" for m in p.diagnostics
                                     for k, v in _statuses(m).items() if k != EXEC), 20, "a lost robot")
            m = next(m for m in p.diagnostics if any(v[2].get("state") == "lost" for k, v in _statuses(m).items()
                                                     if k != EXEC))
            st = _statuses(m)
            lost = [v for k, v in st.items() if k != EXEC and v[2]["state"] == "lost"]
            assert all(v[0] == RN.WARN and v[1].startswith("lost: ") and "disappeared" in v[1] for v in lost)
            assert st[EXEC][0] in (RN.WARN, RN.ERROR) and ("lost" in st[EXEC][1] or "ended" in st[EXEC][1])
            code = proc.wait(30)      # retries lost too: on_failure stop
            assert code == 3, (ros["tmp"] / "execute.stderr").read_text()
        p.spin_until(lambda: any(s.get("end_reason") == "failure" for s in p.states), 5, "the end state")
        p.spin_until(lambda: any(_statuses(m)[EXEC][0] == RN.ERROR and _statuses(m)[EXEC][1] == "run ended: failure"
                                 for m in p.diagnostics), 5, "the end (ERROR) in /diagnostics")
    assert _events(log)[-1]["reason"] == "failure"


@needs_ros
@ros_warnings
def test_use_sim_time_follows_clock(ros):
    """--use-sim-time: model time is /clock's (here 50 simulated seconds per wall second), so a
    run to --max-time 150 (time scale 1: model units are simulated seconds) ends in ~3 wall s,
    and goals of 0.1-0.2 wall s last 5-10 model units."""
    from rosgraph_msgs.msg import Clock

    log = ros["tmp"] / "run.jsonl"
    specs = [{"name": f"/robot_{i}/navigate", "per_order": 0.01, "feedback_hz": 0} for i in (1, 2)]
    with robots(ros, specs), probe(ros) as p:
        pub = p.node.create_publisher(Clock, "/clock", 10)
        sim = [1000.0]

        def tick() -> None:
            sim[0] += 0.5
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(sim[0]), int(round((sim[0] % 1) * 1e9))
            pub.publish(msg)

        p.node.create_timer(0.01, tick)
        p.spin_for(0.3)
        with executor(ros, log, "--use-sim-time", "--max-time", "150", scale=1.0) as proc:
            p.spin_until(lambda: proc.poll() is not None, 40, "the end of the run")
            assert proc.returncode == 0, (ros["tmp"] / "execute.stderr").read_text()
    events = _events(log)
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "max_time" and 150 <= end["time"] < 160, end
    assert end["wall"] - events[0]["wall"] < 20          # not the 150 s of the wall clock
    sent = {e["goal_id"]: e["time"] for e in events if e["event"] == "goal" and e["status"] == "sent"}
    took = sorted(e["time"] - sent[e["goal_id"]] for e in events
                  if e["event"] == "goal" and e["status"] == "succeeded")
    assert took and 2.5 <= took[len(took) // 2] <= 30, took


@needs_ros
@ros_warnings
def test_ros_args_name_namespace_and_parameters(ros):
    """``gspnr execute ... --ros-args``: the node runs as /fleet_a/exec_a (state, services under
    it), its read-only parameters hold the config's lost_after, the overrides given and the
    documented defaults; ~/stop ends the run (exit 0)."""
    log = ros.tmp / "run.jsonl"
    cfg = ros.tmp / "navigation.yaml"
    cfg.write_text(NAV_CFG.read_text() + "ros: {lost_after: 9}\n")
    specs = [{"name": f"/robot_{i}/navigate", "per_order": 0.05, "feedback_hz": 0} for i in (1, 2)]
    names = ["lost_after", "cancel_wait", "feedback", "feedback_interval", "time_scale", "use_sim_time"]
    with robots(ros, specs), probe(ros, "/fleet_a/exec_a") as p, \
            executor(ros, log, "--max-time", "1000000", "--config", str(cfg), "--ros-args", "-r", "__node:=exec_a",
                     "-r", "__ns:=/fleet_a", "-p", "cancel_wait:=4", "-p", "feedback:=false") as proc:
        p.spin_until(lambda: p.states, 30, "the state on /fleet_a/exec_a/state")
        values = p.parameters("/fleet_a/exec_a", names)
        assert values == {"lost_after": 9.0, "cancel_wait": 4, "feedback": False, "feedback_interval": 1.0,
                          "time_scale": SCALE, "use_sim_time": False, "read_only": [True] * 5 + [False]}
        p.spin_until(lambda: any(e["event"] == "goal" and e["status"] == "succeeded" for e in _events(log)), 20,
                     "a succeeded goal")
        res = p.trigger("/fleet_a/exec_a/stop")
        assert res.success, res.message
        assert proc.wait(20) == 0, ros.stderr("execute")
    events = _events(log)
    assert events[-1]["event"] == "end" and events[-1]["reason"] == "stopped"
