"""A plain, slow, obviously-correct reference for the semantics in docs/semantics.md.

Dict-based exploration over tuples and dense Bellman iteration, written independently of
gspnr_cli.planning.reachability / mdp / solvers (it reads only the Net's arrays). Tests compare the
fast implementation against it.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from gspnr_cli.model.net import ACTION, INFINITE, RANDOM, TIMED, Net


class TooBig(Exception):
    pass


def _dense(net: Net):
    return (net.pre.toarray().tolist(), net.post.toarray().tolist(), net.inhibit.toarray().tolist())


def explore(net: Net, allow_wait: bool = False, token_bound: int = 65535, max_states: int = 100_000):
    """Return (markings list, kind list, edges) with edges[i] = list of (t, j, mult, is_wait)."""
    pre, post, inh = _dense(net)
    P, T = net.n_places, net.n_transitions

    def degree(m, t):
        d = None
        for p in range(P):
            if pre[t][p]:
                k = m[p] // pre[t][p]
                d = k if d is None else min(d, k)
        if d is None:  # no input place: enabling degree 1
            d = 1
        for p in range(P):
            if inh[t][p] and m[p] >= inh[t][p]:
                return 0
        return d

    init = tuple(int(x) for x in net.initial)
    index = {init: 0}
    markings = [init]
    kinds: list[str] = []
    edges: list[list] = []
    queue = deque([init])
    while queue:
        m = queue.popleft()
        deg = [degree(m, t) for t in range(T)]
        imm = [t for t in range(T) if deg[t] > 0 and net.kind[t] != TIMED]
        timed = [t for t in range(T) if deg[t] > 0 and net.kind[t] == TIMED]
        out = []
        if imm:
            top = max(int(net.priority[t]) for t in imm)
            fire = [t for t in imm if net.priority[t] == top]
            kinds.append("vanishing")
            firings = [(t, False) for t in fire]
            if allow_wait and any(net.kind[t] == ACTION for t in fire) and timed:
                firings += [(t, True) for t in timed]
        elif timed:
            kinds.append("tangible")
            firings = [(t, False) for t in timed]
        else:
            kinds.append("dead")
            firings = []
        for t, is_wait in firings:
            m2 = tuple(m[p] - pre[t][p] + post[t][p] for p in range(P))
            if max(m2, default=0) > token_bound:
                raise TooBig("token bound")
            if m2 not in index:
                if len(markings) >= max_states:
                    raise TooBig("states")
                index[m2] = len(markings)
                markings.append(m2)
                queue.append(m2)
            if net.kind[t] == TIMED:
                s = int(net.servers[t])
                mult = deg[t] if s == INFINITE else min(deg[t], s)
            else:
                mult = 1
            out.append((t, index[m2], mult, is_wait))
        edges.append(out)
    return markings, kinds, edges


def mdp(net: Net, allow_wait: bool = False, eta: float | None = None):
    """States (marking index or ('wait', i)) -> list of choices (label, reward, duration, {succ: prob})."""
    markings, kinds, edges = explore(net, allow_wait)

    def exit_rate(i, wait):
        return sum(net.rate[t] * mult for t, _, mult, w in edges[i] if w == wait and net.kind[t] == TIMED
                   and (wait or kinds[i] == "tangible"))

    rates = [exit_rate(i, False) for i in range(len(markings)) if kinds[i] == "tangible"]
    rates += [exit_rate(i, True) for i in range(len(markings)) if any(w for *_, w in edges[i])]
    if eta is None:
        eta = max(rates, default=0.0) + 1.0

    def place_rate(i):
        m = markings[i]
        return sum(net.place_reward[p] * (m[p] > 0) + net.place_reward_per_token[p] * m[p]
                   for p in range(net.n_places))

    def timed_choice(i, me, wait):
        succ: dict = {}
        rew = place_rate(i) / eta
        total = 0.0
        for t, j, mult, w in edges[i]:
            if w != wait:
                continue
            r = net.rate[t] * mult
            total += r
            succ[j] = succ.get(j, 0.0) + r / eta
            rew += r / eta * net.transition_reward[t]
        succ[me] = succ.get(me, 0.0) + 1 - total / eta
        return ("wait", rew, 1.0 / eta, succ)

    states: dict = {}
    for i in range(len(markings)):
        choices = []
        if kinds[i] == "tangible":
            choices.append(timed_choice(i, i, False))
        elif kinds[i] == "dead":
            choices.append(("stay", 0.0, 1.0 / eta, {i: 1.0}))  # time goes on, no reward
        else:
            rnd = [(t, j) for t, j, _, w in edges[i] if not w and net.kind[t] == RANDOM]
            for t, j, _, w in edges[i]:
                if not w and net.kind[t] == ACTION:
                    choices.append((int(t), float(net.transition_reward[t]), 0.0, {j: 1.0}))
            if rnd:
                wsum = sum(net.weight[t] for t, _ in rnd)
                succ: dict = {}
                for t, j in rnd:
                    succ[j] = succ.get(j, 0.0) + net.weight[t] / wsum
                rew = sum(net.weight[t] / wsum * net.transition_reward[t] for t, _ in rnd)
                choices.append(("random", rew, 0.0, succ))
            if any(w for *_, w in edges[i]):
                choices.append(("wait", 0.0, 0.0, {("wait", i): 1.0}))
                states[("wait", i)] = [timed_choice(i, ("wait", i), True)]
        states[i] = choices
    return markings, kinds, states, eta


def discounted_values(states: dict, gamma: float, maximize: bool = True, tol: float = 1e-13,
                      max_iter: int = 1_000_000) -> dict:
    """Dense value iteration to (near) machine precision."""
    keys = list(states)
    pos = {k: n for n, k in enumerate(keys)}
    n = len(keys)
    rows = []
    for k in keys:
        rows.append([(r, np.array([pos[s] for s in succ]), np.array(list(succ.values())))
                     for _, r, _, succ in states[k]])
    v = np.zeros(n)
    pick = max if maximize else min
    for _ in range(max_iter):
        new = np.array([pick(r + gamma * float(p @ v[idx]) for r, idx, p in row) for row in rows])
        if np.max(np.abs(new - v)) < tol * (1 - gamma):
            v = new
            break
        v = new
    return {k: float(v[pos[k]]) for k in keys}


def policies(states: dict, limit: int = 400):
    """All deterministic stationary policies (state -> choice index), if there are few."""
    import itertools
    keys = list(states)
    sizes = [len(states[k]) for k in keys]
    total = 1
    for s in sizes:
        total *= s
        if total > limit:
            return None
    return [dict(zip(keys, combo)) for combo in itertools.product(*(range(s) for s in sizes))]


def _chain(states: dict, policy: dict):
    keys = list(states)
    pos = {k: i for i, k in enumerate(keys)}
    n = len(keys)
    P = np.zeros((n, n))
    r = np.zeros(n)
    tau = np.zeros(n)
    for k in keys:
        _, rew, dur, succ = states[k][policy[k]]
        for s, p in succ.items():
            P[pos[k], pos[s]] += p
        r[pos[k]] = rew
        tau[pos[k]] = dur
    return keys, P, r, tau


def _limit(P: np.ndarray) -> np.ndarray:
    A = (P + np.eye(len(P))) / 2  # aperiodic, same stationary behaviour
    for _ in range(80):
        A = A @ A
        A /= A.sum(axis=1, keepdims=True)  # keep rows stochastic despite rounding
    return A


def average_of_policy(states: dict, policy: dict) -> dict | None:
    """Long-run reward per unit of time of a policy per state (None: a class takes no time)."""
    keys, P, r, tau = _chain(states, policy)
    L = _limit(P)
    rec = np.diag(L) > 1e-12
    num, den = L @ r, L @ tau
    if (den[rec] <= 1e-12).any():
        return None
    g_rec = np.where(rec, num / np.where(rec, den, 1.0), 0.0)
    g = L @ g_rec
    return dict(zip(keys, g.tolist()))


def total_of_policy(states: dict, policy: dict) -> dict | None:
    """Expected total reward of a policy per state (None: a recurrent class earns reward)."""
    keys, P, r, tau = _chain(states, policy)
    L = _limit(P)
    if np.max(np.abs(L @ r)) > 1e-9:
        return None
    rec = np.diag(L) > 1e-12
    T = ~rec
    v = np.zeros(len(keys))
    # rewards on recurrent states are zero in the limit but may be non-zero per step only if
    # they cancel; require them to be exactly zero for a finite total
    if np.max(np.abs(r[rec]), initial=0.0) > 0:
        return None
    if T.any():
        v[T] = np.linalg.solve(np.eye(int(T.sum())) - P[np.ix_(T, T)], r[T])
    return dict(zip(keys, v.tolist()))
