"""The ``policy.npz`` artifact (format ``gspnr-policy/1``): a numpy npz, byte-identical for
identical inputs (zip entries in a fixed order with a fixed timestamp).

Arrays: ``markings`` (states x places, smallest unsigned dtype), ``kind``, ``action``,
``values``, ``n_choices``, ``places``, ``transitions``; scalars stored as 0-d arrays:
``format``, ``net_id``, ``objective``, ``params`` (JSON), ``eta``, ``iterations``, ``bound``,
``solver``.

Reading never trusts the file: :func:`load` checks the zip directory (entry names, compression,
each entry's declared sizes) and every entry's ``.npy`` header (dtype, shape) against what a
policy needs, and the sizes against :data:`MAX_BYTES`, before it decompresses any data; then
it checks the values (kinds, action indices, token counts). Every problem is one
:class:`~gspnr_cli.errors.GspnrError` naming the file.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import struct
import sys
import tempfile
import zipfile
import zlib
from typing import IO

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.mdp import CODE_NAMES
from gspnr_cli.planning.policy import FORMAT, FORMAT_TIMED, KIND_NAMES, Policy

__all__ = ["to_bytes", "load", "save_policy", "load_policy"]

_FIXED_TIME = (1980, 1, 1, 0, 0, 0)

MAX_BYTES = 2 << 30  # all entries together, uncompressed (and the file itself)
MAX_TEXT_BYTES = 1 << 20  # one text scalar (net_id, params...), as stored (4 bytes a character)
MAX_ENTRIES = 64  # zip entries (a policy has 15)
MAX_DIRECTORY = 64 << 10  # bytes of zip central directory
MAX_NPY_HEADER = 4096  # bytes of one .npy header (numpy writes ~128)
_CHUNK = 1 << 20
# deflate level of the entries written: on solar_farm's 15.8 MB of markings (bench/first_solve.py),
# level 1 takes 62 ms for 1.50 MB, 2 as long for 1.31 MB, 3 84 ms for 1.12 MB, 6 (zlib's default,
# the level before) 294 ms for 0.85 MB
COMPRESS_LEVEL = 2

_TEXT = ("format", "net_id", "objective", "params", "solver")  # 0-d str
_FLOAT = ("eta", "bound")  # 0-d float
_INT = ("iterations",)  # 0-d int
_NAMES = ("places", "transitions")  # (n,) str
_PER_STATE = ("kind", "action", "values", "n_choices")  # (states,)
ENTRIES = _TEXT + _FLOAT + _INT + _NAMES + ("markings",) + _PER_STATE
_SWITCHES = ("switch_ptr", "switch_left", "switch_action")  # FORMAT_TIMED only (a time-dependent policy)
_KINDS = {**{k: "U" for k in _TEXT + _NAMES}, **{k: "f" for k in _FLOAT + ("values", "switch_left")},
          **{k: "iu" for k in _INT + ("markings", "kind", "action", "n_choices", "switch_ptr", "switch_action")}}
_NDIM = {**{k: 0 for k in _TEXT + _FLOAT + _INT}, **{k: 1 for k in _NAMES + _PER_STATE + _SWITCHES}, "markings": 2}
_DTYPE_TEXT = {"U": "text", "f": "floating-point", "iu": "integer"}


def _smallest(markings: np.ndarray) -> np.ndarray:
    top = int(markings.max()) if markings.size else 0
    for dt in (np.uint8, np.uint16, np.uint32, np.uint64):
        if top <= np.iinfo(dt).max:
            return markings.astype(dt)
    raise ValueError("marking too large")  # pragma: no cover


def to_bytes(p: Policy) -> bytes:
    """The policy as ``policy.npz`` bytes, the same for the same policy: integer and text
    entries deflated at :data:`COMPRESS_LEVEL`, floating-point ones stored (their bits barely
    compress: 11% on solar_farm's values, for 40 ms)."""
    arrays = {
        "format": np.array(FORMAT_TIMED if p.timed else FORMAT),
        "net_id": np.array(p.net_id),
        "objective": np.array(p.objective),
        "params": np.array(json.dumps(p.params, sort_keys=True)),
        "solver": np.array(p.solver),
        "eta": np.array(p.eta, dtype=np.float64),
        "iterations": np.array(p.iterations, dtype=np.int64),
        "bound": np.array(p.bound, dtype=np.float64),
        "places": np.array(p.places, dtype=np.str_) if p.places else np.zeros(0, dtype="<U1"),
        "transitions": np.array(p.transitions, dtype=np.str_) if p.transitions else np.zeros(0, dtype="<U1"),
        "markings": _smallest(p.markings),
        "kind": p.kind.astype(np.uint8),
        "action": p.action.astype(np.int32),
        "values": p.values.astype(np.float64),
        "n_choices": p.n_choices.astype(np.int32),
    }
    if p.timed:
        arrays.update(switch_ptr=p.switch_ptr.astype(np.int64), switch_left=p.switch_left.astype(np.float64),
                      switch_action=p.switch_action.astype(np.int32))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(name + ".npy", date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_STORED if arr.dtype.kind == "f" else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            data = io.BytesIO()
            np.lib.format.write_array(data, np.require(arr, requirements="C"), allow_pickle=False)
            zf.writestr(info, data.getbuffer(), compresslevel=COMPRESS_LEVEL)
    return buf.getvalue()


# --- reading ----------------------------------------------------------------------------

class _Bad(Exception):
    """A structural problem (becomes 'corrupted policy.npz: ...')."""


class _Unreadable(Exception):
    """Not a zip archive we can read at all (becomes 'not a readable policy.npz: ...')."""


def _q(text: str, limit: int = 60) -> str:
    """Text from the file, quoted for a one-line message (control characters escaped)."""
    shown = repr(text)[1:-1]
    return "'" + (shown if len(shown) <= limit else shown[:limit] + "...") + "'"


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"


def load(path: str) -> Policy:
    """Read a policy.npz (``-``: standard input), refusing anything but a well-formed one with a
    clear one-line message naming the file."""
    name = "<stdin>" if path == "-" else path
    fh = _open(path, name)
    try:
        return _load(fh, name)
    except GspnrError:
        raise
    except _Bad as exc:
        raise GspnrError(f"corrupted policy.npz: {exc}", name) from None
    except _Unreadable as exc:
        raise GspnrError(f"not a readable policy.npz: {exc}", name) from None
    except MemoryError:
        raise GspnrError("not a readable policy.npz: too large to load in the memory available", name) from None
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:  # damaged compressed data, bad CRC
        raise GspnrError(f"corrupted policy.npz: {_reason(exc)}", name) from None
    except (OSError, ValueError, KeyError, RuntimeError, NotImplementedError, struct.error,
            OverflowError, RecursionError, TypeError) as exc:
        raise GspnrError(f"not a readable policy.npz: {_reason(exc)}", name) from None
    finally:
        fh.close()


def _reason(exc: BaseException) -> str:
    text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    text = " ".join(text.split()) or type(exc).__name__
    return repr(text[:200])[1:-1]


def _open(path: str, name: str) -> IO[bytes]:
    """A seekable binary file with the policy's bytes (a pipe or stdin is copied to a temporary
    file, at most MAX_BYTES)."""
    if path == "-":
        stream = getattr(sys.stdin, "buffer", None)
        if stream is None:
            raise GspnrError("not a readable policy.npz: standard input is not a byte stream", name)
        return _spool(stream, name)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise GspnrError("no such file", name) from None
    except OSError as exc:
        raise GspnrError(f"cannot read: {_reason(exc)}", name) from None
    if stat.S_ISDIR(st.st_mode):
        raise GspnrError("is a directory, expected a policy.npz", name)
    try:
        fh = open(path, "rb")  # noqa: SIM115 - returned open, closed by load()
    except OSError as exc:
        raise GspnrError(f"cannot read: {_reason(exc)}", name) from None
    if stat.S_ISREG(st.st_mode):
        return fh
    with fh:  # a FIFO, a device, process substitution: not seekable
        return _spool(fh, name)


def _spool(stream: IO[bytes], name: str) -> IO[bytes]:
    out = tempfile.SpooledTemporaryFile(max_size=64 << 20)  # noqa: SIM115 - closed by load()
    total = 0
    try:
        while True:
            chunk = stream.read(_CHUNK)
            if not chunk:
                break
            total += len(chunk)
            if total > MAX_BYTES:
                raise GspnrError(f"not a readable policy.npz: larger than {_size(MAX_BYTES)}", name)
            out.write(chunk)
    except OSError as exc:
        out.close()
        raise GspnrError(f"cannot read: {_reason(exc)}", name) from None
    except BaseException:
        out.close()
        raise
    out.seek(0)
    return out


def _check_container(fh: IO[bytes]) -> int:
    """Refuse what is not a small, plain zip archive before :mod:`zipfile` reads its
    directory; returns the file size."""
    fh.seek(0, os.SEEK_END)
    size = fh.tell()
    if size == 0:
        raise _Unreadable("the file is empty")
    if size > MAX_BYTES:
        raise _Unreadable(f"larger than {_size(MAX_BYTES)}")
    tail_len = min(size, 22 + 0xFFFF)
    fh.seek(size - tail_len)
    tail = fh.read(tail_len)
    pos = tail.rfind(b"PK\x05\x06")
    if pos < 0 or len(tail) - pos < 22:
        head = tail[:4] if size == tail_len else b""
        raise _Unreadable("truncated zip archive (no end of central directory)" if head == b"PK\x03\x04"
                          else "not a zip archive")
    _, _, _, _, count, cd_size, cd_offset, _ = struct.unpack("<4s4H2LH", tail[pos:pos + 22])
    if pos >= 20 and tail[pos - 20:pos - 16] == b"PK\x06\x07":
        raise _Bad("a zip64 archive (a policy.npz is never that large)")
    if count > MAX_ENTRIES or cd_size > MAX_DIRECTORY:
        raise _Bad(f"{count} zip entries in a {cd_size}-byte directory (a policy has {len(ENTRIES)})")
    if cd_offset + cd_size > size:
        raise _Bad("the zip directory lies past the end of the file (truncated?)")
    fh.seek(0)
    return size


def _check_member(info: zipfile.ZipInfo, size: int) -> None:
    """The zip directory's word on one entry, before reading it."""
    n = _q(info.filename)
    if info.flag_bits & 0x1:
        raise _Bad(f"entry {n} is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise _Bad(f"entry {n} uses unsupported compression method {info.compress_type}")
    if info.file_size > MAX_BYTES:
        raise _Bad(f"entry {n} declares {_size(info.file_size)} uncompressed (limit {_size(MAX_BYTES)})")
    # deflate never needs much more than the data itself (zlib's deflateBound); stored is exact
    most = info.file_size if info.compress_type == zipfile.ZIP_STORED else info.file_size + info.file_size // 1000 + 1024
    if info.compress_size > most:
        raise _Bad(f"entry {n} has {info.compress_size} compressed bytes for {info.file_size} declared")
    if info.header_offset + 30 + info.compress_size > size:
        raise _Bad(f"entry {n} extends past the end of the file (truncated?)")


def _read_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, header bytes)`` of an entry's .npy header (reading only it)."""
    n = _q(info.filename)
    with zf.open(info) as f:
        magic = f.read(10)
        if len(magic) < 10 or magic[:6] != b"\x93NUMPY":
            raise _Bad(f"entry {n} is not a .npy array")
        major = magic[6]
        if major == 1:
            hlen, lenbytes = struct.unpack("<H", magic[8:10])[0], magic[8:10]
        elif major == 2:
            more = f.read(2)
            lenbytes = magic[8:10] + more
            if len(lenbytes) < 4:
                raise _Bad(f"entry {n}: truncated .npy header")
            hlen = struct.unpack("<I", lenbytes)[0]
        else:
            raise _Bad(f"entry {n}: unsupported .npy version {major}.{magic[7]}")
        if hlen > MAX_NPY_HEADER:
            raise _Bad(f"entry {n}: .npy header of {hlen} bytes (limit {MAX_NPY_HEADER})")
        header = f.read(hlen)
        if len(header) < hlen:
            raise _Bad(f"entry {n}: truncated .npy header")
    reader = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
    try:
        shape, fortran, dtype = reader(io.BytesIO(lenbytes + header), max_header_size=MAX_NPY_HEADER)
    except (ValueError, SyntaxError, TypeError, RecursionError, MemoryError) as exc:
        raise _Bad(f"entry {n}: invalid .npy header ({_reason(exc)})") from None
    return tuple(shape), bool(fortran), dtype, 8 + len(lenbytes) + hlen


def _read_data(zf: zipfile.ZipFile, info: zipfile.ZipInfo, shape: tuple[int, ...], fortran: bool,
               dtype: np.dtype, skip: int) -> np.ndarray:
    """The entry's array: exactly the bytes its header needs, read in chunks into place (the
    CRC is checked on the last one)."""
    count = math.prod(shape)
    arr = np.empty(count, dtype=dtype)
    raw = arr.view(np.uint8)
    need, pos = raw.size, 0
    with zf.open(info) as f:
        f.read(skip)
        while pos < need:
            chunk = f.read(min(_CHUNK, need - pos))
            if not chunk:
                raise _Bad(f"entry {_q(info.filename)} ends after {pos} of {need} data bytes")
            raw[pos:pos + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
            pos += len(chunk)
        if f.read(1):  # pragma: no cover - the declared size was checked
            raise _Bad(f"entry {_q(info.filename)} has data past its array")
    arr = arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)
    return arr.astype(dtype.newbyteorder("="), copy=False)


def _load(fh: IO[bytes], name: str) -> Policy:
    size = _check_container(fh)
    with zipfile.ZipFile(fh) as zf:
        infos = zf.infolist()
        if len(infos) > MAX_ENTRIES:
            raise _Bad(f"{len(infos)} zip entries (a policy has {len(ENTRIES)})")
        by_name: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            if info.filename in by_name:
                raise _Bad(f"entry {_q(info.filename)} appears twice")
            by_name[info.filename] = info
        if "format.npy" not in by_name:
            raise GspnrError("not a gspnr policy.npz (no 'format' entry)", name)
        for info in infos:
            _check_member(info, size)

        headers: dict[str, tuple[tuple[int, ...], bool, np.dtype, int]] = {}

        def entry(key: str) -> np.ndarray:
            info = by_name[key + ".npy"]
            if key not in headers:
                headers[key] = _read_header(zf, info)
                _check_header(key, headers[key], info)
            shape, fortran, dtype, skip = headers[key]
            return _read_data(zf, info, shape, fortran, dtype, skip)

        fmt = _text(entry("format"))
        if fmt not in (FORMAT, FORMAT_TIMED):
            raise GspnrError(f"unsupported policy format {_q(fmt)} (this gspnr reads {FORMAT} and {FORMAT_TIMED})",
                             name)
        wanted = ENTRIES + (_SWITCHES if fmt == FORMAT_TIMED else ())
        files = {k.removesuffix(".npy") for k in by_name}
        unexpected = sorted(k for k in by_name if not (k.endswith(".npy") and k[:-4] in wanted))
        if unexpected:
            raise _Bad(f"unexpected entr{'y' if len(unexpected) == 1 else 'ies'} "
                       f"{', '.join(_q(k) for k in unexpected[:5])}")
        missing = sorted(set(wanted) - files)
        if missing:
            raise GspnrError(f"corrupted policy.npz: missing {', '.join(missing)}", name)

        # every header before any data: the shapes must fit together, the total under the cap
        for key in wanted:
            if key not in headers:
                headers[key] = _read_header(zf, by_name[key + ".npy"])
                _check_header(key, headers[key], by_name[key + ".npy"])
        (n_places,), (n_trans,) = headers["places"][0], headers["transitions"][0]
        n_states = headers["kind"][0][0]
        if n_states < 1:
            raise _Bad("'kind' has no states (a policy has at least its initial marking)")
        for key in _PER_STATE:
            if headers[key][0] != (n_states,):
                raise _Bad(f"'{key}' has shape {headers[key][0]}, expected ({n_states},) like 'kind'")
        if headers["markings"][0] != (n_states, n_places):
            raise _Bad(f"'markings' has shape {headers['markings'][0]}, expected "
                       f"({n_states}, {n_places}) (states x places)")
        total = sum(math.prod(h[0]) * h[2].itemsize for h in headers.values())
        if total > MAX_BYTES:
            raise _Bad(f"its arrays need {_size(total)} (limit {_size(MAX_BYTES)})")

        places = _names(entry("places"), "places")
        transitions = _names(entry("transitions"), "transitions")
        params_text = _text(entry("params"))
        try:
            params = json.loads(params_text)
        except (ValueError, RecursionError):
            raise _Bad("'params' is not valid JSON") from None
        if not isinstance(params, dict):
            raise _Bad("'params' is not a JSON object")
        eta = float(entry("eta"))
        if not (math.isfinite(eta) and eta > 0):
            raise _Bad(f"'eta' must be a finite number > 0, got {eta}")
        bound = float(entry("bound"))
        if math.isnan(bound) or bound < 0:
            raise _Bad(f"'bound' must be a number >= 0, got {bound}")
        iterations = int(entry("iterations"))
        if iterations < 0:
            raise _Bad(f"'iterations' must be >= 0, got {iterations}")

        markings = entry("markings")
        if markings.size and markings.dtype.kind == "i" and int(markings.min()) < 0:
            raise _Bad("'markings' has a negative token count")
        if markings.dtype.kind == "i":
            markings = markings.astype(np.dtype(f"u{markings.dtype.itemsize}"))
        kind = _in_range(entry("kind"), "kind", 0, len(KIND_NAMES) - 1, "a state kind")
        low = min(CODE_NAMES)
        action = _in_range(entry("action"), "action", low, n_trans - 1,
                           f"a transition index (0..{n_trans - 1}) or a code ({low}..-1)")
        n_choices = _in_range(entry("n_choices"), "n_choices", 0, np.iinfo(np.int32).max, "a count")
        values = entry("values").astype(np.float64)
        if np.isnan(values).any():
            raise _Bad("'values' holds NaN")
        within = params.get("within")
        if fmt == FORMAT_TIMED and not (type(within) in (int, float) and math.isfinite(within) and within > 0):
            raise _Bad("'params' of a time-dependent policy needs its time bound 'within' (a number > 0)")
        switches = _switches(entry, n_states, low, n_trans) if fmt == FORMAT_TIMED else {}
        return Policy(**switches,
                      markings=markings, kind=kind.astype(np.uint8), action=action.astype(np.int32),
                      values=values, n_choices=n_choices.astype(np.int32), places=places,
                      transitions=transitions, net_id=_text(entry("net_id")),
                      objective=_text(entry("objective")), params=params, eta=eta,
                      iterations=iterations, bound=bound, solver=_text(entry("solver")))


def _switches(entry, n_states: int, low: int, n_trans: int) -> dict[str, np.ndarray]:
    """The time-dependent decision rule of a FORMAT_TIMED policy, checked: ``switch_ptr`` from 0
    to the number of segments, non-decreasing; per state, ``switch_left`` from 0, increasing,
    finite; ``switch_action`` codes or transition indices."""
    ptr = entry("switch_ptr").astype(np.int64)
    left = entry("switch_left").astype(np.float64)
    if ptr.shape != (n_states + 1,) or ptr[0] != 0 or ptr[-1] != len(left) or (np.diff(ptr) < 0).any():
        raise _Bad(f"'switch_ptr' must run from 0 to {len(left)} over {n_states + 1} entries, never decreasing")
    action = _in_range(entry("switch_action"), "switch_action", low, n_trans - 1, "a transition index or a code")
    if len(action) != len(left):
        raise _Bad(f"'switch_action' has {len(action)} entries, 'switch_left' {len(left)}")
    first = ptr[:-1][np.diff(ptr) > 0]
    step = np.diff(left)
    inner = np.ones(len(left), dtype=bool)
    inner[first] = False
    if not np.isfinite(left).all() or (left[first] != 0).any() or (step[inner[1:]] <= 0).any():
        raise _Bad("'switch_left' must start at 0 for each state and increase (finite times left)")
    return {"switch_ptr": ptr, "switch_left": left, "switch_action": action.astype(np.int32)}


def _check_header(key: str, header: tuple[tuple[int, ...], bool, np.dtype, int], info: zipfile.ZipInfo) -> None:
    shape, _, dtype, skip = header
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None \
            or dtype.kind not in _KINDS[key] or dtype.itemsize == 0 \
            or (dtype.kind in "iuf" and dtype.itemsize > 8):
        raise _Bad(f"'{key}' has dtype {_q(str(dtype))}, expected {_DTYPE_TEXT[_KINDS[key]]}")
    if len(shape) != _NDIM[key] or any(d < 0 for d in shape):
        want = {0: "a scalar", 1: "a 1-d array", 2: "a 2-d array"}[_NDIM[key]]
        raise _Bad(f"'{key}' has shape {shape}, expected {want}")
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > MAX_BYTES:
        raise _Bad(f"'{key}' declares shape {shape} ({_size(nbytes)}; limit {_size(MAX_BYTES)})")
    if key in _TEXT and nbytes > MAX_TEXT_BYTES:
        raise _Bad(f"'{key}' is {_size(nbytes)} of text (limit {_size(MAX_TEXT_BYTES)})")
    if info.file_size != skip + nbytes:
        raise _Bad(f"'{key}' declares {info.file_size} bytes in the zip directory but its shape "
                   f"{shape} and dtype need {skip + nbytes}")


def _text(arr: np.ndarray) -> str:
    return str(arr[()])


def _names(arr: np.ndarray, key: str) -> tuple[str, ...]:
    names = tuple(str(x) for x in arr.tolist())
    seen: set[str] = set()
    for x in names:
        if x in seen:
            raise _Bad(f"'{key}' names {_q(x)} twice")
        seen.add(x)
    return names


def _in_range(arr: np.ndarray, key: str, low: int, high: int, what: str) -> np.ndarray:
    if arr.size:
        bad = np.zeros(arr.shape, dtype=bool)
        if int(arr.min()) < low:
            bad |= arr < low
        if int(arr.max()) > high:
            bad |= arr > high
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            raise _Bad(f"'{key}' of state {s} is {int(arr[s])}, not {what}")
    return arr


def save_policy(policy: Policy, path: str) -> None:
    """Write ``policy`` to ``path`` as a ``policy.npz`` (``-``: standard output), atomically.

    Parameters
    ----------
    policy : Policy
        What :func:`gspnr_cli.planning.planner.solve` returned as ``result.policy``.
    path : str
        The file to write; an existing file is replaced only once the new one is complete.
    """
    from gspnr_cli.io.files import write_bytes

    write_bytes(path, to_bytes(policy))


def load_policy(path: str) -> Policy:
    """Read a ``policy.npz`` (``-``: standard input).

    Raises
    ------
    GspnrError
        Anything but a well-formed policy file, in one line naming the file.
    """
    return load(path)
