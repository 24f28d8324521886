"""Controllers: what the team does in each MDP state, as a probability per MDP choice.

A :class:`Controller` is a stationary, possibly randomized, decision rule over an
:class:`~gspnr_cli.planning.mdp.MDP`: ``prob[c]`` is the probability of taking choice ``c`` in its
state (the choices of each state sum to 1). Deterministic policies from ``solve`` put
probability 1 on one choice; the ``random`` controller spreads it uniformly over the
choices of each state (every enabled action transition, the random switch and the wait
action count as one choice each); ``first`` takes the first choice (lowest action
transition index, then the random switch, then wait). Handcrafted rule files (see
:mod:`gspnr_cli.control.rules`) build controllers too.

``missing[s]`` marks states the controller had no decision for and filled in by a
fallback (``on_missing='random'``); simulators count visits to them. Simulation and exact
evaluation both consume controllers, so a policy is evaluated on exactly the MDP it acts in.

A :class:`TimedController` is the controller of a time-dependent policy (``solve --within T``,
docs/objectives.md): its choice depends on the time left ``deadline - t`` at model time ``t``;
its ``prob`` is the choice at the start (time left ``deadline``). :meth:`Controller.decision`
is what a step-by-step consumer (the executor) asks at each decision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.policy import Policy
from gspnr_cli.planning.reachability import StateSpace

__all__ = ["Controller", "TimedController", "from_policy", "uniform", "first", "deterministic"]


@dataclass(frozen=True, eq=False)
class Controller:
    """A stationary, possibly randomized, decision rule over an MDP: a probability per choice.

    Simulation (:func:`gspnr_cli.simulate`) and exact evaluation (:func:`gspnr_cli.evaluate`)
    both consume controllers, so a policy is evaluated on exactly the MDP it acts in. Made by
    :func:`uniform`, :func:`first`, :func:`from_policy`, :func:`deterministic` and the rules
    files (:func:`gspnr_cli.control.rules.controller_from_rules`).

    Attributes
    ----------
    name : str
        Its label (tables, summaries, error messages).
    prob : ndarray of float64, shape (n_choices,)
        ``prob[c]``: the probability of taking choice ``c`` in its state; the choices of each
        state sum to 1.
    missing : ndarray of bool, shape (n_states,)
        States decided by the fallback, not by the policy (``on_missing='random'``);
        simulators count visits to them.

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net
    >>> mdp = build_mdp(explore(load_net("models/navigation.yaml")))
    >>> ctl = uniform(mdp)
    >>> lo, hi = mdp.row_start[0], mdp.row_start[1]  # state 0: GoL1-L2 or GoL1-L3
    >>> ctl.decision(0, lo, hi, time=0.0)  # a stationary controller ignores the time
    array([0.5, 0.5])
    """
    name: str
    prob: np.ndarray  # (n_choices,) float64, sums to 1 over each state's choices
    missing: np.ndarray  # (n_states,) bool: decided by the fallback, not by the policy

    def decision(self, s: int, lo: int, hi: int, time: float) -> np.ndarray:
        """The probabilities of state ``s``'s choices ``lo:hi`` at model time ``time`` (elapsed
        since the mission's start); a stationary controller ignores the time."""
        return self.prob[lo:hi]


