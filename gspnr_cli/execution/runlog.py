"""The run log of ``gspnr execute``: JSON Lines (``gspnr-run/1``), one event per line, flushed
per event, so a run killed at any moment leaves a log valid up to its last full line.

Every event is an object with ``seq`` (0, 1, 2, ... in file order), ``event`` (its type),
``wall`` (Unix time, seconds) and ``time`` (model time). Event types and fields:
``docs/execution.md``. :func:`read_log` tolerates a torn last line (a kill mid-write) and says
so; anything else malformed is a located error (``run.jsonl:17: ...``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Iterable

from gspnr_cli.errors import GspnrError, ParameterError

__all__ = ["FORMAT", "MAX_LINE", "MAX_LOG", "TERMINAL", "RunLog", "read_log", "LogWriter", "iter_events"]

FORMAT = "gspnr-run/1"
MAX_LINE = 16 * 1024 * 1024  # bytes: a longer line is a corrupted log, not an event
MAX_LOG = 4 * 1024 * 1024 * 1024  # bytes read at most
#: A goal's last status in the log, in report order: the backend's terminal statuses
#: (:data:`gspnr_cli.execution.backend.TERMINAL`) and ``"timeout"`` (the executor cancelled the
#: goal because its activity's timeout passed).
TERMINAL = ("succeeded", "rejected", "aborted", "cancelled", "timeout", "lost")


@dataclass
class RunLog:
    """The events of a log file, and what reading it found."""

    path: str
    events: list[dict[str, Any]]
    torn: bool = False           # the last line was cut short (dropped)
    valid_bytes: int = 0         # length of the well-formed prefix (where --resume appends)
    warnings: list[str] = field(default_factory=list)

    @property
    def start(self) -> dict[str, Any]:
        return self.events[0]


def read_log(path: str) -> RunLog:
    """Read a run log; refuse what is not one (with the line)."""
    try:
        size = os.path.getsize(path)
        if size > MAX_LOG:
            raise GspnrError(f"run log is {size:,} bytes (more than {MAX_LOG:,}): not read", path)
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise GspnrError(f"cannot read run log: {e.strerror or e}", path) from None
    events: list[dict[str, Any]] = []
    pos, line_no, torn = 0, 0, False
    warnings: list[str] = []
    while pos < len(data):
        end = data.find(b"\n", pos)
        line_no += 1
        if end < 0:  # no newline: a torn last line
            torn = True
            warnings.append(f"{path}:{line_no}: the last line is incomplete (the run was killed while "
                            f"writing it): ignored")
            break
        raw = data[pos:end]
        if len(raw) > MAX_LINE:
            raise GspnrError(f"line of {len(raw):,} bytes: not a run log event", path, line_no)
        try:
            ev = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise GspnrError(f"not a JSON event ({e})", path, line_no) from None
        if not isinstance(ev, dict) or "event" not in ev or "seq" not in ev:
            raise GspnrError("not a run log event (an object with 'seq' and 'event' expected)", path, line_no)
        if ev["seq"] != len(events):
            raise GspnrError(f"event out of sequence: seq {ev['seq']!r}, expected {len(events)}", path, line_no)
        events.append(ev)
        pos = end + 1
    if not events:
        raise GspnrError("empty run log (no 'start' event)", path)
    if events[0]["event"] != "start" or events[0].get("format") != FORMAT:
        raise GspnrError(f"not a gspnr run log: the first event must be 'start' with format {FORMAT}", path, 1)
    return RunLog(path, events, torn, pos, warnings)


class LogWriter:
    """Appends events to a log file, one flushed line each (``seq`` and ``wall`` filled in)."""

    def __init__(self, path: str, append_at: int | None = None, first_seq: int = 0):
        """A new log (the file must not exist), or, with ``append_at``, an existing one cut to its
        first ``append_at`` bytes (a torn last line dropped) and continued at ``first_seq``."""
        self.path = path
        self.seq = first_seq
        try:
            if append_at is None:
                self._f = open(path, "xb")
            else:
                self._f = open(path, "r+b")
                self._f.truncate(append_at)
                self._f.seek(append_at)
        except FileExistsError:
            raise ParameterError("the run log exists already: give a new {} file, or {} it", "log", "resume",
                                 file=path) from None
        except OSError as e:
            raise GspnrError(f"cannot write the run log: {e.strerror or e}", path) from None

    def write(self, event: dict[str, Any]) -> dict[str, Any]:
        import time

        ev = {"seq": self.seq, "wall": round(time.time(), 6), **event}
        line = json.dumps(ev, sort_keys=True, allow_nan=False, separators=(",", ":"), default=_plain) + "\n"
        try:
            self._f.write(line.encode("utf-8"))
            self._f.flush()
        except OSError as e:
            raise GspnrError(f"cannot write the run log: {e.strerror or e}", self.path) from None
        self.seq += 1
        return ev

    def close(self) -> None:
        try:
            self._f.flush()
            os.fsync(self._f.fileno())
        except OSError:
            pass
        self._f.close()


def _plain(x: Any) -> Any:
    """numpy scalars and arrays as plain JSON values."""
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def iter_events(log: RunLog, kinds: Iterable[str]) -> Iterable[dict[str, Any]]:
    ks = set(kinds)
    return (e for e in log.events if e["event"] in ks)
