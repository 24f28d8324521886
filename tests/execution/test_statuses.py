"""The goal statuses are defined once: the run log's terminal statuses are the backend's plus "timeout"."""

from gspnr_cli.execution import backend, report, resume, runlog


def test_one_set_of_terminal_statuses():
    assert set(runlog.TERMINAL) == set(backend.TERMINAL) | {"timeout"}
    assert report.TERMINAL is runlog.TERMINAL and resume.TERMINAL is runlog.TERMINAL
    assert set(report.FAILED) == set(runlog.TERMINAL) - {backend.SUCCEEDED}
