"""The state space's arrays are as small as their values allow, decided per net (StateSpace's
docstring), and everything built from them is the same as from the wide arrays."""

from __future__ import annotations

import dataclasses

import numpy as np

from gspnr_cli.model.net import ArcDef, PlaceDef, TransitionDef, build_net
from gspnr_cli.planning.mdp import build_mdp, max_exit_rate
from gspnr_cli.planning.reachability import explore


def net_of(places, transitions, arcs):
    return build_net([PlaceDef(n, k) for n, k in places], transitions, [ArcDef(*a) for a in arcs])


def _wide(ss):
    """The state space with the edge and parent arrays in the wide dtypes of old."""
    return dataclasses.replace(ss, trans=ss.trans.astype(np.int32), mult=ss.mult.astype(np.int32),
                               parent=ss.parent.astype(np.int64))


def _same_mdp(ss):
    a, b = build_mdp(ss), build_mdp(_wide(ss))
    for k in ("row_start", "reward", "duration", "code", "state_kind", "marking"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), k
    for k in ("data", "indices", "indptr"):
        x, y = getattr(a.P, k), getattr(b.P, k)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), k
    assert a.eta == b.eta and max_exit_rate(ss) == max_exit_rate(_wide(ss))


def test_small_net_small_dtypes():
    net = net_of([("a", 2), ("b", 0)],
                 [TransitionDef("go", "timed", rate=1.0, servers=2), TransitionDef("back", "action")],
                 [("a", "go", "in"), ("b", "go", "out"), ("b", "back", "in"), ("a", "back", "out")])
    ss = explore(net, allow_wait=True)
    assert (ss.trans.dtype, ss.mult.dtype, ss.parent.dtype) == (np.int16, np.uint8, np.int32)
    assert (ss.src.dtype, ss.dst.dtype, ss.flag.dtype, ss.kind.dtype) == (np.int32, np.int32, np.uint8, np.uint8)
    assert ss.parent[0] == -1 and ss.mult.max() == 2
    _same_mdp(ss)


def test_multiplicity_beyond_8_bits_widens_during_exploration():
    """A counter grows by 3 up to 258 tokens; an infinite-server self-loop on it fires with
    multiplicity = the count: from 8 bits (the first markings) to 16 on the way."""
    net = net_of([("count", 0), ("robot", 1)],
                 [TransitionDef("tick", "timed", rate=1.0), TransitionDef("drain", "timed", rate=0.5)],
                 [("robot", "tick", "in"), ("robot", "tick", "out"), ("count", "tick", "out", 3),
                  ("count", "tick", "inhibitor", 256), ("count", "drain", "in"), ("count", "drain", "out")])
    ss = explore(net)
    drain = net.transitions.index("drain")
    assert ss.mult.dtype == np.uint16
    assert ss.mult[ss.trans == drain].tolist() == list(range(3, 259, 3))
    _same_mdp(ss)


def test_loose_bound_narrowed_to_the_largest_multiplicity():
    """300 tokens but one server: the multiplicities are 1 (uint8), whatever the bound."""
    net = net_of([("a", 300)], [TransitionDef("t", "timed", rate=1.0, servers=1)], [("a", "t", "in")])
    ss = explore(net)
    assert ss.mult.dtype == np.uint8 and set(ss.mult.tolist()) == {1}
    assert ss.markings.dtype == np.uint16


def test_many_transitions_keep_a_wide_trans():
    for T, dtype in ((128, np.int16), (129, np.int16), (32768, np.int16), (32769, np.int32)):
        net = net_of([("p", 1)], [TransitionDef(f"t{j}", "timed", rate=1.0 + j) for j in range(T)],
                     [("p", f"t{j}", "in") for j in range(T)] + [("p", f"t{j}", "out") for j in range(T)])
        ss = explore(net)
        assert ss.trans.dtype == dtype, T
        assert ss.trans.tolist() == list(range(T))
        if T == 129:
            _same_mdp(ss)
