"""One cell of a study: preparing it (the parameter changes applied, the net composed, the
id computed: in the driver, so unknown targets are refused before anything runs) and running
it (solve, evaluate, simulate: in any process, returning plain data and the artifacts' bytes;
nothing here touches files or the terminal, so a remote Dask worker can run it)."""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gspnr_cli.errors import GspnrError
from gspnr_cli.sweep.study import (
    FORMAT,
    SOLVED,
    Param,
    Study,
    apply_to_base,
    apply_to_map,
    canonical,
    cell_do,
    cell_id,
    cell_seed,
    glob_indices,
    matching_edge,
    matching_rewards,
    matching_robots,
)

__all__ = ["MISSION_ONLY", "DATA_KINDS", "MAP_KINDS", "NET_KINDS", "Cell", "labels", "columns", "one_line",
           "prepare", "run_cell", "planner_settings"]

MISSION_ONLY = ("robots", "robots_at", "edges_scale", "edge")
DATA_KINDS = ("robots", "robots_at", "reward")
MAP_KINDS = ("edges_scale", "edge")
NET_KINDS = ("rate", "mean")


@dataclass
class Cell:
    """A prepared cell: what a worker needs (picklable)."""

    index: int
    id: str
    values: dict[str, Any]
    seed: int
    do: dict[str, Any]
    net: Any  # the composed Net, or None when composing failed
    error: str | None  # why composing failed
    labels: dict[str, list[str]]  # stage -> policy labels (column names)


def _spec_name(spec: str) -> str:
    """A policy spec's label before de-duplication, as ``simulate`` and ``evaluate`` name it: a
    rules or planner file's ``name:``, else the file stem."""
    if spec in (SOLVED, "random", "first"):
        return spec
    from gspnr_cli.io.source import load as load_source

    try:
        data = load_source(spec).data
    except GspnrError:
        data = None  # reported when the cell loads it
    name = data.get("name") if isinstance(data, dict) else None
    return str(name) if isinstance(name, str) and name else Path(spec).stem


def labels(specs: list[str]) -> list[str]:
    """The policy labels of a stage (column names): the second ``a`` is ``a-2``."""
    out: list[str] = []
    for s in specs:
        base = _spec_name(s)
        label, n = base, 1
        while label in out:
            n += 1
            label = f"{base}-{n}"
        out.append(label)
    return out


def columns(study: Study) -> list[str]:
    """The metric columns of results.csv, from the study alone (the same whatever fails)."""
    out = []
    metrics = study.do["metrics"]
    if study.do.get("solve") is not None and "value" in metrics:
        out.append("solve.value")
    for stage in ("evaluate", "simulate"):
        if study.do.get(stage) is not None:
            for label in labels(study.do[stage]["policies"]):
                out += [f"{stage}.{label}.{m}" for m in metrics]
    return out


def one_line(e: BaseException) -> str:
    text = str(e) if isinstance(e, GspnrError) else f"{type(e).__name__}: {e}"
    return " ".join(text.split())[:2000] or type(e).__name__


# --- preparing --------------------------------------------------------------------------------

def _base(study: Study):
    from gspnr_cli.io import load_document
    from gspnr_cli.io.source import load

    doc = load_document(study.base)
    map_src = None
    if doc.kind == "mission":
        path = study.map
        if path is None and doc.model.map:
            import os
            path = os.path.normpath(str(doc.source.directory / doc.model.map))
        if path is not None:
            map_src = load(path)
    return doc, map_src


