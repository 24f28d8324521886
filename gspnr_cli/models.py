"""File models: the schema of hand-written nets, topological maps and mission models.

YAML and TOML files share these pydantic models; ``gspnr schema`` exports them as JSON
Schemas (``schemas/``) for editors. The models only check the *shape* of one file; names that
refer across files (templates, nodes, places) are checked by :mod:`gspnr_cli.compose`.
Semantics of every field: ``docs/semantics.md``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Name = Annotated[str, Field(min_length=1, description="An element name (may hold <placeholders> in templates).")]
Weight = Annotated[int, Field(ge=1, description="Arc multiplicity, an integer >= 1.")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=True)


def _arc_map(value: Any) -> Any:
    """Arcs on a transition: ``{place: weight}``, or a list of place names (weight 1 each)."""
    if isinstance(value, str):
        return {value: 1}
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        out: dict[str, int] = {}
        for v in value:
            out[v] = out.get(v, 0) + 1
        return out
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

    @field_validator("servers")
    @classmethod
    def _servers(cls, v: Any) -> Any:
        if isinstance(v, int) and v < 1:
            raise ValueError("servers must be >= 1 or 'infinite'")
        return v

    @model_validator(mode="after")
    def _by_kind(self) -> "TransitionSpec":
        if self.kind == "timed":
            # a missing rate is reported by compose: an edge template's comes from the edge duration
            if self.rate is not None and self.mean is not None:
                raise ValueError(f"timed transition '{self.name}': give rate or mean, not both")
            for v in (self.rate, self.mean):
                if v is not None and not math.isfinite(v):
                    raise ValueError(f"timed transition '{self.name}': rate must be finite")
            if self.weight is not None:
                raise ValueError(f"timed transition '{self.name}' takes a rate, not a weight")
            if self.priority is not None:
                raise ValueError(f"timed transition '{self.name}' has no priority (only immediate ones do)")
        else:
            if self.rate is not None or self.mean is not None:
                raise ValueError(f"{self.kind} transition '{self.name}' is immediate: it takes no rate")
            if self.servers != "infinite":
                raise ValueError(f"{self.kind} transition '{self.name}' is immediate: it takes no servers")
            if self.kind == "action" and self.weight is not None:
                raise ValueError(f"action transition '{self.name}' is chosen by the policy: it takes no weight")
            if self.weight is not None and not math.isfinite(self.weight):
                raise ValueError(f"random transition '{self.name}': weight must be finite")
        return self

    def effective_rate(self) -> float | None:
        if self.kind != "timed":
            return None
        return self.rate if self.rate is not None else 1.0 / self.mean  # type: ignore[operator]


class ArcSpec(_Model):
    """An arc listed on its own (the paper's add_arcs): place -> transition or back."""

    source: Name = Field(alias="from", description="A place (input/inhibitor arc) or a transition (output arc).")
    target: Name = Field(alias="to", description="A transition (input/inhibitor arc) or a place (output arc).")
    weight: Weight = 1
    inhibitor: bool = Field(False, description="An inhibitor arc from a place to a transition.")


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

    @model_validator(mode="after")
    def _one_target(self) -> "RewardSpec":
        if (self.place is None) == (self.transition is None):
            raise ValueError("a reward names exactly one of 'place' or 'transition'")
        if self.transition is not None and self.per_token:
            raise ValueError("per_token applies to place rewards only")
        if not math.isfinite(self.value):
            raise ValueError("reward value must be finite")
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


class EdgeSpec(_Model):
    """A directed edge; ``two_way: true`` adds the reverse edge with the same duration."""

    source: Name = Field(alias="from")
    target: Name = Field(alias="to")
    duration: float | None = Field(None, gt=0, description="Mean travel time; the edge's timed "
                                                           "transition gets rate 1/duration.")
    two_way: bool = Field(False, description="Also the edge back, with the same duration.")

    @model_validator(mode="after")
    def _no_loop(self) -> "EdgeSpec":
        if self.source == self.target:
            raise ValueError(f"edge {self.source}->{self.target} is a self-loop")
        if self.duration is not None and not math.isfinite(self.duration):
            raise ValueError("duration must be finite")
        return self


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
        return {"name": value} if isinstance(value, str) else value

    @model_validator(mode="after")
    def _one_rate(self) -> "ActionSpec":
        if self.rate is not None and self.mean is not None:
            raise ValueError(f"action '{self.name}': give rate or mean, not both")
        return self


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
        for key, values in v.items():
            if not values:
                raise ValueError(f"set '{key}' is empty")
            if len(set(values)) != len(values):
                raise ValueError(f"set '{key}' repeats a value")
            if key in ("node", "from", "to", "1", "2"):
                raise ValueError(f"set name '{key}' is reserved for placeholders")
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
    if keys & {"templates", "apply", "robots", "actions", "map", "sets", "classes"}:
        return "mission"
    if "nodes" in keys:
        return "map"
    if keys & {"places", "transitions", "arcs"}:
        return "net"
    return None
