"""``gspnr execute`` with ``execution/solar_farm_nav2.yaml`` over real ROS 2 against a Nav2-shaped
fleet: ``nav2_msgs/action/NavigateToPose`` built here from Nav2's public action definition
(``tests/support/nav2_msgs_build.py``, cached in ``.venv/nav2_msgs-build``), served by the
kinematic fleet simulator ``tests/support/nav2_fleet.py`` (its own process).

Network rule and processes: ``tests/support/ros.py``.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
import time

import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs.action")

from support import nav2_msgs_build  # noqa: E402
from support.ros import GSPNR, ROOT, SUPPORT, read_jsonl, stop  # noqa: E402
from support.ros import ros as ros_base  # noqa: E402,F401

FLEET = SUPPORT / "nav2_fleet.py"
CFG = ROOT / "execution" / "solar_farm_nav2.yaml"
MAP = ROOT / "maps" / "solar_farm.yaml"
SCALE = 20.0            # model time units per wall second; travel: 1 m per time unit
MAX_TIME = 400          # model time: 20 wall seconds


@pytest.fixture(scope="session")
def nav2_prefix():
    """The built nav2_msgs install prefix (built once, then reused from the cache)."""
    try:
        return nav2_msgs_build.ensure_built()
    except nav2_msgs_build.BuildUnavailable as e:
        pytest.skip(str(e))


@pytest.fixture
def ros(nav2_prefix, ros_base):
    """The test's ROS environment, with the built nav2_msgs importable in child processes."""
    ros_base.env = nav2_msgs_build.runtime_env(nav2_prefix, ros_base.env)
    return ros_base


@contextlib.contextmanager
def fleet(ros, spec: dict):
    path, record = ros.tmp / "fleet.json", ros.tmp / "fleet.jsonl"
    path.write_text(json.dumps(spec))
    proc = ros.start([sys.executable, str(FLEET), "--spec", str(path), "--record", str(record)], "fleet",
                     wall=20)
    try:
        yield lambda: read_jsonl(record)
    finally:
        stop(proc)


def _nodes() -> dict[str, tuple[float, float]]:
    m = yaml.safe_load(MAP.read_text())
    return {n["name"]: (float(n["x"]), float(n["y"])) for n in m["nodes"]}


def _fleet_spec(**over) -> dict:
    cfg = yaml.safe_load(CFG.read_text())
    spec = {"robots": [{"namespace": r["namespace"], "start": [0.0, 0.0]} for r in cfg["robots"]],
            "speed": SCALE, "feedback_hz": 10, "seed": 5, "fail_prob": 0.25, "fail_goals": [0],
            "error_codes": [[9003, "TIMEOUT: no progress for 10 s"], [9000, "UNKNOWN: planner failed"]],
            # inspect / dock / charge: goal order = the model's mean -> mean / SCALE wall seconds
            "fibonacci": [{"name": f"{r['namespace']}/{s}", "per_order": 1.0 / SCALE, "feedback_hz": 0}
                          for r in cfg["robots"] for s in ("inspect_panel", "dock", "charge")]}
    spec.update(over)
    return spec