def _check_targets(study: Study, doc, map_src, net) -> None:
    """Every parameter names something of the base model (else a located error)."""
    err = study.source.error
    for p in study.params:
        if p.kind in MISSION_ONLY and doc.kind != "mission":
            raise err(p.loc, f"parameter '{p.key}': needs a mission base (the base is a {doc.kind} file)")
        if p.kind == "reward" and doc.kind not in ("mission", "net"):
            raise err(p.loc, f"parameter '{p.key}': reward values need a mission or net file base "
                             f"(the base is a {doc.kind} file)")
        data = doc.source.data
        if p.kind == "robots":
            n = len(data.get("robots") or [])
            if p.target >= n:
                raise err(p.loc, f"parameter '{p.key}': the mission has {n} robot entries (robots[0]..robots[{n - 1}])")
        elif p.kind == "robots_at" and not matching_robots(data, p.target):
            have = ", ".join(sorted({f"{r.get('class', 'robot')}@{r.get('at')}" for r in data.get("robots") or []
                                     if isinstance(r, dict)}))
            raise err(p.loc, f"parameter '{p.key}': no robot entry starts at '{p.target}' (the mission has {have})")
        elif p.kind in MAP_KINDS and map_src is None:
            raise err(p.loc, f"parameter '{p.key}': the mission has no map (give 'map:' in the study)")
        elif p.kind == "edge" and matching_edge(map_src.data, *p.target) is None:
            raise err(p.loc, f"parameter '{p.key}': the map has no edge {p.target[0]}->{p.target[1]}")
        elif p.kind == "reward" and not matching_rewards(data, p.target):
            have = ", ".join(str(r.get("place", r.get("transition"))) for r in data.get("rewards") or []
                             if isinstance(r, dict))
            raise err(p.loc, f"parameter '{p.key}': no reward entry targets '{p.target}' (entries: {have or 'none'})")
        elif p.kind in NET_KINDS:
            from gspnr_cli.model.net import TIMED
            hits = [i for i in glob_indices(p.target, net.transitions) if net.kind[i] == TIMED]
            if not hits:
                raise err(p.loc, f"parameter '{p.key}': '{p.target}' matches no timed transition of the net")
    for t in study.do.get("track") or []:
        if not glob_indices(t, net.transitions):
            raise err(("do", "track"), f"track: '{t}' matches no transition of the net")


def _with_rates(net, params: dict[str, Param], values: dict[str, Any]):
    from gspnr_cli.model.net import TIMED

    changes = [(params[k], v) for k, v in values.items() if params[k].kind in NET_KINDS]
    if not changes:
        return net
    rate = np.array(net.rate, dtype=np.float64)
    for p, v in changes:
        for i in glob_indices(p.target, net.transitions):
            if net.kind[i] == TIMED:
                rate[i] = float(v) if p.kind == "rate" else 1.0 / float(v)
    rate.setflags(write=False)  # a Net's arrays are read-only
    return dataclasses.replace(net, rate=rate)


def prepare(study: Study) -> list[Cell]:
    """Every cell of the study, composed, in grid order. Raises a located GspnrError for a
    parameter that names nothing of the base model (before anything is written)."""
    from gspnr_cli.io import document_from_source, net_from_documents
    from gspnr_cli.model.located import Source

    doc, map_src = _base(study)
    map_doc = document_from_source(map_src, expect="map") if map_src is not None else None
    base_net = net_from_documents(doc, map_doc)
    _check_targets(study, doc, map_src, base_net)
    params = {p.key: p for p in study.params}
    composed: dict[str, tuple[Any, str | None]] = {}
    out = []
    for index, values in enumerate(study.cells()):
        model_values = {k: v for k, v in values.items() if params[k].kind in DATA_KINDS + MAP_KINDS}
        key = canonical(model_values)
        if key not in composed:
            try:
                if model_values:
                    d = doc
                    if any(params[k].kind in DATA_KINDS for k in model_values):
                        src = dataclasses.replace(doc.source, data=apply_to_base(doc.source.data, params, values))
                        d = document_from_source(src)
                    m = map_doc
                    if any(params[k].kind in MAP_KINDS for k in model_values):
                        msrc: Source = dataclasses.replace(map_src, data=apply_to_map(map_src.data, params, values))
                        m = document_from_source(msrc, expect="map")
                    composed[key] = (net_from_documents(d, m), None)
                else:
                    composed[key] = (base_net, None)
            except GspnrError as e:
                composed[key] = (None, one_line(e))
        net, error = composed[key]
        if net is not None:
            try:
                net = _with_rates(net, params, values)
            except GspnrError as e:
                net, error = None, one_line(e)
        seed = cell_seed(study.seed, values)
        do = cell_do(study.do, values)
        settings = {"params": values, "seed": seed, "do": do}
        cid = cell_id(net.net_id if net is not None else "", settings)
        labs = {s: labels(do[s]["policies"]) for s in ("evaluate", "simulate") if do.get(s) is not None}
        out.append(Cell(index, cid, values, seed, do, net, error, labs))
    return out


# --- running ----------------------------------------------------------------------------------

