"""The rewards sidecar: what PNPRO, PNML and GreatSPN ``.net`` files cannot hold.

Rewards, place roles and robot classes have no place in other tools' net formats. ``gspnr
export`` writes them beside the net (``net.PNPRO`` -> ``net.rewards.yaml``) and ``gspnr import
--rewards FILE`` applies them, so ``import(export(net))`` is the same net (the same
``net_id``). The file (YAML, TOML or JSON)::

    kind: rewards                 # optional
    net: cleaning                 # optional: the net it was written for (informative)
    net_id: sha256:...            # optional: that net's id (see :func:`apply_sidecar`)
    rewards:                      # the reward syntax of nets (docs/semantics.md)
      - {place: "Navigating*", value: -0.1, per_token: true}
      - {transition: FinishedMop_L1, value: 15}
    resources: [r.Required_P1]    # optional: ALL resource places (every other place is a robot place)
    classes:                      # optional: robot class -> ALL its places
      inspector: [Center_InspectorHigh, ...]

- ``rewards`` replace the net's rewards (an empty list removes them). Targets are exact names
  or glob patterns; an exact name is matched literally even if it contains ``*?[``; a target
  that matches nothing is an error.
- ``resources`` (when given) is the complete list of resource places; without it, the
  importers' reading stays (``r.*`` are resources).
- ``classes`` (when given) lists every robot place under exactly one class; without it,
  robot places are of class ``robot``.
- Every name must exist in the net and be of the right kind (one located line, exit 2).

The same text is embedded in PNML exports (``<toolspecific tool="gspnr">``): see
:func:`pnml_toolspecific`.
"""

from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.model.located import Source
from gspnr_cli.model.net import RESOURCE, TIMED, KIND_NAMES, ArcDef, Net, PlaceDef, TransitionDef, build_net
from gspnr_cli.model.spec import Name, RewardSpec

__all__ = ["SidecarFile", "Sidecar", "sidecar_text", "sidecar_path", "load_sidecar", "parse_sidecar",
           "apply_sidecar", "net_defs", "yaml_float", "yaml_str", "TOOL", "pnml_toolspecific"]

TOOL = "gspnr"  # the PNML toolspecific tool name
KIND = "rewards"


class SidecarFile(BaseModel):
    """Rewards, resources and robot classes of a net stored in another tool's format."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=True)

    kind: Literal["rewards"] = "rewards"
    net: str | None = Field(None, description="The net this file was written for (informative).")
    net_id: str | None = Field(None, description="The net_id of the net this file was written for.")
    description: str | None = None
    rewards: list[RewardSpec] = Field(default_factory=list)
    resources: list[Name] | None = Field(None, description="All resource places (others are robot places).")
    classes: dict[str, list[Name]] | None = Field(None, description="Robot class -> all its places.")


@dataclass(frozen=True)
class Sidecar:
    source: Source
    model: SidecarFile

    @property
    def net_id(self) -> str | None:
        return self.model.net_id


# --- writing ------------------------------------------------------------------------------------

def yaml_float(x: float) -> str:
    """A float as YAML that every YAML 1.1/1.2 reader reads back as the same float
    (``1e-05`` would be a string to PyYAML: the mantissa needs a dot)."""
    x = float(x)
    if not math.isfinite(x):
        raise GspnrError(f"a reward value is not finite ({x})")
    r = repr(x)
    if "e" in r:
        mant, exp = r.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        r = f"{mant}e{exp}"
    return r


def yaml_str(s: str) -> str:
    """A string as a YAML double-quoted scalar (JSON escapes are YAML escapes)."""
    import json
    return json.dumps(s, ensure_ascii=False)


def sidecar_path(net_path: str) -> str:
    """``out/net.PNPRO`` -> ``out/net.rewards.yaml`` (``x.net`` too; ``-`` has none)."""
    from pathlib import Path
    p = Path(net_path)
    return str(p.with_name(p.stem + ".rewards.yaml"))


def sidecar_text(net: Net, header: str | None = None) -> str:
    """The sidecar of ``net``: every reward by exact name, all resources, every robot place's class."""
    c = net.canonical()
    lines = []
    lines.append("# gspnr rewards sidecar: the rewards, resources and robot classes of a net, which")
    lines.append("# PNPRO, PNML and GreatSPN .net files cannot hold.")
    if header:
        lines.append(f"# {header}")
    lines.append(f"kind: {KIND}")
    lines.append(f"net: {yaml_str(net.name)}")
    lines.append(f"net_id: {yaml_str(net.net_id)}")
    rewards = []
    for r in c["rewards"]["places"]:
        per = ", per_token: true" if r["per_token"] else ""
        rewards.append(f"  - {{place: {yaml_str(r['place'])}, value: {yaml_float(r['value'])}{per}}}")
    for r in c["rewards"]["transitions"]:
        rewards.append(f"  - {{transition: {yaml_str(r['transition'])}, value: {yaml_float(r['value'])}}}")
    lines.append("rewards:" + ("" if rewards else " []"))
    lines.extend(rewards)
    resources = [p["name"] for p in c["places"] if p["role"] == "resource"]
    lines.append("resources: [" + ", ".join(yaml_str(n) for n in resources) + "]")
    classes = c["classes"]
    lines.append("classes:" + ("" if classes else " {}"))
    for cls, info in classes.items():
        lines.append(f"  {yaml_str(cls)}: [" + ", ".join(yaml_str(n) for n in info["places"]) + "]")
    return "\n".join(lines) + "\n"


