"""The untimed net of the seed paper's MOPN baseline, and projecting its policy onto the timed MDP.

:func:`untimed` turns every timed transition into a ``random`` immediate one with weight equal
to its rate, at a priority below every original immediate transition, and drops the place
rewards (which accrue per unit of time, and the untimed net has no time). Transition rewards
stay. The servers of a timed transition are dropped as well: a random transition fires once,
whatever its enabling degree (the MATLAB GSPNR toolbox's single-server reading).

Why the policy always projects (``docs/rules.md``): original immediate transitions keep their
relative priorities and pre-empt the converted ones, exactly as they pre-empt timed
transitions in the timed net. So a marking is vanishing in the timed net iff it enables an
original immediate transition, and then the untimed net offers the same choices there (the
converted transitions are pre-empted); a tangible marking of the timed net becomes a marking
whose only choice is one random switch over the same enabled transitions (weights > 0), which
leads to the same successor markings; dead markings stay dead. Hence both nets reach the
same markings and every decision marking of the timed MDP has the same choices in the
untimed MDP. Not with ``--allow-wait``: the wait action lets timed transitions fire from
vanishing markings, which reaches markings the untimed net never reaches.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gspnr_cli.planning.mdp import MDP
from gspnr_cli.model.net import INFINITE, RANDOM, TIMED, Net
from gspnr_cli.planning.reachability import VANISHING, StateSpace
from gspnr_cli.planning.solvers import Solution

__all__ = ["untimed", "project"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def untimed(net: Net) -> Net:
    """The MOPN version of ``net``: timed -> random (weight = rate) at priority 1, original
    immediate priorities + 1, place rewards dropped, transition rewards kept."""
    timed = net.kind == TIMED
    return replace(
        net,
        kind=_frozen(np.where(timed, RANDOM, net.kind).astype(np.uint8)),
        rate=_frozen(np.full(net.n_transitions, np.nan)),
        weight=_frozen(np.where(timed, net.rate, net.weight).astype(np.float64)),
        servers=_frozen(np.full(net.n_transitions, INFINITE, dtype=np.int64)),
        priority=_frozen(np.where(timed, 1, net.priority + 1).astype(np.int64)),
        place_reward=_frozen(np.zeros(net.n_places)),
        place_reward_per_token=_frozen(np.zeros(net.n_places)),
        name=f"{net.name} (untimed)" if net.name else "untimed",
        provenance={**dict(net.provenance), "untimed_of": net.net_id},
    )


def _marking_index(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each row of ``a``, the index of the equal row of ``b`` (-1 when none)."""
    A = np.ascontiguousarray(a, dtype=np.int64)
    B = np.ascontiguousarray(b, dtype=np.int64)
    both = np.concatenate([B, A])
    _, inv = np.unique(both, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    where = np.full(int(inv.max()) + 1 if len(inv) else 0, -1, dtype=np.int64)
    where[inv[:len(B)]] = np.arange(len(B))
    return where[inv[len(B):]]


def project(ss: StateSpace, mdp: MDP, uss: StateSpace, umdp: MDP, usol: Solution) -> Solution:
    """The untimed solution ``usol`` (on ``uss``/``umdp``) as a solution over the timed ``mdp``.

    In each timed decision state (a vanishing marking with several choices) the choice with the
    code the untimed policy picks in the same marking; elsewhere the state's only choice. The
    values are the untimed MDP's values of the same marking.
    """
    u_of = _marking_index(ss.markings, uss.markings)
    if (u_of < 0).any():
        raise RuntimeError("untimed projection: a timed marking is not reachable in the untimed net")
    # untimed markings are states 0..N-1 of the untimed MDP (no wait copies: nothing is timed)
    u_code = umdp.code[usol.choice[:umdp.n_markings]]
    counts = np.diff(mdp.row_start)
    cs = mdp.choice_state
    m_of = mdp.marking
    decide = (counts > 1) & (mdp.state_kind == VANISHING)
    target = np.where(decide, u_code[u_of[m_of]], 0)
    match = np.where(decide[cs], mdp.code == target[cs], counts[cs] == 1)
    hits = np.bincount(cs[match], minlength=mdp.n_states)
    if len(hits) and (hits.min() != 1 or hits.max() != 1):
        raise RuntimeError("untimed projection: an untimed choice is not a choice of the timed state")
    choice = np.flatnonzero(match)
    values = np.asarray(usol.values, dtype=np.float64)[u_of[m_of]]
    return Solution(values=values, choice=choice, iterations=usol.iterations, bound=usol.bound,
                    objective=usol.objective, method=usol.method, maximize=usol.maximize,
                    params={**usol.params, "untimed": True}, converged=usol.converged)
