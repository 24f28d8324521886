"""What a run of ``gspnr execute`` did, from the events of its run log (``gspnr-run/1``).

Pure functions over the list of events (:func:`gspnr_cli.execution.runlog.read_log` reads them): no
files, no terminal, no plotting. Used by ``gspnr report``.

- :func:`summarize`: one dict with the run's settings, outcome, goals by outcome, firings,
  reward, per-robot busy time and utilisation, and per activity the measured durations
  against the model's mean.
- :func:`gantt_rows`: one row per goal (robot, activity, start, end, outcome), for a Gantt chart.
- :func:`measured_durations`: per timed transition, the durations of its succeeded goals.

Conventions:

- Times are model times (the events' ``time``). The run lasts from the first event to the
  last one; a log without an ``end`` event (the executor was killed) is *incomplete* and
  ends at its last event.
- A goal starts at its ``sent`` event and ends at its first terminal event (succeeded,
  rejected, aborted, cancelled, timeout, lost); a goal with no terminal event is *open* and
  runs to the end of the log. A retry is another goal (a new ``goal_id``).
- A goal's measured duration is the model time from its ``sent`` to its ``succeeded``.
- Whatever is odd but readable (a terminal event without ``sent``, a second terminal event,
  an unknown status) is reported in the summary's ``notes`` and otherwise ignored; an event
  whose fields cannot be used (a ``time`` that is not a number, a goal without an integer
  ``goal_id``) is a :class:`GspnrError` naming its line (``seq + 1``), without a file name:
  the caller adds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Optional

from gspnr_cli.errors import GspnrError
from gspnr_cli.execution.runlog import TERMINAL

__all__ = ["summarize", "gantt_rows", "policy_text", "measured_durations", "model_means", "TERMINAL", "FAILED",
           "GOAL_STATUSES", "FORMAT"]

FORMAT = "gspnr-run-report/1"
FAILED = ("rejected", "aborted", "cancelled", "timeout", "lost")
CAUSES = ("preempted", "stop", "resume")  # why the executor cancelled a goal itself: not failures
GOAL_STATUSES = ("sent", "accepted", "feedback") + TERMINAL
OPEN = "open"
MAX_NOTES = 20


@dataclass
class _Goal:
    goal_id: int
    line: int
    robot: Optional[str] = None
    namespace: Optional[str] = None
    place: Optional[str] = None
    transition: Optional[str] = None
    activity: Optional[str] = None
    attempt: Optional[int] = None
    start: Optional[float] = None   # time of 'sent'
    end: Optional[float] = None     # time of the first terminal event
    status: Optional[str] = None    # that terminal event's status; None while open
    end_line: int = 0               # the line of that terminal event
    cause: Optional[str] = None     # a cancellation's cause: "preempted", "stop" or "resume" (ours)
    error_code: Optional[int] = None  # a failed result's error_code (Nav2's codes), if it had one
    error_msg: Optional[str] = None

    @property
    def label(self) -> str:
        return self.activity or self.place or self.transition or "?"

    @property
    def failed(self) -> bool:
        """Ended in failure: rejected, aborted, timed out, lost, or cancelled but not by the
        executor (which cancels a goal when the model pre-empts its activity or the run stops)."""
        return self.status in FAILED and not (self.status == "cancelled" and self.cause in CAUSES)


class _Run:
    """The events of a log, read once: start fields, goals, times, notes."""

    def __init__(self, events: list[dict[str, Any]]):
        if not events:
            raise GspnrError("empty run log (no 'start' event)")
        self.events = events
        first = events[0]
        self.start: dict[str, Any] = first if first.get("event") == "start" else {}
        self.notes: list[str] = []
        self.goals: dict[int, _Goal] = {}
        self.t0 = _time(first, 0)
        self.t_end = _time(events[-1], len(events) - 1)
        self.end: Optional[dict[str, Any]] = None  # the last 'end' event not followed by a 'resume'
        self.resumes = 0
        for i, ev in enumerate(events):
            kind = ev.get("event")
            t = _time(ev, i)
            if t < self.t0 - 1e-9 * max(1.0, abs(self.t0)):
                self.note(i, f"time {t!r} before the start's {self.t0!r}")
            if kind == "goal":
                self._goal(ev, i, t)
            elif kind == "end":
                self.end = ev
            elif kind == "resume":
                self.resumes += 1
                self.end = None

    def note(self, i: int, text: str) -> None:
        self.notes.append(f"line {i + 1}: {text}")

    def _goal(self, ev: dict[str, Any], i: int, t: float) -> None:
        gid = ev.get("goal_id")
        if isinstance(gid, bool) or not isinstance(gid, int):
            raise GspnrError(f"goal event without an integer 'goal_id' (got {gid!r})", None, i + 1)
        status = ev.get("status")
        if status not in GOAL_STATUSES:
            self.note(i, f"goal {gid}: unknown status {status!r}: ignored")
            return
        g = self.goals.get(gid)
        if status == "sent":
            if g is not None and g.start is not None:
                self.note(i, f"goal {gid}: sent again (first sent on line {g.line}): ignored")
                return
            if g is None:
                g = self.goals[gid] = _Goal(gid, i + 1)
            else:  # its terminal event came first: times out of order
                self.note(i, f"goal {gid}: 'sent' after its '{g.status}'")
            g.start = t
        elif g is None:
            g = self.goals[gid] = _Goal(gid, i + 1)
            self.note(i, f"goal {gid}: '{status}' without 'sent' (not timed)")
        for key in ("robot", "namespace", "place", "transition", "activity"):
            v = ev.get(key)
            if getattr(g, key) is None and isinstance(v, str):
                setattr(g, key, v)
        a = ev.get("attempt")
        if g.attempt is None and isinstance(a, int) and not isinstance(a, bool):
            g.attempt = a
        if status in TERMINAL:
            if g.status is not None:
                self.note(i, f"goal {gid}: '{status}' after its '{g.status}': ignored")
                return
            g.status, g.end, g.end_line = status, t, i + 1
            if status == "cancelled" and ev.get("cause") in CAUSES:
                g.cause = ev["cause"]
            code = ev.get("error_code")
            if isinstance(code, int) and not isinstance(code, bool):
                g.error_code = code
                if isinstance(ev.get("error_msg"), str):
                    g.error_msg = ev["error_msg"]

    # --- derived ---------------------------------------------------------------------------

    def interval(self, g: _Goal) -> Optional[tuple[float, float]]:
        """[sent, end] of a goal (open goals to the end of the log); None if never sent."""
        if g.start is None:
            return None
        end = g.end if g.end is not None else self.t_end
        return g.start, max(g.start, end)

    def duration(self, g: _Goal) -> Optional[float]:
        """The measured duration of a succeeded goal (None otherwise, or if negative)."""
        if g.status != "succeeded" or g.start is None or g.end is None:
            return None
        d = g.end - g.start
        return d if d >= 0 else None

    def robot_order(self) -> list[str]:
        out: list[str] = []
        for r in self.start.get("robots") or []:
            rid = r.get("id") if isinstance(r, dict) else None
            if isinstance(rid, str) and rid not in out:
                out.append(rid)
        for g in self.goals.values():
            if g.robot is not None and g.robot not in out:
                out.append(g.robot)
        return out

    def model_means(self) -> dict[str, float]:
        """transition -> the model's mean duration, from the start's activities."""
        out: dict[str, float] = {}
        for a in self.start.get("activities") or []:
            if isinstance(a, dict) and isinstance(a.get("transition"), str) and _is_number(a.get("mean")):
                out.setdefault(a["transition"], float(a["mean"]))
        return out

    def succeeded_in_log_order(self) -> list[_Goal]:
        """Succeeded goals in the order their 'succeeded' events appear."""
        gs = [g for g in self.goals.values() if g.status == "succeeded"]
        return sorted(gs, key=lambda g: g.end_line)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _time(ev: dict[str, Any], i: int) -> float:
    t = ev.get("time")
    if not _is_number(t):
        raise GspnrError(f"'{ev.get('event')}' event: 'time' must be a number (model time), got {t!r}",
                         None, i + 1)
    return float(t)


def _union_length(intervals: Iterable[tuple[float, float]]) -> float:
    total, cur_lo, cur_hi = 0.0, None, None
    for lo, hi in sorted(intervals):
        if cur_hi is None or lo > cur_hi:
            if cur_hi is not None:
                total += cur_hi - cur_lo
            cur_lo, cur_hi = lo, hi
        else:
            cur_hi = max(cur_hi, hi)
    if cur_hi is not None:
        total += cur_hi - cur_lo
    return total


def _stats(values: list[float]) -> dict[str, Optional[float]]:
    if not values:
        return {"mean": None, "min": None, "max": None}
    return {"mean": math.fsum(values) / len(values), "min": min(values), "max": max(values)}


def summarize(events: list[dict[str, Any]]) -> dict[str, Any]:
    """The run in one dict (plain JSON values; floats unrounded, undefined values ``None``).

    Keys: ``format``, ``net_id``, ``net_name``, ``policy`` (the start's ``{spec, name,
    sha256}``), ``backend``, ``time_scale``, ``seed``, ``complete`` (an ``end`` event not
    followed by a ``resume``), ``end_reason`` (None when incomplete), ``resumes``,
    ``start_time`` / ``end_time`` / ``duration`` (model time, first to last event),
    ``wall_seconds``, ``decisions`` (count), ``missing_decisions``, ``decision_latency_ms``
    ({mean, max}), ``goals`` (``sent``, every terminal status, ``open``: counts of goals),
    ``firings`` (transition -> count of ``fired`` events), ``firings_total``, ``reward`` (the
    last cumulative reward), ``reward_per_time`` (reward / duration), ``robots`` (id ->
    {namespace, class, goals, succeeded, failures, busy_time, utilisation}: busy time is the
    length of the union of the robot's goal intervals, utilisation busy_time / duration),
    ``activities`` (label -> {transitions, goals, count (succeeded), failures, mean, min,
    max (measured), model_mean, ratio (mean / model_mean)}), ``error_codes`` (the
    ``error_code`` of failed goals' results, as Nav2's actions give them: code (text) ->
    {count, activities, messages (distinct ``error_msg``)}), ``log_messages`` ({warning:
    count, error: count}), ``errors`` (the messages of ``error`` events), ``notes``.
    A failure is a goal rejected, aborted, timed out or lost, or cancelled by someone else: a
    cancellation the executor made itself (its goal event's ``cause``: ``preempted``, the
    model fired another transition out of the activity; ``stop``, the run ended; ``resume``,
    a resumed run closed a goal the dead executor left open) is counted under
    ``goals.cancelled`` only. For a resumed run the counts cover the whole log, as the ``end``
    event's ``goals`` do (the executor continues the counts of the log it resumes).

    ``model_mean`` of an activity is the model's mean duration averaged over its succeeded
    goals (each goal weighs its own transition's ``1/rate``), so ``ratio`` compares like with
    like when a label covers transitions of different means; without a succeeded goal it is
    the plain mean over the label's transitions.
    """
    run = _Run(events)
    st = run.start
    duration = max(0.0, run.t_end - run.t0)
    walls = [events[0].get("wall"), events[-1].get("wall")]
    wall_seconds = walls[1] - walls[0] if all(_is_number(w) for w in walls) else None

    # decisions, firings, reward, messages
    decisions = missing = 0
    latencies: list[float] = []
    firings: dict[str, int] = {}
    reward = 0.0
    messages = {"warning": 0, "error": 0}
    errors: list[str] = []
    for ev in events:
        kind = ev.get("event")
        if kind == "decision":
            decisions += 1
            missing += ev.get("missing") is True
            if _is_number(ev.get("latency_ms")):
                latencies.append(float(ev["latency_ms"]))
        elif kind == "fired":
            name = ev.get("transition")
            if isinstance(name, str):
                firings[name] = firings.get(name, 0) + 1
        elif kind in messages:
            messages[kind] += 1
            if kind == "error" and len(errors) < MAX_NOTES:
                errors.append(str(ev.get("message")))
        if kind in ("fired", "end") and _is_number(ev.get("reward")):
            reward = float(ev["reward"])

    # goals by outcome
    goals = {s: 0 for s in TERMINAL}
    goals["sent"] = sum(g.start is not None for g in run.goals.values())
    goals[OPEN] = 0
    for g in run.goals.values():
        if g.status is not None:
            goals[g.status] += 1
        elif g.start is not None:
            goals[OPEN] += 1

    # robots
    info: dict[str, dict[str, Any]] = {}
    for r in st.get("robots") or []:
        if isinstance(r, dict) and isinstance(r.get("id"), str):
            info.setdefault(r["id"], r)
    robots: dict[str, dict[str, Any]] = {}
    for rid in run.robot_order():
        mine = [g for g in run.goals.values() if g.robot == rid]
        busy = _union_length(iv for iv in map(run.interval, mine) if iv is not None)
        ns = info.get(rid, {}).get("namespace")
        if ns is None:
            ns = next((g.namespace for g in mine if g.namespace is not None), None)
        robots[rid] = {
            "namespace": ns, "class": info.get(rid, {}).get("class"),
            "goals": len(mine), "succeeded": sum(g.status == "succeeded" for g in mine),
            "failures": sum(g.failed for g in mine),
            "open": sum(g.status is None and g.start is not None for g in mine),
            "busy_time": busy, "utilisation": busy / duration if duration > 0 else None,
        }

    # activities
    means = run.model_means()
    acts: dict[str, dict[str, Any]] = {}
    for a in st.get("activities") or []:
        if not isinstance(a, dict):
            continue
        label = a.get("activity") or a.get("place") or a.get("transition")
        if isinstance(label, str):
            e = acts.setdefault(label, {"transitions": set(), "goals": []})
            if isinstance(a.get("transition"), str):
                e["transitions"].add(a["transition"])
    for g in sorted(run.goals.values(), key=lambda g: g.goal_id):
        e = acts.setdefault(g.label, {"transitions": set(), "goals": []})
        if g.transition is not None:
            e["transitions"].add(g.transition)
        e["goals"].append(g)
    activities: dict[str, dict[str, Any]] = {}
    for label, e in acts.items():
        ok = [g for g in e["goals"] if run.duration(g) is not None]
        values = [run.duration(g) for g in ok]
        model = [means[g.transition] for g in ok if g.transition in means]
        if ok and len(model) == len(ok):
            model_mean = math.fsum(model) / len(model)
        elif not ok:
            ms = [means[t] for t in sorted(e["transitions"]) if t in means]
            model_mean = math.fsum(ms) / len(ms) if ms else None
        else:
            model_mean = None  # some succeeded goal's transition has no model mean
        s = _stats(values)
        activities[label] = {
            "transitions": sorted(e["transitions"]), "goals": len(e["goals"]), "count": len(values),
            "failures": sum(g.failed for g in e["goals"]), **s, "model_mean": model_mean,
            "ratio": s["mean"] / model_mean if s["mean"] is not None and model_mean else None,
        }

    # error codes of failed results (e.g. Nav2's NavigateToPose error_code / error_msg)
    error_codes: dict[str, dict[str, Any]] = {}
    for g in sorted(run.goals.values(), key=lambda g: g.goal_id):
        if g.error_code is None:
            continue
        e = error_codes.setdefault(str(g.error_code), {"count": 0, "activities": [], "messages": []})
        e["count"] += 1
        if g.label not in e["activities"]:
            e["activities"].append(g.label)
        if g.error_msg and g.error_msg not in e["messages"] and len(e["messages"]) < MAX_NOTES:
            e["messages"].append(g.error_msg)
    error_codes = dict(sorted(error_codes.items(), key=lambda kv: int(kv[0])))

    notes = run.notes[:MAX_NOTES]
    if len(run.notes) > MAX_NOTES:
        notes.append(f"... and {len(run.notes) - MAX_NOTES} more")
    return {
        "format": FORMAT,
        "net_id": st.get("net_id"), "net_name": st.get("net_name"), "policy": st.get("policy"),
        "backend": st.get("backend"), "time_scale": st.get("time_scale"), "seed": st.get("seed"),
        "complete": run.end is not None,
        "end_reason": run.end.get("reason") if run.end is not None else None,
        "resumes": run.resumes,
        "start_time": run.t0, "end_time": run.t_end, "duration": duration, "wall_seconds": wall_seconds,
        "decisions": decisions, "missing_decisions": missing,
        "decision_latency_ms": {"mean": math.fsum(latencies) / len(latencies) if latencies else None,
                                "max": max(latencies) if latencies else None},
        "goals": goals,
        "firings": dict(sorted(firings.items())), "firings_total": sum(firings.values()),
        "reward": reward, "reward_per_time": reward / duration if duration > 0 else None,
        "robots": robots, "activities": activities, "error_codes": error_codes,
        "log_messages": messages, "errors": errors, "notes": notes,
    }


def gantt_rows(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per goal that was sent: ``robot``, ``activity`` (its label), ``start`` (sent),
    ``end`` (its terminal event, or the log's last event for an open goal), ``outcome`` (the
    terminal status, or ``"open"``), ``failed`` (see the summary's failures), plus ``goal_id``,
    ``transition``, ``place`` and ``attempt``; ordered
    by start, then goal_id."""
    run = _Run(events)
    rows = []
    for g in run.goals.values():
        iv = run.interval(g)
        if iv is None:
            continue
        rows.append({"robot": g.robot, "activity": g.label, "start": iv[0], "end": iv[1],
                     "outcome": g.status or OPEN, "failed": g.failed, "goal_id": g.goal_id, "transition": g.transition,
                     "place": g.place, "attempt": g.attempt})
    rows.sort(key=lambda r: (r["start"], r["goal_id"]))
    return rows


def policy_text(policy: Any) -> str:
    """The start event's ``policy`` as text: its name, with its spec when that differs."""
    if isinstance(policy, dict):
        name, spec = policy.get("name"), policy.get("spec")
        text = str(name or spec or "?")
        if spec and name and spec != name:
            text += f" ({spec})"
        return text
    return "?" if policy is None else str(policy)


def model_means(events: list[dict[str, Any]]) -> dict[str, float]:
    """Per timed transition of an activity, the model's mean duration (``1/rate``), from the
    ``start`` event's ``activities``."""
    return _Run(events).model_means() if events else {}


def measured_durations(events: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per timed transition (the goals' ``transition``), the measured durations of its
    succeeded goals: model time from ``sent`` to ``succeeded``, in the order the goals
    succeeded. Transitions with no succeeded goal are absent; keys are sorted.

    A cooperative transition (several robots, one goal each, firing when all are done) gets
    one value per goal, not one per firing: each robot's own time for its part.
    """
    run = _Run(events)
    out: dict[str, list[float]] = {}
    for g in run.succeeded_in_log_order():
        d = run.duration(g)
        if d is not None and g.transition is not None:
            out.setdefault(g.transition, []).append(d)
    return dict(sorted(out.items()))
