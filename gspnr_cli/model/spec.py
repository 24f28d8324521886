"""File models: the schema of hand-written nets, topological maps and mission models.

YAML and TOML files share these pydantic models; ``gspnr schema`` exports them as JSON
Schemas (``schemas/``) for editors. The models only check the *shape* of one file; names that
refer across files (templates, nodes, places) are checked by :mod:`gspnr_cli.model.compose`.
Semantics of every field: ``docs/semantics.md``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

from gspnr_cli.model.names import closest

__all__ = ["ActionSpec", "ApplySpec", "ArcSpec", "ArcsField", "ClassSpec", "EdgeSpec", "FileModel", "KINDS",
           "MAX_INT", "MapFile", "MissionFile", "Name", "NetBody", "NetFile", "NodeSpec", "PlaceSpec", "RewardSpec",
           "RobotSpec", "TemplateSpec", "TransitionSpec", "Weight", "infer_kind"]

MAX_INT = 2**31 - 1  # token counts, weights, priorities: far beyond any real net, safe for int64 sums


def _number(value: Any) -> Any:
    """A real number as written: not a boolean, not a quoted string, finite."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number, not {str(value).lower()}")
    if isinstance(value, str):
        raise ValueError(f"must be a number, not a string (got {value!r})")
    if isinstance(value, (int, float)):
        try:
            finite = math.isfinite(value)
        except OverflowError:
            finite = False
        if not finite:
            raise ValueError(f"must be a finite number (got {value})")
    return value


def _integer(value: Any) -> Any:
    """A whole number as written: not a boolean, not a quoted string, not too large."""
    if isinstance(value, bool):
        raise ValueError(f"must be an integer, not {str(value).lower()}")
    if isinstance(value, str):
        raise ValueError(f"must be an integer, not a string (got {value!r})")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"must be an integer (got {value})")
    if isinstance(value, (int, float)) and value > MAX_INT:
        raise ValueError(f"must be at most {MAX_INT} (got {value})")
    return value


def _a(kind: str) -> str:
    return f"an {kind}" if kind[:1] in "aeiou" else f"a {kind}"


def _boolean(value: Any) -> Any:
    """true or false as written (not 1, 0 or a quoted string)."""
    if not isinstance(value, bool):
        raise ValueError(f"must be true or false (got {value!r})")
    return value


Name = Annotated[str, Field(min_length=1, description="An element name (may hold <placeholders> in templates).")]
Weight = Annotated[int, Field(ge=1, description="Arc multiplicity, an integer >= 1."), BeforeValidator(_integer)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=True)


_ARCS_EXPECTED = "a place name, a list of place names or a mapping {place: weight}"


def _arc_map(value: Any) -> Any:
    """Arcs on a transition: ``{place: weight}``, or a list of place names (weight 1 each)."""
    if isinstance(value, str):
        return {value: 1}
    if isinstance(value, list):
        out: dict[str, int] = {}
        for i, v in enumerate(value):
            if not isinstance(v, str) or not v:
                raise PydanticCustomError(
                    "arc_list", "must be " + _ARCS_EXPECTED + " (item {item} is {got})",
                    {"at": (i,), "item": i + 1, "got": repr(v)})
            out[v] = out.get(v, 0) + 1
        return out
    if not isinstance(value, dict):
        raise ValueError(f"must be {_ARCS_EXPECTED} (got {value!r})")
    return value


class PlaceSpec(_Model):
    """A place. A bare string is a place with that name and no tokens."""

    name: Name
    tokens: int = Field(0, ge=0, description="Initial tokens.")
    role: Literal["robot", "resource"] | None = Field(
        None, description="'robot': tokens are robots; 'resource': counters/flags. "
                          "Default: 'resource' for names starting with 'r.', else 'robot'.")
    robot_class: str | None = Field(None, alias="class", min_length=1,
                                    description="Robot class of the tokens (robot places only).")
    description: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        return {"name": value} if isinstance(value, str) else value

    @field_validator("tokens", mode="before")
    @classmethod
    def _whole(cls, v: Any) -> Any:
        return _integer(v)


ArcsField = Annotated[dict[str, Weight], Field(default_factory=dict)]


