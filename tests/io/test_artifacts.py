"""Damaged artifacts and awkward output targets: one ``error:`` line, exit 2, bounded time and
memory, and no half-written or replaced output file.

- a policy.npz that is corrupted (flipped bytes, truncated, empty, not a zip), crafted (a header
  claiming a huge shape, a member inflating far beyond its shape or declaring 6 GB), or well
  formed but wrong (entry names, dtypes, shapes, out-of-range values): ``policy show/query``,
  ``simulate``, ``evaluate`` and ``execute -p`` all refuse it, naming the file;
- ``-o`` a character device (``/dev/null``) or a FIFO is written into, never replaced; a
  directory is refused; a full disk (simulated, and a tiny tmpfs when mounting works) and a full
  standard output (``/dev/full``) are one line, exit 2, and leave no file behind;
- names too long (input and output), non-UTF-8 bytes on stdin, a ``--marking`` count past int64.
"""

from __future__ import annotations

import errno
import io
import os
import random
import stat
import struct
import subprocess
import sys
import threading
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

import gspnr_cli.io.files as files_mod
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.policy_file import load as load_policy

from conftest import ROOT, invoke

NAV = str(ROOT / "models" / "navigation.yaml")
SECONDS = 5.0


gspnr = invoke


def one_error(r, name: str | None = None) -> str:
    """The single ``error:`` line of a refused command (exit 2, quick, no traceback)."""
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith("error: "), line
    assert "Traceback" not in r.output and "internal error" not in r.output
    if name is not None:
        assert line.startswith(f"error: {name}: "), line
    assert getattr(r, "seconds", 0.0) < SECONDS
    return line


def cli_env() -> dict[str, str]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("GSPNR_DEBUG", None)
    return env


def run_process(args, *, limit_as: int | None = None, stdout=subprocess.PIPE, stdin=None, input=None):
    """``python -m gspnr_cli ARGS`` in a subprocess (address space capped at ``limit_as``)."""
    def cap():
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (limit_as, limit_as))

    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "gspnr_cli", *[str(a) for a in args]], stdout=stdout,
                       stderr=subprocess.PIPE, stdin=stdin, input=input, env=cli_env(), timeout=60, check=False,
                       preexec_fn=cap if limit_as else None)
    p.seconds = time.monotonic() - t0
    return p


