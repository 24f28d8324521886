"""Exact evaluation of a fixed (possibly randomized) controller: no sampling, no optimization.

A :class:`~gspnr_cli.control.controllers.Controller` turns the MDP into a Markov chain:
``P_pi = sum_c prob[c] P[c, :]``, per-step reward ``r_pi`` and per-step model time ``tau_pi``
(``1/eta`` for a uniformized timed step, 0 for an immediate one), over the MDP's states
(markings, then wait copies). Everything below is sparse linear algebra (SuperLU), with no
loop over states:

- ``discounted``: ``v = (I - gamma P_pi)^-1 r_pi``; ``gamma`` discounts every MDP step, timed
  or immediate, exactly as ``gspnr solve`` does.
- ``total``: the expected reward until a dead marking (or forever in a recurrent class that
  earns nothing). The recurrent classes are the bottom strongly connected components of
  ``P_pi``; a class that earns non-zero reward in any of its states makes the total infinite
  or undefined. Refused (:class:`GspnrError`, naming a marking of the class) when such a class
  is reachable from the initial marking; otherwise ``v = 0`` on recurrent states,
  ``v_T = (I - P_TT)^-1 r_T`` on the transient ones, and ``nan`` on states (unreachable from
  the initial marking) that can reach a bad class.
- ``average``: the long-run reward per unit of model time. A recurrent class ``C`` with
  stationary distribution ``pi_C`` (of the embedded step chain) has gain
  ``g_C = (pi_C . r) / (pi_C . tau)``: reward per step over time per step (renewal-reward).
  A transient state's gain is the mix of the class gains weighted by its absorption
  probabilities, ``g_T = (I - P_TT)^-1 P_TR g_R``. A class with ``pi_C . tau = 0`` takes no
  time (a loop of immediate choices, "zeno"): refused when reachable from the initial
  marking, ``nan`` on the states that can reach it otherwise.

- ``probability`` with ``until`` and ``within`` T: the probability of reaching the target
  within T units of model time (:func:`~gspnr_cli.planning.bounded.evaluate_bounded`:
  uniformization, the Poisson tail dropped, so the value is at most ``bound`` <= 1e-12 below the
  exact one), for a stationary controller or a time-dependent one
  (:class:`~gspnr_cli.control.controllers.TimedController`, ``solve --within``): that one's
  time left is its own ``deadline`` minus the elapsed model time, piecewise constant between
  its breakpoints, each piece evaluated exactly. A time-dependent controller is refused for
  every other objective (its value is defined against a clock).

For ``average`` the evaluation also gives, from the initial marking, the long-run time
fractions and firing rates. With ``a_C`` the probability of ending in class ``C``, a state's
long-run *steps per unit of time* is ``x(s) = sum_C a_C pi_C(s) / (pi_C . tau)``; then:

- time fraction of state ``s``: ``x(s) tau_pi(s)``; summed by state kind (tangible marking,
  wait copy, dead marking; they add up to 1);
- time-averaged tokens of place ``p``: ``sum_s x(s) tau_pi(s) m_s[p]``;
- throughput of transition ``t`` (firings per unit of time): ``sum_s x(s) f(s, t)`` with
  ``f(s, t)`` the expected number of firings of ``t`` in one step of ``s`` under the
  controller. For a timed transition this is ``rate x mult / eta`` per uniformized step,
  i.e. ``rate x mult x`` the time fraction of the marking; for an immediate one, the
  probability that the controller's choice fires it (a random switch fires each outcome in
  proportion to its weight), i.e. visits per unit of time times that probability. Which
  transition a choice fires comes from the state space's edges, not from the MDP matrix.
- the reward rate ``sum_s x(s) r_pi(s)`` equals the gain at the initial marking.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from gspnr_cli.control.controllers import Controller, TimedController
from gspnr_cli.errors import GspnrError, ParameterError, literal
from gspnr_cli.model.net import RANDOM, TIMED
from gspnr_cli.planning.linear import SOLVERS, LinearSystem, Progress, quiet
from gspnr_cli.planning.mdp import MDP, RANDOM_SWITCH, WAIT, WAIT_COPY
from gspnr_cli.planning.options import OBJECTIVES, check_gamma, check_objective
from gspnr_cli.planning.reachability import DEAD, TANGIBLE, VANISHING, WAIT_FIRE, StateSpace
from gspnr_cli.planning.chain import Classes as _Classes, heavy_states
from gspnr_cli.planning.chain import recurrent_classes as _recurrent_classes, stationary as _stationary
from gspnr_cli.planning.chain import transient_system as _transient_system


__all__ = ["Evaluation", "evaluate", "check_options", "OBJECTIVES", "markov_chain", "firing_matrix"]


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The exact value of one controller on one MDP (plain data).

    Attributes
    ----------
    objective, controller : str
        What was evaluated, and the controller's name.
    values : ndarray of float, shape (n_states,)
        ``values[s]`` per MDP state (``nan`` where undefined, see the module docstring).
    value : float
        The value at the initial marking (state 0).
    transitions, places : tuple of str
        The net's names (for ``throughput`` and ``tokens``).
    n_states, recurrent_classes : int
        MDP states; recurrent classes of the controller's chain.
    missing : int
        States the controller decided by its fallback.
    eta : float
        The MDP's uniformization constant.
    gamma : float or None
        The discount per timed step (``discounted``), else None.
    throughput, tokens, time_fraction : ndarray, ndarray, dict, or None
        For ``average`` only (else ``None``): ``throughput[t]`` firings per unit of time,
        ``tokens[p]`` time-averaged tokens, ``time_fraction`` by state kind, all from the
        initial marking.
    reward_rate : float or None
        ``sum_s x(s) r_pi(s)`` (``average``): equals ``value`` (a consistency figure).
    seconds : float
        Time the evaluation took.
    extra : dict
        Solver statistics (``bound``, ``methods``, residuals).
    within : float or None
        The time bound (probability within T), else None.

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, first, load_net
    >>> ss = explore(load_net("models/navigation.yaml"))
    >>> mdp = build_mdp(ss)
    >>> ev = evaluate(ss, mdp, first(mdp), "average")
    >>> ev.objective, ev.controller, ev.n_states, abs(ev.reward_rate - ev.value) < 1e-9
    ('average', 'first', 23, True)
    >>> round(sum(ev.time_fraction.values()), 12)
    1.0
    """

    objective: str
    controller: str
    values: np.ndarray
    value: float
    transitions: tuple[str, ...]
    places: tuple[str, ...]
    n_states: int
    recurrent_classes: int
    missing: int  # states the controller decided by its fallback
    eta: float
    gamma: float | None = None
    throughput: np.ndarray | None = None
    tokens: np.ndarray | None = None
    time_fraction: dict[str, float] | None = None
    reward_rate: float | None = None  # sum_s x(s) r_pi(s): equals ``value`` (a consistency figure)
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    within: float | None = None  # the time bound (probability within T), else None

    def to_dict(self, values: bool = False) -> dict[str, Any]:
        """JSON-ready data (``nan`` as ``None``); per-state values only when asked."""
        d: dict[str, Any] = {"objective": self.objective, "controller": self.controller,
                             "value": _num(self.value), "states": self.n_states,
                             "recurrent_classes": self.recurrent_classes, "missing_states": self.missing,
                             "eta": self.eta, "seconds": round(self.seconds, 6)}
        if self.gamma is not None:
            d["gamma"] = self.gamma
        if self.within is not None:
            d.update(within=self.within, bound=self.extra.get("bound"), timed=bool(self.extra.get("timed")))
        if self.throughput is not None:
            d["throughput"] = {t: _num(x) for t, x in zip(self.transitions, self.throughput.tolist())}
            d["tokens"] = {p: _num(x) for p, x in zip(self.places, self.tokens.tolist())}
            d["time_fraction"] = {k: _num(x) for k, x in self.time_fraction.items()}
            d["reward_rate"] = _num(self.reward_rate)
        if values:
            d["values"] = [_num(x) for x in self.values.tolist()]
        return d


