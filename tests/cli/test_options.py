"""The options several commands share (gspnr_cli/cli/options.py) agree with the library's
single definitions, and the command line names its options where the library names parameters."""

from __future__ import annotations

import typing

import pytest

from conftest import ROOT, invoke
from gspnr_cli.cli.options import GammaOpt, MaxStatesOpt, Objective, check_discount
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.options import DEFAULT_GAMMA, DEFAULT_MAX_STATES, GOAL_OBJECTIVES, OBJECTIVES, check_gamma
from gspnr_cli.planning.policy import parse_marking


def test_objective_choices_are_the_librarys():
    assert typing.get_args(Objective) == OBJECTIVES
    assert set(GOAL_OBJECTIVES) <= set(OBJECTIVES)
    from gspnr_cli.planning import goals

    assert goals.GOAL_OBJECTIVES is GOAL_OBJECTIVES  # one definition, imported


def test_shared_option_defaults_are_the_librarys():
    assert GammaOpt.default is None and str(DEFAULT_GAMMA) in GammaOpt.help
    assert MaxStatesOpt.default == DEFAULT_MAX_STATES


@pytest.mark.parametrize("gamma", [1.0, 0.0, -1.0, float("inf"), float("nan")])
def test_gamma_is_checked_by_the_library_and_shown_as_the_option(gamma):
    with pytest.raises(GspnrError) as cli:
        check_discount(gamma, None, None, "discounted")
    with pytest.raises(GspnrError) as lib:
        check_gamma(gamma)
    assert str(lib.value).startswith("gamma must be")
    assert cli.value.as_options() == "--" + str(lib.value)


def test_gamma_of_another_objective_need_only_be_finite():
    assert check_discount(1.5, None, None, "average") == 1.5
    assert check_discount(None, None, None, "average") == DEFAULT_GAMMA
    with pytest.raises(GspnrError, match=r"^--gamma must be a finite number, got inf$"):
        check_discount(float("inf"), None, None, "average")


def test_marking_errors_name_the_parameter_or_the_option():
    with pytest.raises(GspnrError, match=r"^marking: unknown place 'Q'$"):
        parse_marking("Q=1", ("A", "B"))
    with pytest.raises(GspnrError, match=r"^--marking: 'A=-1': token count must be >= 0$"):
        parse_marking("A=-1", ("A", "B"), "--marking")
    assert parse_marking("B=2, A", ("A", "B")).tolist() == [1, 2]


def test_predicate_errors_show_the_option(tmp_path):
    r = invoke("solve", ROOT / "models/navigation.yaml", "--objective", "probability", "--until", "Nowhere >= 1")
    assert r.exit_code == 2
    assert r.stderr.strip() == "error: --until 'Nowhere >= 1': unknown place 'Nowhere' at column 1"
