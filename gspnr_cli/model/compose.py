"""Composition: map + mission templates -> one validated :class:`~gspnr_cli.model.net.Net`.

The paper's Algorithm 1, with dictionary merges (near-linear in the size of the output net):
for every node instantiate its templates with the node name, for every edge the edge
templates with source/target (the single timed transition of an edge instance gets rate
1/duration), merge elements of the same name (identical definitions merge, different ones
are an error), put one token per robot in its class's location place, attach rewards.
A hand-written net goes through the same builder, so ``compose`` of a net file is its
normalization. Every error names the file, line, column and element.
"""

from __future__ import annotations

import itertools

from gspnr_cli.errors import GspnrErrors, ParameterError
from gspnr_cli.model.apply_rules import targets
from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.map_graph import MapEdge, map_edges, node_attributes
from gspnr_cli.model.mission_shorthands import add_action, add_robots
from gspnr_cli.model.net import Net, gc_paused
from gspnr_cli.model.net_body import BodyContext, add_body
from gspnr_cli.model.net_builder import MAX_ERRORS, MAX_RATE, NetBuilder, Origin
from gspnr_cli.model.placeholders import Substitution
from gspnr_cli.model.spec import MapFile, MissionFile, NetBody, NetFile

# the builder's names, importable from here as before the split
__all__ = ["compose_mission", "compose_net_file", "map_edges", "add_body", "NetBuilder", "Origin", "Substitution",
           "MAX_ERRORS", "MAX_RATE"]


@gc_paused
def compose_net_file(spec: NetFile, source: Source) -> Net:
    """Normalize a hand-written net: the same builder as a mission, so this is ``compose`` of a net file.

    Elements of the same name merge (identical definitions merge, different ones are an error);
    places and transitions are sorted by name, so the same net written in any order gets the
    same :attr:`~gspnr_cli.model.net.Net.net_id`. The net is named by the file's ``name:`` or,
    without one, its file stem.

    Parameters
    ----------
    spec : NetFile
        The validated file (a ``kind: net`` document's ``model``,
        :func:`gspnr_cli.io.documents.load_document`).
    source : Source
        The parsed file ``spec`` came from: it locates every error.

    Returns
    -------
    Net
        The net, with ``source`` in its ``provenance``.

    Raises
    ------
    GspnrError
        An invalid net: a :class:`GspnrErrors` lists every problem found in one pass, each
        located as ``file:line:col`` and naming its element (an unknown place, a transition
        without input place, ...).

    Example
    -------
    >>> from gspnr_cli.io.documents import load_document
    >>> doc = load_document("models/navigation_manual.yaml")
    >>> net = compose_net_file(doc.model, doc.source)
    >>> net.name, net.places[:3]
    ('navigation_manual', ('L1', 'L2', 'L3'))
    """
    builder = NetBuilder()
    ctx = BodyContext(source, (), Substitution({}, {}), "robot", _classes_of_body(spec))
    add_body(builder, spec, ctx)
    rewards = [(r, Origin(source, ("rewards", i))) for i, r in enumerate(spec.rewards)]
    return builder.finish(rewards, spec.name or _stem(source), [source])


def _classes_of_body(body: NetBody) -> tuple[str, ...]:
    return tuple(sorted({p.robot_class for p in body.places if p.robot_class} | {"robot"}))


def _stem(source: Source) -> str:
    from pathlib import Path
    return "stdin" if source.name == "<stdin>" else Path(source.name).stem


