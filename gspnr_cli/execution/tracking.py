"""Where a run is in the model: the kind of the current marking, its timed transitions, its
choices, read from the state space when there is one, else computed from the net's arrays.

The executor keeps the marking itself; a tracker answers questions about it:

- :class:`NetTracker` (no state space: nets too large to enumerate, planner files): everything
  from the marking, as the net-level engine computes it (:mod:`gspnr_cli.planning.net_step`):
  a marking is *vanishing* when an immediate transition is enabled, else *tangible* when a timed
  one is, else *dead*; the timed transitions of a tangible marking (or of a vanishing one the
  team waits in) race with ``min(enabling degree, servers)``; a decision's choices are the enabled
  immediate transitions of the top priority.
- :class:`SpaceTracker`: the state index of the marking and the edges of that state (a fired
  transition follows its edge; a wait follows the wait copy's edges); a marking the state space
  does not hold (index -1) is answered as :class:`NetTracker` does.

:func:`check_net` refuses nets whose firings do not say which robot goes where.
"""

from __future__ import annotations

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import INFINITE, RANDOM, ROBOT, TIMED, Net
from gspnr_cli.planning import net_step as ns
from gspnr_cli.planning.reachability import DEAD, FIRE, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace, find_marking

__all__ = ["NetTracker", "SpaceTracker", "check_net", "csr_rows"]


def csr_rows(m) -> list[tuple[np.ndarray, np.ndarray]]:
    """(columns, weights) of each row of a CSR matrix."""
    return [(m.indices[m.indptr[i]:m.indptr[i + 1]].astype(np.int64), m.data[m.indptr[i]:m.indptr[i + 1]].astype(np.int64))
            for i in range(m.shape[0])]


def check_net(net: Net, ss: StateSpace | None) -> None:
    """Refuse a net in which firing a transition does not say which robot goes where.

    Every transition that can fire (every transition, without a state space) must keep the
    robots of each class (as many robot tokens of the class in as out) and put them into at
    most one output place per class."""
    pre, post = csr_rows(net.pre), csr_rows(net.post)
    cls = np.array(net.place_class, dtype=object)
    fired = np.unique(ss.trans).tolist() if ss is not None else range(net.n_transitions)
    for t in fired:
        ins: dict[str, int] = {}
        outs: dict[str, list[int]] = {}
        for p, w in zip(*pre[t]):
            if net.role[p] == ROBOT:
                ins[cls[p]] = ins.get(cls[p], 0) + int(w)
        for p, w in zip(*post[t]):
            if net.role[p] == ROBOT:
                outs.setdefault(cls[p], []).append(int(p))
                ins.setdefault(cls[p], 0)
        name = net.transitions[t]
        for c, n_in in ins.items():
            places = outs.get(c, [])
            n_out = sum(int(w) for p, w in zip(*post[t]) if p in places)
            if n_in != n_out:
                raise GspnrError(f"transition '{name}' takes {n_in} and gives {n_out} robot token(s) of class "
                                 f"'{c}': robots cannot appear or vanish (make counter places resources, "
                                 f"named 'r.*' or role: resource)")
            if len(places) > 1:
                raise GspnrError(f"transition '{name}' moves {c} robots into {len(places)} places "
                                 f"({', '.join(net.places[p] for p in places)}): which robot goes where "
                                 f"is ambiguous")