class TransitionSpec(_Model):
    """A transition: an action (the policy chooses it), a random switch member, or timed."""

    name: Name
    kind: Literal["action", "random", "timed"] = Field(
        description="action: immediate, controllable; random: immediate, uncontrollable, "
                    "chosen by weight among enabled random transitions; timed: exponential delay.")
    rate: float | None = Field(None, gt=0, description="timed: rate of the exponential delay (1/mean).")
    mean: float | None = Field(None, gt=0, description="timed: mean delay, instead of rate.")
    weight: float | None = Field(None, gt=0, description="random: weight in its random switch (default 1).")
    servers: int | Literal["infinite"] = Field(
        "infinite", description="timed: tokens served at once; 'infinite' = each token progresses independently.")
    priority: int | None = Field(None, ge=1, description="immediate: priority (default 1); higher pre-empts lower.")
    inputs: Annotated[dict[str, Weight], Field(default_factory=dict, alias="in",
                                               description="Input places and weights.")]
    outputs: Annotated[dict[str, Weight], Field(default_factory=dict, alias="out",
                                                description="Output places and weights.")]
    inhibitors: Annotated[dict[str, Weight], Field(
        default_factory=dict, alias="inhibit",
        description="Inhibitor arcs: enabled only while the place holds fewer tokens than the weight.")]
    description: str | None = None

    @field_validator("inputs", "outputs", "inhibitors", mode="before")
    @classmethod
    def _arcs(cls, v: Any) -> Any:
        return _arc_map(v)

    # Checks that depend on the kind are field validators, so an error points at the key that
    # is wrong (``rate:`` on an action transition), not at the whole transition. ``kind`` is
    # declared first: it is in ``info.data`` when it is valid. A missing rate is reported by
    # compose (an edge template's timed transition gets its rate from the edge duration).

    @field_validator("rate", "mean", "weight", mode="before")
    @classmethod
    def _real(cls, v: Any) -> Any:
        return v if v is None else _number(v)

    @field_validator("priority", mode="before")
    @classmethod
    def _whole(cls, v: Any) -> Any:
        return v if v is None else _integer(v)

    @field_validator("servers", mode="before")
    @classmethod
    def _servers(cls, v: Any) -> Any:
        if v == "infinite" and isinstance(v, str):
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < 1 or v > MAX_INT:
            raise ValueError(f"must be an integer >= 1 or 'infinite' (got {v!r})")
        return int(v)

    @field_validator("rate", "mean")
    @classmethod
    def _timed_only(cls, v: Any, info: ValidationInfo) -> Any:
        kind = info.data.get("kind")
        if v is not None and kind in ("action", "random"):
            raise ValueError(f"{_a(kind)} transition is immediate: it takes no {info.field_name} "
                             f"(only timed ones do)")
        if info.field_name == "mean" and v is not None and info.data.get("rate") is not None:
            raise ValueError("give rate or mean, not both")
        return v

    @field_validator("servers")
    @classmethod
    def _servers_timed(cls, v: Any, info: ValidationInfo) -> Any:
        kind = info.data.get("kind")
        if v != "infinite" and kind in ("action", "random"):
            raise ValueError(f"{_a(kind)} transition is immediate: it takes no servers (only timed ones do)")
        return v

    @field_validator("weight")
    @classmethod
    def _weight_random(cls, v: Any, info: ValidationInfo) -> Any:
        kind = info.data.get("kind")
        if v is not None and kind == "timed":
            raise ValueError("a timed transition takes a rate, not a weight (weights are for random ones)")
        if v is not None and kind == "action":
            raise ValueError("an action transition is chosen by the policy: it takes no weight "
                             "(weights are for random ones)")
        return v

    @field_validator("priority")
    @classmethod
    def _priority_immediate(cls, v: Any, info: ValidationInfo) -> Any:
        if v is not None and info.data.get("kind") == "timed":
            raise ValueError("a timed transition has no priority (only action and random ones do)")
        return v

    def effective_rate(self) -> float | None:
        if self.kind != "timed":
            return None
        if self.rate is not None:
            return self.rate
        return 1.0 / self.mean if self.mean is not None else None  # neither: compose reports it


