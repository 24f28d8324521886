"""``gspnr report`` (gspnr_cli.execution.report, gspnr_cli.execution.report_files, gspnr_cli.cli.report) on
hand-written run logs, against values derived by hand.

The main log (``_events()``), model time:

====  =====================================================================================
t     events
====  =====================================================================================
0     start; decision; goal 1 sent (r1, Arrive_A_B, model mean 4); goal 1 accepted
1     goal 2 sent (r2, Arrive_B_A, model mean 6)
4     goal 2 aborted; decision; goal 4 sent (r2, Arrive_B_A, attempt 2)
5     goal 1 succeeded (5); fired Arrive_A_B (reward 2); decision; goal 3 sent (r1, InspectDone, mean 2)
7.5   goal 3 succeeded (2.5); fired InspectDone (reward 5)
8     decision; goal 5 sent (r1, Arrive_A_B)
10    goal 4 succeeded (6); fired Arrive_B_A (reward 6)
11.5  goal 5 succeeded (3.5); fired Arrive_A_B (reward 8)
12    decision; goal 6 sent (r2, InspectDone)
13    goal 6 timeout
16    end (until)
====  =====================================================================================

So: duration 16; r1 busy [0, 5] + [5, 7.5] + [8, 11.5] = 11 (utilisation 11/16), r2 busy
[1, 4] + [4, 10] + [12, 13] = 10 (10/16), the two robots' goals overlapping in time; goals:
6 sent, 4 succeeded, 1 aborted, 1 timeout; activity ``Nav_<from>_<to>`` measured 5, 6, 3.5
(mean 14.5/3) against model means 4, 6, 4 (mean 14/3); ``Inspect`` measured 2.5 against 2;
reward 8, 0.5 per unit of time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from gspnr_cli.cli.report import report
from gspnr_cli.errors import GspnrError
from gspnr_cli.execution.report import gantt_rows, measured_durations, summarize
from gspnr_cli.io import load_net
from gspnr_cli.simulation.durations_file import durations_from_source
from gspnr_cli.execution.report_files import REPORT_FILES, report_files, table_markdown
from gspnr_cli.execution.runlog import read_log
from gspnr_cli.io.source import parse

app = typer.Typer()
app.command()(report)
runner = CliRunner()

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

NET_YAML = """\
kind: net
name: tiny
places:
  - {name: AtA, tokens: 1}
  - AtB
  - Insp
transitions:
  - {name: Arrive_A_B, kind: timed, mean: 4, in: [AtA], out: [AtB]}
  - {name: Arrive_B_A, kind: timed, mean: 6, in: [AtB], out: [Insp]}
  - {name: InspectDone, kind: timed, mean: 2, in: [Insp], out: [AtA]}
