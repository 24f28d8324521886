"""What a first ``gspnr solve`` loads (issue 25): small and mid-size models are solved without
numba (its start, ~0.4 s, costs more than their whole solve interpreted) and without
``scipy.sparse.linalg`` / ``csgraph`` (0.1 s; no linear system, no trap); a 10^5-marking model
loads numba early in its exploration. Each solve runs in a fresh process, as a user's does; the
policies are the same as with every kernel compiled."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

_PROBE = '''
import json, sys
sys.argv = ["gspnr", "solve", sys.argv[1], "-o", sys.argv[2]]
from gspnr_cli.cli import main
try:
    main()
except SystemExit as e:
    code = e.code
watch = ("numba", "scipy.sparse.linalg", "scipy.sparse.csgraph", "scipy.linalg")
print(json.dumps({m: m in sys.modules for m in watch}), file=sys.stderr)
'''


def _solve_in_fresh_process(root, tmp_path, model: str, jit: str | None = None) -> tuple[dict, np.lib.npyio.NpzFile]:
    env = {k: v for k, v in os.environ.items() if k != "GSPNR_JIT"}
    if jit is not None:
        env["GSPNR_JIT"] = jit
    out = tmp_path / f"{model}-{jit}.npz"
    proc = subprocess.run([sys.executable, "-c", _PROBE, f"models/{model}.yaml", str(out)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    loaded = json.loads(proc.stderr.strip().splitlines()[-1])
    return loaded, np.load(out)


@pytest.mark.parametrize("model", ["navigation", "cleaning", "cleaning_rooms", "inspection_team"])
def test_small_and_mid_size_models_solve_without_numba_or_linear_algebra(root, tmp_path, model):
    loaded, policy = _solve_in_fresh_process(root, tmp_path, model)
    assert loaded == {"numba": False, "scipy.sparse.linalg": False, "scipy.sparse.csgraph": False,
                      "scipy.linalg": False}
    _, compiled = _solve_in_fresh_process(root, tmp_path, model, jit="always")
    for key in ("values", "action", "kind", "markings", "iterations", "bound"):
        assert policy[key].tobytes() == compiled[key].tobytes(), key


def test_a_large_model_loads_numba(root, tmp_path):
    loaded, _ = _solve_in_fresh_process(root, tmp_path, "solar_farm")
    assert loaded["numba"] is True
