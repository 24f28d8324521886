"""The ROS 2 backend and ``gspnr execute`` against robots that behave unlike ``gspnr mock-robots``.

The robots are ``tests/support/action_robots.py``: action servers written from the action
protocol (services and topics), independently of the mock and of rclpy's ActionServer, each in
a process of its own, with the faults real fleets show: feedback at 10 Hz, goals rejected while
busy, slow or refused cancels, cancels answered with every return code, a process killed and
restarted at once, a server of the wrong action type, two servers on one name.

Network rule: every ROS process (these robots, the executors, this test process's backend) runs
with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in a domain of its own test (201..230); every
process a test starts is stopped by it (its process group, SIGTERM then SIGKILL).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs.action")

from gspnr_cli.execution import backend as B
from gspnr_cli.execution.ros2 import Ros2Backend

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ROOT / "tests" / "support" / "action_robots.py"
NAV_CFG = ROOT / "execution" / "navigation.yaml"
FIB = "test_msgs/action/Fibonacci"
NESTED = "test_msgs/action/NestedMessage"
SCALE = 100.0                    # model time units per wall second
_G = Path(sys.executable).with_name("gspnr")
GSPNR = [str(_G)] if _G.exists() else [sys.executable, "-m", "gspnr_cli"]
_counter = itertools.count()

# every participant announces itself every 0.5 s (discovery in well under a second) and a
# killed one leaves the graph after 3 s
PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gspnr_fleet_test" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>3</sec></leaseDuration>
      <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


# ---------------------------------------------------------------------------- fixtures

def _domain() -> int:
    """201..230: a different one for each test of this process (there are fewer than 30)."""
    return 201 + (os.getpid() + next(_counter)) % 30


@pytest.fixture
def ros(monkeypatch, tmp_path):
    """This test's ROS environment (also set in this process, for in-process backends)."""
    domain = _domain()
    profile = tmp_path / "fleet_profile.xml"
    profile.write_text(PROFILE)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain),
           "ROS_LOG_DIR": str(tmp_path / "roslog"), "PYTHONUNBUFFERED": "1",
           "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return {"domain": domain, "env": {**os.environ, **env}, "tmp": tmp_path}


