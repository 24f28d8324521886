"""Optimal policies of an :class:`~gspnr_cli.planning.mdp.MDP`, with a bound on their distance to the optimum.

One import for the three reward objectives, each in its own module:

- :mod:`~gspnr_cli.planning.discounted`: ``solve_discounted``, ``evaluate_discounted``;
- :mod:`~gspnr_cli.planning.total`: ``solve_total``;
- :mod:`~gspnr_cli.planning.average`: ``solve_average``, ``evaluate_average``,
  ``evaluate_average_bias``;

with the shared pieces in :mod:`~gspnr_cli.planning.solution` (:class:`Solution`, greedy
improvement) and :mod:`~gspnr_cli.planning.quotient` (end components collapsed). Every solver
returns a :class:`Solution`: values per state, the chosen choice per state (deterministic,
stationary), iterations, and ``bound``, a sound bound on ``max_s |value(s) - optimum(s)|``
computed from the last Bellman residual (not the paper's heuristic ``max |dV| < 0.01``).
"""

from gspnr_cli.planning.average import (AVERAGE_APERIODICITY, evaluate_average, evaluate_average_bias, heavy_states,
                                        solve_average)
from gspnr_cli.planning.discounted import evaluate_discounted, solve_discounted
from gspnr_cli.planning.options import METHODS
from gspnr_cli.planning.quotient import expand as _expand
from gspnr_cli.planning.quotient import pi_transient as _pi_transient
from gspnr_cli.planning.quotient import quotient as _quotient
from gspnr_cli.planning.solution import Solution, greedy, policy_matrix
from gspnr_cli.planning.total import solve_total

__all__ = ["AVERAGE_APERIODICITY", "METHODS", "Solution", "evaluate_average", "evaluate_average_bias",
           "evaluate_discounted", "greedy", "heavy_states", "policy_matrix", "solve_average", "solve_discounted",
           "solve_total", "_expand", "_pi_transient", "_quotient"]
