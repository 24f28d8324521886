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

import fnmatch
import itertools
import re
from dataclasses import dataclass
from typing import Iterable, Iterator

from gspnr_cli import __version__
from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.spec import (ActionSpec, ApplySpec, MapFile, MissionFile, NetBody, NetFile, RewardSpec,
                              TemplateSpec, TransitionSpec)
from gspnr_cli.model.net import INFINITE, ArcDef, Net, PlaceDef, TransitionDef, build_net, gc_paused

MAX_ERRORS = 20
# the largest rate a timed transition may have: exit rates sum a marking's rates (times their
# servers), and eta adds 1; below 1e150 no such sum of a net's rates comes near float overflow
MAX_RATE = 1e150
_PLACEHOLDER = re.compile(r"<([A-Za-z0-9_]+)([+-]\d+)?>")
_UNRESOLVED = re.compile(r"<[^<>\s]*>")


@dataclass(frozen=True)
class Origin:
    """Where an element was written: a source file and the element's path in it."""

    source: Source
    loc: Loc

    def error(self, message: str) -> GspnrError:
        err = self.source.error(self.loc, message)
        err.template_loc = self.loc if self.loc[:1] == ("templates",) else None  # see NetBuilder.fail
        return err

    def describe(self) -> str:
        line, col = self.source.where(self.loc)
        if not line:
            return self.source.name
        return f"{self.source.name}:{line}:{col}" if col else f"{self.source.name}:{line}"


class _OutOfRange(Exception):
    """A ``<set+k>`` placeholder points past the end of its set: the element is left out."""


class Substitution:
    """Replaces ``<key>`` and ``<set+k>`` placeholders in element names."""

    def __init__(self, values: dict[str, str], sets: dict[str, list[str]]):
        self.values = values
        self.sets = sets

    def __call__(self, name: str) -> str:
        if "<" not in name:
            return name
        return _PLACEHOLDER.sub(self._replace, name)

    def _replace(self, m: re.Match) -> str:
        key, offset = m.group(1), m.group(2)
        if key not in self.values:
            return m.group(0)  # reported as unresolved afterwards
        if not offset:
            return self.values[key]
        if key not in self.sets:
            return m.group(0)
        values = self.sets[key]
        i = values.index(self.values[key]) + int(offset)
        if not 0 <= i < len(values):
            raise _OutOfRange
        return values[i]


