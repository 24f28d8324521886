"""The kernel wrapper: the Python source and its compiled twin return the same bits; time spent
compiling (a cache miss) or loading kernels is counted apart and left out of the stages' times."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gspnr_cli import jit

ROOT = Path(__file__).resolve().parents[2]


@jit.kernel
def _dot_max(indptr, data, x, out):
    m = -np.inf
    for i in range(len(indptr) - 1):
        acc = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            acc += data[k] * x[k]
        out[i] = acc
        if acc > m:
            m = acc
    return m


def test_compiled_and_python_agree_bitwise():
    rng = np.random.default_rng(0)
    indptr = np.r_[0, np.cumsum(rng.integers(0, 5, 200))].astype(np.int64)
    data, x = rng.random(indptr[-1]), rng.random(indptr[-1])
    a, b = np.empty(200), np.empty(200)
    ma = _dot_max.py(indptr, data, x, a)
    mb = _dot_max.compiled(indptr, data, x, b)
    assert ma == mb and a.tobytes() == b.tobytes()


def test_for_work_picks_by_size(monkeypatch):
    monkeypatch.setenv("GSPNR_JIT", "auto")
    assert _dot_max.for_work(10) is _dot_max.py
    assert _dot_max.for_work(jit.THRESHOLD) is _dot_max.compiled
    monkeypatch.setenv("GSPNR_JIT", "never")
    assert _dot_max.for_work(1e12) is _dot_max.py
    monkeypatch.setenv("GSPNR_JIT", "always")
    assert _dot_max.for_work(1) is _dot_max.compiled


def test_compiles_from_is_where_for_work_switches(monkeypatch):
    for mode, expected in (("never", float("inf")), ("always", 0.0)):
        monkeypatch.setenv("GSPNR_JIT", mode)
        assert jit.compiles_from() == expected
    monkeypatch.setenv("GSPNR_JIT", "auto")
    edge = jit.compiles_from()
    assert edge in (jit.EARLY, jit.THRESHOLD)
    steps = edge / jit.LOOP_STEP  # for_work counts loop steps, LOOP_STEP work units each
    assert _dot_max.for_work(steps) is _dot_max.compiled and _dot_max.for_work(steps * (1 - 1e-9)) is _dot_max.py


# --- time spent making compiled code: counted apart, and left out of the stages' times --------

_KERNEL_SOURCE = '''
from gspnr_cli import jit


@jit.kernel
def fresh_sum(x):
    s = 0.0
    for v in x:
        s += v
    return s
'''

_LOAD_AGAIN = '''
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import fresh_kernel
from gspnr_cli import jit
value = fresh_kernel.fresh_sum.compiled(np.arange(4.0))
print(json.dumps({"value": value, **jit.stats()}))
'''


def _fresh_module(tmp_path, monkeypatch):
    """A kernel in a module file of its own (so numba's cache has never seen it), imported."""
    import importlib

    (tmp_path / "fresh_kernel.py").write_text(_KERNEL_SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "fresh_kernel", raising=False)
    return importlib.import_module("fresh_kernel")


def test_a_cache_miss_counts_as_compile_then_another_process_loads_it(tmp_path, monkeypatch):
    mod = _fresh_module(tmp_path, monkeypatch)
    before = jit.stats()
    assert mod.fresh_sum.compiled(np.arange(4.0)) == 6.0
    after = jit.stats()
    assert after["compile"] > before["compile"]
    assert after["compiled"][len(before["compiled"]):] == ["fresh_sum"]
    assert after["loaded"] == before["loaded"]
    # the same types again: nothing compiled or loaded; new types: compiled again
    mod.fresh_sum.compiled(np.arange(5.0))
    assert jit.stats()["compiled"] == after["compiled"]
    mod.fresh_sum.compiled(np.arange(5, dtype=np.int32))
    assert jit.stats()["compiled"][len(before["compiled"]):] == ["fresh_sum", "fresh_sum"]
    # a new process finds both in numba's cache (compile 0, two loads); the value is the sum
    env = {k: v for k, v in os.environ.items() if k != "GSPNR_JIT"}
    proc = subprocess.run([sys.executable, "-c", _LOAD_AGAIN, str(tmp_path)], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    st = json.loads(proc.stdout)
    assert st["value"] == 6.0
    assert st["compile"] == 0.0 and st["compiled"] == []
    assert st["loaded"] == ["fresh_sum"] and st["load"] > 0.0


def test_the_planner_clock_leaves_compile_time_out(tmp_path, monkeypatch):
    from gspnr_cli.planning.planner import _clock

    mod = _fresh_module(tmp_path, monkeypatch)
    w0, jit0 = time.perf_counter(), jit.seconds()
    c0 = _clock()
    mod.fresh_sum.compiled(np.arange(3.0))
    c1 = _clock()
    w1, spent = time.perf_counter(), jit.seconds() - jit0
    assert spent > 0.0
    # the clock's span plus what compiling took fits in the wall time around both: it left it out
    assert (c1 - c0) + spent <= (w1 - w0) + 1e-9


def test_the_compile_note_counts_this_commands_kernels(tmp_path, monkeypatch, capsys):
    from gspnr_cli.cli.common import command

    mod = _fresh_module(tmp_path, monkeypatch)
    before = jit.stats()

    @command
    def run(dtype):
        return mod.fresh_sum.compiled(np.arange(3, dtype=dtype))

    assert run(np.float64) == 3.0
    assert run(np.int16) == 3.0
    assert run(np.int16) == 3.0  # cached in this process: no note
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note: compiled")]
    st = jit.stats()
    assert st["compiled"][len(before["compiled"]):] == ["fresh_sum", "fresh_sum"]
    assert len(lines) == 2 and all(line.startswith("note: compiled 1 numba kernel in ") for line in lines)
    assert "not in the stages' times" in lines[0]


def test_a_failing_command_gives_its_error_alone(tmp_path, monkeypatch, capsys):
    """Bad input is one line even when the command compiled a kernel before failing."""
    import typer

    from gspnr_cli.cli.common import command
    from gspnr_cli.errors import GspnrError

    mod = _fresh_module(tmp_path, monkeypatch)

    @command
    def run():
        mod.fresh_sum.compiled(np.arange(3, dtype=np.uint8))
        raise GspnrError("bad input")

    with pytest.raises(typer.Exit) as failed:
        run()
    assert failed.value.exit_code == 2
    assert capsys.readouterr().err.splitlines() == ["error: bad input"]


def _solve(cache, tmp_path):
    """`gspnr solve --json` of the tutorial's model, every kernel compiled, with numba's cache in
    ``cache``: the JSON summary, stderr, and the wall seconds of the whole process."""
    env = {**os.environ, "GSPNR_JIT": "always", "NUMBA_CACHE_DIR": str(cache)}
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gspnr_cli", "solve", str(ROOT / "models/navigation.yaml"),
                           "-o", str(tmp_path / "p.npz"), "--json"], capture_output=True, text=True, env=env,
                          timeout=600)
    wall = time.perf_counter() - t
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), proc.stderr, wall


def test_solve_reports_compile_apart_then_loads_from_the_cache(tmp_path):
    cache = tmp_path / "numba-cache"  # empty: every kernel compiles
    first, err, wall = _solve(cache, tmp_path)
    sec, n = first["seconds"], first["compiled_kernels"]
    assert n >= 3 and sec["compile"] > 0.0  # exploration, the MDP's build and the sweeps at least
    assert f"note: compiled {n} numba kernels in " in err
    # the stages leave compiling out: their sum and the compile time fit in the process's wall time
    assert sec["explore"] + sec["build"] + sec["solve"] + sec["compile"] + sec["jit_load"] <= wall
    again, err, _ = _solve(cache, tmp_path)
    assert again["compiled_kernels"] == 0 and again["seconds"]["compile"] == 0.0
    assert again["seconds"]["jit_load"] > 0.0 and "note: compiled" not in err
    assert again["value"] == first["value"]
