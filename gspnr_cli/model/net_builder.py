"""The net builder: places, transitions and arcs collected by name, identical definitions merged.

Composition (:mod:`gspnr_cli.model.compose`) adds every instance's elements here; a name
defined twice the same way is one element, defined twice differently an error naming both
places it was written. :meth:`NetBuilder.finish` checks the merged net (arcs naming unknown
elements, places no arc touches, transitions without input), attaches rewards (glob patterns
over the merged names) and builds the :class:`~gspnr_cli.model.net.Net`. Errors are collected
(at most :data:`MAX_ERRORS`), one line per written mistake, however many instances repeat it.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from typing import Iterable

from gspnr_cli import __version__
from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.model.located import Loc, Source
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net import INFINITE, ArcDef, Net, PlaceDef, TransitionDef, build_net
from gspnr_cli.model.placeholders import UNRESOLVED
from gspnr_cli.model.spec import RewardSpec

__all__ = ["MAX_ERRORS", "MAX_RATE", "Origin", "NetBuilder"]

MAX_ERRORS = 20
# the largest rate a timed transition may have: exit rates sum a marking's rates (times their
# servers), and eta adds 1; below 1e150 no such sum of a net's rates comes near float overflow
MAX_RATE = 1e150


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
        m = UNRESOLVED.search(name)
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
                self.fail(origin.error(f"transition '{transition}': unknown place '{place}'"
                                       f"{did_you_mean(place, list(self.places))}"))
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
        place_r, place_rt, trans_r, entries = self._rewards(rewards)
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
        if entries:
            provenance["rewards"] = entries
        return build_net(places, [t for t, _ in self.transitions.values()], arcs,
                         place_r, place_rt, trans_r, name=name, provenance=provenance)

    def _rewards(self, rewards: Iterable[tuple[RewardSpec, Origin]]):
        """The reward arrays by name (entries matching the same element add up) and one record
        per entry, ``{target, pattern, value, per_token, members}`` (the names it matched), which
        the structural warnings judge one by one (:mod:`gspnr_cli.model.warnings`)."""
        entries: list[dict] = []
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
            entries.append({"target": what, "pattern": spec.place if spec.place is not None else spec.transition,
                            "value": spec.value, "per_token": bool(spec.per_token), "members": hits})
        return place_r, place_rt, trans_r, entries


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

