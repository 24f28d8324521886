"""The ``policy.npz`` artifact (format ``gspnr-policy/1``): a numpy npz, byte-identical for
identical inputs (zip entries in a fixed order with a fixed timestamp).

Arrays: ``markings`` (states x places, smallest unsigned dtype), ``kind``, ``action``,
``values``, ``n_choices``, ``places``, ``transitions``; scalars stored as 0-d arrays:
``format``, ``net_id``, ``objective``, ``params`` (JSON), ``eta``, ``iterations``, ``bound``,
``solver``.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.policy import FORMAT, Policy

_FIXED_TIME = (1980, 1, 1, 0, 0, 0)


def _smallest(markings: np.ndarray) -> np.ndarray:
    top = int(markings.max()) if markings.size else 0
    for dt in (np.uint8, np.uint16, np.uint32, np.uint64):
        if top <= np.iinfo(dt).max:
            return markings.astype(dt)
    raise ValueError("marking too large")  # pragma: no cover


def to_bytes(p: Policy) -> bytes:
    arrays = {
        "format": np.array(FORMAT),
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
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(name + ".npy", date_time=_FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            data = io.BytesIO()
            np.lib.format.write_array(data, np.require(arr, requirements="C"), allow_pickle=False)
            zf.writestr(info, data.getvalue(), compresslevel=6)
    return buf.getvalue()


def load(path: str) -> Policy:
    """Read a policy.npz, refusing other formats with a clear message."""
    name = path
    if path != "-" and not Path(path).exists():
        raise GspnrError("no such file", path)
    try:
        src = io.BytesIO(__import__("sys").stdin.buffer.read()) if path == "-" else path
        with np.load(src, allow_pickle=False) as z:
            files = set(z.files)
            if "format" not in files:
                raise GspnrError("not a gspnr policy.npz (no 'format' entry)", name)
            fmt = str(z["format"])
            if fmt != FORMAT:
                raise GspnrError(f"unsupported policy format '{fmt}' (this gspnr reads {FORMAT})", name)
            need = {"net_id", "objective", "params", "markings", "kind", "action", "values", "n_choices",
                    "places", "transitions", "eta", "iterations", "bound", "solver"}
            missing = sorted(need - files)
            if missing:
                raise GspnrError(f"corrupted policy.npz: missing {', '.join(missing)}", name)
            return Policy(markings=z["markings"], kind=z["kind"], action=z["action"], values=z["values"],
                          n_choices=z["n_choices"], places=tuple(str(x) for x in z["places"]),
                          transitions=tuple(str(x) for x in z["transitions"]), net_id=str(z["net_id"]),
                          objective=str(z["objective"]), params=json.loads(str(z["params"])),
                          eta=float(z["eta"]), iterations=int(z["iterations"]), bound=float(z["bound"]),
                          solver=str(z["solver"]))
    except GspnrError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, KeyError) as exc:
        raise GspnrError(f"not a readable policy.npz: {exc}", name) from None
