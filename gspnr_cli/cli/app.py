"""The ``gspnr`` application, assembled from the command modules (the only place that knows
them all). Only ``cli/`` and ``io/`` touch files and the terminal.
"""

from __future__ import annotations

import sys

import typer

from gspnr_cli import __version__
from gspnr_cli.cli import evaluate, execute, model, policy, report, simulate, solve

app = typer.Typer(
    name="gspnr",
    help="Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gspnr {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards."""


for _cmd in (model.validate, model.compose):
    app.command()(_cmd)
app.command("import")(model.import_)
for _cmd in (model.info, model.render, model.schema, solve.solve):
    app.command()(_cmd)
app.add_typer(policy.policy_app, name="policy")
for _cmd in (simulate.simulate, evaluate.evaluate, execute.execute):
    app.command()(_cmd)
app.command("mock-robots")(execute.mock_robots)
app.command()(report.report)


def main() -> None:
    try:
        app()
    except BrokenPipeError:
        sys.stderr.close()
        sys.exit(0)
