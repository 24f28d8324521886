"""Resources of ``gspnr execute --backend ros2`` driving many mock robots (not part of the tests).

    .venv/bin/python bench/execute_resources.py [--seconds 60] [--robots 2,5,10,20,50]
        [--nodes 2] [--mean 5] [--time-scale 1] [--domain-id N] [--keep DIR]

For each team size N it generates, in a temporary directory, a linear map of ``--nodes`` nodes
(node i <-> node i+1, every edge ``--mean`` model time units long), a mission with the
navigation template (a robot at a node moves to a neighbouring node: ``Go<from>-<to>`` then
``Arrived<from>-<to>``; +1 per departure, so the solved policy keeps every robot moving), N
robots split over the two ends, and an execution config with one ``navigate`` action server
per robot (test_msgs/action/Fibonacci, ``order: <mean>``). It composes and solves the net, starts
``gspnr mock-robots`` for the config in the background (feedback every 0.2 s per goal, as the
mock does), and runs ``gspnr execute --backend ros2`` as a subprocess, sampling the executor
process from /proc every 0.1 s:

- peak RSS (VmHWM, the whole run, start-up included: imports, state space, policy, ROS);
- CPU of one core, in %, over the measurement window: from the log's ``start`` event (after
  the servers' preflight) for ``--seconds`` wall seconds (start-up CPU is printed apart);

then stops the executor with SIGINT (it cancels its goals and ends its log) and the mock with
SIGTERM. From the run log: decision latency (``decision`` events' ``latency_ms``), and "result
to next goal": wall time from a robot's ``succeeded`` goal event to its next ``sent`` event;
from the mock's record, the round trip seen by the robot: its result sent to its next goal
received (DDS both ways, included). Median and p99 of each.

``--feedback-period P`` runs the mock in its module form (``python -m
gspnr_cli.execution.mock_robots``), which takes that option. The generated config logs no
feedback, so the executor does not subscribe to the robots' feedback topics (the action
protocol makes them optional for a client): the robots' feedback rate should not show in its
CPU. (Before it spoke the protocol itself, rclpy's ActionClient received and deserialised
every feedback message: most of the executor's CPU, 16.5 % of one core at 20 robots.)

Then the sim backend on the same net and config at ``--time-scale 0``: log events per wall
second (and firings per second).

The state space grows with N (robots are tokens of one class: C(N + P - 1, P - 1) markings for P
places), which is why the default map is a 2-node corridor: 50 robots on it give 23,426
markings; on 3 nodes they would give 32 million.

Targets, at 20 robots: peak RSS < 150 MB and CPU < 5 % of one core; over every size: decision
latency median < 10 ms and p99 < 50 ms, result-to-next-goal likewise. Prints a table and
PASS/FAIL lines; always exits 0.

ROS: every process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in domain ``--domain-id``
(default: 100 + pid % 101); every process started is stopped (by its pid) before the next size.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_G = Path(sys.executable).with_name("gspnr")
GSPNR = [str(_G)] if _G.exists() else [sys.executable, "-m", "gspnr_cli"]
CLK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")

TARGET_ROBOTS = 20
TARGET_RSS_MB = 150.0
TARGET_CPU = 5.0
TARGET_MEDIAN_MS = 10.0
TARGET_P99_MS = 50.0


# ---------------------------------------------------------------------------- models

def write_models(d: Path, n_robots: int, n_nodes: int, mean: float) -> tuple[Path, Path, Path]:
    nodes = [f"N{i}" for i in range(n_nodes)]
    edges = "\n".join(f"  - {{from: {a}, to: {b}, duration: {mean:g}, two_way: true}}"
                      for a, b in itertools.pairwise(nodes))
    (d / "map.yaml").write_text(f"kind: map\nname: line{n_nodes}\nnodes: [{', '.join(nodes)}]\nedges:\n{edges}\n")
    half = n_robots // 2
    at = [(nodes[0], n_robots - half)] + ([(nodes[-1], half)] if half else [])
    robots = "\n".join(f"  - {{at: {n}, count: {c}}}" for n, c in at)
    (d / "mission.yaml").write_text(f"""kind: mission
name: line_{n_robots}_robots
map: map.yaml
templates:
  navigation:
    per: edge
    places: ["<from>", "Navigating<from>-<to>", "<to>"]
    transitions:
      - {{name: "Go<from>-<to>", kind: action, in: ["<from>"], out: ["Navigating<from>-<to>"]}}
      - {{name: "Arrived<from>-<to>", kind: timed, in: ["Navigating<from>-<to>"], out: ["<to>"]}}