class NetBuilder:
    """Accumulates places, transitions and arcs by name, merging identical definitions."""

    def __init__(self) -> None:
        self.places: dict[str, tuple[PlaceDef, Origin]] = {}
        self.transitions: dict[str, tuple[TransitionDef, Origin]] = {}
        self.arcs: dict[tuple[str, str, str], tuple[int, Origin]] = {}
        self.pending_arcs: list[tuple[str, str, int, bool, Origin]] = []  # from, to, weight, inhibitor
        self.extra_tokens: dict[str, int] = {}
        # place -> (template, name pattern, bindings): where a template instance made it (first one)
        self.place_origins: dict[str, tuple[str, str, dict[str, str]]] = {}
        self.map_nodes: dict[str, dict] = {}
        self.errors: list[GspnrError] = []
        self._seen: set[str] = set()
        # names whose definition was already reported as wrong: arcs and robots naming them
        # are not reported again (one mistake, one error line)
        self.failed: set[str] = set()
        # (file, line, col) -> [first error, more instances, its message, templates (ordered)]
        self._instances: dict[tuple, list] = {}

    def fail(self, err: GspnrError) -> None:
        text = str(err)
        if text in self._seen:  # the same mistake in a template, once per instance
            return
        self._seen.add(text)
        tloc = getattr(err, "template_loc", None)
        if tloc is not None and err.line:
            # one written element of a template, wrong in each of its instances: one line, counted
            key = (err.file, err.line, err.col)
            first = self._instances.get(key)
            if first is not None:  # [error, more, message, templates]
                first[1] += 1
                first[3].setdefault(str(tloc[1]))
                which = " and ".join(f"'{t}'" for t in first[3])
                first[0].message = f"{first[2]} (and {first[1]} more instance{'s' if first[1] > 1 else ''} " \
                                   f"of template{'s' if len(first[3]) > 1 else ''} {which})"
                return
            self._instances[key] = [err, 0, err.message, {str(tloc[1]): None}]
        self.errors.append(err)
        if len(self.errors) >= MAX_ERRORS:
            raise GspnrErrors(self.errors)

    def check_name(self, name: str, what: str, origin: Origin) -> bool:
        m = _UNRESOLVED.search(name)
        if m:
            self.fail(origin.error(f"placeholder '{m.group(0)}' left unresolved in {what} name '{name}'"))
            self.failed.add(name)
            return False
        return True

    def add_place(self, p: PlaceDef, origin: Origin) -> None:
        if not self.check_name(p.name, "place", origin):
            return
        old = self.places.get(p.name)
        if old is None:
            if p.name in self.transitions:
                self.fail(origin.error(f"place '{p.name}' has the name of a transition "
                                       f"(defined at {self.transitions[p.name][1].describe()})"))
                self.failed.add(p.name)
                return
            self.places[p.name] = (p, origin)
        elif old[0] != p:
            self.fail(origin.error(f"place '{p.name}' defined twice with different definitions: "
                                   f"{_diff(old[0], p)} (first at {old[1].describe()})"))
            self.failed.add(p.name)

    def add_transition(self, t: TransitionDef, origin: Origin) -> None:
        if not self.check_name(t.name, "transition", origin):
            return
        if t.kind == "timed" and not (t.rate is not None and t.rate <= MAX_RATE):
            self.fail(origin.error(f"timed transition '{t.name}': rate {t.rate:g} is too large (at most "
                                   f"{MAX_RATE:g}; a rate is 1/mean, or 1/duration on an edge): sums of such "
                                   f"rates overflow to infinity"))
            self.failed.add(t.name)
            return
        old = self.transitions.get(t.name)
        if old is None:
            if t.name in self.places:
                self.fail(origin.error(f"transition '{t.name}' has the name of a place "
                                       f"(defined at {self.places[t.name][1].describe()})"))
                self.failed.add(t.name)
                return
            self.transitions[t.name] = (t, origin)
        elif old[0] != t:
            self.fail(origin.error(f"transition '{t.name}' defined twice with different definitions: "
                                   f"{_diff(old[0], t)} (first at {old[1].describe()})"))
            self.failed.add(t.name)

    def add_arc(self, place: str, transition: str, direction: str, weight: int, origin: Origin) -> None:
        if not self.check_name(place, "place", origin):
            return
        key = (place, transition, direction)
        old = self.arcs.get(key)
        if old is None:
            self.arcs[key] = (weight, origin)
        elif old[0] != weight:
            self.fail(origin.error(f"{direction} arc {place} / {transition} defined twice with weights "
                                   f"{old[0]} and {weight} (first at {old[1].describe()})"))

    def add_tokens(self, place: str, count: int) -> None:
        self.extra_tokens[place] = self.extra_tokens.get(place, 0) + count

    def _resolve_pending(self) -> None:
        for src, dst, weight, inhibitor, origin in self.pending_arcs:
            if src in self.places and dst in self.transitions:
                self.add_arc(src, dst, "inhibitor" if inhibitor else "in", weight, origin)
            elif src in self.transitions and dst in self.places:
                if inhibitor:
                    self.fail(origin.error(f"inhibitor arc must go from a place to a transition, "
                                           f"not from transition '{src}'"))
                else:
                    self.add_arc(dst, src, "out", weight, origin)
            else:
                bad = src if src not in self.places and src not in self.transitions else dst
                if bad in self.failed:
                    continue
                if (src in self.places and dst in self.places) or (src in self.transitions
                                                                   and dst in self.transitions):
                    kind = "places" if src in self.places else "transitions"
                    self.fail(origin.error(f"arc {src} -> {dst}: both ends are {kind} (an arc joins "
                                           f"a place and a transition)"))
                    continue
                self.fail(origin.error(f"arc {src} -> {dst}: unknown place or transition '{bad}'"))

    def finish(self, rewards: Iterable[tuple[RewardSpec, Origin]], name: str,
               sources: Iterable[Source]) -> Net:
        """Check the merged net and build it; raises :class:`GspnrErrors` listing every problem."""
        self._resolve_pending()
        touched: set[str] = set()
        has_input: set[str] = set()
        for (place, transition, direction), (_, origin) in self.arcs.items():
            if place in self.failed or transition in self.failed:
                touched.add(place)
                has_input.add(transition)
                continue
            if place not in self.places:
                self.fail(origin.error(f"transition '{transition}': unknown place '{place}'"))
                continue
            if transition not in self.transitions:
                self.fail(origin.error(f"arc from/to '{place}': unknown transition '{transition}'"))
                continue
            touched.add(place)
            if direction == "in":
                has_input.add(transition)
        if self.errors:
            # places no arc touches, transitions without input and rewards matching nothing are
            # often consequences of the errors above (an element left out): checked once those are fixed
            raise GspnrErrors(self.errors)
        for pname, (_, origin) in self.places.items():
            if pname not in touched:
                self.fail(origin.error(f"place '{pname}' is touched by no arc"))
        for tname, (_, origin) in self.transitions.items():
            if tname not in has_input:
                self.fail(origin.error(f"transition '{tname}' has no input place (it could fire forever)"))
        for place in self.extra_tokens:
            assert place in self.places
        place_r, place_rt, trans_r = self._rewards(rewards)
        if self.errors:
            raise GspnrErrors(self.errors)
        places = [PlaceDef(p.name, p.tokens + self.extra_tokens.get(p.name, 0), p.role, p.robot_class)
                  for p, _ in self.places.values()]
        arcs = [ArcDef(p, t, d, w) for (p, t, d), (w, _) in self.arcs.items()]
        provenance = {"tool": f"gspnr {__version__}",
                      "sources": [{"path": s.name, "sha256": s.sha256} for s in sources]}
        if self.place_origins:
            provenance["origins"] = {"places": {n: {"template": tpl, "pattern": pat, "bindings": b}
                                                for n, (tpl, pat, b) in sorted(self.place_origins.items())}}
        if self.map_nodes:
            provenance["map"] = {"nodes": self.map_nodes}
        return build_net(places, [t for t, _ in self.transitions.values()], arcs,
                         place_r, place_rt, trans_r, name=name, provenance=provenance)

    def _rewards(self, rewards: Iterable[tuple[RewardSpec, Origin]]):
        place_r: dict[str, float] = {}
        place_rt: dict[str, float] = {}
        trans_r: dict[str, float] = {}
        place_names = list(self.places)
        trans_names = list(self.transitions)
        for spec, origin in rewards:
            if spec.place is not None:
                hits = _match(spec.place, place_names, self.places)
                target = place_rt if spec.per_token else place_r
                what = "place"
            else:
                hits = _match(spec.transition, trans_names, self.transitions)  # type: ignore[arg-type]
                target = trans_r
                what = "transition"
            if not hits:
                pattern = spec.place if spec.place is not None else spec.transition
                pool = place_names if spec.place is not None else trans_names
                self.fail(origin.error(f"reward {what} '{pattern}' matches no {what}{did_you_mean(pattern, pool)}"))
                continue
            for h in hits:
                target[h] = target.get(h, 0.0) + spec.value
        return place_r, place_rt, trans_r


