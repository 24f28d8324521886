"""The ``gspnr`` command line: the only module (with :mod:`gspnr_cli.io`) that touches files
and the terminal. Exit codes: 0 ok, 2 bad input or usage, 1 internal error.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import traceback
from pathlib import Path
from typing import Any, Callable, Optional

import typer
from rich.console import Console
from rich.table import Table

from gspnr_cli import __version__
from gspnr_cli.errors import GspnrError, GspnrErrors

app = typer.Typer(
    name="gspnr",
    help="Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
)
err = Console(stderr=True, highlight=False, soft_wrap=True)

MapOpt = typer.Option(None, "--map", "-m", help="Map file for a mission (overrides the mission's 'map:').")
JsonOpt = typer.Option(False, "--json", help="Machine-readable output on stdout.")


def _fail(e: GspnrError) -> None:
    for line in str(e).splitlines():
        err.print(f"error: {line}", markup=False)


def command(fn: Callable) -> Callable:
    """Turn input errors into one-line messages and exit 2; internal errors into exit 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except GspnrError as e:
            _fail(e)
            raise typer.Exit(2)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except BrokenPipeError:
            raise typer.Exit(0)
        except Exception as e:  # a bug: say so plainly
            if os.environ.get("GSPNR_DEBUG"):
                traceback.print_exc()
            err.print(f"internal error: {type(e).__name__}: {e} (set GSPNR_DEBUG=1 for a traceback)",
                      markup=False)
            raise typer.Exit(1)

    return wrapper


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gspnr {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Plan and coordinate robot teams with Generalized Stochastic Petri Nets with Rewards."""


def _emit_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, sort_keys=True) + "\n")


def _load(source: str, map_path: Optional[str]):
    from gspnr_cli.io import load_net
    return load_net(source, map_path)


@app.command()
@command
def validate(files: list[str] = typer.Argument(..., help="Net, map, mission or net.json files ('-': stdin)."),
             map_path: Optional[str] = MapOpt, json_out: bool = JsonOpt) -> None:
    """Check files; a mission is also composed (over --map, a map among FILES, or its own map)."""
    from gspnr_cli.io import load_document, net_from_documents

    docs, errors, results = [], [], []
    for f in files:
        try:
            docs.append(load_document(f))
        except GspnrErrors as e:
            errors.extend(e.errors)
            results.append({"file": f, "ok": False, "errors": [str(x) for x in e.errors]})
        except GspnrError as e:
            errors.append(e)
            results.append({"file": f, "ok": False, "errors": [str(e)]})
    maps = [d for d in docs if d.kind == "map"]
    map_doc = None
    try:
        if map_path:
            map_doc = load_document(map_path, expect="map")
        elif len(maps) == 1:
            map_doc = maps[0]
    except GspnrError as e:
        errors.append(e)
    nets: dict[str, Any] = {}
    for d in sorted(docs, key=lambda d: d.kind == "policy-rules"):  # rule files after the nets
        entry: dict[str, Any] = {"file": d.source.name, "kind": d.kind, "ok": True}
        try:
            if d.kind == "policy-rules":
                entry.update(_validate_rules(d, nets))
            elif d.kind != "map":
                net = net_from_documents(d, map_doc)
                nets[d.source.name] = net
                entry.update(net_id=net.net_id, places=net.n_places, transitions=net.n_transitions)
        except GspnrErrors as e:
            errors.extend(e.errors)
            entry.update(ok=False, errors=[str(x) for x in e.errors])
        except GspnrError as e:
            errors.append(e)
            entry.update(ok=False, errors=[str(e)])
        results.append(entry)
    if json_out:
        _emit_json({"ok": not errors, "files": results})
    else:
        for r in results:
            if r["ok"]:
                extra = f" ({r['places']} places, {r['transitions']} transitions)" if "places" in r else \
                    (f" ({r['rules']} rules, checked against {r['net']})" if "rules" in r else "")
                err.print(f"ok: {r['file']}: {r['kind']}{extra}", markup=False)
    if errors:
        raise GspnrErrors(errors)


def _validate_rules(doc, nets: dict[str, Any]) -> dict[str, Any]:
    """Check a policy-rules file against the one net or mission given with it."""
    from gspnr_cli.io.rules import rules_from_source

    if len(nets) != 1:
        raise doc.source.error((), "a policy-rules file is checked against a net: give exactly one net or "
                                   f"mission with it (got {len(nets)})")
    (name, net), = nets.items()
    rules = rules_from_source(doc.source, net)
    return {"net": name, "rules": len(rules.rules), "fallback": rules.fallback}


@app.command()
@command
def compose(source: str = typer.Argument(..., help="Mission, hand-written net or net.json ('-': stdin)."),
            map_path: Optional[str] = MapOpt,
            output: str = typer.Option("-", "--output", "-o", help="Output net.json ('-': stdout)."),
            json_out: bool = typer.Option(False, "--json", help="Print a summary as JSON on stdout "
                                                                "(needs -o FILE).")) -> None:
    """Compose (or normalize) a net and write the canonical net.json."""
    from gspnr_cli.io import netjson
    from gspnr_cli.io.files import write_text

    if json_out and output == "-":
        raise GspnrError("--json prints a summary on stdout: write the net to a file with -o FILE")
    net = _load(source, map_path)
    write_text(output, netjson.dumps(net))
    if json_out:
        _emit_json({"output": output, "net_id": net.net_id, "places": net.n_places,
                    "transitions": net.n_transitions})
    elif output != "-":
        err.print(f"wrote {output}: {net.n_places} places, {net.n_transitions} transitions, "
                  f"net_id {net.net_id[:19]}…", markup=False)


def _parse_consts(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        name, eq, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise GspnrError(f"--const {item}: expected NAME=VALUE (e.g. --const N=4)")
        if name in out:
            raise GspnrError(f"--const {name}: given twice")
        out[name] = value
    return out


@app.command("import")
@command
def import_(source: str = typer.Argument(..., help="GreatSPN project (.PNPRO) or PNML file (PIPE, Storm) "
                                                   "('-': stdin)."),
            output: str = typer.Option("-", "--output", "-o", help="Output net.json ('-': stdout)."),
            page: Optional[str] = typer.Option(None, "--page", help="The GSPN page of a project (PNPRO) or "
                                                                    "the net id (PNML) when the file has several."),
            const: list[str] = typer.Option([], "--const", help="Set a constant: --const N=4 (repeatable; "
                                                                "overrides the file's value)."),
            json_out: bool = typer.Option(False, "--json", help="Print a summary as JSON on stdout "
                                                                "(needs -o FILE).")) -> None:
    """Import a GreatSPN or PNML net and write the canonical net.json (IMM weight 0 -> action)."""
    from gspnr_cli.io import netjson
    from gspnr_cli.io.files import write_text
    from gspnr_cli.io.pnpro import import_net

    if json_out and output == "-":
        raise GspnrError("--json prints a summary on stdout: write the net to a file with -o FILE")
    net = import_net(source, page, _parse_consts(const))
    write_text(output, netjson.dumps(net))
    if json_out:
        _emit_json({"output": output, "net_id": net.net_id, "places": net.n_places,
                    "transitions": net.n_transitions, "name": net.name})
    elif output != "-":
        err.print(f"wrote {output}: {net.n_places} places, {net.n_transitions} transitions, "
                  f"net_id {net.net_id[:19]}…", markup=False)


SHOW_NAMES = 3  # names listed per reward group in `gspnr info` (all of them with --json)
SHOW_MARKED = 8  # places listed in the initial marking / resources rows


def _some(items: list[str], n: int) -> str:
    """The first ``n`` items, then how many more (all of them when only one more)."""
    if len(items) <= n + 1:
        return ", ".join(items)
    return ", ".join(items[:n]) + f", … (+{len(items) - n} more)"


def _reward_text(g: dict[str, Any]) -> str:
    """One reward group of `gspnr info`: '28 places, -1 per time unit per token: A, B, C, … (+25 more)'."""
    names = g["names"]
    if g["target"] == "place":
        what = f"{g['value']:g} per time unit" + (" per token" if g["per_token"] else " while marked")
    else:
        what = f"{g['value']:g} per firing"
    if len(names) == 1:
        return f"{g['target']} {names[0]}: {what}"
    return f"{len(names)} {g['target']}s, {what}: {_some(names, SHOW_NAMES)}"


@app.command()
@command
def info(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
         map_path: Optional[str] = MapOpt,
         json_out: bool = typer.Option(False, "--json", help="Machine-readable output on stdout "
                                                             "(every reward, listed one by one).")) -> None:
    """Counts by kind, robot classes, resources, rewards and structural warnings (on stderr)."""
    from gspnr_cli.analysis import reward_groups, summary

    s = summary(_load(source, map_path))
    if json_out:
        _emit_json(s)
    else:
        out = Console(highlight=False)
        t = Table(title=f"{s['name']}  {s['net_id'][:23]}…", show_header=False, title_justify="left")
        t.add_column("what", style="bold", no_wrap=True)
        t.add_column("value")
        k = s["transitions_by_kind"]
        t.add_row("places", f"{s['places']} ({s['robot_places']} robot, {s['resource_places']} resource)")
        t.add_row("transitions", f"{s['transitions']} ({k['action']} action, {k['random']} random, "
                                 f"{k['timed']} timed)")
        a = s["arcs"]
        t.add_row("arcs", f"{a['input'] + a['output'] + a['inhibitor']} ({a['input']} input, "
                          f"{a['output']} output, {a['inhibitor']} inhibitor)")
        if s["immediate_priorities"] and s["immediate_priorities"] != [1]:
            t.add_row("priorities", ", ".join(map(str, s["immediate_priorities"])) + " (immediate)")
        for c, v in s["classes"].items():
            t.add_row(f"class {c}", f"{v['tokens']} robot(s), {v['places']} places")
        if s["resources"]:
            t.add_row("resources", _some([f"{n}={v}" for n, v in s["resources"].items()], SHOW_MARKED))
        t.add_row("initial marking", _some([f"{n}={v}" for n, v in s["initial_marking"].items()],
                                           SHOW_MARKED) or "(empty)")
        groups = reward_groups(s["rewards"])
        for i, g in enumerate(groups):
            t.add_row("rewards" if i == 0 else "", _reward_text(g))
        if not groups:
            t.add_row("rewards", "(none)")
        out.print(t, markup=False)
    for w in s["warnings"]:
        err.print(f"warning: {w}", markup=False)


def _map_locations(source: str, map_path: Optional[str]):
    """The net of ``source`` and the node names of its map (``--map``, or a mission's own map)."""
    from gspnr_cli.io import load_document, net_from_documents

    doc = load_document(source)
    map_doc = load_document(map_path, expect="map") if map_path else None
    net = net_from_documents(doc, map_doc)
    if map_doc is None and doc.kind == "mission" and doc.model.map:
        # the map the mission names, as net_from_documents found it (it loaded fine just now)
        map_doc = load_document(os.path.normpath(str(doc.source.directory / doc.model.map)), expect="map")
    return net, [n.name for n in map_doc.model.nodes] if map_doc is not None else None


@app.command()
@command
def render(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
           map_path: Optional[str] = typer.Option(
               None, "--map", "-m", help="Map file for a mission (overrides the mission's 'map:'); "
                                         "with a net.json, only used to box elements by map node."),
           output: str = typer.Option("-", "--output", "-o", help="Output .dot/.svg/.png/.pdf ('-': stdout)."),
           fmt: Optional[str] = typer.Option(None, "--format", "-f",
                                             help="dot, svg, png or pdf (default: from -o's suffix, else dot)."),
           clusters: bool = typer.Option(True, "--clusters/--no-clusters",
                                         help="Box the elements of each map node (when a map is known)."),
           legend: bool = typer.Option(True, "--legend/--no-legend", help="Draw the legend.")) -> None:
    """Draw the net with Graphviz (DOT always; SVG/PNG/PDF need the 'dot' program)."""
    from gspnr_cli.io.files import write_bytes
    from gspnr_cli.render import FORMATS, TEXT_FORMATS, check_format, dot_program
    from gspnr_cli.render import render as draw

    if fmt is None:
        fmt = Path(output).suffix.lstrip(".").lower() if output != "-" else ""
        fmt = fmt or "dot"
        if fmt not in FORMATS:
            raise GspnrError(f"cannot tell the drawing format from '{output}': use a .dot, .svg, .png or "
                             f".pdf file name, or --format")
    fmt = check_format(fmt)
    if fmt not in TEXT_FORMATS:
        if output == "-" and sys.stdout.isatty():
            raise GspnrError(f"not writing {fmt.upper()} data to a terminal: give -o FILE.{fmt} "
                             f"(or redirect standard output)")
        dot_program(fmt)  # before any work: say now that Graphviz is missing
    net, locations = _map_locations(source, map_path)
    write_bytes(output, draw(net, fmt, locations if clusters else None, legend=legend))
    if output != "-":
        err.print(f"wrote {output}", markup=False)


@app.command()
@command
def schema(output: str = typer.Option("schemas", "--output", "-o", help="Directory for the JSON Schemas."),
           check: bool = typer.Option(False, "--check", help="Only check that the files are up to date.")) -> None:
    """Write JSON Schemas of the file formats (for YAML editors) into a directory."""
    from gspnr_cli.io.files import write_text
    from gspnr_cli.io.schemas import schema_texts

    stale = []
    for name, text in schema_texts().items():
        path = Path(output) / name
        if check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(str(path))
        else:
            write_text(str(path), text)
            err.print(f"wrote {path}", markup=False)
    if stale:
        raise GspnrError(f"stale schemas: {', '.join(stale)} (run: gspnr schema -o {output})")
    if check:
        err.print(f"ok: the schemas in {output} are up to date", markup=False)


# --- solve and policies ---------------------------------------------------------------------------

def _progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), console=err, transient=True, disable=not err.is_terminal)


