"""Reading a ``kind: sweep`` study file (YAML or TOML): its shape checked and normalized, every
problem a located ``file:line:col: message`` error (docs/sweep.md). Plain data out:
:func:`gspnr_cli.sweep.study.load_study` makes the :class:`~gspnr_cli.sweep.study.Study`."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

from gspnr_cli.io.source import load
from gspnr_cli.model.located import Source
from gspnr_cli.model.names import did_you_mean
from gspnr_cli.errors import GspnrError
from gspnr_cli.planning.options import DEFAULT_GAMMA, METHODS, OBJECTIVES, SolveOptions, check_gamma

__all__ = ["METRICS", "SOLVED", "KEY_FORMS", "TOP", "STAGES", "SOLVE_KEYS", "EVALUATE_KEYS", "SIMULATE_KEYS",
           "ENGINES", "parse_key", "check_value", "read_study"]

METRICS = ("value", "reward_rate", "throughput")
SOLVED = "solved"  # the policy spec naming the cell's own solved policy

# parameter key -> (kind, target)
_KEYS = [
    (re.compile(r"robots\[(\d+)\]\.count"), "robots"),
    (re.compile(r"robots\.(.+)"), "robots_at"),
    (re.compile(r"edges\.scale"), "edges_scale"),
    (re.compile(r"edge\[(.+?)->(.+)\]\.duration"), "edge"),
    (re.compile(r"rate\[(.+)\]"), "rate"),
    (re.compile(r"mean\[(.+)\]"), "mean"),
    (re.compile(r"reward\[(.+)\]"), "reward"),
    (re.compile(r"(objective|gamma|allow_wait)"), "solver"),
    (re.compile(r"planner\.(.+)"), "planner"),
]
KEY_FORMS = ("robots[I].count", "robots.NODE", "robots.CLASS@NODE", "edges.scale", "edge[A->B].duration",
             "rate[GLOB]", "mean[GLOB]", "reward[PATTERN]", "objective", "gamma", "allow_wait", "planner.KEY")


def parse_key(key: str) -> tuple[str, Any] | None:
    """``(kind, target)`` of a parameter key, or None if it is no known form."""
    for rx, kind in _KEYS:
        m = rx.fullmatch(key)
        if m:
            if kind == "robots":
                return kind, int(m.group(1))
            if kind == "edge":
                return kind, (m.group(1).strip(), m.group(2).strip())
            if kind in ("edges_scale",):
                return kind, None
            return kind, m.group(1)
    return None

TOP = ("kind", "name", "description", "base", "map", "seed", "vary", "do")
STAGES = ("solve", "evaluate", "simulate", "metrics", "track")
_SOLVE = SolveOptions()  # the library's defaults, defined once
SOLVE_KEYS = {"objective": _SOLVE.objective, "gamma": _SOLVE.gamma, "epsilon": _SOLVE.epsilon, "method": _SOLVE.method,
              "minimize": not _SOLVE.maximize, "allow_wait": _SOLVE.allow_wait}
EVALUATE_KEYS = ("policies", "objective", "gamma", "allow_wait", "solver")
SIMULATE_KEYS = ("policies", "runs", "horizon", "allow_wait", "engine")
ENGINES = ("auto", "table", "net")


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _refused(check, v: Any) -> bool:
    """Whether the library's ``check`` (of :mod:`gspnr_cli.planning.options`) refuses ``v``."""
    try:
        check(v)
    except GspnrError:
        return True
    return False


