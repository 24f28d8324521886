"""Compiled loops: one Python source per kernel, run compiled by numba when the work pays for it.

A kernel is a plain Python function over numpy arrays and scalars (no Python objects, no
calls to other kernels), decorated with :func:`kernel`. ``k.for_work(units)`` returns the
compiled function (``numba.njit(cache=True)``: compiled once per machine, then loaded from
numba's cache) when ``units`` reaches :data:`THRESHOLD`, and the same source run by the
interpreter otherwise, so small models never pay numba's import and cache load (~0.4 s) and
large ones never run a Python loop per state; once a process has loaded numba, jobs from
:data:`EARLY` units run compiled too (a cached kernel loads in a few milliseconds). Both run the same operations in the same order
on IEEE doubles (no ``fastmath``), so they return the same bits; ``tests/planning/test_jit.py`` checks it.

``GSPNR_JIT=always`` / ``never`` overrides the choice (tests and benchmarks); the default is
``auto``.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

THRESHOLD = 200_000  # work units (inner-loop steps) from which compiling pays off
EARLY = 5_000  # ... once numba is loaded (by an earlier kernel): only the cache load is left to pay


class Kernel:
    """A Python loop and, built on first use, its numba-compiled twin."""

    def __init__(self, fn: Callable):
        self.py = fn
        self._compiled: Callable | None = None
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__

    @property
    def compiled(self) -> Callable:
        if self._compiled is None:
            import numba

            self._compiled = numba.njit(cache=True, nogil=True)(self.py)
        return self._compiled

    def for_work(self, units: float) -> Callable:
        """The function to call for a job of about ``units`` inner-loop steps: compiled from
        :data:`THRESHOLD` units, or from :data:`EARLY` once this process has loaded numba."""
        return self.compiled if units >= compiles_from() else self.py


def compiles_from() -> float:
    """The work units from which :meth:`Kernel.for_work` returns the compiled function, now
    (``inf``: never; a job run in steps can stop interpreting once it gets there)."""
    mode = os.environ.get("GSPNR_JIT", "auto")
    if mode == "never":
        return float("inf")
    if mode == "always":
        return 0.0
    return EARLY if "numba" in sys.modules else THRESHOLD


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
