"""The ROS 2 set-up of every test that starts ROS participants (one module for all of them).

- **Network rule.** Every participant a test starts (robots, executors, probes in this process)
  runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in a ROS domain of its own test:
  :func:`claim_domain` hands out ids in ``DOMAINS`` (1..101 and 215..232: the ids whose Fast DDS
  ports lie outside Linux's ephemeral range 32768..60999, so no outgoing socket of another
  program can hold one; 0, every ROS program's default, and 77, ``make demo-ros``'s, left out),
  never the same one twice in a process (a killed robot lingers in its domain until its
  lease expires) and, through a lock file per id in :data:`LOCK_DIR`, never one that another
  test process (another pytest-xdist worker, another run) holds or released in the last
  :data:`REUSE_AFTER` seconds. Each process starts its search at another place of the list
  (its xdist worker number, else its pid), so parallel workers seldom contend for a lock.
- **One Fast DDS profile per process.** Fast DDS reads its XML profile file
  (``FASTRTPS_DEFAULT_PROFILES_FILE``) once per process, when the first participant is
  created; a file named later is ignored. A test that set its own profile only in a fixture
  therefore got it only if it was the first ROS test of the process: run after another one,
  the in-process backend announced itself every 3 s (Fast DDS's default) instead of every
  0.5 s, a robot restarted at once learnt of it only after the dead process's 3 s lease had
  expired, and ``test_restarted_robot_answers_unknown_goal`` never saw the two servers it
  expects. So this module sets the process's profile when it is imported (test collection,
  before any test runs), the same for every test: participants announce themselves every
  0.5 s, with a :data:`LEASE` s lease. Child processes get a profile file of their test
  (:func:`profile_env`: the same, or another lease).
- **Processes.** :func:`start` runs a command in a process group of its own, registered with
  the test's :class:`RosEnv`, and waits (bounded) for its ``ready`` line; the ``ros``
  fixture stops every process its test started (:func:`stop`: SIGTERM to the group, then
  SIGKILL) and releases the domain.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SUPPORT = ROOT / "tests" / "support"
ROBOTS = SUPPORT / "action_robots.py"          # the independent action servers
NAV_CFG = ROOT / "execution" / "navigation.yaml"
_G = Path(sys.executable).with_name("gspnr")
GSPNR = [str(_G)] if _G.exists() else [sys.executable, "-m", "gspnr_cli"]

# Fast DDS ports of domain d: 7400 + 250 d (+ participant offsets); outside 32768..60999 for these
DOMAINS = [d for d in (*range(1, 102), *range(215, 233)) if d != 77]
assert len(DOMAINS) % 11, "claim_domain steps through DOMAINS by 11: its length must not be a multiple of 11"
LOCK_DIR = Path(tempfile.gettempdir()) / "gspnr-test-ros-domains"
REUSE_AFTER = 10.0               # wall seconds a released domain rests before another process takes it
LEASE = 3                        # seconds: a killed participant leaves the others' graph after this

PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gspnr_test" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>{lease}</sec></leaseDuration>
      <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def write_profile(directory: Path, lease: int = LEASE) -> Path:
    """A Fast DDS profile file in ``directory``: announcements every 0.5 s, a ``lease`` s lease."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"fastdds_lease{lease}.xml"
    if not path.exists():
        path.write_text(PROFILE.format(lease=lease))
    return path


def _set_process_environment() -> Path:
    """This process's ROS environment, before any participant exists (see the module doc)."""
    path = write_profile(Path(tempfile.mkdtemp(prefix="gspnr-test-ros-")))
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return path


PROCESS_PROFILE = _set_process_environment()


# ---------------------------------------------------------------------------- domains

_used: set[int] = set()          # domains this process has had (never given twice)


def _first_offset() -> int:
    """Where this process starts looking: xdist worker ``gwK`` at K * 37 (workers far apart), else its pid."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(worker[2:]) * 37 if worker[2:].isdigit() else os.getpid() * 7


_offset = itertools.count(_first_offset())


def claim_domain() -> tuple[int, object]:
    """A domain id (and the open lock file that holds it) no test of this process had and no
    other test process holds or released less than :data:`REUSE_AFTER` s ago."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAINS)
    start = next(_offset)
    for rest in (True, False):                       # the second pass: rested or not
        for k in range(n):
            d = DOMAINS[(start + 11 * k) % n]
            if d in _used:
                continue
            path = LOCK_DIR / f"{d}.lock"
            f = open(path, "a+")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            if rest and time.time() - path.stat().st_mtime < REUSE_AFTER and path.stat().st_size:
                fcntl.flock(f, fcntl.LOCK_UN)
                f.close()
                continue
            _used.add(d)
            return d, f
    raise RuntimeError(f"no free ROS domain among the {n} of tests/support/ros.py's DOMAINS for this test")


def release_domain(lock) -> None:
    """Mark the domain's rest from now, and let other processes have it."""
    with contextlib.suppress(OSError):
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()} {time.time():.3f}\n")
        lock.flush()
        fcntl.flock(lock, fcntl.LOCK_UN)
    lock.close()


# ---------------------------------------------------------------------------- processes

