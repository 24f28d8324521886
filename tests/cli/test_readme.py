"""The README's shell blocks run as printed, in a fresh copy of the checkout (the way doctests do).

A ```sh block whose lines start with ``$ `` is a session: each command runs in one bash, and
each output line printed under it must appear in the command's output (compared without
table borders, runs of spaces and trailing ``# comments``; lines that end in ``…`` match as
prefixes). Other blocks are scripts whose every command must succeed. An HTML comment
``<!-- readme-test: skip ... -->`` before a block skips it (the set-up commands themselves);
``background-first`` starts the block's first command in the background and waits for it to
print ``ready`` (the mock robots of the ROS 2 example), stopping it afterwards.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
_BORDERS = re.compile(r"[│┃┌┐└┘├┤┬┴┼─━┏┓┗┛┡┩╇┣┫╋═║╔╗╚╝]+")


def blocks(text: str) -> list[tuple[str, list[str], int]]:
    """(directive, lines, line number) of every ```sh block."""
    out, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].strip() == "```sh":
            directive = ""
            if i > 0 and lines[i - 1].strip().startswith("<!-- readme-test:"):
                directive = lines[i - 1].strip()[len("<!-- readme-test:"):].split()[0]
            j = i + 1
            while lines[j].strip() != "```":
                j += 1
            out.append((directive, lines[i + 1:j], i + 2))
            i = j
        i += 1
    return out


def _norm(s: str) -> str:
    s = _BORDERS.sub(" ", s)
    return " ".join(s.split())


def _strip_comment(line: str) -> str:
    return re.split(r"\s{2,}#\s", line, maxsplit=1)[0].rstrip()


def _commands(lines: list[str]) -> list[str]:
    """Script lines joined across trailing backslashes, comments and blanks dropped."""
    out, cur = [], ""
    for raw in lines:
        line = raw.rstrip()
        if cur:
            line = cur + " " + line.strip()
            cur = ""
        if line.endswith("\\"):
            cur = line[:-1].rstrip()
            continue
        line = _strip_comment(line)
        if line.strip():
            out.append(line.strip())
    return out


def _session(lines: list[str]) -> list[tuple[str, list[str]]]:
    out: list[tuple[str, list[str]]] = []
    for raw in lines:
        if raw.startswith("$ "):
            out.append((_strip_comment(raw[2:]).strip(), []))
        elif out and raw.strip():
            out[-1][1].append(_strip_comment(raw))
    return out


def _expected_in(expected: str, actual: str) -> bool:
    want = _norm(expected)
    got = [_norm(x) for x in actual.splitlines()]
    if want.endswith("…"):
        return any(g.startswith(want[:-1]) for g in got)
    return want in got or any(want in g for g in got)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A fresh copy of the checkout's tracked files (no out/, no .venv)."""
    d = tmp_path_factory.mktemp("readme")
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (d / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, d / f)
    return d


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}", COLUMNS="200", ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


def _bash(script: str, cwd: Path, env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


README_BLOCKS = blocks((ROOT / "README.md").read_text(encoding="utf-8"))


def test_readme_has_shell_blocks():
    assert len(README_BLOCKS) >= 8


@pytest.fixture
def domain():
    """A ROS domain of this test's own (tests/support/ros.py: no other test or xdist worker has it)."""
    from support.ros import claim_domain, release_domain

    d, lock = claim_domain()
    yield d
    release_domain(lock)


def test_readme_blocks_run_as_printed(workdir, domain):
    env = _env(domain)
    for directive, lines, line_no in README_BLOCKS:
        where = f"README.md:{line_no}"
        if directive == "skip":
            continue
        if any(x.startswith("$ ") for x in lines):
            session = _session(lines)
            marker = "@@README-RC@@"
            script = "".join(f"{cmd} 2>&1; __rc=$?; echo {marker}$__rc; ( exit $__rc )\n" for cmd, _ in session)
            r = _bash(script, workdir, env)
            parts = r.stdout.split(marker)
            assert len(parts) == len(session) + 1, f"{where}: the session did not run to its end:\n{r.stdout}{r.stderr}"
            for k, (cmd, expected) in enumerate(session):
                out = parts[k] if k == 0 else parts[k].split("\n", 1)[1] if "\n" in parts[k] else ""
                rc = parts[k + 1].split("\n", 1)[0]
                for e in expected:
                    assert _expected_in(e, out), f"{where}: `{cmd}` did not print `{e}`:\n{out}"
                if not cmd.startswith("gspnr compose examples/broken.yaml"):
                    assert rc.strip() == "0", f"{where}: `{cmd}` exited {rc.strip()}:\n{out}"
                else:
                    assert rc.strip() == "2" and not (workdir / "out/broken.json").exists()
            continue
        cmds = _commands(lines)
        bg = None
        try:
            if directive == "background-first":
                bg = subprocess.Popen(["bash", "-c", f"exec {cmds[0]}"], cwd=workdir, env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                deadline = time.monotonic() + 60
                line = ""
                while time.monotonic() < deadline and "ready" not in line:
                    line = bg.stdout.readline()
                    if not line and bg.poll() is not None:
                        break
                assert "ready" in line, f"{where}: `{cmds[0]}` did not get ready"
                cmds = cmds[1:]
            for cmd in cmds:
                r = _bash(cmd, workdir, env)
                assert r.returncode == 0, f"{where}: `{cmd}` exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
        finally:
            if bg is not None:
                bg.send_signal(signal.SIGTERM)
                try:
                    bg.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    bg.kill()
                    bg.wait()


def test_the_readme_does_not_send_readers_to_internal_test_data():
    assert "../shared" not in (ROOT / "README.md").read_text(encoding="utf-8")
