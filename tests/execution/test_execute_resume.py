"""`gspnr execute --resume` on the sim backend: a run can be continued after any kind of stop.

The solar-farm mission (three robots, cooperative recharging, four clocked timers) is run on
the sim backend; its log is cut at many event indices (a kill at that event), and runs that
ended by a failure (``--abort``) or at ``--max-time`` are resumed as they are. Every resumed run
must reach its ``--max-time`` (a watchdog backend turns a livelock into a test failure), its
whole log must be a path of the net with every goal ended exactly once, no robot may be sent
a goal it had already succeeded in, and its ``end`` event must count what ``gspnr report``
counts. Where a fresh run's state is known (at the end of each of its steps), the resumed
executor must take over exactly that state. Retries after a rejection back off.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_gspnr
from conftest import invoke as gspnr  # the one in-process CLI runner

from gspnr_cli.control.specs import load_controllers
from gspnr_cli.execution.backend import ACCEPTED, GoalEvent
from gspnr_cli.execution.config import load_execution
from gspnr_cli.execution.executor import BUSY, DONE, IDLE, ExecuteOptions, Executor
from gspnr_cli.execution.report import summarize
from gspnr_cli.execution.resume import resumes, state_from_events
from gspnr_cli.execution.runlog import read_log
from gspnr_cli.execution.sim import SimBackend
from gspnr_cli.io import load_net
from gspnr_cli.model.net import ROBOT

CFG = ROOT / "execution/solar_farm.yaml"
TERMINAL = ("succeeded", "rejected", "aborted", "cancelled", "timeout", "lost")


class Mission:
    def __init__(self, d: Path):
        self.net_path, self.policy = d / "sf.json", d / "sf_avg.npz"
        r = gspnr("compose", ROOT / "models/solar_farm.yaml", "-o", self.net_path)
        assert r.exit_code == 0, r.output
        r = gspnr("solve", self.net_path, "--objective", "average", "-o", self.policy)
        assert r.exit_code == 0, r.output
        self.net = load_net(str(self.net_path))
        self.sub = load_controllers([str(self.policy)], self.net)[0]
        self.plan = load_execution(str(CFG), self.net, self.sub.states)
        self.pre, self.post = self.net.pre.toarray().astype(np.int64), self.net.post.toarray().astype(np.int64)

    def start(self) -> dict:
        """A ``start`` event as the CLI writes it (what summarize and the checks read)."""
        net, plan = self.net, self.plan
        return {"event": "start", "seq": 0, "time": 0.0,
                "robots": [{"id": r.id, "namespace": r.namespace, "class": r.cls, "place": net.places[r.place]}
                           for r in plan.robots],
                "activities": [{"place": net.places[p], "transition": net.transitions[a.transition],
                                "activity": a.label, "mean": a.mean} for p, a in sorted(plan.activities.items())]}


@pytest.fixture(scope="module")
def sf(tmp_path_factory):
    return Mission(tmp_path_factory.mktemp("resume"))


class Watchdog(SimBackend):
    """Sim robots that give accepted goals a uuid (as ROS does), record the calls the executor
    makes, and fail the test when a run outlives its wall-time budget (a livelock)."""

    def __init__(self, budget: float = 10.0, **kw):
        super().__init__(**kw)
        self.limit = time.monotonic() + budget
        self.calls: list[tuple[str, object]] = []

    def wait(self, until):
        if time.monotonic() > self.limit:
            raise AssertionError(f"livelock: model time {self._now!r}, waiting until {until!r}")
        return super().wait(until)

    def send_goal(self, request):
        self.calls.append(("send_goal", request.goal_id))
        super().send_goal(request)
        self._heap = [(at, seq, GoalEvent(ev.goal_id, ev.kind, ev.time, uuid=f"{ev.goal_id:032x}")
                       if ev.kind == ACCEPTED else ev) for at, seq, ev in self._heap]

    def cancel_previous(self, goals):
        self.calls.append(("cancel_previous", list(goals)))


class OwnDurations(Watchdog):
    """Each goal its own duration, also in a cooperative firing: robots done with their part
    wait for their partners (as real robots do)."""

    def _duration(self, req):
        self._last_group = None
        return super()._duration(req)


def execute(sf: Mission, events: list[dict], max_time: float, seed: int, abort: float = 0.0, resume: bool = False,
            budget: float = 10.0, executor=Executor, backend=Watchdog):
    """Run (or, with ``resume``, continue the run of ``events``) in-process as ``gspnr execute``
    does; returns the executor, its result, the whole log and its backend."""
    out = [dict(e) for e in events]
    nres = resumes(events) + 1 if resume else 0
    state = state_from_events(events, sf.net, sf.sub.states, sf.plan, "log") if resume else None
    be = backend(budget=budget, seed=seed, transition_index=sf.net.transition_index, abort=abort, spawn_key=(nres,))
    ex = executor(sf.net, sf.sub.states, sf.sub.mdp, sf.sub.controller, sf.plan, be,
                  lambda e: out.append(dict(e, seq=len(out))),
                  ExecuteOptions(seed=seed, max_time=max_time, resumes=nres), state)
    if resume:
        ex.log("resume", from_seq=len(events), reason="--resume", marking=ex.marking_str())
    res = ex.run()
    return ex, res, out, be


def check_log(sf: Mission, events: list[dict]) -> None:
    """The whole log is a path of the net: each firing enabled, its robots moved from its input
    places (robot places add up to the marking); every goal sent ends exactly once; no robot is
    sent a goal between its success and its next move (the config's on_failure is 'stop')."""
    net = sf.net
    m = net.initial.astype(np.int64).copy()
    where = {r.id: net.places[r.place] for r in sf.plan.robots}
    robot_places = np.flatnonzero(net.role == ROBOT)
    done: dict[str, int] = {}
    sent: dict[int, int] = {}
    ended: dict[int, int] = {}
    for e in events:
        if e["event"] == "fired":
            t = net.transition_index[e["transition"]]
            pre, post = sf.pre[t], sf.post[t]
            assert np.all(m >= pre), f"{e['transition']} fired while not enabled at seq {e['seq']}"
            for mv in e["robots"]:
                assert where[mv["robot"]] == mv["from"], e
                where[mv["robot"]] = mv["to"]
                done.pop(mv["robot"], None)
            m = m - pre + post
            counts = np.zeros(net.n_places, dtype=np.int64)
            for place in where.values():
                counts[net.place_index[place]] += 1
            assert np.array_equal(counts[robot_places], m[robot_places]), f"tracking broken at seq {e['seq']}"
        elif e["event"] == "goal":
            gid, status = e["goal_id"], e["status"]
            if status == "sent":
                assert gid not in sent, f"goal {gid} sent twice"
                assert e["robot"] not in done, \
                    f"seq {e['seq']}: {e['robot']} sent {e['place']} again after goal {done[e['robot']]} succeeded"
                assert e["place"] == where[e["robot"]]
                sent[gid] = e["seq"]
            elif status in TERMINAL:
                assert gid in sent and gid not in ended, f"goal {gid}: {status} at seq {e['seq']}"
                ended[gid] = e["seq"]
                if status == "succeeded":
                    done[e["robot"]] = gid
    assert set(sent) == set(ended), f"goals never ended: {sorted(set(sent) - set(ended))}"


def check_counts(events: list[dict]) -> None:
    """The last ``end`` event counts decisions, firings and goals as ``gspnr report`` does."""
    end = events[-1]
    assert end["event"] == "end"
    s = summarize(events)
    assert s["complete"] and s["goals"]["open"] == 0
    assert end["goals"] == {k: v for k, v in s["goals"].items() if v and k != "open"}
    assert (end["decisions"], end["firings"]) == (s["decisions"], s["firings_total"])


def cuts_of(events: list[dict], n: int) -> list[int]:
    """``n`` cut points spread over the log (a kill after that many events), and the whole log."""
    return sorted(set(np.linspace(2, len(events) - 1, n).astype(int).tolist()) | {len(events)})


@pytest.mark.parametrize("seed,abort", [(3, 0.0), (6, 0.05)], ids=["max-time", "abort-failure"])
def test_resume_after_any_stop_reaches_max_time(sf, seed, abort):
    """Cut a run at 12 event indices (a kill there) and resume the complete log too (it ended at
    --max-time 800, or on a failure of an aborted goal); each resumed run reaches --max-time 2400,
    about as fast as the fresh run went, and its whole log is sound (a path of the net, each goal
    ended once, no goal re-sent after its success), with counts as the report's. (The resumed
    runs go past twice their start time: there model time = start + backend time loses bits in
    floating point, where the livelock of issue 22 was.)"""
    t = time.perf_counter()
    _, res, full, _ = execute(sf, [sf.start()], 800.0, seed, abort=abort)
    fresh_rate = (time.perf_counter() - t) / res.time  # wall seconds per model time unit
    assert res.reason == ("failure" if abort else "max_time")
    check_log(sf, full)
    check_counts(full)
    wall = span = 0.0
    for cut in cuts_of(full, 12):
        events = full[:cut]
        t = time.perf_counter()
        ex, res2, whole, _ = execute(sf, events, 2400.0, seed + 100, resume=True)
        wall += time.perf_counter() - t
        span += 2400.0 - events[-1]["time"]
        assert res2.reason == "max_time" and res2.time == 2400.0, (cut, res2)
        check_log(sf, whole)
        check_counts(whole)
        assert whole[cut]["event"] == "resume"
    # a resumed run goes as fast as a fresh one (generous bound: the machine is shared)
    assert wall / span < 5 * fresh_rate + 0.001, (wall / span, fresh_rate)


def _snapshot(ex: Executor) -> dict:
    return {"marking": ex.m.tolist(), "places": list(ex.rplace), "waiting": ex.waiting,
            "robots": {r: (ex.rstate[r], ex.rplace[r], ex.robot_t.get(r), ex.group_of.get(r))
                       for r in range(len(ex.robots)) if ex.rstate[r] != IDLE},
            "counts": dict(ex.goal_counts), "decisions": ex.decisions, "firings": ex.firings}


class Recording(Executor):
    """Records its state at the end of every step, with the length of its log then."""

    snaps: list[tuple[int, dict]]
    events: list[dict]

    def _step_after_events(self):
        super()._step_after_events()
        self.snaps.append((len(self.events), _snapshot(self)))


def test_resumed_executor_takes_over_the_fresh_runs_state(sf, tmp_path):
    """At the end of each step of a fresh run (its log complete up to there), the executor
    resumed from the log cut there has the same marking, robot places, robots done with their
    part of a firing (not sent their goal again) and robots busy in the same firings (their goals
    re-sent in the same group), and continues the same counts (plus the goals it closes)."""
    snaps: list[tuple[int, dict]] = []
    full: list[dict] = [sf.start()]

    class Rec(Recording):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.snaps, self.events = snaps, full

    # sim robots with a 10 % chance of rejection, every activity with retries (states with
    # retries waiting for their backoff), each robot of a firing its own duration (states with
    # robots done, waiting for their partner)
    cfg = tmp_path / "sf_retries.yaml"
    cfg.write_text(CFG.read_text().replace("    retries: 1\n", "").replace(
        'goal: {order: "<mean>"}\n', 'goal: {order: "<mean>"}\n    retries: 3\n'))
    plan = load_execution(str(cfg), sf.net, sf.sub.states)
    out = full
    be = OwnDurations(seed=5, transition_index=sf.net.transition_index, reject=0.1)
    ex = Rec(sf.net, sf.sub.states, sf.sub.mdp, sf.sub.controller, plan, be,
             lambda e: out.append(dict(e, seq=len(out))), ExecuteOptions(seed=5, max_time=3000.0))
    assert ex.run().reason == "max_time"
    retry_waits = sum(1 for e in full if e.get("retry_at") is not None)
    compared = done_seen = 0
    chosen = [(n, snap) for i, (n, snap) in enumerate(snaps)
              if i % 4 == 0 or any(st == DONE for st, *_ in snap["robots"].values())]
    for n, snap in chosen:
        events = full[:n]
        state = state_from_events(events, sf.net, sf.sub.states, plan, "log")
        be2 = Watchdog(seed=6, transition_index=sf.net.transition_index)
        ex2 = Executor(sf.net, sf.sub.states, sf.sub.mdp, sf.sub.controller, plan, be2, lambda e: e,
                       ExecuteOptions(seed=6, resumes=1), state)
        ex2.t0 = ex2.now - be2.now()
        ex2._restore()
        got = _snapshot(ex2)
        want = dict(snap)
        resends = [g for kind, g in be2.calls if kind == "send_goal"]
        want_counts = dict(want["counts"])
        want_counts["sent"] += len(resends)
        if state.open_goals:  # closed in the log: cancelled, cause resume
            want_counts["cancelled"] = want_counts.get("cancelled", 0) + len(state.open_goals)
        assert got["counts"] == want_counts, n
        for key in ("marking", "places", "waiting", "robots", "decisions", "firings"):
            assert got[key] == want[key], (n, key, got[key], want[key])
        # exactly the busy robots were sent their goals again, the done ones not
        resent = {r for r, (st, *_) in want["robots"].items() if st == BUSY}
        assert sorted(ex2.goals[g].robot for g in resends) == sorted(resent), n
        done_seen += any(st == DONE for st, *_ in want["robots"].values())
        compared += 1
    print(f"{len(snaps)} steps, {compared} compared, {done_seen} with a robot done, {retry_waits} retry waits")
    assert compared >= 40 and done_seen >= 3 and retry_waits >= 3  # cuts with a robot done, waiting for its partner


def test_resume_does_not_recharge_twice(sf):
    """Killed while the charger has finished charging and waits for its inspector: the resumed
    run does not send the charger its charge goal again; the inspector's goal is re-sent in the
    same firing and the recharge fires with both when it succeeds."""
    _, _, full, _ = execute(sf, [sf.start()], 6000.0, 3, backend=OwnDurations)
    sent: dict[int, dict] = {}
    ended: set[int] = set()
    cut = charger_goal = partner = None
    for i, e in enumerate(full):
        if e["event"] != "goal" or not e["place"].startswith("Recharging_"):
            continue
        if e["status"] == "sent":
            sent[e["goal_id"]] = e
        elif e["status"] in TERMINAL:
            ended.add(e["goal_id"])
            if e["status"] == "succeeded" and e["robot"] == "charger":
                mine = sent[e["goal_id"]]
                others = [g for gid, g in sent.items() if gid not in ended and g["group"] == mine["group"]]
                if others:
                    cut, charger_goal, partner = i + 1, mine, others[0]
                    break
    assert cut is not None, "no charger waiting for its partner in this run"
    _, res, whole, be = execute(sf, full[:cut], full[cut - 1]["time"] + 2000.0, 4, resume=True)
    assert res.reason == "max_time"
    after = whole[cut:]
    sent_after = [e for e in after if e["event"] == "goal" and e["status"] == "sent"]
    first_fire = next(e for e in after if e["event"] == "fired" and e["transition"] == charger_goal["transition"])
    assert {mv["robot"] for mv in first_fire["robots"]} == {"charger", partner["robot"]}
    before_fire = [e for e in sent_after if e["seq"] < first_fire["seq"]]
    assert [(e["robot"], e["group"]) for e in before_fire if e["transition"] == first_fire["transition"]] \
        == [(partner["robot"], charger_goal["group"])]
    assert not [e for e in before_fire if e["robot"] == "charger"]
    # the charger charged once per recharge (one more if it was done, waiting, at the end)
    charges = sum(1 for e in whole if e["event"] == "goal" and e["status"] == "succeeded"
                  and e["robot"] == "charger" and e["place"].startswith("Recharging_"))
    recharges = sum(1 for e in whole if e["event"] == "fired" and e["transition"].startswith("FinishedRecharge_"))
    assert charges - recharges in (0, 1) and recharges >= 2
    check_log(sf, whole)
    check_counts(whole)


def test_resume_cancels_the_dead_executors_goals_before_sending(sf):
    """The goals accepted and never ended are cancelled by uuid (Backend.cancel_previous) before
    any goal is sent, and closed in the log as cancelled with cause 'resume' (no failure)."""
    _, _, full, _ = execute(sf, [sf.start()], 1000.0, 7)
    tried = 0
    for cut in cuts_of(full, 12)[:-1]:
        events = full[:cut]
        status: dict[int, str] = {}
        info: dict[int, dict] = {}
        for e in events:
            if e["event"] == "goal":
                if e["status"] == "sent":
                    info[e["goal_id"]] = e
                if e["status"] in ("sent", "accepted") or e["status"] in TERMINAL:
                    status.setdefault(e["goal_id"], "")
                    if e["status"] == "accepted" and not status[e["goal_id"]]:
                        status[e["goal_id"]] = e["uuid"]
                    if e["status"] in TERMINAL:
                        status[e["goal_id"]] = "ended"
        accepted_open = sorted((info[g]["server"], info[g]["action_type"], u) for g, u in status.items()
                               if u and u != "ended")
        if not accepted_open:
            continue
        tried += 1
        _, res, whole, be = execute(sf, events, events[-1]["time"] + 300.0, 1, resume=True)
        assert res.reason == "max_time"
        kind, goals = be.calls[0]
        assert kind == "cancel_previous" and sorted(goals) == accepted_open, be.calls[:3]
        assert sum(1 for c in be.calls if c[0] == "cancel_previous") == 1
        closed = [e for e in whole[cut:] if e["event"] == "goal" and e.get("cause") == "resume"]
        assert sorted(e["goal_id"] for e in closed) == sorted(g for g, u in status.items() if u != "ended")
        assert all(e["status"] == "cancelled" for e in closed)
        first_sent = next(e["seq"] for e in whole[cut:] if e["event"] == "goal" and e["status"] == "sent")
        assert max(e["seq"] for e in closed) < first_sent
        s = summarize(whole)
        assert all(r["failures"] == 0 for r in s["robots"].values())
    assert tried >= 5


def one_robot(tmp_path, retries: int):
    net_yaml, cfg = tmp_path / "net.yaml", tmp_path / "exec.yaml"
    net_yaml.write_text("kind: net\nplaces: [{name: A, tokens: 1}, Moving, B]\ntransitions:\n"
                        "  - {name: Go, kind: action, in: [A], out: [Moving]}\n"
                        "  - {name: Arrive, kind: timed, rate: 0.1, in: [Moving], out: [B]}\n")
    cfg.write_text("kind: execution\nrobots: [{id: r1, namespace: /r1, place: A}]\n"
                   "activities: [{place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: 1},\n"
                   f"              success: Arrive, timeout: 50, retries: {retries}}}]\n")
    net = load_net(str(net_yaml))
    sub = load_controllers(["first"], net)[0]
    return net, sub, load_execution(str(cfg), net, sub.states)


def _attempts(net, sub, plan, options, **sim):
    events: list[dict] = []
    ex = Executor(net, sub.states, sub.mdp, sub.controller, plan, Watchdog(seed=1, **sim), events.append, options)
    res = ex.run()
    return res, [e for e in events if e["event"] == "goal" and e["status"] == "sent"], events, ex


def test_rejected_goals_are_retried_with_exponential_backoff(tmp_path):
    """A robot that rejects every goal is retried after 1, 2, 4, 8 (model time, sim at time
    scale 0), capped by retry_backoff_max; a retry after a timeout (the attempt ran its 50)
    goes at once; in wall time the backoff scales with the time scale."""
    net, sub, plan = one_robot(tmp_path, retries=4)
    res, sent, events, _ = _attempts(net, sub, plan, ExecuteOptions(seed=1), reject=1.0)
    assert res.reason == "failure" and [g["attempt"] for g in sent] == [1, 2, 3, 4, 5]
    assert np.diff([g["time"] for g in sent]).tolist() == [1.0, 2.0, 4.0, 8.0]
    rejected = [e for e in events if e["event"] == "goal" and e["status"] == "rejected"]
    assert [e.get("retry_at") for e in rejected] == [g["time"] for g in sent[1:]] + [None]
    _, sent, _, _ = _attempts(net, sub, plan, ExecuteOptions(seed=1, retry_backoff=1.0, retry_backoff_max=3.0),
                              reject=1.0)
    assert np.diff([g["time"] for g in sent]).tolist() == [1.0, 2.0, 3.0, 3.0]
    _, sent, _, _ = _attempts(net, sub, plan, ExecuteOptions(seed=1), hang=("move",))
    assert np.diff([g["time"] for g in sent]).tolist() == [50.0] * 4  # timeouts: at once
    _, sent, _, ex = _attempts(net, sub, plan, ExecuteOptions(seed=1, time_scale=50.0), reject=1.0)
    assert np.diff([g["time"] for g in sent]).tolist() == [50.0, 100.0, 200.0, 400.0]


def test_issue_repro_killed_paced_run_resumes_at_full_speed(sf, tmp_path):
    """The issue's repro: a paced run (--time-scale 50) SIGKILLed mid-run, then resumed with
    --time-scale 0 --max-time 2000: it finishes (bounded by a subprocess timeout), at the speed
    of a fresh run, and its end event and `gspnr report` count the same goals."""
    log = tmp_path / "k.jsonl"
    args = ["execute", sf.net_path, "-p", sf.policy, "--config", CFG, "--backend", "sim"]
    # a child of its own to SIGKILL mid-run (run_gspnr waits for the one it starts)
    proc = subprocess.Popen([sys.executable, "-m", "gspnr_cli", *map(str, args), "--time-scale", "50", "--seed", "3",
                             "--log", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.read_bytes().count(b"\n") < 100):
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert log.read_bytes().count(b"\n") >= 100
    r = run_gspnr(*args, "--time-scale", "0", "--max-time", "2000", "--resume", log, "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["reason"] == "max_time" and out["time"] == 2000.0
    events = read_log(str(log)).events
    at = max(i for i, e in enumerate(events) if e["event"] == "resume")
    # the executor's own wall time from the resume to the end (a fresh run at --time-scale 0 does
    # these ~1800 model time units in well under a second; the livelock never got there)
    assert events[-1]["wall"] - events[at]["wall"] < 3.0
    check_counts(events)
    rep = gspnr("report", log, "--json")
    assert rep.exit_code == 0, rep.output
    assert {k: v for k, v in json.loads(rep.stdout)["goals"].items() if v and k != "open"} == out["goals"]
