"""A mission's ``actions:`` shorthand (one action at chosen nodes: start, Doing, Finished with a
mean duration) and its ``robots:`` (tokens in each robot class's location place)."""

from __future__ import annotations

from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net import INFINITE, PlaceDef, TransitionDef
from gspnr_cli.model.net_builder import NetBuilder, Origin
from gspnr_cli.model.placeholders import PLACEHOLDER, Substitution
from gspnr_cli.model.spec import ActionSpec, MissionFile

__all__ = ["add_action", "add_robots"]


def _location(spec: MissionFile, robot_class: str) -> str:
    c = spec.classes.get(robot_class)
    return c.location if c is not None else "<node>"


def add_action(builder: NetBuilder, action: ActionSpec, loc: Loc, spec: MissionFile, source: Source,
                nodes: dict[str, int], classes: tuple[str, ...], default_class: str | None) -> None:
    cls = action.robot_class or default_class
    if cls is None:
        builder.fail(source.error(loc, f"action '{action.name}' needs a class (the mission has several: "
                                  f"{', '.join(classes)})"))
        return
    if cls not in classes:
        builder.fail(source.error(loc, f"action '{action.name}': unknown robot class '{cls}'"))
        return
    chosen = list(nodes) if action.nodes == "all" else action.nodes
    rate = action.rate if action.rate is not None else 1.0 / (action.mean or 1.0)
    pattern = _location(spec, cls)
    left = [m.group(1) for m in PLACEHOLDER.finditer(pattern) if m.group(1) not in ("node", "1")]
    if left:
        # the shorthand has one location place per node: it cannot replicate over sets
        builder.fail(source.error(loc + (("class",) if action.robot_class is not None else ()),
                                  f"action '{action.name}': class '{cls}' is located by '{pattern}', "
                                  f"which uses set {', '.join(repr(x) for x in dict.fromkeys(left))}: the "
                                  f"actions: shorthand makes one location place per node (an action takes "
                                  f"name, nodes, class, mean or rate; use a template for actions over sets, "
                                  f"with over: [{', '.join(dict.fromkeys(left))}])"))
        return
    for k, n in enumerate(chosen):
        origin = Origin(source, loc + (("nodes", k) if action.nodes != "all" else ()))
        if n not in nodes:
            builder.fail(origin.error(f"action '{action.name}': unknown node '{n}'{did_you_mean(n, nodes)}"))
            continue
        here = Substitution({"node": n, "1": n}, spec.sets)(pattern)
        if not builder.check_name(here, "location place", origin):
            continue
        doing, start, finish = f"Doing{action.name}_{n}", f"{action.name}_{n}", f"Finished{action.name}_{n}"
        builder.place_origins.setdefault(doing, (f"actions.{action.name}", f"Doing{action.name}_<node>", {"node": n}))
        builder.add_place(PlaceDef(here, 0, "robot", cls), origin)
        builder.add_place(PlaceDef(doing, 0, "robot", cls), origin)
        builder.add_transition(TransitionDef(start, "action", priority=1), origin)
        builder.add_transition(TransitionDef(finish, "timed", rate=float(rate), servers=INFINITE), origin)
        builder.add_arc(here, start, "in", 1, origin)
        builder.add_arc(doing, start, "out", 1, origin)
        builder.add_arc(doing, finish, "in", 1, origin)
        builder.add_arc(here, finish, "out", 1, origin)


def add_robots(builder: NetBuilder, spec: MissionFile, source: Source, nodes: dict[str, int],
                classes: tuple[str, ...]) -> None:
    for i, r in enumerate(spec.robots):
        origin = Origin(source, ("robots", i))
        if r.robot_class not in classes:
            continue  # reported: not declared under classes
        if nodes and r.at not in nodes:
            builder.fail(source.error(("robots", i, "at"), f"robot of class '{r.robot_class}' starts at "
                                      f"unknown node '{r.at}'{did_you_mean(r.at, nodes)}"))
            continue
        values = {"node": r.at, "1": r.at, **r.state}
        for k, v in r.state.items():
            if k in spec.sets and v not in spec.sets[k]:
                builder.fail(source.error(("robots", i, "state", k), f"robot state {k}={v}: "
                                          f"not a value of set '{k}' ({', '.join(spec.sets[k])})"))
        place = Substitution(values, spec.sets)(_location(spec, r.robot_class))
        if not builder.check_name(place, "robot location place", origin):
            continue
        found = builder.places.get(place)
        if found is None and place in builder.failed:
            continue
        if found is None:
            builder.fail(source.error(("robots", i, "at"), f"robot of class '{r.robot_class}' starts at node "
                                      f"'{r.at}', but no place '{place}' exists there"))
            continue
        pdef = found[0]
        if pdef.role != "robot" or pdef.robot_class != r.robot_class:
            what = "a resource" if pdef.role != "robot" else f"of class '{pdef.robot_class}'"
            builder.fail(source.error(("robots", i), f"robot of class '{r.robot_class}' cannot start "
                                      f"in place '{place}': it is {what}"))
            continue
        builder.add_tokens(place, r.count)