def _match(pattern: str, names: list[str], table: dict) -> list[str]:
    if not any(c in pattern for c in "*?["):
        return [pattern] if pattern in table else []
    rx = re.compile(fnmatch.translate(pattern))
    return [n for n in names if rx.match(n)]


def _diff(a, b) -> str:
    if getattr(a, "kind", None) != getattr(b, "kind", None):
        fields = ["kind"]  # the other fields follow from the kind
    else:
        fields = list(a.__dataclass_fields__)
    parts = []
    for f in fields:
        va, vb = getattr(a, f), getattr(b, f)
        if va != vb:
            parts.append(f"{f} {_show(f, va)} vs {_show(f, vb)}")
    return ", ".join(parts)


def _show(field: str, v) -> str:
    if field == "servers" and v == INFINITE:
        return "infinite"
    if v is None:
        return "unset"
    if isinstance(v, float) and v.is_integer():
        return str(int(v)) if abs(v) < 1e15 else str(v)
    return repr(v) if isinstance(v, str) else str(v)


# --- elements of a net body ------------------------------------------------------------------

@dataclass
class _Context:
    """What instantiating a body needs: where it is, how to name things, class defaults."""

    source: Source
    loc: Loc
    sub: Substitution
    default_class: str | None  # None: several classes, a robot place must say
    classes: tuple[str, ...] = ("robot",)
    rate_override: float | None = None