@dataclass(frozen=True, eq=False)
class TimedController(Controller):
    """A deterministic time-dependent controller: state ``s`` takes choice ``seg_choice[i]`` (a
    global choice index) for ``seg_ptr[s] <= i < seg_ptr[s + 1]`` while the time left
    ``deadline - t`` is in ``(seg_left[i], seg_left[i + 1]]`` (the last segment: above
    ``seg_left[i]``; at or below 0: the first); a state without segments always takes its
    ``prob`` choice. ``prob`` is the choice at time left ``deadline`` (the start)."""

    deadline: float = 0.0
    seg_ptr: np.ndarray = None  # type: ignore[assignment]  # (n_states + 1,) int64
    seg_left: np.ndarray = None  # type: ignore[assignment]  # float64, from 0, ascending per state
    seg_choice: np.ndarray = None  # type: ignore[assignment]  # int64 global choice indices

    def choice_at(self, states: np.ndarray, time_left: np.ndarray, base: np.ndarray) -> np.ndarray:
        """The choice of each ``states[i]`` at ``time_left[i]``; ``base[i]``: its stationary
        choice, kept where the state has no segments (a vectorized binary search)."""
        states = np.asarray(states, dtype=np.int64)
        lo, end = self.seg_ptr[states], self.seg_ptr[states + 1]
        hi = end.copy()
        left = self.seg_left
        while True:  # the first segment index in [lo, end) whose left >= time_left
            open_ = lo < hi
            if not open_.any():
                break
            mid = (lo + hi) // 2
            below = open_ & (left[np.minimum(mid, len(left) - 1)] < time_left)
            lo = np.where(below, mid + 1, lo)
            hi = np.where(open_ & ~below, mid, hi)
        i = np.maximum(lo - 1, self.seg_ptr[states])
        has = end > self.seg_ptr[states]
        return np.where(has, self.seg_choice[np.minimum(i, max(len(left) - 1, 0))] if len(left) else 0, base)

    def breakpoints(self) -> np.ndarray:
        """Every time left (> 0) at which some state's choice changes, ascending."""
        return np.unique(self.seg_left[self.seg_left > 0])

    def at(self, time_left: float, mdp: MDP) -> Controller:
        """The stationary controller of the choices at ``time_left``."""
        base = _chosen(self.prob, mdp)
        choice = self.choice_at(np.arange(mdp.n_states), np.full(mdp.n_states, float(time_left)), base)
        return deterministic(self.name, mdp, choice, self.missing)

    def decision(self, s: int, lo: int, hi: int, time: float) -> np.ndarray:
        base = lo + int(np.argmax(self.prob[lo:hi]))
        c = int(self.choice_at(np.array([s]), np.array([self.deadline - time]), np.array([base]))[0])
        out = np.zeros(hi - lo)
        out[c - lo] = 1.0
        return out


def _chosen(prob: np.ndarray, mdp: MDP) -> np.ndarray:
    """Per state, its most probable choice (a global index; the first on ties)."""
    idx = np.arange(mdp.n_choices)
    best = np.maximum.reduceat(prob, mdp.row_start[:-1])
    top = prob >= best[mdp.choice_state]
    return np.minimum.reduceat(np.where(top, idx, mdp.n_choices), mdp.row_start[:-1])


def deterministic(name: str, mdp: MDP, choice: np.ndarray, missing: np.ndarray | None = None) -> Controller:
    """A controller taking choice ``choice[s]`` (a global choice index) in each state ``s``."""
    choice = np.asarray(choice, dtype=np.int64)
    if len(choice) != mdp.n_states:
        raise ValueError("one choice per MDP state expected")
    if np.any((choice < mdp.row_start[:-1]) | (choice >= mdp.row_start[1:])):
        raise ValueError("a choice outside its state's row group")
    prob = np.zeros(mdp.n_choices)
    prob[choice] = 1.0
    miss = np.zeros(mdp.n_states, dtype=bool) if missing is None else np.asarray(missing, dtype=bool)
    return Controller(name, prob, miss)


def uniform(mdp: MDP, name: str = "random") -> Controller:
    """Uniform over the choices of each state (the ``random`` policy spec).

    Every enabled action transition, the random switch and the wait action count as one
    choice each.

    Parameters
    ----------
    mdp : MDP
        The MDP the controller acts in.
    name : str
        Its label.

    Returns
    -------
    Controller
        With no missing state.

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net
    >>> mdp = build_mdp(explore(load_net("models/navigation.yaml")))
    >>> ctl = uniform(mdp)
    >>> ctl.name, ctl.prob[mdp.row_start[0]:mdp.row_start[1]], bool(ctl.missing.any())
    ('random', array([0.5, 0.5]), False)
    """
    n = np.diff(mdp.row_start)
    return Controller(name, 1.0 / np.repeat(n, n).astype(np.float64), np.zeros(mdp.n_states, dtype=bool))


