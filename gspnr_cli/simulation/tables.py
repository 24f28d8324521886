"""The flat tables the simulation engines run on, their configuration and their results.

Every outcome of every MDP state (choice x transition) is one row of a flat table sorted by
state, with the key ``state + cumulative probability``, so one ``searchsorted`` samples the
next event of all active runs at once (:func:`sample_outcomes`). Runs are cut into fixed
batches of :data:`BATCH` runs that draw random numbers in blocks of :data:`BLOCK` events
(see :mod:`gspnr_cli.simulation.engine`). Semantics: ``docs/simulation.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gspnr_cli.control.controllers import Controller
from gspnr_cli.errors import GspnrError, ParameterError, Spelled, literal
from gspnr_cli.planning.mdp import MDP, RANDOM_SWITCH, WAIT, WAIT_COPY
from gspnr_cli.model.net import RANDOM, marking_text
from gspnr_cli.planning.reachability import DEAD, TANGIBLE, WAIT_FIRE, StateSpace

__all__ = ["BATCH", "BLOCK", "CI_METHOD", "F_DEAD", "F_HOPELESS", "F_MISSING", "F_TARGET", "F_ZENO", "GUIDE",
           "MissingStateError", "RunData", "SimConfig", "Tables", "build_tables", "sample_outcomes", "sampling_keys"]
__all__ += ["_missing_error", "_zeno_error"]  # shared with engine and durations

BATCH = 64  # runs per random stream
BLOCK = 64  # events per block of random numbers (and per flush of the firing buffer)
GUIDE = 8  # guide-table buckets per state (a power of two: state + j/GUIDE is exact)
F_DEAD, F_TARGET, F_HOPELESS, F_MISSING, F_ZENO = 1, 2, 4, 8, 16
CI_METHOD = "Student t, 95%, across runs"


@dataclass(frozen=True, eq=False)
class Tables:
    """Per-state sampling tables of one controller on one MDP.

    Outcomes (rows sorted by state): ``key = state + cumulative probability`` (the last
    outcome of a state has key ``state + 1``), ``dst`` MDP state, ``trans`` the transition
    fired (-1 for the move to a wait copy), ``reward`` (transition reward), ``code`` the
    controller's choice (MDP code). Per state: ``inv_rate`` mean sojourn (0 vanishing,
    1/exit rate timed, inf dead), ``rho`` place reward rate (timed states only), ``flags``
    (dead, target, hopeless, missing bits), ``marking`` index of the state's marking.
    """

    key: np.ndarray
    dst: np.ndarray
    trans: np.ndarray
    reward: np.ndarray
    code: np.ndarray
    inv_rate: np.ndarray
    rho: np.ndarray
    flags: np.ndarray
    marking: np.ndarray
    markings: np.ndarray  # (markings, places) of the state space
    n_transitions: int
    outcome_state: np.ndarray
    guide: np.ndarray  # (S * GUIDE,) first outcome with key > state + j / GUIDE (Chen-Asau guide table)

    @property
    def n_states(self) -> int:
        return len(self.inv_rate)


def _outcomes(ss: StateSpace, mdp: MDP):
    """Every (state, choice code, within-choice probability, dst, transition) of the MDP."""
    net = ss.net
    N, S = ss.n_states, mdp.n_states
    src, trans = ss.src.astype(np.int64), ss.trans.astype(np.int64)
    dst, flag = ss.dst.astype(np.int64), ss.flag
    copy_of = np.full(N, -1, dtype=np.int64)
    copy_of[mdp.marking[N:]] = np.arange(N, S)
    state = np.where(flag == WAIT_FIRE, copy_of[src], src)
    timed = (flag == WAIT_FIRE) | (ss.kind[src] == TANGIBLE)
    rnd = ~timed & (net.kind[trans] == RANDOM)
    code = np.where(timed, WAIT, np.where(rnd, RANDOM_SWITCH, trans))
    rate = np.where(timed, np.nan_to_num(net.rate[trans]) * ss.mult, 0.0)
    weight = np.where(rnd, np.nan_to_num(net.weight[trans]), 0.0)
    exit_rate = np.bincount(state[timed], weights=rate[timed], minlength=S)
    wsum = np.bincount(state[rnd], weights=weight[rnd], minlength=S)
    within = np.ones(len(src))
    within[timed] = rate[timed] / exit_rate[state[timed]]
    within[rnd] = weight[rnd] / wsum[state[rnd]]
    # the wait action of a vanishing marking: a move to its copy, no firing
    copies = np.arange(N, S)
    state = np.concatenate([state, mdp.marking[N:]])
    code = np.concatenate([code, np.full(len(copies), WAIT)])
    within = np.concatenate([within, np.ones(len(copies))])
    dst = np.concatenate([dst, copies])
    trans = np.concatenate([trans, np.full(len(copies), -1)])
    return state, code, within, dst, trans, exit_rate


def _choice_index(mdp: MDP, state: np.ndarray, code: np.ndarray, T: int) -> np.ndarray:
    cs = mdp.choice_state.astype(np.int64)
    ck = cs * (T + 3) + (mdp.code.astype(np.int64) + 3)
    sorter = np.argsort(ck, kind="stable")
    ok = state * (T + 3) + (code + 3)
    pos = np.searchsorted(ck[sorter], ok)
    pos = np.minimum(pos, len(ck) - 1)
    c = sorter[pos]
    if not np.array_equal(ck[c], ok):  # pragma: no cover - a state space / MDP mismatch
        raise ValueError("an outcome without its MDP choice")
    return c


def sampling_keys(state: np.ndarray, prob: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """Keys ``state + cumulative probability`` (normalized per state, the last exactly
    ``state + 1``) of outcomes sorted by state, and the guide table (``S * GUIDE`` int32)."""
    if len(state) == 0:
        return np.zeros(0), np.zeros(S * GUIDE, dtype=np.int32)
    counts = np.bincount(state, minlength=S)
    start = np.concatenate([[0], np.cumsum(counts)])
    csum = np.cumsum(prob)
    before = np.where(start[:-1] > 0, csum[np.maximum(start[:-1] - 1, 0)], 0.0)
    within_cum = csum - before[state]
    total = np.zeros(S)
    has = counts > 0
    total[has] = within_cum[start[1:][has] - 1]
    within_cum = np.minimum(within_cum / total[state], 1.0)
    within_cum[start[1:][has] - 1] = 1.0
    key = state + within_cum
    marks = (np.arange(S, dtype=np.float64)[:, None] + np.arange(GUIDE) / GUIDE).ravel()
    guide = np.minimum(np.searchsorted(key, marks, side="right"), max(len(key) - 1, 0))
    return key, guide.astype(np.int32)


def sample_outcomes(key: np.ndarray, guide: np.ndarray, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The outcome index of state ``s[i]`` for uniform ``u[i]``: the first key > s + u.

    The guide table's bucket of ``u`` gives the first candidate; step forward past keys <= s + u
    (usually zero or one step: a bucket rarely holds more than one outcome boundary)."""
    last = len(key) - 1
    q = s + u
    kk = guide[s * GUIDE + (u * GUIDE).astype(np.int64)].astype(np.int64, copy=False)
    adv = key[kk] <= q
    while np.count_nonzero(adv):
        kk += adv
        np.minimum(kk, last, out=kk)
        adv = (key[kk] <= q) & (kk < last)
    return kk