"""

ROBOTS = {"r1": "/r1", "r2": "/r2"}
PLACES = {"Arrive_A_B": "Nav_A_B", "Arrive_B_A": "Nav_B_A", "InspectDone": "Inspecting"}
LABELS = {"Arrive_A_B": "Nav_<from>_<to>", "Arrive_B_A": "Nav_<from>_<to>", "InspectDone": "Inspect"}


def _start(**over) -> dict:
    ev = {"event": "start", "time": 0.0, "format": "gspnr-run/1", "version": "0.1.0", "net_id": "abc123",
          "net_name": "tiny", "policy": {"spec": "policy.npz", "name": "policy.npz", "sha256": None},
          "config": {"path": "robots.yaml", "sha256": "00"}, "backend": "sim", "time_scale": 1.0, "seed": 7,
          "robots": [{"id": "r1", "namespace": "/r1", "class": "Inspector", "place": "AtA"},
                     {"id": "r2", "namespace": "/r2", "class": "Inspector", "place": "AtB"}],
          "activities": [{"place": PLACES[t], "transition": t, "activity": LABELS[t],
                          "server": f"{'navigate' if t.startswith('Arrive') else 'inspect'}",
                          "action_type": "pkg/action/Do", "mean": m}
                         for t, m in (("Arrive_A_B", 4.0), ("Arrive_B_A", 6.0), ("InspectDone", 2.0))],
          "timers": []}
    ev.update(over)
    return ev


def _goal(t: float, gid: int, status: str, robot: str, transition: str, attempt: int = 1, **extra) -> dict:
    ev = {"event": "goal", "time": t, "status": status, "goal_id": gid, "robot": robot, "namespace": ROBOTS[robot],
          "place": PLACES[transition], "transition": transition, "activity": LABELS[transition],
          "server": ROBOTS[robot] + "/do", "action_type": "pkg/action/Do", "attempt": attempt}
    if status == "sent":
        ev["goal"] = {"target": transition}
    ev.update(extra)
    return ev


def _decision(t: float, choice: str = "wait") -> dict:
    return {"event": "decision", "time": t, "state": 0, "marking": "AtA", "choice": choice, "transition": None,
            "robots": [], "latency_ms": 2.0, "missing": False}


def _fired(t: float, transition: str, reward: float, robot: str) -> dict:
    return {"event": "fired", "time": t, "transition": transition, "kind": "timed",
            "robots": [{"robot": robot, "from": PLACES[transition], "to": "x"}], "reward": reward, "marking": "AtA"}


def _events() -> list[dict]:
    return [
        _start(),
        _decision(0.0, "Go_A_B"),
        _goal(0.0, 1, "sent", "r1", "Arrive_A_B"),
        _goal(0.0, 1, "accepted", "r1", "Arrive_A_B"),
        _goal(1.0, 2, "sent", "r2", "Arrive_B_A"),
        _goal(4.0, 2, "aborted", "r2", "Arrive_B_A", detail="blocked"),
        _decision(4.0),
        _goal(4.0, 4, "sent", "r2", "Arrive_B_A", attempt=2),
        _goal(5.0, 1, "succeeded", "r1", "Arrive_A_B"),
        _fired(5.0, "Arrive_A_B", 2.0, "r1"),
        _decision(5.0),
        _goal(5.0, 3, "sent", "r1", "InspectDone"),
        _goal(7.5, 3, "succeeded", "r1", "InspectDone", result={"ok": True}),
        _fired(7.5, "InspectDone", 5.0, "r1"),
        _decision(8.0),
        _goal(8.0, 5, "sent", "r1", "Arrive_A_B"),
        _goal(10.0, 4, "succeeded", "r2", "Arrive_B_A"),
        _fired(10.0, "Arrive_B_A", 6.0, "r2"),
        _goal(11.5, 5, "succeeded", "r1", "Arrive_A_B"),
        _fired(11.5, "Arrive_A_B", 8.0, "r1"),
        _decision(12.0),
        _goal(12.0, 6, "sent", "r2", "InspectDone"),
        _goal(13.0, 6, "timeout", "r2", "InspectDone", detail="no result after 10"),
        {"event": "end", "time": 16.0, "reason": "until", "decisions": 5, "firings": 4, "reward": 8.0,
         "goals": {"succeeded": 4, "aborted": 1, "timeout": 1}, "marking": "AtA"},
    ]


def _numbered(events: list[dict], wall0: float = 1000.0) -> list[dict]:
    return [{"seq": i, "wall": wall0 + 0.5 * i, **ev} for i, ev in enumerate(events)]


def _write(path: Path, events: list[dict], tail: str = "") -> str:
    text = "".join(json.dumps(ev, sort_keys=True) + "\n" for ev in _numbered(events)) + tail
    path.write_text(text, encoding="utf-8")
    return str(path)


def _one_error_line(r) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


# --- summarize -------------------------------------------------------------------------------

def test_summary_values():
    s = summarize(_numbered(_events()))
    assert s["net_id"] == "abc123" and s["net_name"] == "tiny" and s["backend"] == "sim"
    assert s["policy"] == {"spec": "policy.npz", "name": "policy.npz", "sha256": None}
    assert s["complete"] is True and s["end_reason"] == "until"
    assert s["duration"] == 16.0
    assert s["wall_seconds"] == pytest.approx(0.5 * (len(_events()) - 1))
    assert s["decisions"] == 5
    assert s["firings"] == {"Arrive_A_B": 2, "Arrive_B_A": 1, "InspectDone": 1}
    assert s["firings_total"] == 4
    assert s["reward"] == 8.0 and s["reward_per_time"] == 0.5


def test_outcome_counts():
    g = summarize(_numbered(_events()))["goals"]
    assert g == {"sent": 6, "succeeded": 4, "rejected": 0, "aborted": 1, "cancelled": 0, "timeout": 1, "lost": 0,
                 "open": 0}


def test_utilisation_of_two_robots_with_overlapping_goals():
    robots = summarize(_numbered(_events()))["robots"]
    assert list(robots) == ["r1", "r2"]
    r1, r2 = robots["r1"], robots["r2"]
    assert r1["busy_time"] == 11.0 and r1["utilisation"] == 11.0 / 16.0
    assert r2["busy_time"] == 10.0 and r2["utilisation"] == 10.0 / 16.0
    assert (r1["namespace"], r1["class"], r1["goals"], r1["failures"]) == ("/r1", "Inspector", 3, 0)
    assert (r2["namespace"], r2["goals"], r2["failures"]) == ("/r2", 3, 2)


def test_busy_time_is_a_union_of_intervals():
    # one robot, goals [0, 4], [2, 6] (overlapping: counted once) and [8, 9]: busy 7 of 10
    ev = [_start(), _goal(0, 1, "sent", "r1", "Arrive_A_B"), _goal(2, 2, "sent", "r1", "InspectDone"),
          _goal(4, 1, "succeeded", "r1", "Arrive_A_B"), _goal(6, 2, "lost", "r1", "InspectDone"),
          _goal(8, 3, "sent", "r1", "Arrive_A_B"), _goal(9, 3, "cancelled", "r1", "Arrive_A_B"),
          {"event": "end", "time": 10.0, "reason": "max_time"}]
    s = summarize(_numbered(ev))
    assert s["robots"]["r1"]["busy_time"] == 7.0 and s["robots"]["r1"]["utilisation"] == 0.7
    assert s["robots"]["r1"]["failures"] == 2
    assert s["robots"]["r2"]["busy_time"] == 0.0 and s["robots"]["r2"]["goals"] == 0


def test_cancellations_by_the_executor_are_not_failures():
    """cancelled with cause preempted or stop (the executor's own) is no failure; cancelled
    without a cause (another node cancelled the goal) is one; the Gantt rows say which."""
    ev = [_start(), _goal(0, 1, "sent", "r1", "Arrive_A_B"), _goal(1, 1, "cancelled", "r1", "Arrive_A_B"),
          _goal(2, 2, "sent", "r1", "Arrive_A_B"), _goal(3, 2, "cancelled", "r1", "Arrive_A_B"),
          _goal(4, 3, "sent", "r1", "Arrive_A_B"), _goal(5, 3, "cancelled", "r1", "Arrive_A_B"),
          {"event": "end", "time": 6.0, "reason": "interrupted"}]
    ev[2]["cause"], ev[4]["cause"] = "preempted", "stop"
    s = summarize(_numbered(ev))
    assert s["goals"]["cancelled"] == 3 and s["robots"]["r1"]["failures"] == 1
    assert s["activities"]["Nav_<from>_<to>"]["failures"] == 1
    assert [r["failed"] for r in gantt_rows(_numbered(ev))] == [False, False, True]


def test_measured_mean_per_activity():
    acts = summarize(_numbered(_events()))["activities"]
    nav, insp = acts["Nav_<from>_<to>"], acts["Inspect"]
    assert nav["transitions"] == ["Arrive_A_B", "Arrive_B_A"]
    assert (nav["goals"], nav["count"], nav["failures"]) == (4, 3, 1)
    assert nav["mean"] == pytest.approx(14.5 / 3) and nav["min"] == 3.5 and nav["max"] == 6.0
    assert nav["model_mean"] == pytest.approx(14.0 / 3)   # weighted by the succeeded goals' transitions
    assert nav["ratio"] == pytest.approx(14.5 / 14.0)
    assert (insp["goals"], insp["count"], insp["failures"]) == (2, 1, 1)
    assert (insp["mean"], insp["min"], insp["max"], insp["model_mean"], insp["ratio"]) == (2.5, 2.5, 2.5, 2.0, 1.25)


def test_measured_durations_per_transition():
    assert measured_durations(_numbered(_events())) == {"Arrive_A_B": [5.0, 3.5], "Arrive_B_A": [6.0],
                                                        "InspectDone": [2.5]}


def test_gantt_rows():
    rows = gantt_rows(_numbered(_events()))
    got = [(r["robot"], r["activity"], r["start"], r["end"], r["outcome"]) for r in rows]
    assert got == [("r1", "Nav_<from>_<to>", 0.0, 5.0, "succeeded"), ("r2", "Nav_<from>_<to>", 1.0, 4.0, "aborted"),
                   ("r2", "Nav_<from>_<to>", 4.0, 10.0, "succeeded"), ("r1", "Inspect", 5.0, 7.5, "succeeded"),
                   ("r1", "Nav_<from>_<to>", 8.0, 11.5, "succeeded"), ("r2", "Inspect", 12.0, 13.0, "timeout")]


def test_incomplete_log_ends_at_its_last_event():
    # killed after t = 10 (goal 4 succeeded, fired): no end, goal 5 (r1, sent at 8) open to t = 10
    ev = _events()[:18]
    assert ev[-1]["event"] == "fired" and ev[-1]["time"] == 10.0
    s = summarize(_numbered(ev))
    assert s["complete"] is False and s["end_reason"] is None
    assert s["duration"] == 10.0
    assert s["goals"]["open"] == 1 and s["goals"]["sent"] == 5 and s["goals"]["succeeded"] == 3
    assert s["robots"]["r1"]["busy_time"] == 9.5 and s["robots"]["r1"]["utilisation"] == 0.95
    assert s["robots"]["r2"]["busy_time"] == 9.0 and s["robots"]["r2"]["utilisation"] == 0.9
    assert s["reward"] == 6.0 and s["reward_per_time"] == 0.6
    open_rows = [r for r in gantt_rows(_numbered(ev)) if r["outcome"] == "open"]
    assert [(r["goal_id"], r["start"], r["end"]) for r in open_rows] == [(5, 8.0, 10.0)]
    assert "incomplete" in table_markdown({**s, "warnings": []})


def test_odd_goal_events_are_noted_not_fatal():
    ev = [_start(), _goal(1, 1, "succeeded", "r1", "Arrive_A_B"),             # never sent
          _goal(2, 2, "sent", "r1", "Arrive_A_B"), _goal(3, 2, "timeout", "r1", "Arrive_A_B"),
          _goal(4, 2, "cancelled", "r1", "Arrive_A_B")]                        # after its timeout
    s = summarize(_numbered(ev))
    assert s["goals"]["sent"] == 1 and s["goals"]["timeout"] == 1 and s["goals"]["cancelled"] == 0
    assert s["goals"]["succeeded"] == 1 and s["activities"]["Nav_<from>_<to>"]["count"] == 0
    assert len(s["notes"]) == 2 and s["notes"][0].startswith("line 2: goal 1")
    assert s["robots"]["r1"]["busy_time"] == 1.0


def test_unusable_event_is_a_located_error():
    ev = _numbered(_events())
    ev[3]["time"] = "soon"
    with pytest.raises(GspnrError) as e:
        summarize(ev)
    assert e.value.line == 4


# --- files -----------------------------------------------------------------------------------

def _files(tmp_path: Path) -> dict[str, bytes]:
    rl = read_log(_write(tmp_path / "run.jsonl", _events()))
    return report_files(rl.events, rl.warnings)


def test_report_files(tmp_path):
    files = _files(tmp_path)
    assert set(files) == set(REPORT_FILES)
    s = json.loads(files["summary.json"], parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    assert s["robots"]["r1"]["utilisation"] == 0.6875 and s["reward_per_time"] == 0.5
    assert s["activities"]["Nav_<from>_<to>"]["mean"] == round(14.5 / 3, 8)  # 9 significant digits
    assert s["warnings"] == []
    assert files["summary.json"].decode().startswith('{\n  "activities"')
    md = files["table.md"].decode()
    assert "| `r1` | `/r1` | Inspector | 3 | 0 | 11 | 68.8 % |" in md
    assert "| `r2` | `/r2` | Inspector | 3 | 2 | 10 | 62.5 % |" in md
    assert "| `Inspect` | `InspectDone` | 1 / 2 | 2.5 | 2.5 | 2.5 | 2 | 1.250 |" in md
    assert "| aborted | 1 |" in md and "| timeout | 1 |" in md and "| sent | 6 |" in md
    assert "| reward | 8 (0.5 per unit of time) |" in md


def test_gantt_is_a_deterministic_png(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = _files(tmp_path / "a")["gantt.png"], _files(tmp_path / "b")["gantt.png"]
    assert a.startswith(PNG_MAGIC) and len(a) > 1000
    assert a == b


def test_durations_yaml_is_read_by_simulate(tmp_path):
    files = _files(tmp_path)
    text = files["durations.yaml"].decode()
    assert '#   "Arrive_A_B": 4.25 vs 4 (x1.062, 2 goals)' in text
    net_file = tmp_path / "tiny.yaml"
    net_file.write_text(NET_YAML, encoding="utf-8")
    net = load_net(str(net_file))
    dur = durations_from_source(parse("durations.yaml", text), net)
    measured = measured_durations(read_log(str(tmp_path / "run.jsonl")).events)
    got = {net.transitions[i]: list(d.values) for i, d in dur.dists.items()}
    assert all(d.name == "empirical" for d in dur.dists.values())
    assert got == measured == {"Arrive_A_B": [5.0, 3.5], "Arrive_B_A": [6.0], "InspectDone": [2.5]}


def test_durations_yaml_exact_names_and_float_noise(tmp_path):
    # a glob character in a name matches that name only; 7.3 - 2.1 is written as 5.2
    net_file = tmp_path / "glob.yaml"
    net_file.write_text("kind: net\nplaces: [{name: A, tokens: 1}, B]\ntransitions:\n"
                        "  - {name: 'Scan*', kind: timed, mean: 5, in: [A], out: [B]}\n"
                        "  - {name: ScanX, kind: timed, mean: 1, in: [B], out: [A]}\n", encoding="utf-8")
    net = load_net(str(net_file))
    start = _start(activities=[{"place": "A", "transition": "Scan*", "activity": "scan", "server": "s",
                                "action_type": "p/action/S", "mean": 5.0}])
    ev = [start, {**_goal(2.1, 1, "sent", "r1", "Arrive_A_B"), "transition": "Scan*", "activity": "scan"},
          {**_goal(7.3, 1, "succeeded", "r1", "Arrive_A_B"), "transition": "Scan*", "activity": "scan"}]
    rl = read_log(_write(tmp_path / "run.jsonl", ev))
    text = report_files(rl.events, rl.warnings)["durations.yaml"].decode()
    assert '  "Scan[*]": {dist: empirical, values: [5.2]}' in text
    dur = durations_from_source(parse("durations.yaml", text), net)
    assert {net.transitions[i]: d.values for i, d in dur.dists.items()} == {"Scan*": (5.2,)}


def test_durations_yaml_without_measurements(tmp_path):
    rl = read_log(_write(tmp_path / "run.jsonl", [_start(), _decision(0.0)]))
    text = report_files(rl.events, rl.warnings)["durations.yaml"].decode()
    net_file = tmp_path / "tiny.yaml"
    net_file.write_text(NET_YAML, encoding="utf-8")
    assert durations_from_source(parse("durations.yaml", text), load_net(str(net_file))).dists == {}


# --- the command -----------------------------------------------------------------------------

def test_cli_writes_the_files(tmp_path):
    log = _write(tmp_path / "run.jsonl", _events())
    out = tmp_path / "out"
    r = runner.invoke(app, [log, "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)
    assert "end: until" in r.stdout and "68.8 %" in r.stdout and "wrote" not in r.stdout  # the tables: stdout
    assert f"wrote {out}/" in r.stderr and "end: until" not in r.stderr  # the note: stderr
    again = tmp_path / "again"
    assert runner.invoke(app, [log, "--output", str(again)]).exit_code == 0
    for name in REPORT_FILES:
        assert (out / name).read_bytes() == (again / name).read_bytes(), name


def test_cli_robots_table_keeps_names_whole_at_80_columns(tmp_path):
    """Robot ids and classes are never broken inside a word; the namespace column is left out
    (said in the title) when every namespace is PREFIX/<robot id>, shown when not."""
    long = {"r1": "inspector_1", "r2": "inspector_2"}

    def renamed(events, ns):
        out = []
        for ev in events:
            ev = json.loads(json.dumps(ev))
            if ev["event"] == "start":
                for r in ev["robots"]:
                    r["id"], r["class"] = long[r["id"]], "inspector"
                    r["namespace"] = ns(r["id"])
            if "robot" in ev and ev["robot"] in long:
                ev["robot"] = long[ev["robot"]]
                ev["namespace"] = ns(ev["robot"])
            for r in ev.get("robots") or []:
                if isinstance(r, dict) and r.get("robot") in long:
                    r["robot"] = long[r["robot"]]
            out.append(ev)
        return out

    cases = ((lambda rid: f"/{rid}", "robots (namespace /<robot>)"),
             (lambda rid: f"/site_a/{rid}", "robots (namespace /site_a/<robot>)"),
             (lambda rid: {"inspector_1": "/alpha", "inspector_2": "/beta"}[rid], "robots"))
    for k, (ns, title) in enumerate(cases):
        shown = title == "robots"
        log = _write(tmp_path / f"run{k}.jsonl", renamed(_events(), ns))
        r = runner.invoke(app, [log], env={"COLUMNS": "80"}, terminal_width=80)
        assert r.exit_code == 0, r.output
        table = r.stdout[r.stdout.index("\nrobots") + 1:]
        table = table[:table.index("└")]
        rows = [line for line in table.splitlines() if line.startswith("│")]
        assert [row.split("│")[1].strip() for row in rows] == ["inspector_1", "inspector_2"], table
        assert all(row.split("│")[3 if shown else 2].strip() == "inspector" for row in rows), table
        assert table.splitlines()[0] == title, table
        assert ("┃ namespace" in table) == shown and ("/alpha" in table) == shown, table
        assert max(len(line) for line in table.splitlines()) <= 80


def test_cli_json(tmp_path):
    log = _write(tmp_path / "run.jsonl", _events())
    out = tmp_path / "out"
    r = runner.invoke(app, [log, "--json", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert r.stdout.encode() == (out / "summary.json").read_bytes()
    s = json.loads(r.stdout)
    assert s["goals"]["succeeded"] == 4 and s["robots"]["r2"]["utilisation"] == 0.625


def test_cli_torn_last_line_warns_and_reports(tmp_path):
    log = _write(tmp_path / "run.jsonl", _events()[:18], tail='{"seq": 18, "event": "go')
    r = runner.invoke(app, [log, "--json"])
    assert r.exit_code == 0, r.output
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: ")]
    assert len(warn) == 1 and f"{log}:19:" in warn[0] and "incomplete" in warn[0]
    s = json.loads(r.stdout)
    assert s["complete"] is False and s["duration"] == 10.0 and s["warnings"] == [warn[0][len("warning: "):]]
    r = runner.invoke(app, [log])
    assert r.exit_code == 0 and "INCOMPLETE" in r.stdout


def test_cli_not_json_is_one_located_error(tmp_path):
    log = tmp_path / "run.jsonl"
    _write(log, _events()[:3])
    log.write_text(log.read_text() + "this is not json\n", encoding="utf-8")
    r = runner.invoke(app, [str(log)])
    assert r.exit_code == 2
    assert _one_error_line(r).startswith(f"error: {log}:4: not a JSON event")


def test_cli_wrong_first_event_is_one_located_error(tmp_path):
    log = _write(tmp_path / "run.jsonl", [_decision(0.0), _decision(1.0)])
    r = runner.invoke(app, [log, "-o", str(tmp_path / "out")])
    assert r.exit_code == 2
    assert _one_error_line(r).startswith(f"error: {log}:1: not a gspnr run log")
    assert not (tmp_path / "out").exists()


def test_cli_unusable_event_names_file_and_line(tmp_path):
    ev = _events()
    ev[5] = {**ev[5], "goal_id": "two"}
    log = _write(tmp_path / "run.jsonl", ev)
    r = runner.invoke(app, [log])
    assert r.exit_code == 2
    assert _one_error_line(r).startswith(f"error: {log}:6: goal event without an integer 'goal_id'")


def test_cli_output_is_a_file(tmp_path):
    log = _write(tmp_path / "run.jsonl", _events())
    (tmp_path / "f").write_text("x")
    r = runner.invoke(app, [log, "-o", str(tmp_path / "f")])
    assert r.exit_code == 2 and "expected an output directory" in _one_error_line(r)


def test_no_nan_in_summary_of_a_zero_length_run(tmp_path):
    rl = read_log(_write(tmp_path / "run.jsonl", [_start()]))
    s = json.loads(report_files(rl.events, rl.warnings)["summary.json"],
                   parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    assert s["duration"] == 0.0 and s["reward_per_time"] is None and s["robots"]["r1"]["utilisation"] is None
    assert not any(isinstance(v, float) and math.isnan(v) for v in s.values())


# --- the Gantt chart (gspnr_cli.execution.gantt) ---------------------------------------------

from gspnr_cli.execution.gantt import MAX_GOALS_SHOWN, gantt_figure, gantt_layout, place_text  # noqa: E402


def _spans(lay: dict, robot: str, kind: str) -> list[tuple[float, float]]:
    return [(b["start"], b["end"]) for b in lay["bars"] if b["robot"] == robot and b["kind"] == kind]


def test_place_text_gives_the_concrete_values_of_a_pattern():
    assert place_text("Inspecting_<node>_<battery>", "Inspecting_P1_High") == "P1 High"
    assert place_text("InspectorNav_<from>_<to>_<battery>", "InspectorNav_Center_P1_Low") == "Center→P1 Low"
    assert place_text("Navigating<from>-<to>", "NavigatingL1-L2") == "L1→L2"
    assert place_text("Nav_<from>_<to>", "Elsewhere") == "Elsewhere"   # does not match: the place itself
    assert place_text("Inspecting", "Inspecting") == "" and place_text("Inspect", None) == ""


def test_gantt_layout_goals_idle_and_retries():
    """The main log (see the module's docstring): r1 has no goal in [7.5, 8] and [11.5, 16], r2
    in [0, 1], [10, 12] and [13, 16]; goal 4 is r2's second attempt; no cooperative firing."""
    lay = gantt_layout(_numbered(_events()))
    assert lay["window"] == (0.0, 16.0) and lay["run"] == (0.0, 16.0) and not lay["shortened"]
    assert lay["robots"] == ["r1", "r2"]
    assert _spans(lay, "r1", "goal") == [(0.0, 5.0), (5.0, 7.5), (8.0, 11.5)]
    assert _spans(lay, "r1", "idle") == [(7.5, 8.0), (11.5, 16.0)]
    assert _spans(lay, "r2", "idle") == [(0.0, 1.0), (10.0, 12.0), (13.0, 16.0)]
    assert not [b for b in lay["bars"] if b["kind"] == "wait"]
    goals = {(b["robot"], b["start"]): b for b in lay["bars"] if b["kind"] == "goal"}
    assert goals[("r2", 4.0)]["attempt"] == 2 and goals[("r2", 4.0)]["text"] == "↻2 B→A"
    assert goals[("r1", 0.0)]["text"] == "A→B" and goals[("r1", 5.0)]["text"] == "Inspecting"  # no pattern: the place
    assert [b["failed"] for b in lay["bars"] if b["robot"] == "r2" and b["kind"] == "goal"] == [True, False, True]
    assert lay["activities"] == ["Inspect", "Nav_<from>_<to>"]


def _coop_events() -> list[dict]:
    """A and B start at 0; A's goal ends at 3 and it enters WaitA; B's goal ends at 7, and at 7
    one firing moves both (a cooperative action): A waited for its partner from 3 to 7, B not at
    all; both then work until 9; the run ends at 10 (idle from 9)."""
    def goal(t, gid, status, robot, place):
        return {"event": "goal", "time": t, "status": status, "goal_id": gid, "robot": robot,
                "place": place, "transition": "T" + place, "activity": "Work_<node>", "attempt": 1}

    def fired(t, moves):
        return {"event": "fired", "time": t, "transition": "x", "kind": "timed", "reward": 0.0,
                "robots": [{"robot": r, "from": f, "to": to} for r, f, to in moves], "marking": ""}

    start = _start(robots=[{"id": "A", "place": "P"}, {"id": "B", "place": "P"}], activities=[])
    return [start, goal(0, 1, "sent", "A", "Work_P1"), goal(0, 2, "sent", "B", "Work_P2"),
            goal(3, 1, "succeeded", "A", "Work_P1"), fired(3, [("A", "Work_P1", "WaitA")]),
            goal(7, 2, "succeeded", "B", "Work_P2"), fired(7, [("B", "Work_P2", "WaitB")]),
            fired(7, [("A", "WaitA", "Work_P3"), ("B", "WaitB", "Work_P3")]),
            goal(7, 3, "sent", "A", "Work_P3"), goal(7, 4, "sent", "B", "Work_P3"),
            goal(9, 3, "succeeded", "A", "Work_P3"), goal(9, 4, "succeeded", "B", "Work_P3"),
            {"event": "end", "time": 10.0, "reason": "max_time"}]


def test_gantt_layout_waiting_for_a_partner():
    lay = gantt_layout(_numbered(_coop_events()))
    assert _spans(lay, "A", "wait") == [(3.0, 7.0)] and _spans(lay, "A", "idle") == [(9.0, 10.0)]
    assert _spans(lay, "B", "wait") == [] and _spans(lay, "B", "idle") == [(9.0, 10.0)]
    assert [b["text"] for b in lay["bars"] if b["robot"] == "A" and b["kind"] == "goal"] == ["P1", "P3"]


def _long_events(n: int) -> list[dict]:
    """One robot, goals [10 k, 10 k + 4] for k < n, then the end at 10 n."""
    ev = [_start(robots=[{"id": "r1"}], activities=[])]
    for k in range(n):
        ev += [_goal(10.0 * k, k + 1, "sent", "r1", "InspectDone"),
               _goal(10.0 * k + 4, k + 1, "succeeded", "r1", "InspectDone")]
    return ev + [{"event": "end", "time": 10.0 * n, "reason": "max_time"}]


def test_gantt_default_window_of_a_long_run_and_explicit_windows():
    # 100 goals over 1000: about MAX_GOALS_SHOWN of them is 1000 * 25 / 100 = 250, rounded down to 200
    assert MAX_GOALS_SHOWN == 25
    ev = _numbered(_long_events(100))
    lay = gantt_layout(ev)
    assert lay["window"] == (0.0, 200.0) and lay["shortened"]
    assert [b["start"] for b in lay["bars"] if b["kind"] == "goal"] == [10.0 * k for k in range(21)]
    lay = gantt_layout(ev, window=(500.0, 530.0))
    assert lay["window"] == (500.0, 530.0) and not lay["shortened"]
    assert _spans(lay, "r1", "goal") == [(500.0, 504.0), (510.0, 514.0), (520.0, 524.0), (530.0, 534.0)]
    assert _spans(lay, "r1", "idle") == [(494.0, 500.0), (504.0, 510.0), (514.0, 520.0), (524.0, 530.0)]
    assert gantt_layout(ev, window=(900.0, None))["window"] == (900.0, 1000.0)  # the default span, to the end
    assert gantt_layout(_numbered(_long_events(MAX_GOALS_SHOWN)))["window"] == (0.0, 250.0)  # short: all
    for window, text in (((5.0, 5.0), "must be after"), ((2000.0, None), "not before the run's end"),
                         ((None, -1.0), "not after the run's start")):
        with pytest.raises(GspnrError, match=text):
            gantt_layout(ev, window=window)


def test_gantt_figure_marks_resumes_and_draws_nothing_clipped():
    ev = _events()
    ev.insert(14, {"event": "resume", "time": 8.0, "from_seq": 13, "marking": "AtA"})
    lay = gantt_layout(_numbered(ev))
    assert lay["resumes"] == [8.0]
    fig = gantt_figure(_numbered(ev))
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo < 0.0 and hi > 16.0   # a margin: the last marks (the timeout's x at 13, the end) drawn whole
    assert any(abs(line.get_xdata()[0] - 8.0) < 1e-12 and line.get_linestyle() == "--" for line in ax.lines)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "idle (no goal)" in legend and "resumed (a new executor)" in legend
    assert any(t.startswith("retry") for t in legend) and any(t.startswith("failed") for t in legend)
    assert "A→B" in [t.get_text() for t in ax.texts]   # goal 1's bar is wide enough for its label
    fig = gantt_figure(_numbered(_coop_events()))
    assert any(t.get_text().startswith("waiting for a partner") for t in fig.axes[0].get_legend().get_texts())


def test_cli_gantt_window(tmp_path):
    log = _write(tmp_path / "run.jsonl", _events())
    r = runner.invoke(app, [log, "-o", str(tmp_path / "a"), "--from", "4", "--to", "9"])
    assert r.exit_code == 0, r.output
    whole = runner.invoke(app, [log, "-o", str(tmp_path / "b")])
    assert whole.exit_code == 0
    assert (tmp_path / "a" / "gantt.png").read_bytes() != (tmp_path / "b" / "gantt.png").read_bytes()
    assert (tmp_path / "a" / "summary.json").read_bytes() == (tmp_path / "b" / "summary.json").read_bytes()
    r = runner.invoke(app, [log, "-o", str(tmp_path / "c"), "--from", "9", "--to", "4"])
    assert r.exit_code == 2 and "--to 4 must be after --from 9" in _one_error_line(r)
    assert not (tmp_path / "c").exists()


def test_a_long_runs_chart_names_the_window_parameter_or_the_options(tmp_path):
    """The first part of a long run: the library's chart names ``window``, the command line's
    ``--from/--to`` (its gantt.png is the one drawn with options_text)."""
    from gspnr_cli.errors import options_text
    from gspnr_cli.execution.report_files import report as read_report

    ev = _numbered(_long_events(100))
    title = gantt_figure(ev).axes[0].get_title()
    assert title.endswith("\nmodel time 0 to 200 of 0 to 1000 (first part: see window)"), title
    assert gantt_figure(ev, wording=options_text).axes[0].get_title() == \
        title.replace("see window", "see --from/--to")
    assert "first part" not in gantt_figure(ev, window=(0.0, 200.0)).axes[0].get_title()
    log = _write(tmp_path / "run.jsonl", _long_events(100))
    r = runner.invoke(app, [log, "-o", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    png = (tmp_path / "o" / "gantt.png").read_bytes()
    assert png == read_report(log, files=True, wording=options_text).files["gantt.png"]
    assert png != read_report(log, files=True).files["gantt.png"]  # the title's words differ, nothing else


def test_a_window_outside_the_run_is_located_in_the_log_and_named_as_options(tmp_path):
    from gspnr_cli.errors import ParameterError
    from gspnr_cli.execution.report_files import report as read_report

    log = _write(tmp_path / "run.jsonl", _long_events(100))
    for window, args, library, command_line in (
            ((5000.0, None), ["--from", "5000"], "from 5000 is not before", "--from 5000 is not before"),
            ((None, -5.0), ["--to", "-5"], "to -5 is not after", "--to -5 is not after")):
        with pytest.raises(ParameterError) as info:
            read_report(log, files=True, window=window)
        assert str(info.value).startswith(f"{log}: {library} the run's"), str(info.value)
        assert info.value.as_options() == str(info.value).replace(library, command_line)
        r = runner.invoke(app, [log, "-o", str(tmp_path / "c"), *args])
        assert r.exit_code == 2 and _one_error_line(r) == f"error: {info.value.as_options()}"
        assert not (tmp_path / "c").exists()


def test_gantt_numbers_short_retries_beside_their_marks():
    """r2's goals over a run of 100: attempt 1 [0, 1] aborted, attempt 2 [1, 1.5] aborted, attempt 3
    [1.5, 2] (bars far too short for "↻2 B→A" at this scale), then, much later, attempt 2 [50, 51]
    of another goal. Each retry has its triangle; the numbers go beside them where the previous one
    leaves room: ↻2 at 1 and ↻2 at 50, not ↻3 at 1.5 (half a time unit is under a pixel or two)."""
    ev = [_start(), _goal(0.0, 1, "sent", "r2", "Arrive_B_A"), _goal(1.0, 1, "aborted", "r2", "Arrive_B_A"),
          _goal(1.0, 2, "sent", "r2", "Arrive_B_A", attempt=2), _goal(1.5, 2, "aborted", "r2", "Arrive_B_A"),
          _goal(1.5, 3, "sent", "r2", "Arrive_B_A", attempt=3), _goal(2.0, 3, "succeeded", "r2", "Arrive_B_A"),
          _goal(49.0, 4, "sent", "r2", "Arrive_B_A"), _goal(50.0, 4, "aborted", "r2", "Arrive_B_A"),
          _goal(50.0, 5, "sent", "r2", "Arrive_B_A", attempt=2), _goal(51.0, 5, "succeeded", "r2", "Arrive_B_A"),
          {"event": "end", "time": 100.0, "reason": "max_time"}]
    ax = gantt_figure(_numbered(ev)).axes[0]
    marks = [ln for ln in ax.lines if ln.get_marker() == "v"]
    assert len(marks) == 1 and sorted(marks[0].get_xdata().tolist()) == [1.0, 1.5, 50.0]
    numbers = sorted((t.get_position()[0], t.get_text().strip()) for t in ax.texts if "↻" in t.get_text())
    assert numbers == [(1.0, "↻2"), (50.0, "↻2")]