def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int | None:
    """Stop a process a test started and its process group: ``sig``, then SIGKILL after
    ``timeout`` s. Returns its exit code (None if it would not die)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.close()
    return proc.returncode


def wait_ready(proc: subprocess.Popen, wall: float = 30.0) -> str:
    """The first stdout line of ``proc`` (read on a thread: bounded by ``wall`` s)."""
    line: list[str] = []
    reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(wall)
    return line[0].strip() if line else ""


@dataclass
class RosEnv:
    """One test's ROS environment: ``domain``, ``env`` (for child processes), ``tmp``, and
    the processes it started (stopped at its end). Also readable as ``ros["domain"]`` etc."""

    domain: int
    env: dict[str, str]
    tmp: Path
    procs: list[subprocess.Popen] = field(default_factory=list)

    def __getitem__(self, key: str):
        return getattr(self, key)

    def profile_env(self, lease: int) -> dict[str, str]:
        """Environment overrides giving a child process a profile with another ``lease``."""
        return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(write_profile(self.tmp / "profiles", lease))}

    def start(self, cmd: list[str], name: str, *, env: dict | None = None, ready: bool = True,
              stdout=subprocess.PIPE, wall: float = 30.0) -> subprocess.Popen:
        """Run ``cmd`` in a process group of its own (stderr to ``tmp/<name>.stderr``); with
        ``ready``, wait for its ``ready`` line (the test fails, naming the process's stderr,
        if it does not come within ``wall`` s). Stopped at the end of the test at the latest."""
        err_path = self.tmp / f"{name}.stderr"
        with open(err_path, "a") as err:
            proc = subprocess.Popen(cmd, stdout=stdout, stderr=err, text=True, cwd=ROOT,
                                    env={**self.env, **(env or {})}, start_new_session=True)
        self.procs.append(proc)
        if ready:
            line = wait_ready(proc, wall)
            if line != "ready":
                stop(proc)
                pytest.fail(f"{name} not ready: {line!r} {err_path.read_text()[-3000:]}")
        return proc

    def stderr(self, name: str) -> str:
        path = self.tmp / f"{name}.stderr"
        return path.read_text() if path.exists() else ""

    def close(self) -> None:
        for proc in reversed(self.procs):
            stop(proc)
        self.procs.clear()


@pytest.fixture
def ros(monkeypatch, tmp_path):
    """This test's ROS environment (:class:`RosEnv`); also set in this process (for backends
    and probes created here, before their ``rclpy.init()``)."""
    domain, lock = claim_domain()
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain),
           "ROS_LOG_DIR": str(tmp_path / "roslog"), "PYTHONUNBUFFERED": "1",
           "FASTRTPS_DEFAULT_PROFILES_FILE": str(write_profile(tmp_path / "profiles"))}
    for k, v in env.items():
        if k != "FASTRTPS_DEFAULT_PROFILES_FILE":      # this process keeps PROCESS_PROFILE
            monkeypatch.setenv(k, v)
    r = RosEnv(domain, {**os.environ, **env}, tmp_path)
    try:
        yield r
    finally:
        r.close()
        release_domain(lock)


# ---------------------------------------------------------------------------- small helpers

def read_jsonl(path: Path) -> list[dict]:
    """The complete JSON lines of a (possibly still growing) file."""
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines(keepends=True) if x.endswith("\n") and x.strip()]


def wait_until(cond, wall: float, what: str, proc: subprocess.Popen | None = None) -> None:
    """Poll ``cond()`` every 20 ms, at most ``wall`` s (the test fails after that, or as soon
    as ``proc`` has ended)."""
    deadline = time.monotonic() + wall
    for _ in range(100_000):
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process ended (code {proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            break
        time.sleep(0.02)
    pytest.fail(f"timed out after {wall} s waiting for {what}")


_COMPOSED: dict[str, bytes] = {}   # mission -> its net.json, composed once per test process


def compose(tmp: Path, mission: str = "navigation") -> Path:
    """``gspnr compose models/<mission>.yaml`` into ``tmp``: run once per test process, and
    its bytes written again for each later test (compose is byte-identical across runs:
    tests/model/test_compose.py), so a test still has a file of its own to change."""
    net = tmp / f"{mission}.json"
    if mission not in _COMPOSED:
        res = subprocess.run([*GSPNR, "compose", str(ROOT / "models" / f"{mission}.yaml"), "-o", str(net)],
                             capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert res.returncode == 0, res.stderr
        _COMPOSED[mission] = net.read_bytes()
    else:
        net.write_bytes(_COMPOSED[mission])
    return net


class Robots:
    """One ``tests/support/action_robots.py`` process serving ``specs`` (restartable)."""

    def __init__(self, ros: RosEnv, specs: list[dict], name: str = "robots", node: str = "action_robots",
                 namespace: str = "/", env: dict | None = None):
        self.ros, self.name, self.env = ros, name, env
        self.spec = ros.tmp / f"{name}-spec.json"
        self.record = ros.tmp / f"{name}-record.jsonl"
        self.node, self.namespace = node, namespace
        self.proc: subprocess.Popen | None = None
        self.set_specs(specs)

    def set_specs(self, specs: list[dict]) -> None:
        """The servers of the next :meth:`start`."""
        self.spec.write_text(json.dumps(specs))

    def start(self) -> None:
        self.proc = self.ros.start([sys.executable, str(ROBOTS), "--spec", str(self.spec), "--record",
                                    str(self.record), "--node", self.node, "--namespace", self.namespace],
                                   self.name, env=self.env, wall=20)

    def kill(self) -> None:
        """SIGKILL: the process leaves its DDS participant behind until its lease expires."""
        assert self.proc is not None
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(5)

    def stop(self) -> None:
        if self.proc is not None:
            stop(self.proc)

    def records(self) -> list[dict]:
        return [r for r in read_jsonl(self.record)]


@contextlib.contextmanager
def robots(ros: RosEnv, specs: list[dict], name: str = "robots", node: str = "action_robots",
           namespace: str = "/", env: dict | None = None):
    """:class:`Robots` started, and always stopped."""
    r = Robots(ros, specs, name, node, namespace, env)
    try:
        r.start()
        yield r
    finally:
        r.stop()
