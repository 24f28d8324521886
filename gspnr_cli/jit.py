"""Compiled loops: one Python source per kernel, run compiled by numba when the work pays for it.

A kernel is a plain Python function over numpy arrays and scalars (no Python objects, no
calls to other kernels), decorated with :func:`kernel`. ``k.for_work(steps)`` returns the
compiled function (``numba.njit(cache=True)``: compiled once per machine, then loaded from
numba's cache) when the job's work units (``steps`` of its Python loop, :data:`LOOP_STEP` units
each) reach :data:`THRESHOLD`, about what numba's start costs (its import, its code generator's
start and the first kernel's load: ~0.5 s, ``bench/first_solve.py``'s "numba's start" line),
and the same source run by the interpreter otherwise. Kernels with a numpy twin (the
exploration, the MDP build, the sweeps) compare their twin's cost in the same units with
:func:`compiles_from` themselves. So models whose work costs the interpreter less than
numba's start never load numba, and large ones never run a Python loop per state; once a
process has loaded numba, jobs from :data:`EARLY` units run compiled too (a cached kernel loads
in a few milliseconds). Both run the same operations in the same order on IEEE doubles (no
``fastmath``), so they return the same bits; ``tests/planning/test_jit.py`` checks it.

``GSPNR_JIT=always`` / ``never`` overrides the choice (tests and benchmarks); the default is
``auto``.

Time spent making compiled code, rather than running it, is counted here (:func:`seconds`,
:func:`stats`) so that callers can report it on its own and leave it out of their stages' times:
``load`` is numba's import and each kernel's first load from the cache in this process (about
0.5 s, then a few ms per kernel); ``compile`` is compiling a kernel for argument types missing
from the cache (seconds per kernel, once per machine: ``scripts/warm_up.py``, run by ``make``'s
set-up, compiles those the shipped models use). The cache lives in ``__pycache__`` beside each
kernel's module, or under ``NUMBA_CACHE_DIR`` when set.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any, Callable

__all__ = ["EARLY", "LOOP_STEP", "THRESHOLD", "Kernel", "compiles_from", "kernel", "seconds", "stats", "warm_up"]

# Work units: about 0.2 us of interpreted work each (a numpy pass over ~30 elements; the cost models of the
# numpy twins count in them: bellman.Wavefront.cost, reachability.EXPLORE_STEP); a step of a kernel's
# Python loop costs about LOOP_STEP of them (Kernel.for_work counts in loop steps).
THRESHOLD = 2_500_000  # work units from which compiling pays off: ~0.5 s, about numba's start
EARLY = 5_000  # ... once numba is loaded (by an earlier kernel): only the cache load is left to pay
LOOP_STEP = 2.5  # work units of one step of a kernel's Python loop (~0.5 us)


class Kernel:
    """A Python loop and, built on first use, its numba-compiled twin."""

    def __init__(self, fn: Callable):
        self.py = fn
        self._compiled: Callable | None = None
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__

    @property
    def compiled(self) -> Callable:
        if self._compiled is None:
            t0 = time.perf_counter()
            import numba

            dispatcher = numba.njit(cache=True, nogil=True)(self.py)
            dispatcher.compile = _timed_compile(dispatcher, self.__name__)  # (numba calls self.compile)
            self._compiled = dispatcher
            _add("load", time.perf_counter() - t0)
        return self._compiled

    def for_work(self, steps: float) -> Callable:
        """The function to call for a job of about ``steps`` steps of its Python loop (each
        :data:`LOOP_STEP` work units): compiled from :data:`THRESHOLD` units, or from
        :data:`EARLY` once this process has loaded numba."""
        return self.compiled if steps * LOOP_STEP >= compiles_from() else self.py


def compiles_from() -> float:
    """The work units from which :meth:`Kernel.for_work` returns the compiled function, now
    (``inf``: never; a job run in steps can stop interpreting once it gets there)."""
    mode = os.environ.get("GSPNR_JIT", "auto")
    if mode == "never":
        return float("inf")
    if mode == "always":
        return 0.0
    return EARLY if "numba" in sys.modules else THRESHOLD


_lock = threading.Lock()
_stats: dict[str, Any] = {"compile": 0.0, "load": 0.0, "compiled": [], "loaded": []}


def _add(key: str, dt: float, name: str | None = None) -> None:
    with _lock:
        _stats[key] += dt
        if name is not None:
            _stats[{"compile": "compiled", "load": "loaded"}[key]].append(name)


def _timed_compile(dispatcher: Any, name: str) -> Callable:
    """``dispatcher.compile`` (numba's entry on a call with new argument types), timed: a load
    from the cache counts as ``load``, anything else (a cache miss compiles) as ``compile``."""
    from numba.core.sigutils import normalize_signature

    original = dispatcher.compile

    def compile(sig: Any) -> Any:
        if tuple(normalize_signature(sig)[0]) in dispatcher.overloads:
            return original(sig)
        hits = sum(dispatcher._cache_hits.values())
        t0 = time.perf_counter()
        try:
            return original(sig)
        finally:
            loaded = sum(dispatcher._cache_hits.values()) > hits
            _add("load" if loaded else "compile", time.perf_counter() - t0, name)

    return compile


def seconds() -> float:
    """Seconds this process has spent so far importing numba, loading kernels from its cache
    and compiling them: subtract the difference over a stage from the stage's time."""
    with _lock:
        return _stats["compile"] + _stats["load"]


def stats() -> dict[str, Any]:
    """What making compiled kernels has cost this process so far: ``compile`` and ``load``
    seconds (see the module docstring) and the kernels ``compiled`` and ``loaded`` (one name per
    argument-type signature)."""
    with _lock:
        return {"compile": _stats["compile"], "load": _stats["load"], "compiled": list(_stats["compiled"]),
                "loaded": list(_stats["loaded"])}


def kernel(fn: Callable) -> Kernel:
    """Declare ``fn`` a kernel (see the module docstring)."""
    return Kernel(fn)


@kernel
def _noop(x):
    return x + 1


def warm_up() -> None:
    """Import numba and initialize its code generator by loading one cached kernel: the fixed
    cost (about 0.4-0.8 s) a process pays once before its first compiled kernel. Benchmarks call
    it first so that the stages they time are not charged with it."""
    _noop.compiled(1)