# --- reading ------------------------------------------------------------------------------------

def parse_sidecar(source: Source) -> Sidecar:
    """Validate a parsed sidecar file (shape only; names are checked by :func:`apply_sidecar`)."""
    data = source.data
    if not isinstance(data, dict):
        raise source.error((), "not a rewards sidecar: expected a mapping with 'rewards:' "
                               "(and optionally 'resources:', 'classes:')")
    if "kind" in data and data["kind"] != KIND:
        raise source.error(("kind",), f"kind: expected '{KIND}' for a rewards sidecar (got {data['kind']!r})")
    try:
        model = SidecarFile.model_validate(data)
    except ValidationError as exc:
        errors = []
        for e in exc.errors():
            loc = tuple(x for x in e.get("loc", ()) if not (isinstance(x, str) and x.startswith("function-")))
            where = ".".join(str(x) for x in loc if not isinstance(x, int)) or "file"
            msg = e.get("msg", "invalid").removeprefix("Value error, ")
            if e.get("type") == "extra_forbidden":
                msg = "unknown field (a sidecar has kind, net, net_id, description, rewards, resources, classes)"
            errors.append(source.error(loc, f"{where}: {msg}"))
        raise (errors[0] if len(errors) == 1 else GspnrErrors(errors)) from None
    return Sidecar(source, model)


def load_sidecar(path: str) -> Sidecar:
    """Read a sidecar file (YAML, TOML or JSON; ``-``: stdin)."""
    from gspnr_cli.io.source import load
    return parse_sidecar(load(path))


def net_defs(net: Net) -> tuple[list[PlaceDef], list[TransitionDef], list[ArcDef]]:
    """The element definitions of a net (what :func:`build_net` takes)."""
    role, initial = net.role.tolist(), net.initial.tolist()
    places = [PlaceDef(n, int(initial[i]), "resource", None) if role[i] == RESOURCE
              else PlaceDef(n, int(initial[i]), "robot", net.place_class[i]) for i, n in enumerate(net.places)]
    kind, rate, weight = net.kind.tolist(), net.rate.tolist(), net.weight.tolist()
    servers, priority = net.servers.tolist(), net.priority.tolist()
    transitions = []
    for j, n in enumerate(net.transitions):
        k = KIND_NAMES[kind[j]]
        if kind[j] == TIMED:
            transitions.append(TransitionDef(n, k, rate=float(rate[j]), servers=int(servers[j])))
        elif k == "random":
            transitions.append(TransitionDef(n, k, weight=float(weight[j]), priority=int(priority[j])))
        else:
            transitions.append(TransitionDef(n, k, priority=int(priority[j])))
    return places, transitions, net.arcs()


def _matches(pattern: str, names: tuple[str, ...], index: dict[str, int]) -> list[str]:
    if pattern in index:
        return [pattern]
    if not any(c in pattern for c in "*?["):
        return []
    rx = re.compile(fnmatch.translate(pattern))
    return [n for n in names if rx.match(n)]


