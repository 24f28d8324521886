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

__all__ = ["OBJECTIVES", "GOAL_OBJECTIVES", "METHODS", "DEFAULT_GAMMA", "DEFAULT_EPSILON", "DEFAULT_MAX_STATES", "DEFAULT_TOKEN_BOUND",
           "SolveOptions", "check_objective", "check_gamma", "check_positive", "time_discount_rate"]

OBJECTIVES = ("discounted", "total", "average", "probability", "time")
"""What a policy optimizes: expected discounted reward per MDP step, total reward until a dead
marking (or until the ``until`` target), or long-run reward per unit of time (docs/semantics.md
section 5); with a target (``until``, docs/objectives.md): the probability of reaching it, or
the expected time until it."""
GOAL_OBJECTIVES = ("probability", "time", "total")
"""The objectives that take a target (``until``; :mod:`gspnr_cli.planning.goals`): the
probability of reaching it, the expected time until it, the expected reward until it;
``probability`` and ``time`` need one."""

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


def time_discount_rate(discount_rate: float | None = None, half_life: float | None = None) -> float | None:
    """The discount rate per unit of model time: ``discount_rate``, or ``ln 2 / half_life``
    (a reward ``half_life`` time units ahead counts half); ``None`` when neither is given.
    Refuses both at once, and values that are not finite and > 0.

    >>> round(time_discount_rate(half_life=10.0), 6)
    0.069315
    """
    if discount_rate is not None and half_life is not None:
        raise ParameterError("{} and {} are two ways to give one discount: give one of them", "discount_rate",
                             "half_life")
    for name, x in (("discount_rate", discount_rate), ("half_life", half_life)):
        if x is not None:
            check_positive(name, x)
    return math.log(2.0) / half_life if half_life is not None else discount_rate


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
    discount_rate, half_life : float or None
        A discount in units of model time instead of ``gamma`` (``discounted`` only; one of
        the two, ``half_life = ln 2 / discount_rate``): the value is the expected
        continuous-time discounted reward, timed steps discounted by ``eta / (eta + rate)``,
        immediate ones not (:mod:`gspnr_cli.planning.time_discount`).
    until : str or None
        A marking predicate (docs/rules.md), the target of ``probability``, ``time`` and
        ``total`` (:mod:`gspnr_cli.planning.goals`).
    within : float or None
        A time bound for ``probability``: the probability of reaching ``until`` within that
        many time units (:mod:`gspnr_cli.planning.bounded`).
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
    discount_rate: float | None = None
    half_life: float | None = None
    until: str | None = None
    within: float | None = None

    @property
    def time_rate(self) -> float | None:
        """The discount rate per unit of model time (None: the discount is ``gamma`` per step)."""
        return time_discount_rate(self.discount_rate, self.half_life)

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
        if self.time_rate is not None:
            given = "discount_rate" if self.discount_rate is not None else "half_life"
            if self.objective != "discounted":
                raise ParameterError("{} is a discount: it needs {} discounted", given, "objective")
            if self.untimed:
                raise ParameterError("{}: the untimed net has no time to discount by (use gamma)", given)
        if self.untimed and self.objective == "average":
            raise ParameterError("{}: the untimed net has no time, so '{} average' is undefined "
                                 "(use discounted or total)", "untimed", "objective")
        if self.objective in ("probability", "time") and self.until is None:
            raise ParameterError("{} " + self.objective + " needs a target: give {} PREDICATE", "objective", "until")
        if self.until is not None and self.objective not in GOAL_OBJECTIVES:
            raise ParameterError("{} goes with {} probability, time or total, not " + self.objective,
                                 "until", "objective")
        if self.within is not None:
            if self.objective != "probability" or self.until is None:
                raise ParameterError("{} (a time bound) goes with {} probability and {} PREDICATE", "within",
                                     "objective", "until")
            if not (math.isfinite(self.within) and self.within > 0):
                raise ParameterError("{} must be a finite number > 0, got " + f"{self.within:g}", "within")
        if self.until is not None and self.untimed:
            raise ParameterError("{} with {} is not supported (solve the timed net)", "until", "untimed")
        if self.untimed and self.allow_wait:
            raise ParameterError("{} with {}: waiting reaches markings the untimed net never "
                                 "reaches, where its policy has no decision (drop one of the two)",
                                 "untimed", "allow_wait")