class ArcSpec(_Model):
    """An arc listed on its own (the paper's add_arcs): place -> transition or back."""

    source: Name = Field(alias="from", description="A place (input/inhibitor arc) or a transition (output arc).")
    target: Name = Field(alias="to", description="A transition (input/inhibitor arc) or a place (output arc).")
    weight: Weight = 1
    inhibitor: bool = Field(False, description="An inhibitor arc from a place to a transition.")

    @field_validator("inhibitor", mode="before")
    @classmethod
    def _flag(cls, v: Any) -> Any:
        return _boolean(v)


class RewardSpec(_Model):
    """A reward on places or transitions named by exact names or glob patterns (``Inspect*``).

    Place rewards accrue per unit of time while the place is marked (times the token count
    with ``per_token``); transition rewards are earned each time the transition fires.
    Several matching entries add up. Negative values are costs.
    """

    place: Name | None = Field(None, description="Place name or glob pattern.")
    transition: Name | None = Field(None, description="Transition name or glob pattern.")
    value: float
    per_token: bool = Field(False, description="Place rewards: multiply by the number of tokens.")

    @field_validator("value", mode="before")
    @classmethod
    def _real(cls, v: Any) -> Any:
        return _number(v)

    @field_validator("per_token", mode="before")
    @classmethod
    def _flag(cls, v: Any) -> Any:
        return _boolean(v)

    @field_validator("per_token")
    @classmethod
    def _place_only(cls, v: bool, info: ValidationInfo) -> bool:
        if v and info.data.get("transition") is not None:
            raise ValueError("applies to place rewards only")
        return v

    @model_validator(mode="after")
    def _one_target(self) -> "RewardSpec":
        if (self.place is None) == (self.transition is None):
            given = "both" if self.place is not None else "neither"
            raise ValueError(f"a reward names exactly one of 'place' or 'transition' (this one names {given})")
        return self


class NetBody(_Model):
    """Explicit places, transitions, arcs (the seed's 'manual design')."""

    places: list[PlaceSpec] = Field(default_factory=list)
    transitions: list[TransitionSpec] = Field(default_factory=list)
    arcs: list[ArcSpec] = Field(default_factory=list)


class NetFile(NetBody):
    """A hand-written net."""

    kind: Literal["net"] = "net"
    name: str | None = None
    description: str | None = None
    rewards: list[RewardSpec] = Field(default_factory=list)


# --- maps ---------------------------------------------------------------------------------

class NodeSpec(_Model):
    """A map node (a location). A bare string is a node with that name."""

    name: Name
    x: float | None = Field(None, description="Drawing position (optional).")
    y: float | None = None
    tags: list[str] = Field(default_factory=list, description="Labels templates can be applied by.")

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        return {"name": value} if isinstance(value, str) else value

    @field_validator("x", "y", mode="before")
    @classmethod
    def _real(cls, v: Any) -> Any:
        return v if v is None else _number(v)


class EdgeSpec(_Model):
    """A directed edge; ``two_way: true`` adds the reverse edge with the same duration."""

    source: Name = Field(alias="from")
    target: Name = Field(alias="to")
    duration: float | None = Field(None, gt=0, description="Mean travel time; the edge's timed "
                                                           "transition gets rate 1/duration.")
    two_way: bool = Field(False, description="Also the edge back, with the same duration.")

    @field_validator("duration", mode="before")
    @classmethod
    def _real(cls, v: Any) -> Any:
        return v if v is None else _number(v)

    @field_validator("two_way", mode="before")
    @classmethod
    def _flag(cls, v: Any) -> Any:
        return _boolean(v)

    @field_validator("target")
    @classmethod
    def _no_loop(cls, v: str, info: ValidationInfo) -> str:
        if v == info.data.get("source"):
            raise ValueError(f"an edge cannot go from '{v}' to itself (self-loops are not allowed)")
        return v


class MapFile(_Model):
    """A topological map: locations and the moves between them."""

    kind: Literal["map"] = "map"
    name: str | None = None
    description: str | None = None
    nodes: list[NodeSpec]
    edges: list[EdgeSpec] = Field(default_factory=list)


# --- missions -----------------------------------------------------------------------------

