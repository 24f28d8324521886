"""The ``gspnr`` application, assembled from the command modules (the only place that knows
them all). Only ``cli/`` and ``io/`` touch files and the terminal.

Every command is a :class:`~gspnr_cli.cli.common.GspnrCommand` (help without type noise, ``-h``)
under a :class:`~gspnr_cli.cli.common.GspnrGroup` (usage errors as one ``error:`` line, exit 2);
each command's help ends with an example from :data:`EXAMPLES`.
"""

from __future__ import annotations

import os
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


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gspnr {__version__}")
        raise typer.Exit()


def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards."""


# the commands (but the policy group), in the order of the help
COMMANDS = {"validate": model.validate, "compose": model.compose, "import": model.import_, "export": export.export,
            "info": model.info, "render": model.render, "schema": model.schema, "solve": solve.solve,
            "simulate": simulate.simulate, "evaluate": evaluate.evaluate, "execute": execute.execute,
            "mock-robots": execute.mock_robots, "report": report.report, "sweep": sweep.sweep}


def _make_app(names: list[str], with_policy: bool = True) -> typer.Typer:
    """The application with the commands ``names`` (and the policy group)."""
    built = typer.Typer(
        name="gspnr",
        help="Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards.",
        no_args_is_help=True,
        pretty_exceptions_enable=False,
        add_completion=True,  # --install-completion, --show-completion
        rich_markup_mode=None,
        cls=GspnrGroup,
        context_settings=CONTEXT_SETTINGS,
    )
    built.callback()(_main)
    for name in names:
        fn = COMMANDS[name]
        built.command(name, cls=getattr(fn, "command_class", GspnrCommand), epilog=_example(name))(fn)
        if name == "schema" and with_policy:
            _add_policy(built)
    return built


def _add_policy(built: typer.Typer) -> None:
    # the policy group registers its own commands: give them the gspnr command class and examples
    for info in policy.policy_app.registered_commands:
        if info.cls is None or info.cls is TyperCommand:
            info.cls = GspnrCommand
        if info.epilog is None and f"policy {info.name}" in EXAMPLES:
            info.epilog = _example(f"policy {info.name}")
    built.add_typer(policy.policy_app, name="policy", cls=GspnrGroup, epilog=_example("policy"))


app = _make_app(list(COMMANDS))


def _app_for(args: list[str]) -> typer.Typer:
    """The application to run ``gspnr ARGS`` with: with only the command ``args[0]`` when it
    names one (click then builds one command, not all of them: ~20 ms of every command's
    start), else (help, the version, the policy group, a mistyped name, shell completion) the
    whole of it."""
    if not args or args[0] not in COMMANDS or any(k.startswith("_GSPNR_COMPLETE") for k in os.environ):
        return app
    return _make_app([args[0]], with_policy=False)


def main() -> None:
    try:
        _app_for(sys.argv[1:])(prog_name="gspnr")  # also as 'python -m gspnr_cli': messages name the command
    except BrokenPipeError:
        sys.stderr.close()
        sys.exit(0)
