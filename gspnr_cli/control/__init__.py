"""Control: what decides the team's actions (:mod:`~gspnr_cli.control.controllers`, decision
rules over an MDP; :mod:`~gspnr_cli.control.online` and :mod:`~gspnr_cli.control.net_policy`,
from the marking alone), handcrafted rules (:mod:`~gspnr_cli.control.rules`, read by
:mod:`~gspnr_cli.control.rules_file`), the online planner (:mod:`~gspnr_cli.control.planner`,
read by :mod:`~gspnr_cli.control.planner_file`) and policy specs -> controllers
(:mod:`~gspnr_cli.control.specs`).

Builds on ``planning`` (state space, MDP, policies). The package re-exports nothing: import
its modules.
"""

__all__: list[str] = []
