"""Policies: which action the team takes in each decision marking, as plain arrays.

A :class:`Policy` covers every state of the MDP it was solved on (markings, then wait
copies). ``action[s]`` is a transition index (an ``action`` transition fired), or one of the
codes ``RANDOM_SWITCH`` (let chance pick among the enabled random transitions), ``WAIT``
(let time pass: tangible markings, wait copies, and the wait action of a vanishing marking),
``STAY`` (dead marking).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gspnr_cli import __version__
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.mdp import CODE_NAMES, MDP, RANDOM_SWITCH, STAY, WAIT, WAIT_COPY
from gspnr_cli.model.net import Net, marking_text
from gspnr_cli.planning.reachability import STATE_KIND_NAMES, StateSpace
from gspnr_cli.planning.solvers import Solution

FORMAT = "gspnr-policy/1"
FORMAT_TIMED = "gspnr-policy/2"  # with a time-dependent decision rule (``--within``): older readers refuse it
KIND_NAMES = STATE_KIND_NAMES + ("wait copy",)
MAX_TOKENS = int(np.iinfo(np.int64).max)  # a --marking count (marking vectors are int64)

__all__ = ["Policy", "from_solution", "parse_marking", "FORMAT", "FORMAT_TIMED", "KIND_NAMES", "RANDOM_SWITCH", "WAIT",
           "STAY"]


@dataclass(frozen=True, eq=False)
class Policy:
    """A solved policy: the action in every state of the MDP it was solved on, as plain arrays.

    It covers the markings, then the wait copies (see the module docstring for the codes);
    :func:`from_solution` makes it, :mod:`gspnr_cli.planning.policy_file` writes and reads it
    (``policy.npz``), :func:`gspnr_cli.from_policy` turns it back into a controller on the
    same net (checked by ``net_id``).

    Attributes
    ----------
    markings : ndarray, shape (states, places)
        Each state's marking (smallest unsigned dtype).
    kind : ndarray of uint8, shape (states,)
        Tangible, vanishing, dead, wait copy (:data:`KIND_NAMES`).
    action : ndarray of int32, shape (states,)
        A transition index or a code (``RANDOM_SWITCH``, ``WAIT``, ``STAY``).
    values : ndarray of float64, shape (states,)
        The solved values.
    n_choices : ndarray, shape (states,)
        How many choices the state had (:meth:`decisions`: those with more than one).
    places, transitions : tuple of str
        The net's names.
    net_id : str
        The net it was solved for (:meth:`check_net`).
    objective : str
        What was solved.
    params : dict
        The settings solved with (``gamma``, ``epsilon``, ``allow_wait``, ``within``, ...).
    eta : float
        The MDP's uniformization constant (a controller needs the same MDP).
    iterations : int
        The solver's iterations.
    bound : float
        The solver's error bound.
    solver : str
        What solved it (``gspnr VERSION``).
    switch_ptr, switch_left, switch_action : ndarray or None
        A time-dependent policy (``solve --within T``, ``FORMAT_TIMED``): state ``s`` takes
        ``switch_action[i]`` for ``ptr[s] <= i < ptr[s + 1]`` while the time left to
        ``params["within"]`` is above ``switch_left[i]`` (up to the next one); a state without
        entries always takes ``action[s]``. None otherwise (:attr:`timed` is False).

    Example
    -------
    >>> from gspnr_cli import load_net, solve
    >>> net = load_net("models/navigation.yaml")
    >>> pol = solve(net, "average").policy
    >>> pol.marking_str(0), pol.action_name(0), pol.net_id == net.net_id, pol.timed
    ('L1=2', 'GoL1-L2', True, False)
    >>> [pol.action_name(s) for s in pol.decisions()][:2]
    ['GoL1-L2', 'GoL1-L3']
    """
    markings: np.ndarray  # (states, places), smallest unsigned dtype
    kind: np.ndarray  # (states,) uint8: tangible, vanishing, dead, wait copy
    action: np.ndarray  # (states,) int32: transition index or a code
    values: np.ndarray  # (states,) float64
    n_choices: np.ndarray  # (states,) how many choices the state had
    places: tuple[str, ...]
    transitions: tuple[str, ...]
    net_id: str
    objective: str
    params: dict[str, Any] = field(default_factory=dict)
    eta: float = 1.0
    iterations: int = 0
    bound: float = 0.0
    solver: str = f"gspnr {__version__}"
    # a time-dependent policy (solve --within T, FORMAT_TIMED): state s takes ``switch_action[i]``
    # for ptr[s] <= i < ptr[s + 1] while the time left to ``params["within"]`` is above
    # ``switch_left[i]`` (up to the next one); a state without entries always takes ``action[s]``
    switch_ptr: np.ndarray | None = None  # (states + 1,) int64
    switch_left: np.ndarray | None = None  # float64, ascending per state, the first 0
    switch_action: np.ndarray | None = None  # int32, as ``action``

    @property
    def timed(self) -> bool:
        """Whether the policy's decisions depend on the time left (``solve --within``)."""
        return self.switch_ptr is not None

    @property
    def n_states(self) -> int:
        return int(len(self.kind))

    def action_name(self, s: int) -> str:
        a = int(self.action[s])
        return self.transitions[a] if a >= 0 else CODE_NAMES[a]

    def marking_str(self, s: int) -> str:
        return marking_text(self.places, self.markings[s])

    def check_net(self, net: Net, policy_name: str = "policy") -> None:
        """Refuse a policy solved from another net."""
        if net.net_id != self.net_id:
            raise GspnrError(f"{policy_name} was solved for net {self.net_id} but the net given is "
                             f"{net.net_id}; re-run 'gspnr solve' on this net")

    def find(self, marking: np.ndarray) -> int:
        """The (non-copy) state of a marking, or -1 when the marking is not reachable."""
        m = np.asarray(marking)
        hits = np.flatnonzero((self.kind != WAIT_COPY) & (self.markings == m[None, :]).all(axis=1))
        return int(hits[0]) if len(hits) else -1

    def decisions(self) -> np.ndarray:
        """States where the policy chooses among several choices."""
        return np.flatnonzero(self.n_choices > 1)


