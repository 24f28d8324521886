"""The examples in the library's docstrings run as printed (numpydoc ``Example`` sections)."""

from __future__ import annotations

import doctest
import importlib

import pytest

from conftest import ROOT

MODULES = ["gspnr_cli", "gspnr_cli.errors", "gspnr_cli.io.documents", "gspnr_cli.model.compose", "gspnr_cli.model.net",
           "gspnr_cli.planning.reachability", "gspnr_cli.planning.mdp", "gspnr_cli.planning.solution",
           "gspnr_cli.planning.options", "gspnr_cli.planning.planner", "gspnr_cli.planning.policy",
           "gspnr_cli.control.controllers", "gspnr_cli.control.specs", "gspnr_cli.evaluation",
           "gspnr_cli.simulation.tables", "gspnr_cli.simulation.simulate", "gspnr_cli.simulation.statistics",
           "gspnr_cli.execution.session", "gspnr_cli.execution.report_files"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples name the shipped models by relative paths
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example to run"
    assert result.failed == 0