def _check_mapping(src: Source, loc: tuple, value: Any, allowed: tuple, what: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise src.error(loc, f"{what}: must be a mapping")
    for k in value:
        if k not in allowed:
            raise src.error(loc + (k,), f"{what}: unknown field '{k}' (expected {', '.join(allowed)})")
    return value


def check_value(src: Source, loc: tuple, kind: str, key: str, v: Any) -> None:
    """Refuse a parameter value of the wrong type or range (located at the value)."""
    bad = None
    if kind in ("robots", "robots_at"):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            bad = "a robot count must be an integer >= 1"
    elif kind in ("edges_scale", "edge", "rate", "mean"):
        if not _num(v) or not v > 0:
            bad = "must be a number > 0"
    elif kind == "reward":
        if not _num(v):
            bad = "must be a number"
    elif key == "objective":
        if v not in OBJECTIVES:
            bad = f"must be {', '.join(OBJECTIVES)}"
    elif key == "gamma":
        if not _num(v) or _refused(check_gamma, v):
            bad = "must be a number in (0, 1)"
    elif key == "allow_wait" and not isinstance(v, bool):
        bad = "must be true or false"
    elif kind == "planner":
        from gspnr_cli.control.planner_file import check_setting

        bad = check_setting(key.split(".", 1)[1], v)
    if bad:
        raise src.error(loc, f"{key}: {bad} (got {v!r})")


def _params(src: Source, loc: tuple, value: Any, mode: str) -> list[tuple]:
    if not isinstance(value, dict) or not value:
        raise src.error(loc, f"vary.{mode}: must be a mapping of parameters to lists of values")
    out = []
    for key, values in value.items():
        at = loc + (key,)
        parsed = parse_key(str(key))
        if parsed is None:
            raise src.error(at, f"unknown parameter '{key}' (expected one of {', '.join(KEY_FORMS)})")
        if parsed[0] == "planner":
            from gspnr_cli.control.planner_file import SETTINGS

            if parsed[1] not in SETTINGS:
                raise src.error(at, f"unknown parameter '{key}': no planner setting '{parsed[1]}'"
                                    f"{did_you_mean(parsed[1], SETTINGS)} (settings: {', '.join(SETTINGS)})")
        if not isinstance(values, list) or not values:
            raise src.error(at, f"{key}: must be a non-empty list of values")
        for i, v in enumerate(values):
            check_value(src, at + (i,), parsed[0], str(key), v)
        if len({repr(v) for v in values}) != len(values):
            raise src.error(at, f"{key}: repeats a value")
        out.append((str(key), parsed[0], parsed[1], tuple(values), at))  # a Param's fields
    return out


def _policies(src: Source, loc: tuple, value: Any, directory: Path) -> list[str]:
    if value is None:
        return [SOLVED]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise src.error(loc, "policies: must be a list of policy specs (solved, random, first or a rules file)")
    out = []
    for i, v in enumerate(value):
        if v in (SOLVED, "random", "first"):
            out.append(v)
        elif Path(v).suffix.lower() in (".yaml", ".yml", ".toml"):
            p = os.path.normpath(str(directory / v))
            if not Path(p).is_file():
                raise src.error(loc + (i,), f"policies: rules file '{v}' not found (looked at {p})")
            out.append(p)
        else:
            raise src.error(loc + (i,), f"policies: unknown policy '{v}' (use solved, random, first or a "
                                        f"rules file .yaml/.yml/.toml)")
    return out


def _planner_paths(src: Source, params: list[tuple], directory: Path) -> list[tuple]:
    """``planner.base`` values naming rules files, resolved against the study file's folder
    (as its policies are; a missing file is a located error); ``random`` and ``first`` stay."""
    out = []
    for key, kind, target, values, at in params:
        if kind == "planner" and target == "base":
            values = tuple(v if v in ("random", "first") else os.path.normpath(str(directory / v)) for v in values)
            for i, v in enumerate(values):
                if v not in ("random", "first") and not Path(v).is_file():
                    raise src.error(at + (i,), f"{key}: rules file not found (looked at {v})")
        out.append((key, kind, target, values, at))
    return out


def _check_planner_params(src: Source, params: list[tuple], do: dict[str, Any]) -> None:
    """A ``planner.KEY`` parameter changes the planner files among the stages' policies: refuse
    one with no planner file to change (it would vary nothing)."""
    planner_params = [p for p in params if p[1] == "planner"]
    if not planner_params:
        return
    from gspnr_cli.control.specs import spec_kind

    specs = [s for stage in ("evaluate", "simulate") if do.get(stage) for s in do[stage]["policies"]
             if s not in (SOLVED, "random", "first")]
    if not any(spec_kind(s) == "planner" for s in specs):
        key, at = planner_params[0][0], planner_params[0][4]
        raise src.error(at, f"{key}: no planner file among the policies of do.evaluate or do.simulate to change")


def read_study(path: str) -> dict[str, Any]:
    """Read and check the study file's shape: the fields of a Study (the parameter targets are
    checked against the base model by :func:`gspnr_cli.sweep.cells.prepare`)."""
    src = load(path)
    data = src.data
    if not isinstance(data, dict) or data.get("kind") != "sweep":
        raise src.error(("kind",) if isinstance(data, dict) else (), "not a study file: expected 'kind: sweep'")
    _check_mapping(src, (), data, TOP, "study")
    directory = src.directory
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise src.error(("base",) if "base" in data else (), "base: give the mission, net or net.json file "
                                                            "to vary (relative to this file)")
    base_path = os.path.normpath(str(directory / base))
    if not Path(base_path).is_file():
        raise src.error(("base",), f"base file '{base}' not found (looked at {base_path})")
    map_path = None
    if data.get("map") is not None:
        if not isinstance(data["map"], str):
            raise src.error(("map",), "map: must be a file name")
        map_path = os.path.normpath(str(directory / data["map"]))
        if not Path(map_path).is_file():
            raise src.error(("map",), f"map file '{data['map']}' not found (looked at {map_path})")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise src.error(("seed",), f"seed: must be an integer >= 0 (got {seed!r})")
    vary = _check_mapping(src, ("vary",), data.get("vary"), ("product", "zip"), "vary")
    product = _params(src, ("vary", "product"), vary["product"], "product") if "product" in vary else []
    zipped = _params(src, ("vary", "zip"), vary["zip"], "zip") if "zip" in vary else []
    if zipped and len({len(p[3]) for p in zipped}) > 1:
        raise src.error(("vary", "zip"), "vary.zip: every parameter needs the same number of values (the cases)")
    keys = [p[0] for p in product + zipped]
    for p in product + zipped:
        if keys.count(p[0]) > 1:
            raise src.error(p[4], f"parameter '{p[0]}' is in both product and zip")
    product, zipped = _planner_paths(src, product, directory), _planner_paths(src, zipped, directory)
    do_raw = _check_mapping(src, ("do",), data.get("do"), STAGES, "do")
    if not any(do_raw.get(s) is not None for s in ("solve", "evaluate", "simulate")):
        raise src.error(("do",) if "do" in data else (), "do: name at least one of solve, evaluate, simulate")
    do: dict[str, Any] = {"solve": None, "evaluate": None, "simulate": None}
    if "solve" in do_raw:
        raw = _check_mapping(src, ("do", "solve"), do_raw["solve"], tuple(SOLVE_KEYS), "do.solve")
        do["solve"] = {**SOLVE_KEYS, **raw}
        for k in ("objective", "gamma", "allow_wait"):
            check_value(src, ("do", "solve", k), "solver", k, do["solve"][k])
        if not _num(do["solve"]["epsilon"]) or not do["solve"]["epsilon"] > 0:
            raise src.error(("do", "solve", "epsilon"), "epsilon: must be a number > 0")
        if do["solve"]["method"] not in METHODS:
            raise src.error(("do", "solve", "method"), f"method: must be {' or '.join(METHODS)}")
        if not isinstance(do["solve"]["minimize"], bool):
            raise src.error(("do", "solve", "minimize"), "minimize: must be true or false")
    solve = do["solve"] or {}
    for stage, allowed in (("evaluate", EVALUATE_KEYS), ("simulate", SIMULATE_KEYS)):
        if stage not in do_raw:
            continue
        raw = dict(_check_mapping(src, ("do", stage), do_raw[stage], allowed, f"do.{stage}"))
        raw["policies"] = _policies(src, ("do", stage, "policies"), raw.get("policies"), directory)
        if SOLVED in raw["policies"] and do["solve"] is None:
            raise src.error(("do", stage, "policies"), f"policies: '{SOLVED}' needs a 'solve' stage in do")
        raw.setdefault("allow_wait", solve.get("allow_wait", False))
        check_value(src, ("do", stage, "allow_wait"), "solver", "allow_wait", raw["allow_wait"])
        if stage == "evaluate":
            raw.setdefault("objective", solve.get("objective", "average"))
            raw.setdefault("gamma", solve.get("gamma", DEFAULT_GAMMA))
            raw.setdefault("solver", "auto")
            for k in ("objective", "gamma"):
                check_value(src, ("do", stage, k), "solver", k, raw[k])
        else:
            runs, horizon = raw.setdefault("runs", 100), raw.get("horizon")
            if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
                raise src.error(("do", stage, "runs"), f"runs: must be an integer >= 1 (got {runs!r})")
            if not _num(horizon) or not horizon > 0:
                raise src.error(("do", stage, "horizon") if "horizon" in raw else ("do", stage),
                                "horizon: give the model time of each run, a number > 0")
            if raw.get("engine", "auto") not in ENGINES:  # absent: auto (a cell's id stays what it was)
                raise src.error(("do", stage, "engine"), f"engine: must be one of {', '.join(ENGINES)} "
                                                         f"(got {raw['engine']!r})")
            if raw.get("engine") == "net" and SOLVED in raw["policies"]:
                raise src.error(("do", stage, "policies"), f"policies: '{SOLVED}' needs the state space "
                                                           f"(engine: net runs random, first, rules and planner files)")
        do[stage] = raw
    _check_planner_params(src, product + zipped, do)
    metrics = do_raw.get("metrics", list(METRICS))
    if isinstance(metrics, str):
        metrics = [metrics]
    if not isinstance(metrics, list) or not metrics or any(m not in METRICS for m in metrics):
        raise src.error(("do", "metrics"), f"metrics: must be a list of {', '.join(METRICS)}")
    do["metrics"] = [m for m in METRICS if m in metrics]
    track = do_raw.get("track")
    if isinstance(track, str):
        track = [track]
    if track is not None and (not isinstance(track, list) or not all(isinstance(t, str) and t for t in track)):
        raise src.error(("do", "track"), "track: must be a list of transition names or globs")
    do["track"] = track
    name = data.get("name") if isinstance(data.get("name"), str) else Path(path).stem
    return {"name": name, "path": path, "base": base_path, "map": map_path, "seed": seed, "product": product,
            "zip": zipped, "do": do, "source": src}
