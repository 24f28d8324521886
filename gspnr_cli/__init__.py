"""gspnr: planning and coordinating robot teams with Generalized Stochastic Petri Nets with Rewards.

The library API, importable from here (loaded on first use, so ``import gspnr_cli`` stays light):

- :func:`load_net` (``io``): any net source (hand-written net, mission + map, ``net.json``,
  GreatSPN/PNML) as a :class:`Net` (``model.net``);
- :func:`compose_mission`, :func:`compose_net_file` (``model.compose``): file models -> ``Net``;
- :func:`explore` (``planning.reachability``) -> :func:`build_mdp` (``planning.mdp``) ->
  :func:`solve` (``planning.planner``: all three, then the solver of the objective);
- controllers (``control.controllers``): what a policy does in each MDP state;
- :func:`simulate` (``simulation``) and :func:`evaluate` (``evaluation``) of controllers;
- :class:`GspnrError`: every input problem.

The code map (folder -> what it does -> what it builds on) is in the README's Development section.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    "load_net": "gspnr_cli.io",
    "Net": "gspnr_cli.model.net",
    "compose_mission": "gspnr_cli.model.compose",
    "compose_net_file": "gspnr_cli.model.compose",
    "explore": "gspnr_cli.planning.reachability",
    "build_mdp": "gspnr_cli.planning.mdp",
    "solve": "gspnr_cli.planning.planner",
    "simulate": "gspnr_cli.simulation",
    "evaluate": "gspnr_cli.evaluation",
    "GspnrError": "gspnr_cli.errors",
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gspnr_cli' has no attribute {name!r}")
