"""Commands on nets and their files: validate, compose, import, info, render, schema."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from rich.table import Table

from gspnr_cli.cli.common import JsonOpt, MapOpt, command, emit_json, err, load, out as stdout
from gspnr_cli.errors import GspnrError, GspnrErrors


NetJsonOutOpt = typer.Option("-", "--output", "-o", metavar="FILE", help="Output net.json ('-': stdout).")
SummaryJsonOpt = typer.Option(False, "--json", help="Print a summary as JSON on stdout (needs -o FILE).")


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
            results.append({"file": f, "ok": False, "errors": [x.as_options() for x in e.errors]})
        except GspnrError as e:
            errors.append(e)
            results.append({"file": f, "ok": False, "errors": [e.as_options()]})
    maps = [d for d in docs if d.kind == "map"]
    map_doc, map_failed = None, False
    try:
        if map_path:
            map_doc = load_document(map_path, expect="map")
        elif len(maps) == 1:
            map_doc = maps[0]
    except GspnrError as e:
        errors.append(e)
        results.append({"file": map_path, "kind": "map", "ok": False, "errors": [e.as_options()]})
        map_failed = True  # no mission is composed over another map in its place
    nets: dict[str, Any] = {}
    for d in sorted(docs, key=lambda d: d.kind in ("policy-rules", "execution")):  # these after the nets
        entry: dict[str, Any] = {"file": d.source.name, "kind": d.kind, "ok": True}
        try:
            if d.kind == "policy-rules":
                entry.update(_validate_rules(d, nets))
            elif d.kind == "execution":
                entry.update(_validate_execution(d, nets))
            elif d.kind == "map":
                from gspnr_cli.model.map_graph import map_edges

                nodes, edges = map_edges(d.model, d.source)  # nodes or edges listed twice, unknown ends
                from gspnr_cli.model.map_checks import map_warnings

                entry.update(nodes=len(nodes), edges=len(edges), warnings=map_warnings(d.model))
            elif d.kind == "mission" and map_failed:
                entry.update(ok=False, errors=[f"not composed: the --map file {map_path} could not be read"])
            else:
                net = net_from_documents(d, map_doc)
                nets[d.source.name] = net
                entry.update(net_id=net.net_id, places=net.n_places, transitions=net.n_transitions,
                             warnings=_net_warnings(net, d, map_doc))
        except GspnrErrors as e:
            errors.extend(e.errors)
            entry.update(ok=False, errors=[x.as_options() for x in e.errors])
        except GspnrError as e:
            errors.append(e)
            entry.update(ok=False, errors=[e.as_options()])
        results.append(entry)
    if json_out:
        emit_json({"ok": not errors, "files": results})
    else:
        for r in results:
            if r["ok"]:
                extra = f" ({r['places']} places, {r['transitions']} transitions)" if "places" in r else \
                    (f" ({r['rules']} rules, checked against {r['net']})" if "rules" in r else
                     f" ({r['robots']} robots, {r['activities']} activity places, {r['timers']} timer places, "
                     f"checked against {r['net']})" if "robots" in r else "")
                stdout.print(f"ok: {r['file']}: {r['kind']}{extra}", markup=False)  # the result
                for w in r.get("warnings", []):
                    err.print(f"warning: {r['file']}: {w}", markup=False)
                for n in r.get("notes", []):
                    err.print(f"note: {r['file']}: {n}", markup=False)
    if errors:
        raise GspnrErrors(errors)


def _net_warnings(net, doc, map_doc) -> list[str]:
    """The structural warnings of a net (:func:`gspnr_cli.model.analysis.structural_warnings`,
    naming options), then, for a mission over a map, the map's (:mod:`gspnr_cli.model.map_checks`)."""
    from gspnr_cli.errors import options_text
    from gspnr_cli.model.analysis import structural_warnings

    out = [options_text(w) for w in structural_warnings(net)]
    if doc.kind == "mission":
        from gspnr_cli.io import load_document
        from gspnr_cli.model.map_checks import mission_map_warnings

        if map_doc is None and doc.model.map:  # the mission's own map (it composed fine just now)
            map_doc = load_document(os.path.normpath(str(doc.source.directory / doc.model.map)), expect="map")
        if map_doc is not None:
            out += mission_map_warnings(doc.model, map_doc.model)
    return out


def _validate_execution(doc, nets: dict[str, Any]) -> dict[str, Any]:
    """Check an execution config against the one net or mission given with it."""
    from gspnr_cli.execution.config import execution_from_source
    from gspnr_cli.planning.reachability import explore

    if len(nets) != 1:
        raise doc.source.error((), "an execution config is checked against a net: give exactly one net or "
                                   f"mission with it (got {len(nets)})")
    (name, net), = nets.items()
    plan = execution_from_source(doc.source, net, explore(net))
    from gspnr_cli.execution.config import check_interfaces

    checked = check_interfaces(doc.source, plan, net)  # action types and goals, when ROS is installed
    notes = [] if checked else ["the ROS interface packages are not installed: action types and goal fields "
                                "were not checked (gspnr execute checks them before it starts)"]
    return {"net": name, "robots": len(plan.robots), "activities": len(plan.activities),
            "timers": len(plan.timers), "ros_interfaces_checked": checked, "notes": notes}


