"""Reading handcrafted rule files (``kind: policy-rules``, YAML or TOML) against a net.

Format and semantics: ``docs/rules.md`` and :mod:`gspnr_cli.control.rules`. Every problem is one located
line: ``greedy.yaml:7:11: rule 2: when: unknown place 'P1_Inspectorhigh' (did you mean ...)``.
"""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, WithJsonSchema

from gspnr_cli.errors import GspnrError, GspnrErrors
from gspnr_cli.io.source import Source, load
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.model.net import ACTION, KIND_NAMES, Net
from gspnr_cli.model.predicates import PredicateError, parse_predicate
from gspnr_cli.control.rules import FALLBACKS, SPECIAL, Rule, RuleSet, pattern_transitions

__all__ = ["load_rules", "rules_from_source", "RulesFile"]

KIND = "policy-rules"


def _patterns(value: Any) -> Any:
    return [value] if isinstance(value, str) else value


_PATTERN = {"type": "string", "minLength": 1}
_PREFER_SCHEMA = {"anyOf": [_PATTERN, {"type": "array", "items": _PATTERN, "minItems": 1}]}


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RuleEntry(_Model):
    """One rule: where ``when`` holds, take a choice matching the first pattern that matches any."""

    when: Optional[Annotated[str, Field(min_length=1)]] = Field(
        None, description="A marking predicate (docs/rules.md); omitted: the rule always applies.")
    prefer: Annotated[list[Annotated[str, Field(min_length=1)]], Field(min_length=1),
                      BeforeValidator(_patterns), WithJsonSchema(_PREFER_SCHEMA)] = Field(
        description="Glob patterns over action transition names in order of preference, or the "
                    "special @wait, @switch (the random switch), @any.")


class RulesFile(_Model):
    """A handcrafted policy: ordered rules, the first that applies in a state decides."""

    kind: Literal["policy-rules"] = Field(KIND, description="Always 'policy-rules'.")
    name: Optional[Annotated[str, Field(min_length=1)]] = Field(
        None, description="The controller's name (default: the file name without suffix).")
    fallback: Literal["random", "first", "error"] = Field(
        "random", description="States no rule decides: random (uniform), first (first choice), "
                              "error (simulate/evaluate fail on reaching one).")
    rules: Annotated[list[RuleEntry], Field(min_length=1)]


def load_rules(path: str, net: Net) -> RuleSet:
    """Parse a rules file and check it against ``net`` ('-': stdin)."""
    return rules_from_source(load(path), net)


def rules_from_source(source: Source, net: Net) -> RuleSet:
    """Validate a parsed rules document against ``net``."""
    data = source.data
    if not isinstance(data, dict) or not data:
        raise source.error((), f"not a rules file: expected a mapping with 'kind: {KIND}' and 'rules:'")
    if "kind" in data and data["kind"] != KIND:
        raise source.error(("kind",), f"kind: expected '{KIND}' for a rules file (got {data['kind']!r})")
    try:
        model = RulesFile.model_validate(data)
    except ValidationError as exc:
        raise _validation_errors(exc, source) from None
    rules = tuple(_rule(source, net, i, r) for i, r in enumerate(model.rules))
    name = model.name or (Path(source.name).stem if source.name != "<stdin>" else "rules")
    assert model.fallback in FALLBACKS
    return RuleSet(name=name, fallback=model.fallback, rules=rules, source=source.name, net_id=net.net_id)


_FIELDS = {(): list(RulesFile.model_fields), ("rules",): list(RuleEntry.model_fields)}


def _validation_errors(exc: ValidationError, source: Source) -> GspnrErrors:
    """One located line per problem: ``rule 2: prefer: must be a list``."""
    from gspnr_cli.io import say

    out = []
    for e in exc.errors():
        loc = tuple(p for p in e["loc"] if isinstance(p, int) or p in _ALL_FIELDS)
        label = f"rule {loc[1] + 1}: " if len(loc) >= 2 and loc[0] == "rules" and isinstance(loc[1], int) else ""
        fields = [p for p in loc if isinstance(p, str)]
        if e["type"] == "extra_forbidden":
            name = str(e["loc"][-1])
            allowed = _FIELDS.get(("rules",) if label else (), [])
            text = f"unknown field '{name}'" + did_you_mean(name, allowed)
            loc = loc + (name,)
        elif e["type"] == "missing":
            text = f"missing field '{fields[-1]}'"
            loc = loc[:-1]
        else:
            inner = fields[1:] if label else fields
            say = "must not be empty" if e["type"] == "too_short" else say(e)
            text = ".".join(inner) + ": " + say if inner else say
        out.append(source.error(loc, label + text))
    return GspnrErrors(out[:20])


_ALL_FIELDS = set(RulesFile.model_fields) | set(RuleEntry.model_fields)


def _rule(source: Source, net: Net, i: int, r: RuleEntry) -> Rule:
    label = f"rule {i + 1}"
    when = None
    if r.when is not None:
        try:
            when = parse_predicate(r.when, net.places, what="when")
        except PredicateError as e:
            raise _predicate_error(source, ("rules", i, "when"), label, e) from None
    for j, pattern in enumerate(r.prefer):
        _check_pattern(source, net, ("rules", i, "prefer", j), label, pattern)
    line, col = source.where(("rules", i))
    where = f"{source.name}:{line}:{col}" if line else source.name
    return Rule(when=when, prefer=tuple(r.prefer), where=where)


def _check_pattern(source: Source, net: Net, loc: tuple, label: str, pattern: str) -> None:
    if pattern.startswith("@"):
        if pattern not in SPECIAL:
            raise source.error(loc, f"{label}: prefer: unknown special choice '{pattern}' "
                                    f"(use {', '.join(SPECIAL)})")
        return
    if pattern_transitions(pattern, net):
        return
    rx = re.compile(fnmatch.translate(pattern))
    others = [t for t in net.transitions if rx.match(t)]
    if others:
        kinds = sorted({KIND_NAMES[int(net.kind[net.transition_index[t]])] for t in others})
        raise source.error(loc, f"{label}: prefer: '{pattern}' matches only {'/'.join(kinds)} transitions "
                                f"({others[0]}{', ...' if len(others) > 1 else ''}); only action "
                                f"transitions are choices")
    hint = " (the wait action is written @wait)" if pattern in ("wait", "random", "switch") else ""
    if not hint:
        actions = [t for j, t in enumerate(net.transitions) if int(net.kind[j]) == ACTION]
        hint = did_you_mean(pattern, actions)
    raise source.error(loc, f"{label}: prefer: '{pattern}' matches no transition of the net{hint}")


def _predicate_error(source: Source, loc: tuple, label: str, e: PredicateError) -> GspnrError:
    """Point at the spot inside the ``when`` text when it stands on the key's line as written."""
    line, col = source.where(loc)
    if line is not None and e.column is not None:
        lines = source.text.splitlines()
        text = lines[line - 1] if line - 1 < len(lines) else ""
        at = text.find(e.text, (col or 1) - 1)
        if at >= 0:
            return GspnrError(f"{label}: when: {e.problem}", source.name, line, at + e.column)
    where = f" at column {e.column} of '{e.text}'" if e.column is not None else f" ('{e.text}')"
    return GspnrError(f"{label}: when: {e.problem}{where}", source.name, line, col)