def first(mdp: MDP, name: str = "first") -> Controller:
    """The first choice of each state (the ``first`` policy spec).

    The choices of a state are ordered by the MDP: action transitions by index, then the
    random switch, then wait; so this is the lowest action transition index, then the random
    switch, then wait. Deterministic (probability 1 on one choice).

    Parameters
    ----------
    mdp : MDP
        The MDP the controller acts in.
    name : str
        Its label.

    Returns
    -------
    Controller

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net
    >>> net = load_net("models/navigation.yaml")
    >>> mdp = build_mdp(explore(net))
    >>> ctl = first(mdp)
    >>> lo, hi = mdp.row_start[0], mdp.row_start[1]
    >>> [net.transitions[c] for c, p in zip(mdp.code[lo:hi], ctl.prob[lo:hi]) if p == 1]
    ['GoL1-L2']
    """
    return deterministic(name, mdp, mdp.row_start[:-1])


def from_policy(policy: Policy, ss: StateSpace, mdp: MDP, name: str = "policy") -> Controller:
    """The controller of a solved policy on the MDP of the same net (same exploration options).

    The policy's action in each state becomes probability 1 on that choice; a time-dependent
    policy (``solve --within``) becomes a :class:`TimedController`.

    Parameters
    ----------
    policy : Policy
        From :func:`gspnr_cli.solve` (``result.policy``) or :func:`gspnr_cli.load_policy`.
    ss : StateSpace
        The state space of the net, explored with the policy's own ``allow_wait``.
    mdp : MDP
        Its MDP (the policy's ``eta``).
    name : str
        The controller's label (and the policy's name in errors).

    Returns
    -------
    Controller
        A :class:`TimedController` for a time-dependent policy.

    Raises
    ------
    GspnrError
        A policy from another net (``net_id``), or one solved with other exploration options
        (``allow_wait``), which shows as different states; a policy naming an action that is
        not enabled in its state.

    Example
    -------
    >>> from gspnr_cli import evaluate, load_net, solve
    >>> result = solve(load_net("models/navigation.yaml"), "average")
    >>> ctl = from_policy(result.policy, result.states, result.mdp)
    >>> ev = evaluate(result.states, result.mdp, ctl, "average")
    >>> abs(ev.value - result.summary["value"]) < 1e-6  # its exact value is the optimum solved
    True
    """
    policy.check_net(ss.net, name)
    same = (policy.n_states == mdp.n_states and
            np.array_equal(policy.markings.astype(np.int64), ss.markings[mdp.marking].astype(np.int64)) and
            np.array_equal(policy.kind, mdp.state_kind))
    if not same:
        wait = bool(policy.params.get("allow_wait", False))
        raise ParameterError(literal(f"{name}: the policy's states do not match this net's MDP (the policy was "
                                     f"solved {'with' if wait else 'without'} ") + "{})", "allow_wait")
    cs = mdp.choice_state
    match = mdp.code == policy.action[cs]
    if np.bincount(cs[match], minlength=mdp.n_states).min(initial=1) != 1:
        raise GspnrError(f"{name}: the policy names an action that is not enabled in its state")
    missing = np.zeros(mdp.n_states, dtype=bool)
    if not policy.timed:
        return Controller(name, match.astype(np.float64), missing)
    owner = np.repeat(np.arange(mdp.n_states), np.diff(policy.switch_ptr))
    choice = _choices_of(mdp, owner, policy.switch_action, ss.net.n_transitions, name)
    return TimedController(name, match.astype(np.float64), missing, deadline=float(policy.params["within"]),
                           seg_ptr=policy.switch_ptr.astype(np.int64), seg_left=policy.switch_left.astype(np.float64),
                           seg_choice=choice)


def _choices_of(mdp: MDP, state: np.ndarray, code: np.ndarray, n_transitions: int, name: str) -> np.ndarray:
    """The global choice of each ``(state[i], code[i])`` (refused when the state has no such choice)."""
    K = n_transitions + 4  # codes from STAY = -3
    ck = mdp.choice_state.astype(np.int64) * K + (mdp.code.astype(np.int64) + 3)
    order = np.argsort(ck, kind="stable")
    want = state.astype(np.int64) * K + (np.asarray(code, dtype=np.int64) + 3)
    pos = np.minimum(np.searchsorted(ck[order], want), max(len(ck) - 1, 0))
    c = order[pos] if len(ck) else np.zeros(0, dtype=np.int64)
    if len(want) and not np.array_equal(ck[c], want):
        raise GspnrError(f"{name}: the policy's time-dependent rule names an action that is not enabled in its state")
    return c.astype(np.int64)