def _yaw(q) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_solar_farm_nav2_run_reaches_max_time_with_nav2_error_codes(ros, tmp_path):
    net, policy, log = tmp_path / "sf.json", tmp_path / "p.npz", tmp_path / "run.jsonl"
    for cmd in ([*GSPNR, "compose", str(ROOT / "models" / "solar_farm.yaml"), "-o", str(net)],
                [*GSPNR, "solve", str(net), "--objective", "average", "-o", str(policy)]):
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert res.returncode == 0, res.stderr
    with fleet(ros, _fleet_spec()) as records:
        cmd = [*GSPNR, "execute", str(net), "-p", str(policy), "--config", str(CFG), "--backend", "ros2",
               "--time-scale", str(SCALE), "--domain-id", str(ros["domain"]), "--log", str(log),
               "--max-time", str(MAX_TIME), "--server-timeout", "15", "--seed", "1"]
        t0 = time.monotonic()
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=ros["env"],
                             timeout=MAX_TIME / SCALE + 120)      # a hang guard (start-up on a busy machine)
        wall = time.monotonic() - t0
        fleet_events = records()
    assert res.returncode == 0, res.stderr[-3000:]
    events = [json.loads(x) for x in log.read_text().splitlines()]
    end = events[-1]
    assert end["event"] == "end" and end["reason"] == "max_time", end
    # model time is wall time x SCALE from the start event (not from the process's start-up)
    assert abs((end["wall"] - events[0]["wall"]) * SCALE - end["time"]) <= 0.1 * end["time"], end

    # every goal sent has exactly one outcome in the log (none left open at max-time)
    goals = [e for e in events if e.get("event") == "goal"]
    sent = {e["goal_id"] for e in goals if e["status"] == "sent"}
    outcomes: dict[int, list[str]] = {}
    for e in goals:
        if e["status"] in ("succeeded", "rejected", "aborted", "cancelled", "timeout", "lost"):
            outcomes.setdefault(e["goal_id"], []).append(e["status"])
    assert sent and set(outcomes) == sent, sent ^ set(outcomes)
    assert all(len(v) == 1 for v in outcomes.values())
    nav = [e for e in goals if e.get("action_type") == "nav2_msgs/action/NavigateToPose"]
    assert sum(e["status"] == "succeeded" for e in nav) >= 5
    # Nav2's feedback (nested messages) arrives and is logged (feedback: true in the config)
    fb = [e["feedback"] for e in nav if e["status"] == "feedback"]
    assert fb and all(f["distance_remaining"] >= 0 and f["current_pose"]["header"]["frame_id"] == "map"
                      and set(f["navigation_time"]) == {"sec", "nanosec"} for f in fb), fb[:3]

    # the fleet's failures, with their Nav2 codes, are the log's aborted goals
    given = [e for e in fleet_events if e["event"] == "aborted"]
    assert given, "the fleet failed no goal"
    aborted = [e for e in nav if e["status"] == "aborted"]
    assert sorted((e["error_code"], e["error_msg"]) for e in aborted) == \
        sorted((e["code"], e["msg"]) for e in given)
    assert all(f"error_code {e['error_code']}: {e['error_msg']}" in e["detail"] for e in aborted)

    # the goals: a stamped header (ROS time of sending) and an orientation facing the target
    received = [e for e in fleet_events if e["event"] == "goal"]
    assert len(received) == sum(e["status"] == "sent" for e in nav)
    wall_start = events[0].get("wall", time.time() - wall - 60)
    nodes = set(_nodes().values())
    faced = 0
    for g in received:
        assert g["frame_id"] == "map"
        assert wall_start - 5 < g["stamp"] < time.time() + 1, g
        dx, dy = g["x"] - g["at"][0], g["y"] - g["at"][1]
        if tuple(g["at"]) in nodes and math.hypot(dx, dy) > 1e-6:   # leaving a map node
            assert abs(_yaw(g["orientation"]) - math.atan2(dy, dx)) < 1e-6, g
            faced += 1
    assert faced >= 5

    # gspnr report shows the codes
    res = subprocess.run([*GSPNR, "report", str(log), "--json"], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert res.returncode == 0, res.stderr
    codes = json.loads(res.stdout)["error_codes"]
    want: dict[str, int] = {}
    for e in given:
        want[str(e["code"])] = want.get(str(e["code"]), 0) + 1
    assert {c: v["count"] for c, v in codes.items()} == want
    res = subprocess.run([*GSPNR, "report", str(log), "-o", str(tmp_path / "report")],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 0, res.stderr
    for code in want:
        assert code in res.stdout + res.stderr      # the summary table names it
    table = (tmp_path / "report" / "table.md").read_text()
    assert "## Error codes" in table and all(f"`{c}`" in table for c in want)


# A client process (the built nav2_msgs is importable only in processes started with its paths).
PREEMPT_CLIENT = r"""
import json, sys, time
import rclpy
from rclpy.action import ActionClient
from nav2_msgs.action import NavigateToPose

rclpy.init()
node = rclpy.create_node("nav2_test_client")
client = ActionClient(node, NavigateToPose, "/r1/navigate_to_pose")
assert client.wait_for_server(timeout_sec=15), "no server"
feedback = []

def goal(x, y):
    g = NavigateToPose.Goal()
    g.pose.header.frame_id = "map"
    g.pose.pose.position.x, g.pose.pose.position.y = x, y
    f = client.send_goal_async(g, feedback_callback=lambda m: feedback.append(
        (time.monotonic(), m.feedback.distance_remaining)))
    rclpy.spin_until_future_complete(node, f, timeout_sec=10)
    h = f.result()
    assert h.accepted
    return h

first = goal(100.0, 0.0)          # 10 s at 10 m/s
t_end = time.monotonic() + 1.0
while time.monotonic() < t_end:
    rclpy.spin_once(node, timeout_sec=0.05)
n_first = len(feedback)
second = goal(0.0, 5.0)           # preempts the first
out = {}
for name, h in (("first", first), ("second", second)):
    f = h.get_result_async()
    rclpy.spin_until_future_complete(node, f, timeout_sec=15)
    r = f.result()
    out[name] = [r.status, r.result.error_code, r.result.error_msg]
out["feedback_first_second"] = n_first
out["distances"] = [d for _, d in feedback[:n_first]]
print(json.dumps(out))
node.destroy_node()
rclpy.shutdown()
"""


def test_fleet_preempts_like_nav2_and_gives_distance_feedback_at_10_hz(ros):
    spec = {"robots": [{"namespace": "/r1", "start": [0.0, 0.0]}], "speed": 10.0, "feedback_hz": 10}
    with fleet(ros, spec) as records:
        res = subprocess.run([sys.executable, "-c", PREEMPT_CLIENT], capture_output=True, text=True,
                             cwd=ROOT, env=ros["env"], timeout=45)
        events = records()
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["first"] == [6, 0, "preempted by a new goal"]      # ABORTED, as Nav2 ends it
    assert out["second"] == [4, 0, ""]                             # SUCCEEDED
    assert 7 <= out["feedback_first_second"] <= 12                 # ~10 Hz over one second
    d = out["distances"]
    assert d == sorted(d, reverse=True) and 85 < d[-1] < 95        # 10 m/s from 100 m
    kinds = [e["event"] for e in events]
    assert kinds == ["goal", "preempted", "goal", "succeeded"]
    # the second goal starts where the preempted one left the robot (~10 m along x)
    assert 8 < events[2]["at"][0] < 13 and events[3]["at"] == [0.0, 5.0]


POSES = r"""
import json, math
from nav2_msgs.action import NavigateToPose
from builtin_interfaces.msg import Time
from gspnr_cli.execution import rosenv
from gspnr_cli.execution.backend import GoalRequest
from gspnr_cli.execution.ros2 import _complete_poses

now = Time(sec=1234, nanosec=5)
def run(goal, origin):
    req = GoalRequest(goal_id=1, robot="r", namespace="/r", place="p", transition="t",
                      server="/r/navigate_to_pose", action_type="nav2_msgs/action/NavigateToPose",
                      goal=goal, mean=1.0, origin=origin)
    msg = rosenv.goal_message(NavigateToPose, goal)
    _complete_poses(msg, req, now)
    p = msg.pose
    return [p.header.stamp.sec, p.header.stamp.nanosec, p.pose.orientation.z, p.pose.orientation.w]

pos = {"position": {"x": 0.0, "y": 17.0}}
out = {
  "computed": run({"pose": {"header": {"frame_id": "map"}, "pose": pos}}, (0.0, 0.0)),
  "given": run({"pose": {"header": {"frame_id": "map", "stamp": {"sec": 7}},
                          "pose": {**pos, "orientation": {"z": 1.0, "w": 0.0}}}}, (0.0, 0.0)),
  "no_origin": run({"pose": {"pose": pos}}, None),
  "diagonal": run({"pose": {"pose": {"position": {"x": -23.0, "y": 0.0}}}}, (0.0, 17.0)),
}
print(json.dumps(out))
"""


def test_goal_poses_get_a_stamp_and_face_their_destination_unless_the_config_gives_them(ros):
    res = subprocess.run([sys.executable, "-c", POSES], capture_output=True, text=True, cwd=ROOT,
                         env=ros["env"], timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    s = math.sqrt(0.5)
    assert out["computed"] == pytest.approx([1234, 5, s, s])         # yaw +90°: north to P2
    assert out["given"] == [7, 0, 1.0, 0.0]                          # the config's stamp, orientation
    assert out["no_origin"] == [1234, 5, 0.0, 1.0]                   # no origin: identity
    yaw = math.atan2(-17.0, -23.0)
    assert out["diagonal"] == pytest.approx([1234, 5, math.sin(yaw / 2), math.cos(yaw / 2)])
