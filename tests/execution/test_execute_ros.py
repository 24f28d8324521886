"""``gspnr execute --backend ros2`` end to end: the executor and ``gspnr mock-robots`` in two
processes talking real ROS 2 (rclpy, Fast DDS).

Every test composes its net into a temporary directory, starts the mock robots (recording
every goal they see), runs the executor as a subprocess and then checks the run log against
the net and the config, independently of the executor's own bookkeeping:

- every goal event names the robot's namespace (from the config) and a server under it;
- the goals the log says were sent are the goals the mock servers received, server by server;
- replaying the log's ``fired`` events from the net's initial marking, each fired transition
  was enabled, each robot moved from where it was along an arc of that transition, the robots'
  places add up to the marking of robot places after every firing, the logged markings are the
  replayed ones and the ``end`` event's marking is the final one;
- every goal sent in a session ended (a terminal status) before that session's ``end``.

Network rule and processes: ``tests/support/ros.py``.
"""

from __future__ import annotations

import collections
import contextlib
import fnmatch
import json
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("test_msgs.action")

from gspnr_cli.io import load_net
from gspnr_cli.execution.runlog import read_log
from gspnr_cli.model.net import ROBOT, marking_text

from support.ros import GSPNR, NAV_CFG, ROOT, read_jsonl, ros, stop, wait_until  # noqa: E402,F401

SF_CFG = ROOT / "execution" / "solar_farm.yaml"
TERMINAL = {"succeeded", "aborted", "rejected", "cancelled", "timeout", "lost"}


# ---------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """Nets composed from the shipped missions and their solved policies (solar farm: lazily)."""
    d = tmp_path_factory.mktemp("models")
    cache: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in cache:
            if name in ("nav", "sf"):
                mission = {"nav": "navigation", "sf": "solar_farm"}[name]
                out = d / f"{name}.json"
                gspnr("compose", str(ROOT / "models" / f"{mission}.yaml"), "-o", str(out))
            elif name == "nav_policy":
                out = d / "nav.npz"
                gspnr("solve", str(get("nav")), "-o", str(out))
            elif name == "sf_policy":
                out = d / "sf.npz"
                gspnr("solve", str(get("sf")), "--objective", "average", "-o", str(out), timeout=120)
            else:
                raise KeyError(name)
            cache[name] = out
        return cache[name]

    return get


# ---------------------------------------------------------------------------- processes

