"""The ``gspnr`` command line: one module per command group, the shared options and error
handling in :mod:`gspnr_cli.cli.common`, the application assembled in :mod:`gspnr_cli.cli.app`."""

from gspnr_cli.cli.app import app, main

__all__ = ["app", "main"]
