"""Writing artifacts safely: to a temporary file beside the target, then an atomic rename.

A failed or interrupted write never leaves a half-written or truncated output file; ``-``
means standard output.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from gspnr_cli.errors import GspnrError


def write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (``-``: standard output)."""
    if path == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    target = Path(path)
    if target.is_dir():
        raise GspnrError("is a directory, expected an output file name", path)
    for parent in target.parents:  # 'out.json/x' when out.json is a file: say so plainly
        if parent.exists():
            if not parent.is_dir():
                raise GspnrError(f"cannot write: '{parent}' is a file, not a directory", path)
            break
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise GspnrError(f"cannot write: {exc.strerror}", path) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise GspnrError(f"cannot write: {exc.strerror}", path) from None
        raise


def write_text(path: str, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))
