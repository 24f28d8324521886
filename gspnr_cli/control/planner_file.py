"""Reading planner files (``kind: planner``, YAML or TOML) against a net.

Format and semantics: ``docs/planner.md`` and :mod:`gspnr_cli.control.planner`. Every problem is
one located line (``lookahead.yaml:3:7: base: ...``), as for rules files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.io.source import Source, load
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net import TIMED, Net

__all__ = ["PlannerFile", "PlannerSpec", "load_planner", "planner_from_source", "is_planner_file", "SETTINGS",
           "check_setting"]

KIND = "planner"


class PlannerFile(BaseModel):
    """An online planner: rollouts of a base policy from each choice, the best one taken."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["planner"] = Field(description="Always 'planner'.")
    name: Optional[Annotated[str, Field(min_length=1)]] = Field(
        None, description="The policy's label (default: the file name without suffix).")
    base: Annotated[str, Field(min_length=1)] = Field(
        description="The base policy the rollouts follow: random, first, or a rules file "
                    "(a path relative to this file).")
    budget_ms: Annotated[float, Field(gt=0)] = Field(
        description="Wall time per decision (milliseconds): a hard cap; decisions cut by it are counted.")
    seed: Annotated[int, Field(ge=0)] = Field(description="Seed of the rollouts' random numbers.")
    method: Literal["rollout"] = Field("rollout", description="rollout: lookahead over the base policy (see depth).")
    depth: Annotated[int, Field(ge=1, le=3)] = Field(
        1, description="1: the rollouts follow the base policy (one-step lookahead); d > 1: their first inner_steps "
                       "decisions are the depth-(d-1) planner's, then the base's (nested rollout).")
    inner_rollouts: Annotated[int, Field(ge=1, le=100_000)] = Field(
        8, description="Rollouts per candidate choice of the inner planners (depth > 1).")
    inner_steps: Annotated[int, Field(ge=1, le=1_000)] = Field(
        8, description="Decisions of each rollout taken by the inner planner before the base takes over (depth > 1).")
    rollouts: Annotated[int, Field(ge=1, le=100_000)] = Field(
        16, description="Rollouts per candidate choice (the fixed work of a decision).")
    batch: Annotated[int, Field(ge=1)] = Field(
        4, description="Rollouts per candidate in one round (the budget is checked between rounds).")
    horizon: Optional[Annotated[float, Field(gt=0)]] = Field(
        None, description="Model time each rollout covers; its reward over that time is the choice's score "
                          "(default: 3 mean delays of the net's median timed transition).")
    margin_se: Annotated[float, Field(ge=0)] = Field(
        1.0, description="A choice replaces the base policy's only when its mean rollout reward beats the "
                         "base's by this many standard errors (0: always the best score).")
    allow_wait: bool = Field(False, description="Offer the wait action (as --allow-wait).")


class PlannerSpec:
    """A validated planner file: its settings and the base policy (a RuleSet for a rules file)."""

    def __init__(self, model: PlannerFile, name: str, source: str, base_kind: str, base_rules, net_id: str):
        self.model, self.name, self.source = model, name, source
        self.base_kind, self.base_rules, self.net_id = base_kind, base_rules, net_id
        self.budget_ms, self.seed, self.rollouts = float(model.budget_ms), int(model.seed), int(model.rollouts)
        self.batch, self.allow_wait = min(int(model.batch), int(model.rollouts)), bool(model.allow_wait)
        self.horizon = float(model.horizon) if model.horizon is not None else 10.0
        self.base = model.base
        self.margin_se = float(model.margin_se)
        self.depth, self.inner_rollouts, self.inner_steps = int(model.depth), int(model.inner_rollouts), \
            int(model.inner_steps)

    def describe(self) -> dict:
        return {"base": self.base, "budget_ms": self.budget_ms, "seed": self.seed, "method": self.model.method,
                "rollouts": self.rollouts, "batch": self.batch, "horizon": self.horizon, "margin_se": self.margin_se,
                "allow_wait": self.allow_wait, "depth": self.depth, "inner_rollouts": self.inner_rollouts,
                "inner_steps": self.inner_steps}