apply:
  - {{template: navigation, edges: all}}
robots:
{robots}
rewards:
  - {{transition: "Go*", value: 1}}
""")
    starts = [n for n, c in at for _ in range(c)]
    cfg_robots = "\n".join(f"  - {{id: robot_{i + 1}, namespace: /robot_{i + 1}, place: {p}}}"
                           for i, p in enumerate(starts))
    (d / "execution.yaml").write_text(f"""kind: execution
name: line
robots:
{cfg_robots}
activities:
  - place: "Navigating<from>-<to>"
    server: navigate
    type: test_msgs/action/Fibonacci
    goal: {{order: "<mean>"}}
""")
    net = d / "net.json"
    run([*GSPNR, "compose", str(d / "mission.yaml"), "-o", str(net)])
    policy = d / "policy.npz"
    run([*GSPNR, "solve", str(net), "-o", str(policy)])
    return net, policy, d / "execution.yaml"


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=ROOT, timeout=600, **kw)
    if res.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{res.stderr}")
    return res


# ---------------------------------------------------------------------------- /proc

def cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK      # utime + stime
    except (OSError, IndexError, ValueError):
        return None


def memory_mb(pid: int) -> tuple[float, float] | None:
    """(VmRSS, VmHWM) in MB."""
    try:
        with open(f"/proc/{pid}/status") as f:
            vals = dict(line.split(":", 1) for line in f if line.startswith(("VmRSS", "VmHWM")))
        return int(vals["VmRSS"].split()[0]) / 1024, int(vals["VmHWM"].split()[0]) / 1024
    except (OSError, KeyError, ValueError):
        return None


def stop(proc: subprocess.Popen, sig: int, timeout: float = 15.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
    try:
        return proc.wait(5)
    except subprocess.TimeoutExpired:
        return None


def log_events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines(keepends=True) if line.endswith("\n")]


def stats(xs: list[float]) -> tuple[float, float, int]:
    if not xs:
        return float("nan"), float("nan"), 0
    a = np.asarray(xs, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 99)), len(a)


# ---------------------------------------------------------------------------- one size

def measure(n: int, args, work: Path, env: dict) -> dict:
    d = work / f"robots_{n}"
    d.mkdir()
    t = time.perf_counter()
    net, policy, cfg = write_models(d, n, args.nodes, args.mean)
    prep = time.perf_counter() - t
    log, record = d / "run.jsonl", d / "mock-record.jsonl"
    out = {"robots": n, "prepare_s": prep}

    if args.feedback_period is None:
        mock_cmd = [*GSPNR, "mock-robots", str(cfg)]
    else:   # the module form of the mock takes a feedback period (gspnr mock-robots: 0.2 s)
        spec = d / "mock-spec.json"
        spec.write_text(json.dumps([{"server": f"/robot_{i + 1}/navigate", "action_type": "test_msgs/action/Fibonacci",
                                     "robot": f"robot_{i + 1}"} for i in range(n)]))
        mock_cmd = [sys.executable, "-m", "gspnr_cli.execution.mock_robots", "--spec", str(spec),
                    "--feedback-period", str(args.feedback_period)]
    with open(d / "mock.stderr", "w") as mock_err, open(d / "execute.stderr", "w") as ex_err:
        mock = subprocess.Popen([*mock_cmd, "--time-scale", str(args.time_scale), "--seed", "1",
                                 "--record", str(record), "--domain-id", str(args.domain_id)],
                                stdout=subprocess.PIPE, stderr=mock_err, text=True, cwd=ROOT,
                                env=env)
        ex = None
        try:
            line: list[str] = []
            reader = threading.Thread(target=lambda: line.append(mock.stdout.readline()), daemon=True)
            reader.start()
            reader.join(60)
            if not line or line[0].strip() != "ready":
                raise SystemExit(f"mock robots not ready: {(d / 'mock.stderr').read_text()}")
            horizon = (args.seconds + 120) * args.time_scale            # a bound; we stop it first
            t_launch = time.monotonic()
            ex = subprocess.Popen([*GSPNR, "execute", str(net), "-p", str(policy), "--config", str(cfg),
                                   "--backend", "ros2", "--time-scale", str(args.time_scale), "--seed", "1",
                                   "--max-time", str(horizon), "--server-timeout", "60", "--domain-id",
                                   str(args.domain_id), "--log", str(log)],
                                  stdout=subprocess.DEVNULL, stderr=ex_err, cwd=ROOT, env=env)
            rss_peak, samples = 0.0, 0
            # wait (bounded) for the start event: preflight done, the run begins
            deadline = time.monotonic() + 120
            while not log_events(log) and time.monotonic() < deadline and ex.poll() is None:
                mem = memory_mb(ex.pid)
                if mem:
                    rss_peak = max(rss_peak, mem[1])
                time.sleep(0.05)
            if not log_events(log):
                raise SystemExit(f"executor did not start: {(d / 'execute.stderr').read_text()}")
            out["startup_s"] = time.monotonic() - t_launch
            cpu0, wall0 = cpu_seconds(ex.pid), time.monotonic()
            mock_cpu1 = cpu_seconds(mock.pid)
            out["startup_cpu_s"] = cpu0
            end = wall0 + args.seconds
            while time.monotonic() < end and ex.poll() is None:
                mem = memory_mb(ex.pid)
                if mem:
                    rss_peak = max(rss_peak, mem[1])
                    samples += 1
                time.sleep(0.1)
            if ex.poll() is not None:
                raise SystemExit(f"executor ended early ({ex.returncode}): {(d / 'execute.stderr').read_text()}")
            cpu1, wall1 = cpu_seconds(ex.pid), time.monotonic()
            mem = memory_mb(ex.pid)
            mock_cpu2 = cpu_seconds(mock.pid)
            out["rss_mb"] = max(rss_peak, mem[1] if mem else 0.0)
            out["rss_now_mb"] = mem[0] if mem else float("nan")
            out["cpu_pct"] = 100.0 * (cpu1 - cpu0) / (wall1 - wall0)
            out["mock_cpu_pct"] = 100.0 * (mock_cpu2 - mock_cpu1) / (wall1 - wall0)
            out["exit"] = stop(ex, signal.SIGINT)
        finally:
            if ex is not None:
                stop(ex, signal.SIGINT)
            stop(mock, signal.SIGTERM)
            mock.stdout.close()

    events = log_events(log)
    t0 = events[0]["wall"]
    window = [e for e in events if e["wall"] - t0 <= args.seconds]
    out["decision_ms"] = stats([e["latency_ms"] for e in window if e["event"] == "decision"])
    gaps, last_ok = [], {}
    for e in window:
        if e["event"] != "goal":
            continue
        if e["status"] == "succeeded":
            last_ok[e["robot"]] = e["wall"]
        elif e["status"] == "sent" and e["robot"] in last_ok:
            gaps.append((e["wall"] - last_ok.pop(e["robot"])) * 1e3)
    out["next_goal_ms"] = stats(gaps)
    out["goals"] = sum(1 for e in window if e["event"] == "goal" and e["status"] == "sent")
    out["succeeded"] = sum(1 for e in window if e["event"] == "goal" and e["status"] == "succeeded")
    out["feedback_events"] = sum(1 for e in window if e["event"] == "goal" and e["status"] == "feedback")
    # the robot's view: its result sent -> its next goal received (mock clock, both ways over DDS)
    recs = [json.loads(x) for x in record.read_text().splitlines() if x.endswith("}")] if record.exists() else []
    trips, done = [], {}
    for r in recs:
        if r["t"] - t0 > args.seconds:
            break
        if r["event"] == "succeeded":
            done[r["server"]] = r["t"]
        elif r["event"] == "goal" and r["server"] in done:
            trips.append((r["t"] - done.pop(r["server"])) * 1e3)
    out["round_trip_ms"] = stats(trips)

    # the sim backend on the same models, as fast as it goes
    slog = d / "sim.jsonl"
    sim_time = max(100.0, 4000.0 * args.mean / n)        # ~4,000 goals
    t = time.perf_counter()
    run([*GSPNR, "execute", str(net), "-p", str(policy), "--config", str(cfg), "--backend", "sim",
         "--time-scale", "0", "--seed", "1", "--max-time", str(sim_time), "--log", str(slog)])
    sim_wall = time.perf_counter() - t
    sev = log_events(slog)
    span = max(1e-9, sev[-1]["wall"] - sev[0]["wall"])
    out["sim_events_per_s"] = len(sev) / span
    out["sim_firings_per_s"] = sum(e["event"] == "fired" for e in sev) / span
    out["sim_events"] = len(sev)
    out["sim_wall_s"] = sim_wall
    if not args.keep:
        for f in (slog,):
            f.unlink(missing_ok=True)
    return out


# ---------------------------------------------------------------------------- main

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measurement window per size (wall s)")
    ap.add_argument("--robots", default="2,5,10,20,50", help="team sizes, comma separated")
    ap.add_argument("--nodes", type=int, default=2, help="nodes of the linear map (>= 2)")
    ap.add_argument("--mean", type=float, default=5.0, help="edge duration (model time) = mean goal length")
    ap.add_argument("--time-scale", type=float, default=1.0, help="model time units per wall second")
    ap.add_argument("--domain-id", type=int, default=100 + os.getpid() % 101, help="ROS_DOMAIN_ID")
    ap.add_argument("--feedback-period", type=float, default=None,
                    help="wall s between a mock goal's feedback messages (default: gspnr mock-robots's 0.2 s)")
    ap.add_argument("--keep", default=None, help="keep the generated models and logs in this directory")
    args = ap.parse_args()
    sizes = [int(x) for x in args.robots.split(",") if x.strip()]
    if args.nodes < 2 or not sizes or min(sizes) < 1 or args.seconds <= 0:
        ap.error("need --nodes >= 2, --robots >= 1 and --seconds > 0")
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(args.domain_id)}
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gspnr-exec-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    env["ROS_LOG_DIR"] = str(work / "roslog")
    print(f"gspnr execute --backend ros2: {args.nodes}-node linear map, goals of mean {args.mean:g} model "
          f"units at --time-scale {args.time_scale:g} ({args.mean / args.time_scale:g} s), feedback every "
          f"{args.feedback_period or 0.2:g} s per goal, {args.seconds:g} s per size, ROS domain {args.domain_id} "
          f"(loopback); {os.cpu_count()} CPUs", flush=True)
    results = []
    try:
        for n in sizes:
            r = measure(n, args, work, env)
            results.append(r)
            print(f"  {n} robots: {r['goals']} goals, peak RSS {r['rss_mb']:.1f} MB, CPU {r['cpu_pct']:.2f} %",
                  flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)

    def ms(s):
        return f"{s[0]:.2f} / {s[1]:.2f}" if s[2] else "n/a"

    head = ("robots", "goals", "start s", "start CPU s", "peak RSS MB", "CPU %", "mock CPU %",
            "decision ms med/p99", "result->goal ms med/p99", "robot round trip ms med/p99", "sim events/s")
    rows = [(str(r["robots"]), str(r["goals"]), f"{r['startup_s']:.1f}", f"{r['startup_cpu_s']:.2f}",
             f"{r['rss_mb']:.1f}", f"{r['cpu_pct']:.2f}", f"{r['mock_cpu_pct']:.2f}", ms(r["decision_ms"]),
             ms(r["next_goal_ms"]), ms(r["round_trip_ms"]), f"{r['sim_events_per_s']:,.0f}") for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    print()
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row in rows:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(row, widths)) + " |")
    print("(start s: launch to the log's start event, i.e. imports, state space, policy, ROS discovery and "
          "preflight; CPU %: of one core, from the start event for the window; samples: decisions "
          f"{', '.join(str(r['decision_ms'][2]) for r in results)}; result->goal "
          f"{', '.join(str(r['next_goal_ms'][2]) for r in results)})")
    print()

    at = next((r for r in results if r["robots"] == TARGET_ROBOTS), None)
    if at is None:
        print(f"SKIP resources: no run with {TARGET_ROBOTS} robots (add it to --robots)")
    else:
        print(f"{'PASS' if at['rss_mb'] < TARGET_RSS_MB else 'FAIL'} peak RSS at {TARGET_ROBOTS} robots: "
              f"{at['rss_mb']:.1f} MB (target < {TARGET_RSS_MB:g} MB)")
        print(f"{'PASS' if at['cpu_pct'] < TARGET_CPU else 'FAIL'} CPU at {TARGET_ROBOTS} robots: "
              f"{at['cpu_pct']:.2f} % of one core (target < {TARGET_CPU:g} %)")
    for key, what in (("decision_ms", "decision latency"), ("next_goal_ms", "result -> next goal")):
        have = [r for r in results if r[key][2]]
        if not have:
            print(f"SKIP {what}: no samples")
            continue
        med = max(r[key][0] for r in have)
        p99 = max(r[key][1] for r in have)
        ok = med < TARGET_MEDIAN_MS and p99 < TARGET_P99_MS
        print(f"{'PASS' if ok else 'FAIL'} {what} (worst size): median {med:.3f} ms (target < "
              f"{TARGET_MEDIAN_MS:g}), p99 {p99:.3f} ms (target < {TARGET_P99_MS:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
