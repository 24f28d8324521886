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
from gspnr_cli.model.net import ACTION, RANDOM
from gspnr_cli.planning.reachability import DEAD, FIRE, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace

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


def _timed_edges(ss: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the edges that are uniformized timed steps: timed firings of tangible markings,
    and the timed firings a vanishing marking offers through its wait action."""
    tangible_fire = (ss.flag == FIRE) & (ss.kind[ss.src] == TANGIBLE)
    return tangible_fire, ss.flag == WAIT_FIRE


def max_exit_rate(ss: StateSpace) -> float:
    """The largest total rate leaving a tangible marking or a wait copy."""
    top = 0.0
    for sel in _timed_edges(ss):
        if sel.any():
            rates = ss.net.rate[ss.trans[sel]] * ss.mult[sel]
            top = max(top, float(np.bincount(ss.src[sel], weights=rates).max()))
    return top


def _place_reward_rate(markings: np.ndarray, per_marked: np.ndarray, per_token: np.ndarray) -> np.ndarray:
    """Reward per unit of time earned by place rewards in each marking (only the rewarded
    columns are read, a block of rows at a time: no float copy of the whole marking matrix).

    Per block, ``tokens @ per_token + min(tokens, 1) @ per_marked``; a product whose reward
    vector is all zero is skipped (it adds only zeros: at most the sign of a zero rate
    changes, which the caller's ``rate + transition rewards`` (never -0.0) washes out)."""
    n = markings.shape[0]
    rate = np.zeros(n)
    cols = np.flatnonzero((per_marked != 0) | (per_token != 0))
    if not len(cols):
        return rate
    marked, token = per_marked[cols], per_token[cols]
    use_token, use_marked = bool(token.any()), bool(marked.any())
    step = max(1, 4_000_000 // len(cols))
    for a in range(0, n, step):
        sub = markings[a:a + step, cols].astype(np.float64)  # C order: the same products as ever
        r = sub @ token if use_token else None
        if use_marked:  # tokens are integers: min(tokens, 1) says "marked"
            m = np.minimum(sub, 1.0, out=sub) @ marked
            r = m if r is None else r + m
        rate[a:a + step] = r
    return rate


def _rank_in_group(keys: np.ndarray) -> np.ndarray:
    """For sorted ``keys``: the position of each element among the equal keys before it."""
    n = len(keys)
    idx = np.arange(n)
    if n == 0:
        return idx
    start = np.empty(n, dtype=bool)
    start[0] = True
    np.not_equal(keys[1:], keys[:-1], out=start[1:])
    return idx - np.maximum.accumulate(np.where(start, idx, 0))


def build_mdp(ss: StateSpace, eta: float | None = None) -> MDP:
    """The uniformized MDP of a state space (eta default: max exit rate + 1).

    Built in one pass over the edges, which the state space keeps sorted by source, flag and
    transition: each state's choices are laid out directly in their final order (actions by
    transition, the random switch, then wait or stay) and each entry of ``P`` is written at
    its place in the CSR arrays; no sort of choices or entries.
    """
    net, N = ss.net, ss.n_states
    top = max_exit_rate(ss)
    if eta is None:
        eta = top + 1.0
    elif not eta > top:
        raise GspnrError(f"--eta {eta:g} must exceed the maximal exit rate {top:g}")
    eta = float(eta)
    src, trans, kind = ss.src, ss.trans, ss.kind
    van_fire = (ss.flag == FIRE) & (kind[src] == VANISHING)
    act = np.flatnonzero(van_fire & (net.kind[trans] == ACTION))
    rnd = np.flatnonzero(van_fire & (net.kind[trans] == RANDOM))
    tangible_edges, wait_edges = (np.flatnonzero(sel) for sel in _timed_edges(ss))
    wait_src = np.unique(src[wait_edges])  # each gets a wait copy: states N, N + 1, ...
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[wait_src] = N + np.arange(len(wait_src))
    n_act = np.bincount(src[act], minlength=N)
    rnd_states = np.unique(src[rnd])
    counts = np.where(kind == VANISHING, n_act + (copy_of >= 0), 1)
    counts[rnd_states] += 1
    row_start = np.zeros(N + len(wait_src) + 1, dtype=np.int64)
    np.cumsum(counts, out=row_start[1:N + 1])
    row_start[N + 1:] = row_start[N] + np.arange(1, len(wait_src) + 1)
    n_choices = int(row_start[-1])
    code = np.full(n_choices, WAIT, dtype=np.int32)
    reward, duration = np.zeros(n_choices), np.zeros(n_choices)
    # (choices, entries each); makers of (choice of each entry, rank in it, column, prob), called one
    # at a time while P is filled, so the per-edge arrays of only one group exist at once
    sizes, entries = [], []

    a_choice = row_start[src[act]] + _rank_in_group(src[act])
    code[a_choice] = trans[act]
    reward[a_choice] = net.transition_reward[trans[act]]
    sizes.append((a_choice, 1))
    entries.append(lambda: (a_choice, 0, ss.dst[act], 1.0))

    switch = row_start[:N] + n_act  # the random switch of a marking, where it has one
    r_w = net.weight[trans[rnd]]
    r_prob = r_w / np.bincount(src[rnd], weights=r_w, minlength=N)[src[rnd]]
    code[switch[rnd_states]] = RANDOM_SWITCH
    reward[switch[rnd_states]] = np.bincount(src[rnd], weights=r_prob * net.transition_reward[trans[rnd]],
                                             minlength=N)[rnd_states]
    sizes.append((switch[rnd_states], np.bincount(src[rnd], minlength=N)[rnd_states]))
    entries.append(lambda: (switch[src[rnd]], _rank_in_group(src[rnd]), ss.dst[rnd], r_prob))

    wait_choice = row_start[wait_src + 1] - 1  # the wait action of a vanishing marking: last
    sizes.append((wait_choice, 1))
    entries.append(lambda: (wait_choice, 0, copy_of[wait_src], 1.0))

    dead = np.flatnonzero(kind == DEAD)
    code[row_start[dead]] = STAY
    duration[row_start[dead]] = 1.0 / eta
    sizes.append((row_start[dead], 1))
    entries.append(lambda: (row_start[dead], 0, dead, 1.0))

    place_rate = None
    for states, owner, edges in ((np.flatnonzero(kind == TANGIBLE), None, tangible_edges),
                                 (wait_src, copy_of, wait_edges)):
        if len(states):
            if place_rate is None:
                place_rate = _place_reward_rate(ss.markings, net.place_reward, net.place_reward_per_token)
            size, ent = _uniformized(ss, states, owner, edges, eta, place_rate, row_start, reward, duration)
            sizes.append(size)
            entries += ent
    del place_rate
    P = _csr(sizes, entries, n_choices, len(row_start) - 1)
    state_kind = np.concatenate([kind, np.full(len(wait_src), WAIT_COPY, dtype=np.uint8)])
    marking = np.concatenate([np.arange(N), wait_src]).astype(np.int64)
    return MDP(P=P, row_start=row_start, reward=reward, duration=duration, code=code,
               state_kind=state_kind, marking=marking, eta=eta, n_markings=N)


def _uniformized(ss: StateSpace, states: np.ndarray, owner: np.ndarray | None, edges: np.ndarray,
                 eta: float, place_rate: np.ndarray, row_start: np.ndarray, reward: np.ndarray,
                 duration: np.ndarray) -> tuple:
    """The uniformized timed step of ``states`` (tangible markings, or vanishing ones through
    their wait copies ``owner[state]``) over their timed ``edges``: sets the choice's reward
    and duration; returns its size and entries (each edge with rate/eta, and the self loop)."""
    net, src = ss.net, ss.src[edges]
    N = ss.n_states
    rate = net.rate[ss.trans[edges]] * ss.mult[edges]
    exit_rate = np.bincount(src, weights=rate, minlength=N)[states]
    trew = np.bincount(src, weights=rate * net.transition_reward[ss.trans[edges]], minlength=N)[states]
    me = states if owner is None else owner[states]
    choice = row_start[me]
    reward[choice] = (place_rate[states] + trew) / eta
    duration[choice] = 1.0 / eta
    k = np.bincount(src, minlength=N)[states]

    def edge_entries() -> tuple:  # recomputed when P is filled (the same values), not kept until then
        src = ss.src[edges]
        rate = net.rate[ss.trans[edges]] * ss.mult[edges]
        return row_start[src if owner is None else owner[src]], _rank_in_group(src), ss.dst[edges], rate / eta

    return (choice, k + 1), [edge_entries, lambda: (choice, k, me, 1.0 - exit_rate / eta)]


def _csr(sizes: list, entries: list, n_choices: int, n_states: int) -> sp.csr_matrix:
    """``P`` from ``sizes`` ``(choices, entries each)`` and ``entries``, functions returning
    ``(choice of each entry, its rank within the choice, column, probability)``: entries are written at their final
    positions, then each row's columns are sorted and duplicates (firings to one marking)
    merged."""
    n_entry = np.zeros(n_choices, dtype=np.int64)
    for choices, count in sizes:
        n_entry[choices] = count
    indptr = np.zeros(n_choices + 1, dtype=np.int64)
    np.cumsum(n_entry, out=indptr[1:])
    nnz = int(indptr[-1])
    idx_dtype = np.int32 if max(nnz, n_states) < 2**31 else np.int64
    indices, data = np.empty(nnz, dtype=idx_dtype), np.empty(nnz)
    for make in entries:
        e_choice, rank, col, prob = make()
        pos = indptr[e_choice] + rank
        indices[pos], data[pos] = col, prob
        del e_choice, rank, col, prob, pos
    P = sp.csr_matrix((data, indices, indptr.astype(idx_dtype)), shape=(n_choices, n_states))
    P.sum_duplicates()
    P.eliminate_zeros()
    return P


def maximal_end_components(mdp: MDP, allowed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal end components: ``(mec[state], internal[choice])``.

    ``mec[s]`` is the MEC id of state ``s`` (-1 when ``s`` is in none; ids 0..k-1 by smallest
    state); ``internal[c]`` says that choice ``c`` stays inside its state's MEC with probability
    1. With ``allowed`` (a mask over choices), those of the sub-MDP of the allowed choices.
    Iterated SCC decomposition, removing choices that can leave their SCC, until stable.
    """
    from scipy.sparse.csgraph import connected_components

    n = mdp.n_states
    cs = mdp.choice_state
    coo = mdp.P.tocoo()
    e_choice, e_dst = coo.row, coo.col
    if allowed is None:
        alive_choice = np.ones(mdp.n_choices, dtype=bool)
        alive_state = np.ones(n, dtype=bool)
    else:
        alive_choice = np.asarray(allowed, dtype=bool).copy()
        alive_state = np.zeros(n, dtype=bool)
        alive_state[cs[alive_choice]] = True
    label = np.full(n, -1, dtype=np.int64)
    while alive_choice.any():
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
