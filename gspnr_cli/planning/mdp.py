"""The equivalent MDP of a GSPNR state space (docs/semantics.md section 5).

Row groups, as in Storm's sparse models: the choices of state ``s`` are rows
``row_start[s] : row_start[s+1]`` of the ``choices x states`` CSR matrix ``P``; each choice has
a reward, a duration (``1/eta`` for uniformized timed steps, 0 for immediate ones: stored as
the mask ``timed``) and a code: a transition index (an action transition), ``RANDOM_SWITCH``, ``WAIT`` or ``STAY``
(absorbing dead marking). Choices of a state are ordered: actions by transition index,
the random switch, then wait.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gspnr_cli import jit
from gspnr_cli.errors import ParameterError
from gspnr_cli.model.net import ACTION, RANDOM
from gspnr_cli.planning import graphs
from gspnr_cli.planning.reachability import DEAD, FIRE, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace, kernel_units

__all__ = ["CODE_NAMES", "MDP", "RANDOM_SWITCH", "STAY", "WAIT", "WAIT_COPY", "build_mdp", "code_dtype",
           "max_exit_rate", "maximal_end_components"]

RANDOM_SWITCH, WAIT, STAY = -1, -2, -3
WAIT_COPY = 3  # state kind of the copy state entered by the wait action
CODE_NAMES = {RANDOM_SWITCH: "random switch", WAIT: "wait", STAY: "stay (dead)"}


@dataclass(frozen=True, eq=False)
class MDP:
    """A finite MDP in row-group CSR form; state ``i < n_markings`` is marking ``i``.

    The choices of state ``s`` are rows ``row_start[s] : row_start[s+1]`` of ``P`` (as in
    Storm's sparse models), ordered: actions by transition index, the random switch, then
    wait (or stay, in a dead marking). States past ``n_markings`` are the wait copies of
    ``allow_wait`` (``state_kind`` WAIT_COPY), each standing for the marking ``marking[s]``.
    Built by :func:`build_mdp`; semantics in ``docs/semantics.md`` section 5.

    Attributes
    ----------
    P : scipy.sparse.csr_matrix, shape (n_choices, n_states)
        Transition probabilities of each choice (each row sums to 1).
    row_start : ndarray, shape (n_states + 1,)
        The first choice of each state (int32 below 2**31 - 1 choices).
    reward : ndarray of float, shape (n_choices,)
        Expected reward of each choice (of a uniformized timed step: place rewards / eta plus
        the expected transition rewards of the step).
    timed : ndarray of bool, shape (n_choices,)
        The choice takes 1/eta of model time (:attr:`tau`), else none.
    code : ndarray, shape (n_choices,)
        What the choice does: an action transition's index, ``RANDOM_SWITCH``, ``WAIT`` or
        ``STAY`` (absorbing dead marking); int16 below 32,767 transitions, else int32.
    state_kind : ndarray of uint8, shape (n_states,)
        TANGIBLE, VANISHING, DEAD or WAIT_COPY.
    marking : ndarray, shape (n_states,)
        Index of each state's marking in the state space (int32 below 2**31 markings).
    eta : float
        The uniformization constant, above the largest exit rate.
    n_markings : int
        Markings of the state space: the first ``n_markings`` states.

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net
    >>> net = load_net("models/navigation.yaml")
    >>> mdp = build_mdp(explore(net))
    >>> first, end = mdp.row_start[0], mdp.row_start[1]  # state 0: two robots at L1
    >>> [net.transitions[c] for c in mdp.code[first:end]]
    ['GoL1-L2', 'GoL1-L3']
    >>> mdp.P[first:end].toarray().sum(axis=1)  # each choice a distribution over states
    array([1., 1.])
    """

    P: sp.csr_matrix
    row_start: np.ndarray  # (n_states + 1,): int32 below 2**31 - 1 choices
    reward: np.ndarray  # per choice
    timed: np.ndarray  # per choice (bool): the choice takes 1/eta of model time, else none
    code: np.ndarray  # per choice: int16 below 32,767 transitions, else int32
    state_kind: np.ndarray  # per state: TANGIBLE, VANISHING, DEAD, WAIT_COPY
    marking: np.ndarray  # per state: index of its marking in the state space (int32 below 2**31 markings)
    eta: float
    n_markings: int

    @property
    def n_states(self) -> int:
        return len(self.row_start) - 1

    @property
    def n_choices(self) -> int:
        return int(self.P.shape[0])

    @property
    def tau(self) -> float:
        """The model time a timed choice takes: ``1 / eta``."""
        return 1.0 / self.eta

    @property
    def duration(self) -> np.ndarray:
        """Per choice, the model time it takes (``tau`` or 0), computed on each access: hot paths
        read ``timed`` and ``tau``."""
        return np.where(self.timed, self.tau, 0.0)

    def durations(self, choices: np.ndarray) -> np.ndarray:
        """The durations of the given choices (``duration[choices]`` without the full array)."""
        return np.where(self.timed[choices], self.tau, 0.0)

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
    """Reward per unit of time earned by place rewards in each marking: ``tokens . per_token +
    marked . per_marked`` over the rewarded places, summed in place order
    (:func:`_reward_rates`: one pass over the markings, no float copy of them; for few markings
    :func:`_reward_rates_numpy`, a pass per rewarded place: the same bits)."""
    n = markings.shape[0]
    rate = np.zeros(n)
    cols = np.flatnonzero((per_marked != 0) | (per_token != 0))
    if not len(cols):
        return rate
    marked = np.ascontiguousarray(per_marked[cols], dtype=np.float64)
    token = np.ascontiguousarray(per_token[cols], dtype=np.float64)
    numpy_units = kernel_units(n * len(cols)) * 0.03 + 15.0 * len(cols)  # (~10 ns an entry, ~5 us a column)
    run = _reward_rates.compiled if numpy_units >= jit.compiles_from() else _reward_rates_numpy
    run(markings, cols, token, marked, bool(token.any()), bool(marked.any()), rate)
    return rate


@jit.kernel
def _reward_rates(markings, cols, token, marked, use_token, use_marked, rate):
    """``rate[i] = sum_j tokens_ij token[j] + sum_j [tokens_ij > 0] marked[j]`` over the columns
    ``cols`` (each sum from 0.0 in column order; a sum whose weights are all zero is not
    formed: it would add only zeros)."""
    for i in range(markings.shape[0]):
        t = 0.0
        m = 0.0
        for j in range(len(cols)):
            x = markings[i, cols[j]]
            if use_token:
                t += x * token[j]
            if use_marked and x > 0:
                m += marked[j]
        if use_token and use_marked:
            rate[i] = t + m
        elif use_token:
            rate[i] = t
        else:
            rate[i] = m


def _reward_rates_numpy(markings, cols, token, marked, use_token, use_marked, rate):
    """:func:`_reward_rates` by numpy, bit for bit: the sums from 0.0 in column order, one
    column at a time (adding 0.0 for an unmarked place leaves a sum that starts at 0.0 as it is)."""
    t, m = np.zeros(len(rate)), np.zeros(len(rate))
    for j, c in enumerate(cols):
        x = markings[:, c]
        if use_token:
            t += x * token[j]
        if use_marked:
            m += np.where(x > 0, marked[j], 0.0)
    rate[:] = t + m if use_token and use_marked else (t if use_token else m)


def build_mdp(ss: StateSpace, eta: float | None = None) -> MDP:
    """The uniformized MDP of a state space (eta default: max exit rate + 1).

    A vanishing marking gets one choice per enabled action transition (deterministic
    successor) and one random switch when random transitions are enabled (outcomes in
    proportion to their weights), plus, explored with ``allow_wait`` and where a timed
    transition is enabled too, a wait choice to its copy state; a tangible marking (and a
    wait copy) its single wait choice, uniformized: ``P(m, m') = (effective rates m -> m') /
    eta``, self loop ``1 - E(m)/eta``; a dead marking stays (reward 0). Rewards and durations
    as ``docs/semantics.md`` section 5 defines them.

    Built in two passes over the edges, which the state space keeps sorted by source, flag
    and transition (:func:`_layout`, then :func:`_fill`; compiled, or by numpy for small state
    spaces, :func:`_layout_numpy` and :func:`_fill_numpy`, the same arrays): each
    state's choices are laid out directly in their final order (actions by transition, the
    random switch, then wait or stay), then each choice's entries are written in column
    order, firings to one marking merged; no sort of choices, no COO arrays.

    Parameters
    ----------
    ss : StateSpace
        From :func:`~gspnr_cli.planning.reachability.explore`.
    eta : float, optional
        The uniformization constant; must exceed the largest exit rate
        (:func:`max_exit_rate`). Default: that rate + 1 (the MATLAB toolbox's choice).

    Returns
    -------
    MDP

    Raises
    ------
    ParameterError
        ``eta`` not above the largest exit rate.

    Example
    -------
    >>> from gspnr_cli import explore, load_net
    >>> ss = explore(load_net("models/navigation.yaml"))
    >>> mdp = build_mdp(ss)
    >>> mdp.n_states, mdp.n_choices, mdp.eta  # eta: the largest exit rate (0.2) + 1
    (23, 28, 1.2)
    >>> build_mdp(ss, eta=0.1)
    Traceback (most recent call last):
    ...
    gspnr_cli.errors.ParameterError: eta 0.1 must exceed the maximal exit rate 0.2
    """
    return _build_mdp(ss, eta, merge=True)


def _build_mdp(ss: StateSpace, eta: float | None, merge: bool) -> MDP:
    """:func:`build_mdp`; without ``merge``, each row's entries are left to scipy to sort and
    merge (the slow way, the same bits: tests compare the two)."""
    net, N, E = ss.net, ss.n_states, len(ss.src)
    work = kernel_units(N + E)
    kinds = np.asarray(net.kind, dtype=np.int64)
    rate = np.asarray(net.rate, dtype=np.float64)
    rows = graphs.index_dtype(E + 2 * N + 2)  # choices: at most one per edge and two more per marking
    layout, wait_edge = np.zeros(N + 1, dtype=rows), np.empty(N, dtype=np.int64)
    lay = _layout.compiled if work >= jit.compiles_from() else _layout_numpy  # (the same arrays)
    n_wait, nnz, top = lay(ss.kind, ss.src, ss.trans, ss.mult, ss.flag, kinds, rate, layout, wait_edge)
    if eta is None:
        eta = top + 1.0
    elif not eta > top:
        raise ParameterError("{} " + f"{eta:g} must exceed the maximal exit rate {top:g}", "eta")
    eta = float(eta)
    wait_edge = wait_edge[:n_wait]
    if n_wait:
        row_start = np.empty(N + n_wait + 1, dtype=rows)
        row_start[:N + 1] = layout
        del layout
        row_start[N + 1:] = row_start[N] + np.arange(1, n_wait + 1)
    else:
        row_start = layout
    n_choices, n_states = int(row_start[-1]), N + n_wait
    place_rate = (_place_reward_rate(ss.markings, net.place_reward, net.place_reward_per_token)
                  if n_wait or (ss.kind == TANGIBLE).any() else np.zeros(N))
    P, code, reward, timed = _fill_choices(ss, kinds, rate, place_rate, eta, row_start, wait_edge,
                                              n_choices, n_states, int(nnz), work, merge)
    del place_rate
    wait_src = ss.src[wait_edge] if n_wait else np.zeros(0, dtype=np.int64)
    state_kind = np.concatenate([ss.kind, np.full(n_wait, WAIT_COPY, dtype=np.uint8)])
    marking = np.concatenate([np.arange(N), wait_src]).astype(graphs.index_dtype(N))
    return MDP(P=P, row_start=row_start, reward=reward, timed=timed, code=code,
               state_kind=state_kind, marking=marking, eta=eta, n_markings=N)


def _fill_choices(ss: StateSpace, kinds: np.ndarray, rate: np.ndarray, place_rate: np.ndarray, eta: float,
                  row_start: np.ndarray, wait_edge: np.ndarray, n_choices: int,
                  n_states: int, nnz: int, work: float, merge: bool = True) -> tuple:
    """``(P, code, reward, timed)`` by :func:`_fill`; ``nnz``: the entries before merging.

    Entries are merged as ``scipy.sparse``'s ``sum_duplicates`` does (its sort keeps the order
    of equal columns in rows of up to 16 entries); a longer row with three firings or more to
    one marking (rare) is left to scipy, for the whole matrix, so the sums match it bit for bit."""
    net = ss.net
    code = np.full(n_choices, WAIT, dtype=code_dtype(net.n_transitions))
    reward, timed = np.zeros(n_choices), np.zeros(n_choices, dtype=bool)
    idx_dtype = np.int32 if max(nnz, n_states) < 2**31 else np.int64
    indptr = np.empty(n_choices + 1, dtype=idx_dtype)
    indices, data = np.empty(nnz, dtype=idx_dtype), np.empty(nnz)
    run = _fill.compiled if work >= jit.compiles_from() else _fill_numpy  # (the same arrays)
    args = (ss.kind, ss.src, ss.trans, ss.dst, ss.mult, ss.flag, kinds, rate, np.asarray(net.weight, dtype=np.float64),
            np.asarray(net.transition_reward, dtype=np.float64), place_rate, eta, row_start, wait_edge,
            code, reward, timed, indptr, indices, data)
    end = run(*args, merge)
    merged = merge and end >= 0
    if merge and not merged:  # a long row with a duplicate group of 3 or more: scipy's order of summation
        end = run(*args, False)
    if end < nnz:
        indices.resize(end, refcheck=False)
        data.resize(end, refcheck=False)
    P = sp.csr_matrix((data, indices, indptr), shape=(n_choices, n_states))
    if not merged:
        P.sum_duplicates()
        P.eliminate_zeros()
    return P, code, reward, timed


def code_dtype(n_transitions: int) -> type:
    """The dtype of choice codes (transition indices and the negative special codes)."""
    return np.int16 if n_transitions < 2**15 else np.int32


@jit.kernel
def _layout(kind, src, trans, mult, flag, kinds, rate, row_start, wait_edge):
    """The choices of each marking (edges sorted by source, flag, transition): writes the first
    choice of each state ``row_start[s]`` (``row_start[N]``: the choices of all markings) and,
    per wait copy (``N, N + 1, ...``, one per vanishing marking that offers the wait action, in
    marking order), the first edge of the wait action's timed firings ``wait_edge[j]``. Returns ``(wait copies, entries before
    merging, largest exit rate of a tangible marking or a wait copy)`` (exit rates summed in edge
    order, as ``np.bincount`` does)."""
    N = len(kind)
    E = len(src)
    e = 0
    c = 0
    nnz = 0
    w = 0
    top = 0.0
    for s in range(N):
        row_start[s] = c
        n_act = 0
        has_rnd = False
        first_wait = -1
        exit_rate = 0.0
        k = 0
        while e < E and src[e] == s:
            t = trans[e]
            if flag[e] == 1:
                if first_wait < 0:
                    first_wait = e
                exit_rate += rate[t] * mult[e]
            elif kind[s] == VANISHING:
                if kinds[t] == ACTION:
                    n_act += 1
                elif kinds[t] == RANDOM:
                    has_rnd = True
            else:
                exit_rate += rate[t] * mult[e]
            k += 1
            e += 1
        if kind[s] == VANISHING:
            c += n_act + (1 if has_rnd else 0)
            nnz += k - (e - first_wait if first_wait >= 0 else 0)
            if first_wait >= 0:
                wait_edge[w] = first_wait
                w += 1
                c += 1
                nnz += 1 + (e - first_wait) + 1
                if exit_rate > top:
                    top = exit_rate
        else:
            c += 1
            nnz += k + 1
            if kind[s] == TANGIBLE and exit_rate > top:
                top = exit_rate
    row_start[N] = c
    return w, nnz, top


def _layout_numpy(kind, src, trans, mult, flag, kinds, rate, row_start, wait_edge):
    """:func:`_layout` by numpy: the same arrays and returns (exit rates summed in edge order
    by ``np.bincount``, from 0.0, as the loop does)."""
    N = len(kind)
    s = src.astype(np.int64)
    vanishing = kind == VANISHING
    wait = flag == WAIT_FIRE
    other, offered = ~wait & vanishing[s], np.flatnonzero(wait & vanishing[s])  # (a wait action's firings)
    k_t = kinds[trans]
    n_act = np.bincount(s[other & (k_t == ACTION)], minlength=N)
    has_rnd = np.bincount(s[other & (k_t == RANDOM)], minlength=N) > 0
    waiting, first = np.unique(s[offered], return_index=True)
    has_wait = np.zeros(N, dtype=bool)
    has_wait[waiting] = True
    row_start[0] = 0
    row_start[1:] = np.cumsum(np.where(vanishing, n_act + has_rnd + has_wait, 1))
    wait_edge[:len(waiting)] = offered[first]
    nnz = len(s) + 2 * len(waiting) + int((~vanishing).sum())  # a wait copy's row: + self loop; + wait action
    sel = wait | ~vanishing[s]
    exit_rate = np.bincount(s[sel], weights=rate[trans[sel]] * mult[sel], minlength=N)
    return len(waiting), nnz, float(np.max(exit_rate[has_wait | (kind == TANGIBLE)], initial=0.0))


@jit.kernel
def _fill(kind, src, trans, dst, mult, flag, kinds, rate, weight, trew, place_rate, eta, row_start, wait_edge,
          code, reward, timed, indptr, indices, data, merge):
    """Write every choice (``code``, ``reward``, ``timed``; ``code`` preset to WAIT) and its
    row of ``P`` (``indptr``, ``indices``, ``data``), state by state: markings ``0 .. N - 1``,
    then the wait copies (``N + j``: the vanishing marking of edge ``wait_edge[j]``).

    A vanishing marking: its action firings (one choice each: the transition, its reward, the
    successor), its random switch (successors with probability weight / total weight, reward
    their expected transition reward), its wait action (to its copy). A tangible marking or a
    wait copy: the uniformized step over its timed firings (rate * mult / ``eta`` each, the
    self loop 1 - exit rate / ``eta``; reward (place reward rate + transition reward rates) /
    ``eta``, timed). A dead marking: STAY (self loop, timed). Sums
    run in edge order, as ``np.bincount`` does. With ``merge``, each row's entries are sorted
    by column (stably) and equal columns summed in that order, zeros dropped, as scipy's
    ``sum_duplicates`` + ``eliminate_zeros`` do for rows of up to 16 entries; returns the
    entries written, or -1 for a longer row with 3 or more entries in one column (scipy's
    sort may reorder those: the caller asks for the raw entries, ``merge`` false, instead)."""
    N = len(kind)
    E = len(src)
    e = 0
    pos = 0
    n_copy = 0
    for s in range(len(row_start) - 1):
        if s < N:
            v = s
            e0 = e
            while e < E and src[e] == s:
                e += 1
            e1 = e
            kd = kind[s]
        else:
            e0 = wait_edge[s - N]
            v = src[e0]
            e1 = e0
            while e1 < E and src[e1] == v:
                e1 += 1
            kd = -1  # a wait copy
        f_end = e0  # a vanishing marking's firings of flag 0 (then the wait action's)
        n_act = 0
        total = 0.0
        if kd == VANISHING:
            while f_end < e1 and flag[f_end] == 0:
                t = trans[f_end]
                if kinds[t] == ACTION:
                    n_act += 1
                elif kinds[t] == RANDOM:
                    total += weight[t]
                f_end += 1
        ai = e0
        for c in range(row_start[s], row_start[s + 1]):
            start = pos
            indptr[c] = pos
            if kd == VANISHING:
                if c - row_start[s] < n_act:  # the next action firing
                    while kinds[trans[ai]] != ACTION:
                        ai += 1
                    t = trans[ai]
                    code[c] = t
                    reward[c] = trew[t]
                    indices[pos] = dst[ai]
                    data[pos] = 1.0
                    pos += 1
                    ai += 1
                elif c == row_start[s + 1] - 1 and f_end < e1:  # the wait action
                    indices[pos] = N + n_copy  # its copy: copies are numbered in marking order
                    data[pos] = 1.0
                    pos += 1
                    n_copy += 1
                else:  # the random switch
                    code[c] = RANDOM_SWITCH
                    rew = 0.0
                    for i in range(e0, f_end):
                        t = trans[i]
                        if kinds[t] == RANDOM:
                            prob = weight[t] / total
                            rew += prob * trew[t]
                            indices[pos] = dst[i]
                            data[pos] = prob
                            pos += 1
                    reward[c] = rew
            elif kd == DEAD:
                code[c] = STAY
                timed[c] = True
                indices[pos] = s
                data[pos] = 1.0
                pos += 1
            else:  # tangible, or a wait copy: the uniformized timed step
                exit_rate = 0.0
                trate = 0.0
                for i in range(e0, e1):
                    t = trans[i]
                    r = rate[t] * mult[i]
                    exit_rate += r
                    trate += r * trew[t]
                    indices[pos] = dst[i]
                    data[pos] = r / eta
                    pos += 1
                indices[pos] = s
                data[pos] = 1.0 - exit_rate / eta
                pos += 1
                reward[c] = (place_rate[v] + trate) / eta
                timed[c] = True
            if merge:  # sort the row by column (stable), sum equal columns, drop zeros
                for i in range(start + 1, pos):
                    col = indices[i]
                    x = data[i]
                    j = i - 1
                    while j >= start and indices[j] > col:
                        indices[j + 1] = indices[j]
                        data[j + 1] = data[j]
                        j -= 1
                    indices[j + 1] = col
                    data[j + 1] = x
                out = start
                i = start
                while i < pos:
                    col = indices[i]
                    x = data[i]
                    g = i
                    i += 1
                    while i < pos and indices[i] == col:
                        x += data[i]
                        i += 1
                    if i - g >= 3 and pos - start > 16:
                        return -1
                    if x != 0.0:
                        indices[out] = col
                        data[out] = x
                        out += 1
                pos = out
    indptr[len(indptr) - 1] = pos
    return pos


def _fill_numpy(kind, src, trans, dst, mult, flag, kinds, rate, weight, trew, place_rate, eta, row_start, wait_edge,
                code, reward, timed, indptr, indices, data, merge):
    """:func:`_fill` by numpy: the same arrays and return. Every choice's raw entries at once
    (actions, random switches, wait actions, dead stays, timed steps: sums per state in edge
    order by ``np.bincount``, from 0.0, as the loop's), then, with ``merge``, each row sorted
    by column (stably) and equal columns summed in that order, a position at a time."""
    N, E = len(kind), len(src)
    s, t, rs = src.astype(np.int64), trans.astype(np.int64), row_start.astype(np.int64)
    k_t, first_flag = kinds[t], (flag == FIRE) & (kind[s] == VANISHING)
    act = np.flatnonzero(first_flag & (k_t == ACTION))
    act_row = rs[s[act]] + np.arange(len(act)) - np.searchsorted(s[act], s[act])
    code[act_row], reward[act_row] = t[act], trew[t[act]]
    rnd = np.flatnonzero(first_flag & (k_t == RANDOM))
    prob = weight[t[rnd]] / np.bincount(s[rnd], weights=weight[t[rnd]], minlength=N)[s[rnd]]
    switch = rs[:N] + np.bincount(s[act], minlength=N)  # a vanishing marking's random switch, if any
    has = np.unique(s[rnd])
    code[switch[has]] = RANDOM_SWITCH
    reward[switch[has]] = np.bincount(s[rnd], weights=prob * trew[t[rnd]], minlength=N)[has]
    n_wait = len(rs) - 1 - N
    w_src = s[wait_edge[:n_wait]]
    dead = np.flatnonzero(kind == DEAD)
    code[rs[dead]], timed[rs[dead]] = STAY, True
    # the timed steps: tangible markings (all their edges), wait copies (their marking's wait firings)
    tang = np.flatnonzero(kind == TANGIBLE)
    first = np.r_[np.searchsorted(s, tang), wait_edge[:n_wait]].astype(np.int64)
    end = np.searchsorted(s, np.r_[tang, w_src], side="right")
    owner, marking = np.r_[tang, N + np.arange(n_wait)], np.r_[tang, w_src]
    count = end - first
    o = np.repeat(np.arange(len(owner)), count)
    te = np.repeat(first - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    r = rate[t[te]] * mult[te]
    exit_rate = np.bincount(o, weights=r, minlength=len(owner))
    trate = np.bincount(o, weights=r * trew[t[te]], minlength=len(owner))
    rows_t = rs[owner]
    reward[rows_t], timed[rows_t] = (place_rate[marking] + trate) / eta, True
    row = np.concatenate([act_row, switch[s[rnd]], rs[w_src + 1] - 1, rs[dead], rows_t[o], rows_t])
    col = np.concatenate([dst[act], dst[rnd], N + np.arange(n_wait), dead, dst[te], owner])
    val = np.concatenate([np.ones(len(act)), prob, np.ones(n_wait + len(dead)), r / eta, 1.0 - exit_rate / eta])
    seq = np.concatenate([act, rnd, np.zeros(n_wait + len(dead), dtype=np.int64), te, np.full(len(owner), E)])
    order = np.lexsort((seq, row))  # each row's entries in the loop's order
    row, col, val = row[order], col[order], val[order]
    counts = np.bincount(row, minlength=len(indptr) - 1)
    if merge:
        order = np.lexsort((col, row))  # stable: equal columns keep their order
        row, col, val = row[order], col[order], val[order]
        head = np.flatnonzero(np.r_[True, (row[1:] != row[:-1]) | (col[1:] != col[:-1])])
        size = np.diff(np.r_[head, len(row)])
        if ((size >= 3) & (counts[row[head]] > 16)).any():
            return -1
        acc = val[head]
        for p in range(1, int(size.max(initial=1))):
            more = size > p
            acc[more] += val[head[more] + p]
        keep = acc != 0.0
        row, col, val = row[head][keep], col[head][keep], acc[keep]
        counts = np.bincount(row, minlength=len(indptr) - 1)
    indptr[0] = 0
    indptr[1:] = np.cumsum(counts)
    indices[:len(col)], data[:len(val)] = col, val
    return len(col)


def maximal_end_components(mdp: MDP, allowed: np.ndarray | None = None,
                           cs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal end components: ``(mec[state], internal[choice])``.

    ``mec[s]`` is the MEC id of state ``s`` (-1 when ``s`` is in none; ids 0..k-1 by smallest
    state); ``internal[c]`` says that choice ``c`` stays inside its state's MEC with probability
    1. With ``allowed`` (a mask over choices), those of the sub-MDP of the allowed choices.
    Iterated SCC decomposition over the CSR arrays (:func:`graphs.end_components`); ``cs``:
    ``mdp.choice_state`` when the caller has it.
    """
    cs = mdp.choice_state if cs is None else cs
    return graphs.end_components(mdp.P.indptr, mdp.P.indices, mdp.row_start, cs, allowed)