def _num(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


# --- the chain of a controller -------------------------------------------------------------------

def markov_chain(mdp: MDP, controller: Controller) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """``(P_pi, r_pi, tau_pi)``: transition matrix (states x states), reward and model time per step."""
    prob = np.asarray(controller.prob, dtype=np.float64)
    if prob.shape != (mdp.n_choices,) or len(controller.missing) != mdp.n_states:
        raise GspnrError(f"{controller.name}: the controller does not match this MDP "
                         f"({len(prob)} choices given, the MDP has {mdp.n_choices})")
    cs = mdp.choice_state
    sums = np.bincount(cs, weights=prob, minlength=mdp.n_states)
    if np.any(prob < 0) or np.max(np.abs(sums - 1.0), initial=0.0) > 1e-9:
        raise GspnrError(f"{controller.name}: choice probabilities must be >= 0 and sum to 1 in every state")
    keep = np.flatnonzero(prob > 0)
    W = sp.csr_matrix((prob[keep], (cs[keep], keep)), shape=(mdp.n_states, mdp.n_choices))
    P = (W @ sp.csr_matrix(mdp.P)).tocsr()
    P.eliminate_zeros()
    P.sort_indices()
    r = np.bincount(cs, weights=prob * mdp.reward, minlength=mdp.n_states)
    tau = np.bincount(cs, weights=prob * mdp.duration, minlength=mdp.n_states)
    return P, r, tau


def firing_matrix(ss: StateSpace, mdp: MDP) -> sp.csr_matrix:
    """``F[c, t]``: expected firings of transition ``t`` in one step of MDP choice ``c``.

    Built from the state space's edges: an action transition of a vanishing marking is fired
    by the choice with its code; random transitions by the random switch (``weight / sum``);
    the timed firings of a tangible marking (edges ``FIRE``) and of a wait copy (edges
    ``WAIT_FIRE`` of its marking) by the wait choice, ``rate x mult / eta`` each. The wait
    action of a vanishing marking and a dead marking's stay fire nothing.
    """
    net = ss.net
    T = net.n_transitions
    src, trans = ss.src.astype(np.int64), ss.trans.astype(np.int64)
    wait_edge = ss.flag == WAIT_FIRE
    copies = np.flatnonzero(mdp.state_kind == WAIT_COPY)
    copy_of = np.full(ss.n_states, -1, dtype=np.int64)
    copy_of[mdp.marking[copies]] = copies
    state = np.where(wait_edge, copy_of[src], src)
    tkind = net.kind[trans]
    skind = ss.kind[src]
    code = np.where(wait_edge | (skind == TANGIBLE), WAIT, np.where(tkind == RANDOM, RANDOM_SWITCH, trans))
    timed = tkind == TIMED
    if np.any(timed & ~wait_edge & (skind != TANGIBLE)) or np.any(~timed & (wait_edge | (skind != VANISHING))):
        raise GspnrError("internal: state space edges inconsistent with their markings' kinds")
    weight = np.ones(len(src))
    weight[timed] = net.rate[trans[timed]] * ss.mult[timed] / mdp.eta
    rnd = tkind == RANDOM
    if rnd.any():
        w = net.weight[trans[rnd]]
        wsum = np.bincount(src[rnd], weights=w, minlength=ss.n_states)
        weight[rnd] = w / wsum[src[rnd]]
    # the choice of (state, code): sorted keys of all choices, searchsorted
    K = T + 4
    ckey = mdp.choice_state.astype(np.int64) * K + (mdp.code.astype(np.int64) + 3)
    order = np.argsort(ckey, kind="stable")
    ekey = state * K + (code + 3)
    pos = np.searchsorted(ckey[order], ekey)
    pos = np.minimum(pos, len(order) - 1)
    choice = order[pos]
    if len(ekey) and (np.any(state < 0) or np.any(ckey[choice] != ekey)):
        raise GspnrError("internal: the state space and the MDP do not match (an edge has no choice)")
    return sp.csr_matrix((weight, (choice, trans)), shape=(mdp.n_choices, T))


# --- structure of the chain ----------------------------------------------------------------------

def _reaching(P: sp.csr_matrix, targets: np.ndarray) -> np.ndarray:
    """States from which some target state is reachable (targets included)."""
    n = P.shape[0]
    hit = np.zeros(n, dtype=bool)
    if not np.any(targets):
        return hit
    t = np.flatnonzero(targets)
    # reverse graph plus a super source n -> every target
    coo = P.tocoo()
    rows = np.concatenate([coo.col, np.full(len(t), n)])
    cols = np.concatenate([coo.row, t])
    G = sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n + 1, n + 1))
    reached = breadth_first_order(G, n, directed=True, return_predecessors=False)
    hit[reached[reached < n]] = True
    return hit