def build_tables(ss: StateSpace, mdp: MDP, controller: Controller, target: np.ndarray | None = None,
                 stop_hopeless: bool = False) -> Tables:
    """The sampling tables of ``controller`` (see :class:`Tables`).

    ``target[m]`` (per marking): the ``--until`` predicate; with ``stop_hopeless``, states
    from which the controller can never reach a target are flagged so runs stop there.
    """
    net = ss.net
    T, S = net.n_transitions, mdp.n_states
    state, code, within, dst, trans, exit_rate = _outcomes(ss, mdp)
    c = _choice_index(mdp, state, code, T)
    prob = controller.prob[c] * within
    keep = prob > 0
    state, code, prob, dst, trans = state[keep], code[keep], prob[keep], dst[keep], trans[keep]
    order = np.argsort(state, kind="stable")
    state, code, prob, dst, trans = state[order], code[order], prob[order], dst[order], trans[order]
    key, guide = sampling_keys(state, prob, S)

    kind = mdp.state_kind
    timed = (kind == TANGIBLE) | (kind == WAIT_COPY)
    inv_rate = np.zeros(S)
    inv_rate[timed] = 1.0 / exit_rate[timed]
    inv_rate[kind == DEAD] = np.inf
    m = ss.markings.astype(np.float64)
    place_rate = (m > 0) @ net.place_reward + m @ net.place_reward_per_token
    rho = np.where(timed, place_rate[mdp.marking], 0.0)
    flags = np.zeros(S, dtype=np.uint8)
    flags[kind == DEAD] |= F_DEAD
    flags[np.asarray(controller.missing, dtype=bool)] |= F_MISSING
    if target is not None:
        tgt = np.asarray(target, dtype=bool)[mdp.marking]
        flags[tgt] |= F_TARGET
        if stop_hopeless:
            flags[~_can_reach(state, dst, tgt, S)] |= F_HOPELESS
    flags[_zeno(state, dst, inv_rate == 0, S)] |= F_ZENO
    rew = net.transition_reward[np.maximum(trans, 0)] * (trans >= 0)
    return Tables(guide=guide, key=key, dst=dst.astype(np.int32), trans=trans.astype(np.int32), reward=rew,
                  code=code.astype(np.int32),
                  inv_rate=inv_rate, rho=rho, flags=flags, marking=mdp.marking.astype(np.int64),
                  markings=ss.markings, n_transitions=T, outcome_state=state)


