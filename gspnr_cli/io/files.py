"""Writing artifacts safely. ``-`` means standard output.

- A regular file (or a new name) is written to a temporary file beside it, then renamed over it
  atomically: a failed or interrupted write (a full disk included) never leaves a half-written
  or truncated output file. A symbolic link is followed: the file it names is replaced, the
  link stays.
- A character device or a FIFO (``/dev/null``, ``/dev/stdout``, a named pipe) is opened for
  writing and written directly: never created, replaced or renamed.
- A directory, a block device or a socket is refused.
- Standard output is written unbuffered, so a failed write leaves nothing pending.

Every OS error (no space left, permission denied, file name too long...) is one
:class:`~gspnr_cli.errors.GspnrError` line.
"""

from __future__ import annotations

import errno
import os
import stat
import sys
import tempfile
from pathlib import Path

from gspnr_cli.errors import GspnrError

__all__ = ["make_dirs", "write_bytes", "write_text"]


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _stat(path: str | Path, shown: str) -> os.stat_result | None:
    """``os.stat`` (following links), ``None`` when nothing is there; other errors: one line."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise  # a parent is a file: the caller says which
    except OSError as exc:
        raise GspnrError(f"cannot write: {_why(exc)}", shown) from None
    except ValueError as exc:  # an embedded NUL byte
        raise GspnrError(f"cannot write: {exc}", shown) from None


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:  # pragma: no cover - the kernel reports ENOSPC instead
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view = view[n:]


def write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path``: atomically for a regular file, directly into a character
    device or FIFO; ``-``: standard output."""
    if path == "-":
        _write_stdout(data)
        return
    target = Path(path)
    try:
        st = _stat(target, path)
    except NotADirectoryError:
        st = None
    if st is None:
        _check_parents(target, path)
    elif stat.S_ISDIR(st.st_mode):
        raise GspnrError("is a directory, expected an output file name", path)
    elif stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        _write_special(path, data)
        return
    elif not stat.S_ISREG(st.st_mode):
        what = "a block device" if stat.S_ISBLK(st.st_mode) else \
            "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file"
        raise GspnrError(f"is {what}: not writing to it (give a file name)", path)
    _write_regular(target, path, data)


def make_dirs(directory: str | Path) -> None:
    """``mkdir -p`` without recursion (``Path.mkdir(parents=True)`` recurses once per missing
    level: a path of 2,000 new folders was a RecursionError). Raises ``OSError``."""
    missing = []
    d = Path(directory)
    while not d.is_dir():
        missing.append(d)
        if d.parent == d:
            break
        d = d.parent
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except FileExistsError:
            if not d.is_dir():
                raise


def _check_parents(target: Path, path: str) -> None:
    """'out.json/x' when out.json is a file: say so plainly."""
    for parent in target.parents:
        try:
            st = _stat(parent, path)
        except NotADirectoryError:
            continue  # a file further up: found on a later round
        if st is not None:
            if not stat.S_ISDIR(st.st_mode):
                raise GspnrError(f"cannot write: '{parent}' is a file, not a directory", path)
            return


def _write_regular(target: Path, path: str, data: bytes) -> None:
    if target.is_symlink():  # replace the file the link names, not the link
        target = Path(os.path.realpath(target))
    try:
        make_dirs(target.parent)
        # a short prefix: the temporary name must fit NAME_MAX when the target's name does
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name[:64]}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise GspnrError(f"cannot write: {_why(exc)}", path) from None
    try:
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise GspnrError(f"cannot write: {_why(exc)}", path) from None
        raise


def _write_special(path: str, data: bytes) -> None:
    """Into a character device or FIFO as it is: no create, no truncate, no rename."""
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise GspnrError(f"cannot write: {_why(exc)}", path) from None
    try:
        mode = os.fstat(fd).st_mode
        if not (stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)):  # swapped for something else meanwhile
            raise GspnrError("cannot write: the file changed while opening it", path)
        _write_all(fd, data)
    except BrokenPipeError:
        raise  # the reader went away: like a closed pipe on standard output
    except OSError as exc:
        raise GspnrError(f"cannot write: {_why(exc)}", path) from None
    finally:
        try:
            os.close(fd)
        except OSError:
            pass


def _write_stdout(data: bytes) -> None:
    """Unbuffered when standard output is a real file descriptor, so that a failure (a full
    disk, /dev/full) leaves nothing for the interpreter to fail on again at exit."""
    if sys.stdout is None:  # started with standard output closed
        raise GspnrError("cannot write to standard output: it is closed")
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # a captured stream (tests): no descriptor
        fd = None
    try:
        sys.stdout.flush()
        if fd is None:
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        else:
            _write_all(fd, data)
    except BrokenPipeError:
        raise
    except OSError as exc:
        raise GspnrError(f"cannot write to standard output: {_why(exc)}") from None


def write_text(path: str, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))
