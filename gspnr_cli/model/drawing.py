"""The views of ``gspnr render``: which drawing of a net, in which format.

- ``full``: every place and transition (:mod:`gspnr_cli.model.render`), boxed by map node;
- ``grouped``: one node per pattern, boxed by template (:mod:`gspnr_cli.model.render_grouped`);
- ``map``: the map's nodes at their coordinates, robots at start, flows of robots
  (:mod:`gspnr_cli.model.render_map`; png, svg or pdf);
- ``auto`` (the default): ``full`` up to :data:`FULL_LIMIT` places and transitions, else
  ``grouped`` when grouping by pattern at least halves the drawing, else ``full``.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping, Optional

from gspnr_cli.errors import GspnrError
from gspnr_cli.model.net import Net

__all__ = ["VIEWS", "FULL_LIMIT", "choose_view", "draw"]

VIEWS = ("auto", "full", "grouped", "map")
FULL_LIMIT = 120


def choose_view(net: Net, view: str, locations: Iterable[str] | None = None) -> str:
    """The view ``view`` stands for (``auto`` resolved; see the module's docstring)."""
    if view not in VIEWS:
        raise GspnrError(f"unknown view '{view}' (use {', '.join(VIEWS)})")
    if view != "auto":
        return view
    size = net.n_places + net.n_transitions
    if size <= FULL_LIMIT:
        return "full"
    from gspnr_cli.model.render_grouped import groups

    pg, tg = groups(net, locations)
    return "grouped" if len(pg) + len(tg) <= 0.5 * size else "full"


def draw(net: Net, fmt: str, view: str = "auto", locations: Iterable[str] | None = None, legend: bool = True,
         clusters: bool = True, map_nodes: Optional[Mapping[str, Mapping[str, Any]]] = None) -> bytes:
    """``net`` drawn as ``view`` in ``fmt``; ``locations``: the map's node names (boxes of the
    full view when ``clusters``; ``<node>`` of the grouped view); ``map_nodes``: name ->
    ``{x, y, tags}`` for the map view (default: the net's own map)."""
    from gspnr_cli.model.render import check_format, render

    from gspnr_cli.model.patterns import map_nodes as own_nodes

    fmt = check_format(fmt)
    nodes = list(locations) if locations is not None else own_nodes(net)  # patterns' <node>
    view = choose_view(net, view, nodes)
    if view == "map":
        from gspnr_cli.model.render_map import map_bytes

        return map_bytes(net, fmt, map_nodes)
    if view == "grouped":
        from gspnr_cli.model.render_grouped import to_dot_grouped

        return render(net, fmt, dot_text=to_dot_grouped(net, nodes, legend))
    return render(net, fmt, locations if clusters else None, legend)
