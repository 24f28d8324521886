"""Expected total reward until a dead marking (or forever in a zero-reward end component)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from gspnr_cli.errors import ParameterError, literal
from gspnr_cli.planning.mdp import MDP, RANDOM_SWITCH, WAIT, maximal_end_components
from gspnr_cli.planning.quotient import expand, pi_transient, quotient, stay_or_first
from gspnr_cli.planning.solution import Solution

__all__ = ["solve_total"]


def solve_total(mdp: MDP, maximize: bool = True, epsilon: float = 1e-6,
                describe: Callable[[int], str] | None = None,
                transitions: Sequence[str] | None = None) -> Solution:
    """Expected total reward until a dead marking (or forever in a zero-reward end component).

    Refused when an end component carries non-zero reward (the total is unbounded or
    undefined). Otherwise every end component is collapsed (it may be left by any of its
    choices, or stayed in with reward 0) and the quotient, where every policy terminates, is
    solved exactly by policy iteration.
    """
    mec, internal = maximal_end_components(mdp)
    bad = internal & (mdp.reward != 0)
    if bad.any():
        c = int(np.flatnonzero(bad)[0])
        raise ParameterError(literal(_unbounded_message(mdp, c, describe, transitions)) + "; use {} discounted or {} "
                             "average", "objective", "objective")
    k = int(mec.max()) + 1 if (mec >= 0).any() else 0
    Q, row_start, reward, origin, node = quotient(mdp, mec, internal, mdp.reward, np.zeros(k))
    start = stay_or_first(origin, row_start)
    v, qchoice, it, residual = pi_transient(Q, row_start, reward, maximize, start)
    choice = expand(mdp, mec, internal, node, origin, qchoice, None)
    values = v[node]
    return Solution(values, choice, it, residual, "total", "policy-iteration", maximize, {"epsilon": epsilon})


def _unbounded_message(mdp: MDP, c: int, describe: Callable[[int], str] | None = None,
                       transitions: Sequence[str] | None = None) -> str:
    """The refusal, in model terms: the marking (``describe(state)``, else the MDP state) and
    what the robots do there, again and again, that pays a reward."""
    s, code = int(mdp.choice_state[c]), int(mdp.code[c])
    where = f"marking {describe(s)}" if describe is not None else f"MDP state {s}"
    if code == WAIT:
        what = "wait (time passes, and the place rewards of the marking accrue)"
    elif code == RANDOM_SWITCH:
        what = "take the random switch (it pays a transition reward)"
    elif code >= 0:
        name = f"'{transitions[code]}'" if transitions is not None and code < len(transitions) else f"#{code}"
        what = f"fire {name} (reward {float(mdp.reward[c]):g})"
    else:
        what = "stay"
    return (f"total reward is unbounded or undefined: in {where} the robots can {what} and come back to it "
            f"forever, so the reward adds up without end (no dead marking stops it)")
