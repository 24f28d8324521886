"""Buffers for an exploration: arrays that grow in place, and the narrowest integer dtypes that
hold a range (markings, multiplicities, transition numbers)."""

from __future__ import annotations

import numpy as np

from gspnr_cli.errors import GspnrError

__all__ = ["Growable", "smallest_int", "smallest_uint"]


class Growable:
    """A buffer that grows along its first axis by reallocation in place (``ndarray.resize``):
    large buffers are remapped, so growing does not copy what is already written (numpy zeroes
    the new part), and the result is the buffer itself, trimmed. A view of the buffer must not
    be used after a call that may grow it."""

    GROWTH = 1.25  # capacity factor per growth: the unused tail stays below a quarter

    def __init__(self, dtype, width: int | None = None, capacity: int = 1024) -> None:
        self.a = np.zeros((capacity,) if width is None else (capacity, width), dtype=dtype)

    def ensure(self, need: int) -> None:
        """Capacity for at least ``need`` rows."""
        if need > len(self.a):
            self.a.resize((max(need, int(len(self.a) * self.GROWTH)),) + self.a.shape[1:], refcheck=False)

    def widen(self, dtype) -> None:
        self.a = self.a.astype(dtype)

    def finish(self, n: int) -> np.ndarray:
        """The first ``n`` rows (the buffer itself, trimmed)."""
        self.a.resize((n,) + self.a.shape[1:], refcheck=False)
        return self.a


def smallest_uint(top: int):
    """The smallest unsigned integer dtype holding 0 .. ``top``."""
    for dt in (np.uint8, np.uint16, np.uint32, np.uint64):
        if top <= np.iinfo(dt).max:
            return dt
    raise GspnrError(f"{top} tokens in a place: beyond 64 bits")  # pragma: no cover


def smallest_int(top: int):
    """The smallest signed integer dtype holding 0 .. ``top``, int16 at least: int8 would save a
    byte per edge on nets of under 128 transitions, at the price of a second compiled variant of
    every kernel that reads the edges (compiled once per machine, a few seconds each)."""
    for dt in (np.int16, np.int32):
        if top <= np.iinfo(dt).max:
            return dt
    return np.int64