def _reachable_from_initial(P: sp.csr_matrix) -> np.ndarray:
    seen = np.zeros(P.shape[0], dtype=bool)
    if P.shape[0]:
        seen[breadth_first_order(P, 0, directed=True, return_predecessors=False)] = True
    return seen


def _marking_text(ss: StateSpace, mdp: MDP, s: int) -> str:
    m = ss.net.marking_str(ss.markings[int(mdp.marking[s])]) or "(empty)"
    return f"[{m}]" + (" (wait copy)" if mdp.state_kind[s] == WAIT_COPY else "")


# --- objectives -----------------------------------------------------------------------------------

def check_options(objective: str, gamma: float, solver: str) -> None:
    """Refuse an unknown objective or solver, or a discount outside (0, 1)."""
    check_objective(objective)
    if solver not in SOLVERS:
        raise GspnrError(f"unknown solver '{solver}' (use {', '.join(SOLVERS)})")
    if objective == "discounted":
        check_gamma(gamma)


def evaluate(ss: StateSpace, mdp: MDP, controller: Controller, objective: str, *,
             gamma: float = 0.99, solver: str = "auto", progress: Progress | None = None,
             discount_rate: float | None = None, until: str | None = None,
             within: float | None = None) -> Evaluation:
    """The exact value of ``controller`` for ``objective`` (see the module docstring).

    No sampling, no optimization: the controller turns the MDP into a Markov chain, solved by
    sparse linear algebra (``discounted``: ``(I - gamma P_pi)^-1 r_pi``; ``total``: until a
    dead marking; ``average``: the long-run reward per unit of model time, with time
    fractions, tokens and throughputs; ``probability``, ``time`` with a target).

    Parameters
    ----------
    ss : StateSpace
        The state space the controller acts in.
    mdp : MDP
        Its MDP (built from ``ss``).
    controller : Controller
        The decision rule to evaluate.
    objective : str
        ``discounted``, ``total``, ``average``, ``probability`` or ``time``.
    gamma : float
        The discount per MDP step (``discounted``), in (0, 1).
    solver : str
        ``direct`` (sparse LU), ``iterative`` (Krylov, checked residuals) or ``auto`` (direct
        up to :data:`~gspnr_cli.planning.linear.DIRECT_MAX_STATES` unknowns per system).
    progress : Progress, optional
        Told each phase and, for the iterative solver, its iterations and residual.
    discount_rate : float, optional
        ``discounted`` only: discount per unit of model time instead of ``gamma`` per step
        (:func:`~gspnr_cli.planning.time_discount.evaluate_time_discounted`).
    until : str, optional
        A marking predicate (``probability``, ``time``, ``total``): the probability of
        reaching it, or the expected time or reward until it, infinite where it is missed
        with positive probability (:func:`~gspnr_cli.planning.goals.chain_values`).
    within : float, optional
        With ``probability`` and ``until``: the probability of reaching it within that many
        time units (the module docstring; the only objective of a :class:`TimedController`).

    Returns
    -------
    Evaluation

    Raises
    ------
    GspnrError
        An unknown objective or solver, ``gamma`` outside (0, 1), ``probability``/``time``
        without ``until`` (or ``until`` with another objective), ``within`` without both, a
        time-dependent controller without ``within``; ``total`` with a reachable recurrent
        class that earns reward, ``average`` with a reachable loop of immediate choices (both
        naming a marking); an MDP not built from ``ss``.

    Example
    -------
    >>> from gspnr_cli import build_mdp, explore, load_net, uniform
    >>> ss = explore(load_net("models/navigation.yaml"))
    >>> mdp = build_mdp(ss)
    >>> ev = evaluate(ss, mdp, uniform(mdp), "average")
    >>> # each robot alone: L2 (20 + 20 time units) or L3 (10 + 10), each with probability 1/2,
    >>> # so it is on its way to L3 1/6 of the time and fires GoL1-L3 (reward 5) 1/60 per unit
    >>> # of time; the place reward (1) counts while >= 1 robot is there: 1 - (5/6)**2
    >>> abs(ev.value - (1 - (5 / 6) ** 2 + 2 * 5 / 60)) < 1e-12
    True
    >>> round(float(ev.tokens.sum()), 12)  # time-averaged tokens: the two robots
    2.0
    """
    check_options(objective, gamma, solver)
    _check_within(controller, objective, until, within)
    if (until is None and objective in ("probability", "time")) or \
            (until is not None and objective not in ("probability", "time", "total")):
        raise GspnrError(f"objective {objective}: probability and time need a target (until), and a target goes "
                         f"with probability, time or total only")
    if mdp.n_markings != ss.n_states:
        raise GspnrError("internal: the MDP was not built from this state space")
    t0 = time.perf_counter()
    report = progress or quiet
    report("markov chain", None, None)
    P, r, tau = markov_chain(mdp, controller)
    report("recurrent classes", None, None)
    cls = _recurrent_classes(P)
    stats: dict[str, Any] = {}
    base = dict(objective=objective, controller=controller.name, transitions=ss.net.transitions,
                places=ss.net.places, n_states=mdp.n_states, missing=int(np.count_nonzero(controller.missing)),
                eta=float(mdp.eta), recurrent_classes=cls.k, extra=stats)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate
        from gspnr_cli.planning.goals import chain_values, target_states

        target = target_states(ss.markings, mdp, parse_predicate(until, ss.net.places, "until").holds)
        if within is not None:
            report(f"probability within {within:g}", None, None)
            v = _within(mdp, controller, target, within, stats)
            return Evaluation(values=v, value=float(v[0]), seconds=time.perf_counter() - t0, within=float(within),
                              **base)
        report(f"{objective} until the target", None, None)
        v = chain_values(P, target, objective, tau if objective == "time" else r, solver, stats)
        return Evaluation(values=v, value=float(v[0]), seconds=time.perf_counter() - t0, **base)
    if objective == "discounted" and discount_rate is not None:
        from gspnr_cli.planning.time_discount import evaluate_time_discounted

        v, g, stats["bound"] = evaluate_time_discounted(mdp, controller.prob, discount_rate, solver, stats, report)
        return Evaluation(values=v, value=float(v[0]), gamma=g, seconds=time.perf_counter() - t0, **base)
    if objective == "discounted":
        n = mdp.n_states
        v = LinearSystem(sp.identity(n, format="csr") - gamma * P, solver, stats, report, "values").solve(r)
        # sound bound on the distance to the exact values, from the residual of the full chain
        stats["bound"] = float(np.max(np.abs(r + gamma * (P @ v) - v), initial=0.0)) / (1.0 - gamma)
        return Evaluation(values=v, value=float(v[0]), gamma=gamma, seconds=time.perf_counter() - t0, **base)
    if objective == "total":
        v = _total(ss, mdp, P, r, cls, solver, stats, report)
        return Evaluation(values=v, value=float(v[0]), seconds=time.perf_counter() - t0, **base)
    return _average(ss, mdp, controller, P, r, tau, cls, solver, stats, base, t0, report)


