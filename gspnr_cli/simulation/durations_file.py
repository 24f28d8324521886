"""Reading a durations file (``kind: durations``, YAML or TOML) against a net.

::

    kind: durations
    durations:
      "Arrived*": {dist: deterministic}          # glob over timed transitions
      ChargeDone: {dist: uniform, spread: 0.5}   # U[mean (1 - spread), mean (1 + spread)]
      "Inspect*": {dist: lognormal, cv: 0.5}
      Move: {dist: gamma, shape: 4}
      Odd: {dist: empirical, values: [1.0, 2.5, 4.0]}

(the patterns may also stand at the top level, beside ``kind``). Every distribution except
``empirical`` keeps the transition's mean ``1/rate``; ``empirical`` samples the given values
uniformly, as given. ``exponential`` restores the default. The first entry (in file order)
matching a transition decides; every entry must match at least one timed transition.
Errors name ``file:line:col`` and the entry.
"""

from __future__ import annotations

import fnmatch
import math
import re
from typing import Any

from gspnr_cli.simulation.durations import DISTRIBUTIONS, Dist, Durations
from gspnr_cli.io.source import Source, load
from gspnr_cli.model.net import TIMED, Net
from gspnr_cli.model.names import closest

__all__ = ["load_durations", "durations_from_source"]

KIND = "durations"
_PARAMS = {"exponential": set(), "deterministic": set(), "uniform": {"spread"}, "lognormal": {"cv"},
           "gamma": {"shape"}, "empirical": {"values"}}


def load_durations(path: str, net: Net) -> Durations:
    return durations_from_source(load(path), net)


def _number(src: Source, loc: tuple, value: Any, what: str, lo: float, hi: float | None = None,
            closed_lo: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise src.error(loc, f"{what} must be a number, got {value!r}")
    ok = (value >= lo if closed_lo else value > lo) and (hi is None or value <= hi)
    if not ok:
        rng = f"{'>=' if closed_lo else '>'} {lo:g}" + (f" and <= {hi:g}" if hi is not None else "")
        raise src.error(loc, f"{what} must be {rng}, got {value!r}")
    return float(value)


def _close_to(keys: list[str], wanted: tuple[str, ...]) -> str | None:
    """The first of ``keys`` that looks like a misspelling of one of ``wanted``."""
    for k in keys:
        if k not in wanted and (closest(k, wanted) is not None or any(k.lower().startswith(w) for w in wanted)):
            return k
    return None


def _dist(src: Source, loc: tuple, pattern: str, spec: Any) -> Dist:
    label = f"durations entry '{pattern}'"
    if isinstance(spec, str):
        spec = {"dist": spec}
    if not isinstance(spec, dict):
        raise src.error(loc, f"{label}: expected a table like {{dist: deterministic}}, got {spec!r}")
    name = spec.get("dist")
    if "dist" not in spec:
        keys = [k for k in spec if isinstance(k, str)]
        close = _close_to(keys, ("dist",)) if keys else None
        if close is not None:
            raise src.error(loc + (close,), f"{label}: unknown key '{close}' (did you mean 'dist'?)")
        if keys and keys[0] not in set().union(*_PARAMS.values()):
            raise src.error(loc + (keys[0],), f"{label}: unknown key '{keys[0]}' (an entry takes dist: "
                                              f"{', '.join(DISTRIBUTIONS)}, and its parameters)")
        raise src.error(loc, f"{label}: missing key 'dist' (one of {', '.join(DISTRIBUTIONS)})")
    if name not in DISTRIBUTIONS:
        raise src.error(loc + (("dist",) if "dist" in spec else ()),
                        f"{label}: dist must be one of {', '.join(DISTRIBUTIONS)}, got {name!r}")
    extra = set(spec) - {"dist"} - _PARAMS[name]
    if extra:
        k = sorted(extra, key=str)[0]
        allowed = ", ".join(sorted(_PARAMS[name])) or "no parameters"
        raise src.error(loc + (k,), f"{label}: unknown parameter '{k}' for {name} (takes {allowed})")
    missing = _PARAMS[name] - set(spec)
    if missing:
        raise src.error(loc, f"{label}: {name} needs '{sorted(missing)[0]}'")
    if name == "uniform":
        return Dist("uniform", spread=_number(src, loc + ("spread",), spec["spread"], f"{label}: spread", 0, 1,
                                              closed_lo=True))
    if name == "lognormal":
        return Dist("lognormal", cv=_number(src, loc + ("cv",), spec["cv"], f"{label}: cv", 0))
    if name == "gamma":
        return Dist("gamma", shape=_number(src, loc + ("shape",), spec["shape"], f"{label}: shape", 0))
    if name == "empirical":
        vals = spec["values"]
        if not isinstance(vals, list) or not vals:
            raise src.error(loc + ("values",), f"{label}: values must be a non-empty list of durations")
        out = tuple(_number(src, loc + ("values", i), v, f"{label}: values[{i}]", 0, closed_lo=True)
                    for i, v in enumerate(vals))
        return Dist("empirical", values=out)
    return Dist(name)


def durations_from_source(src: Source, net: Net) -> Durations:
    data = src.data
    if not isinstance(data, dict):
        raise src.error((), "a durations file is a table: kind: durations, durations: {TRANSITION: {dist: ...}}")
    kind = data.get("kind")
    if kind != KIND:
        raise src.error(("kind",) if "kind" in data else (), f"expected kind: {KIND}, got {kind!r}")
    if "durations" in data:
        extra = [k for k in data if k not in ("kind", "durations", "name")]
        if extra:
            raise src.error((extra[0],), f"unknown key '{extra[0]}' (patterns go under 'durations:')")
        entries, base = data["durations"], ("durations",)
        if not isinstance(entries, dict):
            raise src.error(base, "durations: expected a table of transition name or glob -> {dist: ...}")
    else:
        entries, base = {k: v for k, v in data.items() if k not in ("kind", "name")}, ()
        close = _close_to([k for k in entries if isinstance(k, str)], ("durations",))
        if close is not None and not any(n == close for n in net.transitions):
            raise src.error((close,), f"unknown key '{close}' (did you mean 'durations'?)")
    timed = [i for i, k in enumerate(net.kind.tolist()) if k == TIMED]
    names = net.transitions
    dists: dict[int, Dist] = {}
    where: dict[int, str] = {}
    for pattern, spec in entries.items():
        loc = base + (pattern,)
        pattern = str(pattern)
        d = _dist(src, loc, pattern, spec)
        rx = re.compile(fnmatch.translate(pattern))
        hits = [i for i in range(len(names)) if rx.match(names[i])]
        if not hits:
            raise src.error(loc, f"durations entry '{pattern}': no transition of the net matches")
        hits_t = [i for i in hits if i in set(timed)]
        if not hits_t:
            raise src.error(loc, f"durations entry '{pattern}': matches only immediate transitions "
                                 f"({names[hits[0]]}); durations apply to timed transitions")
        line, _ = src.where(loc)
        for i in hits_t:
            if i not in dists:
                dists[i] = d
                where[i] = f"{src.name}:{line}" if line else src.name
    return Durations(dists=dists, source=src.name, where=where)
