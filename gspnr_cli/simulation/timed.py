"""Simulation of a time-dependent policy (``solve --within T``, docs/objectives.md).

A :class:`~gspnr_cli.control.controllers.TimedController` chooses by the time left, its
``deadline`` minus the run's model time. The compiled table engine samples one stationary
table, so these runs go through the vectorized simulator of
:mod:`gspnr_cli.simulation.durations` (all active runs advance together, one numpy step per
event) with the hook :class:`TimedChoices`: the table holds the outcomes of *every* choice (the
uniform controller's table), and at each event a run in a vanishing marking takes the
controller's choice for its time left, its outcome drawn within that choice from the same
uniform the table would have used; a run in a tangible marking or a wait copy waits Exp(exit
rate) (its standard exponential times the mean sojourn) and fires by the table. The random
numbers are the batches' own streams, so ``--jobs`` does not change results.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from gspnr_cli.control.controllers import TimedController, uniform
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.reachability import StateSpace
from gspnr_cli.simulation.tables import RunData, SimConfig, Tables, _choice_index, build_tables, sample_outcomes, \
    sampling_keys

__all__ = ["TimedTables", "build_timed_tables", "run_group_timed"]


@dataclass(frozen=True, eq=False)
class TimedTables:
    """The uniform controller's table ``tab`` and, per outcome of it, the sampling keys within
    its choice (``ckey``, ``cguide`` over choices; ``corder`` maps back to ``tab``'s outcomes);
    ``base``: each state's choice when its controller has no segments."""

    tab: Tables
    ctl: TimedController
    ckey: np.ndarray
    cguide: np.ndarray
    corder: np.ndarray
    base: np.ndarray
    decides: np.ndarray  # per state: a vanishing state with more than one choice


def build_timed_tables(ss: StateSpace, mdp: MDP, ctl: TimedController, target: np.ndarray | None,
                       stop_hopeless: bool = False) -> TimedTables:
    """The tables of :func:`run_group_timed` for ``ctl`` on ``mdp`` (``target`` per marking; with
    ``stop_hopeless``, runs stop where no choice can reach a target any more)."""
    tab = build_tables(ss, mdp, uniform(mdp), target, stop_hopeless=stop_hopeless)
    st = tab.outcome_state.astype(np.int64)
    start = np.searchsorted(st, np.arange(mdp.n_states))
    first = np.arange(len(st)) == start[st]
    prev = np.concatenate([[0.0], tab.key[:-1]])
    prob = np.where(first, tab.key - st, tab.key - prev)  # the uniform controller's, per outcome
    choice = _choice_index(mdp, st, tab.code.astype(np.int64), ss.net.n_transitions)
    order = np.argsort(choice, kind="stable")
    ckey, cguide = sampling_keys(choice[order], prob[order], mdp.n_choices)
    base = np.minimum.reduceat(np.where(ctl.prob >= 1.0, np.arange(mdp.n_choices), mdp.n_choices),
                               mdp.row_start[:-1])
    decides = (tab.inv_rate == 0) & (np.diff(mdp.row_start) > 1)
    return TimedTables(tab, ctl, ckey, cguide, order, base.astype(np.int64), decides)


class TimedChoices:
    """The hooks :func:`gspnr_cli.simulation.durations._vector_group` calls, for a time-dependent
    controller (no state of its own: the choice is a function of the state and the time)."""

    def __init__(self, tt: TimedTables):
        self.tt = tt

    def start(self, n: int, batches: list, s: np.ndarray) -> None:
        pass

    def refill(self, rng: np.random.Generator, size: int, cols: np.ndarray, rows_in_batch: np.ndarray) -> None:
        pass

    def compact(self, keep: np.ndarray) -> None:
        pass

    def after(self, s: np.ndarray, over: np.ndarray, t: np.ndarray, k: int, ev: np.ndarray) -> None:
        pass

    def choose(self, s: np.ndarray, t: np.ndarray, u: np.ndarray, e: np.ndarray, kk: np.ndarray):
        """Per run: the outcome of its event and how long it takes (see the module docstring)."""
        tt = self.tt
        with np.errstate(invalid="ignore"):
            tau = np.where(tt.tab.inv_rate[s] > 0, e * tt.tab.inv_rate[s], 0.0)
        rows = np.flatnonzero(tt.decides[s])
        if not len(rows):
            return kk, tau
        st = s[rows]
        c = tt.ctl.choice_at(st, tt.ctl.deadline - t[rows], tt.base[st])
        kk = kk.copy()
        kk[rows] = tt.corder[sample_outcomes(tt.ckey, tt.cguide, c, u[rows])]
        return kk, tau


def run_group_timed(tt: TimedTables, cfg: SimConfig, batches: list[int], places: tuple[str, ...] | None = None,
                    progress: Callable[[int], None] | None = None) -> RunData:
    """Simulate the runs of ``batches`` under the time-dependent controller of ``tt``."""
    from gspnr_cli.simulation.durations import _vector_group

    return _vector_group(tt.tab, cfg, batches, places, progress, TimedChoices(tt))