@app.command()
@command
def solve(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
          map_path: Optional[str] = MapOpt,
          output: Optional[str] = typer.Option(None, "--output", "-o", help="Write the policy.npz here ('-': stdout)."),
          objective: str = typer.Option("discounted", "--objective", help="discounted, total or average."),
          gamma: float = typer.Option(0.99, "--gamma", help="Discount per MDP step (discounted)."),
          epsilon: float = typer.Option(1e-6, "--epsilon", help="Bound on the distance of the values from the optimum."),
          minimize: bool = typer.Option(False, "--minimize", help="Minimize instead of maximize."),
          method: str = typer.Option("value-iteration", "--method", help="value-iteration or policy-iteration (discounted)."),
          allow_wait: bool = typer.Option(False, "--allow-wait", help="Offer a wait action where an action and a timed transition are both enabled."),
          eta: Optional[float] = typer.Option(None, "--eta", help="Uniformization constant (default: max exit rate + 1)."),
          max_states: int = typer.Option(5_000_000, "--max-states", help="Stop past this many reachable markings."),
          token_bound: int = typer.Option(65535, "--token-bound", help="Stop when a place exceeds this many tokens."),
          untimed: bool = typer.Option(False, "--untimed", help="The MOPN baseline: solve with timed transitions "
                                       "as random ones (weight = rate, no place rewards), project onto this net."),
          json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
          ) -> None:
    """Explore the reachable markings, build the equivalent MDP, and compute an optimal policy."""
    from gspnr_cli.io.files import write_bytes
    from gspnr_cli.io.policyfile import to_bytes
    from gspnr_cli.planner import solve as plan

    if json_out and output == "-":
        raise GspnrError("--json prints the summary on stdout: write the policy to a file with -o FILE")
    if max_states < 1 or token_bound < 1:
        raise GspnrError("--max-states and --token-bound must be >= 1")
    net = _load(source, map_path)
    with _progress() as bar:
        explore_task = bar.add_task("exploring markings", total=None, info="")
        solve_task = bar.add_task("solving", total=None, info="", visible=False)

        def on_explore(n: int, levels: int) -> None:
            bar.update(explore_task, info=f"{n:,} markings, {levels} levels")

        def on_iterate(it: int, residual: float) -> None:
            bar.update(solve_task, visible=True, info=f"iteration {it:,}, residual {residual:.2e}")

        result = plan(net, objective, gamma=gamma, epsilon=epsilon, maximize=not minimize, method=method,
                      allow_wait=allow_wait, eta=eta, max_states=max_states, token_bound=token_bound,
                      on_explore=on_explore, on_iterate=on_iterate, untimed=untimed)
    if output is not None:
        write_bytes(output, to_bytes(result.policy))
    s = dict(result.summary)
    if output is not None:
        s["output"] = output
    if json_out:
        _emit_json(s)
        return
    t = Table(title=f"solve {net.name or ''}  {net.net_id[:23]}…", show_header=False, title_justify="left")
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("markings", f"{s['markings']:,} ({s['vanishing']:,} vanishing, {s['tangible']:,} tangible, "
                          f"{s['dead']:,} dead)")
    t.add_row("MDP", f"{s['states']:,} states, {s['choices']:,} choices, {s['nonzeros']:,} non-zeros, "
                     f"{s['decision_states']:,} decision states")
    t.add_row("eta", f"{s['eta']:g}")
    obj = s["objective"] + (f" (gamma {s['gamma']:g})" if "gamma" in s else "")
    t.add_row("objective", f"{'maximize' if s['maximize'] else 'minimize'} {obj}, {s['method']}")
    if s.get("untimed"):
        t.add_row("untimed", "solved on the untimed net (MOPN), projected; values are the untimed MDP's")
    t.add_row("value at initial marking", f"{s['value']:.10g}")
    t.add_row("iterations, bound", f"{s['iterations']:,}, {s['bound']:.3g}")
    sec = s["seconds"]
    t.add_row("seconds", f"explore {sec['explore']:.3f}, build {sec['build']:.3f}, solve {sec['solve']:.3f}")
    if output is not None and output != "-":
        t.add_row("policy", output)
    err.print(t, markup=False)