def _zeno(src: np.ndarray, dst: np.ndarray, vanishing: np.ndarray, S: int) -> np.ndarray:
    """Vanishing states the controller can never leave for a timed one: closed classes of
    immediate choices, where time would stop."""
    from scipy.sparse.csgraph import connected_components

    inner = vanishing[src] & vanishing[dst]
    g = sp.csr_matrix((np.ones(int(inner.sum()), dtype=np.int8), (src[inner], dst[inner])), shape=(S, S))
    _, label = connected_components(g, directed=True, connection="strong")
    from_v = vanishing[src]
    leaves = from_v & (~vanishing[dst] | (label[dst] != label[src]))
    exits = np.zeros(int(label.max()) + 1 if S else 0, dtype=bool)
    exits[label[src[leaves]]] = True
    return vanishing & ~exits[label]


def _can_reach(src: np.ndarray, dst: np.ndarray, target: np.ndarray, S: int) -> np.ndarray:
    """States with a positive-probability path to a target state."""
    from scipy.sparse.csgraph import breadth_first_order

    hub = S
    rows = np.concatenate([dst, np.full(int(target.sum()), hub)])
    cols = np.concatenate([src, np.flatnonzero(target)])
    g = sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(S + 1, S + 1))
    seen = breadth_first_order(g, hub, directed=True, return_predecessors=False)
    out = np.zeros(S + 1, dtype=bool)
    out[seen] = True
    return out[:S]


@dataclass(frozen=True)
class SimConfig:
    """How to simulate: the number of runs, their horizon, the seed and what to record.

    Runs are cut into batches of :data:`BATCH` runs; batch ``b`` draws its random numbers from
    ``numpy.random.SeedSequence(seed, spawn_key=(b,))``, so the numbers run ``r`` uses depend
    only on ``(seed, r)``: the same seed gives the same results, whatever the number of jobs,
    and policies simulated with one seed share their streams (common random numbers).

    Attributes
    ----------
    runs : int
        Runs to simulate (>= 1).
    horizon : float
        Model time each run covers (the sojourn in progress is cut there); ``inf`` only with a
        target (``--until``), each run then ending when it is reached.
    seed : int
        The seed of all random streams.
    grid : int
        Points of the time grid from 0 to ``horizon`` (:attr:`grid_times`) at which
        ``RunData.grid_*`` record each run (0: none).
    track : tuple of int
        Transitions (indices) whose cumulative firings are recorded on the grid and summed
        under ``tracked`` in the summary.
    on_missing : str
        ``"random"`` (visits to states the controller has no decision for are counted) or
        ``"error"`` (the first such visit raises, naming ``label`` and the marking).
    traces : bool
        Record every event (``RunData.traces``).
    max_events : int or None
        Events per run before it is stopped and counted as truncated (default: unbounded
        with a finite horizon).
    label : str
        The policy's name in error messages.

    Example
    -------
    >>> cfg = SimConfig(runs=10, horizon=100.0, grid=5)
    >>> cfg.grid_times
    array([  0.,  25.,  50.,  75., 100.])
    >>> len(SimConfig(runs=10, horizon=float("inf")).grid_times)  # no grid without a horizon
    0
    """

    runs: int
    horizon: float  # model time; inf with --until only
    seed: int = 0
    grid: int = 100  # time-grid points (0: none)
    track: tuple[int, ...] = ()  # transitions counted on the grid
    on_missing: str = "random"  # or 'error'
    traces: bool = False
    max_events: int | None = None  # per run (default: unbounded with a finite horizon)
    label: str = "policy"

    @property
    def grid_times(self) -> np.ndarray:
        """``grid`` evenly spaced times from 0 to ``horizon``; none when ``grid <= 0`` or the
        horizon is infinite."""
        if self.grid <= 0 or not math.isfinite(self.horizon):
            return np.zeros(0)
        return np.linspace(0.0, self.horizon, self.grid)