def is_planner_file(path: str) -> bool:
    """Whether the YAML/TOML file at ``path`` declares ``kind: planner`` (False when unreadable:
    the loader that follows reports the problem)."""
    try:
        data = load(path).data
    except GspnrError:
        return False
    return isinstance(data, dict) and data.get("kind") == KIND


def load_planner(path: str, net: Net, settings: Mapping[str, Any] | None = None) -> PlannerSpec:
    """Parse a planner file and check it (and its base rules file) against ``net``.

    ``settings`` replace the file's values of those keys (``gspnr sweep``'s ``planner.KEY``
    parameters: a study tuning one planner file); each must pass :func:`check_setting`."""
    return planner_from_source(load(path), net, settings)


def planner_from_source(source: Source, net: Net, settings: Mapping[str, Any] | None = None) -> PlannerSpec:
    data = source.data
    if not isinstance(data, dict) or data.get("kind") != KIND:
        raise source.error(("kind",) if isinstance(data, dict) and "kind" in data else (),
                           f"not a planner file: expected 'kind: {KIND}'")
    if settings:
        data = {**data, **settings}
    try:
        model = PlannerFile.model_validate(data)
    except ValidationError as exc:
        raise _errors(exc, source) from None
    base_kind, rules = model.base, None
    if model.base not in ("random", "first"):
        if Path(model.base).suffix.lower() not in (".yaml", ".yml", ".toml"):
            raise source.error(("base",), f"base: expected random, first or a rules file (got {model.base!r})")
        path = Path(model.base)
        if not path.is_absolute() and source.name not in ("<stdin>", ""):
            path = Path(source.name).parent / path
        from gspnr_cli.control.rules_file import load_rules

        if not path.exists():
            raise source.error(("base",), f"base: rules file {str(path)!r} not found")
        rules = load_rules(str(path), net)
        base_kind = "rules"
    name = model.name or (Path(source.name).stem if source.name != "<stdin>" else "planner")
    spec = PlannerSpec(model, name, source.name, base_kind, rules, net.net_id)
    if model.horizon is None:
        spec.horizon = default_horizon(net)
    return spec


# the keys a study may vary (``planner.KEY``): every setting but the file's kind and label
SETTINGS = tuple(k for k in PlannerFile.model_fields if k not in ("kind", "name"))


def check_setting(key: str, value: Any) -> str | None:
    """Why ``value`` cannot be a planner file's ``key`` (one line, as the file's own check
    words it), or None when it can."""
    from pydantic import TypeAdapter

    from gspnr_cli.io import say

    if key not in SETTINGS:
        return f"no planner setting '{key}'{did_you_mean(key, SETTINGS)} (settings: {', '.join(SETTINGS)})"
    field = PlannerFile.model_fields[key]
    try:
        TypeAdapter(Annotated[(field.annotation, *field.metadata)] if field.metadata else field.annotation,
                    config=ConfigDict(strict=False)).validate_python(value)
    except ValidationError as exc:
        return say(exc.errors()[0])
    return None


def default_horizon(net: Net) -> float:
    """3 mean delays of the net's median timed transition (1/rate), 10 without timed ones."""
    import numpy as np

    rates = np.asarray(net.rate)[np.asarray(net.kind) == TIMED]
    return float(3.0 / np.median(rates)) if len(rates) else 10.0


def _errors(exc: ValidationError, source: Source) -> GspnrErrors:
    from gspnr_cli.io import say

    out = []
    fields = list(PlannerFile.model_fields)
    for e in exc.errors():
        loc = tuple(p for p in e["loc"] if isinstance(p, (int, str)))
        if e["type"] == "extra_forbidden":
            name = str(loc[-1])
            out.append(source.error(loc, f"unknown field '{name}'" + did_you_mean(name, fields)))
        elif e["type"] == "missing":
            out.append(source.error((), f"missing field '{loc[-1]}'"))
        else:
            out.append(source.error(loc, f"{'.'.join(str(p) for p in loc)}: {say(e)}"))
    return GspnrErrors(out[:20])
