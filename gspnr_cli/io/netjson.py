"""The ``net.json`` artifact: canonical, versioned (``gspnr-net/1``), sorted, pretty JSON.

Identical nets give byte-identical files; ``net_id`` hashes the net without its name and
provenance. Reading refuses unknown format versions and files whose content no longer
matches their ``net_id``.
"""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gspnr_cli.errors import GspnrError
from gspnr_cli.io.source import Source, parse
from gspnr_cli.model.net import FORMAT, ArcDef, Net, PlaceDef, TransitionDef, build_net, gc_paused, INFINITE

__all__ = ["JArc", "JClass", "JPlace", "JPlaceReward", "JRewards", "JTransition", "JTransitionReward", "NetJson",
           "dumps", "from_source", "is_netjson", "loads", "to_dict"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class JPlace(_Strict):
    name: str
    role: Literal["robot", "resource"]
    tokens: int = Field(ge=0)
    robot_class: str | None = Field(None, alias="class")


class JTransition(_Strict):
    name: str
    kind: Literal["action", "random", "timed"]
    rate: float | None = Field(None, gt=0)
    servers: int | Literal["infinite"] | None = None
    priority: int | None = Field(None, ge=1)
    weight: float | None = Field(None, gt=0)


class JArc(_Strict):
    place: str
    transition: str
    direction: Literal["in", "out", "inhibitor"]
    weight: int = Field(ge=1)


class JPlaceReward(_Strict):
    place: str
    value: float
    per_token: bool


class JTransitionReward(_Strict):
    transition: str
    value: float


class JRewards(_Strict):
    places: list[JPlaceReward]
    transitions: list[JTransitionReward]


class JClass(_Strict):
    places: list[str]
    tokens: int


class NetJson(_Strict):
    """Schema of the net.json artifact (format gspnr-net/1)."""

    format: Literal["gspnr-net/1"]
    name: str
    net_id: str
    places: list[JPlace]
    transitions: list[JTransition]
    arcs: list[JArc]
    rewards: JRewards
    initial_marking: dict[str, int]
    classes: dict[str, JClass]
    provenance: dict[str, Any]


def to_dict(net: Net) -> dict[str, Any]:
    d, net_id = net.canonical_with_id()
    d["format"] = FORMAT
    d["name"] = net.name
    d["net_id"] = net_id
    d["provenance"] = dict(net.provenance)
    return d


@gc_paused
def dumps(net: Net) -> str:
    """The net.json text of ``net``: sorted keys, two-space indent, one element per line."""
    return _pretty(to_dict(net), "") + "\n"


# one encoder for every record: json.dumps(x, sort_keys=True, ensure_ascii=False) builds a new
# JSONEncoder per call, which dominated dumps() on large nets; the output is the same
_encode = json.JSONEncoder(sort_keys=True, ensure_ascii=False).encode


def _flat(obj: Any) -> bool:
    if not isinstance(obj, dict):
        return False
    for v in obj.values():  # a plain loop: this runs once per record
        if isinstance(v, (dict, list)):
            return False
    return True


def _pretty(obj: Any, pad: str) -> str:
    """Pretty JSON whose innermost records (places, arcs, ...) stay on one line each."""
    inner = pad + "  "
    if isinstance(obj, dict) and obj and not (_flat(obj) and pad.count(" ") >= 4):
        items = [f"{inner}{_encode(k)}: {_pretty(obj[k], inner)}" for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj:
        if all(_flat(x) or not isinstance(x, (dict, list)) for x in obj):
            items = [inner + _encode(x) for x in obj]
        else:
            items = [inner + _pretty(x, inner) for x in obj]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return _encode(obj)


def is_netjson(data: Any) -> bool:
    return isinstance(data, dict) and isinstance(data.get("format"), str) and \
        data["format"].startswith("gspnr-net/")


def loads(text: str, name: str = "net.json") -> Net:
    return from_source(parse(name, text, "json"))


def from_source(source: Source) -> Net:
    data = source.data
    if not isinstance(data, dict) or "format" not in data:
        raise source.error((), "not a gspnr net.json (no 'format' key)")
    if data["format"] != FORMAT:
        raise source.error(("format",), f"unsupported net.json format '{data['format']}' "
                           f"(this gspnr reads {FORMAT}); re-run 'gspnr compose' with a matching version")
    try:
        doc = NetJson.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = tuple(e["loc"])
        raise source.error(loc, f"corrupted net.json: {'.'.join(map(str, loc))}: {e['msg']}") from None
    places = [PlaceDef(p.name, p.tokens, p.role, p.robot_class if p.role == "robot" else None)
              for p in doc.places]
    transitions = []
    for t in doc.transitions:
        if t.kind == "timed":
            if t.rate is None:
                raise source.error(("transitions",), f"corrupted net.json: timed transition '{t.name}' has no rate")
            servers = INFINITE if t.servers in (None, "infinite") else int(t.servers)
            transitions.append(TransitionDef(t.name, "timed", rate=t.rate, servers=servers))
        else:
            transitions.append(TransitionDef(t.name, t.kind, weight=t.weight if t.kind == "random" else None,
                                             priority=t.priority or 1))
    arcs = [ArcDef(a.place, a.transition, a.direction, a.weight) for a in doc.arcs]
    pr: dict[str, float] = {}
    prt: dict[str, float] = {}
    for r in doc.rewards.places:
        target = prt if r.per_token else pr
        target[r.place] = target.get(r.place, 0.0) + r.value
    tr = {r.transition: r.value for r in doc.rewards.transitions}
    try:
        net = build_net(places, transitions, arcs, pr, prt, tr, name=doc.name, provenance=doc.provenance)
    except (GspnrError, KeyError) as exc:
        raise GspnrError(f"corrupted net.json: {exc}", source.name) from None
    if net.net_id != doc.net_id:
        raise source.error(("net_id",), f"net.json content does not match its net_id {doc.net_id} "
                           f"(edited or corrupted; content hashes to {net.net_id})")
    return net
