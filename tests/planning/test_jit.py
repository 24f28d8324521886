"""The kernel wrapper: the Python source and its compiled twin return the same bits."""

from __future__ import annotations

import numpy as np

from gspnr_cli import jit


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
    assert _dot_max.for_work(edge) is _dot_max.compiled and _dot_max.for_work(edge - 1) is _dot_max.py
