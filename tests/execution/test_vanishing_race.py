"""A goal that succeeds at the very moment a timer makes the marking vanishing (commit 6f95ce8).

The executor fires a done robot's timed transition only when that transition is enabled, and no
timed transition is enabled in a vanishing marking. It used to check the done robots first and
apply the controller after: when a robot's success arrived together with a timer firing that
left a decision due (a vanishing marking), the check found nothing to fire, the decision made
the marking tangible, and nothing looked again until the next goal event. With no other goal in
flight none came: every later check fell in the vanishing marking of the next timer firing, and
the robot moved on only when a wait brought nothing at all (here: the last one, at
``--max-time``; on the old code this test's robot arrives at model time 30 instead of at its
success). Now the executor settles the decisions first, then fires the done robots.

The race is scripted, not timed: :class:`CoincidingBackend` (no ROS, no wall clock) ends each
goal exactly at the deadline of the executor's next wait, which is the timer's firing time, so
the success and the timer firing land in one step on every run, whatever the random draws.
"""

from __future__ import annotations

import pytest

from gspnr_cli.control.online import OnlineController
from gspnr_cli.control.specs import load_controllers
from gspnr_cli.execution.backend import ACCEPTED, SUCCEEDED, GoalEvent, ServerCheck
from gspnr_cli.execution.config import load_execution
from gspnr_cli.execution.executor import ExecuteOptions, Executor
from gspnr_cli.io import load_net

# r1 goes A -> Moving (a decision), its goal's success fires Arrive (Moving -> B). A clocked
# timer Ring (Clock -> Alarm) leaves the decision Ack (Alarm -> Clock) due: a vanishing marking.
NET = """kind: net
places: [{name: A, tokens: 1}, Moving, B, {name: Clock, tokens: 1, role: resource},
         {name: Alarm, role: resource}]
transitions:
  - {name: Go, kind: action, in: [A], out: [Moving]}
  - {name: Arrive, kind: timed, rate: 0.5, in: [Moving], out: [B]}
  - {name: Ring, kind: timed, rate: 1, in: [Clock], out: [Alarm]}
  - {name: Ack, kind: action, in: [Alarm], out: [Clock]}
"""
CONFIG = """kind: execution
robots: [{id: r1, namespace: /r1, place: A}]
activities: [{place: Moving, server: move, type: test_msgs/action/Fibonacci, goal: {order: 1},
              success: Arrive}]
"""
MAX_TIME = 30.0


class CoincidingBackend:
    """A scripted :class:`~gspnr_cli.execution.backend.Backend` on a virtual clock: a goal is
    accepted and succeeds at the deadline of the executor's next wait (the clock jumps there),
    so its success comes in the same step as whatever the executor scheduled for that time."""

    def __init__(self):
        self.t = 0.0
        self.pending: list[int] = []
        self.cancelled: list[int] = []
        self.successes: list[float] = []        # model times at which goals succeeded

    def preflight(self, requests, timeout):
        return [ServerCheck(s, a, True) for s, a in sorted({(r.server, r.action_type) for r in requests})]

    def now(self) -> float:
        return self.t

    def send_goal(self, request) -> None:
        self.pending.append(request.goal_id)

    def cancel_goal(self, goal_id: int) -> None:
        self.cancelled.append(goal_id)

    def wait(self, until):
        assert until is not None, "a wait without a deadline: this script has nothing for it"
        self.t = max(self.t, until)
        out = []
        for g in self.pending:
            out += [GoalEvent(g, ACCEPTED, self.t), GoalEvent(g, SUCCEEDED, self.t, result={})]
            self.successes.append(self.t)
        self.pending = []
        return out

    def cancel_previous(self, goals) -> None:
        pass

    def publish_state(self, state_json: str) -> None:
        pass

    def close(self) -> None:
        pass


def _marking(text: str) -> dict[str, int]:
    """``{place: tokens}`` of a logged marking (``A=1, B=2``)."""
    return {p: int(v) for p, v in (item.split("=") for item in text.split(", "))}


def _executor(tmp_path, engine: str, seed: int, events: list[dict]) -> tuple[Executor, CoincidingBackend]:
    (tmp_path / "net.yaml").write_text(NET)
    (tmp_path / "exec.yaml").write_text(CONFIG)
    net = load_net(str(tmp_path / "net.yaml"))
    backend = CoincidingBackend()
    opts = ExecuteOptions(seed=seed, max_time=MAX_TIME)
    if engine == "table":
        sub = load_controllers(["first"], net)[0]
        plan = load_execution(str(tmp_path / "exec.yaml"), net, sub.states)
        ex = Executor(net, sub.states, sub.mdp, sub.controller, plan, backend, events.append, opts)
    else:   # no state space: decisions marking by marking (nets too large to enumerate)
        plan = load_execution(str(tmp_path / "exec.yaml"), net, None)
        ex = Executor(net, None, None, OnlineController("first", "first", net), plan, backend, events.append, opts)
    return ex, backend


@pytest.mark.parametrize("engine", ["table", "online"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_success_during_a_vanishing_marking_fires_at_once(tmp_path, engine, seed):
    events: list[dict] = []
    ex, backend = _executor(tmp_path, engine, seed, events)
    result = ex.run()
    fired = [e for e in events if e["event"] == "fired"]
    ok = [e for e in events if e["event"] == "goal" and e["status"] == "succeeded"]

    # the scenario happened: one goal, its success at the first Ring's firing time, and that
    # Ring left the marking vanishing (Ack due) when the done robot was first looked at
    assert len(ok) == 1 and [round(t, 9) for t in backend.successes] == [ok[0]["time"]]
    assert [e["transition"] for e in fired[:2]] == ["Go", "Ring"]
    assert fired[1]["time"] == ok[0]["time"] > 0
    assert _marking(fired[1]["marking"]) == {"Moving": 1, "Alarm": 1}      # Ack enabled: vanishing

    # the fix: the decision settles the marking, then the done robot's Arrive fires in the same
    # step (no model time passes), before any later Ring
    assert [e["transition"] for e in fired[:4]] == ["Go", "Ring", "Ack", "Arrive"]
    arrive = fired[3]
    assert arrive["time"] == ok[0]["time"]
    assert arrive["robots"] == [{"robot": "r1", "from": "Moving", "to": "B"}]

    # and the run goes on to --max-time with r1 at B, timers only (Ring and Ack alternate)
    assert result.reason == "max_time" and result.robot_place == {"r1": "B"}
    rest = [e["transition"] for e in fired[4:]]
    assert rest == ["Ring", "Ack"] * (len(rest) // 2) and len(rest) >= 2
    places = ex.net.places
    assert {places[p]: int(v) for p, v in enumerate(result.marking) if v} == {"B": 1, "Clock": 1}
    assert result.firings == len(fired) and result.goals.get("succeeded") == 1