class TemplateSpec(NetBody):
    """An action template, instantiated once per node or edge (and per index value).

    Placeholders: ``<node>`` (or ``<1>``) in node templates; ``<from>``/``<to>`` (or
    ``<1>``/``<2>``) in edge templates; ``<set>`` for each set in ``over``, and
    ``<set+1>``/``<set-1>`` for the next/previous value (an element that refers past either
    end of its set is not instantiated).
    """

    per: Literal["node", "edge", "once"] = Field(
        "node", description="Instantiated per node, per edge, or once (global elements).")
    over: list[str] = Field(default_factory=list, description="Index sets to replicate over.")
    robot_class: str | None = Field(None, alias="class", min_length=1,
                                    description="Default robot class of this template's robot places.")
    description: str | None = None


class ApplySpec(_Model):
    """Which nodes or edges a template applies at."""

    template: Name
    nodes: Literal["all"] | list[Name] | None = None
    edges: Literal["all"] | list[Name | list[Name]] | None = Field(
        None, description="'all', or edges as 'A->B' strings or [A, B] pairs.")
    tags: list[str] | None = Field(None, description="Nodes carrying any of these tags.")

    @model_validator(mode="after")
    def _target(self) -> "ApplySpec":
        given = [x is not None for x in (self.nodes, self.edges, self.tags)]
        if sum(given) > 1:
            raise ValueError("an apply rule names one of nodes, edges or tags")
        return self


class ActionSpec(_Model):
    """Shorthand (the paper's NameTopoActions): a generic action start -> doing -> finished.

    At node N, action A makes: action transition ``A_N`` from the robot's location place to
    ``Doing<A>_N``, and a timed ``Finished<A>_N`` back to the location place.
    """

    name: Name
    nodes: Literal["all"] | list[Name] = "all"
    rate: float | None = Field(None, gt=0)
    mean: float | None = Field(None, gt=0, description="Mean duration (default 1).")
    robot_class: str | None = Field(None, alias="class", min_length=1)

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        if isinstance(value, str):
            return {"name": value}
        if isinstance(value, dict):
            _check_action_fields(value)
        return value

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        if "<" in v or ">" in v:
            raise ValueError(f"an action's name takes no placeholders (got {v!r}): the shorthand adds "
                             f"_<node> itself ({_ACTION_TAKES}; {_USE_TEMPLATE})")
        return v

    @field_validator("rate", "mean", mode="before")
    @classmethod
    def _real(cls, v: Any) -> Any:
        return v if v is None else _number(v)

    @field_validator("mean")
    @classmethod
    def _one_rate(cls, v: Any, info: ValidationInfo) -> Any:
        if v is not None and info.data.get("rate") is not None:
            raise ValueError("give rate or mean, not both")
        return v


# What the ``actions:`` shorthand cannot do, by the field a user reaches for (the error says
# which fields it takes and what to write instead). Shown as ``<field>: unknown field of an
# action (...)``, located at the field.
_ACTION_FIELDS = ("name", "nodes", "class", "mean", "rate")
_ACTION_TAKES = "an action takes name, nodes, class, mean or rate"
_USE_TEMPLATE = "use a template for actions over sets, with several places or with arcs of your own"
_ACTION_HINTS = {
    "over": "use a template for actions over sets: per: node, over: [set]",
    "in": "use a template for actions with arcs of your own",
    "out": "use a template for actions with arcs of your own",
    "inhibit": "use a template for actions with arcs of your own",
    "arcs": "use a template for actions with arcs of your own",
    "places": "use a template for actions with several places",
    "transitions": "use a template for actions with several transitions",
    "tags": "use a template for actions at tagged nodes (apply: {template: ..., tags: [...]})",
    "edges": "use a template for actions along edges (per: edge)",
    "per": "use a template for actions per edge or once",
    "kind": "it always makes an action and a timed transition; use a template for other kinds",
    "weight": "use a template for random transitions with weights",
    "priority": "use a template for actions with a priority",
    "servers": "its timed transition has infinite servers; use a template for actions with servers",
    "tokens": "robots go under robots:; use a template for actions with counters or tokens of their own",
    "reward": "give rewards under the mission's rewards:, e.g. {transition: \"Finished<name>_*\", value: 1}; "
              "use a template for anything else the shorthand does not make",
    "rewards": "give rewards under the mission's rewards:, e.g. {transition: \"Finished<name>_*\", value: 1}; "
               "use a template for anything else the shorthand does not make",
    "value": "give rewards under the mission's rewards:, e.g. {transition: \"Finished<name>_*\", value: 1}; "
             "use a template for anything else the shorthand does not make",
}


