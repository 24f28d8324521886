"""The policy.npz written faster (issue 25): integer and text entries deflated at
``COMPRESS_LEVEL``, floating-point ones stored; still the same bytes for the same policy, read
back to the same arrays by gspnr's reader and by numpy's."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from gspnr_cli.planning import policy_file as PF

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def policies():
    from gspnr_cli.io import load_net
    from gspnr_cli.planning.planner import solve

    net = load_net(str(ROOT / "models/navigation.yaml"))
    plain = solve(net).policy
    timed = solve(net, "probability", until="L3 >= 1", within=20.0).policy  # with its float schedule
    return plain, timed


def test_writing_is_deterministic_and_reads_back_the_same(policies, tmp_path):
    for p in policies:
        data = PF.to_bytes(p)
        assert PF.to_bytes(p) == data
        path = tmp_path / "p.npz"
        path.write_bytes(data)
        q = PF.load(str(path))
        for key in ("markings", "kind", "action", "values", "n_choices"):
            assert getattr(q, key).tobytes() == getattr(p, key).astype(getattr(q, key).dtype).tobytes(), key
        with np.load(path) as z:  # numpy's own reader
            assert z["values"].tobytes() == p.values.astype(np.float64).tobytes()
            assert np.array_equal(z["markings"], p.markings)


def test_floats_are_stored_and_the_rest_deflated(policies):
    for p in policies:
        with zipfile.ZipFile(io.BytesIO(PF.to_bytes(p))) as zf:
            for info in zf.infolist():
                kind = np.lib.format.read_array(zf.open(info)).dtype.kind
                expected = zipfile.ZIP_STORED if kind == "f" else zipfile.ZIP_DEFLATED
                assert info.compress_type == expected, info.filename
    assert 1 <= PF.COMPRESS_LEVEL <= 9
