"""The settings of solving, defined once: objectives, methods, defaults and their checks.

:class:`SolveOptions` is what :func:`gspnr_cli.planning.planner.solve` takes; ``gspnr solve``,
``gspnr sweep`` and the Python API build one. This module imports nothing heavy (the command line reads its defaults). The checks raise
:class:`~gspnr_cli.errors.ParameterError`, which names the parameter (``gamma must be in
(0, 1), got 1``); the command line shows it as its option (``--gamma must be ...``).

Example
-------
>>> from gspnr_cli.planning.options import SolveOptions
>>> SolveOptions(objective="average").check()
>>> SolveOptions(gamma=1.0).check()
Traceback (most recent call last):
...
gspnr_cli.errors.ParameterError: gamma must be in (0, 1), got 1
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gspnr_cli.errors import GspnrError, ParameterError

__all__ = ["OBJECTIVES", "METHODS", "DEFAULT_GAMMA", "DEFAULT_EPSILON", "DEFAULT_MAX_STATES", "DEFAULT_TOKEN_BOUND",
           "SolveOptions", "check_objective", "check_gamma", "check_positive"]

OBJECTIVES = ("discounted", "total", "average")
"""What a policy optimizes: expected discounted reward per MDP step, total reward until a dead
marking, or long-run reward per unit of time (docs/semantics.md section 5)."""

METHODS = ("value-iteration", "policy-iteration")
DEFAULT_GAMMA = 0.99
DEFAULT_EPSILON = 1e-6
DEFAULT_MAX_STATES = 5_000_000   # reachable markings explored before giving up
DEFAULT_TOKEN_BOUND = 65535      # tokens in one place before giving up (an unbounded net)


def check_objective(objective: str) -> None:
    """Refuse an objective not in :data:`OBJECTIVES`."""
    if objective not in OBJECTIVES:
        raise GspnrError(f"unknown objective '{objective}' (use {', '.join(OBJECTIVES)})")


def check_gamma(gamma: float) -> None:
    """Refuse a discount factor outside the open interval (0, 1) (NaN and infinities included)."""
    if not math.isfinite(gamma):
        raise ParameterError("{} must be a finite number in (0, 1), got " + f"{gamma:g}", "gamma")
    if not 0.0 < gamma < 1.0:
        raise ParameterError("{} must be in (0, 1), got " + f"{gamma:g}", "gamma")


def check_positive(name: str, value: float) -> None:
    """Refuse a ``value`` that is not a finite number > 0."""
    if not math.isfinite(value):
        raise ParameterError("{} must be a finite number > 0, got " + f"{value:g}", name)
    if not value > 0:
        raise ParameterError("{} must be > 0, got " + f"{value:g}", name)


@dataclass(frozen=True)
class SolveOptions:
    """How to solve a net for an optimal policy.

    Parameters
    ----------
    objective : {"discounted", "total", "average"}
        What the policy optimizes (:data:`OBJECTIVES`).
    gamma : float
        Discount factor per MDP step, in (0, 1); used by ``discounted`` only.
    epsilon : float
        Precision: the returned values are within ``epsilon`` of the optimum (sound stopping).
    maximize : bool
        Maximize the objective (else minimize it).
    method : {"value-iteration", "policy-iteration"}
        The solver.
    allow_wait : bool
        Let robots decide to wait for the next timed event instead of acting at once.
    eta : float or None
        The uniformization rate (None: the net's largest exit rate, as docs/semantics.md says).
    max_states, token_bound : int
        Exploration stops past this many markings, or when a place holds more tokens.
    untimed : bool
        The seed paper's MOPN baseline (timed transitions as random ones).
    """

    objective: str = "discounted"
    gamma: float = DEFAULT_GAMMA
    epsilon: float = DEFAULT_EPSILON
    maximize: bool = True
    method: str = "value-iteration"
    allow_wait: bool = False
    eta: float | None = None
    max_states: int = DEFAULT_MAX_STATES
    token_bound: int = DEFAULT_TOKEN_BOUND
    untimed: bool = False

    def check(self) -> None:
        """Raise :class:`~gspnr_cli.errors.GspnrError` on settings that cannot be solved."""
        check_objective(self.objective)
        if self.method not in METHODS:
            raise GspnrError(f"unknown method '{self.method}' (use {', '.join(METHODS)})")
        check_positive("epsilon", self.epsilon)
        if not math.isfinite(self.gamma):
            check_gamma(self.gamma)
        if self.objective == "discounted":
            check_gamma(self.gamma)
        if self.eta is not None:
            check_positive("eta", self.eta)
        if self.untimed and self.objective == "average":
            raise ParameterError("{}: the untimed net has no time, so '{} average' is undefined "
                                 "(use discounted or total)", "untimed", "objective")
        if self.untimed and self.allow_wait:
            raise ParameterError("{} with {}: waiting reaches markings the untimed net never "
                                 "reaches, where its policy has no decision (drop one of the two)",
                                 "untimed", "allow_wait")