class NetTracker:
    """Answers from the marking and the net's arrays alone (see the module docstring); every
    state index is -1."""

    has_states = False

    def __init__(self, net: Net, allow_wait: bool = False):
        self.net = net
        self.tables = ns.net_tables(net, allow_wait)

    def locate(self, m: np.ndarray) -> int:
        """The state index of marking ``m``: -1 (there are no states)."""
        return -1

    def follow(self, s: int, t: int, waiting: bool, m: np.ndarray) -> int:
        """The state index after ``t`` fired from state ``s`` into marking ``m`` (waiting: from the
        wait copy)."""
        return -1

    def kind(self, s: int, m: np.ndarray) -> int:
        """``VANISHING``, ``TANGIBLE`` or ``DEAD`` for marking ``m``."""
        ts, _ = ns.enabled(self.tables, m)
        if (self.net.kind[ts] != TIMED).any():
            return VANISHING
        return TANGIBLE if len(ts) else DEAD

    def degrees(self, s: int, waiting: bool, m: np.ndarray) -> dict[int, int]:
        """Timed transition -> ``min(enabling degree, servers)`` of those that race in ``m`` (none in
        a vanishing marking unless the team waits there)."""
        if not waiting and self.kind(s, m) == VANISHING:
            return {}
        return self._marking_degrees(m)

    def _marking_degrees(self, m: np.ndarray) -> dict[int, int]:
        ts, deg = ns.enabled(self.tables, m)
        sel = self.net.kind[ts] == TIMED
        out = {}
        for t, d in zip(ts[sel].tolist(), deg[sel].tolist()):
            k = int(self.net.servers[t])
            out[t] = d if k == INFINITE else min(d, k)
        return out

    def switch_candidates(self, s: int, m: np.ndarray) -> np.ndarray:
        """The random transitions a random switch in ``m`` chooses among (by weight)."""
        ts, _ = ns.enabled(self.tables, m)
        imm = ts[self.net.kind[ts] != TIMED]
        if not len(imm):
            return imm.astype(np.int64)
        top = imm[self.net.priority[imm] == self.net.priority[imm].max()]
        return top[self.net.kind[top] == RANDOM].astype(np.int64)

    def choices(self, m: np.ndarray) -> list[int]:
        """The choice codes of a decision in ``m`` (:func:`gspnr_cli.planning.net_step.choices`)."""
        return ns.choices(self.tables, m)


class SpaceTracker(NetTracker):
    """Follows the state space's edges (see the module docstring)."""

    has_states = True

    def __init__(self, net: Net, ss: StateSpace):
        super().__init__(net)
        self.ss = ss
        # edges are sorted by source: the edges of state s are edge_start[s]:edge_start[s + 1]
        self.edge_start = np.searchsorted(ss.src, np.arange(ss.n_states + 1))

    def locate(self, m: np.ndarray) -> int:
        """The state index of marking ``m`` (-1 if the model never reaches it)."""
        return find_marking(self.ss, m)

    def follow(self, s: int, t: int, waiting: bool, m: np.ndarray) -> int:
        """The destination of the edge ``s --t-->`` (a wait copy's when waiting) if it holds
        marking ``m``, else the index of ``m`` (a marking off the edge: rare)."""
        nxt = -1
        if s >= 0:
            lo, hi = int(self.edge_start[s]), int(self.edge_start[s + 1])
            flag = WAIT_FIRE if waiting else FIRE
            hit = np.flatnonzero((self.ss.trans[lo:hi] == t) & (self.ss.flag[lo:hi] == flag))
            nxt = int(self.ss.dst[lo + hit[0]]) if len(hit) else -1
        if nxt < 0 or not np.array_equal(self.ss.markings[nxt], m):
            nxt = self.locate(m)
        return nxt

    def kind(self, s: int, m: np.ndarray) -> int:
        return int(self.ss.kind[s]) if s >= 0 else super().kind(s, m)

    def degrees(self, s: int, waiting: bool, m: np.ndarray) -> dict[int, int]:
        """The timed edges of state ``s`` (its wait copy's when waiting); off the state space, or
        waiting where this exploration has no wait copy, from the marking."""
        if s < 0:
            return super().degrees(s, waiting, m)
        ss = self.ss
        lo, hi = int(self.edge_start[s]), int(self.edge_start[s + 1])
        flag = WAIT_FIRE if waiting and ss.kind[s] == VANISHING else FIRE
        if waiting and flag == FIRE:
            return self._marking_degrees(m)
        trans, mult, fl = ss.trans[lo:hi], ss.mult[lo:hi], ss.flag[lo:hi]
        sel = (fl == flag) & (self.net.kind[trans] == TIMED)
        return dict(zip(trans[sel].tolist(), mult[sel].tolist()))

    def switch_candidates(self, s: int, m: np.ndarray) -> np.ndarray:
        if s < 0:
            return super().switch_candidates(s, m)
        lo, hi = int(self.edge_start[s]), int(self.edge_start[s + 1])
        sel = (self.ss.flag[lo:hi] == FIRE) & (self.net.kind[self.ss.trans[lo:hi]] == RANDOM)
        return self.ss.trans[lo:hi][sel].astype(np.int64)