def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (np.floating, np.integer)):
        return _finite(x.item())
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _tracked(net, track: list[str] | None) -> list[int]:
    if track:
        out: list[int] = []
        for t in track:
            out += [i for i in glob_indices(t, net.transitions) if i not in out]
        return sorted(out)
    return [int(i) for i in (net.transition_reward != 0).nonzero()[0]]


class _Subjects:
    """Controllers for policy specs on one net, sharing state spaces (and the solve's)."""

    def __init__(self, net, result):
        self.net, self.result, self.spaces = net, result, {}

    def space(self, allow_wait: bool):
        from gspnr_cli.planning.mdp import build_mdp
        from gspnr_cli.planning.reachability import explore

        r = self.result
        if r is not None and bool(r.policy.params.get("allow_wait", False)) == allow_wait:
            return r.states, r.mdp
        if allow_wait not in self.spaces:
            ss = explore(self.net, allow_wait=allow_wait)
            self.spaces[allow_wait] = (ss, build_mdp(ss))
        return self.spaces[allow_wait]

    def get(self, spec: str, label: str, allow_wait: bool, planner_settings: dict[str, Any] | None = None):
        from gspnr_cli.control.controllers import (
            Controller,
            first,
            from_policy,
            uniform,
        )
        from gspnr_cli.control.specs import load_controllers

        if spec == SOLVED:
            r = self.result
            return r.states, r.mdp, from_policy(r.policy, r.states, r.mdp, label)
        if spec in ("random", "first"):
            ss, mdp = self.space(allow_wait)
            return ss, mdp, (uniform if spec == "random" else first)(mdp, label)
        sub = load_controllers([spec], self.net, allow_wait=allow_wait, planner_settings=planner_settings)[0]
        return sub.states, sub.mdp, Controller(label, sub.controller.prob, sub.controller.missing)


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one prepared cell: ``{"summary": ..., "files": {name: bytes}}``; never raises for a
    problem of the cell (its one-line message is the summary's ``error``)."""
    from gspnr_cli.io.netjson import dumps

    t0 = time.perf_counter()
    summary: dict[str, Any] = {"format": FORMAT, "cell": cell.index, "id": cell.id, "params": cell.values,
                               "seed": cell.seed, "do": cell.do, "net_id": None, "status": "ok", "error": None,
                               "metrics": {}}
    files: dict[str, bytes] = {}
    if cell.net is None:
        summary.update(status="failed", error=cell.error)
        return {"summary": summary, "files": files}
    net = cell.net
    summary["net_id"] = net.net_id
    try:
        files["net.json"] = dumps(net).encode("utf-8")
        _stages(cell, net, summary, files)
    except Exception as e:  # noqa: BLE001 - a cell's failure is recorded, the sweep goes on
        summary.update(status="failed", error=one_line(e))
        if not isinstance(e, GspnrError):
            summary["traceback"] = traceback.format_exc(limit=8)
    summary["seconds"] = round(time.perf_counter() - t0, 6)
    return {"summary": _finite(summary), "files": files}


def _stages(cell: Cell, net, summary: dict[str, Any], files: dict[str, bytes]) -> None:
    from gspnr_cli.evaluation import evaluate
    from gspnr_cli.planning.policy_file import to_bytes
    from gspnr_cli.planning.planner import SolveOptions, solve
    from gspnr_cli.simulation import SimConfig

    do, metrics = cell.do, summary["metrics"]
    keep = do_metrics = do["metrics"]
    track = _tracked(net, do.get("track"))
    summary["tracked"] = [net.transitions[i] for i in track]
    result = None
    if do.get("solve") is not None:
        s = do["solve"]
        result = solve(net, SolveOptions(objective=s["objective"], gamma=s["gamma"], epsilon=s["epsilon"],
                                         maximize=not s["minimize"], method=s["method"], allow_wait=s["allow_wait"]))
        files["policy.npz"] = to_bytes(result.policy)
        summary["solve"] = result.summary
        if "value" in do_metrics:
            metrics["solve.value"] = float(result.summary["value"])
    subjects = _Subjects(net, result)
    tuning = planner_settings(cell.values)
    if do.get("evaluate") is not None:
        e = do["evaluate"]
        summary["evaluate"] = {}
        for spec, label in zip(e["policies"], cell.labels["evaluate"]):
            ss, mdp, ctl = subjects.get(spec, label, e["allow_wait"], tuning)
            ev = evaluate(ss, mdp, ctl, e["objective"], gamma=e["gamma"], solver=e.get("solver", "auto"))
            summary["evaluate"][label] = ev.to_dict()
            got = {"value": ev.value, "reward_rate": ev.reward_rate,
                   "throughput": float(ev.throughput[track].sum()) if ev.throughput is not None else None}
            for m in keep:
                metrics[f"evaluate.{label}.{m}"] = got[m]
    if do.get("simulate") is not None:
        sim = do["simulate"]
        summary["simulate"] = {}
        too_large = False  # engine auto: the state space is past --max-states (found once per cell)
        for spec, label in zip(sim["policies"], cell.labels["simulate"]):
            cfg = SimConfig(runs=int(sim["runs"]), horizon=float(sim["horizon"]), seed=cell.seed, grid=0,
                            track=tuple(track), label=label)
            s = None
            if _on_table(spec, sim.get("engine", "auto"), too_large):
                s = _simulate_table(subjects, spec, label, sim, cfg, tuning)
                too_large = s is None
            if s is None:
                s = _simulate_net(net, spec, label, sim, cfg, tuning)
            summary["simulate"][label] = s
            got = {"value": s["reward"]["total"]["mean"], "reward_rate": s["reward"]["per_time"]["mean"],
                   "throughput": s["tracked"]["per_time"]["mean"] if "tracked" in s else None}
            for m in keep:
                metrics[f"simulate.{label}.{m}"] = got[m]


def _on_table(spec: str, engine: str, too_large: bool = False) -> bool:
    """Whether a simulate stage's policy starts on the table engine (``engine: auto``: all but
    planner files, as ``gspnr simulate --engine auto``, unless the state space is ``too_large``)."""
    if spec == SOLVED or engine != "auto":
        return engine != "net" or spec == SOLVED
    if too_large or spec in ("random", "first"):
        return not too_large
    from gspnr_cli.control.specs import spec_kind

    return spec_kind(spec) != "planner"


def planner_settings(values: dict[str, Any]) -> dict[str, Any]:
    """A cell's ``planner.KEY`` parameters as planner-file settings (``{KEY: value}``)."""
    return {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("planner.")}


def _simulate_table(subjects: _Subjects, spec: str, label: str, sim: dict[str, Any], cfg,
                    tuning: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The table engine's summary of one policy, or None (``engine: auto``) when the state space
    is past the default ``--max-states`` and the policy needs none: the net-level engine runs it."""
    from gspnr_cli.control.specs import spec_kind
    from gspnr_cli.planning.reachability import StateLimitError
    from gspnr_cli.simulation import simulate, summarize

    try:
        ss, mdp, ctl = subjects.get(spec, label, sim["allow_wait"], tuning)
    except GspnrError as exc:
        if sim.get("engine", "auto") != "auto" or not isinstance(exc, StateLimitError) or spec == SOLVED \
                or (spec not in ("random", "first") and spec_kind(spec) == "policy"):
            raise
        return None
    data = simulate(ss, mdp, ctl, cfg)
    return summarize(data, net=subjects.net, cfg=cfg, missing_states=int(ctl.missing.sum()))


def _simulate_net(net, spec: str, label: str, sim: dict[str, Any], cfg,
                  tuning: dict[str, Any] | None = None) -> dict[str, Any]:
    """The net-level engine's summary of one policy (``random``, ``first``, a rules or planner
    file; no state space): the same numbers as ``gspnr simulate --engine net`` with the cell's
    seed, runs and horizon (:mod:`gspnr_cli.simulation.net_engine`)."""
    import dataclasses as dc

    from gspnr_cli.control.specs import load_net_subjects
    from gspnr_cli.simulation import summarize
    from gspnr_cli.simulation.net_engine import simulate_subject

    sub = load_net_subjects([spec], net, allow_wait=sim["allow_wait"], planner_settings=tuning)[0]
    sub.label = label
    cfg = dc.replace(cfg, on_missing="error" if sub.missing_mode == "error" else "random")
    data, _, extra = simulate_subject(net, sub, cfg)
    return summarize(data, net, cfg, extra={"engine": "net", "kind": sub.kind, "planner": extra.get("planner")}
                     if sub.kind == "planner" else {"engine": "net", "kind": sub.kind})
