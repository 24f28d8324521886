"""Options that several commands declare alike, defined once, and the checks of the discount
options ``solve`` and ``evaluate`` share.

An option whose help says something different per command (``--until``: the target to solve
for, to evaluate against, to stop a run at) stays with its command; the choices and defaults
themselves come from :mod:`gspnr_cli.planning.options`, the library's single definition.
"""

from __future__ import annotations

from typing import Literal, Optional

import typer

from gspnr_cli.cli.common import check_number
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.options import DEFAULT_GAMMA, DEFAULT_MAX_STATES, check_gamma

Objective = Literal["discounted", "total", "average", "probability", "time"]
"""The ``--objective`` choices: :data:`gspnr_cli.planning.options.OBJECTIVES`, in its order
(typer needs them written out; ``tests/cli/test_options.py`` checks that they agree)."""

GammaOpt = typer.Option(None, "--gamma", show_default=False,
                        help=f"Discount per MDP step (discounted), in (0, 1); default {DEFAULT_GAMMA}.")
MaxStatesOpt = typer.Option(DEFAULT_MAX_STATES, "--max-states", help="Stop past this many markings.")


def check_discount(gamma: Optional[float], discount_rate: Optional[float], half_life: Optional[float],
                   objective: str) -> float:
    """The per-step gamma to pass on (its default when none is given), after refusing: a
    ``--gamma`` that is not finite, or outside (0, 1) with ``--objective discounted`` (the
    library's :func:`~gspnr_cli.planning.options.check_gamma`); ``--gamma`` with
    ``--discount-rate``/``--half-life``; the two time options together; a time discount for
    another objective; a rate or half-life that is not finite and > 0."""
    if gamma is not None and objective == "discounted":
        check_gamma(gamma)
    else:
        check_number("--gamma", gamma)
    given = [o for o, v in (("--discount-rate", discount_rate), ("--half-life", half_life)) if v is not None]
    if not given:
        return DEFAULT_GAMMA if gamma is None else gamma
    if gamma is not None:
        raise GspnrError(f"--gamma and {given[0]} are two discounts (per MDP step, per unit of time): give one")
    if len(given) == 2:
        raise GspnrError("--discount-rate and --half-life are two ways to give one discount: give one "
                         "(--half-life H is --discount-rate ln(2)/H)")
    if objective != "discounted":
        raise GspnrError(f"{given[0]} is a discount: it needs --objective discounted, not {objective}")
    check_number("--discount-rate", discount_rate, gt=0.0)
    check_number("--half-life", half_life, gt=0.0)
    return DEFAULT_GAMMA


def discount_text(d: dict) -> str:
    """``gamma 0.99``, or ``discount rate 0.01 per unit of time (half-life 69.3), gamma 0.9917
    per timed step`` for a summary holding ``discount_rate``."""
    if "discount_rate" not in d:
        return f"gamma {d['gamma']:g}"
    half = f" (half-life {d['half_life']:g})" if "half_life" in d else ""
    return (f"discount rate {d['discount_rate']:.6g} per unit of time{half}, gamma {d['gamma']:.6g} per "
            "timed step, none on immediate steps")
