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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.mdp import MDP
from gspnr_cli.planning.policy import Policy
from gspnr_cli.planning.reachability import StateSpace

__all__ = ["Controller", "from_policy", "uniform", "first", "deterministic"]


@dataclass(frozen=True, eq=False)
class Controller:
    name: str
    prob: np.ndarray  # (n_choices,) float64, sums to 1 over each state's choices
    missing: np.ndarray  # (n_states,) bool: decided by the fallback, not by the policy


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
    """Uniform over the choices of each state."""
    n = np.diff(mdp.row_start)
    return Controller(name, 1.0 / np.repeat(n, n).astype(np.float64), np.zeros(mdp.n_states, dtype=bool))


def first(mdp: MDP, name: str = "first") -> Controller:
    """The first choice of each state."""
    return deterministic(name, mdp, mdp.row_start[:-1])


def from_policy(policy: Policy, ss: StateSpace, mdp: MDP, name: str = "policy") -> Controller:
    """The controller of a solved policy on the MDP of the same net (same exploration options).

    Refuses a policy from another net (``net_id``), or one solved with other exploration
    options (``--allow-wait``), which shows as different states.
    """
    policy.check_net(ss.net, name)
    same = (policy.n_states == mdp.n_states and
            np.array_equal(policy.markings.astype(np.int64), ss.markings[mdp.marking].astype(np.int64)) and
            np.array_equal(policy.kind, mdp.state_kind))
    if not same:
        wait = bool(policy.params.get("allow_wait", False))
        raise GspnrError(f"{name}: the policy's states do not match this net's MDP "
                         f"(the policy was solved {'with' if wait else 'without'} --allow-wait)")
    cs = mdp.choice_state
    match = mdp.code == policy.action[cs]
    if np.bincount(cs[match], minlength=mdp.n_states).min(initial=1) != 1:
        raise GspnrError(f"{name}: the policy names an action that is not enabled in its state")
    return Controller(name, match.astype(np.float64), np.zeros(mdp.n_states, dtype=bool))
