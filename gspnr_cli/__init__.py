"""gspnr: planning and coordinating robot teams with Generalized Stochastic Petri Nets with Rewards.

The library API, importable from here (loaded on first use, so ``import gspnr_cli`` stays light):

- :func:`load_net` (``io``): any net source (hand-written net, mission + map, ``net.json``,
  GreatSPN/PNML) as a :class:`Net` (``model.net``); :func:`compose_mission`,
  :func:`compose_net_file` (``model.compose``): file models -> ``Net``;
- :func:`explore` (``planning.reachability``) -> :func:`build_mdp` (``planning.mdp``) ->
  :func:`solve` (``planning.planner``: all three, then the solver of the objective, set by a
  :class:`SolveOptions`); :func:`save_policy` / :func:`load_policy` (``policy.npz``);
- controllers (``control``): what the team does in each MDP state: :func:`uniform`,
  :func:`first`, :func:`from_policy`, or :func:`load_controllers` for the command line's
  ``-p`` specs (``random``, ``first``, a ``policy.npz``, a rules file);
- :func:`simulate` with a :class:`SimConfig` (``simulation``) and :func:`summarize` of its
  runs; :func:`evaluate` (``evaluation``): exact values of a controller;
- :func:`execute` with :class:`SessionOptions` (``execution.session``): drive robots (simulated
  or ROS 2) by a policy, writing a run log; :func:`report` of a run log;
- :class:`GspnrError`: every input problem.

Example
-------
>>> import gspnr_cli as g
>>> net = g.load_net("models/navigation.yaml")
>>> result = g.solve(net, "average")
>>> ctl = g.from_policy(result.policy, result.states, result.mdp)
>>> ev = g.evaluate(result.states, result.mdp, ctl, "average")
>>> abs(ev.value - result.summary["value"]) < 1e-6
True
>>> runs = g.simulate(result.states, result.mdp, ctl, g.SimConfig(runs=200, horizon=500.0, seed=1))
>>> len(runs.reward)
200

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
    "SolveOptions": "gspnr_cli.planning.options",
    "Solution": "gspnr_cli.planning.solvers",
    "Policy": "gspnr_cli.planning.policy",
    "save_policy": "gspnr_cli.planning.policy_file",
    "load_policy": "gspnr_cli.planning.policy_file",
    "Controller": "gspnr_cli.control.controllers",
    "uniform": "gspnr_cli.control.controllers",
    "first": "gspnr_cli.control.controllers",
    "from_policy": "gspnr_cli.control.controllers",
    "load_controllers": "gspnr_cli.control.specs",
    "simulate": "gspnr_cli.simulation",
    "SimConfig": "gspnr_cli.simulation",
    "summarize": "gspnr_cli.simulation",
    "evaluate": "gspnr_cli.evaluation",
    "execute": "gspnr_cli.execution.session",
    "SessionOptions": "gspnr_cli.execution.session",
    "report": "gspnr_cli.execution.report_files",
    "Evaluation": "gspnr_cli.evaluation",
    "GspnrError": "gspnr_cli.errors",
    "ParameterError": "gspnr_cli.errors",
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gspnr_cli' has no attribute {name!r}")