def _subjects(bar, specs: list[str], net, on_missing: Optional[str], allow_wait: bool, max_states: int):
    """``--policy`` specs resolved to controllers (:func:`gspnr_cli.io.policies.load_controllers`),
    exploring with a progress line on ``bar``; returns ``(subjects, task)``."""
    from gspnr_cli.io.policies import load_controllers

    task = bar.add_task("exploring markings", total=None, info="")

    def on_explore(n: int, levels: int) -> None:
        bar.update(task, info=f"{n:,} markings, {levels} levels")

    return load_controllers(specs, net, on_missing, allow_wait=allow_wait, max_states=max_states,
                            progress=on_explore), task


policy_app = typer.Typer(help="Show or query a policy.npz.", no_args_is_help=True)
app.add_typer(policy_app, name="policy")


def _load_policy(path: str, net_path: Optional[str], map_path: Optional[str]):
    from gspnr_cli.io.policyfile import load

    pol = load(path)
    if net_path is not None:
        pol.check_net(_load(net_path, map_path), path)
    return pol


@policy_app.command("show")
@command
def policy_show(policy: str = typer.Argument(..., help="A policy.npz."),
                net: Optional[str] = typer.Option(None, "--net", help="Check the policy against this net."),
                map_path: Optional[str] = MapOpt,
                limit: int = typer.Option(50, "--limit", help="Show at most this many states (0: all)."),
                every: bool = typer.Option(False, "--all", help="Every state, not only those with a choice."),
                json_out: bool = JsonOpt) -> None:
    """Print marking -> action (and value) for the states where the team decides."""
    pol = _load_policy(policy, net, map_path)
    states = list(range(pol.n_states)) if every else pol.decisions().tolist()
    shown = states if limit <= 0 else states[:limit]
    rows = [{"state": s, "marking": pol.marking_str(s), "kind": _kind_name(pol, s),
             "action": pol.action_name(s), "value": float(pol.values[s])} for s in shown]
    if json_out:
        _emit_json({"net_id": pol.net_id, "objective": pol.objective, "params": pol.params,
                    "states": pol.n_states, "decision_states": int(len(pol.decisions())),
                    "shown": len(rows), "rows": rows})
        return
    out = Console(highlight=False)
    t = Table(title=f"policy for {pol.net_id[:23]}…  {pol.objective}", title_justify="left")
    for col in ("state", "marking", "action", "value"):
        t.add_column(col, justify="right" if col in ("state", "value") else "left")
    for r in rows:
        marking = r["marking"] + (" (wait copy)" if r["kind"] == "wait copy" else "")
        t.add_row(str(r["state"]), marking, r["action"], f"{r['value']:.6g}")
    out.print(t, markup=False)
    if len(shown) < len(states):
        err.print(f"({len(states) - len(shown)} more; --limit 0 shows all)", markup=False)