def process_error(p, name: str | None = None) -> str:
    err = p.stderr.decode("utf-8", "replace")
    assert p.returncode == 2, (p.returncode, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "internal error" not in err and "MemoryError" not in err
    if name is not None:
        assert lines[0].startswith(f"error: {name}: "), lines[0]
    assert p.seconds < SECONDS + 3  # + interpreter start-up
    return lines[0]


# --- a good policy, and ways of building bad ones ----------------------------------------------

@pytest.fixture(scope="module")
def nav(tmp_path_factory):
    d = tmp_path_factory.mktemp("artifacts")
    net = d / "net.json"
    assert gspnr("compose", NAV, "-o", net).exit_code == 0
    pol = d / "policy.npz"
    r = gspnr("solve", net, "-o", pol)
    assert r.exit_code == 0, r.output
    with np.load(pol, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return {"dir": d, "net": net, "policy": pol, "bytes": pol.read_bytes(), "arrays": arrays}


def npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def npy_header(shape, dtype) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def deflate(data: bytes) -> bytes:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush()


def member(name: str, raw: bytes, **declared) -> dict:
    """A zip member holding ``raw`` (deflated); ``declared`` overrides the directory's size/crc."""
    d = {"name": name, "data": deflate(raw), "crc": zlib.crc32(raw), "size": len(raw)}
    d.update(declared)
    return d


def raw_zip(members: list[dict]) -> bytes:
    """A zip archive written by hand, so that its directory can say anything (zip64 sizes when
    they do not fit 32 bits)."""
    out, central = bytearray(), bytearray()
    for m in members:
        name, data = m["name"].encode(), m["data"]
        size, csize = m["size"], m.get("csize", len(data))
        big = size >= 0xFFFFFFFF or csize >= 0xFFFFFFFF
        extra = struct.pack("<HHQQ", 1, 16, size, csize) if big else b""
        s32, c32 = (0xFFFFFFFF, 0xFFFFFFFF) if big else (size, csize)
        version, offset = (45 if big else 20), len(out)
        out += struct.pack("<4s5H3L2H", b"PK\x03\x04", version, 0, 8, 0, 0x21, m["crc"], c32, s32,
                           len(name), len(extra)) + name + extra + data
        central += struct.pack("<4s6H3L5H2L", b"PK\x01\x02", version, version, 0, 8, 0, 0x21, m["crc"], c32,
                               s32, len(name), len(extra), 0, 0, 0, 0o644 << 16, offset) + name + extra
    n = len(members)
    return bytes(out + central + struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, n, n, len(central), len(out), 0))


def policy_zip(arrays: dict[str, np.ndarray], replace: dict[str, dict] | None = None) -> bytes:
    """The policy's entries as a hand-written zip; ``replace``: crafted members by entry."""
    replace = replace or {}
    return raw_zip([replace.get(k) or member(k + ".npy", npy(a)) for k, a in arrays.items()])


def changed(nav, **arrays) -> dict[str, np.ndarray]:
    out = dict(nav["arrays"])
    for k, v in arrays.items():
        if v is None:
            del out[k]
        else:
            out[k] = v
    return out


def write(nav, name: str, data: bytes) -> Path:
    p = nav["dir"] / name
    p.write_bytes(data)
    return p


def refused(nav, path: Path, *fragments: str) -> str:
    """``policy show`` and ``policy query`` both refuse ``path`` with one line naming it."""
    line = ""
    for args in (("policy", "show", path), ("policy", "query", path, "--marking", "L1=2"),
                 ("policy", "show", path, "--net", nav["net"], "--json")):
        r = gspnr(*args)
        line = one_error(r, str(path))
        for f in fragments:
            assert f in line, line
        assert r.stdout == ""
    return line


def test_good_policy_still_loads(nav):
    pol = load_policy(str(nav["policy"]))
    assert pol.n_states == 23 and pol.places[0] and len(pol.transitions) == 8
    r = gspnr("policy", "show", nav["policy"], "--json")
    assert r.exit_code == 0, r.output
    # the hand-written zip of the same arrays is as good
    p = write(nav, "rezipped.npz", policy_zip(nav["arrays"]))
    assert gspnr("policy", "query", p, "--marking", "L1=2").exit_code == 0


# --- damaged files ------------------------------------------------------------------------------

def _data_span(data: bytes, entry: str) -> tuple[int, int]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = zf.getinfo(entry)
    n, e = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
    start = info.header_offset + 30 + n + e
    return start, start + info.compress_size


@pytest.mark.parametrize("entry", ["format.npy", "params.npy", "places.npy", "markings.npy", "action.npy",
                                   "values.npy"])
def test_flipped_bytes_in_compressed_data(nav, entry):
    data = bytearray(nav["bytes"])
    start, end = _data_span(nav["bytes"], entry)
    for i in range(start + (end - start) // 3, start + (end - start) // 3 + 4):
        data[i] ^= 0xFF
    p = write(nav, f"flipped-{entry}.npz", bytes(data))
    line = refused(nav, p)
    assert "corrupted policy.npz" in line or "not a readable policy.npz" in line


def test_random_byte_flips_never_escape(nav):
    """Any single flipped byte: loads (a field nobody reads) or a GspnrError, nothing else."""
    rng = random.Random(7)
    good = nav["bytes"]
    t0 = time.monotonic()
    for pos in rng.sample(range(len(good)), 300):
        data = bytearray(good)
        data[pos] ^= 1 << rng.randrange(8)
        p = write(nav, "flip.npz", bytes(data))
        try:
            load_policy(str(p))
        except GspnrError as e:
            assert str(e).startswith(f"{p}: ") and "\n" not in str(e)
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("keep", [0.5, 0.9, -22, -1, 30])
def test_truncated(nav, keep):
    n = len(nav["bytes"])
    cut = int(n * keep) if isinstance(keep, float) else (n + keep if keep < 0 else keep)
    p = write(nav, f"truncated-{keep}.npz", nav["bytes"][:cut])
    refused(nav, p, "policy.npz")


def test_every_truncation_is_refused(nav):
    good = nav["bytes"]
    for cut in range(0, len(good), 37):
        p = write(nav, "cut.npz", good[:cut])
        with pytest.raises(GspnrError) as e:
            load_policy(str(p))
        assert str(e.value).startswith(f"{p}: ")


def test_empty_file(nav):
    p = write(nav, "empty.npz", b"")
    refused(nav, p, "not a readable policy.npz: the file is empty")


@pytest.mark.parametrize("data", [b"not a zip", b"\x93NUMPY\x01\x00" + b"x" * 100, b"PK\x03\x04" + bytes(200),
                                  b"{\"format\": \"gspnr-net/1\"}\n"])
def test_not_a_zip(nav, data):
    p = write(nav, "notzip.npz", data)
    refused(nav, p, "not a readable policy.npz")


def test_a_directory_or_missing_policy(nav, tmp_path):
    one_error(gspnr("policy", "show", tmp_path), str(tmp_path))
    one_error(gspnr("policy", "show", tmp_path / "none.npz"), str(tmp_path / "none.npz"))


def test_policy_on_stdin(nav):
    r = gspnr("policy", "query", "-", "--marking", "L1=2", input=nav["bytes"])
    assert r.exit_code == 0, r.output
    r = gspnr("policy", "show", "-", input=nav["bytes"][:100])
    assert "not a readable policy.npz" in one_error(r, "<stdin>")


# --- crafted sizes: refused before anything is decompressed ------------------------------------

def test_header_claims_huge_shape(nav):
    values = nav["arrays"]["values"]
    raw = npy_header((2 ** 33,), np.float64) + values.tobytes()
    p = write(nav, "hugeshape.npz", policy_zip(nav["arrays"], {"values": member("values.npy", raw)}))
    refused(nav, p, "corrupted policy.npz", "'values' declares shape (8589934592,)")


def test_header_claims_huge_shape_consistently(nav):
    """Every per-state entry claims 2^33 states (so the shapes agree): the total is capped."""
    n = 2 ** 28
    rep = {}
    for key, dt in (("kind", np.uint8), ("action", np.int32), ("values", np.float64), ("n_choices", np.int32)):
        hdr = npy_header((n,), dt)
        rep[key] = {"name": key + ".npy", "data": deflate(hdr), "crc": 0, "size": len(hdr) + n * np.dtype(dt).itemsize}
    hdr = npy_header((n, 7), np.uint8)
    rep["markings"] = {"name": "markings.npy", "data": deflate(hdr), "crc": 0, "size": len(hdr) + 7 * n}
    p = write(nav, "consistent.npz", policy_zip(nav["arrays"], rep))
    refused(nav, p, "corrupted policy.npz")


def test_directory_declares_six_gigabytes(nav):
    raw = npy(nav["arrays"]["values"])
    p = write(nav, "declares6g.npz", policy_zip(nav["arrays"], {"values": member("values.npy", raw, size=6 << 30)}))
    refused(nav, p, "'values.npy' declares 6 GiB uncompressed")


def _zeros_deflated(mib: int) -> bytes:
    """A raw deflate stream of ``mib`` MiB of zeros, built from one repeated full-flush block."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = c.compress(bytes(1 << 20)) + c.flush(zlib.Z_FULL_FLUSH)
    return block * mib + c.flush()


@pytest.fixture(scope="module")
def bombs(nav):
    """'values.npy' with a 23-float header, then 6 GiB (and 1.5 GiB) of zeros: the zip directory
    honest about the sizes, or declaring only what the shape needs (and the CRC of that)."""
    values = nav["arrays"]["values"]
    hdr = npy_header(values.shape, values.dtype)
    need = hdr + bytes(values.nbytes)
    out = {}
    for name, mib in (("6g", 6 * 1024), ("1g5", 1536)):
        c = zlib.compressobj(9, zlib.DEFLATED, -15)
        stream = c.compress(hdr) + c.flush(zlib.Z_FULL_FLUSH) + _zeros_deflated(mib)
        honest = {"name": "values.npy", "data": stream, "crc": 0, "size": len(hdr) + (mib << 20)}
        lying = {"name": "values.npy", "data": stream, "crc": zlib.crc32(need), "size": len(need)}
        for how, m in (("honest", honest), ("lying", lying)):
            out[f"{name}-{how}"] = write(nav, f"bomb-{name}-{how}.npz", policy_zip(nav["arrays"], {"values": m}))
    return out


@pytest.mark.parametrize("which, fragment", [
    ("6g-honest", "'values.npy' declares 6 GiB uncompressed"),
    ("1g5-honest", "'values' declares 1610612864 bytes in the zip directory but its shape (23,) and dtype need 312"),
    ("6g-lying", "compressed bytes for 312 declared"),
    ("1g5-lying", "compressed bytes for 312 declared"),
])
def test_inflating_member_bounded_memory(nav, bombs, which, fragment):
    p = bombs[which]
    for args in (("policy", "show", p), ("simulate", nav["net"], "-p", p, "--runs", "2", "--horizon", "5")):
        proc = run_process(args, limit_as=2 << 30)
        line = process_error(proc, str(p))
        assert fragment in line, line


def test_inflating_member_in_process(nav, bombs):
    for p in bombs.values():
        one_error(gspnr("policy", "show", p), str(p))


# --- well-formed zips with the wrong contents --------------------------------------------------

def _renamed(nav, old: str, new: str) -> bytes:
    arrays = nav["arrays"]
    return raw_zip([member((new if k == old else k) + ".npy", npy(a)) for k, a in arrays.items()])


def test_wrong_entry_name(nav):
    p = write(nav, "renamed.npz", _renamed(nav, "action", "actions"))
    refused(nav, p, "corrupted policy.npz: unexpected entry 'actions.npy'")


def test_missing_entry(nav):
    p = write(nav, "missing.npz", policy_zip(changed(nav, action=None, values=None)))
    refused(nav, p, "corrupted policy.npz: missing action, values")


def test_no_format_entry(nav):
    p = write(nav, "noformat.npz", policy_zip(changed(nav, format=None)))
    refused(nav, p, "not a gspnr policy.npz (no 'format' entry)")


def test_duplicate_entry(nav):
    arrays = nav["arrays"]
    members = [member(k + ".npy", npy(a)) for k, a in arrays.items()]
    members.append(member("action.npy", npy(np.zeros(23, dtype=np.int32))))
    p = write(nav, "dup.npz", raw_zip(members))
    refused(nav, p, "'action.npy' appears twice")


def test_many_entries(nav):
    members = [member(f"x{i}.npy", npy(np.zeros(1))) for i in range(5000)]
    members.insert(0, member("format.npy", npy(np.array("gspnr-policy/1"))))
    p = write(nav, "many.npz", raw_zip(members))
    refused(nav, p, "corrupted policy.npz")


@pytest.mark.parametrize("key, arr, fragment", [
    ("values", np.array(["a"] * 23), "'values' has dtype '<U1', expected floating-point"),
    ("action", np.zeros(23, dtype=np.float64), "'action' has dtype 'float64', expected integer"),
    ("markings", np.zeros((23, 7), dtype=np.float32), "'markings' has dtype 'float32', expected integer"),
    ("format", np.array(b"gspnr-policy/1"), "'format' has dtype '|S14', expected text"),
    ("places", np.arange(7), "'places' has dtype 'int64', expected text"),
    ("kind", np.zeros(23, dtype=[("a", "u1")]), "'kind' has dtype"),
    ("eta", np.array(1.2 + 0j), "'eta' has dtype 'complex128'"),
])
def test_wrong_dtype(nav, key, arr, fragment):
    p = write(nav, f"dtype-{key}.npz", policy_zip(changed(nav, **{key: arr})))
    refused(nav, p, "corrupted policy.npz", fragment)


def test_object_dtype_is_never_unpickled(nav):
    raw = npy_header((23,), object) + b"\x80" * 100
    p = write(nav, "object.npz", policy_zip(nav["arrays"], {"action": member("action.npy", raw)}))
    refused(nav, p, "corrupted policy.npz", "'action' has dtype 'object'")


@pytest.mark.parametrize("changes, fragment", [
    ({"n_choices": np.zeros(0, dtype=np.int32)}, "'n_choices' has shape (0,), expected (23,)"),
    ({"action": np.zeros((23, 1), dtype=np.int32)}, "'action' has shape (23, 1), expected a 1-d array"),
    ({"markings": np.zeros((23, 6), dtype=np.uint8)}, "'markings' has shape (23, 6), expected (23, 7)"),
    ({"values": np.zeros(22)}, "'values' has shape (22,), expected (23,)"),
    ({"eta": np.array([1.2])}, "'eta' has shape (1,), expected a scalar"),
    ({k: np.zeros(0, dtype=d) for k, d in (("kind", np.uint8), ("action", np.int32), ("values", np.float64),
                                          ("n_choices", np.int32))} | {"markings": np.zeros((0, 7), np.uint8)},
     "'kind' has no states"),
])
def test_wrong_shape(nav, changes, fragment):
    p = write(nav, f"shape-{abs(hash(fragment))}.npz", policy_zip(changed(nav, **changes)))
    refused(nav, p, "corrupted policy.npz", fragment)


def _with(nav, key, index, value):
    arr = nav["arrays"][key].copy()
    arr[index] = value
    return arr


@pytest.mark.parametrize("key, index, value, fragment", [
    ("action", 0, 8, "'action' of state 0 is 8, not a transition index (0..7) or a code (-3..-1)"),
    ("action", 5, -4, "'action' of state 5 is -4"),
    ("action", 22, 2 ** 31 - 1, "'action' of state 22 is 2147483647"),
    ("kind", 3, 4, "'kind' of state 3 is 4, not a state kind"),
    ("n_choices", 1, -1, "'n_choices' of state 1 is -1"),
    ("values", 2, np.nan, "'values' holds NaN"),
])
def test_out_of_range_values(nav, key, index, value, fragment):
    p = write(nav, f"range-{key}-{index}.npz", policy_zip(changed(nav, **{key: _with(nav, key, index, value)})))
    refused(nav, p, "corrupted policy.npz", fragment)


@pytest.mark.parametrize("changes, fragment", [
    ({"markings": np.full((23, 7), -1, dtype=np.int16)}, "'markings' has a negative token count"),
    ({"eta": np.array(np.nan)}, "'eta' must be a finite number > 0"),
    ({"eta": np.array(0.0)}, "'eta' must be a finite number > 0"),
    ({"params": np.array("{not json")}, "'params' is not valid JSON"),
    ({"params": np.array("[1, 2]")}, "'params' is not a JSON object"),
    ({"params": np.array("[" * 100000)}, "'params' is not valid JSON"),
    ({"iterations": np.array(-5)}, "'iterations' must be >= 0"),
    ({"places": np.array(["A", "A", "B", "C", "D", "E", "F"])}, "'places' names 'A' twice"),
    ({"format": np.array("gspnr-policy/9\r\nboo")}, "unsupported policy format 'gspnr-policy/9\\r\\nboo'"),
])
def test_bad_values(nav, changes, fragment):
    p = write(nav, f"values-{abs(hash(fragment))}.npz", policy_zip(changed(nav, **changes)))
    refused(nav, p, fragment)


def test_npy_header_too_long(nav):
    raw = b"\x93NUMPY\x02\x00" + struct.pack("<I", 1 << 30) + b"{" * 100
    p = write(nav, "longheader.npz", policy_zip(nav["arrays"], {"values": member("values.npy", raw)}))
    refused(nav, p, "'values.npy': .npy header of 1073741824 bytes")


def test_big_endian_and_fortran_order_are_fine(nav):
    arrays = changed(nav, values=nav["arrays"]["values"].astype(">f8"),
                     markings=np.asfortranarray(nav["arrays"]["markings"]))
    p = write(nav, "endian.npz", policy_zip(arrays))
    pol = load_policy(str(p))
    assert np.array_equal(pol.values, nav["arrays"]["values"])
    assert np.array_equal(pol.markings, nav["arrays"]["markings"])


def test_simulate_evaluate_execute_use_the_same_checks(nav, tmp_path):
    bad = write(nav, "bad-for-commands.npz", policy_zip(changed(nav, action=_with(nav, "action", 0, 99))))
    empty = write(nav, "empty-for-commands.npz", b"")
    for p in (bad, empty):
        out = tmp_path / "sim"
        one_error(gspnr("simulate", nav["net"], "-p", p, "--runs", "2", "--horizon", "5", "-o", out), str(p))
        assert not out.exists()
        one_error(gspnr("evaluate", nav["net"], "-p", p, "--objective", "average"), str(p))
        log = tmp_path / "run.jsonl"
        one_error(gspnr("execute", nav["net"], "-p", p, "--config", ROOT / "execution" / "navigation.yaml",
                        "--backend", "sim", "--time-scale", "0", "--log", log), str(p))
        assert not log.exists()


# --- output targets ----------------------------------------------------------------------------

def test_dev_null_stays_a_device(nav, tmp_path):
    """First on a private null device node (when root may make one), so that a regression
    replaces that one and fails here before the real /dev/null is tried."""
    targets = []
    own = tmp_path / "null"
    try:
        os.mknod(own, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        targets.append(own)
    except (OSError, AttributeError):
        pass
    targets.append(Path("/dev/null"))
    for target in targets:
        for args in (("compose", NAV, "-o", target), ("solve", nav["net"], "-o", target),
                     ("render", NAV, "-o", target, "-f", "dot")):
            r = gspnr(*args)
            assert r.exit_code == 0, r.output
            assert stat.S_ISCHR(os.stat(target).st_mode), f"{target} was replaced"
        assert not list(target.parent.glob(".null.*"))  # no temporary file beside it


def test_fifo_gets_the_bytes_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def reader():
        with open(fifo, "rb") as f:
            got.append(f.read())

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        r = gspnr("compose", NAV, "-o", fifo)
        assert r.exit_code == 0, r.output
    finally:
        t.join(10)
        if t.is_alive():  # the command never opened it: let the reader go
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            t.join(5)
    expected = gspnr("compose", NAV).stdout_bytes
    assert got == [expected]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_output_is_a_directory(tmp_path):
    for cmd in ("compose", "render"):
        line = one_error(gspnr(cmd, NAV, "-o", tmp_path), str(tmp_path))
        assert "is a directory" in line
    assert list(tmp_path.iterdir()) == []


def test_output_through_a_symlink_keeps_the_link(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old\n")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert gspnr("compose", NAV, "-o", link).exit_code == 0
    assert link.is_symlink() and real.read_text().startswith("{")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_enospc_leaves_no_file(monkeypatch, tmp_path):
    out = tmp_path / "net.json"
    out.write_text("previous\n")
    real_write = os.write
    calls = []

    def full(fd, data):
        calls.append(fd)
        if len(calls) == 1:
            return real_write(fd, bytes(data[:100]))  # a partial write, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files_mod.os, "write", full)
    line = one_error(gspnr("compose", NAV, "-o", out), str(out))
    assert line.endswith("cannot write: No space left on device")
    assert [p.name for p in tmp_path.iterdir()] == ["net.json"] and out.read_text() == "previous\n"
    new = tmp_path / "new.npz"
    calls.clear()
    one_error(gspnr("compose", NAV, "-o", new), str(new))
    assert [p.name for p in tmp_path.iterdir()] == ["net.json"]


def test_enospc_on_a_tiny_tmpfs(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4k", "tmpfs", str(mnt)], capture_output=True, check=False)
    if m.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {m.stderr.decode(errors='replace').strip()}")
    try:
        out = mnt / "net.json"
        p = run_process(["compose", NAV, "-o", out])
        assert process_error(p, str(out)).endswith("cannot write: No space left on device")
        assert list(mnt.iterdir()) == []
        (mnt / "keep.json").write_text("keep\n")
        p = run_process(["compose", NAV, "-o", mnt / "keep.json"])
        process_error(p, str(mnt / "keep.json"))
        assert [x.name for x in mnt.iterdir()] == ["keep.json"] and (mnt / "keep.json").read_text() == "keep\n"
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_stdout_full(nav):
    for args in (["compose", NAV], ["compose", NAV, "-o", "-"], ["solve", nav["net"], "-o", "-"]):
        with open("/dev/full", "wb") as full:
            p = run_process(args, stdout=full)
        line = process_error(p)
        assert line == "error: cannot write to standard output: No space left on device"
    p = run_process(["compose", NAV, "-o", "/dev/full"])
    assert process_error(p, "/dev/full").endswith("cannot write: No space left on device")


def _shortened(line: str, path) -> None:
    """The error names ``path`` by its two ends, cut in the middle (``errors.shorten_path``)."""
    from gspnr_cli.errors import shorten_path

    assert line.startswith(f"error: {shorten_path(str(path))}: ")
    assert f"…({len(str(path)):,} characters)…" in line and str(path).endswith(shorten_path(str(path))[-20:])


def test_names_too_long(nav, tmp_path):
    long_name = "n" * 300
    deep = "/".join(["d" * 200] * 25)  # past PATH_MAX
    for bad in (tmp_path / (long_name + ".yaml"), tmp_path / deep / "x.yaml"):
        line = one_error(gspnr("validate", bad))
        _shortened(line, bad)
        assert "File name too long" in line or len(bad.name) < 255
        one_error(gspnr("policy", "show", str(bad)[:-5] + ".npz"))
        one_error(gspnr("simulate", nav["net"], "-p", str(bad)[:-5] + ".npz", "--runs", "2", "--horizon", "5"))
    for bad in (tmp_path / (long_name + ".json"), tmp_path / deep / "net.json"):
        line = one_error(gspnr("compose", NAV, "-o", bad))
        _shortened(line, bad)
        assert "File name too long" in line or len(bad.name) < 255
        one_error(gspnr("solve", nav["net"], "-o", str(bad)[:-5] + ".npz"))
        one_error(gspnr("simulate", nav["net"], "-p", "random", "--runs", "2", "--horizon", "5", "-o",
                        str(bad)[:-5]))
    assert list(tmp_path.iterdir()) == []
    ok = tmp_path / ("n" * 250 + ".json")  # fits NAME_MAX: so must its temporary file
    assert gspnr("compose", NAV, "-o", ok).exit_code == 0
    assert [p.name for p in tmp_path.iterdir()] == [ok.name]


def test_non_utf8_stdin():
    data = b'kind: net\nplaces: [{name: "A\xff", tokens: 1}]\ntransitions: []\n'
    for cmd in ("validate", "compose", "info"):
        line = one_error(gspnr(cmd, "-", input=data), "<stdin>")
        assert "not UTF-8 text (byte 28)" in line
        p = run_process([cmd, "-"], input=data)
        assert "not UTF-8 text (byte 28)" in process_error(p, "<stdin>")
    good = Path(NAV).read_text(encoding="utf-8").replace("../maps/", str(ROOT / "maps") + "/")
    assert gspnr("validate", "-", input=good.encode()).exit_code == 0, "valid UTF-8 on stdin still works"


@pytest.mark.parametrize("marking, fragment", [
    ("L1=" + str(10 ** 30), "--marking: 'L1': token count too large"),
    ("L1=" + "9" * 5000, "--marking: 'L1': token count too large"),
    ("L1=9223372036854775808", "token count too large"),
    ("L1=-" + "9" * 5000, "--marking: 'L1': token count must be >= 0"),
    ("L1=x", "--marking: 'L1=x': token count must be an integer"),
])
def test_marking_overflow(nav, marking, fragment):
    assert fragment in one_error(gspnr("policy", "query", nav["policy"], "--marking", marking))