def gspnr(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """A gspnr command that must succeed (no ROS involved)."""
    res = subprocess.run([*GSPNR, *args], check=False, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert res.returncode == 0, (args, res.stderr)
    return res


class Mock:
    def __init__(self, proc: subprocess.Popen, record: Path):
        self.proc = proc
        self.record = record

    def records(self) -> list[dict]:
        if not self.record.exists():
            return []
        return [json.loads(line) for line in self.record.read_text().splitlines() if line.endswith("}")]


@contextlib.contextmanager
def mock_robots(ros, config: Path, *args: str, scale: float = 100.0, net: Path | None = None,
                env: dict | None = None):
    """``gspnr mock-robots CONFIG --record ...`` in the background; waits (bounded) for its
    ``ready`` line; always stopped (SIGTERM, then SIGKILL)."""
    record = ros.tmp / "mock-record.jsonl"
    cmd = [*GSPNR, "mock-robots", str(config), "--time-scale", str(scale), "--seed", "7",
           "--record", str(record), "--domain-id", str(ros.domain), *args]
    if net is not None:
        cmd += ["--net", str(net)]
    proc = ros.start(cmd, "mock", env=env)
    try:
        yield Mock(proc, record)
    finally:
        stop(proc)


def execute_cmd(ros, net: Path, policy: str, config: Path, *args: str, log: Path | None = None,
                scale: float = 100.0) -> list[str]:
    cmd = [*GSPNR, "execute", str(net), "-p", policy, "--config", str(config), "--backend", "ros2",
           "--time-scale", str(scale), "--domain-id", str(ros["domain"]), "--server-timeout", "20", *args]
    if log is not None:
        cmd += ["--log", str(log)]
    return cmd


def execute(ros, *a, timeout: float = 60, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """Run the executor to its end (killed, and the test failed, after ``timeout`` s)."""
    try:
        return subprocess.run(execute_cmd(ros, *a, **kw), check=False, capture_output=True, text=True,
                              cwd=ROOT, env={**ros["env"], **(env or {})}, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"gspnr execute did not end within {timeout} s: {e.stderr}")


@contextlib.contextmanager
def executor(ros, *a, env: dict | None = None, **kw):
    """The executor in the background (for signals); always stopped."""
    proc = ros.start(execute_cmd(ros, *a, **kw), "execute", env=env, ready=False)
    try:
        yield proc
    finally:
        stop(proc, signal.SIGKILL)


def log_events(path: Path) -> list[dict]:
    """The complete lines of a (possibly still growing) run log."""
    return read_jsonl(path)


# ---------------------------------------------------------------------------- log checks

class Config:
    """The robots and activities of an execution config, read from the YAML itself."""

    def __init__(self, path: Path):
        data = yaml.safe_load(path.read_text())
        self.robots = {r["id"]: r for r in data["robots"]}
        self.ns = {r["id"]: "/" + r["namespace"].strip("/") for r in data["robots"]}
        self.activities = [(re.sub(r"<[^>]*>", "*", a["place"]), a) for a in data["activities"]]

    def activity(self, place: str) -> dict | None:
        return next((a for pat, a in self.activities if fnmatch.fnmatchcase(place, pat)), None)

    def server(self, robot: str, place: str) -> str:
        a = self.activity(place)
        assert a is not None, f"no activity covers place {place}"
        return a["server"] if a["server"].startswith("/") else f"{self.ns[robot]}/{a['server']}"


def parse_marking(text: str, net) -> np.ndarray:
    m = np.zeros(net.n_places, dtype=np.int64)
    for part in filter(None, text.split(", ")):
        name, count = part.rsplit("=", 1)
        m[net.place_index[name]] = int(count)
    return m


def check_log(events: list[dict], net, cfg: Config) -> dict:
    """Check a run log against the net and the config (module docstring); returns what the
    replay found: the final marking and robot places, the fired events, the sessions."""
    pre, post, inh = net.pre.toarray(), net.post.toarray(), net.inhibit.toarray()
    robot_mask = np.asarray(net.role) == ROBOT
    start = events[0]
    assert start["event"] == "start"
    assert [e["seq"] for e in events] == list(range(len(events)))
    assert [(r["id"], r["namespace"]) for r in start["robots"]] == \
        [(i, cfg.ns[i]) for i in cfg.robots]
    m = np.asarray(net.initial, dtype=np.int64).copy()
    where = {i: r["place"] for i, r in cfg.robots.items()}
    cls = {i: r.get("class", "robot") for i, r in cfg.robots.items()}
    fired, goals = [], {}
    sessions = [[]]                       # goal ids sent per session (a resume starts one)
    ended: set[int] = set()
    decisions = firings = 0
    for e in events:
        kind = e["event"]
        if kind == "resume":
            assert parse_marking(e["marking"], net).tolist() == m.tolist(), "resumed from another marking"
            sessions.append([])
        elif kind == "decision":
            decisions += 1
        elif kind == "fired":
            t = net.transition_index[e["transition"]]
            assert np.all(m >= pre[t]), f"{e['transition']} fired but was not enabled at {marking_text(net.places, m)}"
            assert not np.any((inh[t] > 0) & (m >= inh[t])), f"{e['transition']} fired though inhibited"
            m = m - pre[t] + post[t]
            for mv in e["robots"]:
                r, src, dst = mv["robot"], mv["from"], mv["to"]
                assert where[r] == src, f"{r} moved from {src} but was at {where[r]}"
                assert pre[t][net.place_index[src]] > 0 and post[t][net.place_index[dst]] > 0, mv
                assert net.place_class[net.place_index[dst]] == cls[r], f"{r} moved into another class's place"
                where[r] = dst
            counts = collections.Counter(where.values())
            for p in np.flatnonzero(robot_mask):
                assert counts.get(net.places[p], 0) == m[p], \
                    f"after {e['transition']} (seq {e['seq']}): robots at {net.places[p]} do not give the marking"
            assert e["marking"] == marking_text(net.places, m)
            fired.append(e)
            firings += 1
        elif kind == "goal":
            r, gid, status = e["robot"], e["goal_id"], e["status"]
            assert r in cfg.robots and e["namespace"] == cfg.ns[r], e
            # every goal event names its server (docs/execution.md), the robot's own
            assert e["server"] == cfg.server(r, e["place"]) and e["server"].startswith(cfg.ns[r] + "/"), e
            assert e["action_type"] == cfg.activity(e["place"])["type"], e
            if status == "sent":
                assert gid not in goals, f"goal id {gid} sent twice"
                assert where[r] == e["place"], f"goal for {r} at {e['place']}, but it is at {where[r]}"
                goals[gid] = e
                sessions[-1].append(gid)
            else:
                assert gid in goals and goals[gid]["robot"] == r and goals[gid]["place"] == e["place"], e
                if status in TERMINAL:
                    assert gid not in ended, f"goal {gid} ended twice"
                    ended.add(gid)
        elif kind == "end":
            assert parse_marking(e["marking"], net).tolist() == m.tolist(), "end marking is not the replayed one"
            assert e["firings"] == firings and e["decisions"] == decisions
            open_goals = [g for g in sessions[-1] if g not in ended]
            assert not open_goals, f"goals left active at the end: {open_goals}"
            # the end's goal counts are whole-run totals (a resumed run continues the dead one's),
            # as `gspnr report` counts them: every goal status logged so far but accepted and feedback
            upto = events[:e["seq"]]
            counts = collections.Counter(x["status"] for x in upto if x["event"] == "goal"
                                         and x["status"] not in ("accepted", "feedback"))
            assert e["goals"] == dict(counts), (e["goals"], counts)
    return {"marking": m, "where": where, "fired": fired, "goals": goals, "sessions": sessions}


def check_record(events: list[dict], mock: Mock, cfg: Config, exact: bool = True) -> list[dict]:
    """The goals the mocks received are the ones the log sent, server by server (``exact``:
    as many; else: no goal the log did not send), each on its robot's server."""
    recs = mock.records()
    for r in recs:
        assert r["server"].startswith(cfg.ns[r["robot"]] + "/"), r
    got = collections.Counter((r["server"], r["robot"], json.dumps(r["goal"], sort_keys=True))
                              for r in recs if r["event"] == "goal")
    sent = collections.Counter((e["server"], e["robot"], json.dumps(e["goal"], sort_keys=True))
                               for e in events if e["event"] == "goal" and e["status"] == "sent")
    if exact:
        assert got == sent
    else:
        assert not (got - sent), got - sent
    for server in {s for s, _, _ in got}:
        ok_log = sum(1 for e in events if e["event"] == "goal" and e.get("server") == server
                     and e["status"] == "succeeded")
        ok_mock = sum(1 for r in recs if r["server"] == server and r["event"] == "succeeded")
        assert ok_log <= ok_mock, server
    return recs


def goal_events(events, status=None, robot=None):
    return [e for e in events if e["event"] == "goal" and (status is None or e["status"] == status)
            and (robot is None or e["robot"] == robot)]


def end_of(events) -> dict:
    assert events[-1]["event"] == "end", events[-1]
    return events[-1]


def variant(tmp: Path, base: Path, name: str, edit) -> Path:
    """A copy of a shipped config with ``edit(data)`` applied."""
    data = yaml.safe_load(base.read_text())
    edit(data)
    out = tmp / name
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


# ---------------------------------------------------------------------------- runs

def test_navigation_two_robots(ros, models):
    net_path, cfg = models("nav"), Config(NAV_CFG)
    log = ros["tmp"] / "run.jsonl"
    with mock_robots(ros, NAV_CFG) as mock:
        res = execute(ros, net_path, str(models("nav_policy")), NAV_CFG, "--max-time", "300", "--seed", "1",
                      "--json", log=log)
        assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["reason"] == "max_time" and summary["exit_code"] == 0
    events = log_events(log)
    end = end_of(events)
    assert end["reason"] == "max_time" and 300 <= end["time"] < 330
    # model time runs from the start of the run (x 100), not from before the servers' preflight
    for e in events:
        assert e["time"] <= (e["wall"] - events[0]["wall"]) * 100 + 1, e
    found = check_log(events, load_net(str(net_path)), cfg)
    check_record(events, mock, cfg)
    moved = {mv["robot"] for e in found["fired"] for mv in e["robots"]}
    assert moved == {"robot_1", "robot_2"}
    ok = goal_events(events, "succeeded")
    assert len(ok) >= 10 and {e["server"] for e in ok} == {"/robot_1/navigate", "/robot_2/navigate"}
    assert summary["robots"] == found["where"] and summary["firings"] == end["firings"]


def test_solar_farm_cooperative_recharge(ros, models):
    """Three robots of two classes; stop when a recharge starts, resume until it finished."""
    net_path, cfg = models("sf"), Config(SF_CFG)
    policy = str(models("sf_policy"))
    net = load_net(str(net_path))
    log = ros["tmp"] / "run.jsonl"
    with mock_robots(ros, SF_CFG, scale=200, net=net_path) as mock:
        res = execute(ros, net_path, policy, SF_CFG, "--until", "sum(Recharging_*) >= 2", "--max-time", "8000",
                      "--seed", "3", log=log, scale=200)
        assert res.returncode == 0, res.stderr
        assert end_of(log_events(log))["reason"] == "until"
        res = execute(ros, net_path, policy, SF_CFG, "--resume", str(log), "--until", "sum(Recharging_*) == 0",
                      "--max-time", "20000", scale=200)
        assert res.returncode == 0, res.stderr
    events = log_events(log)
    assert [e["reason"] for e in events if e["event"] == "end"] == ["until", "until"]
    found = check_log(events, net, cfg)
    recs = check_record(events, mock, cfg)

    done = [e for e in found["fired"] if e["transition"].startswith("FinishedRecharge_")]
    assert done, "no recharge finished"
    fire = done[0]
    node = fire["transition"].removeprefix("FinishedRecharge_")
    moves = {mv["robot"]: (mv["from"], mv["to"]) for mv in fire["robots"]}
    inspectors = [r for r in moves if cfg.robots[r]["class"] == "inspector"]
    assert len(moves) == 2 and len(inspectors) == 1 and "charger" in moves
    assert moves[inspectors[0]] == (f"Recharging_{node}_InspectorLow", f"{node}_InspectorHigh")
    assert moves["charger"] == (f"Recharging_{node}_Charger", f"{node}_Charger")
    # both goals of this cooperative firing succeeded before it fired
    before = [e for e in events if e["seq"] < fire["seq"] and e["event"] == "goal"
              and e["transition"] == fire["transition"]]
    for robot, server in ((inspectors[0], f"/{inspectors[0]}/dock"), ("charger", "/charger/charge")):
        mine = [e for e in before if e["robot"] == robot]
        assert [e["status"] for e in mine if e["status"] not in ("accepted", "feedback")] == ["sent", "succeeded"]
        assert {e["server"] for e in mine if "server" in e} == {server}
        assert sum(r["event"] == "succeeded" for r in recs if r["server"] == server) >= 1
    # the resumed run re-sent both recharge goals together, before anything fired
    resume = next(e for e in events if e["event"] == "resume")
    after = events[resume["seq"] + 1:]
    after = after[:next(i for i, e in enumerate(after) if e["event"] == "fired")]
    resent = [e for e in after if e["event"] == "goal" and e["status"] == "sent"
              and e["transition"] == fire["transition"]]
    assert {e["robot"] for e in resent} == {inspectors[0], "charger"}
    assert abs(resent[0]["seq"] - resent[1]["seq"]) == 1
    # three robots, two classes: every robot worked, each only on its class's servers
    servers = collections.defaultdict(set)
    for e in goal_events(events, "sent"):
        servers[e["robot"]].add(e["server"].rsplit("/", 1)[1])
    assert set(servers) == {"inspector_1", "inspector_2", "charger"}
    assert servers["charger"] <= {"navigate", "charge"} and "charge" in servers["charger"]
    for r in inspectors:
        assert servers[r] <= {"navigate", "inspect", "dock"} and "dock" in servers[r]


# ---------------------------------------------------------------------------- faults

def _failed_run(ros, models, cfg_path: Path, *mock_args: str, scale: float = 100.0,
                mock_env: dict | None = None):
    net_path = models("nav")
    log = ros["tmp"] / "run.jsonl"
    with mock_robots(ros, NAV_CFG, *mock_args, scale=scale, env=mock_env) as mock:
        res = execute(ros, net_path, str(models("nav_policy")), cfg_path, "--max-time", "100000", "--seed", "1",
                      log=log, scale=scale)
    events = log_events(log)
    return res, events, mock, check_log(events, load_net(str(net_path)), Config(cfg_path))


def _retried_then_stopped(events, status: str, retries: int = 1) -> str:
    """The robot whose goal failed ``retries + 1`` times in a row; the run stopped for it."""
    end = end_of(events)
    assert end["reason"] == "failure"
    err = [e for e in events if e["event"] == "error"]
    assert len(err) == 1 and f"goal {status} after {retries + 1} attempt(s)" in err[0]["message"]
    robot = re.match(r"robot (\S+) ", err[0]["message"]).group(1)
    mine = goal_events(events, robot=robot)
    failed = [e for e in mine if e["status"] == status]
    assert [e["attempt"] for e in failed] == list(range(1, retries + 2))
    assert [e["attempt"] for e in mine if e["status"] == "sent"] == list(range(1, retries + 2))
    assert f"({Config(NAV_CFG).ns[robot]})" in err[0]["message"]
    return robot


def test_rejected_goals_retried_then_failure(ros, models):
    res, events, mock, _ = _failed_run(ros, models, NAV_CFG, "--reject", "1")
    assert res.returncode == 3, res.stderr
    robot = _retried_then_stopped(events, "rejected")
    assert all("rejected by action server" in e["detail"] for e in goal_events(events, "rejected"))
    assert not goal_events(events, "accepted") and not goal_events(events, "succeeded")
    recs = check_record(events, mock, Config(NAV_CFG))
    assert {r["event"] for r in recs} == {"goal", "rejected"}
    assert sum(r["event"] == "rejected" and r["robot"] == robot for r in recs) == 2


def test_aborted_goals_retried_then_failure(ros, models):
    res, events, mock, _ = _failed_run(ros, models, NAV_CFG, "--abort", "1")
    assert res.returncode == 3, res.stderr
    robot = _retried_then_stopped(events, "aborted")
    recs = check_record(events, mock, Config(NAV_CFG))
    assert sum(r["event"] == "aborted" and r["robot"] == robot for r in recs) >= 2
    assert not any(r["event"] == "succeeded" for r in recs)


def test_hanging_goals_time_out_and_are_cancelled(ros, models):
    def short(data):
        data["activities"][0]["timeout"] = 15          # model time: 0.15 s at --time-scale 100
    cfg_path = variant(ros["tmp"], NAV_CFG, "navigation-timeout.yaml", short)
    res, events, mock, _ = _failed_run(ros, models, cfg_path, "--hang", "navigate")
    assert res.returncode == 3, res.stderr
    robot = _retried_then_stopped(events, "timeout")
    # a timed-out goal had been accepted and ran for its timeout before it was cancelled
    for e in goal_events(events, "timeout"):
        sent = next(x for x in goal_events(events, "sent") if x["goal_id"] == e["goal_id"])
        assert e["time"] - sent["time"] >= 15 - 1e-6
        assert any(x["goal_id"] == e["goal_id"] for x in goal_events(events, "accepted"))
    recs = check_record(events, mock, Config(cfg_path))
    cancels = collections.Counter(r["server"] for r in recs if r["event"] == "cancel_requested")
    ended = collections.Counter(e["server"] for e in goal_events(events) if e["status"] in ("timeout", "cancelled"))
    assert cancels == ended, (cancels, ended)
    assert cancels[f"/{robot}/navigate"] >= 2
    assert sum(r["event"] == "canceled" for r in recs) == sum(cancels.values())
    assert not any(r["event"] == "succeeded" for r in recs)


def test_killed_mock_robots_are_lost(ros, models):
    """SIGKILL the mock mid-run: its goals are reported lost (robot, server) and the run fails."""

    def no_retry(data):                                  # the first loss stops the run
        data["activities"][0].pop("timeout", None)
        data["activities"][0]["retries"] = 0
    cfg_path = variant(ros["tmp"], NAV_CFG, "navigation-noretry.yaml", no_retry)
    net_path, cfg = models("nav"), Config(cfg_path)
    log = ros["tmp"] / "run.jsonl"
    with mock_robots(ros, NAV_CFG, "--hang", "navigate", env=ros.profile_env(lease=2)) \
            as mock, executor(ros, net_path, str(models("nav_policy")), cfg_path, "--max-time", "100000",
                              log=log) as proc:
        wait_until(lambda: len(goal_events(log_events(log), "accepted")) >= 2, 20, "two accepted goals", proc)
        mock.proc.kill()
        mock.proc.wait(5)
        t = time.monotonic()
        try:
            code = proc.wait(20)
        except subprocess.TimeoutExpired:
            pytest.fail("the executor did not notice the lost servers within 20 s")
        latency = time.monotonic() - t
    assert code == 3, (ros["tmp"] / "execute.stderr").read_text()
    events = log_events(log)
    check_log(events, load_net(str(net_path)), cfg)
    check_record(events, mock, cfg)
    lost = goal_events(events, "lost")
    assert lost, "no lost goal"
    for e in lost:
        assert e["server"] == f"{cfg.ns[e['robot']]}/navigate" and e["server"] in e["detail"], e
    end = end_of(events)
    assert end["reason"] == "failure"
    err = next(e for e in events if e["event"] == "error")
    assert "goal lost" in err["message"] and err["message"].startswith(f"robot {lost[0]['robot']} ")
    print(f"mock SIGKILL -> executor stopped after {latency:.2f} s")
    assert latency < 15


def test_sigint_cancels_active_goals(ros, models):
    net_path, cfg = models("nav"), Config(NAV_CFG)
    log = ros["tmp"] / "run.jsonl"
    with mock_robots(ros, NAV_CFG, "--hang", "robot_2/*") as mock, \
            executor(ros, net_path, str(models("nav_policy")), NAV_CFG, "--max-time", "100000", log=log) as proc:
        # robot_2's goals hang (until its timeout): one of them is active when Ctrl-C comes
        wait_until(lambda: any(e["robot"] == "robot_2" for e in goal_events(log_events(log), "accepted"))
                   and len([e for e in log_events(log) if e["event"] == "fired"]) >= 4, 20, "a running goal",
                   proc)
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(15)
        except subprocess.TimeoutExpired:
            pytest.fail("the executor did not stop within 15 s of SIGINT")
    assert code == 130
    events = log_events(log)
    end = end_of(events)
    assert end["reason"] == "interrupted"
    found = check_log(events, load_net(str(net_path)), cfg)
    recs = check_record(events, mock, cfg)
    cancelled = goal_events(events, "cancelled")
    assert any(e["robot"] == "robot_2" for e in cancelled)
    cancels = collections.Counter(r["server"] for r in recs if r["event"] == "cancel_requested")
    for server, n in collections.Counter(e["server"] for e in cancelled).items():
        assert cancels[server] >= n, (server, cancels)
    assert sum(r["event"] == "canceled" for r in recs) >= len(cancelled)
    assert not [g for g in found["sessions"][-1] if not any(
        e["goal_id"] == g and e["status"] in TERMINAL for e in goal_events(events))]


def test_killed_executor_resumes(ros, models):
    """kill -9 the executor mid-run; ``--resume`` continues from the log's marking."""
    net_path, cfg = models("nav"), Config(NAV_CFG)
    net = load_net(str(net_path))
    log = ros["tmp"] / "run.jsonl"
    policy = str(models("nav_policy"))
    # A SIGKILLed executor's DDS participant stays in the mock's graph until its lease expires,
    # and while it does, the mock's answers to the next executor are held back (seen: 1-4 s with
    # the default 20 s lease). Short leases for everyone, and a wait for it to expire, keep the
    # resumed run's first goals from being counted as long ones (or timing out).
    short = ros.profile_env(lease=2)
    with mock_robots(ros, NAV_CFG, env=short) as mock:
        with executor(ros, net_path, policy, NAV_CFG, "--max-time", "100000", "--seed", "2", log=log,
                      env=short) as proc:
            wait_until(lambda: sum(e["event"] == "fired" for e in log_events(log)) >= 12, 20, "12 firings", proc)
            proc.kill()
            assert proc.wait(5) == -signal.SIGKILL
        before = read_log(str(log)).events
        assert before[-1]["event"] != "end"
        at_kill = check_log(before, net, cfg)
        last_time = before[-1]["time"]
        time.sleep(2.5)
        res = execute(ros, net_path, policy, NAV_CFG, "--resume", str(log), "--max-time", str(last_time + 200),
                      "--json", env=short)
        assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["reason"] == "max_time"
    events = log_events(log)
    assert [e["seq"] for e in events] == list(range(len(events)))
    resume = [e for e in events if e["event"] == "resume"]
    assert len(resume) == 1 and resume[0]["seq"] == len(before) and resume[0]["time"] == last_time
    assert resume[0]["marking"] == marking_text(net.places, at_kill["marking"])
    found = check_log(events, net, cfg)
    assert end_of(events)["reason"] == "max_time" and end_of(events)["time"] >= last_time + 200
    # every robot that was in an activity place gets its goal again, for that place, before it moves
    busy = {r: p for r, p in at_kill["where"].items() if cfg.activity(p) is not None}
    assert busy
    after = events[resume[0]["seq"] + 1:]
    for robot, place in busy.items():
        first = next(e for e in after if e["event"] == "goal" and e["status"] == "sent" and e["robot"] == robot)
        assert first["place"] == place and first["attempt"] == 1
        assert first["goal_id"] > max(at_kill["goals"])
        assert not any(e["event"] == "fired" and e["seq"] < first["seq"]
                       and robot in {mv["robot"] for mv in e["robots"]} for e in after)
    assert len(found["fired"]) > len(at_kill["fired"])
    check_record(events, mock, cfg, exact=False)


# ---------------------------------------------------------------------------- bad input

def _robot_place(data):
    data["robots"][0]["place"] = "L9"


def _activity_place(data):
    data["activities"].append({"place": "Teleporting<from>", "server": "teleport",
                               "type": "test_msgs/action/Fibonacci"})


def _goal_field(data):
    data["activities"][0]["goal"] = {"orderx": 1}


def _action_type(data):
    data["activities"][0]["type"] = "nav2_msgs/action/NavigateToPose"
    data["activities"][0]["goal"] = {}


@pytest.mark.parametrize("edit, message", [
    (_robot_place, r"unknown place 'L9'"),
    (_activity_place, r"activity 'Teleporting<from>' matches no robot place"),
    (_goal_field, r"goal field 'orderx' does not exist in test_msgs/action/Fibonacci\.Goal"),
    (_action_type, r"nav2_msgs/action/NavigateToPose.*ros-jazzy-nav2-msgs"),
], ids=["robot-place", "activity-place", "goal-field", "action-type"])
def test_bad_input_is_refused_before_the_run(ros, models, edit, message):
    cfg_path = variant(ros["tmp"], NAV_CFG, "bad.yaml", edit)
    log = ros["tmp"] / "run.jsonl"
    res = execute(ros, models("nav"), "first", cfg_path, "--max-time", "100", log=log, timeout=30)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and re.search(message, lines[0]), res.stderr
    assert not log.exists()


def test_planner_drives_twenty_robots_on_a_net_too_large_to_enumerate(ros, models):
    """The online planner (no state space: the grid has > 1e17 markings) over real ROS 2: 20
    robots, 60 action servers; the log replays against the net and the mocks saw its goals."""
    net_path = ros["tmp"] / "grid.json"
    gspnr("compose", str(ROOT / "models" / "large" / "cleaning_grid.yaml"), "-o", str(net_path))
    cfg_path = ROOT / "execution" / "cleaning_grid.yaml"
    planner = ros["tmp"] / "planner.yaml"
    planner.write_text(f"kind: planner\nbase: {ROOT / 'models' / 'large' / 'cleaning_grid_rules.yaml'}\n"
                       "budget_ms: 20\nseed: 1\nrollouts: 4\nhorizon: 20\n")
    log = ros["tmp"] / "grid.jsonl"
    with mock_robots(ros, cfg_path) as mock:
        res = execute(ros, net_path, str(planner), cfg_path, "--max-time", "100", "--seed", "1", "--json", log=log,
                      timeout=120)
        assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["reason"] == "max_time"
    events = log_events(log)
    cfg = Config(cfg_path)
    found = check_log(events, load_net(str(net_path)), cfg)
    check_record(events, mock, cfg)
    assert len(found["fired"]) > 40 and len(goal_events(events, "succeeded")) > 20
    assert len({mv["robot"] for e in found["fired"] for mv in e["robots"]}) >= 10
