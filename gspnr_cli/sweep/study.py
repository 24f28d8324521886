"""The study model of ``gspnr sweep``: parameters, their values, the cells of the grid, and
how one cell's parameter values change the parsed base files (docs/sweep.md).

Plain data and pure functions: no files, no terminal (reading and checking the study file is
:mod:`gspnr_cli.sweep.study_file`; :func:`load_study` turns what it read into a :class:`Study`).
"""

from __future__ import annotations

import copy
import fnmatch
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from typing import Any

from gspnr_cli.sweep.study_file import KEY_FORMS, METRICS, SOLVED, parse_key, read_study

FORMAT = "gspnr-sweep/1"
SOLVER_KEYS = ("objective", "gamma", "allow_wait")
__all__ = ["FORMAT", "KEY_FORMS", "METRICS", "SOLVED", "Param", "Study", "load_study", "parse_key",
           "apply_to_base", "apply_to_map", "canonical", "cell_do", "cell_id", "cell_seed", "glob_indices",
           "matching_edge", "matching_rewards", "matching_robots"]

@dataclass(frozen=True)
class Param:
    key: str  # as written in the study file
    kind: str
    target: Any
    values: tuple
    loc: tuple  # where the key is in the study file


@dataclass
class Study:
    name: str
    path: str  # the study file
    base: str  # path of the base file (resolved against the study file)
    map: str | None
    seed: int
    product: list[Param]
    zip: list[Param]
    do: dict[str, Any]  # normalized: solve/evaluate/simulate/metrics/track
    source: Any = None  # the study file's Source (for located errors)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def params(self) -> list[Param]:
        return self.product + self.zip

    def cells(self) -> list[dict[str, Any]]:
        """Parameter values of every cell, in grid order: the product parameters in file order
        (the first varies slowest), the zip cases innermost."""
        axes = [list(p.values) for p in self.product]
        cases = list(zip(*[p.values for p in self.zip])) if self.zip else [()]
        out = []
        for combo in itertools.product(*axes):
            for case in cases:
                values = dict(zip([p.key for p in self.product], combo))
                values.update(zip([p.key for p in self.zip], case))
                out.append(values)
        return out


def load_study(path: str) -> Study:
    """The study of a study file (its shape checked, every problem located: :mod:`gspnr_cli.sweep.study_file`)."""
    raw = read_study(path)
    params = {mode: [Param(*p) for p in raw.pop(mode)] for mode in ("product", "zip")}
    return Study(**raw, **params)


def canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def cell_seed(study_seed: int, values: dict[str, Any]) -> int:
    """The simulation seed of a cell: from the study seed and the cell's parameter values only
    (not its position or the scheduling), in [0, 2**31)."""
    h = hashlib.sha256(f"{int(study_seed)}|{canonical(values)}".encode()).digest()
    return int.from_bytes(h[:4], "big") & 0x7FFFFFFF


def cell_id(net_id: str, settings: dict[str, Any]) -> str:
    """A cell's id: a hash of its composed net's net_id and its settings (16 hex digits)."""
    return hashlib.sha256(canonical({"net_id": net_id, "settings": settings}).encode()).hexdigest()[:16]


def cell_do(do: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """The study's ``do`` with the cell's solver settings applied."""
    out = copy.deepcopy(do)
    for key in SOLVER_KEYS:
        if key in values:
            if out.get("solve") is not None:
                out["solve"][key] = values[key]
            if key in ("objective", "gamma") and out.get("evaluate") is not None:
                out["evaluate"][key] = values[key]
            if key == "allow_wait":
                for stage in ("evaluate", "simulate"):
                    if out.get(stage) is not None:
                        out[stage]["allow_wait"] = values[key]
    return out


# --- applying parameters to the parsed base data ----------------------------------------------

def matching_robots(data: dict, target: str) -> list[int]:
    """Indices of the mission's robot entries a ``robots.NODE`` / ``robots.CLASS@NODE`` names."""
    cls, _, node = target.rpartition("@")
    out = []
    for i, r in enumerate(data.get("robots") or []):
        if isinstance(r, dict) and r.get("at") == node and (not cls or r.get("class", "robot") == cls):
            out.append(i)
    return out


def matching_edge(data: dict, a: str, b: str) -> int | None:
    """Index of the map edge entry that makes the move a -> b (directly or as a two-way edge)."""
    for i, e in enumerate(data.get("edges") or []):
        if not isinstance(e, dict):
            continue
        if (e.get("from"), e.get("to")) == (a, b):
            return i
    for i, e in enumerate(data.get("edges") or []):
        if isinstance(e, dict) and e.get("two_way") and (e.get("from"), e.get("to")) == (b, a):
            return i
    return None


def matching_rewards(data: dict, pattern: str) -> list[int]:
    """Indices of the reward entries whose target (place or transition) is written ``pattern``."""
    return [i for i, r in enumerate(data.get("rewards") or [])
            if isinstance(r, dict) and pattern in (r.get("place"), r.get("transition"))]


def apply_to_base(data: dict, params: dict[str, Param], values: dict[str, Any]) -> dict:
    """A copy of the parsed mission (or net file) data with the cell's robot and reward values."""
    data = copy.deepcopy(data)
    for key, value in values.items():
        p = params[key]
        if p.kind == "robots":
            data["robots"][p.target]["count"] = value
        elif p.kind == "robots_at":
            for i in matching_robots(data, p.target):
                data["robots"][i]["count"] = value
        elif p.kind == "reward":
            for i in matching_rewards(data, p.target):
                data["rewards"][i]["value"] = value
    return data


def apply_to_map(data: dict, params: dict[str, Param], values: dict[str, Any]) -> dict:
    """A copy of the parsed map data with the cell's edge durations (one edge's duration is set
    after scaling all of them; a two-way edge set one way is split into its two moves)."""
    data = copy.deepcopy(data)
    for key, value in values.items():
        if params[key].kind == "edges_scale":
            for e in data.get("edges") or []:
                if isinstance(e, dict) and isinstance(e.get("duration"), (int, float)):
                    e["duration"] = e["duration"] * value
    for key, value in values.items():
        p = params[key]
        if p.kind != "edge":
            continue
        a, b = p.target
        e = data["edges"][matching_edge(data, a, b)]
        if e.get("two_way"):
            e["two_way"] = False
            rev = dict(e, **{"from": e["to"], "to": e["from"]})
            data["edges"].append(rev)
            e = e if (e["from"], e["to"]) == (a, b) else rev
        e["duration"] = value
    return data


def glob_indices(pattern: str, names: tuple[str, ...]) -> list[int]:
    rx = re.compile(fnmatch.translate(pattern))
    return [i for i, n in enumerate(names) if rx.match(n)]
