"""The equivalent MDP of a GSPNR state space (docs/semantics.md section 5).

Row groups, as in Storm's sparse models: the choices of state ``s`` are rows
``row_start[s] : row_start[s+1]`` of the ``choices x states`` CSR matrix ``P``; each choice has
a reward, a duration (``1/eta`` for uniformized timed steps, 0 for immediate ones) and a
code: a transition index (an action transition), ``RANDOM_SWITCH``, ``WAIT`` or ``STAY``
(absorbing dead marking). Choices of a state are ordered: actions by transition index,
the random switch, then wait.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gspnr_cli.errors import GspnrError
from gspnr_cli.net import ACTION, RANDOM
from gspnr_cli.reachability import DEAD, FIRE, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace

RANDOM_SWITCH, WAIT, STAY = -1, -2, -3
WAIT_COPY = 3  # state kind of the copy state entered by the wait action
CODE_NAMES = {RANDOM_SWITCH: "random switch", WAIT: "wait", STAY: "stay (dead)"}


@dataclass(frozen=True, eq=False)
class MDP:
    """A finite MDP in row-group CSR form; state ``i < n_markings`` is marking ``i``."""

    P: sp.csr_matrix
    row_start: np.ndarray  # (n_states + 1,)
    reward: np.ndarray  # per choice
    duration: np.ndarray  # per choice: model time a choice takes (1/eta or 0)
    code: np.ndarray  # per choice
    state_kind: np.ndarray  # per state: TANGIBLE, VANISHING, DEAD, WAIT_COPY
    marking: np.ndarray  # per state: index of its marking in the state space
    eta: float
    n_markings: int

    @property
    def n_states(self) -> int:
        return len(self.row_start) - 1

    @property
    def n_choices(self) -> int:
        return int(self.P.shape[0])

    @property
    def choice_state(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_states), np.diff(self.row_start))

    @property
    def decision_states(self) -> np.ndarray:
        return np.flatnonzero(np.diff(self.row_start) > 1)


def max_exit_rate(ss: StateSpace) -> float:
    net = ss.net
    timed_edge = (ss.flag == WAIT_FIRE) | ((ss.flag == FIRE) & (ss.kind[ss.src] == TANGIBLE))
    if not timed_edge.any():
        return 0.0
    rates = net.rate[ss.trans[timed_edge]] * ss.mult[timed_edge]
    # exit rates per (state, flag): wait copies and tangible states are distinct sources
    key = ss.src[timed_edge].astype(np.int64) * 2 + ss.flag[timed_edge]
    uniq, inv = np.unique(key, return_inverse=True)
    return float(np.bincount(inv, weights=rates).max())


def _place_reward_rate(markings: np.ndarray, per_marked: np.ndarray, per_token: np.ndarray) -> np.ndarray:
    """Reward per unit of time earned by place rewards in each marking (only rewarded columns
    are read: no float copy of the whole marking matrix)."""
    rate = np.zeros(markings.shape[0])
    for j in np.flatnonzero((per_marked != 0) | (per_token != 0)):
        col = markings[:, j]
        if per_marked[j]:
            rate += (col > 0) * per_marked[j]
        if per_token[j]:
            rate += col * per_token[j]
    return rate


def build_mdp(ss: StateSpace, eta: float | None = None) -> MDP:
    """The uniformized MDP of a state space (eta default: max exit rate + 1)."""
    net = ss.net
    N = ss.n_states
    top = max_exit_rate(ss)
    if eta is None:
        eta = top + 1.0
    elif not eta > top:
        raise GspnrError(f"--eta {eta:g} must exceed the maximal exit rate {top:g}")
    src, trans, dst, flag = ss.src.astype(np.int64), ss.trans.astype(np.int64), ss.dst.astype(np.int64), ss.flag
    kind = ss.kind
    src_kind = kind[src]
    rate = net.rate[trans] * ss.mult  # nan for immediate edges
    treward = net.transition_reward[trans]
    place_rate = _place_reward_rate(ss.markings, net.place_reward, net.place_reward_per_token)

    # wait copies
    wait_e = flag == WAIT_FIRE
    wait_src = np.unique(src[wait_e])
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[wait_src] = N + np.arange(len(wait_src))
    n_states = N + len(wait_src)

    # choices as (state, group, code) + reward + duration; entries as (choice, dst, prob)
    c_state, c_group, c_code, c_reward, c_dur = [], [], [], [], []
    e_choice, e_dst, e_prob = [], [], []
    n_c = 0

    def add_choices(state, group, code, reward, dur):
        nonlocal n_c
        k = len(state)
        c_state.append(state); c_group.append(np.full(k, group)); c_code.append(code)
        c_reward.append(reward); c_dur.append(np.full(k, dur))
        ids = np.arange(n_c, n_c + k)
        n_c += k
        return ids

    # A) action transitions in vanishing markings
    act = (flag == FIRE) & (src_kind == VANISHING) & (net.kind[trans] == ACTION)
    ids = add_choices(src[act], 0, trans[act], treward[act], 0.0)
    e_choice.append(ids); e_dst.append(dst[act]); e_prob.append(np.ones(len(ids)))

    # B) one random switch per vanishing marking with random transitions
    rnd = (flag == FIRE) & (src_kind == VANISHING) & (net.kind[trans] == RANDOM)
    if rnd.any():
        rs = src[rnd]
        states, inv = np.unique(rs, return_inverse=True)
        w = net.weight[trans[rnd]]
        wsum = np.bincount(inv, weights=w)
        prob = w / wsum[inv]
        rew = np.bincount(inv, weights=prob * treward[rnd])
        ids = add_choices(states, 1, np.full(len(states), RANDOM_SWITCH), rew, 0.0)
        e_choice.append(ids[inv]); e_dst.append(dst[rnd]); e_prob.append(prob)

    # C) the wait action of vanishing markings -> copy state
    if len(wait_src):
        ids = add_choices(wait_src, 2, np.full(len(wait_src), WAIT), np.zeros(len(wait_src)), 0.0)
        e_choice.append(ids); e_dst.append(copy_of[wait_src]); e_prob.append(np.ones(len(ids)))

    # D, E) uniformized timed steps of tangible markings and of wait copies
    for sel, owner in (((flag == FIRE) & (src_kind == TANGIBLE), None), (wait_e, copy_of)):
        states = np.flatnonzero(kind == TANGIBLE) if owner is None else wait_src
        if len(states) == 0:
            continue
        pos = np.full(N, -1, dtype=np.int64)
        pos[states] = np.arange(len(states))
        es = src[sel]
        exit_rate = np.bincount(pos[es], weights=rate[sel], minlength=len(states))
        trew = np.bincount(pos[es], weights=rate[sel] * treward[sel], minlength=len(states))
        reward = (place_rate[states] + trew) / eta
        me = states if owner is None else owner[states]
        ids = add_choices(me, 2, np.full(len(states), WAIT), reward, 1.0 / eta)
        e_choice.append(ids[pos[es]]); e_dst.append(dst[sel]); e_prob.append(rate[sel] / eta)
        e_choice.append(ids); e_dst.append(me); e_prob.append(1.0 - exit_rate / eta)

    # F) dead markings stay; time goes on (1/eta per step) with no reward
    dead = np.flatnonzero(kind == DEAD)
    ids = add_choices(dead, 2, np.full(len(dead), STAY), np.zeros(len(dead)), 1.0 / eta)
    e_choice.append(ids); e_dst.append(dead); e_prob.append(np.ones(len(ids)))

    state = np.concatenate(c_state).astype(np.int64)
    group = np.concatenate(c_group)
    code = np.concatenate(c_code).astype(np.int64)
    order = np.lexsort((code, group, state))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    choice = rank[np.concatenate(e_choice)]
    P = sp.csr_matrix((np.concatenate(e_prob), (choice, np.concatenate(e_dst))), shape=(len(order), n_states))
    P.sum_duplicates()
    P.eliminate_zeros()
    P.sort_indices()
    counts = np.bincount(state, minlength=n_states)
    row_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    state_kind = np.concatenate([kind, np.full(len(wait_src), WAIT_COPY, dtype=np.uint8)])
    marking = np.concatenate([np.arange(N), wait_src]).astype(np.int64)
    return MDP(P=P, row_start=row_start, reward=np.concatenate(c_reward)[order].astype(np.float64),
               duration=np.concatenate(c_dur)[order].astype(np.float64),
               code=code[order].astype(np.int32), state_kind=state_kind, marking=marking,
               eta=float(eta), n_markings=N)


def maximal_end_components(mdp: MDP) -> tuple[np.ndarray, np.ndarray]:
    """Maximal end components: ``(mec[state], internal[choice])``.

    ``mec[s]`` is the MEC id of state ``s`` (-1 when ``s`` is in none); ``internal[c]`` says
    that choice ``c`` stays inside its state's MEC with probability 1. Iterated SCC
    decomposition, removing choices that can leave their SCC, until stable.
    """
    from scipy.sparse.csgraph import connected_components

    n = mdp.n_states
    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    e_choice, e_dst = coo.row, coo.col
    alive_choice = np.ones(mdp.n_choices, dtype=bool)
    alive_state = np.ones(n, dtype=bool)
    while True:
        keep = alive_choice[e_choice]
        g = sp.csr_matrix((np.ones(int(keep.sum()), dtype=np.int8), (cs[e_choice[keep]], e_dst[keep])),
                          shape=(n, n))
        _, label = connected_components(g, directed=True, connection="strong")
        label = np.where(alive_state, label, -1)
        leaves = (label[e_dst] != label[cs[e_choice]]) | ~alive_state[e_dst]
        bad = np.zeros(mdp.n_choices, dtype=bool)
        bad[e_choice[leaves]] = True
        bad &= alive_choice
        # a choice with no entries (none here: every row sums to 1) would be bad too
        if not bad.any():
            break
        alive_choice &= ~bad
        has = np.zeros(n, dtype=bool)
        has[cs[alive_choice]] = True
        alive_state &= has
    mec = np.where(alive_state, label, -1)
    # renumber MECs 0..k-1 by their smallest state
    ids = np.unique(mec[mec >= 0])
    if len(ids):
        first = np.full(ids.max() + 1, n, dtype=np.int64)
        np.minimum.at(first, mec[mec >= 0], np.flatnonzero(mec >= 0))
        order = np.argsort(first[ids], kind="stable")
        remap = np.full(ids.max() + 1, -1, dtype=np.int64)
        remap[ids[order]] = np.arange(len(ids))
        mec = np.where(mec >= 0, remap[np.maximum(mec, 0)], -1)
    return mec, alive_choice & (mec[cs] >= 0)