def _kill_group(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 5.0) -> None:
    """Stop a process this test started, and its process group: ``sig``, then SIGKILL."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout)


class Robots:
    """One ``action_robots.py`` process."""

    def __init__(self, ros, specs: list[dict], name: str, node: str, namespace: str):
        self.ros, self.name = ros, name
        self.spec = ros["tmp"] / f"{name}-spec.json"
        self.spec.write_text(json.dumps(specs))
        self.record = ros["tmp"] / f"{name}-record.jsonl"
        self.node, self.namespace = node, namespace
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        cmd = [sys.executable, str(ROBOTS), "--spec", str(self.spec), "--record", str(self.record),
               "--node", self.node, "--namespace", self.namespace]
        err = open(self.ros["tmp"] / f"{self.name}.stderr", "a")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, cwd=ROOT,
                                     env=self.ros["env"], start_new_session=True)
        err.close()
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(self.proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(20)
        if not line or line[0].strip() != "ready":
            self.stop()
            pytest.fail(f"robots {self.name} not ready: {line!r} "
                        f"{(self.ros['tmp'] / f'{self.name}.stderr').read_text()}")

    def kill(self) -> None:
        """SIGKILL: the process leaves its DDS participant behind until its lease expires."""
        assert self.proc is not None
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(5)

    def stop(self) -> None:
        if self.proc is not None:
            _kill_group(self.proc)
            if self.proc.stdout:
                self.proc.stdout.close()

    def records(self) -> list[dict]:
        if not self.record.exists():
            return []
        return [json.loads(x) for x in self.record.read_text().splitlines() if x.endswith("}")]


@contextlib.contextmanager
def robots(ros, specs: list[dict], name: str = "robots", node: str = "action_robots",
           namespace: str = "/"):
    r = Robots(ros, specs, name, node, namespace)
    try:
        r.start()
        yield r
    finally:
        r.stop()


def goal(goal_id: int, server: str, order: int = 5, action_type: str = FIB) -> B.GoalRequest:
    robot = server.strip("/").split("/")[0]
    return B.GoalRequest(goal_id=goal_id, robot=robot, namespace=f"/{robot}", place=f"p_{robot}",
                         transition="t", server=server, action_type=action_type,
                         goal={"order": order}, mean=float(order))


def collect(b: Ros2Backend, events: list, done, wall: float) -> list[B.GoalEvent]:
    """Wait (at most ``wall`` seconds, bounded loop) until ``done(events)``."""
    deadline = time.monotonic() + wall
    for _ in range(10_000):
        if done(events):
            break
        left = deadline - time.monotonic()
        if left <= 0:
            break
        events.extend(b.wait(b.now() + min(left, 0.2) * SCALE))
    return events


def ended(*ids: int):
    return lambda evs: all(any(e.goal_id == g and e.kind in B.TERMINAL for e in evs) for g in ids)


def kinds(events, goal_id: int) -> list[str]:
    return [e.kind for e in events if e.goal_id == goal_id and e.kind != B.FEEDBACK]


def terminal(events, goal_id: int) -> B.GoalEvent:
    return next(e for e in events if e.goal_id == goal_id and e.kind in B.TERMINAL)


def accepted_all(*ids: int):
    return lambda evs: all(any(e.goal_id == g and e.kind == B.ACCEPTED for e in evs) for g in ids)


def wait_until(cond, wall: float, what: str) -> None:
    deadline = time.monotonic() + wall
    for _ in range(10_000):
        if cond():
            return
        if time.monotonic() > deadline:
            break
        time.sleep(0.05)
    pytest.fail(f"timed out after {wall} s waiting for {what}")


# ---------------------------------------------------------------------------- cancel faults

def test_cancel_answers_are_bounded(ros):
    """Every CancelGoal answer ends the goal within the cancel wait: refused (kept running),
    ERROR_GOAL_TERMINATED without a result, no answer at all, or a slow answer (cancelled)."""
    hang = {"result": "hang", "feedback_hz": 0}
    specs = [{"name": "/r_refuse/work", "cancel": "refuse", **hang},
             {"name": "/r_term/work", "cancel_code": 3, **hang},
             {"name": "/r_mute/work", "cancel_delay": 60, **hang},
             {"name": "/r_slow/work", "cancel_delay": 0.8, **hang}]
    wait = 2.0
    with robots(ros, specs) as fleet, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=wait) as b:
        reqs = [goal(i + 1, s["name"]) for i, s in enumerate(specs)]
        assert all(c.ok for c in b.preflight(reqs, timeout=15))
        for r in reqs:
            b.send_goal(r)
        events = collect(b, [], accepted_all(1, 2, 3, 4), wall=10)
        assert all(kinds(events, i) == [B.ACCEPTED] for i in (1, 2, 3, 4)), events
        t = time.monotonic()
        for r in reqs:
            b.cancel_goal(r.goal_id)
        events = collect(b, events, ended(1, 2, 3, 4), wall=wait + 5)
        took = time.monotonic() - t
        assert took < wait + 1.5, took
        refused, term, mute, slow = (terminal(events, i) for i in (1, 2, 3, 4))
        assert refused.kind == B.LOST and "refused to cancel" in refused.detail
        assert term.kind == B.LOST and "ERROR_GOAL_TERMINATED" in term.detail
        assert mute.kind == B.LOST and "no answer to the cancel request" in mute.detail
        assert slow.kind == B.CANCELLED
        for ev in (refused, term, mute):
            assert "/work'" in ev.detail and f"{wait:g} s" in ev.detail
        recs = fleet.records()
        # the terminated goal's result was asked for again after the code-3 answer
        term_uuid = next(r["uuid"] for r in recs if r["server"] == "/r_term/work" and r["event"] == "accepted")
        assert sum(r["event"] == "result_request" and r.get("uuid") == term_uuid for r in recs) == 2
        assert {r["server"] for r in recs if r["event"] == "cancel_request"} == {s["name"] for s in specs}


def test_result_racing_a_refused_cancel_is_succeeded(ros):
    """A goal that succeeds just after refusing its cancellation counts as succeeded."""
    specs = [{"name": "/r_race/work", "result": "hang", "cancel": "race", "race_delay": 0.3}]
    with robots(ros, specs) as fleet, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=3.0) as b:
        assert b.preflight([goal(1, "/r_race/work")], timeout=15)[0].ok
        b.send_goal(goal(1, "/r_race/work"))
        events = collect(b, [], accepted_all(1), wall=5)
        b.cancel_goal(1)
        events = collect(b, events, ended(1), wall=5)
        assert kinds(events, 1) == [B.ACCEPTED, B.SUCCEEDED], events
        assert terminal(events, 1).result["sequence"][:2] == [0, 1]
        recs = [r["event"] for r in fleet.records()]
        assert recs.index("cancel_answer") < recs.index("succeeded")     # refusal went first


def test_restarted_robot_answers_unknown_goal(ros):
    """Killed and restarted at once: the new process does not know the goal; the cancel's
    ERROR_UNKNOWN_GOAL_ID loses the goal at once, and the next goal runs on the new process."""
    specs = [{"name": "/r1/work", "result": "hang", "feedback_hz": 10}]
    wait = 4.0
    fleet = Robots(ros, specs, "r1", "action_robots", "/")
    try:
        fleet.start()
        with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=wait,
                         feedback=False) as b:
            assert b.preflight([goal(1, "/r1/work")], timeout=15)[0].ok
            b.send_goal(goal(1, "/r1/work"))
            events = collect(b, [], accepted_all(1), wall=5)
            fleet.kill()
            fleet.start()
            # the dead participant is still in the graph (3 s lease): two servers on the name,
            # which the backend warns about; then the new one is discovered and matched
            events = collect(b, events, lambda evs: any(e.kind == B.WARNING for e in evs), wall=8)
            warnings = [e for e in events if e.kind == B.WARNING]
            assert len(warnings) == 1 and "/r1/work" in warnings[0].detail
            assert "2 servers" in warnings[0].detail
            time.sleep(0.5)
            t = time.monotonic()
            b.cancel_goal(1)
            events = collect(b, events, ended(1), wall=wait + 3)
            lost = terminal(events, 1)
            assert lost.kind == B.LOST and "ERROR_UNKNOWN_GOAL_ID" in lost.detail, events
            assert time.monotonic() - t < wait, "lost on the answer, not at the deadline"
            assert not any(e.kind == B.FEEDBACK for e in events)          # feedback=False
            recs = fleet.records()
            assert any(r["event"] == "cancel_answer" and r["code"] == 2 for r in recs)
    finally:
        fleet.stop()


# ---------------------------------------------------------------------------- the graph

def test_wrong_type_and_busy_and_feedback(ros):
    """Preflight names a server of another type as a type mismatch at once; a busy robot
    rejects a second goal; feedback arrives only from the servers it was asked for."""
    specs = [{"name": "/r_fb/work", "duration": 0.6, "feedback_hz": 10},
             {"name": "/r_quiet/work", "duration": 0.6, "feedback_hz": 10, "busy": "reject"},
             {"name": "/r_typed/work", "type": NESTED}]
    with robots(ros, specs), \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], feedback=["/r_fb/work"],
                        feedback_interval=0.0) as b:
        t = time.monotonic()
        checks = b.preflight([goal(1, "/r_fb/work"), goal(2, "/r_quiet/work"),
                              goal(3, "/r_typed/work")], timeout=20)
        assert time.monotonic() - t < 10, "a mismatch is found without waiting for the timeout"
        ok = {c.server: c for c in checks}
        assert ok["/r_fb/work"].ok and ok["/r_quiet/work"].ok
        bad = ok["/r_typed/work"]
        assert not bad.ok and bad.problem == B.MISMATCH and bad.nodes == ("/action_robots",)
        assert bad.message == (f"action server /r_typed/work has type {NESTED} (nodes /action_robots), "
                               f"not {FIB} as the config says")
        for g in (goal(1, "/r_fb/work"), goal(2, "/r_quiet/work"), goal(3, "/r_quiet/work")):
            b.send_goal(g)
        events = collect(b, [], ended(1, 2, 3), wall=10)
        assert kinds(events, 1) == [B.ACCEPTED, B.SUCCEEDED]
        assert sorted([kinds(events, 2), kinds(events, 3)]) == [[B.ACCEPTED, B.SUCCEEDED], [B.REJECTED]]
        fb = [e for e in events if e.kind == B.FEEDBACK]
        assert len(fb) >= 3 and {e.goal_id for e in fb} == {1}        # 10 Hz for 0.6 s, one server
        accepted = [e for e in events if e.kind == B.ACCEPTED]
        assert all(re.fullmatch(r"[0-9a-f]{32}", e.uuid) for e in accepted)
        assert len({e.uuid for e in accepted}) == len(accepted)


def test_second_server_appearing_is_warned_once(ros):
    specs = [{"name": "/r1/work", "duration": 0.1, "feedback_hz": 0}]
    with robots(ros, specs, name="mine"), \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"]) as b:
        assert b.preflight([goal(1, "/r1/work")], timeout=15)[0].ok
        b.send_goal(goal(1, "/r1/work"))                  # the run is under way
        events = collect(b, [], ended(1), wall=5)
        assert kinds(events, 1) == [B.ACCEPTED, B.SUCCEEDED]
        with robots(ros, specs, name="theirs", node="action_robots", namespace="/other_user"):
            events = collect(b, events, lambda evs: any(e.kind == B.WARNING for e in evs), wall=8)
            time.sleep(2.5)          # past the next check: no second warning
            events.extend(b.wait(b.now()))
        warnings = [e.detail for e in events if e.kind == B.WARNING]
        assert len(warnings) == 1, warnings
        assert "/r1/work" in warnings[0] and "/action_robots" in warnings[0] \
            and "/other_user/action_robots" in warnings[0]


# ---------------------------------------------------------------------------- end to end

def _compose(ros) -> Path:
    net = ros["tmp"] / "nav.json"
    res = subprocess.run([*GSPNR, "compose", str(ROOT / "models" / "navigation.yaml"), "-o", str(net)],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 0, res.stderr
    return net


def _nav_specs(**kw) -> list[dict]:
    # the config's goals have order <mean> (10 or 20): 0.1 or 0.2 s at SCALE
    return [{"name": f"/robot_{i}/navigate", "per_order": 1 / SCALE, **kw} for i in (1, 2)]


def _execute(ros, net: Path, log: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(NAV_CFG), "--backend", "ros2",
           "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=ros["env"], start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        pytest.fail(f"gspnr execute did not end within {timeout} s")
    finally:
        _kill_group(proc)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _events(log: Path) -> list[dict]:
    return [json.loads(x) for x in log.read_text().splitlines() if x.endswith("}")] if log.exists() else []


def test_duplicate_servers_refused_at_preflight(ros):
    net = _compose(ros)
    log = ros["tmp"] / "run.jsonl"
    with robots(ros, _nav_specs(), name="ours", namespace="/alice"), \
            robots(ros, _nav_specs()[:1], name="theirs", namespace="/bob"):
        res = _execute(ros, net, log, "--max-time", "100", "--server-timeout", "15")
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: action server /robot_1/navigate (test_msgs/action/Fibonacci) is "
                               "offered by 2 servers (nodes /alice/action_robots, /bob/action_robots)"), lines
    assert lines[0].endswith("nothing was sent")
    assert not log.exists()


def test_uuids_logged_then_cancelled_by_a_later_backend(ros):
    """The run log's accepted events carry the robots' goal UUIDs; after the executor is
    SIGKILLed (goals left running), cancel_previous cancels exactly those goals by id."""
    net = _compose(ros)
    log = ros["tmp"] / "run.jsonl"
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(NAV_CFG), "--backend", "ros2",
           "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log),
           "--max-time", "100000", "--server-timeout", "15"]
    with robots(ros, _nav_specs(result="hang", feedback_hz=0)) as fleet:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                env=ros["env"], start_new_session=True)
        try:
            wait_until(lambda: sum(e["event"] == "goal" and e["status"] == "accepted" for e in _events(log)) >= 1,
                       30, "an accepted goal")
        finally:
            _kill_group(proc, signal.SIGKILL)
            proc.stderr.close()
        accepted = [e for e in _events(log) if e["event"] == "goal" and e["status"] == "accepted"]
        robot_side = {r["uuid"]: r["server"] for r in fleet.records() if r["event"] == "accepted"}
        assert accepted and all(robot_side.get(e["uuid"]) == e["server"] for e in accepted)
        unknown = "0123456789abcdef0123456789abcdef"
        previous = [(e["server"], e["action_type"], e["uuid"]) for e in accepted]
        with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=3.0) as b:
            t = time.monotonic()
            b.cancel_previous(previous + [("/robot_2/navigate", FIB, unknown)])
            assert time.monotonic() - t < 3.5
        recs = fleet.records()
        assert {r["uuid"] for r in recs if r["event"] == "canceled"} == {e["uuid"] for e in accepted}
        assert any(r["event"] == "cancel_answer" and r["uuid"] == unknown and r["code"] == 2 for r in recs)


def test_stop_during_a_racing_cancel_logs_succeeded(ros):
    """SIGINT while goals run on robots that refuse the cancel and then succeed: the log says
    succeeded (not lost), and the run ends cleanly."""
    net = _compose(ros)
    log = ros["tmp"] / "run.jsonl"
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(NAV_CFG), "--backend", "ros2",
           "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log),
           "--max-time", "100000", "--server-timeout", "15"]
    with robots(ros, _nav_specs(result="hang", cancel="race", race_delay=0.3, feedback_hz=0)):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                env=ros["env"], start_new_session=True)
        try:
            wait_until(lambda: any(e["event"] == "goal" and e["status"] == "accepted" for e in _events(log)),
                       30, "an accepted goal")
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.wait(20) == 130, proc.stderr.read()
        finally:
            _kill_group(proc, signal.SIGKILL)
            proc.stderr.close()
    events = _events(log)
    accepted = {e["goal_id"] for e in events if e["event"] == "goal" and e["status"] == "accepted"}
    ends = {e["goal_id"]: e for e in events if e["event"] == "goal"
            and e["status"] not in ("sent", "accepted", "feedback")}
    assert accepted and accepted <= set(ends)
    assert all(ends[g]["status"] == "succeeded" for g in accepted), [ends[g] for g in accepted]
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "interrupted"
    assert "lost" not in end["goals"] and end["goals"]["succeeded"] >= len(accepted)