@dataclass
class RunData:
    """Per-run results, in run order (what both simulators produce)."""

    end_time: np.ndarray  # (R,) model time the run covered
    reward: np.ndarray  # (R,)
    events: np.ndarray  # (R,) firings and moves to wait copies
    firings: np.ndarray  # (R, T) int64
    firing_time: np.ndarray  # (R, T) sum of firing times (for time-averaged tokens)
    final_marking: np.ndarray  # (R, P) int64
    hit_time: np.ndarray  # (R,) nan when the --until predicate was not reached
    missing_visits: np.ndarray  # (R,)
    truncated: np.ndarray  # (R,) bool: stopped by max_events
    grid_state: np.ndarray  # (R, G) marking index at each grid time
    grid_reward: np.ndarray  # (R, G) cumulative reward
    grid_tracked: np.ndarray  # (R, K, G) cumulative firings of tracked transitions
    traces: dict[str, np.ndarray] | None = None  # run, time, trans, marking, code (firings in order)

    @staticmethod
    def concat(parts: list["RunData"]) -> "RunData":
        out = {}
        for name in ("end_time", "reward", "events", "firings", "firing_time", "final_marking", "hit_time",
                     "missing_visits", "truncated", "grid_state", "grid_reward", "grid_tracked"):
            out[name] = np.concatenate([getattr(p, name) for p in parts])
        tr = None
        if parts and parts[0].traces is not None:
            tr = {k: np.concatenate([p.traces[k] for p in parts]) for k in parts[0].traces}
        return RunData(**out, traces=tr)


#: How to decide the states a policy has no decision for instead (the command line: its option).
_FALL_BACK = Spelled("on_missing='random'", "--on-missing random")


class MissingStateError(ParameterError):
    """A run reached a state its controller has no decision for (``on_missing='error'``).

    Its message ends with how to decide those states uniformly instead:
    ``on_missing='random'``, which the command line shows as ``--on-missing random``.
    """

    @classmethod
    def reached(cls, label: str, marking: str) -> "MissingStateError":
        """The error of policy ``label`` reaching the marking ``marking`` (its text) in a run."""
        return cls(literal(f"policy '{label}' has no decision for the marking [{marking}] reached in a run ")
                   + "(use {} to fall back to a uniform choice)", _FALL_BACK)


def _marking_text(tab: Tables, state: int, places: tuple[str, ...] | None) -> str:
    m = tab.markings[tab.marking[state]]
    text = marking_text(places, m) if places else f"state {state}"
    return text or "empty"


def _zeno_error(cfg: SimConfig, tab: Tables, state: int, places: tuple[str, ...] | None) -> GspnrError:
    return GspnrError(f"policy '{cfg.label}' loops through immediate choices forever (time stops) from the "
                      f"marking [{_marking_text(tab, state, places)}] reached in a run")


def _missing_error(cfg: SimConfig, tab: Tables, state: int, net_places: tuple[str, ...] | None) -> GspnrError:
    return MissingStateError.reached(cfg.label, _marking_text(tab, state, net_places))
