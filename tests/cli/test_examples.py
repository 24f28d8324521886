"""The shipped examples compose to the nets counted by hand."""

from __future__ import annotations

from gspnr_cli.io import load_net
from gspnr_cli.model.net import ACTION, RANDOM, TIMED


def _kinds(net):
    return {k: int((net.kind == v).sum()) for k, v in (("action", ACTION), ("random", RANDOM), ("timed", TIMED))}


def test_figure1_composed_equals_manual(root):
    composed = load_net(str(root / "models/navigation.yaml"))
    manual = load_net(str(root / "models/navigation_manual.yaml"))
    assert composed.net_id == manual.net_id
    assert composed.places == ("L1", "L2", "L3", "NavigatingL1-L2", "NavigatingL1-L3",
                               "NavigatingL2-L1", "NavigatingL3-L1")
    assert composed.transitions == ("ArrivedL1-L2", "ArrivedL1-L3", "ArrivedL2-L1", "ArrivedL3-L1",
                                    "GoL1-L2", "GoL1-L3", "GoL2-L1", "GoL3-L1")
    rate = dict(zip(composed.transitions, composed.rate.tolist()))
    assert rate["ArrivedL1-L3"] == 0.1 and rate["ArrivedL3-L1"] == 0.1
    assert rate["ArrivedL1-L2"] == 0.05 and rate["ArrivedL2-L1"] == 0.05
    assert _kinds(composed) == {"action": 4, "random": 0, "timed": 4}
    assert composed.pre.nnz == 8 and composed.post.nnz == 8 and composed.inhibit.nnz == 0
    assert dict(zip(composed.places, composed.initial.tolist()))["L1"] == 2
    assert int(composed.initial.sum()) == 2
    pr = dict(zip(composed.places, composed.place_reward.tolist()))
    assert pr["NavigatingL1-L3"] == 1.0 and sum(pr.values()) == 1.0
    tr = dict(zip(composed.transitions, composed.transition_reward.tolist()))
    assert tr["GoL1-L3"] == 5.0 and sum(tr.values()) == 5.0
    # each Go moves a robot from its location to the navigating place
    g = composed.transition_index["GoL1-L3"]
    assert composed.incidence[g].toarray().ravel().tolist() == [-1, 0, 0, 0, 1, 0, 0]
