"""Shared test helpers: repository paths and the public model files in ../shared/data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data not present")
    return SHARED_DATA


# --- running the command line: the one runner every test uses ------------------------------------

BIN = Path(sys.executable).parent  # the environment the tests run in (its gspnr script)


def invoke(*args, input: str | bytes | None = None):
    """Run ``gspnr ARGS`` in this process (typer's ``CliRunner``): the result has ``exit_code``,
    ``stdout``, ``stderr`` and ``output``. Arguments may be paths or numbers."""
    from typer.testing import CliRunner

    from gspnr_cli.cli import app

    return CliRunner().invoke(app, [str(a) for a in args], input=input)


def json_of(result) -> Any:
    """The JSON a successful :func:`invoke` printed on stdout (asserts the exit code is 0 first)."""
    import json

    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def run_gspnr(*args, input: str | bytes | None = None, cwd: Path = ROOT, env: dict[str, str] | None = None,
              timeout: float = 120, installed: bool = False, text: bool | None = None) -> subprocess.CompletedProcess:
    """Run ``gspnr ARGS`` in a child process, as a shell would (pipes, exit codes, signals):
    ``python -m gspnr_cli``, or the installed ``.venv/bin/gspnr`` script with ``installed``.
    Text in and out unless ``input`` is bytes or ``text`` is False."""
    program = [str(BIN / "gspnr")] if installed else [sys.executable, "-m", "gspnr_cli"]
    text = not isinstance(input, bytes) if text is None else text
    return subprocess.run([*program, *map(str, args)], input=input, capture_output=True, cwd=cwd, env=env,
                          timeout=timeout, text=text)


@pytest.fixture
def gspnr_in(tmp_path, monkeypatch):
    """:func:`invoke` run from ``tmp_path`` (so messages show short relative file names)."""
    monkeypatch.chdir(tmp_path)
    return invoke


# --- parallel runs (pytest-xdist, `make test`) ---------------------------------------------------

_SHARED_SCOPES = ("class", "module", "package")


def pytest_collection_modifyitems(config, items):
    """Under ``--dist loadgroup``, the tests of a module that share a fixture of class, module
    or package scope (a composed net, a solved policy, a sweep's first run) run on one worker,
    so the fixture is computed once, not once per worker; other tests go wherever a worker
    is free. A test's own ``xdist_group`` marker is kept."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or item.get_closest_marker("xdist_group"):
            continue
        if any(fd.scope in _SHARED_SCOPES for defs in info.name2fixturedefs.values() for fd in defs):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