def _check_within(controller: Controller, objective: str, until: str | None, within: float | None) -> None:
    """Refuse a time bound without ``probability`` and a target, and a time-dependent controller
    without a time bound."""
    if within is not None:
        from gspnr_cli.planning.bounded import check_within

        check_within(within, "within")
        if objective != "probability" or until is None:
            raise GspnrError("within (a time bound) goes with objective probability and a target (until)")
    elif isinstance(controller, TimedController):
        raise ParameterError(literal(f"{controller.name}: ") + "a time-dependent policy (solve {}) is evaluated "
                             "with {} probability {} PRED {} T", "within", "objective", "until", "within")


def _within(mdp: MDP, controller: Controller, target: np.ndarray, within: float, stats: dict) -> np.ndarray:
    """The probability of reaching ``target`` within ``within`` under ``controller`` (stationary
    or time-dependent), per state; ``stats["bound"]``: how far below the exact values at most."""
    from gspnr_cli.planning.bounded import Schedule, evaluate_bounded

    schedule = None
    if isinstance(controller, TimedController):
        base = np.minimum.reduceat(np.where(controller.prob >= 1.0, np.arange(mdp.n_choices), mdp.n_choices),
                                   mdp.row_start[:-1])
        schedule = Schedule.from_segments(controller.seg_ptr, controller.seg_left, controller.seg_choice, base,
                                          controller.deadline)
        stats["timed"] = True
    v, stats["bound"] = evaluate_bounded(mdp, target, within, np.asarray(controller.prob, dtype=np.float64),
                                         schedule)
    return v


