"""``gspnr export``: a net in another tool's format (GreatSPN PNPRO and .net/.def, PNML, JANI)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from gspnr_cli.cli.common import MapOpt, check_number, command, err, load
from gspnr_cli.errors import GspnrError

FORMATS = ("pnpro", "pnml", "pnml-storm", "net", "jani")
_SUFFIXES = {".pnpro": "pnpro", ".pnml": "pnml", ".xml": "pnml", ".net": "net", ".jani": "jani"}


def format_of(output: str, fmt: Optional[str]) -> str:
    """The export format: ``--format``, else the output file's suffix."""
    if fmt is not None:
        low = fmt.strip().lower()
        if low not in FORMATS:
            raise GspnrError(f"--format {fmt}: unknown format (use {', '.join(FORMATS)})")
        return low
    if output == "-":
        raise GspnrError("writing to standard output: say which format with --format "
                         f"({', '.join(FORMATS)})")
    suffix = Path(output).suffix.lower()
    if suffix not in _SUFFIXES:
        raise GspnrError(f"cannot tell the format from '{output}': use a .PNPRO, .pnml, .net or .jani file name, "
                         f"or --format ({', '.join(FORMATS)})")
    return _SUFFIXES[suffix]


def _needs_sidecar(net) -> bool:
    """Whether the net has anything a re-import would not give back without the sidecar."""
    from gspnr_cli.io.xml import place_def
    from gspnr_cli.model.net import RESOURCE

    if net.place_reward.any() or net.place_reward_per_token.any() or net.transition_reward.any():
        return True
    role = net.role.tolist()
    for i, p in enumerate(net.places):
        d = place_def(p, 0)
        if (d.role == "resource") != (role[i] == RESOURCE) or (role[i] != RESOURCE and net.place_class[i] != "robot"):
            return True
    return False


def render_export(net, fmt: str, output: str, *, source: str = "", rewards: bool = True,
                  layout_engine: str = "auto", until: str | None = None,
                  within: float | None = None) -> list[tuple[str, str]]:
    """The files of an export, ``[(path, text), ...]`` (nothing written): checks first, so a net
    the format cannot hold raises before any file exists."""
    from gspnr_cli import __version__
    from gspnr_cli.io.sidecar import sidecar_path, sidecar_text

    files: list[tuple[str, str]] = []
    side = sidecar_path(output) if output != "-" else None
    about = f"written by gspnr {__version__}" + (f" from {source}" if source else "") + \
        f": net '{net.name}' ({net.net_id})"
    if side and rewards and fmt != "jani":
        about += f"; rewards, resources and robot classes: {Path(side).name}"
    if fmt == "jani":
        from gspnr_cli.interop.jani import export_jani
        files.append((output, export_jani(net, until=until, within=within)))
        return files
    from gspnr_cli.io.pnpro_writer import layout

    if fmt == "pnpro":
        from gspnr_cli.io.pnpro_writer import check_xml_names, pnpro_text
        check_xml_names(net, "PNPRO")
        files.append((output, pnpro_text(net, layout(net, layout_engine), comment=about)))
    elif fmt in ("pnml", "pnml-storm"):
        from gspnr_cli.io.pnml_writer import check_pnml, pnml_text
        dialect = "storm" if fmt == "pnml-storm" else "pipe"
        check_pnml(net, dialect)
        files.append((output, pnml_text(net, dialect, layout(net, layout_engine), comment=about)))
    elif fmt == "net":
        from gspnr_cli.io.greatspn_net import check_net_format, def_path, def_text, net_text
        if output == "-":
            raise GspnrError("--format net writes two files (.net and .def): give -o FILE.net")
        check_net_format(net)
        dpath = def_path(output)
        if Path(dpath) == Path(output):
            raise GspnrError(f"-o {output}: name the .net file (the .def is written beside it)")
        files.append((output, net_text(net, layout(net, layout_engine))))
        files.append((dpath, def_text(net)))
    else:  # pragma: no cover - format_of checked it
        raise GspnrError(f"unknown format {fmt}")
    if rewards and side is not None:
        files.append((side, sidecar_text(net, header=about)))
    return files


@command
def export(source: str = typer.Argument(..., help="Mission, hand-written net, net.json or imported file "
                                                  "('-': stdin)."),
           map_path: Optional[str] = MapOpt,
           output: str = typer.Option(..., "--output", "-o", help="Output file (.PNPRO, .pnml, .net, .jani; "
                                                                  "'-': stdout)."),
           fmt: Optional[str] = typer.Option(None, "--format", help="pnpro, pnml, net, jani (default: from the "
                                                                    "suffix); pnml-storm: PNML as Storm reads it"),
           rewards: bool = typer.Option(True, "--rewards/--no-rewards", help="also write the rewards sidecar "
                                                                             "(NAME.rewards.yaml beside the output)"),
           until: Optional[str] = typer.Option(None, "--until", metavar="PRED",
                                               help="JANI: also the properties of this target (probability, "
                                                    "time and reward until it; docs/objectives.md)."),
           within: Optional[float] = typer.Option(None, "--within", metavar="T",
                                                  help="JANI, with --until: also the probability of reaching "
                                                       "it within T time units (max and min).")
           ) -> None:
    """Export a net to GreatSPN (.PNPRO, .net/.def), PIPE (.pnml) or JANI for Storm (.jani).

    Rewards, resources and robot classes go to a sidecar file beside the output (and into the
    PNML file itself); `gspnr import FILE --rewards SIDECAR` gives back the same net_id.
    """
    from gspnr_cli.io.files import write_text

    kind = format_of(output, fmt)
    if until is not None and kind != "jani":
        raise GspnrError(f"--until: only JANI holds properties (this export is {kind})")
    if within is not None:
        if until is None:
            raise GspnrError("--within (a time bound) goes with --until PRED")
        check_number("--within", within, gt=0.0)
    net = load(source, map_path)
    if until is not None:
        from gspnr_cli.model.predicates import parse_predicate

        parse_predicate(until, net.places)
    files = render_export(net, kind, output, source=source if source != "-" else "", rewards=rewards,
                          until=until, within=within)
    for path, text in files:
        write_text(path, text)
    if output == "-":
        if rewards and kind != "jani" and _needs_sidecar(net):
            err.print("note: the rewards sidecar is not written for standard output (rewards, resources and "
                      "robot classes are not in the output" + (" except in PNML's toolspecific" if kind.startswith("pnml")
                                                              else "") + "): give -o FILE", markup=False)
        return
    extra = [p for p, _ in files[1:]]
    also = f" (+ {', '.join(extra)})" if extra else ""
    err.print(f"wrote {output}{also}: {net.n_places} places, {net.n_transitions} transitions, "
              f"net_id {net.net_id[:19]}…", markup=False)
    if not rewards and kind != "jani" and _needs_sidecar(net):
        err.print("note: --no-rewards: the rewards, resources or robot classes of this net are not written "
                  + ("outside PNML's toolspecific" if kind.startswith("pnml") else "anywhere"), markup=False)
