"""The ROS 2 backend and ``gspnr execute`` against robots that behave unlike ``gspnr mock-robots``.

The robots are ``tests/support/action_robots.py``: action servers written from the action
protocol (services and topics), independently of the mock and of rclpy's ActionServer, each in
a process of its own, with the faults real fleets show: feedback at 10 Hz, goals rejected while
busy, slow or refused cancels, cancels answered with every return code, a process killed and
restarted at once, a server of the wrong action type, two servers on one name.

Network rule and processes: ``tests/support/ros.py`` (loopback discovery, a ROS domain of each
test's own, every process a test starts stopped by it).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs.action")

from gspnr_cli.execution import backend as B
from gspnr_cli.execution.ros2 import Ros2Backend
from support.ros import GSPNR, NAV_CFG, Robots, compose, read_jsonl, robots, ros, stop  # noqa: F401
from support.ros import wait_until

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")

FIB = "test_msgs/action/Fibonacci"
NESTED = "test_msgs/action/NestedMessage"
SCALE = 100.0                    # model time units per wall second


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


# ---------------------------------------------------------------------------- cancel faults

def test_cancel_answers_are_bounded(ros):
    """Every CancelGoal answer ends the goal within the cancel wait: refused (kept running),
    ERROR_GOAL_TERMINATED without a result, ERROR_UNKNOWN_GOAL_ID (at once), no answer at all,
    or a slow answer (cancelled)."""
    hang = {"result": "hang", "feedback_hz": 0}
    specs = [{"name": "/r_refuse/work", "cancel": "refuse", **hang},
             {"name": "/r_term/work", "cancel_code": 3, **hang},
             {"name": "/r_unknown/work", "cancel_code": 2, **hang},
             {"name": "/r_mute/work", "cancel_delay": 60, **hang},
             {"name": "/r_slow/work", "cancel_delay": 0.8, **hang}]
    wait = 2.0
    with robots(ros, specs) as fleet, \
            Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=wait) as b:
        reqs = [goal(i + 1, s["name"]) for i, s in enumerate(specs)]
        assert all(c.ok for c in b.preflight(reqs, timeout=15))
        for r in reqs:
            b.send_goal(r)
        events = collect(b, [], accepted_all(1, 2, 3, 4, 5), wall=10)
        assert all(kinds(events, i) == [B.ACCEPTED] for i in (1, 2, 3, 4, 5)), events
        t = time.monotonic()
        for r in reqs:
            b.cancel_goal(r.goal_id)
        events = collect(b, events, ended(1, 2, 3, 4, 5), wall=wait + 5)
        took = time.monotonic() - t
        assert took < wait + 1.5, took
        refused, term, unknown, mute, slow = (terminal(events, i) for i in (1, 2, 3, 4, 5))
        assert refused.kind == B.LOST and "refused to cancel" in refused.detail
        assert term.kind == B.LOST and "ERROR_GOAL_TERMINATED" in term.detail
        # lost on the answer (the detail names it), not when the cancel wait is over
        assert unknown.kind == B.LOST and "ERROR_UNKNOWN_GOAL_ID" in unknown.detail
        assert f"{wait:g} s" not in unknown.detail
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


def test_restarted_robot_is_warned_about_and_its_goal_lost_on_its_answer(ros):
    """Killed and restarted at once (the dead process stays in the graph: a 20 s lease): the
    second server on the name is warned about once; a cancel sent once the new process knows
    our client is answered by it (ERROR_UNKNOWN_GOAL_ID), or the result request the backend
    sends on seeing the new process is (UNKNOWN): either way the goal is lost on the new
    process's answer, well before the cancel wait; without feedback subscriptions no feedback
    arrives (the robot sends it at 10 Hz)."""
    specs = [{"name": "/r1/work", "result": "hang", "feedback_hz": 10}]
    wait = 20.0
    fleet = Robots(ros, specs, "r1", env=ros.profile_env(lease=20))
    try:
        fleet.start()
        with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=wait,
                         feedback=False) as b:
            assert b.preflight([goal(1, "/r1/work")], timeout=15)[0].ok
            b.send_goal(goal(1, "/r1/work"))
            events = collect(b, [], accepted_all(1), wall=5)
            fleet.kill()
            fleet.start()
            new = fleet.proc.pid
            events = collect(b, events, lambda evs: any(e.kind == B.WARNING for e in evs), wall=15)
            warnings = [e for e in events if e.kind == B.WARNING]
            assert len(warnings) == 1 and "/r1/work" in warnings[0].detail
            assert "2 servers" in warnings[0].detail
            wait_until(lambda: any(r["event"] == "clients" and r["pid"] == new and r["count"] >= 1
                                   for r in fleet.records()), 10, "the restarted robot to see the client")
            b.cancel_goal(1)
            events = collect(b, events, ended(1), wall=wait)
            lost = terminal(events, 1)
            assert lost.kind == B.LOST, events
            assert "ERROR_UNKNOWN_GOAL_ID" in lost.detail or "restarted" in lost.detail, lost.detail
            mine = lost_uuid(events, 1)
            answered = [r for r in fleet.records() if r["pid"] == new and r.get("uuid") == mine
                        and ((r["event"] == "cancel_answer" and r["code"] == 2)
                             or (r["event"] == "result_request" and r["known"] is False))]
            assert answered, "the new process answered for the goal"
            assert not any(e.kind == B.FEEDBACK for e in events)          # feedback=False
    finally:
        fleet.stop()


def test_restart_loses_a_goal_without_timeout(ros):
    """Killed and restarted at once, nobody cancelling: the goal (no timeout) is lost as soon as
    the new process answers the result request the backend sends on seeing it (UNKNOWN), while
    the dead process is still in the graph (its 20 s lease); the next goal runs on the new one."""
    hang = [{"name": "/r1/work", "result": "hang", "feedback_hz": 0}]
    fleet = Robots(ros, hang, "r1", env=ros.profile_env(lease=20))
    try:
        fleet.start()
        with Ros2Backend(time_scale=SCALE, domain_id=ros["domain"], cancel_wait=3.0, feedback=False) as b:
            assert b.preflight([goal(1, "/r1/work")], timeout=15)[0].ok
            b.send_goal(goal(1, "/r1/work"))
            events = collect(b, [], accepted_all(1), wall=5)
            fleet.kill()
            fleet.set_specs([{"name": "/r1/work", "duration": 0.1, "feedback_hz": 0}])
            fleet.start()
            new = fleet.proc.pid
            events = collect(b, events, ended(1), wall=20)
            lost = terminal(events, 1)
            assert lost.kind == B.LOST and "restarted" in lost.detail and "'/r1/work'" in lost.detail, events
            # lost on the new process's answer, not because the dead one left the graph
            assert len(b._processes("/r1/work")) == 2
            recs = fleet.records()
            assert any(r["event"] == "result_request" and r["pid"] == new and r["known"] is False
                       and r["uuid"] == lost_uuid(events, 1) for r in recs)
            b.send_goal(goal(2, "/r1/work"))
            events = collect(b, events, ended(2), wall=10)
            assert kinds(events, 2) == [B.ACCEPTED, B.SUCCEEDED]
            assert any(r["event"] == "succeeded" and r["pid"] == new for r in fleet.records())
    finally:
        fleet.stop()


def lost_uuid(events, goal_id: int) -> str:
    return next(e.uuid for e in events if e.goal_id == goal_id and e.kind == B.ACCEPTED)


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

def _compose(ros):
    return compose(ros.tmp)


def _nav_specs(**kw) -> list[dict]:
    # the config's goals have order <mean> (10 or 20): 0.1 or 0.2 s at SCALE
    return [{"name": f"/robot_{i}/navigate", "per_order": 1 / SCALE, **kw} for i in (1, 2)]


def _execute(ros, net, log, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(NAV_CFG), "--backend", "ros2",
           "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log), *args]
    proc = ros.start(cmd, "execute", ready=False)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop(proc)
        pytest.fail(f"gspnr execute did not end within {timeout} s")
    return subprocess.CompletedProcess(cmd, proc.returncode, out, ros.stderr("execute"))


def _events(log) -> list[dict]:
    return read_jsonl(log)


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
        proc = ros.start(cmd, "execute", ready=False, stdout=subprocess.DEVNULL)
        try:
            wait_until(lambda: sum(e["event"] == "goal" and e["status"] == "accepted" for e in _events(log)) >= 1,
                       30, "an accepted goal")
        finally:
            stop(proc, signal.SIGKILL)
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
        proc = ros.start(cmd, "execute", ready=False, stdout=subprocess.DEVNULL)
        try:
            wait_until(lambda: any(e["event"] == "goal" and e["status"] == "accepted" for e in _events(log)),
                       30, "an accepted goal")
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.wait(20) == 130, ros.stderr("execute")
        finally:
            stop(proc, signal.SIGKILL)
    events = _events(log)
    accepted = {e["goal_id"] for e in events if e["event"] == "goal" and e["status"] == "accepted"}
    ends = {e["goal_id"]: e for e in events if e["event"] == "goal"
            and e["status"] not in ("sent", "accepted", "feedback")}
    assert accepted and accepted <= set(ends)
    assert all(ends[g]["status"] == "succeeded" for g in accepted), [ends[g] for g in accepted]
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "interrupted"
    assert "lost" not in end["goals"] and end["goals"]["succeeded"] >= len(accepted)


def test_restarted_robots_goals_are_lost_and_retried(ros):
    """gspnr execute, goals without a timeout: the robots' process is killed and restarted at
    once; each running goal is logged lost (restarted), retried (attempt 2) on the new process,
    and succeeds there; the run goes on and stops cleanly."""
    net = _compose(ros)
    cfg = ros.tmp / "navigation-no-timeout.yaml"
    cfg.write_text(NAV_CFG.read_text().replace("    timeout: 200", "    # no timeout"))
    assert "timeout:" not in cfg.read_text().split("activities:")[1]
    log = ros.tmp / "run.jsonl"
    cmd = [*GSPNR, "execute", str(net), "-p", "first", "--config", str(cfg), "--backend", "ros2",
           "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log),
           "--max-time", "100000", "--server-timeout", "15"]
    fleet = Robots(ros, _nav_specs(result="hang", feedback_hz=0), env=ros.profile_env(lease=20))
    try:
        fleet.start()
        proc = ros.start(cmd, "execute", ready=False, stdout=subprocess.DEVNULL)
        wait_until(lambda: len({e["robot"] for e in _events(log) if e["event"] == "goal"
                                and e["status"] == "accepted"}) == 2, 30, "both robots' goals accepted", proc)
        running = {e["goal_id"]: e for e in _events(log) if e["event"] == "goal" and e["status"] == "sent"}
        fleet.kill()
        fleet.set_specs(_nav_specs(feedback_hz=0))
        fleet.start()
        new = fleet.proc.pid
        wait_until(lambda: sum(e["event"] == "goal" and e["status"] == "succeeded" and e["attempt"] == 2
                               for e in _events(log)) >= 2, 30, "both retries succeeded", proc)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(20) == 130, ros.stderr("execute")
    finally:
        fleet.stop()
    events = _events(log)
    lost = [e for e in events if e["event"] == "goal" and e["status"] == "lost"]
    assert {e["goal_id"] for e in lost} == set(running)
    assert all("restarted" in e["detail"] and e["server"] in e["detail"] for e in lost)
    for e in lost:       # the retry: same robot and place, attempt 2, on the new process
        retry = next(x for x in events if x["event"] == "goal" and x["status"] == "sent"
                     and x["seq"] > e["seq"] and x["robot"] == e["robot"])
        assert retry["place"] == e["place"] and retry["attempt"] == 2
    got = [r for r in fleet.records() if r["pid"] == new and r["event"] == "accepted"]
    assert len(got) >= 2
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "interrupted" and end["goals"]["lost"] == 2