def _validate_rules(doc, nets: dict[str, Any]) -> dict[str, Any]:
    """Check a policy-rules file against the one net or mission given with it."""
    from gspnr_cli.control.rules_file import rules_from_source

    if len(nets) != 1:
        raise doc.source.error((), "a policy-rules file is checked against a net: give exactly one net or "
                                   f"mission with it (got {len(nets)})")
    (name, net), = nets.items()
    rules = rules_from_source(doc.source, net)
    return {"net": name, "rules": len(rules.rules), "fallback": rules.fallback}


@command
def compose(source: str = typer.Argument(..., help="Mission, hand-written net or net.json ('-': stdin)."),
            map_path: Optional[str] = MapOpt,
            output: str = NetJsonOutOpt,
            json_out: bool = SummaryJsonOpt) -> None:
    """Compose (or normalize) a net and write the canonical net.json."""
    from gspnr_cli.io import netjson
    from gspnr_cli.io.files import write_text

    if json_out and output == "-":
        raise GspnrError("--json prints a summary on stdout: write the net to a file with -o FILE")
    net = load(source, map_path)
    write_text(output, netjson.dumps(net))
    if json_out:
        emit_json({"output": output, "net_id": net.net_id, "places": net.n_places,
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


@command
def import_(source: str = typer.Argument(..., help="GreatSPN project (.PNPRO), PNML file (PIPE, Storm) or GreatSPN "
                                                   ".net/.def ('-': stdin)."),
            output: str = NetJsonOutOpt,
            page: Optional[str] = typer.Option(None, "--page", help="The GSPN page of a project (PNPRO) or "
                                                                    "the net id (PNML) when the file has several."),
            const: list[str] = typer.Option([], "--const", help="Set a constant: --const N=4 (repeatable; "
                                                                "overrides the file's value)."),
            rewards: Optional[str] = typer.Option(None, "--rewards", metavar="FILE",
                                                  help="Rewards sidecar to apply (rewards, resources, robot classes), "
                                                       "e.g. the NAME.rewards.yaml gspnr export writes."),
            templates: bool = typer.Option(False, "--templates",
                                           help="Write the project's pages as mission templates (YAML) instead of "
                                                "one net (the GSPNR toolbox's template projects)."),
            json_out: bool = SummaryJsonOpt) -> None:
    """Import a GreatSPN, PNML or .net net and write the canonical net.json (IMM weight 0 -> action)."""
    from gspnr_cli.io import netjson
    from gspnr_cli.io.files import write_text
    from gspnr_cli.io.imports import import_net

    if json_out and output == "-":
        raise GspnrError("--json prints a summary on stdout: write the net to a file with -o FILE")
    if templates:
        if rewards or page or const:
            raise GspnrError("--templates writes every page as a template: it takes no --page, --const or --rewards")
        from gspnr_cli.io.templates import import_templates

        result = import_templates(source)
        write_text(output, result.text)
        for note in result.notes:
            err.print(f"note: {note}", markup=False)
        if json_out:
            emit_json({"output": output, "templates": result.templates, "notes": result.notes})
        elif output != "-":
            err.print(f"wrote {output}: {len(result.templates)} templates ({', '.join(result.templates)})",
                      markup=False)
        return
    net = import_net(source, page, _parse_consts(const))
    if rewards:
        from gspnr_cli.io.sidecar import apply_sidecar, load_sidecar

        side = load_sidecar(rewards)
        net = apply_sidecar(net, side)
        if side.net_id and side.net_id != net.net_id:
            err.print(f"note: {rewards} was written for another net: applied by name", markup=False)
    write_text(output, netjson.dumps(net))
    if json_out:
        emit_json({"output": output, "net_id": net.net_id, "places": net.n_places,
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


@command
def info(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
         map_path: Optional[str] = MapOpt,
         json_out: bool = typer.Option(False, "--json", help="Machine-readable output on stdout "
                                                             "(every reward, listed one by one).")) -> None:
    """Counts by kind, robot classes, resources, rewards and structural warnings (on stderr)."""
    from gspnr_cli.io import load_document, net_from_documents
    from gspnr_cli.model.analysis import reward_groups, summary

    doc = load_document(source)
    map_doc = load_document(map_path, expect="map") if map_path else None
    net = net_from_documents(doc, map_doc)
    s = summary(net)
    s["warnings"] = _net_warnings(net, doc, map_doc)
    if json_out:
        emit_json(s)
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
    for w in s["warnings"]:  # as validate prints them: the file first
        err.print(f"warning: {doc.source.name}: {w}", markup=False)


def _map_locations(source: str, map_path: Optional[str], with_nodes: bool = False):
    """The net of ``source`` and the node names of its map (``--map``, or a mission's own map);
    ``with_nodes``: also the map's nodes as ``{name: {x, y, tags}}`` (None without a map)."""
    from gspnr_cli.io import load_document, net_from_documents

    doc = load_document(source)
    map_doc = load_document(map_path, expect="map") if map_path else None
    net = net_from_documents(doc, map_doc)
    if map_doc is None and doc.kind == "mission" and doc.model.map:
        # the map the mission names, as net_from_documents found it (it loaded fine just now)
        map_doc = load_document(os.path.normpath(str(doc.source.directory / doc.model.map)), expect="map")
    names = [n.name for n in map_doc.model.nodes] if map_doc is not None else None
    if not with_nodes:
        return net, names
    nodes = None
    if map_doc is not None:
        nodes = {n.name: {"x": getattr(n, "x", None), "y": getattr(n, "y", None), "tags": sorted(n.tags)}
                 for n in map_doc.model.nodes}
    return net, names, nodes


@command
def render(source: str = typer.Argument(..., help="net.json, net, or mission file ('-': stdin)."),
           map_path: Optional[str] = typer.Option(
               None, "--map", "-m", metavar="FILE", help="Map file for a mission (overrides the mission's 'map:'); "
                                         "with a net.json, only used to box elements by map node."),
           output: str = typer.Option("-", "--output", "-o", metavar="FILE",
                                      help="Output .dot/.svg/.png/.pdf ('-': stdout)."),
           fmt: Optional[str] = typer.Option(None, "--format", "-f", metavar="[dot|svg|png|pdf]",
                                             help="Drawing format (default: from -o's suffix, else dot)."),
           clusters: bool = typer.Option(True, "--clusters/--no-clusters",
                                         help="Box the elements of each map node (when a map is known)."),
           legend: bool = typer.Option(True, "--legend/--no-legend", help="Draw the legend."),
           view: str = typer.Option("auto", "--view", metavar="[auto|full|grouped|map]",
                                    help="full: every element; grouped: one node per pattern, boxed by template; "
                                         "map: the map with robots and flows (png/svg/pdf); auto: full up to "
                                         "120 elements, else grouped.")) -> None:
    """Draw the net with Graphviz (DOT always; SVG/PNG/PDF need the 'dot' program), or its map."""
    from gspnr_cli.io.files import write_bytes
    from gspnr_cli.model.drawing import VIEWS, choose_view, draw
    from gspnr_cli.model.render import FORMATS, TEXT_FORMATS, check_format, dot_program

    if fmt is None:
        fmt = Path(output).suffix.lstrip(".").lower() if output != "-" else ""
        fmt = fmt or "dot"
        if fmt not in FORMATS:
            raise GspnrError(f"cannot tell the drawing format from '{output}': use a .dot, .svg, .png or "
                             f".pdf file name, or --format")
    fmt = check_format(fmt)
    if view not in VIEWS:
        raise GspnrError(f"unknown view '{view}' (use {', '.join(VIEWS)})")
    if view == "map" and fmt in TEXT_FORMATS:
        raise GspnrError("the map view is drawn as png, svg or pdf: give -o FILE.png (or .svg, .pdf)")
    if fmt not in TEXT_FORMATS:
        if output == "-" and sys.stdout.isatty():
            raise GspnrError(f"not writing {fmt.upper()} data to a terminal: give -o FILE.{fmt} "
                             f"(or redirect standard output)")
        if view != "map":
            dot_program(fmt)  # before any work: say now that Graphviz is missing
    net, locations, nodes = _map_locations(source, map_path, with_nodes=True)
    chosen = choose_view(net, view, locations)
    write_bytes(output, draw(net, fmt, chosen, locations, legend=legend, clusters=clusters, map_nodes=nodes))
    if view == "auto" and chosen == "grouped":
        err.print(f"note: {net.n_places + net.n_transitions} places and transitions, drawn by pattern "
                  f"(--view full draws every one)", markup=False)
    if output != "-":
        err.print(f"wrote {output}", markup=False)


@command
def schema(output: str = typer.Option("schemas", "--output", "-o", metavar="DIR",
                                      help="Directory for the JSON Schemas."),
           check: bool = typer.Option(False, "--check", help="Only check that the files are up to date.")) -> None:
    """Write JSON Schemas of the file formats (for YAML editors) into a directory."""
    from gspnr_cli.io.files import write_text
    from gspnr_cli.cli.schemas import schema_texts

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
