"""What a first ``gspnr solve`` loads (issue 25): small and mid-size models are solved without
numba (its start, ~0.4 s, costs more than their whole solve interpreted) and without
``scipy.sparse.linalg`` / ``csgraph`` (0.1 s; no linear system, no trap); a 10^5-marking model
loads numba early in its exploration. The long-run average and a discount per unit of time
(``--discount-rate``, ``--half-life``) of mid-size models run without numba too. Each solve runs
in a fresh process, as a user's does; the policies are the same as with every kernel compiled."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

_PROBE = '''
import json, sys
sys.argv = ["gspnr", "solve", sys.argv[1], "-o", sys.argv[2], *sys.argv[3:]]
from gspnr_cli.cli import main
try:
    main()
except SystemExit as e:
    code = e.code
watch = ("numba", "scipy.sparse.linalg", "scipy.sparse.csgraph", "scipy.linalg")
print(json.dumps({m: m in sys.modules for m in watch}), file=sys.stderr)
'''


def _solve_in_fresh_process(root, tmp_path, model: str, jit: str | None = None,
                            flags: tuple = ()) -> tuple[dict, np.lib.npyio.NpzFile]:
    env = {k: v for k, v in os.environ.items() if k != "GSPNR_JIT"}
    if jit is not None:
        env["GSPNR_JIT"] = jit
    out = tmp_path / f"{model}-{jit}-{len(flags)}.npz"
    proc = subprocess.run([sys.executable, "-c", _PROBE, f"models/{model}.yaml", str(out), *flags], cwd=root, env=env,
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


@pytest.mark.parametrize("model", ["cleaning_rooms", "inspection_team"])
@pytest.mark.parametrize("flags", [("--objective", "average"), ("--discount-rate", "0.01"), ("--half-life", "20")])
def test_mid_size_models_solve_average_and_time_discounted_without_numba(root, tmp_path, model, flags):
    """The long-run average (``make demo``'s first solve) and a discount per unit of time run
    their sweeps by numpy too (the average's quotient is solved by sparse LU: its linear algebra
    is loaded); the policy file is the same as with every kernel compiled."""
    loaded, policy = _solve_in_fresh_process(root, tmp_path, model, flags=flags)
    assert loaded["numba"] is False
    if flags[0] != "--objective":
        assert not any(loaded.values())
    _, compiled = _solve_in_fresh_process(root, tmp_path, model, jit="always", flags=flags)
    assert sorted(policy.files) == sorted(compiled.files)
    for key in policy.files:
        assert policy[key].tobytes() == compiled[key].tobytes(), key