def _place_def(spec, name: str, ctx: _Context, origin: Origin, builder: NetBuilder,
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


def _transition_def(spec: TransitionSpec, name: str, ctx: _Context, origin: Origin,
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
    keys = [m.group(1) for m in _PLACEHOLDER.finditer(pattern)]
    if any(m.group(2) for m in _PLACEHOLDER.finditer(pattern)):
        return
    builder.place_origins[name] = (template, pattern, {k: values[k] for k in keys if k in values})


def add_body(builder: NetBuilder, body: NetBody, ctx: _Context, template_class: str | None = None) -> list[str]:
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
        except _OutOfRange:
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
        except _OutOfRange:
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
        except _OutOfRange:
            continue
        if builder.check_name(s, "arc", origin) and builder.check_name(t_, "arc", origin):
            builder.pending_arcs.append((s, t_, a.weight, a.inhibitor, origin))
    return timed


# --- public entry points ------------------------------------------------------------------------

@gc_paused
def compose_net_file(spec: NetFile, source: Source) -> Net:
    """Normalize a hand-written net."""
    builder = NetBuilder()
    ctx = _Context(source, (), Substitution({}, {}), "robot", _classes_of_body(spec))
    add_body(builder, spec, ctx)
    rewards = [(r, Origin(source, ("rewards", i))) for i, r in enumerate(spec.rewards)]
    return builder.finish(rewards, spec.name or _stem(source), [source])


def _classes_of_body(body: NetBody) -> tuple[str, ...]:
    return tuple(sorted({p.robot_class for p in body.places if p.robot_class} | {"robot"}))


def _stem(source: Source) -> str:
    from pathlib import Path
    return "stdin" if source.name == "<stdin>" else Path(source.name).stem


@dataclass(frozen=True)
class _Edge:
    source: str
    target: str
    duration: float | None
    loc: Loc


def map_edges(spec: MapFile, source: Source) -> tuple[dict[str, int], dict[tuple[str, str], _Edge]]:
    """Nodes (name -> index in file) and directed edges of a map, checked."""
    errors: list[GspnrError] = []
    nodes: dict[str, int] = {}
    for i, n in enumerate(spec.nodes):
        if n.name in nodes:
            errors.append(source.error(("nodes", i), f"node '{n.name}' listed twice"))
        nodes.setdefault(n.name, i)
    edges: dict[tuple[str, str], _Edge] = {}
    for i, e in enumerate(spec.edges):
        loc = ("edges", i)
        for end, key in ((e.source, "from"), (e.target, "to")):
            if end not in nodes:
                errors.append(source.error(loc + (key,), f"edge {e.source}->{e.target}: unknown node "
                                                         f"'{end}'{did_you_mean(end, nodes)}"))
        pairs = [(e.source, e.target)] + ([(e.target, e.source)] if e.two_way else [])
        for a, b in pairs:
            if (a, b) in edges:
                errors.append(source.error(loc, f"edge {a}->{b} listed twice"))
            edges[(a, b)] = _Edge(a, b, e.duration, loc)
    if errors:
        raise GspnrErrors(errors[:MAX_ERRORS])
    return nodes, edges


@gc_paused
def compose_mission(spec: MissionFile, source: Source, map_spec: MapFile | None,
                    map_source: Source | None) -> Net:
    """Compose a mission over a map (Algorithm 1 with dictionary merges)."""
    builder = NetBuilder()
    nodes: dict[str, int] = {}
    edges: dict[tuple[str, str], _Edge] = {}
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

    def ctx(loc: Loc, values: dict[str, str], rate: float | None = None) -> _Context:
        return _Context(source, loc, Substitution(values, spec.sets), default_class, classes, rate)

    needs_map = bool(spec.apply or spec.actions)
    if needs_map and map_spec is None:
        raise source.error(("apply",) if spec.apply else ("actions",),
                           "this mission applies templates to a map: give --map MAP or 'map:' in the file")
    node_tags: dict[str, set[str]] = {n.name: set(n.tags) for n in map_spec.nodes} if map_spec else {}
    if map_spec is not None:
        builder.map_nodes = {n.name: _node_attributes(n) for n in map_spec.nodes}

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
        for values, rate, target_loc in _targets(rule, template, rloc, nodes, edges, node_tags, source, builder):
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
        _add_action(builder, action, ("actions", i), spec, source, nodes, classes, default_class)
    add_body(builder, spec.net, ctx(("net",), {}))
    _add_robots(builder, spec, source, nodes, classes)
    rewards = [(r, Origin(source, ("rewards", i))) for i, r in enumerate(spec.rewards)]
    sources = [source] + ([map_source] if map_source is not None else [])
    return builder.finish(rewards, spec.name or _stem(source), sources)


def _node_attributes(node) -> dict:
    """A map node's attributes kept in the net's provenance: coordinates (when given) and tags."""
    out: dict = {"tags": sorted(node.tags)}
    for k in ("x", "y"):
        v = getattr(node, k, None)
        if v is not None:
            out[k] = v
    return out


def _targets(rule: ApplySpec, template: TemplateSpec, rloc: Loc, nodes: dict[str, int],
             edges: dict[tuple[str, str], _Edge], node_tags: dict[str, set[str]], source: Source,
             builder: NetBuilder) -> Iterator[tuple[dict[str, str], float | None, Loc]]:
    """Placeholder values (and edge rate) of each place an apply rule instantiates at."""
    if template.per == "once":
        if rule.nodes is not None or rule.edges is not None or rule.tags is not None:
            key = "nodes" if rule.nodes is not None else "edges" if rule.edges is not None else "tags"
            builder.fail(source.error(rloc + (key,), f"template '{rule.template}' is 'per: once': "
                                      f"it takes no nodes, edges or tags"))
            return
        yield {}, None, rloc
        return
    if template.per == "node":
        if rule.edges is not None:
            builder.fail(source.error(rloc + ("edges",), f"template '{rule.template}' is a node "
                                      f"template (per: node): apply it to nodes, not edges"))
            return
        if rule.tags is not None:
            chosen = [n for n in nodes if node_tags.get(n, set()) & set(rule.tags)]
            if not chosen:
                tags = sorted(set().union(*node_tags.values())) if node_tags else []
                builder.fail(source.error(rloc + ("tags",), f"no map node has tag(s) {', '.join(rule.tags)}"
                                          f"{did_you_mean(rule.tags[0], tags) if len(rule.tags) == 1 else ''}"))
        elif rule.nodes is None or rule.nodes == "all":
            chosen = list(nodes)
        else:
            chosen = []
            for k, n in enumerate(rule.nodes):
                if n not in nodes:
                    builder.fail(source.error(rloc + ("nodes", k), f"unknown node '{n}' in apply rule "
                                              f"of template '{rule.template}'{did_you_mean(n, nodes)}"))
                else:
                    chosen.append(n)
        for n in chosen:
            yield {"node": n, "1": n}, None, rloc
        return
    # edge template
    if rule.nodes is not None or rule.tags is not None:
        key = "nodes" if rule.nodes is not None else "tags"
        builder.fail(source.error(rloc + (key,), f"template '{rule.template}' is an edge template "
                                  f"(per: edge): apply it to edges, not {key}"))
        return
    if rule.edges is None or rule.edges == "all":
        chosen_edges = list(edges.values())
    else:
        chosen_edges = []
        for k, e in enumerate(rule.edges):
            pair = _edge_pair(e)
            if pair is None:
                shown = "[" + ", ".join(map(str, e)) + "]" if isinstance(e, list) else f"'{e}'"
                builder.fail(source.error(rloc + ("edges", k), f"edge {shown}: write 'A->B' or [A, B]"))
            elif pair not in edges:
                builder.fail(source.error(rloc + ("edges", k), f"unknown edge {pair[0]}->{pair[1]} "
                                          f"(not in the map)"))
            else:
                chosen_edges.append(edges[pair])
    for e in chosen_edges:
        rate = 1.0 / e.duration if e.duration is not None else None
        yield {"from": e.source, "to": e.target, "1": e.source, "2": e.target}, rate, rloc


def _edge_pair(e) -> tuple[str, str] | None:
    if isinstance(e, list):
        return (e[0], e[1]) if len(e) == 2 else None
    for sep in ("->", "→"):
        if sep in e:
            a, b = e.split(sep, 1)
            return a.strip(), b.strip()
    return None


def _location(spec: MissionFile, robot_class: str) -> str:
    c = spec.classes.get(robot_class)
    return c.location if c is not None else "<node>"


def _add_action(builder: NetBuilder, action: ActionSpec, loc: Loc, spec: MissionFile, source: Source,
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
    left = [m.group(1) for m in _PLACEHOLDER.finditer(pattern) if m.group(1) not in ("node", "1")]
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


def _add_robots(builder: NetBuilder, spec: MissionFile, source: Source, nodes: dict[str, int],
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