def apply_sidecar(net: Net, sidecar: Sidecar) -> Net:
    """``net`` with the sidecar's rewards, resources and classes (name and provenance kept,
    the sidecar recorded in the provenance). Unknown names, a place in two classes, a
    resource in a class, a robot place in no class: located errors, all reported at once."""
    m, src = sidecar.model, sidecar.source
    errors: list[GspnrError] = []
    places, transitions, arcs = net_defs(net)
    pidx, tidx = net.place_index, net.transition_index
    role = {p.name: p.role for p in places}
    cls = {p.name: p.robot_class for p in places}
    if m.resources is not None:
        res = set()
        for i, n in enumerate(m.resources):
            if n not in pidx:
                kind = "a transition" if n in tidx else "no place"
                errors.append(src.error(("resources", i), f"resources: '{n}' is {kind} of the net"))
            elif n in res:
                errors.append(src.error(("resources", i), f"resources: '{n}' is listed twice"))
            res.add(n)
        for n in role:
            role[n] = "resource" if n in res else "robot"
    if m.classes is not None:
        seen: dict[str, str] = {}
        for c, members in m.classes.items():
            if not c:
                errors.append(src.error(("classes",), "classes: a class name must not be empty"))
            for i, n in enumerate(members):
                loc = ("classes", c, i)
                if n not in pidx:
                    kind = "a transition" if n in tidx else "no place"
                    errors.append(src.error(loc, f"classes: {c}: '{n}' is {kind} of the net"))
                elif role[n] == "resource":
                    errors.append(src.error(loc, f"classes: {c}: '{n}' is a resource place, not a robot place"))
                elif n in seen:
                    errors.append(src.error(loc, f"classes: '{n}' is in two classes ('{seen[n]}' and '{c}')"))
                else:
                    seen[n] = c
        for n in net.places:
            if role[n] == "robot" and n not in seen and not errors:
                errors.append(src.error(("classes",), f"classes: robot place '{n}' is in no class (list it under "
                                                      f"a class, or under resources:)"))
                break
        for n, c in seen.items():
            cls[n] = c
    for n in net.places:
        if role[n] == "robot" and not cls[n]:
            cls[n] = "robot"
    place_r: dict[str, float] = {}
    place_rt: dict[str, float] = {}
    trans_r: dict[str, float] = {}
    for i, r in enumerate(m.rewards):
        if r.place is not None:
            hits = _matches(r.place, net.places, pidx)
            target, what, pattern = (place_rt if r.per_token else place_r), "place", r.place
            if not hits and r.place in tidx:
                errors.append(src.error(("rewards", i, "place"), f"reward place '{r.place}' is a transition"))
                continue
        else:
            hits = _matches(r.transition, net.transitions, tidx)  # type: ignore[arg-type]
            target, what, pattern = trans_r, "transition", r.transition
            if not hits and r.transition in pidx:
                errors.append(src.error(("rewards", i, "transition"), f"reward transition '{r.transition}' is a place"))
                continue
        if not hits:
            errors.append(src.error(("rewards", i), f"reward {what} '{pattern}' matches no {what} of the net"))
            continue
        for h in hits:
            target[h] = target.get(h, 0.0) + r.value
    if errors:
        raise GspnrErrors(errors) if len(errors) > 1 else errors[0]
    new_places = [PlaceDef(p.name, p.tokens, role[p.name], None if role[p.name] == "resource" else cls[p.name])
                  for p in places]
    provenance = dict(net.provenance)
    provenance["rewards_sidecar"] = {"path": src.name, "sha256": src.sha256}
    return build_net(new_places, transitions, arcs, place_r, place_rt, trans_r, name=net.name,
                     provenance=provenance)


def pnml_toolspecific(net: Net, text: str, where: tuple[str, int | None] | None = None) -> Net:
    """Apply a sidecar embedded in a PNML ``<toolspecific tool="gspnr">`` element (its text);
    errors name the XML file and the line of the embedded text."""
    from gspnr_cli.io.source import parse

    name, line0 = where if where is not None else ("<pnml toolspecific>", None)
    try:
        source = parse(name, text, "yaml")
        sidecar = parse_sidecar(source)
        return apply_sidecar(net, sidecar)
    except GspnrError as e:
        errs = e.errors if isinstance(e, GspnrErrors) else [e]
        fixed = [GspnrError(f"<toolspecific tool=\"{TOOL}\">: {x.message}", name,
                            (line0 + x.line - 1) if (line0 and x.line) else line0, None) for x in errs]
        raise (GspnrErrors(fixed) if len(fixed) > 1 else fixed[0]) from None