def _kind_name(pol, s: int) -> str:
    from gspnr_cli.policy import KIND_NAMES
    return KIND_NAMES[int(pol.kind[s])]


@policy_app.command("query")
@command
def policy_query(policy: str = typer.Argument(..., help="A policy.npz."),
                 marking: str = typer.Option(..., "--marking", help="e.g. 'L1=1,NavigatingL1-L2=1' (others 0)."),
                 net: Optional[str] = typer.Option(None, "--net", help="Check the policy against this net."),
                 map_path: Optional[str] = MapOpt,
                 json_out: bool = JsonOpt) -> None:
    """The action the policy takes in one marking."""
    from gspnr_cli.policy import parse_marking

    pol = _load_policy(policy, net, map_path)
    m = parse_marking(marking, pol.places)
    s = pol.find(m)
    if s < 0:
        raise GspnrError(f"marking [{marking}] is not reachable in this policy's net")
    r = {"state": s, "marking": pol.marking_str(s), "kind": _kind_name(pol, s), "action": pol.action_name(s),
         "value": float(pol.values[s]), "choices": int(pol.n_choices[s])}
    if json_out:
        _emit_json(r)
    else:
        typer.echo(f"{r['marking']} ({r['kind']}) -> {r['action']}  value {r['value']:.6g}")


# commands kept in their own modules (same CLI layer); importing them registers them on `app`
from gspnr_cli import cli_evaluate, cli_simulate  # noqa: E402,F401


def main() -> None:
    try:
        app()
    except BrokenPipeError:
        sys.stderr.close()
        sys.exit(0)