def from_solution(net: Net, ss: StateSpace, mdp: MDP, sol: Solution, params: dict[str, Any]) -> Policy:
    """The policy of ``sol``; its markings are the state space's own array (not a copy) when the
    MDP has no wait copies (its states are the markings, in order)."""
    n = ss.n_states
    same = len(mdp.marking) == n and bool((mdp.marking == np.arange(n)).all())
    markings = ss.markings if same else ss.markings[mdp.marking]
    return Policy(
        markings=np.ascontiguousarray(markings),
        kind=mdp.state_kind.astype(np.uint8),
        action=mdp.code[sol.choice].astype(np.int32),
        values=np.asarray(sol.values, dtype=np.float64),
        n_choices=np.diff(mdp.row_start).astype(np.int32),
        places=net.places, transitions=net.transitions, net_id=net.net_id,
        objective=sol.objective, params=dict(params), eta=float(mdp.eta),
        iterations=int(sol.iterations), bound=float(sol.bound), **_switches(mdp, getattr(sol, "schedule", None)))


def _switches(mdp: MDP, schedule) -> dict[str, Any]:
    """The policy fields of a :class:`~gspnr_cli.planning.bounded.Schedule`: the segments of the
    states whose choice changes with the time left (the others: ``action``)."""
    if schedule is None:
        return {}
    counts = np.diff(schedule.ptr)
    keep = np.repeat(counts > 1, counts)
    ptr = np.concatenate([[0], np.cumsum(np.where(counts > 1, counts, 0))]).astype(np.int64)
    return {"switch_ptr": ptr, "switch_left": schedule.left[keep].astype(np.float64),
            "switch_action": mdp.code[schedule.choice[keep]].astype(np.int32)}


def parse_marking(text: str, places: tuple[str, ...], what: str = "marking") -> np.ndarray:
    """``'L1=1, NavigatingL1-L2=1'`` -> a marking vector (unnamed places hold 0; ``P`` alone = 1).
    ``what`` begins each error message (the parameter or option that holds ``text``)."""
    index = {p: i for i, p in enumerate(places)}
    m = np.zeros(len(places), dtype=np.int64)
    for part in [x.strip() for x in text.split(",") if x.strip()]:
        name, eq, value = part.partition("=")
        name = name.strip()
        if name not in index:
            raise GspnrError(f"{what}: unknown place '{name}'")
        try:
            count = int(value) if eq else 1
        except ValueError:
            digits = value.strip()
            if digits.lstrip("+-").isdecimal():  # past Python's digit limit for int()
                if digits.startswith("-"):
                    raise GspnrError(f"{what}: '{name}': token count must be >= 0") from None
                raise GspnrError(f"{what}: '{name}': token count too large (at most {MAX_TOKENS})") from None
            raise GspnrError(f"{what}: '{part}': token count must be an integer") from None
        if count < 0:
            raise GspnrError(f"{what}: '{part}': token count must be >= 0")
        if count > MAX_TOKENS:
            raise GspnrError(f"{what}: '{name}': token count too large (at most {MAX_TOKENS})")
        m[index[name]] = count
    return m
