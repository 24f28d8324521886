"""One instance of a net body (a net file, a mission's ``net:``, a template instance) added to a
:class:`~gspnr_cli.model.net_builder.NetBuilder`: names substituted, place roles and robot
classes resolved, timed rates taken (or the edge's 1/duration), inline arcs added and
``from/to`` arcs left pending until every element is known."""

from __future__ import annotations

from dataclasses import dataclass

from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.net import INFINITE, PlaceDef, TransitionDef
from gspnr_cli.model.net_builder import NetBuilder, Origin
from gspnr_cli.model.placeholders import PLACEHOLDER, OutOfRange, Substitution
from gspnr_cli.model.spec import NetBody, TransitionSpec

__all__ = ["BodyContext", "add_body"]


@dataclass
class BodyContext:
    """What instantiating a body needs: where it is, how to name things, class defaults."""

    source: Source
    loc: Loc
    sub: Substitution
    default_class: str | None  # None: several classes, a robot place must say
    classes: tuple[str, ...] = ("robot",)
    rate_override: float | None = None


def _place_def(spec, name: str, ctx: BodyContext, origin: Origin, builder: NetBuilder,
               template_class: str | None = None) -> PlaceDef | None:
    role = spec.role or ("resource" if name.startswith("r.") else "robot")
    if role == "resource":
        if spec.robot_class is not None:
            builder.fail(origin.error(f"place '{name}' is a resource: it has no robot class"))
        return PlaceDef(name, spec.tokens, "resource", None)
    cls = spec.robot_class or template_class or ctx.default_class
    if cls is None:
        builder.fail(origin.error(f"robot place '{name}' needs a class (the mission has several: "
                                  f"{', '.join(ctx.classes)})"))
        return None
    if cls not in ctx.classes:
        builder.fail(origin.error(f"place '{name}': unknown robot class '{cls}' "
                                  f"(known: {', '.join(ctx.classes)})"))
        return None
    return PlaceDef(name, spec.tokens, "robot", cls)


def _transition_def(spec: TransitionSpec, name: str, ctx: BodyContext, origin: Origin,
                    builder: NetBuilder) -> TransitionDef | None:
    if spec.kind != "timed":
        return TransitionDef(name, spec.kind, weight=spec.weight if spec.kind == "random" else None,
                             priority=spec.priority or 1)
    rate = ctx.rate_override
    if rate is None and (spec.rate is not None or spec.mean is not None):  # neither: reported below
        rate = spec.effective_rate()
    if rate is None:
        builder.fail(origin.error(f"timed transition '{name}' needs a rate (or a mean delay)"))
        return None
    servers = INFINITE if spec.servers == "infinite" else int(spec.servers)
    return TransitionDef(name, "timed", rate=float(rate), servers=servers)


def _record_origin(builder: NetBuilder, name: str, template: str, pattern: str, values: dict[str, str]) -> None:
    """Remember which template instance made place ``name``: the placeholders of its name pattern
    and their values (``<set+k>`` shifts excluded: their value is not the binding's). Kept in the
    net's provenance (outside ``net_id``), so ``execute`` configs can match places by pattern."""
    keys = [m.group(1) for m in PLACEHOLDER.finditer(pattern)]
    if any(m.group(2) for m in PLACEHOLDER.finditer(pattern)):
        return
    builder.place_origins[name] = (template, pattern, {k: values[k] for k in keys if k in values})


def add_body(builder: NetBuilder, body: NetBody, ctx: BodyContext, template_class: str | None = None) -> list[str]:
    """Add one instance of a body (a net file, a mission's net, a template instance).

    Returns the names of the timed transitions it added. Elements referring past the end
    of an index set are left out (a transition with all its inline arcs).
    """
    sub, src, loc = ctx.sub, ctx.source, ctx.loc
    timed: list[str] = []
    for i, p in enumerate(body.places):
        origin = Origin(src, loc + ("places", i))
        try:
            name = sub(p.name)
        except OutOfRange:
            continue
        if "<" in name and not builder.check_name(name, "place", origin):
            continue
        d = _place_def(p, name, ctx, origin, builder, template_class)
        if d is not None:
            builder.add_place(d, origin)
            if loc[:1] == ("templates",) and name not in builder.place_origins:
                _record_origin(builder, name, str(loc[1]), p.name, sub.values)
        else:
            builder.failed.add(name)
    for j, t in enumerate(body.transitions):
        origin = Origin(src, loc + ("transitions", j))
        try:
            name = sub(t.name)
            arcs = [(sub(pl), w, direction, key, pl)
                    for direction, key, arcmap in (("in", "in", t.inputs), ("out", "out", t.outputs),
                                                   ("inhibitor", "inhibit", t.inhibitors))
                    for pl, w in arcmap.items()]
        except OutOfRange:
            continue
        d = _transition_def(t, name, ctx, origin, builder)
        if d is None:
            builder.failed.add(name)
            continue
        builder.add_transition(d, origin)
        if d.kind == "timed":
            timed.append(name)
        for pl, w, direction, key, written in arcs:
            builder.add_arc(pl, name, direction, w, Origin(src, origin.loc + (key, written)))
    for k, a in enumerate(body.arcs):
        origin = Origin(src, loc + ("arcs", k))
        try:
            s, t_ = sub(a.source), sub(a.target)
        except OutOfRange:
            continue
        if builder.check_name(s, "arc", origin) and builder.check_name(t_, "arc", origin):
            builder.pending_arcs.append((s, t_, a.weight, a.inhibitor, origin))
    return timed

