"""The exploration kernels (gspnr_cli/planning/explore_kernels.py): their interpreted and
compiled forms give the same state space and MDP, bit for bit, on medium models (run in
subprocesses, GSPNR_JIT=never vs always), and the small model explored by ``gspnr solve``
does not import numba."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import hashlib, json, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
from explore_families import fms_net, parallel_net
from grid_family import grid_net
from gspnr_cli.planning.mdp import build_mdp
from gspnr_cli.planning.reachability import explore
out = {{}}
for name, net, wait in (("fms3", fms_net(3), True), ("parallel6x4", parallel_net(6, 4), False),
                        ("grid3x2", grid_net(3, 2), True)):
    ss = explore(net, allow_wait=wait)
    mdp = build_mdp(ss)
    h = hashlib.sha256()
    for a in (ss.markings, ss.kind, ss.src, ss.trans, ss.dst, ss.mult, ss.flag, ss.parent,
              mdp.P.data, mdp.P.indices, mdp.P.indptr, mdp.reward, mdp.duration, mdp.code):
        h.update(str(a.dtype).encode()); h.update(a.tobytes())
    out[name] = [ss.n_states, h.hexdigest()]
out["numba"] = "numba" in sys.modules
print(json.dumps(out))
"""


def _run(mode: str) -> dict:
    env = dict(os.environ, GSPNR_JIT=mode)
    code = SCRIPT.format(root=str(ROOT), bench=str(ROOT / "bench"))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_interpreted_and_compiled_exploration_agree():
    never, always = _run("never"), _run("always")
    assert not never.pop("numba") and always.pop("numba")
    assert never == always
    assert never["fms3"][0] > 4000 and never["parallel6x4"][0] > 2000


def test_small_model_does_not_import_numba():
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
            "from gspnr_cli.io import load_net\n"
            "from gspnr_cli.planning.reachability import explore\n"
            "from gspnr_cli.planning.mdp import build_mdp\n"
            f"build_mdp(explore(load_net({str(ROOT / 'models/navigation.yaml')!r}), allow_wait=True))\n"
            "print('numba' in sys.modules)")
    env = dict(os.environ, GSPNR_JIT="auto")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "False"