def _check_action_fields(value: dict) -> None:
    """An ``actions:`` entry's fields: the first one the shorthand does not take is an error
    that lists the fields it takes and says what to write instead (a template, mostly)."""
    unknown = [k for k in value if k not in _ACTION_FIELDS and k != "robot_class"]
    if not unknown:
        return
    field = unknown[0]
    hint = _ACTION_HINTS.get(field, _USE_TEMPLATE) if isinstance(field, str) else _USE_TEMPLATE
    name = value.get("name") if isinstance(value.get("name"), str) and value.get("name") else "<name>"
    hint = hint.replace("Finished<name>_*", f"Finished{name}_*")
    close = closest(field, _ACTION_FIELDS) if isinstance(field, str) and field not in _ACTION_HINTS else None
    lead = f"did you mean '{close}'? " if close is not None else ""
    more = [repr(k) for k in unknown[1:]]
    also = f"; also unknown here: {', '.join(more)}" if more else ""
    raise PydanticCustomError(
        "value_error", "unknown field of an action ({lead}{takes}; {hint}{also})",
        {"at": (field,), "lead": lead, "takes": _ACTION_TAKES, "hint": hint, "also": also})


class ClassSpec(_Model):
    """A robot class and the place that means 'a robot of this class is at node <node>'."""

    location: Name = Field("<node>", description="Place name pattern; may use <node> and set placeholders.")
    description: str | None = None


class RobotSpec(_Model):
    """Robots of one class starting at one node (``count`` of them)."""

    robot_class: str = Field("robot", alias="class", min_length=1)
    at: Name
    count: int = Field(1, ge=1)
    state: dict[str, str] = Field(default_factory=dict,
                                  description="Set values for the location pattern, e.g. {battery: High}.")

    @field_validator("count", mode="before")
    @classmethod
    def _whole(cls, v: Any) -> Any:
        return _integer(v)


class MissionFile(_Model):
    """A mission: templates applied over a map, the robots, rewards and extra elements."""

    kind: Literal["mission"] = "mission"
    name: str | None = None
    description: str | None = None
    map: str | None = Field(None, description="Default map file, relative to this file (--map overrides).")
    sets: dict[str, list[Name]] = Field(default_factory=dict, description="Index sets, e.g. battery: [High, Low].")
    classes: dict[str, ClassSpec] = Field(default_factory=dict)
    templates: dict[str, TemplateSpec] = Field(default_factory=dict)
    apply: list[ApplySpec] = Field(default_factory=list)
    actions: list[ActionSpec] = Field(default_factory=list)
    robots: list[RobotSpec] = Field(default_factory=list)
    rewards: list[RewardSpec] = Field(default_factory=list)
    net: NetBody = Field(default_factory=NetBody, description="Extra hand-written elements merged in.")

    @field_validator("sets")
    @classmethod
    def _sets(cls, v: dict[str, list[str]]) -> dict[str, list[str]]:
        # the "at" context locates the error inside the sets mapping (see gspnr_cli.io)
        for key, values in v.items():
            if key in ("node", "from", "to", "1", "2"):
                raise PydanticCustomError("set_error", "the name '{key}' is reserved for placeholders",
                                          {"at": (key,), "key": key})
            if not values:
                raise PydanticCustomError("set_error", "must not be empty", {"at": (key,)})
            seen: set[str] = set()
            for i, value in enumerate(values):
                if value in seen:
                    raise PydanticCustomError("set_error", "repeats the value '{value}'",
                                              {"at": (key, i), "value": value})
                seen.add(value)
        return v


FileModel = Union[NetFile, MapFile, MissionFile]
KINDS: dict[str, type[_Model]] = {"net": NetFile, "map": MapFile, "mission": MissionFile}


def infer_kind(data: Any) -> str | None:
    """The file kind: its ``kind`` key, else guessed from the keys it has."""
    if not isinstance(data, dict):
        return None
    if isinstance(data.get("kind"), str):
        return data["kind"]
    keys = set(data)
    if keys & {"activities", "timers"}:
        return "execution"
    if keys & {"templates", "apply", "robots", "actions", "map", "sets", "classes"}:
        return "mission"
    if "nodes" in keys:
        return "map"
    if keys & {"places", "transitions", "arcs"}:
        return "net"
    return None