def _total(ss: StateSpace, mdp: MDP, P: sp.csr_matrix, r: np.ndarray, cls: _Classes, solver: str,
           stats: dict, progress: Progress | None = None) -> np.ndarray:
    rec = cls.label >= 0
    bad_class = np.zeros(cls.k, dtype=bool)
    bad_class[cls.label[rec & (r != 0)]] = True
    bad = rec & bad_class[np.maximum(cls.label, 0)]
    undefined = _reaching(P, bad)
    if undefined[0]:
        reach = _reachable_from_initial(P)
        s = int(np.flatnonzero(bad & reach & (r != 0))[0])
        raise ParameterError(literal(
            f"total reward is infinite or undefined for this policy: it reaches a recurrent class "
            f"that earns reward forever, e.g. at marking {_marking_text(ss, mdp, s)} (reward "
            f"{r[s]:g} per step); ") + "use {} discounted or {} average", "objective", "objective")
    v = np.zeros(mdp.n_states)
    T = np.flatnonzero(~rec & ~undefined)  # their successors are never undefined
    if len(T):
        v[T] = _transient_system(P, T, solver, stats, progress, "transient values").solve(r[T])
    v[undefined] = np.nan
    return v


def _average(ss: StateSpace, mdp: MDP, controller: Controller, P: sp.csr_matrix, r: np.ndarray,
             tau: np.ndarray, cls: _Classes, solver: str, stats: dict, base: dict, t0: float,
             progress: Progress | None = None) -> Evaluation:
    n = mdp.n_states
    rec = cls.label >= 0
    R, T = np.flatnonzero(rec), np.flatnonzero(~rec)
    pos_R = np.full(n, -1, dtype=np.int64)
    pos_R[R] = np.arange(len(R))
    lab = cls.label[R]
    # pin each class at a state with a large stationary mass: pinned at a rare marking (mass
    # 1e-20 of the class's) the system is so ill-conditioned that a small backward error
    # says nothing about the solution
    pins = heavy_states(P[R][:, R].tocsr(), lab)
    pi = _stationary(P, R, lab, pins, solver, stats, progress)
    num = np.bincount(lab, weights=pi * r[R], minlength=cls.k)
    den = np.bincount(lab, weights=pi * tau[R], minlength=cls.k)
    zeno = ~(den > 0)
    zeno_state = rec & zeno[np.maximum(cls.label, 0)]
    undefined = _reaching(P, zeno_state)
    if undefined[0]:
        reach = _reachable_from_initial(P)
        s = int(np.flatnonzero(zeno_state & reach)[0])
        raise GspnrError(
            f"long-run average is undefined for this policy: it reaches a loop of immediate choices "
            f"where time never passes (zeno), e.g. at marking {_marking_text(ss, mdp, s)}")
    gain_class = np.where(zeno, 0.0, num / np.where(zeno, 1.0, den))
    g = np.zeros(n)
    g[R] = gain_class[lab]
    absorb = np.zeros(cls.k)  # probability of ending in each class, from the initial state
    if len(T):
        system = _transient_system(P, T, solver, stats, progress, "absorption")
        P_TR = P[T][:, R].tocsr()
        g[T] = system.solve(P_TR @ g[R])
    if rec[0]:
        absorb[cls.label[0]] = 1.0
    else:
        e0 = np.zeros(len(T))
        e0[0] = 1.0  # state 0 is the first transient state (T is sorted)
        visits = system.solve(e0, trans=True)  # expected visits to each transient state from state 0
        absorb = np.bincount(lab, weights=P_TR.T @ visits, minlength=cls.k)
    steps = np.zeros(n)  # x(s): long-run steps per unit of time in s, from the initial state
    steps[R] = absorb[lab] * pi / np.where(zeno, 1.0, den)[lab]
    (progress or quiet)("throughputs", None, None)
    F = firing_matrix(ss, mdp)
    xc = steps[mdp.choice_state] * np.asarray(controller.prob, dtype=np.float64)  # rate of each choice
    throughput = np.asarray(F.T @ xc).ravel()
    occupancy = steps * tau
    tokens = occupancy @ ss.markings[mdp.marking].astype(np.float64)
    kinds = {"tangible": TANGIBLE, "wait": WAIT_COPY, "dead": DEAD}
    fractions = {name: float(occupancy[mdp.state_kind == k].sum()) for name, k in kinds.items()}
    g[undefined] = np.nan
    return Evaluation(values=g, value=float(g[0]), throughput=throughput, tokens=tokens,
                      time_fraction=fractions, reward_rate=float(steps @ r),
                      seconds=time.perf_counter() - t0, **base)