@gc_paused
def compose_mission(spec: MissionFile, source: Source, map_spec: MapFile | None,
                    map_source: Source | None) -> Net:
    """Compose a mission over a map (Algorithm 1 with dictionary merges).

    For every node its templates are instantiated with the node name, for every edge the edge
    templates with source/target (the single timed transition of an edge instance gets rate
    1/duration); then the mission's ``actions`` and ``net``, one token per robot in its class's
    location place, and the rewards. The map is not read here: ``map_spec`` is the one the
    caller resolved (:func:`gspnr_cli.io.documents.load_net` reads the mission's ``map:``).

    Parameters
    ----------
    spec : MissionFile
        The validated mission (a ``kind: mission`` document's ``model``).
    source : Source
        The parsed mission file: it locates every error.
    map_spec : MapFile or None
        The map; None for a mission that applies no template to one.
    map_source : Source or None
        The parsed map file (None with ``map_spec``).

    Returns
    -------
    Net
        The net, named by the mission's ``name:`` (else its file stem), with both files in its
        ``provenance``.

    Raises
    ------
    ParameterError
        A mission that applies templates (``apply``, ``actions``) without a map.
    GspnrError
        An invalid mission or map, located as ``file:line:col``: a :class:`GspnrErrors` lists
        every problem found in one pass (an unknown template, set or robot class, an edge
        template without exactly one timed transition, ...).

    Example
    -------
    >>> from gspnr_cli.io.documents import load_document
    >>> mission = load_document("models/navigation.yaml")
    >>> grid = load_document("maps/three_locations.yaml", expect="map")
    >>> net = compose_mission(mission.model, mission.source, grid.model, grid.source)
    >>> net.name, [s["path"] for s in net.provenance["sources"]]
    ('navigation', ['models/navigation.yaml', 'maps/three_locations.yaml'])
    >>> net.marking_str(net.initial)  # robots: [{at: L1, count: 2}]
    'L1=2'
    """
    builder = NetBuilder()
    nodes: dict[str, int] = {}
    edges: dict[tuple[str, str], MapEdge] = {}
    if map_spec is not None and map_source is not None:
        nodes, edges = map_edges(map_spec, map_source)
    # declared classes, else the robots' (an undeclared robot class is an error below, and
    # does not make the mission multi-class)
    classes = tuple(sorted(spec.classes) if spec.classes else sorted({r.robot_class for r in spec.robots})) \
        or ("robot",)
    if not spec.classes and not spec.robots:
        classes = ("robot",)
    for i, r in enumerate(spec.robots):
        if spec.classes and r.robot_class not in spec.classes:
            builder.fail(source.error(("robots", i, "class"), f"robot class '{r.robot_class}' is not "
                                      f"declared under classes ({', '.join(sorted(spec.classes))})"))
    default_class = classes[0] if len(classes) == 1 else None

    def ctx(loc: Loc, values: dict[str, str], rate: float | None = None) -> BodyContext:
        return BodyContext(source, loc, Substitution(values, spec.sets), default_class, classes, rate)

    needs_map = bool(spec.apply or spec.actions)
    if needs_map and map_spec is None:
        line, col = source.where(("apply",) if spec.apply else ("actions",))
        raise ParameterError("this mission applies templates to a map: give {} MAP or 'map:' in the file", "map",
                             file=source.name, line=line, col=col)
    node_tags: dict[str, set[str]] = {n.name: set(n.tags) for n in map_spec.nodes} if map_spec else {}
    if map_spec is not None:
        builder.map_nodes = {n.name: node_attributes(n) for n in map_spec.nodes}

    for t_name, t in spec.templates.items():
        for s in t.over:
            if s not in spec.sets:
                builder.fail(source.error(("templates", t_name, "over"),
                                          f"template '{t_name}': unknown set '{s}' (sets: "
                                          f"{', '.join(spec.sets) or 'none declared'})"))
        if t.robot_class is not None and t.robot_class not in classes:
            builder.fail(source.error(("templates", t_name, "class"),
                                      f"template '{t_name}': unknown robot class '{t.robot_class}'"))
    if builder.errors:
        raise GspnrErrors(builder.errors)

    for i, rule in enumerate(spec.apply):
        rloc = ("apply", i)
        template = spec.templates.get(rule.template)
        if template is None:
            builder.fail(source.error(rloc + ("template",), f"unknown template '{rule.template}' "
                                      f"(templates: {', '.join(spec.templates) or 'none'})"))
            continue
        tloc = ("templates", rule.template)
        bad_edges: list[tuple[str, list[str]]] = []  # edges with a duration but not one timed transition
        for values, rate, target_loc in targets(rule, template, rloc, nodes, edges, node_tags, source, builder):
            for combo in itertools.product(*(spec.sets[s] for s in template.over)):
                v = dict(values)
                v.update(zip(template.over, combo))
                c = ctx(tloc, v, rate)
                timed = add_body(builder, template, c, template.robot_class)
                if rate is not None and len(timed) != 1:
                    bad_edges.append((f"{v['from']}->{v['to']}", timed))
        if bad_edges:
            where, timed = bad_edges[0]
            more = f" (and {len(bad_edges) - 1} more)" if len(bad_edges) > 1 else ""
            builder.fail(source.error(rloc, f"template '{rule.template}' makes {len(timed)} timed "
                                      f"transitions ({', '.join(timed) or 'none'}) at edge {where}{more}, "
                                      f"but the edge has a duration: an edge template needs exactly one "
                                      f"timed transition to take the rate 1/duration"))
    for i, action in enumerate(spec.actions):
        add_action(builder, action, ("actions", i), spec, source, nodes, classes, default_class)
    add_body(builder, spec.net, ctx(("net",), {}))
    add_robots(builder, spec, source, nodes, classes)
    rewards = [(r, Origin(source, ("rewards", i))) for i, r in enumerate(spec.rewards)]
    sources = [source] + ([map_source] if map_source is not None else [])
    return builder.finish(rewards, spec.name or _stem(source), sources)

