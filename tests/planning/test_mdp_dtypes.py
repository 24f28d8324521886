"""The MDP's per-state and per-choice arrays are as narrow as their values allow (``MDP``'s
field comments), and durations are the ``timed`` mask times ``1 / eta``."""

from __future__ import annotations

import numpy as np

from gspnr_cli.model.net import ArcDef, PlaceDef, TransitionDef, build_net
from gspnr_cli.planning.mdp import STAY, WAIT, build_mdp
from gspnr_cli.planning.reachability import DEAD, TANGIBLE, explore


def net_of(places, transitions, arcs):
    return build_net([PlaceDef(n, k) for n, k in places], transitions, [ArcDef(*a) for a in arcs])


def choose_one_of(T: int):
    """One robot picks one of ``T`` actions, then a timed step ends in a dead marking."""
    trans = [TransitionDef(f"a{j}", "action") for j in range(T)] + [TransitionDef("work", "timed", rate=2.0)]
    arcs = [("idle", f"a{j}", "in") for j in range(T)] + [("busy", f"a{j}", "out") for j in range(T)]
    return net_of([("idle", 1), ("busy", 0), ("done", 0)], trans, arcs + [("busy", "work", "in"), ("done", "work", "out")])


def test_narrow_arrays_and_durations():
    mdp = build_mdp(explore(choose_one_of(5), allow_wait=True))
    assert (mdp.row_start.dtype, mdp.code.dtype, mdp.marking.dtype, mdp.timed.dtype) == \
        (np.int32, np.int16, np.int32, np.bool_)
    assert mdp.code[:5].tolist() == [0, 1, 2, 3, 4]  # the vanishing start: one choice per action
    kind = mdp.state_kind[mdp.choice_state]
    assert mdp.timed.tolist() == ((kind == TANGIBLE) | (kind == DEAD)).tolist()
    assert mdp.duration.tolist() == [1.0 / mdp.eta if t else 0.0 for t in mdp.timed]
    rows = np.array([0, len(mdp.timed) - 1])
    assert mdp.durations(rows).tolist() == mdp.duration[rows].tolist()
    assert mdp.code[-1] == STAY and WAIT not in mdp.code[:5]


def test_codes_widen_with_the_transitions():
    for T, dtype in ((32766, np.int16), (32768, np.int32)):
        mdp = build_mdp(explore(choose_one_of(T)))
        assert mdp.code.dtype == dtype, T
        assert mdp.code[:T].tolist() == list(range(T))


def test_place_reward_rates_against_numpy(monkeypatch):
    """Place-reward rates per marking equal numpy's products (to rounding), compiled and
    interpreted bit for bit, with token rewards, marked rewards, both or neither."""
    from gspnr_cli.planning import mdp as mdp_mod

    rng = np.random.default_rng(5)
    markings = rng.integers(0, 4, size=(3_000, 40), dtype=np.uint8)
    per_marked, per_token = rng.normal(size=40), rng.normal(size=40)
    per_marked[::3] = 0.0
    per_token[1::4] = 0.0
    zero = np.zeros(40)
    for pm, pt in ((per_marked, per_token), (per_marked, zero), (zero, per_token), (zero, zero)):
        want = (markings > 0) @ pm + markings.astype(np.float64) @ pt
        out = []
        for mode in ("always", "never"):
            monkeypatch.setenv("GSPNR_JIT", mode)
            out.append(mdp_mod._place_reward_rate(markings, pm, pt))
        assert out[0].tobytes() == out[1].tobytes()
        np.testing.assert_allclose(out[0], want, rtol=1e-12, atol=1e-12)
