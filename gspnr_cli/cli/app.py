"""The ``gspnr`` application, assembled from the command modules (the only place that knows
them all). Only ``cli/`` and ``io/`` touch files and the terminal.

Every command is a :class:`~gspnr_cli.cli.common.GspnrCommand` (help without type noise, ``-h``)
under a :class:`~gspnr_cli.cli.common.GspnrGroup` (usage errors as one ``error:`` line, exit 2);
each command's help ends with an example from :data:`EXAMPLES`.
"""

from __future__ import annotations

import sys

import typer
from typer.core import TyperCommand

from gspnr_cli import __version__
from gspnr_cli.cli import evaluate, execute, export, model, policy, report, simulate, solve, sweep
from gspnr_cli.cli.common import CONTEXT_SETTINGS, GspnrCommand, GspnrGroup

# one example per command, shown at the end of its --help
EXAMPLES = {
    "validate": "gspnr validate models/navigation.yaml maps/three_locations.yaml",
    "compose": "gspnr compose models/navigation.yaml -o net.json",
    "import": "gspnr import net.PNPRO --const N=4 -o net.json",
    "export": "gspnr export models/navigation.yaml -o net.PNPRO",
    "sweep": "gspnr sweep studies/navigation_team.yaml -o out/nav --jobs 2",
    "info": "gspnr info models/navigation.yaml",
    "render": "gspnr render models/navigation.yaml -o net.svg",
    "schema": "gspnr schema -o schemas --check",
    "solve": "gspnr solve models/navigation.yaml --objective average -o policy.npz",
    "policy": "gspnr policy show policy.npz --net models/navigation.yaml",
    "policy show": "gspnr policy show policy.npz --net models/navigation.yaml --limit 10",
    "policy query": "gspnr policy query policy.npz --marking 'L1=2'",
    "simulate": "gspnr simulate models/navigation.yaml -p policy.npz -p random --runs 100 --horizon 500 -o sim",
    "evaluate": "gspnr evaluate models/navigation.yaml -p policy.npz -p random --objective average",
    "execute": "gspnr execute models/navigation.yaml -p policy.npz -c execution/navigation.yaml "
               "--backend sim --log run.jsonl",
    "mock-robots": "gspnr mock-robots execution/navigation.yaml --time-scale 10",
    "report": "gspnr report run.jsonl -o report",
}


def _example(name: str) -> str:
    return f"\b\nExample: {EXAMPLES[name]}"  # \b: not rewrapped


app = typer.Typer(
    name="gspnr",
    help="Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=True,  # --install-completion, --show-completion
    rich_markup_mode=None,
    cls=GspnrGroup,
    context_settings=CONTEXT_SETTINGS,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gspnr {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards."""


def _add(fn, name: str) -> None:
    app.command(name, cls=getattr(fn, "command_class", GspnrCommand), epilog=_example(name))(fn)


for _cmd, _name in ((model.validate, "validate"), (model.compose, "compose"), (model.import_, "import"),
                    (export.export, "export"),
                    (model.info, "info"), (model.render, "render"), (model.schema, "schema"),
                    (solve.solve, "solve")):
    _add(_cmd, _name)
# the policy group registers its own commands: give them the gspnr command class and examples
for _info in policy.policy_app.registered_commands:
    if _info.cls is None or _info.cls is TyperCommand:
        _info.cls = GspnrCommand
    if _info.epilog is None and f"policy {_info.name}" in EXAMPLES:
        _info.epilog = _example(f"policy {_info.name}")
app.add_typer(policy.policy_app, name="policy", cls=GspnrGroup, epilog=_example("policy"))
for _cmd, _name in ((simulate.simulate, "simulate"), (evaluate.evaluate, "evaluate"), (execute.execute, "execute"),
                    (execute.mock_robots, "mock-robots"), (report.report, "report"), (sweep.sweep, "sweep")):
    _add(_cmd, _name)


def main() -> None:
    try:
        app(prog_name="gspnr")  # also as 'python -m gspnr_cli': messages name the command
    except BrokenPipeError:
        sys.stderr.close()
        sys.exit(0)
