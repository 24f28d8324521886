"""The ``gspnr evaluate`` command (part of the CLI layer: registered on :data:`gspnr_cli.cli.app`)."""

from __future__ import annotations
